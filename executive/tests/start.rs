//! The `cpt-executive` binary refuses a mission file it cannot read, by name.
//! (This test is also what makes `cargo test --workspace` build the
//! binary that the stack tests in `tests/` start.)

#[test]
fn a_mission_file_that_cannot_be_read_is_refused_by_name() {
    cpt_testkit::daemon_refuses_unreadable_mission(env!("CARGO_BIN_EXE_cpt-executive"));
}

/// Waiting at start-up for a service's owner (here cpt-sensors', which
/// never comes) ends at once on SIGTERM, not at the 10 s open deadline.
#[test]
fn sigterm_ends_the_wait_for_a_missing_peer_at_once() {
    use std::time::{Duration, Instant};
    // Short: the root and the name count in every socket path of the domain.
    let domain = format!("w{}", std::process::id() % 100_000);
    let root = std::env::temp_dir().join(format!("cs{}", std::process::id() % 100_000));
    let config = cpt_testkit::config_dir().join("mission.toml");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cpt-executive"))
        .arg("--config")
        .arg(&config)
        .args(["--domain", &domain, "--ipc-root"])
        .arg(&root)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let signalled = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            signalled.elapsed() < Duration::from_secs(3),
            "still waiting 3 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("interrupted"), "{err}");
    let d =
        cpt_runtime::ipc::Domain::new(&domain, cpt_runtime::ipc::DomainKind::Sim, &root).unwrap();
    d.purge();
    let _ = std::fs::remove_dir_all(&root);
}
