//! `cpt bench`: same seeds give the same campaign figures, whatever the
//! thread count and the simulator's kernel variant; the outputs are all
//! written.

use std::path::Path;
use std::process::Command;

fn bench(jobs: &str, out: &Path) -> serde_json::Value {
    bench_with(jobs, out, &[])
}

fn bench_with(jobs: &str, out: &Path, extra: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args([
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
        ])
        .arg(out)
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && !stderr.contains("panicked"),
        "{stderr}"
    );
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
