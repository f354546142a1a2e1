//! `summary.json` and the short printed report of a mission.

use std::collections::BTreeMap;

use cpt_planner::{Behavior, V2};
use cpt_protocol::geo::{format_dm, LocalFrame};
use serde::Serialize;

use crate::outcome::{Counts, MissionRun, Outcome, ReportedAbort, StopReason};

#[derive(Serialize)]
pub struct Position {
    pub x_m: f64,
    pub y_m: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// The paper's degrees-and-decimal-minutes form.
    pub dm: String,
}

impl Position {
    pub fn new(frame: &LocalFrame, p: V2) -> Position {
        let g = frame.to_geodetic(p.x, p.y);
        Position {
            x_m: p.x,
            y_m: p.y,
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            dm: format_dm(g),
        }
    }
}

/// One declaration of `summary.json`, against the true source nearest it.
#[derive(Serialize)]
pub struct DeclarationReport {
    /// 1 for the first declaration.
    pub index: usize,
    #[serde(flatten)]
    pub position: Position,
    pub time_s: f64,
    /// The map's 95 % region at this declaration (0 without a map).
    pub region_m2: f64,
    pub confidence: f64,
    pub low_confidence: bool,
    /// The true source nearest the declaration (1 for the first of
    /// `sources`) and the distance to it.
    pub nearest_source: usize,
    pub error_m: f64,
}

#[derive(Serialize)]
pub struct ListPoint {
    pub x_m: f64,
    pub y_m: f64,
    pub along_from_source_m: f64,
    pub across_from_source_m: f64,
}

/// Everything but the `wall_` fields is a function of the mission file,
/// the scenario and the seed.
#[derive(Serialize)]
pub struct Summary {
    pub outcome: Outcome,
    pub declared: Option<Position>,
    /// Declared at `declaration.at_time_s`, without the rule agreeing.
    pub declared_low_confidence: bool,
    /// The source-likelihood map at the declaration: its 95 % region's
    /// area, and (simulated in one process) whether the true source lay
    /// in it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_region_m2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_in_map_region: Option<bool>,
    /// Closest the vehicle came to the true source during the Fly-By.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flyby_closest_m: Option<f64>,
    pub source: Position,
    /// Every true source (the first is `source`).
    pub sources: Vec<Position>,
    /// Every declaration, in order (the first is `declared`).
    pub declarations: Vec<DeclarationReport>,
    pub error_m: Option<f64>,
    pub error_along_flow_m: Option<f64>,
    pub error_cross_flow_m: Option<f64>,
    /// Error against the source as the vehicle's own navigation placed it
    /// at the declaration (simulated missions in one process only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nav_frame_error_m: Option<f64>,
    pub time_to_first_detection_s: Option<f64>,
    pub time_to_declare_s: Option<f64>,
    pub path_length_m: f64,
    pub path_to_declare_m: Option<f64>,
    pub duration_s: f64,
    pub seed: u64,
    /// The geometry flown: the scenario's, or its campaign's draw for the
    /// seed.
    pub geometry: Option<cpt_simulator::Geometry>,
    pub behavior_time_s: BTreeMap<&'static str, f64>,
    pub counts: Counts,
    /// The declaration list at the end, most upflow first, with each
    /// point's offset from the true source along and across the true mean
    /// flow (evaluator's view).
    pub declaration_list: Vec<ListPoint>,
    pub samples: u64,
    pub rejected_readings: u64,
    pub filaments_live_max: usize,
    pub filaments_capped: u64,
    pub mission: String,
    pub scenario: String,
    /// HIL runs: the watchdog's abort cause, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub abort_cause: Option<ReportedAbort>,
    /// HIL runs: why the launcher stopped the stack.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_reason: Option<StopReason>,
    /// HIL runs: the simulated vehicle took the safe action (abort, or no
    /// command and no watchdog within its budget).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vehicle_safe_action: Option<bool>,
    /// HIL runs: daemons that exited before the launcher stopped them
    /// (a watchdog that died and was restarted counts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub daemon_exits: Option<u32>,
    /// HIL runs: mission-log entries dropped (a full queue in real time).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_entries_dropped: Option<u64>,
    /// HIL runs: the mission log was closed cleanly.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_closed: Option<bool>,
    /// HIL runs: times the watchdog was restarted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watchdog_restarts: Option<u32>,
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub wall_speedup: f64,
}

