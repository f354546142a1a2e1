//! `cpt bench`: same seeds give the same campaign figures, whatever the
//! thread count and the simulator's kernel variant; the outputs are all
//! written.

use std::path::Path;
use std::process::Command;

fn bench(jobs: &str, out: &Path) -> serde_json::Value {
    bench_with(jobs, out, &[])
}

/// Run `cpt` from the repository root; it must succeed without a panic.
fn cpt(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && !stderr.contains("panicked"),
        "cpt {args:?}: {stderr}"
    );
}

fn bench_with(jobs: &str, out: &Path, extra: &[&str]) -> serde_json::Value {
    let out_s = out.to_str().unwrap();
    let mut args = vec![
        "bench",
        "--scenario",
        "config/scenarios/default.toml",
        "config/scenarios/nw_fast_12.toml",
        "--runs",
        "3",
        "--seed",
        "5",
        "--jobs",
        jobs,
        "--out",
        out_s,
    ];
    args.extend_from_slice(extra);
    cpt(&args);
    for f in [
        "runs.csv",
        "declarations.png",
        "errors.png",
        "time_to_declare.png",
        "success.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 6, "{csv}");
    serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap()
}

fn without_timing(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(m) = v.as_object_mut() {
        m.retain(|k, _| !k.starts_with("wall_") && k != "missions_per_second");
    }
    v
}

#[test]
fn the_same_seeds_give_the_same_bench_json_on_one_or_two_threads() {
    let base = std::env::temp_dir().join(format!("cpt-bench-test-{}", std::process::id()));
    let (a, b) = (bench("1", &base.join("a")), bench("2", &base.join("b")));
    for key in ["scenarios", "overall", "missions_per_second"] {
        assert!(a.get(key).is_some(), "bench.json lacks {key}");
    }
    let o = &a["overall"];
    assert_eq!(o["runs"], 6);
    for key in [
        "success_rate",
        "success_ci95",
        "false_declarations",
        "error_m",
        "time_to_declare_s",
        "path_ratio",
    ] {
        assert!(o.get(key).is_some(), "overall lacks {key}");
    }
    assert_eq!(a["scenarios"].as_object().unwrap().len(), 2);
    assert_eq!(without_timing(a.clone()), without_timing(b));
    // The portable kernels: the same figures, mission for mission.
    let c = bench_with("2", &base.join("c"), &["--kernels", "portable"]);
    assert_eq!(c["wall_kernels"], "portable");
    assert_eq!(without_timing(a), without_timing(c));
    let runs = |d: &str| std::fs::read_to_string(base.join(d).join("runs.csv")).unwrap();
    assert_eq!(runs("a"), runs("c"));
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn a_campaign_draws_its_geometry_per_seed_and_cpt_sim_flies_mission_n_again() {
    let base = std::env::temp_dir().join(format!("cpt-campaign-test-{}", std::process::id()));
    let scenario = "config/campaigns/paper_water.toml";
    let bench_out = base.join("bench");
    cpt(&[
        "bench",
        "--scenario",
        scenario,
        "--runs",
        "4",
        "--seed",
        "11",
        "--out",
        bench_out.to_str().unwrap(),
    ]);
    let mut rdr = csv::Reader::from_path(bench_out.join("runs.csv")).unwrap();
    let head = rdr.headers().unwrap().clone();
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 4);
    let num = |r: &csv::StringRecord, name: &str| r[col(name)].parse::<f64>().unwrap();
    let mut sources = Vec::new();
    for r in &rows {
        let (u, dir) = (num(r, "flow_speed_mps"), num(r, "flow_direction_deg"));
        assert!((0.03..=0.12).contains(&u), "flow {u}");
        assert!(
            (129.0..=150.0).contains(&dir) || (320.0..=340.0).contains(&dir),
            "direction {dir}"
        );
        let (x, y) = (num(r, "source_x_m"), num(r, "source_y_m"));
        assert!((-140.0..=140.0).contains(&x) && (-40.0..=40.0).contains(&y));
        sources.push((x, y));
    }
    sources.dedup();
    assert_eq!(
        sources.len(),
        4,
        "every seed draws its own source: {sources:?}"
    );
    // Mission 13 of the campaign, flown alone.
    let r = &rows[2];
    assert_eq!(&r[col("seed")], "13");
    let sim_out = base.join("sim");
    cpt(&[
        "sim",
        "--scenario",
        scenario,
        "--seed",
        "13",
        "--out",
        sim_out.to_str().unwrap(),
    ]);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sim_out.join("summary.json")).unwrap())
            .unwrap();
    let g = &s["geometry"];
    for key in ["source_x_m", "source_y_m", "flow_speed_mps", "start_x_m"] {
        let a = g[key].as_f64().unwrap();
        assert!(
            (a - num(r, key)).abs() < 0.01,
            "{key}: sim {a}, bench {}",
            &r[col(key)]
        );
    }
    assert_eq!(s["outcome"].as_str().unwrap(), &r[col("outcome")]);
    match s["error_m"].as_f64() {
        Some(e) => assert!((e - num(r, "error_m")).abs() < 0.001),
        None => assert!(r[col("error_m")].is_empty()),
    }
    let _ = std::fs::remove_dir_all(base);
}

