//! `cpt soak`: nominal HIL missions one after the other through the real
//! four-process stack, optionally beside CPU hogs, counting what should
//! never happen on a nominal mission: aborts (by cause), daemon deaths and
//! mission-log losses. Exit 0 only when there were none.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use cpt::load::Hogs;
use cpt::run::{self as hil, RunOptions};
use cpt_runtime::daemon::Signals;
use serde::Serialize;

use super::{
    create_dir, failed, invalid, load_mission, load_scenario, CmdResult, HilArgs, IpcRootArgs,
};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mission file (TOML).
    #[arg(long, default_value = "config/mission.toml")]
    pub config: PathBuf,
    /// Scenario file.
    #[arg(long, default_value = "config/scenarios/default.toml")]
    pub scenario: PathBuf,
    /// Missions to fly.
    #[arg(long, default_value_t = 20)]
    pub runs: u64,
    /// First seed; mission i uses seed + i.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Shorten every mission to this many seconds of mission time (a
    /// copy of the mission file with mission.time_limit_s replaced is
    /// written to the output directory); default: the mission's own.
    #[arg(long)]
    pub time_limit_s: Option<f64>,
    /// CPU hogs (busy threads) beside the stack for the whole soak.
    #[arg(long, default_value_t = 0)]
    pub hogs: usize,
    #[command(flatten)]
    pub hil: HilArgs,
    /// Output directory: soak.json, and each mission's outputs under
    /// runs/<seed>/.
    #[arg(long, default_value = "out/soak")]
    pub out: PathBuf,
    #[command(flatten)]
    pub root: IpcRootArgs,
}

#[derive(Serialize)]
struct Mission {
    seed: u64,
    outcome: String,
    abort_cause: Option<String>,
    stop_reason: String,
    daemon_exits: u32,
    log_entries_dropped: u64,
    log_closed: bool,
    wall_s: f64,
}

#[derive(Serialize)]
struct Soak {
    config: String,
    scenario: String,
    speed: f64,
    sync: bool,
    hogs: usize,
    time_limit_s: f64,
    runs: usize,
    aborts: usize,
    aborts_by_cause: BTreeMap<String, usize>,
    daemon_exits: u32,
    missions_with_log_loss: usize,
    declared: usize,
    wall_time_s: f64,
    missions: Vec<Mission>,
}

pub fn run(a: &Args) -> CmdResult {
    let h = a.hil.checked()?;
    let mut cfg = load_mission(&a.config)?;
    create_dir(&a.out)?;
    let config = match a.time_limit_s {
        None => a.config.clone(),
        Some(t) => {
            let text = std::fs::read_to_string(&a.config)
                .map_err(|e| failed(format!("{}: {e}", a.config.display())))?;
            let mut v: toml::Table = toml::from_str(&text).map_err(invalid)?;
            if let Some(toml::Value::Table(m)) = v.get_mut("mission") {
                m.insert("time_limit_s".into(), toml::Value::Float(t));
            } else {
                let mut m = toml::Table::new();
                m.insert("time_limit_s".into(), toml::Value::Float(t));
                v.insert("mission".into(), toml::Value::Table(m));
            }
            let path = a.out.join("mission.toml");
            std::fs::write(&path, toml::to_string(&v).map_err(failed)?)
                .map_err(|e| failed(format!("{}: {e}", path.display())))?;
            cfg = load_mission(&path)?;
            path
        }
    };
    load_scenario(&a.scenario, &cfg)?;
    let signals = Signals::install().map_err(|e| failed(format!("signal handlers: {e}")))?;
    let hogs = (a.hogs > 0).then(|| Hogs::start(a.hogs));
    eprintln!(
        "cpt soak: {} missions of {:.0} s, {}, {} CPU hog(s)",
        a.runs,
        cfg.mission.time_limit_s,
        if h.sync {
            "synchronous".to_string()
        } else {
            format!("{}x", h.speed)
        },
        a.hogs
    );
    let wall = Instant::now();
    let mut missions = Vec::new();
    for i in 0..a.runs {
        if signals.stop_requested() {
            break;
        }
        let seed = a.seed + i;
        let opts = RunOptions {
            config: config.clone(),
            scenario: a.scenario.clone(),
            seed,
            warp: h.speed,
            sync: h.sync,
            bytes: h.interface == super::Link::Bytes,
            byte_faults: Vec::new(),
            record_bytes: false,
            out: a.out.join("runs").join(seed.to_string()),
            ipc_root: a.root.ipc_root.clone(),
            domain: None,
            quiet: true,
        };
        let res = hil::run(&opts, &cfg, &signals).map_err(failed)?;
        if res.domain.leftovers().is_empty() {
            res.domain.purge();
        }
        let m = Mission {
            seed,
            outcome: res.run.outcome.to_string(),
            abort_cause: res.abort_cause.map(|c| c.to_string()),
            stop_reason: serde_json::to_value(res.stop_reason)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            daemon_exits: res.daemon_exits,
            log_entries_dropped: res.log_dropped,
            log_closed: res.log_closed,
            wall_s: res.wall_s,
        };
        eprintln!(
            "  seed {seed:4}: {:<8} {:<18} stop {:<12} {:5.1} s{}",
            m.outcome,
            m.abort_cause.as_deref().unwrap_or("-"),
            m.stop_reason,
            m.wall_s,
            if m.log_entries_dropped > 0 || !m.log_closed {
                "  LOG INCOMPLETE"
            } else {
                ""
            }
        );
        missions.push(m);
    }
    drop(hogs);
    let mut by_cause = BTreeMap::new();
    for m in &missions {
        if let Some(c) = &m.abort_cause {
            *by_cause.entry(c.clone()).or_insert(0) += 1;
        }
    }
    let report = Soak {
        config: config.display().to_string(),
        scenario: a.scenario.display().to_string(),
        speed: h.speed,
        sync: h.sync,
        hogs: a.hogs,
        time_limit_s: cfg.mission.time_limit_s,
        runs: missions.len(),
        aborts: missions.iter().filter(|m| m.abort_cause.is_some()).count(),
        aborts_by_cause: by_cause,
        daemon_exits: missions.iter().map(|m| m.daemon_exits).sum(),
        missions_with_log_loss: missions
            .iter()
            .filter(|m| m.log_entries_dropped > 0 || !m.log_closed)
            .count(),
        declared: missions.iter().filter(|m| m.outcome == "declared").count(),
        wall_time_s: wall.elapsed().as_secs_f64(),
        missions,
    };
    println!(
        "{} missions: {} aborts {:?}, {} daemon exits, {} with an incomplete log, {} declared ({:.0} s)",
        report.runs,
        report.aborts,
        report.aborts_by_cause,
        report.daemon_exits,
        report.missions_with_log_loss,
        report.declared,
        report.wall_time_s
    );
    let path = a.out.join("soak.json");
    let json = serde_json::to_string_pretty(&report).map_err(failed)?;
    std::fs::write(&path, json + "\n").map_err(|e| failed(format!("{}: {e}", path.display())))?;
    println!("wrote {}", path.display());
    let clean =
        report.aborts == 0 && report.daemon_exits == 0 && report.missions_with_log_loss == 0;
    Ok(if clean {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