impl Summary {
    pub fn new(
        run: &MissionRun,
        frame: &LocalFrame,
        mission: &str,
        scenario: &str,
        wall_time_s: f64,
    ) -> Summary {
        let errors = run.errors();
        let behavior_time_s = Behavior::ALL
            .iter()
            .map(|b| (b.name(), run.time_in_s[*b as usize]))
            .collect();
        Summary {
            outcome: run.outcome,
            declared: run.declared.map(|d| Position::new(frame, d)),
            declared_low_confidence: run.low_confidence,
            map_region_m2: run.map_region_m2,
            source_in_map_region: run.source_in_map_region,
            flyby_closest_m: run.flyby_closest_m,
            source: Position::new(frame, run.source),
            sources: run
                .true_sources()
                .iter()
                .map(|s| Position::new(frame, *s))
                .collect(),
            declarations: run
                .declarations
                .iter()
                .enumerate()
                .map(|(i, d)| {
                    let (k, s) = run
                        .true_sources()
                        .iter()
                        .enumerate()
                        .min_by(|a, b| (d.at - a.1).norm().total_cmp(&(d.at - b.1).norm()))
                        .map_or((0, run.source), |(k, s)| (k, *s));
                    DeclarationReport {
                        index: i + 1,
                        position: Position::new(frame, d.at),
                        time_s: d.t.as_secs_f64(),
                        region_m2: d.region_m2,
                        confidence: d.confidence,
                        low_confidence: d.low_confidence,
                        nearest_source: k + 1,
                        error_m: (d.at - s).norm(),
                    }
                })
                .collect(),
            error_m: errors.map(|e| e.0),
            error_along_flow_m: errors.map(|e| e.1),
            error_cross_flow_m: errors.map(|e| e.2),
            nav_frame_error_m: run.nav_frame_error_m(),
            time_to_first_detection_s: run.time_to_first_detection_s,
            time_to_declare_s: run.time_to_declare_s,
            path_length_m: run.path_length_m,
            path_to_declare_m: run.path_to_declare_m,
            duration_s: run.duration_s,
            seed: run.seed,
            geometry: run.geometry,
            behavior_time_s,
            counts: run.counts,
            declaration_list: run
                .declaration_list
                .iter()
                .map(|p| {
                    let d = *p - run.source;
                    let cross = V2::new(-run.flow_axis.y, run.flow_axis.x);
                    ListPoint {
                        x_m: p.x,
                        y_m: p.y,
                        along_from_source_m: d.dot(&run.flow_axis),
                        across_from_source_m: d.dot(&cross),
                    }
                })
                .collect(),
            samples: run.samples,
            rejected_readings: run.rejected_readings,
            filaments_live_max: run.filaments_live_max,
            filaments_capped: run.filaments_capped,
            mission: mission.to_string(),
            scenario: scenario.to_string(),
            abort_cause: None,
            stop_reason: None,
            vehicle_safe_action: None,
            daemon_exits: None,
            log_entries_dropped: None,
            log_closed: None,
            watchdog_restarts: None,
            wall_time_s,
            wall_speedup: if wall_time_s > 0.0 {
                run.duration_s / wall_time_s
            } else {
                0.0
            },
        }
    }

    /// The short report `cpt sim` prints.
    pub fn print(&self) {
        println!(
            "mission {:?}, scenario {:?}, seed {}: {} after {:.0} s (simulated in {:.2} s, {:.0}x real time)",
            self.mission, self.scenario, self.seed, self.outcome, self.duration_s, self.wall_time_s, self.wall_speedup
        );
        if self.sources.len() > 1 || self.declarations.len() > 1 {
            self.print_sources();
        } else {
            self.print_source();
        }
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |s| format!("{s:.0} s"));
        println!(
            "  first detection {}, declared at {}, path {:.0} m",
            opt(self.time_to_first_detection_s),
            opt(self.time_to_declare_s),
            self.path_length_m
        );
        let c = &self.counts;
        println!(
            "  detections {}, track-outs {}, reacquires {}, find re-entries {}, declaration points {}, cage overrides {}",
            c.detections, c.track_outs, c.reacquires, c.find_reentries, c.declaration_points, c.cage_overrides
        );
        let times: Vec<String> = self
            .behavior_time_s
            .iter()
            .filter(|(_, s)| **s > 0.0)
            .map(|(b, s)| format!("{b} {s:.0} s"))
            .collect();
        println!("  time in: {}", times.join(", "));
    }

    /// Several true sources or declarations: each, numbered, each
    /// declaration against its nearest true source.
    fn print_sources(&self) {
        for (i, s) in self.sources.iter().enumerate() {
            println!(
                "  true source #{}   ({:7.1}, {:7.1}) m  {}",
                i + 1,
                s.x_m,
                s.y_m,
                s.dm
            );
        }
        if self.declarations.is_empty() {
            println!("  no source declared");
        }
        for d in &self.declarations {
            println!(
                "  declared #{}      ({:7.1}, {:7.1}) m  {}  at {:.0} s, error {:.1} m to true #{}, confidence {:.3}{}",
                d.index,
                d.position.x_m,
                d.position.y_m,
                d.position.dm,
                d.time_s,
                d.error_m,
                d.nearest_source,
                d.confidence,
                if d.low_confidence { ", low confidence" } else { "" }
            );
        }
    }

    fn print_source(&self) {
        println!(
            "  true source      ({:7.1}, {:7.1}) m  {}",
            self.source.x_m, self.source.y_m, self.source.dm
        );
        match (&self.declared, self.error_m) {
            (Some(d), Some(e)) => println!(
                "  declared source  ({:7.1}, {:7.1}) m  {}  error {:.1} m ({:+.1} along the flow, {:+.1} across)",
                d.x_m,
                d.y_m,
                d.dm,
                e,
                self.error_along_flow_m.unwrap_or(0.0),
                self.error_cross_flow_m.unwrap_or(0.0)
            ),
            _ => println!("  no source declared"),
        }
    }
}
