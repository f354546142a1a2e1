//! `cpt-campaign`: Monte Carlo campaigns. N seeded lockstep missions per
//! scenario on J threads (or through the HIL stack, one after the other),
//! the statistics the CPT literature reports, their tables, files and
//! charts; campaigns split into shards and merged back ([`shard`]); a
//! sweep, one campaign per point of a grid of mission-file keys
//! ([`sweep`]). The missions themselves are `cpt-mission`'s.
//!
//! Results are collected by (scenario, seed) and every statistic is computed
//! from them in that order, so the same seeds give the same figures whatever
//! the thread count; only the `wall_`/throughput fields differ.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use cpt_protocol::MissionConfig;
use cpt_simulator::isa::Isa;
use cpt_simulator::{Geometry, Scenario};
use serde::Serialize;

use cpt_mission::lockstep::{self, Record, SetupError};
use cpt_mission::outcome::{MissionRun, Outcome};

pub mod charts;
mod error;
pub mod faults;
pub mod latency;
pub mod load;
pub mod shard;
pub mod sweep;

pub use error::CampaignError;

/// A declaration farther than this from the true source is false.
pub const FALSE_DECLARATION_M: f64 = 25.0;

/// One scenario of a campaign.
pub struct Entry {
    pub name: String,
    pub path: std::path::PathBuf,
    pub scenario: Scenario,
}

impl Entry {
    /// The scenario files, each read and checked against `mission`; each
    /// named by its file stem.
    pub fn load_all(
        paths: &[std::path::PathBuf],
        mission: &MissionConfig,
    ) -> Result<Vec<Entry>, CampaignError> {
        paths
            .iter()
            .map(|path| {
                Ok(Entry {
                    path: path.clone(),
                    name: path.file_stem().map_or_else(
                        || path.display().to_string(),
                        |s| s.to_string_lossy().into_owned(),
                    ),
                    scenario: Scenario::load_for(path, mission).map_err(CampaignError::invalid)?,
                })
            })
            .collect()
    }
}

/// The figures of one mission, one row of `runs.csv`.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Row {
    pub scenario: String,
    pub seed: u64,
    pub outcome: Outcome,
    pub success: bool,
    /// True-frame error (where a diver would look).
    pub error_m: Option<f64>,
    pub error_along_flow_m: Option<f64>,
    pub error_cross_flow_m: Option<f64>,
    /// Error against the source as the vehicle's navigation placed it at
    /// the declaration (lockstep only: the HIL stack does not publish the
    /// simulated navigation error).
    pub nav_frame_error_m: Option<f64>,
    pub time_to_first_detection_s: Option<f64>,
    pub time_to_declare_s: Option<f64>,
    pub path_length_m: f64,
    /// Whole mission, over the start-to-source distance.
    pub path_ratio: f64,
    pub path_to_declare_m: Option<f64>,
    /// To the declaration, over the start-to-source distance.
    pub path_ratio_to_declare: Option<f64>,
    pub track_outs: u64,
    pub reacquires: u64,
    pub find_reentries: u64,
    pub cage_overrides: u64,
    pub cage_aborts: u64,
    /// Declared at `declaration.at_time_s` without the rule agreeing.
    pub low_confidence: bool,
    /// The map's 95 % region at the declaration, and whether the true
    /// source lay in it (missions with a map).
    pub map_region_m2: Option<f64>,
    pub source_in_map_region: Option<bool>,
    /// The true source came within `flyby.swath_half_width_m` of the
    /// vehicle during the Fly-By (missions with a swath that flew it).
    pub source_in_swath: Option<bool>,
    /// What the mission flew (drawn from the campaign ranges or fixed).
    pub geometry: Option<Geometry>,
    /// True sources in the water.
    #[serde(default = "one")]
    pub sources: usize,
    /// Sources the mission declared.
    #[serde(default)]
    pub declared_sources: usize,
    /// True sources declared within the success radius, matched one to
    /// one, nearest pair first.
    #[serde(default)]
    pub sources_found: usize,
    /// Declarations farther than [`FALSE_DECLARATION_M`] from every true
    /// source.
    #[serde(default)]
    pub phantom_declarations: usize,
    /// Time of the last declaration (the first's is `time_to_declare_s`).
    #[serde(default)]
    pub time_to_last_declare_s: Option<f64>,
    /// Each declaration against its matched true source: (along, across
    /// the flow) m, for `declarations.png` (not a column of runs.csv).
    #[serde(default)]
    pub declaration_offsets_m: Vec<(f64, f64)>,
}

