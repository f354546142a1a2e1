//! `cpt bench`: Monte Carlo campaigns over seeded missions, in-process on
//! worker threads or through the HIL stack.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use cpt_campaign::shard::{self, ShardFile};
use cpt_campaign::{self as campaign, BenchReport, HilMode};

use super::progress::Progress;
use super::{create_dir, failed, invalid, load_mission, CmdResult, HilArgs, Kernels};

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub merge: Option<BenchCmd>,
    /// Run only the K-th of N disjoint slices of the campaign (`K/N`, K
    /// from 1; mission i of the ordered scenario-and-seed list is in slice
    /// i mod N + 1), for a campaign spread over machines; `cpt bench merge`
    /// joins the slices. `env` takes K from Slurm's SLURM_ARRAY_TASK_ID
    /// (less SLURM_ARRAY_TASK_MIN) and N from SLURM_ARRAY_TASK_COUNT, or K
    /// from a Kubernetes Indexed Job's JOB_COMPLETION_INDEX with N given as
    /// `env/N`.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    #[command(flatten)]
    pub campaign: CampaignArgs,
    /// Output directory: bench.json, runs.csv and the charts.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Run the missions through the real four-process stack, one after
    /// the other (the HIL bench), instead of in-process.
    #[arg(long)]
    pub hil: bool,
    /// Also fly every mission with this mission file (the same scenarios
    /// and seeds, so the same plumes): its figures go into bench.json's
    /// `baseline` and runs-baseline.csv, its time-to-declare curve beside
    /// the mission's in time_to_declare.png, and a line after the table
    /// compares the two (`config/mission-paper.toml` is the paper's
    /// planner). In-process campaigns only.
    #[arg(long, value_name = "MISSION")]
    pub baseline: Option<PathBuf>,
    /// HIL: the stack's time warp (`--speed`) or `--sync`, byte faults and
    /// recording; `--interface` also for in-process campaigns.
    #[command(flatten)]
    pub hil_mode: HilArgs,
}

/// What every campaign command takes: the mission, the scenarios, the
/// seeds, the scoring and the threads.
#[derive(clap::Args, Debug)]
pub struct CampaignArgs {
    /// Mission file (TOML; `cpt sweep` sets its keys).
    #[arg(long, default_value = "config/mission.toml")]
    pub config: PathBuf,
    /// Scenario files (one or more).
    #[arg(long, num_args = 1.., required = true)]
    pub scenario: Vec<PathBuf>,
    /// Missions per scenario (at least 1).
    #[arg(long, default_value_t = 100, value_parser = super::count)]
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
    /// Simulator kernels of the in-process missions (the figures are the
    /// same whatever the choice).
    #[arg(long, value_enum, default_value_t = Kernels::Auto)]
    pub kernels: Kernels,
}

impl CampaignArgs {
    pub(super) fn jobs(&self) -> usize {
        self.jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1)
    }

    pub(super) fn radius(&self) -> Result<f64, super::CliError> {
        let r = self.success_radius_m;
        if r.is_finite() && r > 0.0 {
            Ok(r)
        } else {
            Err(invalid(format!("--success-radius-m ({r}) must be > 0")))
        }
    }

    /// The scenarios, each checked against `cfg`.
    pub(super) fn entries(
        &self,
        cfg: &cpt_protocol::config::MissionConfig,
    ) -> Result<Vec<campaign::Entry>, super::CliError> {
        campaign::Entry::load_all(&self.scenario, cfg).map_err(super::CliError::from)
    }
}

#[derive(clap::Subcommand, Debug)]
pub enum BenchCmd {
    /// Join the outputs of `cpt bench --shard K/N` runs into one
    /// bench.json, runs.csv and charts, identical to a single run of the
    /// same missions (but for the wall-clock fields).
    Merge {
        /// The shards' output directories (each holds rows.json).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Where the joined outputs go.
        #[arg(long, default_value = "out/bench")]
        out: PathBuf,
    },
}