#[test]
fn shards_merged_give_the_single_runs_outputs_and_a_missing_slice_is_refused() {
    let base = std::env::temp_dir().join(format!("cpt-shard-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let single = without_timing(bench("2", &base.join("all")));
    let shard_out = |k: u64| base.join(format!("s{k}"));
    for k in 1..=3u64 {
        let shard = format!("{k}/3");
        let out = shard_out(k);
        let out_s = out.to_str().unwrap();
        cpt(&[
            "bench",
            "--scenario",
            "config/scenarios/default.toml",
            "config/scenarios/nw_fast_12.toml",
            "--runs",
            "3",
            "--seed",
            "5",
            "--jobs",
            "1",
            "--shard",
            &shard,
            "--out",
            out_s,
        ]);
        // Six missions in three disjoint slices of two.
        let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + 2, "{shard}: {csv}");
    }
    let merged = base.join("merged");
    let dirs: Vec<String> = [3, 1, 2]
        .iter()
        .map(|k| shard_out(*k).display().to_string())
        .collect();
    cpt(&[
        "bench",
        "merge",
        &dirs[0],
        &dirs[1],
        &dirs[2],
        "--out",
        merged.to_str().unwrap(),
    ]);
    let joined: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("bench.json")).unwrap()).unwrap();
    assert_eq!(without_timing(joined), single);
    assert_eq!(
        std::fs::read(merged.join("runs.csv")).unwrap(),
        std::fs::read(base.join("all/runs.csv")).unwrap()
    );
    for chart in ["declarations.png", "success.png"] {
        assert_eq!(
            std::fs::read(merged.join(chart)).unwrap(),
            std::fs::read(base.join("all").join(chart)).unwrap(),
            "{chart}"
        );
    }
    // A missing slice, or one given twice, is refused by name.
    for given in [vec![&dirs[0], &dirs[1]], vec![&dirs[0], &dirs[0], &dirs[1]]] {
        let mut args = vec!["bench", "merge"];
        args.extend(given.iter().map(|d| d.as_str()));
        let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
            .args(&args)
            .args(["--out", base.join("bad").to_str().unwrap()])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("slice"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&base);
}

