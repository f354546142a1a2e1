//! The `cpt-sensors` binary refuses a mission file it cannot read, naming the
//! file, and exits non-zero before it touches any shared memory. (This
//! test is also what makes `cargo test --workspace` build the binary the
//! stack tests in `tests/` start.)

use std::process::Command;

#[test]
fn a_mission_file_that_cannot_be_read_is_refused_by_name() {
    let missing = "/nonexistent/cpt-start-test/mission.toml";
    let out = Command::new(env!("CARGO_BIN_EXE_cpt-sensors"))
        .args(["--config", missing, "--domain", "start-test"])
        .output()
        .expect("the binary starts");
    assert!(!out.status.success(), "exit status {}", out.status);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(missing),
        "stderr does not name the file: {err}"
    );
}
