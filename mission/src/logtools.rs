//! What the operator does with a mission log: `cpt replay` (the planner
//! re-run on the recorded samples, commands compared bit for bit),
//! `cpt log summary` and `cpt plot`.

use std::fmt::Write as _;
use std::path::Path;

use cpt_missionlog::reader::LogReadError;
use cpt_missionlog::{CommandKind, MissionLog, SCENARIO_ATTACHMENT};
use cpt_planner::{Behavior, Event, Observation, Planner, V2};
use cpt_protocol::geo::format_dm;
use cpt_protocol::{Command, MissionConfig, Nanos};
use cpt_simulator::{Scenario, World};

use crate::outcome::{MapAtEstimate, MissionRun, Outcome, TrackPoint};

/// Where a replay first disagreed with the log.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// Index of the sample in the log (0-based).
    pub index: usize,
    pub sample_seq: u64,
    pub t_ns: u64,
    pub what: String,
}

/// The outcome of a replay.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Commands compared (and equal, up to the divergence).
    pub compared: usize,
    pub divergence: Option<Divergence>,
}

/// Why a log could not be replayed at all.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] LogReadError),
    #[error("{path}: the embedded mission does not build a planner: {why}")]
    Planner { path: String, why: String },
    #[error(
        "{path}: the log dropped {dropped} entries while recording: a replay cannot be compared"
    )]
    Incomplete { path: String, dropped: u64 },
}

fn bits(c: &Command) -> (u64, u64, Option<u64>) {
    (
        c.heading_deg.to_bits(),
        c.speed_mps.to_bits(),
        c.altitude_m.map(f64::to_bits),
    )
}

/// Feed the recorded samples, in order, to a planner built from the
/// embedded mission file, and compare each command it computes with the
/// command recorded for that sample. A command recorded under a latched
/// abort is compared with the planner's safe command (the planner still
/// ran on the sample); a stale-input command answers no sample and is
/// skipped.
pub fn replay(log: &MissionLog) -> Result<Replay, ReplayError> {
    let path = log.path.display().to_string();
    if log.dropped > 0 {
        return Err(ReplayError::Incomplete {
            path,
            dropped: log.dropped,
        });
    }
    let mission = log.mission()?;
    let mut planner = Planner::new(&mission).map_err(|v| ReplayError::Planner {
        path: path.clone(),
        why: v
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join("; "),
    })?;
    let mut answers = log
        .commands
        .iter()
        .filter(|c| c.kind != CommandKind::Stale)
        .peekable();
    let mut compared = 0;
    for (index, s) in log.samples.iter().enumerate() {
        let out = planner.step(&Observation::from(&s.sample));
        let diverged = |what: String| {
            Some(Divergence {
                index,
                sample_seq: s.sample.seq,
                t_ns: s.sample.t_ns,
                what,
            })
        };
        let Some(rec) = answers.next() else {
            // A log cut short ends its commands before its samples: the
            // comparison ends with the log (the caller reports the log as
            // incomplete). In a complete log a missing answer diverges.
            let complete = log.closed && log.truncated.is_none();
            return Ok(Replay {
                compared,
                divergence: if complete {
                    diverged("no command recorded for this sample".to_string())
                } else {
                    None
                },
            });
        };
        if rec.sample_seq != s.sample.seq {
            return Ok(Replay {
                compared,
                divergence: diverged(format!(
                    "the next recorded command answers sample {} instead",
                    rec.sample_seq
                )),
            });
        }
        let want = if rec.kind == CommandKind::Abort {
            planner.safe_command()
        } else {
            out.command
        };
        let got = Command {
            heading_deg: rec.heading_deg,
            speed_mps: rec.speed_mps,
            altitude_m: rec.altitude_m,
        };
        if bits(&want) != bits(&got) {
            return Ok(Replay {
                compared,
                divergence: diverged(format!(
                    "recorded heading {:?} deg speed {:?} m/s altitude {:?} m ({:?}), replayed heading {:?} deg speed {:?} m/s altitude {:?} m",
                    got.heading_deg, got.speed_mps, got.altitude_m, rec.kind, want.heading_deg, want.speed_mps, want.altitude_m
                )),
            });
        }
        compared += 1;
    }
    if let Some(rec) = answers.next() {
        return Ok(Replay {
            compared,
            divergence: Some(Divergence {
                index: log.samples.len(),
                sample_seq: rec.sample_seq,
                t_ns: rec.t_ns,
                what: "a command is recorded for a sample that is not in the log".into(),
            }),
        });
    }
    Ok(Replay {
        compared,
        divergence: None,
    })
}