fn one() -> usize {
    1
}

impl Row {
    pub fn new(scenario: &str, run: &MissionRun, radius_m: f64, swath_m: Option<f64>) -> Row {
        let e = run.errors();
        let start_dist = run.start_distance_m().unwrap_or(f64::NAN);
        let score = run.score_sources(radius_m, FALSE_DECLARATION_M);
        Row {
            scenario: scenario.to_string(),
            seed: run.seed,
            outcome: run.outcome,
            // Every source found (one source: its declaration within the
            // radius, the figure single-source campaigns always reported).
            success: run.outcome == Outcome::Declared && score.all_found(),
            error_m: e.map(|e| e.0),
            error_along_flow_m: e.map(|e| e.1),
            error_cross_flow_m: e.map(|e| e.2),
            nav_frame_error_m: run.nav_frame_error_m(),
            time_to_first_detection_s: run.time_to_first_detection_s,
            time_to_declare_s: run.time_to_declare_s,
            path_length_m: run.path_length_m,
            path_ratio: run.path_length_m / start_dist,
            path_to_declare_m: run.path_to_declare_m,
            path_ratio_to_declare: run.path_to_declare_m.map(|p| p / start_dist),
            track_outs: run.counts.track_outs,
            reacquires: run.counts.reacquires,
            find_reentries: run.counts.find_reentries,
            cage_overrides: run.counts.cage_overrides,
            cage_aborts: run.counts.cage_aborts,
            low_confidence: run.low_confidence,
            map_region_m2: run.map_region_m2,
            source_in_map_region: run.source_in_map_region,
            source_in_swath: swath_m.zip(run.flyby_closest_m).map(|(w, d)| d <= w),
            geometry: run.geometry,
            sources: score.sources,
            declared_sources: score.declared,
            sources_found: score.found,
            phantom_declarations: score.phantoms,
            time_to_last_declare_s: score.time_to_last_s,
            declaration_offsets_m: score.offsets,
        }
    }

    /// As many declarations as true sources.
    pub fn count_correct(&self) -> bool {
        self.declared_sources == self.sources
    }
}

/// p50 / p90 / max of a sample (absent values left out).
#[derive(Clone, Debug, Serialize, serde::Deserialize, Default, schemars::JsonSchema)]
pub struct Spread {
    pub n: usize,
    pub p50: Option<f64>,
    pub p90: Option<f64>,
    /// The tail (nearest rank; the maximum below 100 values).
    #[serde(default)]
    pub p99: Option<f64>,
    pub max: Option<f64>,
}

impl Spread {
    pub fn of(values: impl Iterator<Item = Option<f64>>) -> Spread {
        let mut v: Vec<f64> = values.flatten().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let q = |q: f64| (!v.is_empty()).then(|| v[((v.len() - 1) as f64 * q).round() as usize]);
        Spread {
            n: v.len(),
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            max: v.last().copied(),
        }
    }
}

/// Share of `true` among the present values; None when none is present.
fn true_share(values: impl Iterator<Item = Option<bool>>) -> Option<f64> {
    let (n, k) = values
        .flatten()
        .fold((0usize, 0usize), |(n, k), b| (n + 1, k + usize::from(b)));
    (n > 0).then(|| k as f64 / n as f64)
}

