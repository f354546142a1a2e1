//! What one mission did, whichever engine flew it (the lockstep engine of
//! `cpt sim` and the campaigns, or the HIL launcher of `cpt run`): how it
//! ended, what the planner did, the true track, the abort a watchdog
//! reported and why a HIL run stopped. Plain data: the summary, the charts
//! and the campaign statistics are computed from it.

use cpt_planner::{Behavior, V2};
use cpt_protocol::codes::AbortCode;
use cpt_protocol::sample::SensorSample;
use cpt_protocol::{Command, Nanos};
use cpt_simulator::Geometry;

/// How a mission ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// A source was declared (the vehicle then flew the Fly-By and home,
    /// or was on its way when the time limit came).
    Declared,
    /// The Cage abort ended the mission.
    Aborted,
    /// The time limit came without a declaration.
    Timeout,
    /// A HIL run stopped before its mission ended, without a declaration
    /// or an abort (Ctrl-C, a daemon that exited: `stop_reason` says which).
    Stopped,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Declared => "declared",
            Outcome::Aborted => "aborted",
            Outcome::Timeout => "timeout",
            Outcome::Stopped => "stopped",
        }
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A point of the true track, one per sample.
#[derive(Clone, Copy, Debug)]
pub struct TrackPoint {
    pub t: Nanos,
    pub x_m: f64,
    pub y_m: f64,
    pub behavior: Behavior,
}

/// Counts of what the planner did (`counts` in summary.json).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub detections: u64,
    pub track_outs: u64,
    pub reacquires: u64,
    /// Entries into Find-Plume after the first (plume lost for good).
    pub find_reentries: u64,
    pub declaration_points: u64,
    /// Episodes that ended off upflow and were not listed.
    pub declaration_points_skipped: u64,
    pub cloverleaves: u64,
    pub cage_overrides: u64,
    pub cage_aborts: u64,
    pub faults: u64,
}

/// Everything a mission produced.
#[derive(Clone, Debug)]
pub struct MissionRun {
    pub seed: u64,
    pub outcome: Outcome,
    /// Declared source, local frame.
    pub declared: Option<V2>,
    /// True source, local frame (the first of `sources`).
    pub source: V2,
    /// Every true source, local frame.
    pub sources: Vec<V2>,
    /// Every declaration, in order (`declared` is the first's position).
    pub declarations: Vec<cpt_planner::Declared>,
    /// True mean flow direction (unit, downflow) when the source was
    /// declared (or at the end): the axis of the along/cross errors.
    pub flow_axis: V2,
    pub time_to_first_detection_s: Option<f64>,
    pub time_to_declare_s: Option<f64>,
    /// True distance flown over ground.
    pub path_length_m: f64,
    /// True distance flown over ground until the declaration.
    pub path_to_declare_m: Option<f64>,
    /// Navigation error at the declaration: reported minus true position,
    /// less the fix noise (the LBL bias or the dead-reckoning drift). The
    /// vehicle's own navigation places the source at `source + this`.
    pub nav_offset_at_declare: Option<V2>,
    /// The geometry flown (drawn from the scenario's campaign ranges, or
    /// the scenario's own).
    pub geometry: Option<Geometry>,
    /// Declared at `declaration.at_time_s` without the rule agreeing.
    pub low_confidence: bool,
    /// The source-likelihood map at the declaration: its 95 % region's
    /// area and whether the true source lay in it (missions with a map).
    pub map_region_m2: Option<f64>,
    pub source_in_map_region: Option<bool>,
    /// The source-likelihood map at the end (trajectory records only).
    pub map_snapshot: Option<cpt_planner::map::MapSnapshot>,
    /// Closest the vehicle came to the true source during the Fly-By
    /// (true positions: what the imaging sensor saw).
    pub flyby_closest_m: Option<f64>,
    pub duration_s: f64,
    /// Seconds in each behavior (indexed by `Behavior as usize`).
    pub time_in_s: [f64; Behavior::ALL.len()],
    pub counts: Counts,
    pub samples: u64,
    /// Readings rejected by ingestion (all instruments, all reasons); with
    /// the byte link also the frames, sentences and fixes rejected on the
    /// way ([`crate::bytelink::ByteLink::rejected`]).
    pub rejected_readings: u64,
    pub filaments_live_max: usize,
    pub filaments_capped: u64,
    pub track: Vec<TrackPoint>,
    pub detections: Vec<V2>,
    /// Filament positions at the end (x, y), for the plot.
    pub plume_snapshot: Vec<(f64, f64)>,
    pub stream: Vec<(SensorSample, Command)>,
    /// The planner's declaration list at the end, most upflow first.
    pub declaration_list: Vec<V2>,
    /// Plume fingerprints (see [`crate::lockstep::Record::plume_checkpoints`]).
    pub plume_checkpoints: Vec<u64>,
}

