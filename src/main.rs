//! `cpt`: the operator's tool.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::time::Instant;

use clap::{Parser, Subcommand};
use cpt::campaign;
use cpt::lockstep::{self, Outcome, Record};
use cpt::logtools;
use cpt::plot;
use cpt::report::Summary;
use cpt::run;
use cpt_executive::missionlog::{self, LogMeta, LogWriter, Overflow};
use cpt_executive::planner::geometry::Rect;
use cpt_executive::scripted::{CorridorPlume, EventTally, ScriptedMission};
use cpt_executive::{Behavior, V2};
use cpt_protocol::geo::format_dm;
use cpt_protocol::{MissionConfig, Nanos};
use cpt_simulator::isa::Isa;
use cpt_simulator::Scenario;

/// Exit status for a mission file that was read but is not acceptable.
const EXIT_INVALID: u8 = 2;

#[derive(Parser)]
#[command(
    name = "cpt",
    version,
    about = "Chemical plume tracing mission executive: operator tool"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Validate a mission file without starting anything.
    Check {
        /// Mission file (TOML).
        file: PathBuf,
    },
    /// Run one simulated mission, planner and world lockstep in one process,
    /// as fast as the machine allows; writes summary.json, trajectory.png,
    /// commands.csv and the mission log mission.mcap.
    Sim {
        #[arg(long, default_value = "config/mission.toml")]
        config: PathBuf,
        /// Scenario file layered over the mission (flow, plume, instruments).
        #[arg(long, default_value = "config/scenarios/default.toml")]
        scenario: PathBuf,
        /// World seed (default: the scenario's, else 1).
        #[arg(long)]
        seed: Option<u64>,
        /// Output directory.
        #[arg(long, default_value = "out/sim")]
        out: PathBuf,
        /// Simulator kernels: auto (the best this CPU runs), portable,
        /// avx2 or avx512. Results are identical whatever the choice.
        #[arg(long, default_value = "auto")]
        kernels: String,
    },
    /// The HIL mission: start the four daemons (cpt-sim, cpt-sensors,
    /// cpt-executive, cpt-watchdog) over iceoryx2, show a live status line,
    /// stop them at the end; writes summary.json, trajectory.png, commands.csv
    /// and the mission log mission.mcap.
    Run {
        #[arg(long, default_value = "config/mission.toml")]
        config: PathBuf,
        #[arg(long, default_value = "config/scenarios/default.toml")]
        scenario: PathBuf,
        /// World seed (default: the scenario's, else 1).
        #[arg(long)]
        seed: Option<u64>,
        /// Time-warp factor: simulated seconds per wall second.
        #[arg(long, default_value_t = 30.0)]
        speed: f64,
        /// The simulator waits for each sample's command (deterministic,
        /// identical to `cpt sim`), running as fast as the stack answers.
        #[arg(long)]
        sync: bool,
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// iceoryx2 domain name (default: run-<pid>, unique per run).
        #[arg(long)]
        domain: Option<String>,
        #[arg(long, default_value = cpt_protocol::ipc::DEFAULT_IPC_ROOT, env = "CPT_IPC_ROOT")]
        ipc_root: PathBuf,
    },
    /// Show or clear the watchdog's latched abort of a domain.
    Abort {
        /// iceoryx2 domain name.
        #[arg(long, default_value = "cpt")]
        domain: String,
        #[arg(long, default_value = cpt_protocol::ipc::DEFAULT_IPC_ROOT, env = "CPT_IPC_ROOT")]
        ipc_root: PathBuf,
        /// The domain drives a real vehicle.
        #[arg(long)]
        vehicle: bool,
        /// Clear the latch (operator action).
        #[arg(long)]
        reset: bool,
        /// The watchdog's latch file, when not the domain's default.
        #[arg(long)]
        latch_file: Option<PathBuf>,
    },
    /// Measure IPC latency (iceoryx2 poll/event against UDP loopback), the
    /// executive's reaction and end-to-end latency through the real stack,
    /// and a fixed-rate loop's lateness; writes latency.json.
    Latency {
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Seconds per measurement.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Add a CPU hog on every core for the duration.
        #[arg(long)]
        load: bool,
        /// Run the stack's executive with `--spin-us N` (busy-poll for the
        /// sample from N us before it is due; 0: event wake-up only).
        #[arg(long, default_value_t = 1000)]
        executive_spin_us: u64,
        /// SCHED_FIFO priority (1-99) for the measuring thread, its peers
        /// and the stack's daemons (with mlockall); falls back with a
        /// warning where not permitted.
        #[arg(long)]
        rt_priority: Option<u8>,
        #[arg(long, default_value = "out/latency")]
        out: PathBuf,
        #[arg(long, default_value = cpt_protocol::ipc::DEFAULT_IPC_ROOT, env = "CPT_IPC_ROOT")]
        ipc_root: PathBuf,
    },
    /// Live view of a running stack: every process's loop statistics and
    /// the stream rates.
    Top {
        /// iceoryx2 domain name of the stack (cpt run prints it at start:
        /// run-<pid>, or the --domain it was given).
        #[arg(long, default_value = "cpt")]
        domain: String,
        #[arg(long, default_value = cpt_protocol::ipc::DEFAULT_IPC_ROOT, env = "CPT_IPC_ROOT")]
        ipc_root: PathBuf,
        #[arg(long)]
        vehicle: bool,
        /// Stop after this many seconds (0: until Ctrl-C).
        #[arg(long, default_value_t = 0.0)]
        seconds: f64,
    },
    /// (internal) the consumer side of `cpt latency`.
    #[command(hide = true)]
    LatencyPeer {
        #[arg(long)]
        mode: String,
        #[arg(long)]
        domain: String,
        #[arg(long, default_value_t = 0)]
        port: u16,
        #[arg(long)]
        count: u64,
        /// Give up this many seconds after starting.
        #[arg(long, default_value_t = 660.0)]
        timeout_s: f64,
        #[arg(long)]
        rt_priority: Option<u8>,
        #[arg(long, default_value = cpt_protocol::ipc::DEFAULT_IPC_ROOT)]
        ipc_root: PathBuf,
    },
    /// Monte Carlo campaign: N seeded lockstep missions per scenario on J
    /// threads; writes bench.json and runs.csv.
    Bench(BenchArgs),
    /// Re-run the planner on a mission log's samples and compare its
    /// commands with the recorded ones, bit for bit (exit 0: identical,
    /// 1: the first divergence, 2: the log cannot be replayed).
    Replay {
        /// Mission log (mission.mcap from cpt run or cpt sim).
        log: PathBuf,
    },
    /// Redraw trajectory.png from a mission log.
    Plot {
        log: PathBuf,
        /// Output file (default: trajectory.png beside the log).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Read a mission log.
    Log {
        #[command(subcommand)]
        command: LogCmd,
    },
    /// Fly the planner against a scripted corridor plume with a kinematic
    /// vehicle and report what it did.
    Demo {
        #[arg(long, default_value = "config/mission.toml")]
        config: PathBuf,
        /// Seed of the corridor's dropouts.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Flow direction (compass degrees, toward).
        #[arg(long, default_value_t = 135.0)]
        flow_deg: f64,
        /// Write the trajectory as CSV here.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum LogCmd {
    /// Print what the mission did: behaviors, detections, declaration,
    /// aborts, loop statistics, and whether the log was closed.
    Summary { log: PathBuf },
}

/// `cpt bench`.
#[derive(clap::Args)]
struct BenchArgs {
    #[arg(long, default_value = "config/mission.toml")]
    config: PathBuf,
    /// Scenario files (one or more).
    #[arg(long, num_args = 1.., required = true)]
    scenario: Vec<PathBuf>,
    /// Missions per scenario.
    #[arg(long, default_value_t = 100)]
    runs: u64,
    /// First seed; mission i of each scenario uses seed + i.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// A declaration within this distance of the true source is a success.
    #[arg(long, default_value_t = 10.0)]
    success_radius_m: f64,
    #[arg(long, default_value = "out/bench")]
    out: PathBuf,
    /// Run the missions through the real four-process stack, one after
    /// the other (the HIL bench), instead of in-process.
    #[arg(long)]
    hil: bool,
    /// HIL time-warp factor.
    #[arg(long, default_value_t = 30.0)]
    speed: f64,
    /// HIL: the simulator waits for each command (deterministic, as fast
    /// as the stack answers).
    #[arg(long)]
    sync: bool,
    /// Simulator kernels of the in-process missions: auto (the best this
    /// CPU runs), portable, avx2 or avx512. Results are identical.
    #[arg(long, default_value = "auto")]
    kernels: String,
}

fn main() -> ExitCode {
    // A closed stdout (`cpt sim | head`) ends the program quietly, as for
    // any Unix filter, instead of a panic in println!.
    // SAFETY: setting a signal disposition to SIG_DFL at start-up, before
    // any thread exists, has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match cli.command {
        Cmd::Check { file } => check(&file),
        Cmd::Sim {
            config,
            scenario,
            seed,
            out,
            kernels,
        } => sim(&config, &scenario, seed, &out, &kernels),
        Cmd::Run {
            config,
            scenario,
            seed,
            speed,
            sync,
            out,
            domain,
            ipc_root,
        } => hil(config, scenario, seed, speed, sync, out, domain, ipc_root),
        Cmd::Abort {
            domain,
            ipc_root,
            vehicle,
            reset,
            latch_file,
        } => abort(&domain, &ipc_root, vehicle, reset, latch_file),
        Cmd::Latency {
            rate,
            seconds,
            load,
            executive_spin_us,
            rt_priority,
            out,
            ipc_root,
        } => latency_cmd(
            rate,
            seconds,
            load,
            (executive_spin_us, rt_priority),
            &out,
            &ipc_root,
        ),
        Cmd::Top {
            domain,
            ipc_root,
            vehicle,
            seconds,
        } => match cpt::top::run(&domain, &ipc_root, vehicle, seconds, 0) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Cmd::LatencyPeer {
            mode,
            domain,
            port,
            count,
            timeout_s,
            rt_priority,
            ipc_root,
        } => match cpt::latency::peer(
            &mode,
            &domain,
            &ipc_root,
            port,
            (count, timeout_s),
            rt_priority,
        ) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Cmd::Bench(args) => bench(&args),
        Cmd::Replay { log } => replay(&log),
        Cmd::Plot { log, out } => plot_log(&log, out.as_deref()),
        Cmd::Log {
            command: LogCmd::Summary { log },
        } => log_summary(&log),
        Cmd::Demo {
            config,
            seed,
            flow_deg,
            csv,
        } => demo(&config, seed, flow_deg, csv.as_deref()),
    }
}