/// Wilson score interval for `k` successes in `n` trials at 95 %.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * ((p * (1.0 - p) / n) + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The statistics of a set of missions.
#[derive(Clone, Debug, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Stats {
    pub runs: usize,
    pub declared: usize,
    /// Missions that declared before the time limit, over all.
    pub declared_fraction: f64,
    /// Missions that declared nothing (the time limit, an abort), over
    /// all: the probability of never finding a source.
    #[serde(default)]
    pub no_declaration_fraction: f64,
    /// Declarations made at `declaration.at_time_s` (low confidence).
    pub declared_low_confidence: usize,
    /// Declared missions with a map whose true source lay in the map's
    /// 95 % region, over the declared missions with a map.
    pub source_in_map_region_fraction: Option<f64>,
    pub map_region_m2: Spread,
    /// Missions that flew a Fly-By with a swath whose true source lay in
    /// it, over those missions.
    pub source_in_swath_fraction: Option<f64>,
    /// Missions in which every true source was found (one source: the
    /// declaration lay within the success radius).
    pub successes: usize,
    /// `successes` over all: equals `all_found_fraction`.
    pub success_rate: f64,
    pub success_ci95: [f64; 2],
    /// Declarations farther than `false_declaration_m` from every true
    /// source (equals `phantom_declarations`; one source: missions that
    /// declared that far off).
    pub false_declarations: usize,
    /// True sources over every mission.
    pub sources: usize,
    /// Declarations over every mission.
    pub declared_sources: usize,
    /// True sources declared within the success radius (matched one to
    /// one), over every mission.
    pub sources_found: usize,
    /// `sources_found / sources`.
    pub source_success_rate: f64,
    pub source_success_ci95: [f64; 2],
    /// Missions in which every true source was found, over all.
    pub all_found_fraction: f64,
    /// Declarations farther than `false_declaration_m` from every true
    /// source.
    pub phantom_declarations: usize,
    /// Missions that declared as many sources as there were, over all.
    pub count_correct_fraction: f64,
    /// Time to the last declaration of each mission that declared.
    pub time_to_last_declare_s: Spread,
    pub aborted: usize,
    pub timeouts: usize,
    pub error_m: Spread,
    /// Absolute along-flow error (the signed one is in runs.csv).
    pub error_along_flow_m: Spread,
    pub error_cross_flow_m: Spread,
    /// Error against the source in the vehicle's own navigation frame.
    pub nav_frame_error_m: Spread,
    /// Missions whose first declaration lay within 2, 5 and 10 m of its
    /// nearest true source, over all missions (a mission that declared
    /// nothing is within none): where a diver would look ...
    #[serde(default)]
    pub within_2m: f64,
    #[serde(default)]
    pub within_5m: f64,
    #[serde(default)]
    pub within_10m: f64,
    /// ... and against the source where the vehicle's navigation placed
    /// it (the part of the error that is the planner's, not the
    /// navigation's bias). Lockstep campaigns only: 0 where the runs carry
    /// no navigation-frame error (HIL).
    #[serde(default)]
    pub nav_frame_within_2m: f64,
    #[serde(default)]
    pub nav_frame_within_5m: f64,
    #[serde(default)]
    pub nav_frame_within_10m: f64,
    /// Within the success radius in the navigation frame, over all.
    #[serde(default)]
    pub nav_frame_success_rate: f64,
    pub time_to_first_detection_s: Spread,
    pub time_to_declare_s: Spread,
    pub path_ratio: Spread,
    pub path_ratio_to_declare: Spread,
    pub track_outs: u64,
    pub reacquires: u64,
    pub find_reentries: u64,
    pub cage_overrides: u64,
    pub cage_aborts: u64,
}