impl MissionRun {
    /// A run with nothing in it yet.
    pub fn empty(seed: u64) -> MissionRun {
        MissionRun {
            seed,
            outcome: Outcome::Timeout,
            declared: None,
            source: V2::zeros(),
            sources: Vec::new(),
            declarations: Vec::new(),
            flow_axis: V2::new(1.0, 0.0),
            time_to_first_detection_s: None,
            time_to_declare_s: None,
            path_length_m: 0.0,
            path_to_declare_m: None,
            nav_offset_at_declare: None,
            geometry: None,
            low_confidence: false,
            map_region_m2: None,
            source_in_map_region: None,
            flyby_closest_m: None,
            map_snapshot: None,
            duration_s: 0.0,
            time_in_s: [0.0; Behavior::ALL.len()],
            counts: Counts::default(),
            samples: 0,
            rejected_readings: 0,
            filaments_live_max: 0,
            filaments_capped: 0,
            track: Vec::new(),
            detections: Vec::new(),
            plume_snapshot: Vec::new(),
            stream: Vec::new(),
            declaration_list: Vec::new(),
            plume_checkpoints: Vec::new(),
        }
    }

    /// Declaration error split along (downflow positive) and across the
    /// true mean flow, and its length: the true-frame error, where a diver
    /// would look.
    pub fn errors(&self) -> Option<(f64, f64, f64)> {
        let d = self.declared? - self.source;
        let cross = V2::new(-self.flow_axis.y, self.flow_axis.x);
        Some((d.norm(), d.dot(&self.flow_axis), d.dot(&cross)))
    }

    /// Declaration error against the source as the vehicle's own
    /// navigation placed it at the time of the declaration: what the
    /// strategy got wrong, navigation error aside.
    pub fn nav_frame_error_m(&self) -> Option<f64> {
        Some((self.declared? - (self.source + self.nav_offset_at_declare?)).norm())
    }

    /// Distance from the start to the true source (at least 1 m).
    pub fn start_distance_m(&self) -> Option<f64> {
        let g = self.geometry?;
        Some(
            (self.source.x - g.start_x_m)
                .hypot(self.source.y - g.start_y_m)
                .max(1.0),
        )
    }
}

/// Why `cpt run` stopped the stack (`stop_reason` in summary.json).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The planner reached Complete (declared, Fly-By done, home).
    Complete,
    /// The watchdog latched an abort (the launcher watched on for 0.5 s).
    Aborted,
    /// The planner's own Cage aborted and the watchdog did not follow.
    PlannerCageAbort,
    /// The simulator reached the mission's time limit.
    TimeLimit,
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// The wall-clock backstop (time limit at the warp, doubled, + 60 s).
    WallTimeLimit,
    /// A daemon exited and the stack was stopped 3 s later.
    ChildExited,
}

/// The abort cause a watchdog reported: a code of the table, or a code
/// that is in none (reported as such, never guessed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReportedAbort {
    Cause(AbortCode),
    InvalidCode(u8),
}

impl ReportedAbort {
    pub fn from_wire(code: u8) -> ReportedAbort {
        AbortCode::try_from(code).map_or(ReportedAbort::InvalidCode(code), ReportedAbort::Cause)
    }
}

impl std::fmt::Display for ReportedAbort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReportedAbort::Cause(c) => f.write_str(c.name()),
            ReportedAbort::InvalidCode(c) => write!(f, "invalid_code_{c}"),
        }
    }
}

impl serde::Serialize for ReportedAbort {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}
