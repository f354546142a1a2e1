//! A sweep: one campaign per point of a grid of mission-file keys, for
//! tuning the strategy. Every point flies the same scenarios and seeds, so
//! the points differ by their keys alone. Points are planned and checked
//! before anything flies; a sweep shards by point and merges back.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use cpt_protocol::config::MissionConfig;
use cpt_simulator::isa::Isa;

use crate::error::{create_dir, write as write_file};
use crate::{BenchReport, CampaignError, Entry, Plan, Stats};

/// One key of the grid and its values, as given.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Axis {
    pub key: String,
    pub values: Vec<String>,
}

/// One point's result.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Point {
    pub index: usize,
    /// The value of each axis, in the axes' order.
    pub values: Vec<String>,
    pub stats: Stats,
}

/// sweep.json.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct SweepFile {
    pub config: String,
    pub scenarios: Vec<String>,
    pub first_seed: u64,
    pub runs_per_scenario: u64,
    pub success_radius_m: f64,
    /// Raw readings or the byte formats (files before it had only raw).
    #[serde(default)]
    pub interface: cpt_mission::lockstep::Link,
    pub axes: Vec<Axis>,
    pub points_in_grid: usize,
    pub shard: Option<[u64; 2]>,
    pub points: Vec<Point>,
}