/// `cpt sweep` over two keys: each point is the campaign of its own
/// mission file, and the shards merged give the single run's table.
#[test]
fn a_sweep_point_is_the_bench_of_its_mission_and_shards_merge_to_the_whole() {
    let base = std::env::temp_dir().join(format!("cpt-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let sweep = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "sweep",
            "--scenario",
            "config/scenarios/default.toml",
            "--runs",
            "2",
            "--seed",
            "5",
            "--jobs",
            "1",
            "--quiet",
            "--set",
            "find.boundary_margin_m=10.0,20.0",
            "--set",
            "declaration.rule=\"map\",\"robust\"",
            // The list rules look for one source (the shipped mission
            // looks for up to three, which only the map can).
            "--set",
            "declaration.max_sources=1",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        cpt(&args);
    };
    let all = base.join("all");
    sweep(&all, &[]);
    let table = std::fs::read_to_string(all.join("sweep.csv")).unwrap();
    assert_eq!(table.lines().count(), 1 + 4, "{table}");
    assert!(
        table.starts_with(
            "point,find.boundary_margin_m,declaration.rule,declaration.max_sources,runs,"
        ),
        "{table}"
    );
    assert!(all.join("success.png").exists());
    // Point 3 (20 m, robust) is `cpt bench` of its own mission file.
    let point = all.join("point-003");
    let mission = std::fs::read_to_string(point.join("mission.toml")).unwrap();
    assert!(mission.contains("boundary_margin_m = 20.0") && mission.contains("rule = \"robust\""));
    let direct = base.join("direct");
    cpt(&[
        "bench",
        "--config",
        point.join("mission.toml").to_str().unwrap(),
        "--scenario",
        "config/scenarios/default.toml",
        "--runs",
        "2",
        "--seed",
        "5",
        "--jobs",
        "1",
        "--quiet",
        "--out",
        direct.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(direct.join("runs.csv")).unwrap(),
        std::fs::read(point.join("runs.csv")).unwrap()
    );
    for k in 1..=2 {
        sweep(&base.join(format!("s{k}")), &["--shard", &format!("{k}/2")]);
    }
    let merged = base.join("merged");
    cpt(&[
        "sweep",
        "merge",
        base.join("s2").to_str().unwrap(),
        base.join("s1").to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read_to_string(merged.join("sweep.csv")).unwrap(),
        table
    );
    // A key the mission file does not have is refused by name.
    let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args([
            "sweep",
            "--scenario",
            "config/scenarios/default.toml",
            "--set",
            "find.margin_m=1.0",
            "--out",
            base.join("bad").to_str().unwrap(),
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("margin_m"), "{err}");
    let _ = std::fs::remove_dir_all(&base);
}

/// bench.json fits the schema `cpt schema bench` publishes (derived from
/// the type it is written from): every field written is in it, with its
/// type, and every required field is there.
#[test]
fn bench_json_fits_the_schema_cpt_publishes() {
    let out = std::env::temp_dir().join(format!("cpt-bench-schema-{}", std::process::id()));
    let v = bench("2", &out);
    let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["schema", "bench"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let schema: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    cpt_testkit::json_schema::validate(&schema, &v).unwrap();
    // It would catch a field the type does not have.
    let mut extra = v.clone();
    extra["overall"]["not_a_field"] = serde_json::json!(1);
    assert!(cpt_testkit::json_schema::validate(&schema, &extra).is_err());
    let _ = std::fs::remove_dir_all(&out);
}

/// `--baseline` flies the same missions with a second mission file: the
/// mission's own figures are those of a campaign without it, the
/// baseline's those of a campaign of its mission file alone, and the
/// error and time figures agree with runs.csv.
#[test]
fn a_baseline_flies_the_same_missions_and_changes_nothing_of_the_mission() {
    let base = std::env::temp_dir().join(format!("cpt-bench-baseline-{}", std::process::id()));
    let paper = "config/mission-paper.toml";
    let with = bench_with("2", &base.join("with"), &["--baseline", paper]);
    let alone = bench("2", &base.join("alone"));
    let paper_alone = bench_with("2", &base.join("paper"), &["--config", paper]);
    let strip = |mut v: serde_json::Value| {
        v.as_object_mut().unwrap().remove("baseline");
        without_timing(v)
    };
    assert_eq!(strip(with.clone()), without_timing(alone));
    let b = &with["baseline"];
    assert_eq!(b["config"], paper);
    assert_eq!(b["overall"], paper_alone["overall"]);
    assert_eq!(b["scenarios"], paper_alone["scenarios"]);
    let read = |d: &str, f: &str| std::fs::read_to_string(base.join(d).join(f)).unwrap();
    assert_eq!(read("with", "runs-baseline.csv"), read("paper", "runs.csv"));
    assert!(!base.join("alone").join("runs-baseline.csv").exists());

    // The distribution figures, from runs.csv.
    let mut rdr = csv::Reader::from_path(base.join("with").join("runs.csv")).unwrap();
    let head = rdr.headers().unwrap().clone();
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    let share = |name: &str, m: f64| {
        let k = rows
            .iter()
            .filter(|r| r[col(name)].parse::<f64>().is_ok_and(|e| e <= m))
            .count();
        k as f64 / rows.len() as f64
    };
    let o = &with["overall"];
    for (key, name, m) in [
        ("within_2m", "error_m", 2.0),
        ("within_5m", "error_m", 5.0),
        ("within_10m", "error_m", 10.0),
        ("nav_frame_within_5m", "nav_frame_error_m", 5.0),
        ("nav_frame_within_10m", "nav_frame_error_m", 10.0),
        ("nav_frame_success_rate", "nav_frame_error_m", 10.0),
    ] {
        assert_eq!(o[key].as_f64().unwrap(), share(name, m), "{key}");
    }
    let declared = rows
        .iter()
        .filter(|r| &r[col("outcome")] == "declared")
        .count();
    let none = 1.0 - declared as f64 / rows.len() as f64;
    assert!((o["no_declaration_fraction"].as_f64().unwrap() - none).abs() < 1e-12);
    let t = &o["time_to_declare_s"];
    assert!(t["p50"].as_f64() <= t["p90"].as_f64() && t["p90"].as_f64() <= t["p99"].as_f64());
    assert!(t["p99"].as_f64() <= t["max"].as_f64());

    // The published schema covers the baseline too.
    let out = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["schema", "bench"])
        .output()
        .unwrap();
    let schema: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    cpt_testkit::json_schema::validate(&schema, &with).unwrap();
    let _ = std::fs::remove_dir_all(&base);
}
