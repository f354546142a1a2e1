//! `cpt run`: the HIL mission. Starts the four daemons as children in a
//! domain of their own, watches the stack over iceoryx2 (truth, status,
//! abort, commands), shows a live status line, stops the children when the
//! mission ends (declared and home, aborted, time limit, Ctrl-C or a child
//! that died), cleans the domain and writes the same `summary.json` and
//! `trajectory.png` as `cpt sim`, plus `commands.csv`.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use cpt_planner::{Behavior, V2};
use cpt_protocol::codes::AbortCode;
use cpt_protocol::wire::{self, services, Process};
use cpt_protocol::{MissionConfig, Nanos};
use cpt_runtime::daemon::{self, Signals};
use cpt_runtime::ipc::{self, Domain, DomainKind, Sub};

use crate::outcome::{Counts, MissionRun, Outcome, ReportedAbort, StopReason, TrackPoint};
use crate::output::CommandRow;
use crate::stack::Stack;

/// How often `cpt run` restarts a watchdog that died before it gives up
/// and stops the stack.
pub const MAX_WATCHDOG_RESTARTS: u32 = 3;

/// File name of the mission log in the output directory.
pub const MISSION_LOG: &str = "mission.mcap";

/// What `cpt run` was asked to do.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub config: PathBuf,
    pub scenario: PathBuf,
    pub seed: u64,
    pub warp: f64,
    pub sync: bool,
    /// The byte-level HIL (`--interface bytes`).
    pub bytes: bool,
    /// Faults it injects (`--byte-fault`).
    pub byte_faults: Vec<cpt_protocol::interface::ByteFault>,
    /// Its daemons record the ports' bytes (`--record-bytes`).
    pub record_bytes: bool,
    pub out: PathBuf,
    pub ipc_root: PathBuf,
    pub domain: Option<String>,
    /// How the mission is shown on stderr as it flies.
    pub progress: Progress,
}

/// How `cpt run` shows a mission as it flies, on stderr.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// Nothing (campaigns, soaks, `--quiet`).
    Quiet,
    /// One status line rewritten in place (`\r`) four times a second.
    Terminal,
    /// A plain line every [`STATUS_LINE_INTERVAL`] (a log file or a pipe
    /// gets no carriage returns).
    Lines,
}

/// How often [`Progress::Lines`] writes a line (wall time).
pub const STATUS_LINE_INTERVAL: Duration = Duration::from_secs(5);

/// One daemon's resident memory and open descriptors over a mission,
/// sampled from `/proc` every [`MEMORY_SAMPLE`] of wall time from
/// [`MEMORY_WARMUP`] on, and at the end: the first sample, the last and
/// the largest.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct DaemonMemory {
    pub process: &'static str,
    pub samples: u32,
    pub first_rss_kb: u64,
    pub last_rss_kb: u64,
    pub max_rss_kb: u64,
    pub first_fds: u64,
    pub last_fds: u64,
    pub max_fds: u64,
}

/// How often the launcher samples its daemons' memory (wall time).
pub const MEMORY_SAMPLE: Duration = Duration::from_secs(10);

/// When the first sample is taken (wall time after the stack starts):
/// past start-up, when a daemon has touched its buffers (the executive
/// grows by about 0.7 MB in its first seconds), so first-to-last shows
/// growth with the mission, not the warm-up. A mission shorter than this
/// has only its last sample.
pub const MEMORY_WARMUP: Duration = Duration::from_secs(60);

impl DaemonMemory {
    /// Take one sample of `pid` (nothing when it cannot be read: the
    /// process is gone).
    fn sample(&mut self, pid: u32) {
        let Some(rss_kb) = std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("VmRSS:"))
                    .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            })
        else {
            return;
        };
        let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")).map(|d| d.count() as u64) else {
            return;
        };
        if self.samples == 0 {
            (self.first_rss_kb, self.first_fds) = (rss_kb, fds);
        }
        self.samples += 1;
        (self.last_rss_kb, self.last_fds) = (rss_kb, fds);
        self.max_rss_kb = self.max_rss_kb.max(rss_kb);
        self.max_fds = self.max_fds.max(fds);
    }
}

