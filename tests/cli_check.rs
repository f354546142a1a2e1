//! `cpt check`: the real binary on real files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn cpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cpt")
}

fn scratch(name: &str, bytes: &[u8]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cpt-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn default_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/mission.toml"))
        .unwrap()
}

fn assert_rejected(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{n:?} not in {stderr}");
    }
}

#[test]
fn the_shipped_mission_is_valid_and_summarised_on_one_line() {
    let out = cpt(&["check", "config/mission.toml"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(stdout.contains("OpArea 300 x 100 m"), "{stdout}");
}

#[test]
fn every_violation_is_named_with_field_value_and_requirement() {
    let text = default_text()
        .replace("x_min_m = -150.0", "x_min_m = 200.0")
        .replace("speed_mps = 1.5", "speed_mps = -1.5")
        .replace("n_re = 2", "n_re = 0");
    let path = scratch("invalid.toml", text.as_bytes());
    let out = cpt(&["check", path.to_str().unwrap()]);
    assert_rejected(
        &out,
        &[
            "invalid.toml",
            "oparea.x_min_m (200) must be < oparea.x_max_m (150)",
            "vehicle.speed_mps (-1.5) must be > 0",
            "reacquire.n_re (0) must be in [1, 1000]",
        ],
    );
}

#[test]
fn unknown_keys_and_syntax_errors_give_line_and_column() {
    let text = default_text().replace("lambda_s = 20.0", "lambda = 20.0");
    assert!(text.contains("lambda = 20.0"), "the shipped file changed");
    let out = cpt(&[
        "check",
        scratch("unknown.toml", text.as_bytes()).to_str().unwrap(),
    ]);
    assert_rejected(&out, &["unknown field `lambda`", "line ", "column "]);
    let out = cpt(&[
        "check",
        scratch("syntax.toml", b"[origin\nlat_deg = 1")
            .to_str()
            .unwrap(),
    ]);
    assert_rejected(&out, &["syntax.toml", "line 1"]);
}

#[test]
fn hostile_inputs_are_errors_never_panics() {
    let garbage: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let cases: Vec<(PathBuf, &str)> = vec![
        (scratch("empty.toml", b""), "missing field"),
        (scratch("garbage.bin", &garbage), "not UTF-8"),
        (scratch("nul.toml", b"\0\0\0"), "line 1"),
        (std::env::temp_dir(), "is a directory"),
        (
            PathBuf::from("/nonexistent/cpt/mission.toml"),
            "cannot read",
        ),
    ];
    for (path, needle) in cases {
        let out = cpt(&["check", path.to_str().unwrap()]);
        assert_rejected(&out, &[needle]);
    }
}

#[test]
fn a_fifo_a_device_or_an_oversized_file_is_refused_without_reading_it() {
    // A FIFO would block a reader for ever; /dev/zero never ends.
    let dir = std::env::temp_dir().join(format!("cpt-check-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("mission.fifo");
    let _ = std::fs::remove_file(&fifo);
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let out = cpt(&["check", fifo.to_str().unwrap()]);
    assert_rejected(&out, &["mission.fifo", "not a regular file"]);
    let out = cpt(&["check", "/dev/zero"]);
    assert_rejected(&out, &["/dev/zero", "not a regular file"]);
    let big = scratch("big.toml", &vec![b'#'; 2 << 20]);
    let out = cpt(&["check", big.to_str().unwrap()]);
    assert_rejected(&out, &["big.toml", "larger than 1048576 bytes"]);
    let _ = std::fs::remove_dir_all(&dir);
}