pub fn run(a: &Args) -> CmdResult {
    if let Some(BenchCmd::Merge { shards, out }) = &a.merge {
        return merge(shards, out);
    }
    let shard = shard::from_option(a.shard.as_deref())?;
    if shard.is_some() && a.hil {
        return Err(invalid("--shard runs in-process campaigns; not with --hil"));
    }
    if a.baseline.is_some() && (a.hil || shard.is_some()) {
        return Err(invalid(
            "--baseline flies in-process campaigns whole: not with --hil or --shard",
        ));
    }
    let link = a.hil_mode.interface;
    if !a.hil && (!a.hil_mode.byte_fault.is_empty() || a.hil_mode.record_bytes) {
        return Err(invalid(
            "--byte-fault and --record-bytes act on the HIL stack's bytes: they need --hil",
        ));
    }
    let hil = if a.hil {
        let h = a.hil_mode.checked()?;
        Some(HilMode {
            speed: h.speed,
            sync: h.sync,
        })
    } else {
        None
    };
    let c = &a.campaign;
    let kernels = c.kernels.isa()?;
    let cfg = load_mission(&c.config)?;
    let radius = c.radius()?;
    let entries = c.entries(&cfg)?;
    let jobs = c.jobs();
    create_dir(&a.out)?;
    let total = entries.len() * c.runs as usize;
    let total = match shard {
        Some((k, n)) => (0..total as u64).filter(|i| i % n == k - 1).count(),
        None => total,
    };
    let progress = Progress::new(total);
    let progress = |done: usize| progress.tick(done);
    let wall = Instant::now();
    let plan = campaign::Plan {
        mission: &cfg,
        entries: &entries,
        runs: c.runs,
        first_seed: c.seed,
        success_radius_m: radius,
        shard,
        link,
    };
    let rows = match hil {
        Some(h) => {
            let bytes = campaign::ByteOptions {
                faults: a.hil_mode.byte_fault.clone(),
                record: a.hil_mode.record_bytes,
            };
            campaign::run_hil(&plan, &c.config, h.speed, h.sync, &bytes, &a.out, &progress)
        }
        None => campaign::run(&plan, jobs, kernels, &progress).map_err(|e| e.to_string()),
    }
    .map_err(invalid)?;
    let wall_s = wall.elapsed().as_secs_f64();
    let (per, overall) = campaign::summarise(&rows, radius);
    let baseline = match &a.baseline {
        Some(path) => {
            let base_cfg = load_mission(path)?;
            let base_entries = c.entries(&base_cfg)?;
            let base_plan = campaign::Plan {
                mission: &base_cfg,
                entries: &base_entries,
                ..plan
            };
            let progress = Progress::new(total);
            let progress = |done: usize| progress.tick(done);
            let wall = Instant::now();
            let rows = campaign::run(&base_plan, jobs, kernels, &progress).map_err(invalid)?;
            let wall_s = wall.elapsed().as_secs_f64();
            let (per, overall) = campaign::summarise(&rows, radius);
            Some((path.display().to_string(), rows, per, overall, wall_s))
        }
        None => None,
    };
    let jobs_used = if hil.is_some() { 1 } else { jobs };
    let report = BenchReport {
        baseline: baseline
            .as_ref()
            .map(|(config, _, per, overall, wall_s)| campaign::Baseline {
                config: config.clone(),
                overall,
                scenarios: per,
                wall_time_s: *wall_s,
            }),
        config: c.config.display().to_string(),
        false_declaration_m: campaign::FALSE_DECLARATION_M,
        first_seed: c.seed,
        hil,
        interface: link,
        missions_per_second: rows.len() as f64 / wall_s,
        overall: &overall,
        runs_per_scenario: c.runs,
        scenarios: &per,
        success_radius_m: radius,
        wall_jobs: jobs_used,
        wall_kernels: kernels.name().to_string(),
        wall_time_s: wall_s,
    };
    if let Some((k, n)) = shard {
        let file = ShardFile {
            config: c.config.display().to_string(),
            first_seed: c.seed,
            interface: link,
            runs_per_scenario: c.runs,
            success_radius_m: radius,
            scenarios: entries.iter().map(|e| e.name.clone()).collect(),
            shard: [k, n],
            wall_time_s: wall_s,
            wall_jobs: jobs_used,
            wall_kernels: kernels.name().to_string(),
            rows: rows.clone(),
        };
        file.write(&a.out)?;
    }
    let (bench_json, csv) = campaign::write_outputs(&a.out, &report, &rows)?;
    print!("{}", campaign::table(&per, &overall));
    println!(
        "{} missions in {:.1} s on {} threads: {:.0} missions/minute",
        rows.len(),
        wall_s,
        jobs_used,
        rows.len() as f64 / wall_s * 60.0
    );
    if let Some((config, base_rows, base_per, base_overall, _)) = &baseline {
        campaign::write_baseline_rows(&a.out, base_rows)?;
        println!("baseline {config} on the same missions:");
        print!("{}", campaign::table(base_per, base_overall));
        print!(
            "{}",
            campaign::compare(&overall, base_overall, &rows, base_rows)
        );
    }
    let base = baseline
        .as_ref()
        .map(|(config, rows, ..)| (config.as_str(), rows.as_slice()));
    let name = c.config.display().to_string();
    campaign::charts::campaign(&name, &rows, &per, radius, &a.out, base).map_err(failed)?;
    println!(
        "wrote {}, {}{} and the charts (declarations.png, errors.png, time_to_declare.png, success.png)",
        bench_json.display(),
        csv.display(),
        if baseline.is_some() { ", runs-baseline.csv" } else { "" }
    );
    Ok(ExitCode::SUCCESS)
}

/// `cpt bench merge`: the shards' rows joined in the order of a single run
/// (scenario, then seed), and the same outputs written from them.
fn merge(shards: &[PathBuf], out: &std::path::Path) -> CmdResult {
    let merged = shard::merge(shards)?;
    create_dir(out)?;
    let (per, overall) = campaign::summarise(&merged.rows, merged.plan.success_radius_m);
    let report = merged.report(&per, &overall);
    let (bench_json, csv) = campaign::write_outputs(out, &report, &merged.rows)?;
    print!("{}", campaign::table(&per, &overall));
    campaign::charts::campaign(
        &merged.plan.config,
        &merged.rows,
        &per,
        merged.plan.success_radius_m,
        out,
        None,
    )
    .map_err(failed)?;
    println!(
        "merged {} slices, {} missions: wrote {}, {} and the charts",
        merged.slices,
        merged.rows.len(),
        bench_json.display(),
        csv.display()
    );
    Ok(ExitCode::SUCCESS)
}