fn load(path: &Path) -> Result<MissionConfig, ExitCode> {
    MissionConfig::load(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(EXIT_INVALID)
    })
}

fn read_log(path: &Path) -> Result<missionlog::MissionLog, ExitCode> {
    missionlog::read(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(EXIT_INVALID)
    })
}

fn replay(path: &Path) -> ExitCode {
    let log = match read_log(path) {
        Ok(l) => l,
        Err(code) => return code,
    };
    match logtools::replay(&log) {
        Ok(r) => match r.divergence {
            None => {
                println!("identical ({} commands)", r.compared);
                ExitCode::SUCCESS
            }
            Some(d) => {
                println!(
                    "DIVERGED at sample {} (seq {}, t {:.3} s) after {} identical commands: {}",
                    d.index,
                    d.sample_seq,
                    Nanos(d.t_ns).as_secs_f64(),
                    r.compared,
                    d.what
                );
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_INVALID)
        }
    }
}

fn log_summary(path: &Path) -> ExitCode {
    match read_log(path) {
        Ok(log) => {
            print!("{}", logtools::summary(&log));
            ExitCode::SUCCESS
        }
        Err(code) => code,
    }
}

fn plot_log(path: &Path, out: Option<&Path>) -> ExitCode {
    let log = match read_log(path) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let mission = match log.mission() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let run = logtools::run_from_log(&log, &mission);
    let out = out.map_or_else(|| path.with_file_name("trajectory.png"), Path::to_path_buf);
    let title = format!(
        "{} / {} seed {}: {} (from the log, navigated track)",
        mission.mission.name,
        log.facts
            .get("scenario")
            .and_then(|s| Path::new(s).file_stem())
            .map_or(String::from("vehicle"), |s| s
                .to_string_lossy()
                .into_owned()),
        log.facts.get("seed").map_or("?", String::as_str),
        run.outcome.name()
    );
    match plot::trajectory(&run, &mission.oparea, &title, &out) {
        Ok(()) => {
            println!("wrote {}", out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn check(file: &Path) -> ExitCode {
    match load(file) {
        Ok(cfg) => {
            println!("ok: {}: {}", file.display(), cfg.summary());
            ExitCode::SUCCESS
        }
        Err(code) => code,
    }
}

fn sim(
    config: &Path,
    scenario_path: &Path,
    seed: Option<u64>,
    out: &Path,
    kernels: &str,
) -> ExitCode {
    let isa = match kernels_arg(kernels) {
        Ok(i) => i,
        Err(code) => return code,
    };
    let cfg = match load(config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let scenario = match Scenario::load_for(scenario_path, &cfg) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let seed = seed.or(scenario.seed).unwrap_or(1);
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!(
            "error: {}: cannot create the output directory: {e}",
            out.display()
        );
        return ExitCode::FAILURE;
    }
    let wall = Instant::now();
    let record = Record {
        trajectory: true,
        ..Record::default()
    };
    let record = Record {
        stream: true,
        kernels: Some(isa),
        ..record
    };
    let log_path = out.join(run::MISSION_LOG);
    let log = match sim_log(&log_path, config, scenario_path, seed, isa) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let run = match lockstep::run_logged(&cfg, &scenario, seed, record, Some(&log)) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    if let Err(e) = log.finish() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let summary = Summary::new(
        &run,
        &cfg.frame(),
        &cfg.mission.name,
        &scenario_path.display().to_string(),
        wall_s,
    );
    summary.print();
    let commands: Vec<(u64, f64, f64, u64)> = run
        .stream
        .iter()
        .map(|(s, c)| (s.t_ns, c.heading_deg, c.speed_mps, s.seq))
        .collect();
    if let Err(e) = write_outputs(out, &summary, &run, &cfg, scenario_path, seed, &commands) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    if !plot::fonts_available() {
        eprintln!("warning: no DejaVu/Liberation font found: trajectory.png has no labels (install fonts-dejavu-core)");
    }
    println!(
        "  wrote {}/summary.json, trajectory.png, commands.csv and mission.mcap (simulator kernels: {})",
        out.display(),
        isa.name()
    );
    if run.outcome == Outcome::Declared {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// The mission log of a lockstep run, with the mission file, the scenario
/// and the seed embedded.
fn sim_log(
    path: &Path,
    config: &Path,
    scenario: &Path,
    seed: u64,
    kernels: Isa,
) -> Result<LogWriter, String> {
    let read =
        |p: &Path| std::fs::read(p).map_err(|e| format!("{}: cannot read: {e}", p.display()));
    let meta = LogMeta::default()
        .fact("mode", "sim")
        .fact("launcher", "cpt sim")
        .fact("seed", seed)
        .fact("simulator_kernels", kernels.name())
        .fact("scenario", scenario.display())
        .fact("mission_file", config.display())
        .attach(
            missionlog::MISSION_ATTACHMENT,
            "application/toml",
            read(config)?,
        )
        .attach(
            missionlog::SCENARIO_ATTACHMENT,
            "application/toml",
            read(scenario)?,
        );
    LogWriter::create(path, &meta, Overflow::Wait).map_err(|e| e.to_string())
}

#[allow(clippy::too_many_arguments)]
fn hil(
    config: PathBuf,
    scenario_path: PathBuf,
    seed: Option<u64>,
    speed: f64,
    sync: bool,
    out: PathBuf,
    domain: Option<String>,
    ipc_root: PathBuf,
) -> ExitCode {
    let cfg = match load(&config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let scenario = match Scenario::load_for(&scenario_path, &cfg) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    if !(speed.is_finite() && speed > 0.0) {
        eprintln!("error: --speed ({speed}) must be a positive time-warp factor");
        return ExitCode::from(EXIT_INVALID);
    }
    let seed = seed.or(scenario.seed).unwrap_or(1);
    let signals = match cpt_protocol::daemon::Signals::install() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: signal handlers: {e}");
            return ExitCode::FAILURE;
        }
    };
    let own_domain = domain.is_none();
    let opts = run::RunOptions {
        config,
        scenario: scenario_path.clone(),
        seed,
        warp: speed,
        sync,
        out: out.clone(),
        ipc_root,
        domain,
        quiet: false,
    };
    println!(
        "cpt run: mission {:?}, scenario {}, seed {seed}, {}",
        cfg.mission.name,
        scenario_path.display(),
        if sync {
            "synchronous".to_string()
        } else {
            format!("{speed}x real time")
        }
    );
    let res = match run::run(&opts, &cfg, &signals) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut summary = Summary::new(
        &res.run,
        &cfg.frame(),
        &cfg.mission.name,
        &scenario_path.display().to_string(),
        res.wall_s,
    );
    summary.abort_cause = res.abort_cause.map(str::to_string);
    summary.stop_reason = Some(res.stop_reason.to_string());
    summary.vehicle_safe_action = Some(res.safe_action);
    summary.print();
    if let Some(c) = res.abort_cause {
        println!("  ABORTED by the watchdog: {c}");
    }
    let leftovers = res.domain.leftovers();
    if !leftovers.is_empty() {
        eprintln!(
            "warning: {} iceoryx2 objects left in domain {}",
            leftovers.len(),
            res.domain.name
        );
    } else if own_domain {
        // The run's own domain, every process gone: remove iceoryx2's node
        // counter too (16 bytes per run would pile up over campaigns).
        res.domain.purge();
    }
    let written = write_outputs(
        &out,
        &summary,
        &res.run,
        &cfg,
        &scenario_path,
        seed,
        &res.commands,
    );
    if let Err(e) = written {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    println!(
        "  wrote {}/summary.json, trajectory.png, commands.csv, mission.mcap and the daemons' logs",
        out.display()
    );
    if res.run.outcome == Outcome::Declared {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn write_outputs(
    out: &Path,
    summary: &Summary,
    run: &lockstep::MissionRun,
    cfg: &MissionConfig,
    scenario_path: &Path,
    seed: u64,
    commands: &[(u64, f64, f64, u64)],
) -> Result<(), String> {
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(summary).unwrap_or_default();
    std::fs::write(&json, text + "\n")
        .map_err(|e| format!("{}: cannot write: {e}", json.display()))?;
    let title = format!(
        "{} / {} seed {}: {}",
        cfg.mission.name,
        scenario_path
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned()),
        seed,
        run.outcome.name()
    );
    plot::trajectory(run, &cfg.oparea, &title, &out.join("trajectory.png"))
        .map_err(|e| e.to_string())?;
    let csv = out.join("commands.csv");
    std::fs::write(&csv, commands_csv(commands))
        .map_err(|e| format!("{}: cannot write: {e}", csv.display()))
}

/// One row per command: the sample it answers (seq 0: a safe command sent
/// with no sample to answer), its time and the exact bits of heading and
/// speed.
pub fn commands_csv(commands: &[(u64, f64, f64, u64)]) -> String {
    let mut s = String::from("sample_seq,t_ns,heading_deg,speed_mps,heading_bits,speed_bits\n");
    for (t, h, v, seq) in commands {
        s.push_str(&format!(
            "{seq},{t},{h},{v},{:016x},{:016x}\n",
            h.to_bits(),
            v.to_bits()
        ));
    }
    s
}

fn abort(
    domain: &str,
    ipc_root: &Path,
    vehicle: bool,
    reset: bool,
    latch_file: Option<PathBuf>,
) -> ExitCode {
    let kind = if vehicle {
        cpt_protocol::ipc::DomainKind::Vehicle
    } else {
        cpt_protocol::ipc::DomainKind::Sim
    };
    let d = match cpt_protocol::ipc::Domain::new(domain, kind, ipc_root) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let latch =
        latch_file.unwrap_or_else(|| cpt_executive::watchdog_daemon::default_latch_file(&d));
    match cpt_executive::watchdog_daemon::read_latch(&latch) {
        None => {
            println!("domain {domain}: no abort latched ({})", latch.display());
            ExitCode::SUCCESS
        }
        Some(code) if reset => match std::fs::remove_file(&latch) {
            Ok(()) => {
                println!(
                    "domain {domain}: abort ({}) cleared; a running watchdog resets within 0.5 s",
                    cpt_executive::watchdog::AbortCause::name_of_code(code)
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {}: {e}", latch.display());
                ExitCode::FAILURE
            }
        },
        Some(code) => {
            println!(
                "domain {domain}: ABORT latched, cause {} ({}); clear with --reset",
                cpt_executive::watchdog::AbortCause::name_of_code(code),
                latch.display()
            );
            ExitCode::from(1)
        }
    }
}

#[allow(clippy::too_many_arguments)]
/// `--kernels`: auto is the best variant this CPU runs.
fn kernels_arg(name: &str) -> Result<Isa, ExitCode> {
    if name == "auto" {
        return Ok(Isa::detect());
    }
    Isa::by_name(name).map_err(|e| {
        eprintln!("error: --kernels: {e}");
        ExitCode::from(EXIT_INVALID)
    })
}

fn bench(a: &BenchArgs) -> ExitCode {
    let (config, scenarios, runs, seed) = (&a.config, &a.scenario, a.runs, a.seed);
    let (success_radius_m, out) = (a.success_radius_m, a.out.as_path());
    let hil = a.hil.then_some((a.speed, a.sync));
    let kernels = match kernels_arg(&a.kernels) {
        Ok(k) => k,
        Err(code) => return code,
    };
    let cfg = match load(config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if !(success_radius_m.is_finite() && success_radius_m > 0.0) {
        eprintln!("error: --success-radius-m ({success_radius_m}) must be > 0");
        return ExitCode::from(EXIT_INVALID);
    }
    let mut entries = Vec::new();
    for path in scenarios {
        match Scenario::load_for(path, &cfg) {
            Ok(s) => entries.push(campaign::Entry {
                path: path.clone(),
                name: path.file_stem().map_or_else(
                    || path.display().to_string(),
                    |s| s.to_string_lossy().into_owned(),
                ),
                scenario: s,
            }),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(EXIT_INVALID);
            }
        }
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!(
            "error: {}: cannot create the output directory: {e}",
            out.display()
        );
        return ExitCode::FAILURE;
    }
    let total = entries.len() * runs as usize;
    let step = (total / 20).max(1);
    let progress = |done: usize| {
        if done.is_multiple_of(step) || done == total {
            eprint!("\r  {done}/{total} missions");
            if done == total {
                eprintln!();
            }
        }
    };
    let wall = Instant::now();
    let plan = campaign::Plan {
        mission: &cfg,
        entries: &entries,
        runs,
        first_seed: seed,
        success_radius_m,
    };
    let result = match hil {
        Some((speed, sync)) => campaign::run_hil(&plan, config, speed, sync, out, &progress),
        None => campaign::run(&plan, jobs, kernels, &progress).map_err(|e| e.to_string()),
    };
    let rows = match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_INVALID);
        }
    };
    let wall_s = wall.elapsed().as_secs_f64();
    let (per, overall) = campaign::summarise(&rows);
    let per_minute = rows.len() as f64 / wall_s * 60.0;
    let json = serde_json::json!({
        "config": config.display().to_string(),
        "runs_per_scenario": runs,
        "first_seed": seed,
        "success_radius_m": success_radius_m,
        "false_declaration_m": campaign::FALSE_DECLARATION_M,
        "scenarios": per,
        "overall": overall,
        "wall_time_s": wall_s,
        "wall_jobs": if hil.is_some() { 1 } else { jobs },
        "wall_kernels": kernels.name(),
        "hil": hil.map(|(speed, sync)| serde_json::json!({"speed": speed, "sync": sync})),
        "missions_per_second": rows.len() as f64 / wall_s,
    });
    let bench_json = out.join("bench.json");
    let csv = out.join("runs.csv");
    let written = std::fs::write(
        &bench_json,
        serde_json::to_string_pretty(&json).unwrap_or_default() + "\n",
    )
    .map_err(|e| (bench_json.clone(), e))
    .and_then(|_| std::fs::write(&csv, runs_csv(&rows)).map_err(|e| (csv.clone(), e)));
    if let Err((path, e)) = written {
        eprintln!("error: {}: cannot write: {e}", path.display());
        return ExitCode::FAILURE;
    }
    println!(
        "{:<16} {:>5} {:>8} {:>15} {:>6} {:>7} {:>7} {:>9}",
        "scenario", "runs", "success", "95% CI", "false", "err p50", "err p90", "t_decl p50"
    );
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
    for (name, s) in per
        .iter()
        .chain(std::iter::once((&"overall".to_string(), &overall)))
    {
        println!(
            "{:<16} {:>5} {:>7.1}% {:>6.1}-{:<6.1}% {:>6} {:>7} {:>7} {:>9}",
            name,
            s.runs,
            s.success_rate * 100.0,
            s.success_ci95[0] * 100.0,
            s.success_ci95[1] * 100.0,
            s.false_declarations,
            fmt(s.error_m.p50),
            fmt(s.error_m.p90),
            fmt(s.time_to_declare_s.p50)
        );
    }
    println!(
        "{} missions in {:.1} s on {} threads: {:.0} missions/minute",
        rows.len(),
        wall_s,
        if hil.is_some() { 1 } else { jobs },
        per_minute
    );
    if let Err(e) = cpt::charts::campaign(&rows, &per, success_radius_m, out) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    println!(
        "wrote {}, {} and the charts (declarations.png, errors.png, time_to_declare.png, success.png)",
        bench_json.display(),
        csv.display()
    );
    ExitCode::SUCCESS
}

fn latency_cmd(
    rate: f64,
    seconds: f64,
    load: bool,
    (spin_us, rt_priority): (u64, Option<u8>),
    out: &Path,
    ipc_root: &Path,
) -> ExitCode {
    if !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
        eprintln!("error: --rate ({rate}) must be in (0, 10000] Hz");
        return ExitCode::from(EXIT_INVALID);
    }
    if !(seconds.is_finite() && seconds > 0.0) {
        eprintln!("error: --seconds ({seconds}) must be > 0");
        return ExitCode::from(EXIT_INVALID);
    }
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!("error: {}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    eprintln!(
        "cpt latency: {rate} Hz, {seconds} s per path{}",
        if load {
            ", with a CPU hog per core"
        } else {
            ""
        }
    );
    let r = match cpt::latency::run(rate, seconds, load, ipc_root, spin_us, rt_priority) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "{:<16} {:>8} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "path", "samples", "lost", "p50 us", "p90 us", "p99 us", "p99.9 us", "max us"
    );
    for (name, p) in [
        ("iceoryx2_poll", &r.iceoryx2_poll),
        ("iceoryx2_event", &r.iceoryx2_event),
        ("udp", &r.udp),
        ("reaction", &r.reaction),
        ("end_to_end", &r.end_to_end),
    ] {
        println!(
            "{:<16} {:>8} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            name, p.samples, p.lost, p.p50_us, p.p90_us, p.p99_us, p.p999_us, p.max_us
        );
    }
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    println!(
        "iceoryx2_event / udp: p50 {:.2}, p99 {:.2}; iceoryx2_poll / udp: p50 {:.2}, p99 {:.2}",
        ratio(r.iceoryx2_event.p50_us, r.udp.p50_us),
        ratio(r.iceoryx2_event.p99_us, r.udp.p99_us),
        ratio(r.iceoryx2_poll.p50_us, r.udp.p50_us),
        ratio(r.iceoryx2_poll.p99_us, r.udp.p99_us)
    );
    let l = &r.fixed_rate_loop;
    println!(
        "fixed-rate loop at {rate} Hz: {} cycles, lateness p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us; {} deadline misses, {} skipped releases",
        l.cycles, l.p50_us, l.p99_us, l.p999_us, l.max_us, l.misses, l.skips
    );
    let path = out.join("latency.json");
    match std::fs::write(
        &path,
        serde_json::to_string_pretty(&r).unwrap_or_default() + "\n",
    ) {
        Ok(()) => {
            println!("wrote {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            ExitCode::FAILURE
        }
    }
}

fn runs_csv(rows: &[campaign::Row]) -> String {
    let mut s = String::from("scenario,seed,outcome,success,error_m,error_along_flow_m,error_cross_flow_m,time_to_first_detection_s,time_to_declare_s,path_length_m,path_ratio,track_outs,reacquires,find_reentries,cage_overrides,cage_aborts\n");
    let o = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{:.1},{:.3},{},{},{},{},{}\n",
            r.scenario,
            r.seed,
            r.outcome,
            r.success,
            o(r.error_m),
            o(r.error_along_flow_m),
            o(r.error_cross_flow_m),
            o(r.time_to_first_detection_s),
            o(r.time_to_declare_s),
            r.path_length_m,
            r.path_ratio,
            r.track_outs,
            r.reacquires,
            r.find_reentries,
            r.cage_overrides,
            r.cage_aborts
        ));
    }
    s
}

fn demo(config: &Path, seed: u64, flow_deg: f64, csv: Option<&Path>) -> ExitCode {
    let cfg = match load(config) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if !flow_deg.is_finite() {
        eprintln!("error: --flow-deg ({flow_deg}) must be a finite compass direction");
        return ExitCode::from(EXIT_INVALID);
    }
    // The corridor starts upflow of the OpArea's centre, well inside the
    // area, and runs downflow across it.
    let (cx, cy) = cfg.oparea.center();
    let centre = V2::new(cx, cy);
    let (e, n) = cpt_protocol::angle::unit_of_compass_deg(flow_deg);
    let up = -V2::new(e, n);
    let (_, room) = Rect::of(&cfg.oparea).shrunk(15.0).chord(centre, up);
    let source = centre + up * (0.8 * room.max(0.0));
    let mut plume = CorridorPlume::new(source, flow_deg, seed);
    plume.gaps[0] = (60.0, 72.0);
    let truth = plume.upflow_end();
    let mut mission = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let mut tally = EventTally::default();
    let mut time_in = [0.0f64; Behavior::ALL.len()];
    let mut rows = String::from("t_s,x_m,y_m,behavior,heading_deg,speed_mps,detection\n");
    let dt = mission.dt.as_secs_f64();
    let limit = Nanos::from_secs_f64(cfg.mission.time_limit_s * 2.0);
    let end = mission.run(limit, |t| {
        tally.add(&t.output);
        time_in[t.output.behavior as usize] += dt;
        let det = t
            .output
            .events
            .as_slice()
            .iter()
            .any(|e| matches!(e, cpt_executive::Event::Detection { .. }));
        rows.push_str(&format!(
            "{:.1},{:.2},{:.2},{},{:.2},{:.2},{}\n",
            t.t.as_secs_f64(),
            t.p.x,
            t.p.y,
            t.output.behavior.name(),
            t.output.command.heading_deg,
            t.output.command.speed_mps,
            u8::from(det)
        ));
    });
    println!(
        "scripted corridor plume toward {flow_deg} deg, seed {seed}: ended in {}",
        end.name()
    );
    println!(
        "  detections {}  declaration points {}  cloverleaves {}  cage overrides {}",
        tally.detections, tally.declaration_points, tally.cloverleaves, tally.cage_overrides
    );
    for b in Behavior::ALL {
        if time_in[b as usize] > 0.0 {
            println!("  {:<12} {:7.1} s", b.name(), time_in[b as usize]);
        }
    }
    let list: Vec<String> = mission
        .planner
        .declaration_list()
        .iter()
        .map(|p| format!("({:.1}, {:.1}) at {:.1} m", p.at.x, p.at.y, p.along_m))
        .collect();
    println!("  declaration list, most upflow first: {}", list.join("; "));
    let frame = cfg.frame();
    match tally.declared {
        Some(d) => println!(
            "  declared ({:.1}, {:.1}) m = {}; corridor's upflow end ({:.1}, {:.1}) m; error {:.1} m",
            d.x,
            d.y,
            format_dm(frame.to_geodetic(d.x, d.y)),
            truth.x,
            truth.y,
            (d - truth).norm()
        ),
        None => println!("  no declaration"),
    }
    if let Some(path) = csv {
        if let Err(e) = std::fs::write(path, rows) {
            eprintln!("error: {}: cannot write: {e}", path.display());
            return ExitCode::FAILURE;
        }
        println!("  trajectory written to {}", path.display());
    }
    if tally.declared.is_some() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