impl Stats {
    /// The figures of `rows`, scored (where a row does not carry its own
    /// score) against `radius_m`.
    pub fn of(rows: &[&Row], radius_m: f64) -> Stats {
        let n = rows.len();
        let successes = rows.iter().filter(|r| r.success).count();
        let declared = rows
            .iter()
            .filter(|r| r.outcome == Outcome::Declared)
            .count();
        let frac = |k: usize| if n > 0 { k as f64 / n as f64 } else { 0.0 };
        let sources: usize = rows.iter().map(|r| r.sources).sum();
        let found: usize = rows.iter().map(|r| r.sources_found).sum();
        let phantoms: usize = rows.iter().map(|r| r.phantom_declarations).sum();
        let within = |err: fn(&Row) -> Option<f64>, m: f64| {
            frac(
                rows.iter()
                    .filter(|r| err(r).is_some_and(|e| e <= m))
                    .count(),
            )
        };
        let true_frame: fn(&Row) -> Option<f64> = |r| r.error_m;
        let nav_frame: fn(&Row) -> Option<f64> = |r| r.nav_frame_error_m;
        Stats {
            runs: n,
            declared,
            declared_fraction: frac(declared),
            no_declaration_fraction: frac(n - declared),
            declared_low_confidence: rows.iter().filter(|r| r.low_confidence).count(),
            source_in_map_region_fraction: true_share(rows.iter().map(|r| r.source_in_map_region)),
            map_region_m2: Spread::of(rows.iter().map(|r| r.map_region_m2)),
            source_in_swath_fraction: true_share(rows.iter().map(|r| r.source_in_swath)),
            successes,
            success_rate: frac(successes),
            success_ci95: wilson95(successes, n),
            false_declarations: phantoms,
            sources,
            declared_sources: rows.iter().map(|r| r.declared_sources).sum(),
            sources_found: found,
            source_success_rate: if sources > 0 {
                found as f64 / sources as f64
            } else {
                0.0
            },
            source_success_ci95: wilson95(found, sources),
            all_found_fraction: frac(successes),
            phantom_declarations: phantoms,
            count_correct_fraction: frac(rows.iter().filter(|r| r.count_correct()).count()),
            time_to_last_declare_s: Spread::of(rows.iter().map(|r| r.time_to_last_declare_s)),
            aborted: rows
                .iter()
                .filter(|r| r.outcome == Outcome::Aborted)
                .count(),
            timeouts: rows
                .iter()
                .filter(|r| r.outcome == Outcome::Timeout)
                .count(),
            error_m: Spread::of(rows.iter().map(|r| r.error_m)),
            error_along_flow_m: Spread::of(rows.iter().map(|r| r.error_along_flow_m.map(f64::abs))),
            error_cross_flow_m: Spread::of(rows.iter().map(|r| r.error_cross_flow_m.map(f64::abs))),
            nav_frame_error_m: Spread::of(rows.iter().map(|r| r.nav_frame_error_m)),
            within_2m: within(true_frame, 2.0),
            within_5m: within(true_frame, 5.0),
            within_10m: within(true_frame, 10.0),
            nav_frame_within_2m: within(nav_frame, 2.0),
            nav_frame_within_5m: within(nav_frame, 5.0),
            nav_frame_within_10m: within(nav_frame, 10.0),
            nav_frame_success_rate: within(nav_frame, radius_m),
            time_to_first_detection_s: Spread::of(rows.iter().map(|r| r.time_to_first_detection_s)),
            time_to_declare_s: Spread::of(rows.iter().map(|r| r.time_to_declare_s)),
            path_ratio: Spread::of(rows.iter().map(|r| Some(r.path_ratio))),
            path_ratio_to_declare: Spread::of(rows.iter().map(|r| r.path_ratio_to_declare)),
            track_outs: rows.iter().map(|r| r.track_outs).sum(),
            reacquires: rows.iter().map(|r| r.reacquires).sum(),
            find_reentries: rows.iter().map(|r| r.find_reentries).sum(),
            cage_overrides: rows.iter().map(|r| r.cage_overrides).sum(),
            cage_aborts: rows.iter().map(|r| r.cage_aborts).sum(),
        }
    }
}

/// What a campaign flies: `runs` missions per scenario with seeds
/// `first_seed..first_seed + runs`, scored against `success_radius_m`.
#[derive(Clone, Copy)]
pub struct Plan<'a> {
    pub mission: &'a MissionConfig,
    pub entries: &'a [Entry],
    pub runs: u64,
    pub first_seed: u64,
    pub success_radius_m: f64,
    /// Run only the K-th of N disjoint slices `(K, N)`, K from 1: mission
    /// `i` of the ordered (scenario, seed) list belongs to slice
    /// `i % N + 1`.
    pub shard: Option<(u64, u64)>,
    /// How the simulated vehicle reaches the planner.
    pub link: cpt_mission::lockstep::Link,
}

