//! `cpt sweep`: one campaign per point of a grid of mission-file keys, for
//! tuning the strategy: every point flies the same scenarios and seeds, so
//! the points differ by their keys alone.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use cpt::campaign::{self, BenchReport, Stats};
use cpt_protocol::config::MissionConfig;

use super::bench::{shard_of, write_outputs, CampaignArgs, Progress};
use super::{create_dir, failed, invalid, load_mission, CmdResult};

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub merge: Option<SweepCmd>,
    /// A mission-file key and the values it takes, `SECTION.KEY=V1,V2,...`
    /// (each value as TOML writes it: 10.0, "map", true); repeated, the
    /// grid is every combination.
    #[arg(long = "set", value_name = "KEY=V1,V2,...", required = true)]
    pub set: Vec<String>,
    /// Run only the K-th of N disjoint slices of the grid's points (`K/N`;
    /// point i is in slice i mod N + 1), or `env`, `env/N` as for `cpt
    /// bench --shard`; `cpt sweep merge` joins the slices.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    #[command(flatten)]
    pub campaign: CampaignArgs,
    /// Output directory: sweep.csv, sweep.json, success.png and one
    /// directory per point (its mission.toml, bench.json and runs.csv).
    #[arg(long, default_value = "out/sweep")]
    pub out: PathBuf,
    /// How the simulated vehicle reaches the planner: `ipc` (raw values)
    /// or `bytes` (through the vehicle's byte formats, as `cpt sim
    /// --interface bytes`).
    #[arg(long, value_enum, default_value_t = cpt::lockstep::Link::Ipc)]
    pub interface: cpt::lockstep::Link,
}

#[derive(clap::Subcommand, Debug)]
pub enum SweepCmd {
    /// Join the outputs of `cpt sweep --shard K/N` runs into one sweep.csv,
    /// sweep.json and success.png.
    Merge {
        /// The shards' output directories (each holds sweep.json).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Where the joined outputs go.
        #[arg(long, default_value = "out/sweep")]
        out: PathBuf,
    },
}

/// One key of the grid and its values, as given.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct Axis {
    key: String,
    values: Vec<String>,
}

/// One point's result.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Point {
    index: usize,
    /// The value of each axis, in the axes' order.
    values: Vec<String>,
    stats: Stats,
}

/// sweep.json.
#[derive(serde::Serialize, serde::Deserialize)]
struct SweepFile {
    config: String,
    scenarios: Vec<String>,
    first_seed: u64,
    runs_per_scenario: u64,
    success_radius_m: f64,
    /// Raw readings or the byte formats (files before it had only raw).
    #[serde(default)]
    interface: cpt::lockstep::Link,
    axes: Vec<Axis>,
    points_in_grid: usize,
    shard: Option<[u64; 2]>,
    points: Vec<Point>,
}

