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
    /// The map as of the estimate each declaration was made from, in
    /// order (trajectory records only; the declaring step clears the map
    /// for the next source).
    pub declaration_maps: Vec<cpt_planner::map::MapSnapshot>,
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
            declaration_maps: Vec::new(),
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

    /// The first declaration's error against the nearest true source,
    /// split along (downflow positive) and across the true mean flow, and
    /// its length: the true-frame error, where a diver would look.
    pub fn errors(&self) -> Option<(f64, f64, f64)> {
        let declared = self.declared?;
        let d = declared - self.nearest_source(declared);
        let cross = V2::new(-self.flow_axis.y, self.flow_axis.x);
        Some((d.norm(), d.dot(&self.flow_axis), d.dot(&cross)))
    }

    /// The true source nearest `p` (`source` when `sources` is empty).
    pub fn nearest_source(&self, p: V2) -> V2 {
        self.sources
            .iter()
            .copied()
            .min_by(|a, b| (a - p).norm().total_cmp(&(b - p).norm()))
            .unwrap_or(self.source)
    }

    /// Declaration error against the source as the vehicle's own
    /// navigation placed it at the time of the declaration: what the
    /// strategy got wrong, navigation error aside.
    pub fn nav_frame_error_m(&self) -> Option<f64> {
        let declared = self.declared?;
        let source = self.nearest_source(declared);
        Some((declared - (source + self.nav_offset_at_declare?)).norm())
    }

    /// The declarations scored against every true source: each true
    /// source matched to at most one declaration within `radius_m` and
    /// each declaration to at most one source, the nearest pair first
    /// (greedy); a declaration farther than `phantom_m` from every true
    /// source is a phantom. With one source and one declaration, found is
    /// the single-source success.
    /// Every true source (`sources`, or `source` for a run without the
    /// list).
    pub fn true_sources(&self) -> &[V2] {
        if self.sources.is_empty() {
            std::slice::from_ref(&self.source)
        } else {
            &self.sources
        }
    }

    pub fn score_sources(&self, radius_m: f64, phantom_m: f64) -> SourceScore {
        let truth = self.true_sources();
        // A run read back without its list (an older log) still has its
        // one declaration.
        let declared: Vec<V2> = if self.declarations.is_empty() {
            self.declared.into_iter().collect()
        } else {
            self.declarations.iter().map(|d| d.at).collect()
        };
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, s) in truth.iter().enumerate() {
            for (j, d) in declared.iter().enumerate() {
                let e = (d - s).norm();
                if e <= radius_m {
                    pairs.push((e, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut source_used = vec![false; truth.len()];
        let mut decl_used = vec![false; declared.len()];
        let mut found = 0;
        let mut matched: Vec<Option<usize>> = vec![None; declared.len()];
        for (_, i, j) in pairs {
            if !source_used[i] && !decl_used[j] {
                source_used[i] = true;
                decl_used[j] = true;
                matched[j] = Some(i);
                found += 1;
            }
        }
        // Each declaration against its matched source, or the nearest.
        let cross = V2::new(-self.flow_axis.y, self.flow_axis.x);
        let offsets = declared
            .iter()
            .zip(&matched)
            .map(|(d, m)| {
                let s = m.map_or_else(|| self.nearest_source(*d), |i| truth[i]);
                let e = d - s;
                (e.dot(&self.flow_axis), e.dot(&cross))
            })
            .collect();
        let phantoms = declared
            .iter()
            .filter(|d| truth.iter().all(|s| (*d - s).norm() > phantom_m))
            .count();
        let t = |d: Option<&cpt_planner::Declared>| d.map(|d| d.t.as_secs_f64());
        SourceScore {
            sources: truth.len(),
            declared: declared.len(),
            found,
            phantoms,
            time_to_first_s: t(self.declarations.first()).or(self.time_to_declare_s),
            time_to_last_s: t(self.declarations.last()).or(self.time_to_declare_s),
            offsets,
        }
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

/// A mission's declarations against its true sources
/// ([`MissionRun::score_sources`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SourceScore {
    /// True sources.
    pub sources: usize,
    /// Declarations made.
    pub declared: usize,
    /// True sources declared within the success radius, one to one.
    pub found: usize,
    /// Declarations farther than the phantom distance from every source.
    pub phantoms: usize,
    pub time_to_first_s: Option<f64>,
    pub time_to_last_s: Option<f64>,
    /// Each declaration's error against its matched true source (the
    /// nearest when it matched none): along the flow (downflow positive)
    /// and across it, m.
    pub offsets: Vec<(f64, f64)>,
}

impl SourceScore {
    /// Every true source was found.
    pub fn all_found(&self) -> bool {
        self.found == self.sources
    }

    /// As many declarations as true sources.
    pub fn count_correct(&self) -> bool {
        self.declared == self.sources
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

/// The map as of its latest estimate, kept for the declaration it leads
/// to: the declaring step clears the map for the next source. Allocates a
/// copy per new estimate (plots only, not the campaign loop).
#[derive(Default)]
pub struct MapAtEstimate {
    last: Option<cpt_planner::map::MapEstimate>,
    snapshot: Option<cpt_planner::map::MapSnapshot>,
}

impl MapAtEstimate {
    /// After the planner's step and its deferred map work.
    pub fn update(&mut self, planner: &cpt_planner::Planner) {
        if let Some(m) = planner.source_map() {
            if m.estimate().is_some() && m.estimate() != self.last {
                self.last = m.estimate();
                self.snapshot = Some(m.snapshot());
            }
        }
    }

    /// The step declared a source: its map (once).
    pub fn take(&mut self) -> Option<cpt_planner::map::MapSnapshot> {
        self.snapshot.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cpt_protocol::Nanos;

    fn declared(x: f64, y: f64, t_s: f64) -> cpt_planner::Declared {
        cpt_planner::Declared {
            at: V2::new(x, y),
            t: Nanos::from_secs_f64(t_s),
            region_m2: 100.0,
            low_confidence: false,
            confidence: 1.0,
        }
    }

    fn run(sources: &[(f64, f64)], declarations: &[(f64, f64)]) -> MissionRun {
        let mut r = MissionRun::empty(1);
        r.sources = sources.iter().map(|&(x, y)| V2::new(x, y)).collect();
        r.source = r.sources[0];
        r.flow_axis = V2::new(1.0, 0.0);
        r.declarations = declarations
            .iter()
            .enumerate()
            .map(|(i, &(x, y))| declared(x, y, 100.0 * (i + 1) as f64))
            .collect();
        r.declared = r.declarations.first().map(|d| d.at);
        r
    }

    #[test]
    fn each_true_source_is_found_once_nearest_pair_first() {
        // Two declarations near source A: one counts, the other is neither
        // a find nor a phantom (within 25 m of A).
        let s =
            run(&[(0.0, 0.0), (100.0, 0.0)], &[(3.0, 0.0), (1.0, 0.0)]).score_sources(10.0, 25.0);
        assert_eq!((s.sources, s.declared, s.found, s.phantoms), (2, 2, 1, 0));
        assert!(!s.all_found() && s.count_correct());
        // The nearer declaration took A: the other's offset is its own.
        assert_eq!(s.offsets, vec![(3.0, 0.0), (1.0, 0.0)]);
        // A declaration between two sources close together serves one.
        let s =
            run(&[(0.0, 0.0), (12.0, 0.0)], &[(6.0, 0.0), (12.5, 0.0)]).score_sources(10.0, 25.0);
        assert_eq!(
            s.found, 2,
            "greedy nearest-first must match (12.5) to B and (6) to A"
        );
        assert!(s.all_found());
        assert_eq!(
            (s.time_to_first_s, s.time_to_last_s),
            (Some(100.0), Some(200.0))
        );
    }

    #[test]
    fn a_declaration_far_from_every_source_is_a_phantom() {
        let s =
            run(&[(0.0, 0.0)], &[(2.0, 0.0), (0.0, 30.0), (0.0, 20.0)]).score_sources(10.0, 25.0);
        assert_eq!((s.found, s.phantoms, s.declared), (1, 1, 3));
        assert!(!s.count_correct());
        let s = run(&[(0.0, 0.0), (50.0, 0.0)], &[]).score_sources(10.0, 25.0);
        assert_eq!(
            (s.found, s.phantoms, s.declared, s.time_to_last_s),
            (0, 0, 0, None)
        );
    }

    #[test]
    fn a_run_without_its_lists_scores_its_one_declaration() {
        let mut r = MissionRun::empty(1);
        r.source = V2::new(5.0, 5.0);
        r.declared = Some(V2::new(9.0, 5.0));
        r.time_to_declare_s = Some(700.0);
        r.flow_axis = V2::new(0.0, 1.0);
        let s = r.score_sources(10.0, 25.0);
        assert_eq!((s.sources, s.declared, s.found), (1, 1, 1));
        assert_eq!(s.time_to_last_s, Some(700.0));
        assert_eq!(s.offsets, vec![(0.0, -4.0)]);
    }
}