/// The result of a HIL mission.
pub struct HilResult {
    pub run: MissionRun,
    pub abort_cause: Option<ReportedAbort>,
    pub stop_reason: StopReason,
    /// The simulated vehicle reported taking the safe action.
    pub safe_action: bool,
    /// Daemons that exited before the launcher stopped them.
    pub daemon_exits: u32,
    /// Times the watchdog was restarted after it died.
    pub watchdog_restarts: u32,
    /// Mission-log entries the executive dropped (queue full).
    pub log_dropped: u64,
    /// The mission log was closed by its writer and reads to its end.
    pub log_closed: bool,
    /// Each daemon's memory and descriptors over the mission.
    pub daemon_memory: Vec<DaemonMemory>,
    pub wall_s: f64,
    pub domain: Domain,
}

/// How long the launcher, its stack stopped, gives an observer still in the
/// domain (`cpt view`, `cpt top`) to let go of the stack's services before
/// it counts what is left. `cpt view` looks for the stack's nodes every
/// 250 ms and drops its node and subscriptions when none is alive; 5 s is
/// 20 of its looks, room for a view descheduled on a loaded 2-core
/// machine. An observer that keeps its ports longer is counted as leftovers
/// (as before).
pub const OBSERVER_RELEASE: Duration = Duration::from_secs(5);

/// How often the launcher looks again while it waits for observers.
const OBSERVER_POLL: Duration = Duration::from_millis(20);

/// Wait, at most [`OBSERVER_RELEASE`], while a node is still alive in the
/// stopped stack's domain and objects of the domain remain: returns as soon
/// as either is no longer so (at once without an observer).
fn release_observers(domain: &Domain) {
    let Ok(Some(cfg)) = domain.existing_config() else {
        return;
    };
    let deadline = Instant::now() + OBSERVER_RELEASE;
    while Instant::now() < deadline
        && !domain.leftovers().is_empty()
        && !ipc::alive_node_names(&cfg).is_empty()
    {
        std::thread::sleep(OBSERVER_POLL);
    }
}