impl Plan<'_> {
    /// The Fly-By's imaging swath, when the mission has one.
    fn swath_m(&self) -> Option<f64> {
        self.mission.flyby.and_then(|f| f.swath_half_width_m)
    }

    /// Seed of mission `i` of a scenario.
    fn seed(&self, i: u64) -> u64 {
        self.first_seed.wrapping_add(i)
    }
}

/// Run the plan's missions in-process on `jobs` threads, the simulator's
/// kernels in variant `kernels` (results do not depend on it); `progress`
/// is called after each mission with the number done. Rows come back
/// ordered by scenario, then seed.
pub fn run(
    plan: &Plan<'_>,
    jobs: usize,
    kernels: Isa,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<Row>, SetupError> {
    let record = Record {
        kernels: Some(kernels),
        link: plan.link,
        ..Record::default()
    };
    let tasks: Vec<(usize, u64)> = (0..plan.entries.len())
        .flat_map(|e| (0..plan.runs).map(move |i| (e, plan.seed(i))))
        .enumerate()
        .filter(|(i, _)| plan.shard.is_none_or(|(k, n)| *i as u64 % n == k - 1))
        .map(|(_, t)| t)
        .collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<(usize, Result<Row, SetupError>)>> =
        Mutex::new(Vec::with_capacity(tasks.len()));
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(e, seed)) = tasks.get(i) else {
                    break;
                };
                let entry = &plan.entries[e];
                let row = lockstep::run(plan.mission, &entry.scenario, seed, record)
                    .map(|r| Row::new(&entry.name, &r, plan.success_radius_m, plan.swath_m()));
                results
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push((i, row));
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// The plan's missions through the real four-process stack (`cpt run`
/// with the mission file `config`), one after the other: the HIL bench.
/// Each mission's outputs go to `<out>/hil/<scenario>-<seed>/`.
pub fn run_hil(
    plan: &Plan<'_>,
    config: &std::path::Path,
    warp: f64,
    sync: bool,
    bytes: &ByteOptions,
    out: &std::path::Path,
    progress: &dyn Fn(usize),
) -> Result<Vec<Row>, String> {
    let signals = cpt_runtime::daemon::Signals::install().map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for entry in plan.entries {
        for i in 0..plan.runs {
            if signals.stop_requested() {
                return Err("interrupted".into());
            }
            let s = plan.seed(i);
            let opts = cpt_mission::hil::RunOptions {
                config: config.to_path_buf(),
                scenario: entry.path.clone(),
                seed: s,
                warp,
                sync,
                bytes: plan.link == cpt_mission::lockstep::Link::Bytes,
                byte_faults: bytes.faults.clone(),
                record_bytes: bytes.record,
                out: out.join("hil").join(format!("{}-{s}", entry.name)),
                ipc_root: cpt_runtime::ipc::default_ipc_root(),
                domain: None,
                progress: cpt_mission::hil::Progress::Quiet,
            };
            let res = cpt_mission::hil::run(&opts, plan.mission, &signals)?;
            if res.domain.leftovers().is_empty() {
                // Nothing runs in the mission's domain any more: remove
                // iceoryx2's node counter as well.
                res.domain.purge();
            }
            rows.push(Row::new(
                &entry.name,
                &res.run,
                plan.success_radius_m,
                plan.swath_m(),
            ));
            progress(rows.len());
        }
    }
    Ok(rows)
}

/// Statistics per scenario and over all.
pub fn summarise(rows: &[Row], radius_m: f64) -> (BTreeMap<String, Stats>, Stats) {
    let mut by: BTreeMap<String, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        by.entry(r.scenario.clone()).or_default().push(r);
    }
    let per = by
        .iter()
        .map(|(k, v)| (k.clone(), Stats::of(v, radius_m)))
        .collect();
    let all: Vec<&Row> = rows.iter().collect();
    (per, Stats::of(&all, radius_m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_published_7_of_8() {
        let [lo, hi] = wilson95(7, 8);
        assert!(
            (lo - 0.529).abs() < 0.005 && (hi - 0.978).abs() < 0.005,
            "{lo} {hi}"
        );
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
        let [lo, hi] = wilson95(500, 500);
        assert!(lo > 0.99 && hi == 1.0);
    }

    #[test]
    fn spread_ignores_missing_values() {
        let s = Spread::of([Some(3.0), None, Some(1.0), Some(2.0), Some(f64::NAN)].into_iter());
        assert_eq!(s.n, 3);
        assert_eq!((s.p50, s.max), (Some(2.0), Some(3.0)));
        assert_eq!(Spread::of(std::iter::empty()).p50, None);
    }

    #[test]
    fn the_tail_is_the_nearest_rank_of_the_99th_percentile() {
        let s = Spread::of((1..=1000).map(|i| Some(f64::from(i))));
        assert_eq!(
            (s.p50, s.p90, s.p99),
            (Some(501.0), Some(900.0), Some(990.0))
        );
        // Below a hundred values the tail is the largest.
        let s = Spread::of((1..=40).map(|i| Some(f64::from(i))));
        assert_eq!(s.p99, Some(40.0));
    }
}

/// `bench.json`. Fields in alphabetical order (the order the file has
/// always had).
#[derive(Serialize, schemars::JsonSchema)]
pub struct BenchReport<'a> {
    /// `cpt bench --baseline`: the same missions (scenarios and seeds, so
    /// the same plumes) flown with another mission file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Baseline<'a>>,
    pub config: String,
    pub false_declaration_m: f64,
    pub first_seed: u64,
    /// HIL campaigns: the stack's time warp, or synchronous.
    pub hil: Option<HilMode>,
    /// Raw readings (`ipc`) or the vehicle's byte formats (`bytes`).
    pub interface: cpt_mission::lockstep::Link,
    pub missions_per_second: f64,
    pub overall: &'a Stats,
    pub runs_per_scenario: u64,
    pub scenarios: &'a BTreeMap<String, Stats>,
    pub success_radius_m: f64,
    pub wall_jobs: usize,
    pub wall_kernels: String,
    pub wall_time_s: f64,
}

/// The figures of a campaign's baseline: its mission file and statistics.
#[derive(Serialize, schemars::JsonSchema)]
pub struct Baseline<'a> {
    pub config: String,
    pub overall: &'a Stats,
    pub scenarios: &'a BTreeMap<String, Stats>,
    pub wall_time_s: f64,
}

