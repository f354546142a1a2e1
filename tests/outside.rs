//! Outside tools on a running stack: `cpt ipc-config` writes the domain's
//! iceoryx2.toml, and the shipped Python client (scripts/cpt_status.py, on
//! PyPI's iceoryx2 0.10.0) reads cpt/status with ctypes definitions that
//! must match the Rust wire types field for field.

use std::mem::{align_of, offset_of, size_of};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cpt_protocol::codes::Behavior;
use cpt_protocol::wire::StatusMsg;
use cpt_runtime::ipc::{default_ipc_root, Domain, DomainKind};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn script() -> String {
    root().join("scripts/cpt_status.py").display().to_string()
}

#[test]
fn the_python_status_definitions_match_the_rust_wire_type() {
    let o = Command::new("python3")
        .arg(script())
        .arg("--layout")
        .output()
        .expect("python3");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let l: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = &l["StatusMsg"];
    // SAFETY: type_name only returns the derive's string.
    let name = unsafe { <StatusMsg as iceoryx2::prelude::ZeroCopySend>::type_name() };
    assert_eq!(s["type_name"], name);
    assert_eq!(s["size"], size_of::<StatusMsg>());
    assert_eq!(s["align"], align_of::<StatusMsg>());
    let rust = [
        ("header", offset_of!(StatusMsg, header)),
        ("behavior", offset_of!(StatusMsg, behavior)),
        ("cage_active", offset_of!(StatusMsg, cage_active)),
        ("outside_m", offset_of!(StatusMsg, outside_m)),
        ("detections", offset_of!(StatusMsg, detections)),
        (
            "declaration_points",
            offset_of!(StatusMsg, declaration_points),
        ),
        ("list_len", offset_of!(StatusMsg, list_len)),
        ("list_head", offset_of!(StatusMsg, list_head)),
        ("declared", offset_of!(StatusMsg, declared)),
        ("declared_x_m", offset_of!(StatusMsg, declared_x_m)),
        ("declared_y_m", offset_of!(StatusMsg, declared_y_m)),
        ("faults", offset_of!(StatusMsg, faults)),
        ("track_outs", offset_of!(StatusMsg, track_outs)),
        ("reacquires", offset_of!(StatusMsg, reacquires)),
        ("find_entries", offset_of!(StatusMsg, find_entries)),
        ("cage_overrides", offset_of!(StatusMsg, cage_overrides)),
        (
            "declared_low_confidence",
            offset_of!(StatusMsg, declared_low_confidence),
        ),
        ("map_valid", offset_of!(StatusMsg, map_valid)),
        ("map_mean_x_m", offset_of!(StatusMsg, map_mean_x_m)),
        ("map_mean_y_m", offset_of!(StatusMsg, map_mean_y_m)),
        ("map_peak_x_m", offset_of!(StatusMsg, map_peak_x_m)),
        ("map_peak_y_m", offset_of!(StatusMsg, map_peak_y_m)),
        ("map_region_m2", offset_of!(StatusMsg, map_region_m2)),
        ("map_detections", offset_of!(StatusMsg, map_detections)),
    ];
    let fields = s["fields"].as_object().unwrap();
    assert_eq!(fields.len(), rust.len(), "{fields:?}");
    for (f, off) in rust {
        assert_eq!(fields[f], off, "StatusMsg.{f}");
    }
    let names: Vec<&str> = Behavior::ALL.iter().map(|b| b.name()).collect();
    assert_eq!(l["behaviors"], serde_json::json!(names));
}

/// A Python with PyPI's iceoryx2 0.10.0 (`CPT_IOX2_PYTHON`, which
/// `.ci/run` sets, or as `python_with` finds it).
fn iox2_python() -> String {
    cpt_testkit::python_with(
        "iceoryx2",
        "iceoryx2==0.10.0",
        "CPT_IOX2_PYTHON",
        "iox2-venv",
    )
}

