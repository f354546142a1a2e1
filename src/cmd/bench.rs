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
    /// HIL: the stack's time warp (`--speed`) or `--sync`, byte faults and
    /// recording; `--interface` also for in-process campaigns.
    #[command(flatten)]
    pub hil_mode: HilArgs,
}

/// What every campaign command takes: the mission, the scenarios, the
/// seeds, the scoring and the threads.
#[derive(clap::Args, Debug)]
pub struct CampaignArgs {
    /// No progress report (on a terminal a bar with an ETA, otherwise a
    /// plain line every 5 %).
    #[arg(long, short)]
    pub quiet: bool,
    /// Mission file (TOML; `cpt sweep` sets its keys).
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
        self.scenario
            .iter()
            .map(|path| {
                Ok(campaign::Entry {
                    path: path.clone(),
                    name: path.file_stem().map_or_else(
                        || path.display().to_string(),
                        |s| s.to_string_lossy().into_owned(),
                    ),
                    scenario: load_scenario(path, cfg)?,
                })
            })
            .collect()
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

/// `--shard K/N` (or `env`, `env/N`) as (K, N).
pub(super) fn parse_shard(
    text: &str,
    env: impl Fn(&str) -> Option<String>,
) -> Result<(u64, u64), String> {
    let bad = |why: &str| {
        format!("--shard {text:?}: {why} (expected K/N with 1 <= K <= N, env or env/N)")
    };
    let num = |v: &str, what: &str| {
        v.trim()
            .parse::<u64>()
            .map_err(|_| bad(&format!("{what} {v:?} is not a count")))
    };
    let (k, n) = match text.split_once('/') {
        _ if text == "env" || text.starts_with("env/") => {
            let n = match text.split_once('/') {
                Some((_, n)) => num(n, "N")?,
                None => num(
                    &env("SLURM_ARRAY_TASK_COUNT")
                        .ok_or_else(|| bad("SLURM_ARRAY_TASK_COUNT is not set; give N as env/N"))?,
                    "SLURM_ARRAY_TASK_COUNT",
                )?,
            };
            let k = if let Some(i) = env("JOB_COMPLETION_INDEX") {
                num(&i, "JOB_COMPLETION_INDEX")? + 1
            } else if let Some(i) = env("SLURM_ARRAY_TASK_ID") {
                let min = env("SLURM_ARRAY_TASK_MIN")
                    .map_or(Ok(0), |m| num(&m, "SLURM_ARRAY_TASK_MIN"))?;
                num(&i, "SLURM_ARRAY_TASK_ID")?
                    .checked_sub(min)
                    .ok_or_else(|| bad("SLURM_ARRAY_TASK_ID below SLURM_ARRAY_TASK_MIN"))?
                    + 1
            } else {
                return Err(bad(
                    "neither JOB_COMPLETION_INDEX nor SLURM_ARRAY_TASK_ID is set",
                ));
            };
            (k, n)
        }
        Some((k, n)) => (num(k, "K")?, num(n, "N")?),
        None => return Err(bad("no '/'")),
    };
    if n == 0 || k == 0 || k > n {
        return Err(bad(&format!("K = {k}, N = {n}")));
    }
    Ok((k, n))
}

/// The `--shard` option, read from the environment where it says `env`.
pub(super) fn shard_of(arg: Option<&str>) -> Result<Option<(u64, u64)>, super::CliError> {
    arg.map(|t| parse_shard(t, |v| std::env::var(v).ok()))
        .transpose()
        .map_err(invalid)
}

/// What a shard writes beside its outputs (rows.json): its plan and its
/// rows at full precision, for `cpt bench merge`.
#[derive(serde::Serialize, serde::Deserialize)]
struct ShardFile {
    config: String,
    #[serde(default)]
    interface: cpt::lockstep::Link,
    first_seed: u64,
    runs_per_scenario: u64,
    success_radius_m: f64,
    scenarios: Vec<String>,
    shard: [u64; 2],
    wall_time_s: f64,
    wall_jobs: usize,
    wall_kernels: String,
    rows: Vec<campaign::Row>,
}

pub fn run(a: &Args) -> CmdResult {
    if let Some(BenchCmd::Merge { shards, out }) = &a.merge {
        return merge(shards, out);
    }
    let shard = shard_of(a.shard.as_deref())?;
    if shard.is_some() && a.hil {
        return Err(invalid("--shard runs in-process campaigns; not with --hil"));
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
    let progress = Progress::new(total, c.quiet);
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
    let (per, overall) = campaign::summarise(&rows);
    let jobs_used = if hil.is_some() { 1 } else { jobs };
    let report = BenchReport {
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
        let path = a.out.join("rows.json");
        let text = serde_json::to_string(&file).map_err(failed)?;
        std::fs::write(&path, text)
            .map_err(|e| failed(format!("{}: cannot write: {e}", path.display())))?;
    }
    let (bench_json, csv) = write_outputs(&a.out, &report, &rows)?;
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

/// How a campaign reports its progress: a bar with an ETA on a terminal,
/// a plain line every 5 % otherwise (a log file gets no carriage
/// returns), nothing with `--quiet`.
pub(super) enum Progress {
    Bar(indicatif::ProgressBar),
    Lines {
        total: usize,
        step: usize,
        start: Instant,
    },
    Quiet,
}

impl Progress {
    pub(super) fn new(total: usize, quiet: bool) -> Progress {
        use std::io::IsTerminal;
        if quiet {
            Progress::Quiet
        } else if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "  {bar:40} {pos}/{len} missions, {elapsed} elapsed, ETA {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            Progress::Bar(bar)
        } else {
            Progress::Lines {
                total,
                step: (total / 20).max(1),
                start: Instant::now(),
            }
        }
    }

    pub(super) fn tick(&self, done: usize) {
        match self {
            Progress::Bar(b) => {
                b.set_position(done as u64);
                if done as u64 >= b.length().unwrap_or(0) {
                    b.finish_and_clear();
                }
            }
            Progress::Lines { total, step, start } => {
                if done.is_multiple_of(*step) || done == *total {
                    let s = start.elapsed().as_secs_f64();
                    let eta = s / done.max(1) as f64 * total.saturating_sub(done) as f64;
                    eprintln!("  {done}/{total} missions, {s:.0} s, ETA {eta:.0} s");
                }
            }
            Progress::Quiet => {}
        }
    }
}

/// bench.json and runs.csv into `out`; their paths.
pub(super) fn write_outputs(
    out: &std::path::Path,
    report: &BenchReport<'_>,
    rows: &[campaign::Row],
) -> Result<(PathBuf, PathBuf), super::CliError> {
    let bench_json = out.join("bench.json");
    let csv = out.join("runs.csv");
    let json = serde_json::to_string_pretty(report).map_err(failed)?;
    for (path, text) in [(&bench_json, json + "\n"), (&csv, campaign::runs_csv(rows))] {
        std::fs::write(path, text)
            .map_err(|e| failed(format!("{}: cannot write: {e}", path.display())))?;
    }
    Ok((bench_json, csv))
}

/// `cpt bench merge`: the shards' rows joined in the order of a single run
/// (scenario, then seed), and the same outputs written from them.
fn merge(shards: &[PathBuf], out: &std::path::Path) -> CmdResult {
    let mut files = Vec::new();
    for dir in shards {
        let path = dir.join("rows.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            invalid(format!(
                "{}: {e} (not the output of cpt bench --shard)",
                path.display()
            ))
        })?;
        let f: ShardFile =
            serde_json::from_str(&text).map_err(|e| invalid(format!("{}: {e}", path.display())))?;
        files.push((path, f));
    }
    let (first_path, first) = &files[0];
    let n = first.shard[1];
    let mut seen = vec![false; n as usize];
    for (path, f) in &files {
        let same = f.config == first.config
            && f.first_seed == first.first_seed
            && f.runs_per_scenario == first.runs_per_scenario
            && f.success_radius_m.to_bits() == first.success_radius_m.to_bits()
            && f.scenarios == first.scenarios
            && f.interface == first.interface
            && f.shard[1] == n;
        if !same {
            return Err(invalid(format!(
                "{}: not a slice of the campaign of {}",
                path.display(),
                first_path.display()
            )));
        }
        let k = f.shard[0] as usize;
        if k == 0 || k > seen.len() || std::mem::replace(&mut seen[k - 1], true) {
            return Err(invalid(format!(
                "{}: slice {k}/{n} twice or out of range",
                path.display()
            )));
        }
    }
    if let Some(k) = seen.iter().position(|s| !s) {
        return Err(invalid(format!("slice {}/{n} is missing", k + 1)));
    }
    let order = |r: &campaign::Row| {
        (
            first
                .scenarios
                .iter()
                .position(|s| *s == r.scenario)
                .unwrap_or(usize::MAX),
            r.seed,
        )
    };
    let mut rows: Vec<campaign::Row> = files
        .iter()
        .flat_map(|(_, f)| f.rows.iter().cloned())
        .collect();
    rows.sort_by_key(order);
    create_dir(out)?;
    let (per, overall) = campaign::summarise(&rows);
    let wall_s: f64 = files.iter().map(|(_, f)| f.wall_time_s).sum();
    let report = BenchReport {
        config: first.config.clone(),
        false_declaration_m: campaign::FALSE_DECLARATION_M,
        first_seed: first.first_seed,
        hil: None,
        interface: first.interface,
        missions_per_second: rows.len() as f64 / wall_s.max(1e-9),
        overall: &overall,
        runs_per_scenario: first.runs_per_scenario,
        scenarios: &per,
        success_radius_m: first.success_radius_m,
        wall_jobs: files.iter().map(|(_, f)| f.wall_jobs).sum(),
        wall_kernels: first.wall_kernels.clone(),
        wall_time_s: wall_s,
    };
    let (bench_json, csv) = write_outputs(out, &report, &rows)?;
    print!("{}", campaign::table(&per, &overall));
    cpt::charts::campaign(&rows, &per, first.success_radius_m, out).map_err(failed)?;
    println!(
        "merged {} slices, {} missions: wrote {}, {} and the charts",
        files.len(),
        rows.len(),
        bench_json.display(),
        csv.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::parse_shard;

    #[test]
    fn shards_come_from_the_flag_slurm_or_a_kubernetes_indexed_job() {
        let none = |_: &str| None;
        assert_eq!(parse_shard("2/5", none), Ok((2, 5)));
        for bad in ["0/5", "6/5", "1/0", "x/2", "3", "env"] {
            assert!(parse_shard(bad, none).is_err(), "{bad}");
        }
        let slurm = |v: &str| match v {
            "SLURM_ARRAY_TASK_ID" => Some("11".to_string()),
            "SLURM_ARRAY_TASK_MIN" => Some("10".to_string()),
            "SLURM_ARRAY_TASK_COUNT" => Some("4".to_string()),
            _ => None,
        };
        assert_eq!(parse_shard("env", slurm), Ok((2, 4)));
        let k8s = |v: &str| (v == "JOB_COMPLETION_INDEX").then(|| "0".to_string());
        assert_eq!(parse_shard("env/8", k8s), Ok((1, 8)));
        assert!(parse_shard("env", k8s).unwrap_err().contains("env/N"));
    }
}