/// The scenario embedded in a log (simulated missions), checked against
/// the mission and drawn for the logged seed; None without one.
pub fn scenario(log: &MissionLog, mission: &MissionConfig) -> Option<Result<Scenario, String>> {
    log.attachments.get(SCENARIO_ATTACHMENT)?;
    Some(
        log.attachment_text(SCENARIO_ATTACHMENT, "scenario")
            .map_err(|e| e.to_string())
            .and_then(|text| {
                let label = format!("{}:{SCENARIO_ATTACHMENT}", log.path.display());
                Scenario::from_toml_str_for(&text, Path::new(&label), mission)
                    .map_err(|e| e.to_string())
            })
            // The geometry of the logged seed, when the scenario draws it.
            .map(|s| seed(log).map_or_else(|| s.clone(), |k| s.for_seed(k, &mission.oparea))),
    )
}

fn seed(log: &MissionLog) -> Option<u64> {
    log.facts.get("seed").and_then(|s| s.parse().ok())
}

/// Seconds spent in each behavior, from the switches and the duration.
fn time_in(log: &MissionLog) -> Vec<(&'static str, f64)> {
    let mut acc: Vec<(&'static str, f64)> = Behavior::ALL.iter().map(|b| (b.name(), 0.0)).collect();
    let mut current = Behavior::GoToStart.name();
    let mut since = 0u64;
    let end = (log.duration_s() * 1e9) as u64;
    for s in &log.switches {
        if let Some(a) = acc.iter_mut().find(|(n, _)| *n == current) {
            a.1 += s.t_ns.saturating_sub(since) as f64 * 1e-9;
        }
        since = s.t_ns;
        current = Behavior::ALL
            .iter()
            .map(|b| b.name())
            .find(|n| *n == s.to)
            .unwrap_or("unknown");
    }
    if let Some(a) = acc.iter_mut().find(|(n, _)| *n == current) {
        a.1 += end.saturating_sub(since) as f64 * 1e-9;
    }
    acc
}

/// What `cpt log summary` prints.
pub fn summary(log: &MissionLog) -> String {
    let mut o = String::new();
    let fact = |k: &str| log.facts.get(k).map_or("?", String::as_str);
    let state = match (&log.truncated, log.closed) {
        (_, true) => "closed normally".to_string(),
        (Some(why), false) => format!("CUT SHORT (not closed; reading stopped at: {why})"),
        (None, false) => "CUT SHORT (not closed)".to_string(),
    };
    let _ = writeln!(o, "{}: {}, {state}", log.path.display(), log.profile);
    let _ = writeln!(
        o,
        "  mode {} ({}), seed {}, scenario {}",
        fact("mode"),
        fact("launcher"),
        fact("seed"),
        fact("scenario")
    );
    let mission = log.mission();
    match &mission {
        Ok(m) => {
            let _ = writeln!(o, "  mission: {}", m.summary());
        }
        Err(e) => {
            let _ = writeln!(o, "  mission: {e}");
        }
    }
    let kind = |k: CommandKind| log.commands.iter().filter(|c| c.kind == k).count();
    let _ = writeln!(
        o,
        "  {:.1} s of mission time: {} samples, {} commands ({} planner, {} under abort, {} stale-input), {} entries dropped",
        log.duration_s(),
        log.samples.len(),
        log.commands.len(),
        kind(CommandKind::Planner),
        kind(CommandKind::Abort),
        kind(CommandKind::Stale),
        log.dropped
    );
    let times: Vec<String> = time_in(log)
        .into_iter()
        .filter(|(_, s)| *s > 0.0)
        .map(|(n, s)| format!("{n} {s:.0} s"))
        .collect();
    let _ = writeln!(o, "  time in behavior: {}", times.join(", "));
    let count = |to: &str| log.switches.iter().filter(|s| s.to == to).count();
    let _ = writeln!(
        o,
        "  {} behavior switches: {} Track-Out, {} Reacquire, {} Find-Plume entries",
        log.switches.len(),
        count("track_out"),
        count("reacquire"),
        count("find_plume")
    );
    match log.detections.first() {
        Some(d) => {
            let _ = writeln!(
                o,
                "  {} detections, the first at {:.1} s ({:.1}, {:.1}) m",
                log.detections.len(),
                Nanos(d.t_ns).as_secs_f64(),
                d.x_m,
                d.y_m
            );
        }
        None => {
            let _ = writeln!(o, "  no detection");
        }
    }
    let listed = log.episode_ends.iter().filter(|e| e.listed).count();
    let _ = writeln!(
        o,
        "  {} tracking episodes ended ({listed} listed); declaration list {} points",
        log.episode_ends.len(),
        log.declaration_list.len()
    );
    match (&log.declaration, &mission) {
        (Some(d), Ok(m)) => {
            let g = m.frame().to_geodetic(d.x_m, d.y_m);
            let _ = writeln!(
                o,
                "  DECLARED at {:.1} s: ({:.1}, {:.1}) m = {}",
                Nanos(d.t_ns).as_secs_f64(),
                d.x_m,
                d.y_m,
                format_dm(g)
            );
            if let Some(Ok(s)) = scenario(log, m) {
                let dx = V2::new(d.x_m - s.plume.source_x_m, d.y_m - s.plume.source_y_m);
                let _ = writeln!(
                    o,
                    "  true source (scenario) ({:.1}, {:.1}) m: error {:.1} m",
                    s.plume.source_x_m,
                    s.plume.source_y_m,
                    dx.norm()
                );
            }
        }
        (Some(d), Err(_)) => {
            let _ = writeln!(o, "  DECLARED: ({:.1}, {:.1}) m", d.x_m, d.y_m);
        }
        (None, _) => {
            let _ = writeln!(o, "  no declaration");
        }
    }
    // The declarations after the first (missions that look for several
    // sources), each with its number, confidence and region.
    for (k, d) in log.declarations.iter().enumerate().skip(1) {
        let n = d.index.map_or(k, usize::from) + 1;
        let at = match &mission {
            Ok(m) => format!(" = {}", format_dm(m.frame().to_geodetic(d.x_m, d.y_m))),
            Err(_) => String::new(),
        };
        let mut extra = String::new();
        if let Some(c) = d.confidence {
            let _ = write!(extra, ", confidence {c:.2}");
        }
        if let Some(r) = d.region_m2.filter(|r| *r > 0.0) {
            let _ = write!(extra, ", region {r:.0} m2");
        }
        if d.low_confidence {
            extra.push_str(", low confidence");
        }
        let _ = writeln!(
            o,
            "  DECLARED #{n} at {:.1} s: ({:.1}, {:.1}) m{at}{extra}",
            Nanos(d.t_ns).as_secs_f64(),
            d.x_m,
            d.y_m,
        );
    }
    if log.aborts.is_empty() {
        let _ = writeln!(o, "  no abort");
    }
    for a in &log.aborts {
        let t_s = Nanos(a.t_ns).as_secs_f64();
        let record = a
            .latch_record
            .as_deref()
            .filter(|r| *r != "ok")
            .map_or(String::new(), |r| format!("; latch record {r}"));
        let _ = match (a.latched, a.source.as_str()) {
            (true, source) => writeln!(
                o,
                "  ABORT by the {source} at {t_s:.1} s: {} ({:.1} m outside){record}",
                a.cause, a.outside_m
            ),
            (false, "operator reset") => {
                writeln!(
                    o,
                    "  abort cleared by an operator reset at {t_s:.1} s{record}"
                )
            }
            (false, source) => writeln!(o, "  {source} at {t_s:.1} s: no abort latched{record}"),
        };
    }
    // The last loop statistics of each process.
    let mut last: std::collections::BTreeMap<String, &serde_json::Value> = Default::default();
    for (_, v) in &log.loop_stats {
        if let Some(p) = v["process"].as_str() {
            last.insert(p.to_string(), v);
        }
    }
    if !last.is_empty() {
        let _ = writeln!(
            o,
            "  loop statistics (since start)   cycles  misses  skips  late p99 us  compute p99 us  reaction p50/p99 us"
        );
        for (p, v) in last {
            let t = &v["total"];
            let us = |x: &serde_json::Value| x.as_u64().unwrap_or(0) as f64 / 1e3;
            let reaction = if v["reaction_ns"]["count"].as_u64().unwrap_or(0) > 0 {
                format!(
                    "{:.0}/{:.0}",
                    us(&v["reaction_ns"]["p50"]),
                    us(&v["reaction_ns"]["p99"])
                )
            } else {
                "-".into()
            };
            let _ = writeln!(
                o,
                "    {p:<28} {:>7} {:>7} {:>6} {:>12.0} {:>15.0}  {reaction}",
                t["cycles"].as_u64().unwrap_or(0),
                t["misses"].as_u64().unwrap_or(0),
                t["skips"].as_u64().unwrap_or(0),
                us(&t["late_p99_ns"]),
                us(&t["compute_p99_ns"]),
            );
        }
    }
    o
}

/// Rebuild what the trajectory chart needs from a log: the navigated
/// track, the detections, the declaration; with an embedded scenario also
/// the true source and the plume at the end (re-simulated from the
/// scenario and seed: the plume does not depend on the vehicle).
pub fn run_from_log(log: &MissionLog, mission: &MissionConfig) -> MissionRun {
    let mut run = MissionRun::empty(seed(log).unwrap_or(0));
    // The source-likelihood map is not logged cell by cell: the planner,
    // fed the logged samples again, rebuilds it exactly (replay is
    // bit-identical).
    if mission.map.is_some() {
        if let Ok(mut planner) = Planner::new(mission) {
            let mut map_at_estimate = MapAtEstimate::default();
            for s in &log.samples {
                let step = planner.step(&Observation::from(&s.sample));
                if step
                    .events
                    .as_slice()
                    .iter()
                    .any(|e| matches!(e, Event::SourceDeclared { .. }))
                {
                    run.declaration_maps.extend(map_at_estimate.take());
                }
                planner.post_step();
                map_at_estimate.update(&planner);
            }
            run.map_snapshot = planner.source_map().map(|m| m.snapshot());
        }
    }
    run.track = log
        .samples
        .iter()
        .filter(|s| s.sample.position_m.valid)
        .map(|s| TrackPoint {
            t: Nanos(s.sample.t_ns),
            x_m: s.sample.position_m.x,
            y_m: s.sample.position_m.y,
            behavior: Behavior::GoToStart,
        })
        .collect();
    run.detections = log
        .detections
        .iter()
        .map(|d| V2::new(d.x_m, d.y_m))
        .collect();
    run.declared = log.declaration.map(|d| V2::new(d.x_m, d.y_m));
    run.declarations = log
        .declarations
        .iter()
        .map(|d| cpt_planner::Declared {
            at: V2::new(d.x_m, d.y_m),
            t: Nanos(d.t_ns),
            region_m2: d.region_m2.unwrap_or(0.0),
            low_confidence: d.low_confidence,
            confidence: d.confidence.unwrap_or(f64::NAN),
        })
        .collect();
    run.outcome = if log.aborts.iter().any(|a| a.latched) {
        Outcome::Aborted
    } else if run.declared.is_some() {
        Outcome::Declared
    } else {
        Outcome::Timeout
    };
    run.declaration_list = log
        .declaration_list
        .iter()
        .map(|&(x, y)| V2::new(x, y))
        .collect();
    run.duration_s = log.duration_s();
    if let (Some(Ok(s)), Some(seed)) = (scenario(log, mission), seed(log)) {
        run.source = V2::new(s.plume.source_x_m, s.plume.source_y_m);
        run.sources = s.plume.sources().map(|t| V2::new(t.x_m, t.y_m)).collect();
        if let Ok(mut world) = World::new(mission, &s, seed) {
            let end = Nanos::from_secs_f64(run.duration_s);
            let hold = Command {
                heading_deg: 0.0,
                speed_mps: mission.safety.safe_speed_mps,
                altitude_m: None,
            };
            while world.time() < end {
                world.step(&hold);
            }
            run.plume_snapshot = world
                .plumes()
                .iter()
                .flat_map(|p| p.filaments().iter().map(|f| (f.x_m, f.y_m)))
                .collect();
        }
    } else {
        // No truth in a vehicle log: the source marker sits on the
        // declaration (or the OpArea centre).
        let (cx, cy) = mission.oparea.center();
        run.source = run.declared.unwrap_or(V2::new(cx, cy));
    }
    run
}

#[cfg(test)]
mod tests {
    use cpt_missionlog::reader::AbortRecord;
    use cpt_missionlog::MissionLog;

    fn abort(t_s: f64, source: &str, cause: &str, latched: bool) -> AbortRecord {
        AbortRecord {
            t_ns: (t_s * 1e9) as u64,
            source: source.into(),
            cause: cause.into(),
            outside_m: 31.0,
            latched,
            latch_record: Some("ok".into()),
        }
    }

    /// A latch cleared by an operator and latched again reads as that, not
    /// as three aborts (the clearing one by "the operator reset", cause
    /// none).
    #[test]
    fn the_summary_tells_a_latched_abort_from_the_reset_that_cleared_it() {
        let log = MissionLog {
            aborts: vec![
                abort(100.0, "watchdog", "cage", true),
                abort(130.0, "operator reset", "none", false),
                abort(130.2, "watchdog", "cage", true),
            ],
            ..MissionLog::default()
        };
        let s = super::summary(&log);
        assert_eq!(s.matches("ABORT by the watchdog").count(), 2, "{s}");
        assert!(
            s.contains("abort cleared by an operator reset at 130.0 s"),
            "{s}"
        );
        assert!(!s.contains("ABORT by the operator reset"), "{s}");
    }

    /// Every declaration is listed: the first as before, the others with
    /// their number, confidence, region and flag.
    #[test]
    fn the_summary_lists_every_declaration() {
        use cpt_missionlog::reader::Declared;
        let d = |k: u8, t_s: f64, x_m: f64, low_confidence: bool| Declared {
            t_ns: (t_s * 1e9) as u64,
            x_m,
            y_m: 10.0,
            low_confidence,
            index: Some(k),
            region_m2: Some(250.0),
            confidence: Some(0.875),
        };
        let declarations = vec![
            d(0, 600.0, -80.0, false),
            d(1, 900.0, -40.0, false),
            d(2, 1700.0, 5.0, true),
        ];
        let log = MissionLog {
            declaration: Some(declarations[0]),
            declarations,
            ..MissionLog::default()
        };
        let s = super::summary(&log);
        assert!(s.contains("  DECLARED: (-80.0, 10.0) m\n"), "{s}");
        assert!(
            s.contains(
                "  DECLARED #2 at 900.0 s: (-40.0, 10.0) m, confidence 0.88, region 250 m2\n"
            ),
            "{s}"
        );
        assert!(
            s.contains("  DECLARED #3 at 1700.0 s: (5.0, 10.0) m, confidence 0.88, region 250 m2, low confidence\n"),
            "{s}"
        );
        // One declaration: no numbered lines.
        let one = MissionLog {
            declaration: log.declaration,
            declarations: vec![log.declarations[0]],
            ..MissionLog::default()
        };
        assert!(!super::summary(&one).contains("DECLARED #"));
    }
}
