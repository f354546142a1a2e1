//! The daemon starts and refuses a mission file without a front seat.
//! (Also what makes `cargo test --workspace` build the binary the
//! process tests start.)

use std::process::Command;

#[test]
fn cpt_frontseat_answers_help_and_refuses_a_mission_without_an_interface() {
    let exe = env!("CARGO_BIN_EXE_cpt-frontseat");
    let out = Command::new(exe).arg("--help").output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("cpt-frontseat"));
    let domain = format!("t{}-fs", std::process::id() % 100_000);
    let out = Command::new(exe)
        .args(["--domain", &domain, "--ipc-root"])
        .arg(std::env::temp_dir().join(&domain))
        .arg("--config")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/mission.toml"
        ))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("[interface]"));
    // Refused before the IPC domain was touched: no root made.
    assert!(!std::env::temp_dir().join(&domain).exists());
    // For journald (the units' format): the error line carries priority 3.
    let out = Command::new(exe)
        .args(["--log-format", "journal", "--domain", &domain, "--ipc-root"])
        .arg(std::env::temp_dir().join(&domain))
        .arg("--config")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/mission.toml"
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.starts_with("<3>ERROR") && err.contains("[interface]"),
        "{err}"
    );
}