/// bench.json and runs.csv into `out`; their paths.
pub fn write_outputs(
    out: &std::path::Path,
    report: &BenchReport<'_>,
    rows: &[Row],
) -> Result<(std::path::PathBuf, std::path::PathBuf), CampaignError> {
    let bench_json = out.join("bench.json");
    let csv = out.join("runs.csv");
    let json =
        serde_json::to_string_pretty(report).map_err(|e| CampaignError::Failed(e.to_string()))?;
    error::write(&bench_json, json + "\n")?;
    error::write(&csv, runs_csv(rows))?;
    Ok((bench_json, csv))
}

/// The baseline's runs (`cpt bench --baseline`) as `runs-baseline.csv`
/// in `out`; its path.
pub fn write_baseline_rows(
    out: &std::path::Path,
    rows: &[Row],
) -> Result<std::path::PathBuf, CampaignError> {
    let csv = out.join("runs-baseline.csv");
    error::write(&csv, runs_csv(rows))?;
    Ok(csv)
}

/// The mission's figures beside its baseline's on the same missions, with
/// the ratio of the times (mission over baseline: below 1 is faster). The
/// percentiles are of each one's declared missions; the paired line is the
/// median, over the missions both declared within the success radius, of
/// each mission's time over the baseline's on the same plume.
pub fn compare(ours: &Stats, base: &Stats, our_rows: &[Row], base_rows: &[Row]) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{:<34} {:>9} {:>9} {:>7}",
        "", "mission", "baseline", "ratio"
    );
    let pct = |name: &str, a: f64, b: f64, t: &mut String| {
        let _ = writeln!(t, "{name:<34} {:>8.1}% {:>8.1}%", a * 100.0, b * 100.0);
    };
    pct(
        "declared",
        ours.declared_fraction,
        base.declared_fraction,
        &mut t,
    );
    pct(
        "within 10 m (true frame)",
        ours.within_10m,
        base.within_10m,
        &mut t,
    );
    pct(
        "within 5 m (true frame)",
        ours.within_5m,
        base.within_5m,
        &mut t,
    );
    pct(
        "within 10 m (navigation frame)",
        ours.nav_frame_within_10m,
        base.nav_frame_within_10m,
        &mut t,
    );
    pct(
        "within 5 m (navigation frame)",
        ours.nav_frame_within_5m,
        base.nav_frame_within_5m,
        &mut t,
    );
    let _ = writeln!(
        t,
        "{:<34} {:>9} {:>9}",
        "false (> 25 m)", ours.false_declarations, base.false_declarations
    );
    let times = [
        (
            "time to declare p50 (s)",
            ours.time_to_declare_s.p50,
            base.time_to_declare_s.p50,
        ),
        (
            "time to declare p90 (s)",
            ours.time_to_declare_s.p90,
            base.time_to_declare_s.p90,
        ),
        (
            "time to declare p99 (s)",
            ours.time_to_declare_s.p99,
            base.time_to_declare_s.p99,
        ),
    ];
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
    for (name, a, b) in times {
        let ratio = a.zip(b).filter(|(_, b)| *b > 0.0).map(|(a, b)| a / b);
        let ratio = ratio.map_or("-".to_string(), |r| format!("{r:.2}"));
        let _ = writeln!(t, "{name:<34} {:>9} {:>9} {:>7}", fmt(a), fmt(b), ratio);
    }
    let key = |r: &Row| (r.scenario.clone(), r.seed);
    let theirs: BTreeMap<_, f64> = base_rows
        .iter()
        .filter(|r| r.success)
        .filter_map(|r| r.time_to_declare_s.map(|t| (key(r), t)))
        .collect();
    let paired = Spread::of(our_rows.iter().filter(|r| r.success).map(|r| {
        let mine = r.time_to_declare_s?;
        let base = theirs.get(&key(r)).filter(|b| **b > 0.0)?;
        Some(mine / base)
    }));
    let _ = writeln!(
        t,
        "{:<34} {:>9} {:>9} {:>7}",
        format!("same plume, both found ({})", paired.n),
        "",
        "",
        paired.p50.map_or("-".to_string(), |r| format!("{r:.2}"))
    );
    t
}