/// Run one HIL mission.
pub fn run(
    opts: &RunOptions,
    mission: &MissionConfig,
    signals: &Signals,
) -> Result<HilResult, String> {
    let name = opts
        .domain
        .clone()
        .unwrap_or_else(|| format!("run-{}", std::process::id()));
    let domain = Domain::new(&name, DomainKind::Sim, &opts.ipc_root).map_err(|e| e.to_string())?;
    // A fresh salt for every run: nothing another user listed in /dev/shm
    // during an earlier run of this domain names an object of this one.
    domain.renew_salt().map_err(|e| e.to_string())?;
    let cfg = domain.config().map_err(|e| e.to_string())?;
    let epoch = daemon::monotonic_ns() ^ (u64::from(std::process::id()) << 40);
    std::fs::create_dir_all(&opts.out).map_err(|e| format!("{}: {e}", opts.out.display()))?;
    // A latch left from an earlier run of this domain name would abort at once.
    let latch = cpt_runtime::latch::default_path(&domain);
    if latch.exists() && opts.domain.is_none() {
        let _ = std::fs::remove_file(&latch);
        let _ = std::fs::remove_file(cpt_runtime::latch::reset_request_path(&latch));
    }

    // The byte-level HIL: the mission file gains an [interface] section
    // naming the ports the simulator serves (written beside the outputs;
    // the mission log embeds it).
    let hil = if opts.bytes {
        Some(ByteHil::prepare(opts, mission)?)
    } else {
        None
    };
    let config = hil
        .as_ref()
        .map_or(opts.config.clone(), |h| h.mission.clone());
    let common = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = vec![
            "--config".into(),
            config.display().to_string(),
            "--domain".into(),
            name.clone(),
            "--ipc-root".into(),
            opts.ipc_root.display().to_string(),
            "--epoch".into(),
            epoch.to_string(),
            // In --sync the world runs as fast as the stack answers, at
            // least real time: liveness budgets are those of real time.
            "--warp".into(),
            if opts.sync {
                "1".to_string()
            } else {
                opts.warp.to_string()
            },
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    if opts.progress != Progress::Quiet {
        eprintln!("  iceoryx2 domain {name} (watch it with: cpt top --domain {name})");
    }
    let mut children = Stack::new(&opts.out);
    let seed = opts.seed.to_string();
    let scenario = opts.scenario.display().to_string();
    let mut sim_args = vec!["--scenario", scenario.as_str(), "--seed", seed.as_str()];
    if opts.sync {
        sim_args.push("--sync");
    }
    let (listen, tty) = hil.as_ref().map_or((String::new(), String::new()), |h| {
        (h.frontseat.to_string(), h.tty.display().to_string())
    });
    let faults: Vec<String> = opts.byte_faults.iter().map(|f| f.to_string()).collect();
    if hil.is_some() {
        sim_args.extend([
            "--frontseat-listen",
            listen.as_str(),
            "--tty-link",
            tty.as_str(),
        ]);
        for f in &faults {
            sim_args.extend(["--byte-fault", f.as_str()]);
        }
    }
    children.spawn(Process::Watchdog, &common(&[]))?;
    children.spawn(Process::Sim, &common(&sim_args))?;
    let recording = |who: &str| {
        let path = opts
            .out
            .join(format!("bytes-{who}.mcap"))
            .display()
            .to_string();
        if opts.record_bytes && hil.is_some() {
            vec!["--record".to_string(), path]
        } else {
            Vec::new()
        }
    };
    let sensors_args = recording("sensors");
    let frontseat_args = recording("frontseat");
    fn as_strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    children.spawn(Process::Sensors, &common(&as_strs(&sensors_args)))?;
    if hil.is_some() {
        children.spawn(Process::Frontseat, &common(&as_strs(&frontseat_args)))?;
    }
    // The executive writes the mission log; the launcher gives it what
    // the executive itself must not know (scenario, seed) to embed.
    let log_path = opts.out.join(MISSION_LOG);
    let log = log_path.display().to_string();
    let attach = format!("{}={scenario}", cpt_missionlog::SCENARIO_ATTACHMENT);
    let meta_seed = format!("seed={seed}");
    let meta_scenario = format!("scenario={scenario}");
    let mode = format!(
        "launcher={}",
        if opts.sync {
            "cpt run --sync"
        } else {
            "cpt run"
        }
    );
    // A synchronous run has no deadline: the log applies back-pressure
    // and loses nothing. In real time the executive never waits; its queue
    // (missionlog::QUEUE_CAPACITY entries) holds about 7 s of a 30x run.
    let overflow = if opts.sync { "wait" } else { "drop" };
    let exec_args = [
        "--log-overflow",
        overflow,
        "--log",
        log.as_str(),
        "--log-attach",
        attach.as_str(),
        "--log-meta",
        meta_seed.as_str(),
        "--log-meta",
        meta_scenario.as_str(),
        "--log-meta",
        mode.as_str(),
    ];
    children.spawn(Process::Executive, &common(&exec_args))?;

    // The launcher's own node: an observer, not a process of the stack.
    let observer = ipc::node_named(&cfg, "cpt-run").map_err(|e| e.to_string())?;
    let open_err = |e: ipc::IpcError| e.to_string();
    let mut truth: Sub<wire::Truth> =
        Sub::observer(&observer, &services::TRUTH, epoch).map_err(open_err)?;
    let mut status: Sub<wire::StatusMsg> =
        Sub::observer(&observer, &services::STATUS, epoch).map_err(open_err)?;
    let mut aborts: Sub<wire::AbortMsg> =
        Sub::observer(&observer, &services::ABORT, epoch).map_err(open_err)?;
    let mut commands: Sub<wire::CommandMsg> =
        Sub::observer(&observer, &services::COMMAND, epoch).map_err(open_err)?;
    let mut clock: Sub<wire::SimClock> =
        Sub::observer(&observer, &services::SIM_CLOCK, epoch).map_err(open_err)?;
    // The source-likelihood map's grid as of the declaration: whether the
    // true source lay in its 95 % region (the campaign's figure, at the
    // grid's resolution).
    let mut map_grid: Sub<wire::MapGridMsg> =
        Sub::observer(&observer, &services::MAP, epoch).map_err(open_err)?;
    let mut declaration_grid: Option<Box<wire::MapGridMsg>> = None;
    let mut declared_t: Option<u64> = None;

    let wall = Instant::now();
    let mut run = MissionRun::empty(opts.seed);
    // The geometry cpt-sim flies for this seed (the evaluator's view; the
    // daemon reads the same file). A file it cannot read stops cpt-sim
    // with its own error.
    run.geometry = cpt_simulator::Scenario::load_for(&opts.scenario, mission)
        .ok()
        .map(|s| cpt_simulator::Geometry::of(&s.for_seed(opts.seed, &mission.oparea), mission));
    let mut st = wire::StatusMsg::default();
    let mut abort_cause: Option<ReportedAbort> = None;
    // commands.csv as the commands come: a long mission's are not kept.
    let mut cmd_log = crate::output::CommandsCsv::create(&opts.out.join("commands.csv"))?;
    let mut behavior = Behavior::GoToStart;
    let mut last_detections = 0u64;
    let mut last_pos = None::<V2>;
    let mut t_now = 0u64;
    let mut last_line = Instant::now();
    let mut abort_seen_at: Option<Instant> = None;
    let mut planner_abort_at: Option<Instant> = None;
    let mut safe_action = false;
    let mut child_exit_at: Option<Instant> = None;
    let mut daemon_exits = 0u32;
    let mut watchdog_restarts = 0u32;
    let mut finished = false;
    // A backstop in wall time: the mission's time limit at the warp factor,
    // with room for start-up and a slow machine.
    let wall_limit =
        Duration::from_secs_f64(mission.mission.time_limit_s / opts.warp.max(0.01) * 2.0 + 60.0);
    let stop_reason;
    let mut memory: Vec<DaemonMemory> = Process::ALL
        .iter()
        .map(|p| DaemonMemory {
            process: p.name(),
            ..DaemonMemory::default()
        })
        .collect();
    let mut next_memory_sample = Instant::now() + MEMORY_WARMUP;
    loop {
        std::thread::sleep(Duration::from_millis(2));
        if Instant::now() >= next_memory_sample {
            next_memory_sample += MEMORY_SAMPLE;
            for (p, pid) in children.pids() {
                memory[p as usize].sample(pid);
            }
        }
        while let Some(m) = truth.take() {
            let p = V2::new(m.x_m, m.y_m);
            if let Some(q) = last_pos {
                run.path_length_m += (p - q).norm();
            }
            last_pos = Some(p);
            run.source = V2::new(m.source_x_m, m.source_y_m);
            // Every true source (none carried: the first, alone).
            run.sources.clear();
            run.sources
                .extend(m.sources().iter().map(|&[x, y]| V2::new(x, y)));
            if run.sources.is_empty() {
                run.sources.push(run.source);
            }
            run.flow_axis = V2::new(m.flow_e, m.flow_n);
            if behavior == Behavior::FlyBy {
                let d = (p - run.source).norm();
                run.flyby_closest_m = Some(run.flyby_closest_m.map_or(d, |c: f64| c.min(d)));
            }
            safe_action |= m.safe_action;
            t_now = m.header.t_ns;
            if run
                .track
                .last()
                .is_none_or(|tp| t_now >= tp.t.0 + 100_000_000)
            {
                run.track.push(TrackPoint {
                    t: Nanos(t_now),
                    x_m: p.x,
                    y_m: p.y,
                    behavior,
                });
            }
        }
        while let Some(m) = status.take() {
            let dt = Nanos(m.header.t_ns)
                .saturating_sub(Nanos(st.header.t_ns))
                .as_secs_f64();
            run.time_in_s[behavior as usize] += dt;
            if m.detections > last_detections {
                run.time_to_first_detection_s
                    .get_or_insert(Nanos(m.header.t_ns).as_secs_f64());
                if let Some(p) = last_pos {
                    run.detections.push(p);
                }
                last_detections = m.detections;
            }
            // Every declaration, once, as the status first carries it.
            for d in m.declarations().skip(run.declarations.len()) {
                run.declarations.push(cpt_planner::Declared {
                    at: V2::new(d.x_m, d.y_m),
                    t: Nanos(d.t_ns),
                    region_m2: d.region_m2,
                    low_confidence: d.low_confidence,
                    confidence: d.confidence,
                });
            }
            if m.declared && run.declared.is_none() {
                declared_t = Some(m.header.t_ns);
                run.declared = Some(V2::new(m.declared_x_m, m.declared_y_m));
                run.time_to_declare_s = Some(Nanos(m.header.t_ns).as_secs_f64());
                run.path_to_declare_m = Some(run.path_length_m);
                run.low_confidence = m.declared_low_confidence;
                run.map_region_m2 = m.map_valid.then_some(m.map_region_m2);
            }
            match Behavior::try_from(m.behavior) {
                Ok(b) => behavior = b,
                // Not guessed: the behavior stays what it was, and says so.
                Err(e) => eprintln!("\nwarning: status from cpt-executive: {e}"),
            }
            st = m;
            run.samples += 1;
        }
        while let Some(m) = commands.take() {
            cmd_log.push(&command_row(&m));
        }
        while let Some(a) = aborts.take() {
            if a.latched && abort_cause.is_none() {
                abort_cause = Some(ReportedAbort::from_wire(a.cause));
                abort_seen_at = Some(Instant::now());
            }
        }
        while let Some(c) = clock.take() {
            finished |= c.finished;
        }
        while let Some(g) = map_grid.take() {
            // The grids up to the declaration (the last is its estimate's).
            if declared_t.is_none_or(|t| g.header.t_ns <= t) {
                declaration_grid = Some(Box::new(g));
            }
        }
        let line_interval = match opts.progress {
            Progress::Terminal => Some(Duration::from_millis(250)),
            Progress::Lines => Some(STATUS_LINE_INTERVAL),
            Progress::Quiet => None,
        };
        if line_interval.is_some_and(|i| last_line.elapsed() > i) {
            last_line = Instant::now();
            let p = last_pos.unwrap_or_default();
            let (start, end) = match opts.progress {
                Progress::Terminal => ("\r", "   "),
                _ => ("", "\n"),
            };
            eprint!(
                "{start}  t {:6.0} s  {:<11} ({:7.1}, {:6.1}) m  detections {:5}  list {:2}{}{}{end}",
                Nanos(t_now).as_secs_f64(),
                behavior.name(),
                p.x,
                p.y,
                st.detections,
                st.list_len,
                if st.declared { "  DECLARED" } else { "" },
                abort_cause.map_or(String::new(), |c| format!("  ABORT {c}"))
            );
            let _ = std::io::stderr().flush();
        }
        if behavior == Behavior::Complete {
            stop_reason = StopReason::Complete;
            break;
        }
        // After an abort, keep watching for a moment: the vehicle's safe
        // action (and, when the planner's own Cage aborted first, the
        // watchdog's abort) should show.
        if abort_seen_at.is_some_and(|t| t.elapsed() > Duration::from_millis(500)) {
            stop_reason = StopReason::Aborted;
            break;
        }
        if behavior == Behavior::Aborted {
            let since = *planner_abort_at.get_or_insert_with(Instant::now);
            if abort_seen_at.is_none() && since.elapsed() > Duration::from_secs(2) {
                stop_reason = StopReason::PlannerCageAbort;
                break;
            }
        }
        if finished {
            stop_reason = StopReason::TimeLimit;
            break;
        }
        if signals.stop_requested() {
            stop_reason = StopReason::Interrupted;
            break;
        }
        if !opts.sync && wall.elapsed() > wall_limit {
            stop_reason = StopReason::WallTimeLimit;
            break;
        }
        // A daemon that died is the watchdog's business: give it a moment
        // to abort (and the vehicle to take the safe action) before the
        // stack is stopped.
        if let Some((p, status)) = children.exited() {
            daemon_exits += 1;
            eprintln!(
                "\nerror: {} exited ({status}); see {}/{}.log",
                p.name(),
                opts.out.display(),
                p.name()
            );
            // A dead watchdog is restarted (it restores a persisted latch);
            // the vehicle side and the executive are in their safe action
            // from WATCHDOG_SILENCE after its last heartbeat until it is
            // back. Any other daemon: the watchdog aborts, the stack stops.
            let restarted = p == Process::Watchdog
                && watchdog_restarts < MAX_WATCHDOG_RESTARTS
                && match children.restart(p) {
                    Ok(n) => {
                        watchdog_restarts = n;
                        eprintln!("  cpt-watchdog restarted ({n} of {MAX_WATCHDOG_RESTARTS})");
                        true
                    }
                    Err(e) => {
                        eprintln!("error: cannot restart cpt-watchdog: {e}");
                        false
                    }
                };
            if !restarted {
                child_exit_at.get_or_insert_with(Instant::now);
            }
        }
        if child_exit_at.is_some_and(|t| t.elapsed() > Duration::from_secs(3)) {
            stop_reason = StopReason::ChildExited;
            break;
        }
    }
    if opts.progress == Progress::Terminal {
        eprintln!();
    }
    // Drain what is in flight, then stop the stack.
    while let Some(m) = commands.take() {
        cmd_log.push(&command_row(&m));
    }
    while let Some(g) = map_grid.take() {
        if declared_t.is_none_or(|t| g.header.t_ns <= t) {
            declaration_grid = Some(Box::new(g));
        }
    }
    if let (Some(g), Some(_)) = (&declaration_grid, run.declared) {
        run.source_in_map_region = Some(cpt_missionlog::grid_region_contains(
            g,
            run.source.x,
            run.source.y,
        ));
    }
    drop((truth, status, aborts, commands, clock, map_grid));
    drop(observer);
    // The last sample, at the mission's end.
    for (p, pid) in children.pids() {
        memory[p as usize].sample(pid);
    }
    children.stop(Duration::from_secs(5));
    let _ = domain.clean_dead_nodes();

    if let Err(e) = cmd_log.finish() {
        eprintln!("error: {e}");
    }
    // What the executive's log says of itself once it is closed.
    let mission_log = cpt_missionlog::read(&log_path);
    let (log_dropped, log_closed) = match &mission_log {
        Ok(l) => (l.dropped, l.closed && l.truncated.is_none()),
        Err(e) => {
            eprintln!("error: mission log: {e}");
            (0, false)
        }
    };
    // The daemons' log lines as foxglove.Log, for Foxglove's Log panel
    // beside the mission log, on its time axis.
    let wall_map = mission_log
        .as_ref()
        .ok()
        .and_then(cpt_missionlog::reader::WallMap::of);
    drop(mission_log);
    let sources: Vec<(&str, PathBuf)> = Process::ALL
        .iter()
        .map(|p| (p.name(), opts.out.join(format!("{}.log", p.name()))))
        .collect();
    let daemon_log = opts.out.join(cpt_missionlog::daemonlog::DAEMON_LOG);
    if let Err(e) = cpt_missionlog::daemonlog::write(&daemon_log, &sources, wall_map.as_ref()) {
        eprintln!("warning: {e}");
    }
    release_observers(&domain);
    run.duration_s = Nanos(t_now).as_secs_f64();
    run.counts = Counts {
        detections: st.detections,
        track_outs: u64::from(st.track_outs),
        reacquires: u64::from(st.reacquires),
        find_reentries: u64::from(st.find_entries.saturating_sub(1)),
        declaration_points: u64::from(st.declaration_points),
        cage_overrides: u64::from(st.cage_overrides),
        cage_aborts: u64::from(abort_cause == Some(ReportedAbort::Cause(AbortCode::Cage))),
        ..Counts::default()
    };
    run.outcome = if abort_cause.is_some() || behavior == Behavior::Aborted {
        Outcome::Aborted
    } else if run.declared.is_some() {
        Outcome::Declared
    } else if matches!(
        stop_reason,
        StopReason::Interrupted | StopReason::ChildExited
    ) {
        Outcome::Stopped
    } else {
        Outcome::Timeout
    };
    Ok(HilResult {
        run,
        abort_cause,
        stop_reason,
        safe_action,
        daemon_exits,
        watchdog_restarts,
        log_dropped,
        log_closed,
        daemon_memory: memory.into_iter().filter(|m| m.samples > 0).collect(),
        wall_s: wall.elapsed().as_secs_f64(),
        domain,
    })
}

fn command_row(m: &wire::CommandMsg) -> CommandRow {
    CommandRow {
        t_ns: m.header.t_ns,
        heading_deg: m.heading_deg,
        speed_mps: m.speed_mps,
        sample_seq: m.sample_seq,
    }
}

/// The byte-level HIL's ports and the mission file that names them.
struct ByteHil {
    /// The mission file with the [interface] section.
    mission: PathBuf,
    /// Where cpt-sim's emulated front seat listens.
    frontseat: std::net::SocketAddr,
    /// Where cpt-sim links the fluorometer's pty.
    tty: PathBuf,
}

impl ByteHil {
    fn prepare(opts: &RunOptions, mission: &MissionConfig) -> Result<ByteHil, String> {
        if mission.interface.is_some() {
            return Err(format!(
                "{}: --interface bytes writes its own [interface]; remove the file's",
                opts.config.display()
            ));
        }
        let dir = opts.out.join("hil-bytes");
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        // Free loopback ports, chosen now (a port taken in between makes
        // the simulator's bind fail at start-up, named).
        let tcp = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(|e| format!("a free TCP port: {e}"))?;
        let udp = std::net::UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .map_err(|e| format!("a free UDP port: {e}"))?;
        let tty = dir.join("fluorometer.tty");
        // The altitude the front seat is asked to hold when the planner
        // asks for none: the one the scenario's vehicle holds on the
        // iceoryx2 path (a scenario cpt-sim cannot read stops it, named).
        let altitude_m = cpt_simulator::Scenario::load_for(&opts.scenario, mission)
            .map_or(2.0, |s| {
                s.for_seed(opts.seed, &mission.oparea).vehicle.altitude_m
            });
        let text = std::fs::read_to_string(&opts.config)
            .map_err(|e| format!("{}: {e}", opts.config.display()))?;
        let section = crate::bytelink::byte_hil_interface(tcp, udp, &tty, altitude_m);
        let path = dir.join("mission.toml");
        std::fs::write(&path, text + &section).map_err(|e| format!("{}: {e}", path.display()))?;
        MissionConfig::load(&path).map_err(|e| format!("the byte-HIL mission file: {e}"))?;
        Ok(ByteHil {
            mission: path,
            frontseat: tcp,
            tty,
        })
    }
}