#[test]
fn the_python_client_reads_a_running_stacks_status() {
    let python = iox2_python();
    let name = format!("py{}", std::process::id() % 100_000);
    let (domain, out, mut run) = start_stack(&name);
    let cfg = out.with_extension("iox2.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["ipc-config", "--domain", &name, "--out"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let client = Command::new(&python)
        .arg(script())
        .arg("--config")
        .arg(&cfg)
        .args(["--count", "30", "--timeout", "60"])
        .output()
        .unwrap();
    stop_stack(&mut run);
    let said = String::from_utf8_lossy(&client.stdout);
    assert!(
        client.status.success(),
        "{said}\n{}",
        String::from_utf8_lossy(&client.stderr)
    );
    let lines: Vec<&str> = said.lines().collect();
    assert_eq!(lines.len(), 30, "{said}");
    // Mission time moves forward and the behaviors are the planner's.
    let t = |l: &str| -> f64 { l.split_whitespace().nth(1).unwrap().parse().unwrap() };
    assert!(lines.windows(2).all(|w| t(w[0]) <= t(w[1])), "{said}");
    assert!(
        lines
            .iter()
            .all(|l| Behavior::ALL.iter().any(|b| l.contains(b.name()))),
        "{said}"
    );
    let _ = std::fs::remove_file(&cfg);
    let _ = std::fs::remove_dir_all(&out);
    domain.purge();
    assert!(domain.leftovers().is_empty(), "{:?}", domain.leftovers());
}

/// `cpt run --speed 30` in the background, once its domain exists.
fn start_stack(name: &str) -> (Domain, std::path::PathBuf, std::process::Child) {
    let domain = Domain::new(name, DomainKind::Sim, &default_ipc_root()).unwrap();
    domain.purge();
    let out = std::env::temp_dir().join(format!("cpt-{name}"));
    let run = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["run", "--speed", "30", "--domain", name, "--out"])
        .arg(&out)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The salt exists once the first daemon made the domain.
    let start = Instant::now();
    while !domain.salt_path().exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the stack made no domain"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    (domain, out, run)
}

/// Ctrl-C for cpt run: it stops the stack and cleans up.
fn stop_stack(run: &mut std::process::Child) {
    // SAFETY: kill(2) on our child.
    unsafe {
        libc::kill(run.id() as libc::pid_t, libc::SIGINT);
    }
    let _ = run.wait();
}

/// `cpt top` on a running stack prints a table a second for every
/// process it hears from, the executive's reaction among them, and ends
/// by itself after `--seconds` (10: the stack is still coming up when it
/// starts, once the first daemon made the domain). (It indexed its table by the four
/// processes of the simulated stack and panicked on the fifth,
/// cpt-frontseat, at its first table.)
#[test]
fn cpt_top_prints_every_process_of_a_running_stack() {
    let name = format!("top{}", std::process::id() % 100_000);
    let (domain, out, mut run) = start_stack(&name);
    let top = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["top", "--domain", &name, "--seconds", "10"])
        .output()
        .unwrap();
    stop_stack(&mut run);
    let said = String::from_utf8_lossy(&top.stdout);
    assert!(
        top.status.success(),
        "{said}\n{}",
        String::from_utf8_lossy(&top.stderr)
    );
    let tables = said.matches("\ndomain ").count();
    assert!(tables >= 2, "{tables} tables: {said}");
    for p in ["cpt-sim", "cpt-sensors", "cpt-executive", "cpt-watchdog"] {
        assert!(
            said.lines()
                .any(|l| l.starts_with(p) && !l.contains("not heard from")),
            "no statistics from {p}: {said}"
        );
    }
    assert!(said.contains("reaction p50"), "{said}");
    assert!(said.contains("cpt-frontseat"), "{said}");
    let _ = std::fs::remove_dir_all(&out);
    domain.purge();
    assert!(domain.leftovers().is_empty(), "{:?}", domain.leftovers());
}
