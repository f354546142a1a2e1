//! A campaign spread over machines: `--shard K/N` runs only the K-th of N
//! disjoint slices of the ordered (scenario, seed) list, and writes its
//! plan and rows at full precision beside its outputs (`rows.json`);
//! [`merge`] joins the slices into the rows of a single run, in its order.
//! K and N may come from a Slurm job array or a Kubernetes Indexed Job.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::write;
use crate::{BenchReport, CampaignError, Row, Stats, FALSE_DECLARATION_M};

/// The file a shard writes beside its outputs.
pub const ROWS_FILE: &str = "rows.json";

/// `--shard K/N` (or `env`, `env/N`) as (K, N); `env` reads the variable
/// of that name.
pub fn parse(text: &str, env: impl Fn(&str) -> Option<String>) -> Result<(u64, u64), String> {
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

/// The `--shard` option, read from the process's environment where it
/// says `env`.
pub fn from_option(arg: Option<&str>) -> Result<Option<(u64, u64)>, CampaignError> {
    arg.map(|t| parse(t, |v| std::env::var(v).ok()))
        .transpose()
        .map_err(CampaignError::Invalid)
}

/// What a shard writes beside its outputs ([`ROWS_FILE`]): its plan and
/// its rows at full precision, for [`merge`].
#[derive(serde::Serialize, serde::Deserialize)]
pub struct ShardFile {
    pub config: String,
    #[serde(default)]
    pub interface: cpt_mission::lockstep::Link,
    pub first_seed: u64,
    pub runs_per_scenario: u64,
    pub success_radius_m: f64,
    pub scenarios: Vec<String>,
    pub shard: [u64; 2],
    pub wall_time_s: f64,
    pub wall_jobs: usize,
    pub wall_kernels: String,
    pub rows: Vec<Row>,
}

impl ShardFile {
    /// Write it into the shard's output directory.
    pub fn write(&self, out: &Path) -> Result<(), CampaignError> {
        let path = out.join(ROWS_FILE);
        let text = serde_json::to_string(self).map_err(|e| CampaignError::Failed(e.to_string()))?;
        write(&path, text)
    }

    /// Its plan, less the slice: what every slice of one campaign shares.
    fn same_campaign(&self, other: &ShardFile) -> bool {
        self.config == other.config
            && self.first_seed == other.first_seed
            && self.runs_per_scenario == other.runs_per_scenario
            && self.success_radius_m.to_bits() == other.success_radius_m.to_bits()
            && self.scenarios == other.scenarios
            && self.interface == other.interface
            && self.shard[1] == other.shard[1]
    }
}

/// The slices of one campaign joined.
pub struct Merged {
    /// The first slice's plan (its rows moved into `rows`).
    pub plan: ShardFile,
    /// Every slice's rows in the order of a single run: scenario, then seed.
    pub rows: Vec<Row>,
    pub slices: usize,
    /// Wall time and threads, summed over the slices.
    pub wall_time_s: f64,
    pub wall_jobs: usize,
}

impl Merged {
    /// bench.json of the joined campaign.
    pub fn report<'a>(
        &self,
        per: &'a BTreeMap<String, Stats>,
        overall: &'a Stats,
    ) -> BenchReport<'a> {
        BenchReport {
            baseline: None,
            config: self.plan.config.clone(),
            false_declaration_m: FALSE_DECLARATION_M,
            first_seed: self.plan.first_seed,
            hil: None,
            interface: self.plan.interface,
            missions_per_second: self.rows.len() as f64 / self.wall_time_s.max(1e-9),
            overall,
            runs_per_scenario: self.plan.runs_per_scenario,
            scenarios: per,
            success_radius_m: self.plan.success_radius_m,
            wall_jobs: self.wall_jobs,
            wall_kernels: self.plan.wall_kernels.clone(),
            wall_time_s: self.wall_time_s,
        }
    }
}

/// Join the shards written into `dirs`: every slice of one campaign, once.
pub fn merge(dirs: &[PathBuf]) -> Result<Merged, CampaignError> {
    let mut files = Vec::new();
    for dir in dirs {
        let path = dir.join(ROWS_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            CampaignError::invalid(format!(
                "{}: {e} (not the output of cpt bench --shard)",
                path.display()
            ))
        })?;
        let f: ShardFile = serde_json::from_str(&text)
            .map_err(|e| CampaignError::invalid(format!("{}: {e}", path.display())))?;
        files.push((path, f));
    }
    let Some((first_path, first)) = files.first() else {
        return Err(CampaignError::invalid("no shards to merge"));
    };
    let n = first.shard[1];
    let mut seen = vec![false; usize::try_from(n).unwrap_or(usize::MAX).min(1 << 20)];
    for (path, f) in &files {
        if !f.same_campaign(first) {
            return Err(CampaignError::invalid(format!(
                "{}: not a slice of the campaign of {}",
                path.display(),
                first_path.display()
            )));
        }
        let k = f.shard[0] as usize;
        if k == 0 || k > seen.len() || std::mem::replace(&mut seen[k - 1], true) {
            return Err(CampaignError::invalid(format!(
                "{}: slice {k}/{n} twice or out of range",
                path.display()
            )));
        }
    }
    if let Some(k) = seen.iter().position(|s| !s) {
        return Err(CampaignError::invalid(format!(
            "slice {}/{n} is missing",
            k + 1
        )));
    }
    let slices = files.len();
    let wall_time_s = files.iter().map(|(_, f)| f.wall_time_s).sum();
    let wall_jobs = files.iter().map(|(_, f)| f.wall_jobs).sum();
    let mut rows = Vec::new();
    let mut plan = None;
    for (_, mut f) in files {
        rows.append(&mut f.rows);
        plan.get_or_insert(f);
    }
    let plan = plan.ok_or_else(|| CampaignError::invalid("no shards to merge"))?;
    let order = |r: &Row| {
        (
            plan.scenarios
                .iter()
                .position(|s| *s == r.scenario)
                .unwrap_or(usize::MAX),
            r.seed,
        )
    };
    rows.sort_by_key(order);
    Ok(Merged {
        plan,
        rows,
        slices,
        wall_time_s,
        wall_jobs,
    })
}

#[cfg(test)]
mod tests {
    use super::parse;

    #[test]
    fn shards_come_from_the_flag_slurm_or_a_kubernetes_indexed_job() {
        let none = |_: &str| None;
        assert_eq!(parse("2/5", none), Ok((2, 5)));
        for bad in ["0/5", "6/5", "1/0", "x/2", "3", "env"] {
            assert!(parse(bad, none).is_err(), "{bad}");
        }
        let slurm = |v: &str| match v {
            "SLURM_ARRAY_TASK_ID" => Some("11".to_string()),
            "SLURM_ARRAY_TASK_MIN" => Some("10".to_string()),
            "SLURM_ARRAY_TASK_COUNT" => Some("4".to_string()),
            _ => None,
        };
        assert_eq!(parse("env", slurm), Ok((2, 4)));
        let k8s = |v: &str| (v == "JOB_COMPLETION_INDEX").then(|| "0".to_string());
        assert_eq!(parse("env/8", k8s), Ok((1, 8)));
        assert!(parse("env", k8s).unwrap_err().contains("env/N"));
    }
}
