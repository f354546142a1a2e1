//! `cpt bench`: Monte Carlo campaigns over seeded missions, in-process on
//! worker threads or through the HIL stack.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use cpt::campaign::{self, BenchReport, HilMode};

use super::{
    create_dir, failed, invalid, load_mission, load_scenario, CmdResult, HilArgs, Kernels,
};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mission file (TOML).
    #[arg(long, default_value = "config/mission.toml")]
    pub config: PathBuf,
    /// Scenario files (one or more).
    #[arg(long, num_args = 1.., required = true)]
    pub scenario: Vec<PathBuf>,
    /// Missions per scenario.
    #[arg(long, default_value_t = 100)]
    pub runs: u64,
    /// First seed; mission i of each scenario uses seed + i.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// A declaration within this distance of the true source is a success.
    #[arg(long, default_value_t = 10.0)]
    pub success_radius_m: f64,
    /// Output directory: bench.json, runs.csv and the charts.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Run the missions through the real four-process stack, one after
    /// the other (the HIL bench), instead of in-process.
    #[arg(long)]
    pub hil: bool,
    /// HIL: the stack's time warp (`--speed`) or `--sync`.
    #[command(flatten)]
    pub hil_mode: HilArgs,
    /// Simulator kernels of the in-process missions (the figures are the
    /// same whatever the choice).
    #[arg(long, value_enum, default_value_t = Kernels::Auto)]
    pub kernels: Kernels,
}

pub fn run(a: &Args) -> CmdResult {
    let hil = if a.hil {
        let h = a.hil_mode.checked()?;
        Some(HilMode {
            speed: h.speed,
            sync: h.sync,
        })
    } else {
        None
    };
    let kernels = a.kernels.isa()?;
    let cfg = load_mission(&a.config)?;
    let radius = a.success_radius_m;
    if !(radius.is_finite() && radius > 0.0) {
        return Err(invalid(format!(
            "--success-radius-m ({radius}) must be > 0"
        )));
    }
    let mut entries = Vec::new();
    for path in &a.scenario {
        entries.push(campaign::Entry {
            path: path.clone(),
            name: path.file_stem().map_or_else(
                || path.display().to_string(),
                |s| s.to_string_lossy().into_owned(),
            ),
            scenario: load_scenario(path, &cfg)?,
        });
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    create_dir(&a.out)?;
    let total = entries.len() * a.runs as usize;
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
        runs: a.runs,
        first_seed: a.seed,
        success_radius_m: radius,
    };
    let rows = match hil {
        Some(h) => campaign::run_hil(&plan, &a.config, h.speed, h.sync, &a.out, &progress),
        None => campaign::run(&plan, jobs, kernels, &progress).map_err(|e| e.to_string()),
    }
    .map_err(invalid)?;
    let wall_s = wall.elapsed().as_secs_f64();
    let (per, overall) = campaign::summarise(&rows);
    let jobs_used = if hil.is_some() { 1 } else { jobs };
    let report = BenchReport {
        config: a.config.display().to_string(),
        false_declaration_m: campaign::FALSE_DECLARATION_M,
        first_seed: a.seed,
        hil,
        missions_per_second: rows.len() as f64 / wall_s,
        overall: &overall,
        runs_per_scenario: a.runs,
        scenarios: &per,
        success_radius_m: radius,
        wall_jobs: jobs_used,
        wall_kernels: kernels.name(),
        wall_time_s: wall_s,
    };
    let bench_json = a.out.join("bench.json");
    let csv = a.out.join("runs.csv");
    let json = serde_json::to_string_pretty(&report).map_err(failed)?;
    for (path, text) in [
        (&bench_json, json + "\n"),
        (&csv, campaign::runs_csv(&rows)),
    ] {
        std::fs::write(path, text)
            .map_err(|e| failed(format!("{}: cannot write: {e}", path.display())))?;
    }
    print!("{}", campaign::table(&per, &overall));
    println!(
        "{} missions in {:.1} s on {} threads: {:.0} missions/minute",
        rows.len(),
        wall_s,
        jobs_used,
        rows.len() as f64 / wall_s * 60.0
    );
    cpt::charts::campaign(&rows, &per, radius, &a.out).map_err(failed)?;
    println!(
        "wrote {}, {} and the charts (declarations.png, errors.png, time_to_declare.png, success.png)",
        bench_json.display(),
        csv.display()
    );
    Ok(ExitCode::SUCCESS)
}