/// `SECTION.KEY=V1,V2,...` as an axis. Values are split at commas outside
/// brackets and quotes, so arrays and strings with commas stay whole.
pub fn parse_axis(text: &str) -> Result<Axis, String> {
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
pub fn with_keys(base: &str, keys: &[(&str, &str)]) -> Result<String, String> {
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
pub fn grid(axes: &[Axis]) -> Vec<Vec<String>> {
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

pub fn label(axes: &[Axis], values: &[String]) -> String {
    axes.iter()
        .zip(values)
        .map(|(a, v)| format!("{}={v}", a.key.rsplit('.').next().unwrap_or(&a.key)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// A sweep to fly: the base mission, the axes, the campaign at each point.
pub struct Sweep<'a> {
    /// The base mission file (its keys are set per point).
    pub config: &'a Path,
    pub scenarios: &'a [PathBuf],
    pub axes: Vec<Axis>,
    pub runs: u64,
    pub first_seed: u64,
    pub success_radius_m: f64,
    pub link: cpt_mission::lockstep::Link,
    /// Only the K-th of N slices of the points (point i is in slice
    /// i mod N + 1).
    pub shard: Option<(u64, u64)>,
}

/// One point's mission, built and checked.
pub struct PointMission {
    pub index: usize,
    pub values: Vec<String>,
    /// The base mission's text with the point's keys set.
    pub text: String,
    pub mission: MissionConfig,
}

impl Sweep<'_> {
    /// Every point's mission (of this shard), built and checked against
    /// the mission rules before anything flies; the number of points in
    /// the whole grid.
    pub fn points(&self) -> Result<(Vec<PointMission>, usize), CampaignError> {
        if let Some(dup) = self
            .axes
            .iter()
            .enumerate()
            .find(|(i, x)| self.axes[..*i].iter().any(|y| y.key == x.key))
        {
            return Err(CampaignError::invalid(format!(
                "--set {}: the key is given twice",
                dup.1.key
            )));
        }
        let base = std::fs::read_to_string(self.config)
            .map_err(|e| CampaignError::invalid(format!("{}: {e}", self.config.display())))?;
        // The base must be valid on its own: an error then is the file's,
        // not a point's.
        MissionConfig::load(self.config).map_err(CampaignError::invalid)?;
        let all = grid(&self.axes);
        let mut missions = Vec::new();
        for (index, values) in all.iter().enumerate() {
            let keys: Vec<(&str, &str)> = self
                .axes
                .iter()
                .zip(values)
                .map(|(x, v)| (x.key.as_str(), v.as_str()))
                .collect();
            let name = format!(
                "{} with {}",
                self.config.display(),
                label(&self.axes, values)
            );
            let text = with_keys(&base, &keys)
                .map_err(|e| CampaignError::invalid(format!("{name}: {e}")))?;
            let mission = MissionConfig::from_toml_str(&text, Path::new(&name))
                .map_err(CampaignError::invalid)?;
            missions.push(PointMission {
                index,
                values: values.clone(),
                text,
                mission,
            });
        }
        if let Some((k, n)) = self.shard {
            missions.retain(|p| p.index as u64 % n == k - 1);
        }
        Ok((missions, all.len()))
    }

    /// Fly every point of `points` into `out/point-NNN/` (its mission.toml,
    /// bench.json and runs.csv) on `jobs` threads; `progress` is called
    /// with the missions done over the whole sweep.
    pub fn run(
        &self,
        points: &[PointMission],
        points_in_grid: usize,
        out: &Path,
        jobs: usize,
        kernels: Isa,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<SweepFile, CampaignError> {
        create_dir(out)?;
        let mut done_points = Vec::new();
        let mut done = 0usize;
        for p in points {
            let entries = Entry::load_all(self.scenarios, &p.mission)?;
            let dir = out.join(format!("point-{:03}", p.index));
            create_dir(&dir)?;
            let mission_path = dir.join("mission.toml");
            write_file(&mission_path, &p.text)?;
            let plan = Plan {
                mission: &p.mission,
                entries: &entries,
                runs: self.runs,
                first_seed: self.first_seed,
                success_radius_m: self.success_radius_m,
                shard: None,
                link: self.link,
            };
            let wall = Instant::now();
            let offset = done;
            let rows = crate::run(&plan, jobs, kernels, &|k| progress(offset + k))
                .map_err(CampaignError::invalid)?;
            done += rows.len();
            let wall_s = wall.elapsed().as_secs_f64();
            let (per, overall) = crate::summarise(&rows, plan.success_radius_m);
            let report = BenchReport {
                baseline: None,
                config: mission_path.display().to_string(),
                false_declaration_m: crate::FALSE_DECLARATION_M,
                first_seed: self.first_seed,
                hil: None,
                interface: self.link,
                missions_per_second: rows.len() as f64 / wall_s,
                overall: &overall,
                runs_per_scenario: self.runs,
                scenarios: &per,
                success_radius_m: self.success_radius_m,
                wall_jobs: jobs,
                wall_kernels: kernels.name().to_string(),
                wall_time_s: wall_s,
            };
            crate::write_outputs(&dir, &report, &rows)?;
            done_points.push(Point {
                index: p.index,
                values: p.values.clone(),
                stats: overall,
            });
        }
        Ok(SweepFile {
            config: self.config.display().to_string(),
            scenarios: self
                .scenarios
                .iter()
                .map(|p| p.display().to_string())
                .collect(),
            first_seed: self.first_seed,
            runs_per_scenario: self.runs,
            success_radius_m: self.success_radius_m,
            interface: self.link,
            axes: self.axes.clone(),
            points_in_grid,
            shard: self.shard.map(|(k, n)| [k, n]),
            points: done_points,
        })
    }
}

/// sweep.json, sweep.csv and success.png of `file` into `out`; the table
/// of the points, as `cpt sweep` prints it.
pub fn write(out: &Path, file: &SweepFile) -> Result<String, CampaignError> {
    let json = out.join("sweep.json");
    let text =
        serde_json::to_string_pretty(file).map_err(|e| CampaignError::Failed(e.to_string()))?;
    write_file(&json, text + "\n")?;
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
    write_file(&csv, cpt_mission::output::csv_text(&header_refs, rows))?;
    let mut table = format!(
        "{:>5}  {:<40} {:>6} {:>8} {:>13} {:>6} {:>7} {:>8}\n",
        "point", "keys", "runs", "success", "95% CI", "false", "err p50", "t_decl"
    );
    let mut per = BTreeMap::new();
    for p in &file.points {
        let s = &p.stats;
        let name = label(&file.axes, &p.values);
        let _ = writeln!(
            table,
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
    crate::charts::success(
        &per,
        &format!("success per point: {} (95 % Wilson)", keys.join(" / ")),
        &out.join("success.png"),
    )
    .map_err(|e| CampaignError::Failed(e.to_string()))?;
    let _ = writeln!(
        table,
        "wrote {}, {} and success.png",
        json.display(),
        csv.display()
    );
    Ok(table)
}

/// Join the sweep.json of each shard directory into the whole grid's.
pub fn merge(shards: &[PathBuf]) -> Result<SweepFile, CampaignError> {
    let mut joined: Option<SweepFile> = None;
    for dir in shards {
        let path = dir.join("sweep.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| CampaignError::invalid(format!("{}: {e}", path.display())))?;
        let f: SweepFile = serde_json::from_str(&text).map_err(|e| {
            CampaignError::invalid(format!("{}: not a sweep.json: {e}", path.display()))
        })?;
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
                    return Err(CampaignError::invalid(format!(
                        "{}: another sweep (mission, scenarios, seeds, runs, interface or grid differ)",
                        path.display()
                    )));
                }
                for p in f.points {
                    if j.points.iter().any(|q| q.index == p.index) {
                        return Err(CampaignError::invalid(format!(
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
    let mut j = joined.ok_or_else(|| CampaignError::invalid("no shards"))?;
    j.points.sort_by_key(|p| p.index);
    let missing: Vec<usize> = (0..j.points_in_grid)
        .filter(|i| !j.points.iter().any(|p| p.index == *i))
        .collect();
    if !missing.is_empty() {
        return Err(CampaignError::invalid(format!(
            "points {missing:?} are in no shard"
        )));
    }
    j.shard = None;
    Ok(j)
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