/// `SECTION.KEY=V1,V2,...` as an axis. Values are split at commas outside
/// brackets and quotes, so arrays and strings with commas stay whole.
fn parse_axis(text: &str) -> Result<Axis, String> {
    let bad = |why: &str| format!("--set {text:?}: {why} (expected SECTION.KEY=V1,V2,...)");
    let (key, values) = text.split_once('=').ok_or_else(|| bad("no '='"))?;
    let key = key.trim();
    if key.split('.').count() < 2 || key.split('.').any(|p| p.trim().is_empty()) {
        return Err(bad(&format!("key {key:?} is not SECTION.KEY")));
    }
    let (mut out, mut cur, mut depth, mut quote) = (Vec::new(), String::new(), 0i32, false);
    for c in values.chars() {
        match c {
            '"' => quote = !quote,
            '[' | '{' if !quote => depth += 1,
            ']' | '}' if !quote => depth -= 1,
            ',' if !quote && depth == 0 => {
                out.push(std::mem::take(&mut cur).trim().to_string());
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur.trim().to_string());
    if out.iter().any(String::is_empty) {
        return Err(bad("an empty value"));
    }
    for v in &out {
        toml_value(v).map_err(|e| bad(&format!("value {v}: {e}")))?;
    }
    Ok(Axis {
        key: key.to_string(),
        values: out,
    })
}

fn toml_value(text: &str) -> Result<toml::Value, String> {
    let t: toml::Table =
        toml::from_str(&format!("v = {text}")).map_err(|e| e.message().to_string())?;
    t.get("v").cloned().ok_or_else(|| "no value".to_string())
}

/// The base mission's text with each `(key, value)` set (sections made as
/// needed).
fn with_keys(base: &str, keys: &[(&str, &str)]) -> Result<String, String> {
    let mut doc: toml::Table = toml::from_str(base).map_err(|e| e.to_string())?;
    for (key, value) in keys {
        let parts: Vec<&str> = key.split('.').map(str::trim).collect();
        let (last, sections) = parts.split_last().ok_or("empty key")?;
        let mut table = &mut doc;
        for s in sections {
            table = table
                .entry(s.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .ok_or_else(|| format!("{key}: {s} is not a section"))?;
        }
        table.insert(last.to_string(), toml_value(value)?);
    }
    toml::to_string(&doc).map_err(|e| e.to_string())
}

/// Every point of the grid: its index and the value of each axis (the last
/// axis varies fastest).
fn grid(axes: &[Axis]) -> Vec<Vec<String>> {
    let mut points = vec![Vec::new()];
    for a in axes {
        points = points
            .into_iter()
            .flat_map(|p| {
                a.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(v.clone());
                    q
                })
            })
            .collect();
    }
    points
}

fn label(axes: &[Axis], values: &[String]) -> String {
    axes.iter()
        .zip(values)
        .map(|(a, v)| format!("{}={v}", a.key.rsplit('.').next().unwrap_or(&a.key)))
        .collect::<Vec<_>>()
        .join(" ")
}

pub fn run(a: &Args) -> CmdResult {
    if let Some(SweepCmd::Merge { shards, out }) = &a.merge {
        return merge(shards, out);
    }
    let axes = a
        .set
        .iter()
        .map(|s| parse_axis(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(invalid)?;
    if let Some(dup) = axes
        .iter()
        .enumerate()
        .find(|(i, x)| axes[..*i].iter().any(|y| y.key == x.key))
    {
        return Err(invalid(format!(
            "--set {}: the key is given twice",
            dup.1.key
        )));
    }
    let shard = shard_of(a.shard.as_deref())?;
    let c = &a.campaign;
    let radius = c.radius()?;
    let base = std::fs::read_to_string(&c.config)
        .map_err(|e| invalid(format!("{}: {e}", c.config.display())))?;
    // The base must be valid on its own: an error then is the file's, not
    // a point's.
    load_mission(&c.config)?;
    let all = grid(&axes);
    // Every point's mission is built and checked before anything flies.
    let mut missions = Vec::new();
    for (i, values) in all.iter().enumerate() {
        let keys: Vec<(&str, &str)> = axes
            .iter()
            .zip(values)
            .map(|(x, v)| (x.key.as_str(), v.as_str()))
            .collect();
        let name = format!("{} with {}", c.config.display(), label(&axes, values));
        let text = with_keys(&base, &keys).map_err(|e| invalid(format!("{name}: {e}")))?;
        let cfg = MissionConfig::from_toml_str(&text, Path::new(&name)).map_err(invalid)?;
        missions.push((i, values.clone(), text, cfg));
    }
    if let Some((k, n)) = shard {
        missions.retain(|(i, ..)| *i as u64 % n == k - 1);
    }
    let kernels = c.kernels.isa()?;
    let jobs = c.jobs();
    create_dir(&a.out)?;
    let total = missions.len() * c.scenario.len() * c.runs as usize;
    let progress = Progress::new(total, c.quiet);
    let mut points = Vec::new();
    let mut done = 0usize;
    for (i, values, text, cfg) in &missions {
        let entries = c.entries(cfg)?;
        let dir = a.out.join(format!("point-{i:03}"));
        create_dir(&dir)?;
        let mission_path = dir.join("mission.toml");
        std::fs::write(&mission_path, text)
            .map_err(|e| failed(format!("{}: cannot write: {e}", mission_path.display())))?;
        let plan = campaign::Plan {
            mission: cfg,
            entries: &entries,
            runs: c.runs,
            first_seed: c.seed,
            success_radius_m: radius,
            shard: None,
            link: a.interface,
        };
        let wall = Instant::now();
        let offset = done;
        let rows = campaign::run(&plan, jobs, kernels, &|k| progress.tick(offset + k))
            .map_err(|e| invalid(e.to_string()))?;
        done += rows.len();
        let wall_s = wall.elapsed().as_secs_f64();
        let (per, overall) = campaign::summarise(&rows);
        let report = BenchReport {
            config: mission_path.display().to_string(),
            false_declaration_m: campaign::FALSE_DECLARATION_M,
            first_seed: c.seed,
            hil: None,
            interface: a.interface,
            missions_per_second: rows.len() as f64 / wall_s,
            overall: &overall,
            runs_per_scenario: c.runs,
            scenarios: &per,
            success_radius_m: radius,
            wall_jobs: jobs,
            wall_kernels: kernels.name().to_string(),
            wall_time_s: wall_s,
        };
        write_outputs(&dir, &report, &rows)?;
        points.push(Point {
            index: *i,
            values: values.clone(),
            stats: overall,
        });
    }
    let file = SweepFile {
        config: c.config.display().to_string(),
        scenarios: c.scenario.iter().map(|p| p.display().to_string()).collect(),
        first_seed: c.seed,
        runs_per_scenario: c.runs,
        success_radius_m: radius,
        interface: a.interface,
        axes,
        points_in_grid: all.len(),
        shard: shard.map(|(k, n)| [k, n]),
        points,
    };
    write_sweep(&a.out, &file)
}

/// sweep.json, sweep.csv and success.png of `file` into `out`; the table
/// on stdout.
fn write_sweep(out: &Path, file: &SweepFile) -> CmdResult {
    let json = out.join("sweep.json");
    let text = serde_json::to_string_pretty(file).map_err(failed)?;
    std::fs::write(&json, text + "\n")
        .map_err(|e| failed(format!("{}: cannot write: {e}", json.display())))?;
    let mut header: Vec<String> = vec!["point".into()];
    header.extend(file.axes.iter().map(|x| x.key.clone()));
    for h in [
        "runs",
        "successes",
        "success_rate",
        "success_ci95_low",
        "success_ci95_high",
        "declared_fraction",
        "declared_low_confidence",
        "false_declarations",
        "timeouts",
        "cage_aborts",
        "error_p50_m",
        "error_p90_m",
        "time_to_declare_p50_s",
    ] {
        header.push(h.into());
    }
    let o = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
    let rows = file.points.iter().map(|p| {
        let s = &p.stats;
        let mut r = vec![p.index.to_string()];
        r.extend(p.values.iter().cloned());
        r.extend([
            s.runs.to_string(),
            s.successes.to_string(),
            format!("{:.4}", s.success_rate),
            format!("{:.4}", s.success_ci95[0]),
            format!("{:.4}", s.success_ci95[1]),
            format!("{:.4}", s.declared_fraction),
            s.declared_low_confidence.to_string(),
            s.false_declarations.to_string(),
            s.timeouts.to_string(),
            s.cage_aborts.to_string(),
            o(s.error_m.p50),
            o(s.error_m.p90),
            o(s.time_to_declare_s.p50),
        ]);
        r
    });
    let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
    let csv = out.join("sweep.csv");
    std::fs::write(&csv, cpt::output::csv_text(&header_refs, rows))
        .map_err(|e| failed(format!("{}: cannot write: {e}", csv.display())))?;
    println!(
        "{:>5}  {:<40} {:>6} {:>8} {:>13} {:>6} {:>7} {:>8}",
        "point", "keys", "runs", "success", "95% CI", "false", "err p50", "t_decl"
    );
    let mut per = BTreeMap::new();
    for p in &file.points {
        let s = &p.stats;
        let name = label(&file.axes, &p.values);
        println!(
            "{:>5}  {:<40} {:>6} {:>7.1}% {:>6.1}-{:<5.1}% {:>6} {:>7} {:>8}",
            p.index,
            name,
            s.runs,
            100.0 * s.success_rate,
            100.0 * s.success_ci95[0],
            100.0 * s.success_ci95[1],
            s.false_declarations,
            s.error_m.p50.map_or("-".into(), |v| format!("{v:.1}")),
            s.time_to_declare_s
                .p50
                .map_or("-".into(), |v| format!("{v:.0}")),
        );
        per.insert(
            format!("{:03}: {}", p.index, p.values.join(" / ")),
            s.clone(),
        );
    }
    let keys: Vec<&str> = file.axes.iter().map(|x| x.key.as_str()).collect();
    cpt::charts::success(
        &per,
        &format!("success per point: {} (95 % Wilson)", keys.join(" / ")),
        &out.join("success.png"),
    )
    .map_err(failed)?;
    println!(
        "wrote {}, {} and success.png",
        json.display(),
        csv.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn merge(shards: &[PathBuf], out: &Path) -> CmdResult {
    let mut joined: Option<SweepFile> = None;
    for dir in shards {
        let path = dir.join("sweep.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| invalid(format!("{}: {e}", path.display())))?;
        let f: SweepFile = serde_json::from_str(&text)
            .map_err(|e| invalid(format!("{}: not a sweep.json: {e}", path.display())))?;
        let plan = |f: &SweepFile| {
            (
                f.config.clone(),
                f.scenarios.clone(),
                f.first_seed,
                f.runs_per_scenario,
                f.success_radius_m.to_bits(),
                f.interface,
                f.axes.clone(),
                f.points_in_grid,
            )
        };
        match &mut joined {
            None => joined = Some(f),
            Some(j) => {
                if plan(j) != plan(&f) {
                    return Err(invalid(format!(
                        "{}: another sweep (mission, scenarios, seeds, runs, interface or grid differ)",
                        path.display()
                    )));
                }
                for p in f.points {
                    if j.points.iter().any(|q| q.index == p.index) {
                        return Err(invalid(format!(
                            "{}: point {} is in two shards",
                            path.display(),
                            p.index
                        )));
                    }
                    j.points.push(p);
                }
            }
        }
    }
    let mut j = joined.ok_or_else(|| invalid("no shards"))?;
    j.points.sort_by_key(|p| p.index);
    let missing: Vec<usize> = (0..j.points_in_grid)
        .filter(|i| !j.points.iter().any(|p| p.index == *i))
        .collect();
    if !missing.is_empty() {
        return Err(invalid(format!("points {missing:?} are in no shard")));
    }
    j.shard = None;
    create_dir(out)?;
    write_sweep(out, &j)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_axis_splits_at_top_level_commas_only() {
        let a = parse_axis(r#"find.offsets = [1.0, 2.0],[3.0, 4.0]"#).unwrap();
        assert_eq!(a.values, ["[1.0, 2.0]", "[3.0, 4.0]"]);
        let a = parse_axis(r#"mission.name="a,b", "c""#).unwrap();
        assert_eq!(a.values, [r#""a,b""#, r#""c""#]);
        for bad in [
            "map.rise_length_m",
            "rise_length_m=1",
            "map.x=1,,2",
            "map.x=not toml",
        ] {
            assert!(parse_axis(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_grid_is_every_combination_last_axis_fastest() {
        let axes = [
            parse_axis("a.x=1,2").unwrap(),
            parse_axis("b.y=3,4,5").unwrap(),
        ];
        let g = grid(&axes);
        assert_eq!(g.len(), 6);
        assert_eq!(g[0], ["1", "3"]);
        assert_eq!(g[1], ["1", "4"]);
        assert_eq!(g[5], ["2", "5"]);
    }

    #[test]
    fn keys_are_set_in_their_sections_and_sections_made() {
        let text = with_keys(
            "[find]\nboundary_margin_m = 20.0\n",
            &[
                ("find.boundary_margin_m", "10.0"),
                ("verify.altitude_m", "1.0"),
            ],
        )
        .unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(t["find"]["boundary_margin_m"].as_float(), Some(10.0));
        assert_eq!(t["verify"]["altitude_m"].as_float(), Some(1.0));
        assert!(with_keys("find = 1\n", &[("find.x", "1")]).is_err());
    }
}