/// A HIL campaign over the byte interface: the faults injected into
/// every mission's bytes, and whether the daemons record them.
#[derive(Clone, Debug, Default)]
pub struct ByteOptions {
    pub faults: Vec<cpt_protocol::interface::ByteFault>,
    pub record: bool,
}

/// How a HIL campaign ran the stack.
#[derive(Clone, Copy, Debug, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct HilMode {
    pub speed: f64,
    pub sync: bool,
}

/// The per-scenario table `cpt bench` prints.
pub fn table(per: &BTreeMap<String, Stats>, overall: &Stats) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{:<16} {:>5} {:>8} {:>8} {:>15} {:>6} {:>7} {:>7} {:>9}",
        "scenario",
        "runs",
        "declared",
        "success",
        "95% CI",
        "false",
        "err p50",
        "err p90",
        "t_decl p50"
    );
    // Several sources: their columns after the single-source ones.
    let multi = overall.sources > overall.runs;
    if multi {
        t.pop();
        let _ = writeln!(
            t,
            " {:>8} {:>8} {:>6} {:>9}",
            "src ok", "count ok", "phant", "t_last p50"
        );
    }
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
    let overall_name = "overall".to_string();
    for (name, s) in per.iter().chain(std::iter::once((&overall_name, overall))) {
        let _ = writeln!(
            t,
            "{:<16} {:>5} {:>7.1}% {:>7.1}% {:>6.1}-{:<6.1}% {:>6} {:>7} {:>7} {:>9}",
            name,
            s.runs,
            s.declared_fraction * 100.0,
            s.success_rate * 100.0,
            s.success_ci95[0] * 100.0,
            s.success_ci95[1] * 100.0,
            s.false_declarations,
            fmt(s.error_m.p50),
            fmt(s.error_m.p90),
            fmt(s.time_to_declare_s.p50)
        );
        if multi {
            t.pop();
            let _ = writeln!(
                t,
                " {:>7.1}% {:>7.1}% {:>6} {:>9}",
                s.source_success_rate * 100.0,
                s.count_correct_fraction * 100.0,
                s.phantom_declarations,
                fmt(s.time_to_last_declare_s.p50)
            );
        }
    }
    t
}

/// `runs.csv`: one row per mission.
pub fn runs_csv(rows: &[Row]) -> String {
    let o = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
    cpt_mission::output::csv_text(
        &[
            "scenario",
            "seed",
            "outcome",
            "success",
            "error_m",
            "error_along_flow_m",
            "error_cross_flow_m",
            "nav_frame_error_m",
            "time_to_first_detection_s",
            "time_to_declare_s",
            "path_length_m",
            "path_ratio",
            "path_to_declare_m",
            "path_ratio_to_declare",
            "track_outs",
            "reacquires",
            "find_reentries",
            "cage_overrides",
            "cage_aborts",
            "low_confidence",
            "map_region_m2",
            "source_in_map_region",
            "source_in_swath",
            "flow_speed_mps",
            "flow_direction_deg",
            "source_x_m",
            "source_y_m",
            "start_x_m",
            "start_y_m",
            "start_heading_deg",
            "altitude_m",
            "altitude_bias",
            "sources",
            "declared_sources",
            "sources_found",
            "phantom_declarations",
            "time_to_last_declare_s",
        ],
        rows.iter().map(|r| {
            let g = r.geometry;
            let gf = |f: fn(&Geometry) -> f64, digits: usize| {
                g.as_ref()
                    .map_or(String::new(), |g| format!("{:.*}", digits, f(g)))
            };
            [
                r.scenario.clone(),
                r.seed.to_string(),
                r.outcome.to_string(),
                r.success.to_string(),
                o(r.error_m),
                o(r.error_along_flow_m),
                o(r.error_cross_flow_m),
                o(r.nav_frame_error_m),
                o(r.time_to_first_detection_s),
                o(r.time_to_declare_s),
                format!("{:.1}", r.path_length_m),
                format!("{:.3}", r.path_ratio),
                r.path_to_declare_m
                    .map_or(String::new(), |v| format!("{v:.1}")),
                o(r.path_ratio_to_declare),
                r.track_outs.to_string(),
                r.reacquires.to_string(),
                r.find_reentries.to_string(),
                r.cage_overrides.to_string(),
                r.cage_aborts.to_string(),
                r.low_confidence.to_string(),
                r.map_region_m2.map_or(String::new(), |v| format!("{v:.0}")),
                r.source_in_map_region
                    .map_or(String::new(), |b| b.to_string()),
                r.source_in_swath.map_or(String::new(), |b| b.to_string()),
                gf(|g| g.flow_speed_mps, 4),
                gf(|g| g.flow_direction_deg, 2),
                gf(|g| g.source_x_m, 2),
                gf(|g| g.source_y_m, 2),
                gf(|g| g.start_x_m, 2),
                gf(|g| g.start_y_m, 2),
                gf(|g| g.start_heading_deg, 2),
                gf(|g| g.altitude_m, 3),
                g.map_or(String::new(), |g| g.altitude_bias.to_string()),
                r.sources.to_string(),
                r.declared_sources.to_string(),
                r.sources_found.to_string(),
                r.phantom_declarations.to_string(),
                o(r.time_to_last_declare_s),
            ]
        }),
    )
}
