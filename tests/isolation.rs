//! Another local user can do nothing to a running stack: with the stack of
//! `cpt run` up, the unprivileged user `nobody` cannot read the private
//! iceoryx2 root, read or reset the abort latch, plant one, open the
//! domain's node counter for writing, attach a tool to the domain, or
//! block a future domain by planting its node counter in `/dev/shm`.
//! Needs root (to start the stack as root and act as `nobody` with
//! setpriv); CI runs as root.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use cpt_runtime::ipc::{default_ipc_root, Domain, DomainKind};

fn as_nobody(args: &[&str]) -> Output {
    Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .args(args)
        .env("CPT_IPC_ROOT", default_ipc_root())
        .stdin(Stdio::null())
        .output()
        .expect("setpriv")
}

/// Stops `cpt run` and removes what the test made, also when an assertion
/// fails half-way (the stack must not outlive the test).
struct Cleanup {
    run: Option<std::process::Child>,
    domains: Vec<Domain>,
    files: Vec<PathBuf>,
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        if let Some(mut run) = self.run.take() {
            if run.try_wait().ok().flatten().is_none() {
                let _ = Command::new("kill")
                    .args(["-INT", &run.id().to_string()])
                    .status();
                let start = Instant::now();
                while run.try_wait().ok().flatten().is_none()
                    && start.elapsed() < Duration::from_secs(30)
                {
                    std::thread::sleep(Duration::from_millis(50));
                }
                let _ = run.kill();
                let _ = run.wait();
            }
        }
        for d in &self.domains {
            d.purge();
        }
        for f in &self.files {
            let _ = std::fs::remove_file(f);
        }
    }
}

/// Stop `cpt run` with Ctrl-C and check that its mission ended with no
/// abort; its outputs are removed.
fn stop_undisturbed(run: &mut std::process::Child, out: &Path) {
    let _ = Command::new("kill")
        .args(["-INT", &run.id().to_string()])
        .status();
    let start = Instant::now();
    while run.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "cpt run did not stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(s.get("abort_cause").is_none(), "{s}");
    let _ = std::fs::remove_dir_all(out);
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn another_user_cannot_read_inject_abort_reset_or_block_a_domain() {
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("SKIPPED: needs root (to act as another user); CI runs it");
        return;
    }
    let name = format!("t{}-iso", std::process::id());
    let domain = Domain::new(&name, DomainKind::Sim, &default_ipc_root()).unwrap();
    let out = std::env::temp_dir().join(format!("cpt-iso-{name}"));
    let _ = std::fs::remove_dir_all(&out);
    let root_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["run", "--speed", "10", "--domain", &name, "--out"])
        .arg(&out)
        .current_dir(root_dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut guard = Cleanup {
        run: Some(run),
        domains: vec![domain.clone()],
        files: Vec::new(),
    };
    let log = out.join("cpt-executive.log");
    let start = Instant::now();
    while !std::fs::read_to_string(&log).is_ok_and(|t| t.contains("behavior")) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "mission never started"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let cpt = env!("CARGO_BIN_EXE_cpt");
    let ipc_root = default_ipc_root();
    let latch: PathBuf = cpt_runtime::latch::default_path(&domain);
    let root = domain.root();
    let counter = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            n.starts_with(&domain.prefix().unwrap()) && n.ends_with(".global_mgmt")
        })
        .expect("the domain's node counter");
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(&counter).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "node counter mode {mode:o}");

    let checks: Vec<(&str, Vec<String>)> = vec![
        (
            "list the root",
            vec!["ls".into(), root.display().to_string()],
        ),
        (
            "list the parent",
            vec!["ls".into(), ipc_root.display().to_string()],
        ),
        (
            "plant a latch",
            vec!["touch".into(), latch.display().to_string()],
        ),
        (
            "write the node counter",
            vec![
                "sh".into(),
                "-c".into(),
                format!("printf x >> {}", counter.display()),
            ],
        ),
        (
            "read the latch with cpt abort",
            vec![cpt.into(), "abort".into(), "--domain".into(), name.clone()],
        ),
        (
            "reset with cpt abort",
            vec![
                cpt.into(),
                "abort".into(),
                "--reset".into(),
                "--reason".into(),
                "test".into(),
                "--domain".into(),
                name.clone(),
            ],
        ),
        (
            "attach cpt top",
            vec![
                cpt.into(),
                "top".into(),
                "--domain".into(),
                name.clone(),
                "--seconds".into(),
                "1".into(),
            ],
        ),
    ];
    // What another user sees of the domain: the names in /dev/shm.
    let listed: Vec<String> = String::from_utf8_lossy(&as_nobody(&["ls", "/dev/shm"]).stdout)
        .lines()
        .filter(|n| n.starts_with(&domain.base_prefix()))
        .map(str::to_string)
        .collect();
    assert!(!listed.is_empty(), "nobody lists nothing of the domain");
    // The control: nobody can run cpt at all, so each refusal below is the
    // domain's doing, not a missing binary.
    let o = as_nobody(&[cpt, "--version"]);
    assert!(o.status.success(), "nobody cannot run cpt: {}", text(&o));
    for (what, argv) in &checks {
        let argv: Vec<&str> = argv.iter().map(String::as_str).collect();
        let o = as_nobody(&argv);
        assert!(!o.status.success(), "nobody could {what}: {}", text(&o));
    }
    // Nor can nobody block a future domain by planting its node counter
    // under the name iceoryx2 would give it: the names carry the domain's
    // secret salt, so the planted file is not the one the domain uses.
    let future = Domain::new(
        &format!("{name}-next"),
        DomainKind::Sim,
        &default_ipc_root(),
    )
    .unwrap();
    let counter_name = counter.file_name().unwrap().to_string_lossy().into_owned();
    let salted = domain.prefix().unwrap();
    let planted: Vec<PathBuf> = [
        counter_name.replacen(&salted, &future.base_prefix(), 1),
        counter_name.replacen(
            &salted,
            &format!("{}0000000000000000_", future.base_prefix()),
            1,
        ),
    ]
    .iter()
    .map(|n| Path::new("/dev/shm").join(n))
    .collect();
    guard.files.extend(planted.iter().cloned());
    guard.domains.push(future.clone());
    for p in &planted {
        let o = as_nobody(&["sh", "-c", &format!("umask 0; : > {}", p.display())]);
        assert!(
            o.status.success(),
            "nobody could not write /dev/shm: {}",
            text(&o)
        );
    }
    let cfg = future.config().unwrap();
    let probe = cpt_runtime::ipc::node_named(&cfg, "probe");
    assert!(
        probe.is_ok(),
        "a planted node counter blocked a new domain: {:?}",
        probe.err()
    );
    drop(probe);
    // The mission went on undisturbed: no abort latched.
    assert!(!latch.exists(), "an abort was latched");
    stop_undisturbed(guard.run.as_mut().unwrap(), &out);

    // Now nobody plants every name the listing showed (0666, as
    // fs.protected_regular=0 lets it), and root starts the domain again:
    // it runs undisturbed on a new salt, and touches none of them.
    let planted: Vec<PathBuf> = listed
        .iter()
        .map(|n| Path::new("/dev/shm").join(n))
        .collect();
    guard.files.extend(planted.iter().cloned());
    for p in &planted {
        let o = as_nobody(&["sh", "-c", &format!("umask 0; : > {}", p.display())]);
        assert!(
            o.status.success(),
            "nobody could not plant {}: {}",
            p.display(),
            text(&o)
        );
    }
    let again = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["run", "--speed", "10", "--domain", &name, "--out"])
        .arg(&out)
        .current_dir(root_dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    guard.run = Some(again);
    let start = Instant::now();
    while !std::fs::read_to_string(&log).is_ok_and(|t| t.contains("behavior")) {
        let run = guard.run.as_mut().unwrap();
        assert!(
            run.try_wait().unwrap().is_none(),
            "the planted names stopped the domain's next run: {}",
            std::fs::read_to_string(out.join("cpt-sim.log")).unwrap_or_default()
        );
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the domain's next run never started its mission"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // The old salt's names were swept at the start (what is left of them
    // is still nobody's, untouched); the new run's names are none of them.
    use std::os::unix::fs::MetadataExt;
    for p in &planted {
        if let Ok(m) = std::fs::symlink_metadata(p) {
            assert_eq!((m.uid(), m.len()), (65534, 0), "{} was used", p.display());
        }
    }
    let new_prefix = domain.prefix().unwrap();
    assert_ne!(new_prefix, salted, "the next run kept the salt nobody saw");
    assert!(
        !listed.iter().any(|n| n.starts_with(&new_prefix)),
        "a listed name carries the next run's salt"
    );
    stop_undisturbed(guard.run.as_mut().unwrap(), &out);
}

/// Make `dir` as root and hand it to nobody, open to all (0777), holding
/// a domain's salt and an abort latch as the planted root did.
fn planted_root(dir: &Path) {
    use std::os::unix::fs::PermissionsExt;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("sim_x.salt"), "0123456789abcdef").unwrap();
    std::fs::write(dir.join("sim_x.abort"), "1 x\n").unwrap();
    for f in [
        dir.join("sim_x.salt"),
        dir.join("sim_x.abort"),
        dir.to_path_buf(),
    ] {
        let c = std::ffi::CString::new(f.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::chown(c.as_ptr(), 65534, 65534) }, 0);
    }
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o777)).unwrap();
}

#[test]
fn cpt_abort_refuses_a_root_another_user_controls_with_the_checks_of_cpt_run() {
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("SKIPPED: needs root (to plant as another user); CI runs it");
        return;
    }
    let base = std::env::temp_dir().join(format!("cpt-foreign-{}", std::process::id()));
    let foreign = base.join("nobodys");
    let link = base.join("link");
    let open = base.join("ours-open");
    planted_root(&foreign);
    std::os::unix::fs::symlink(&foreign, &link).unwrap();
    // A root of ours that anyone may write into.
    std::fs::create_dir_all(&open).unwrap();
    std::fs::write(open.join("sim_x.salt"), "0123456789abcdef").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    let cpt = env!("CARGO_BIN_EXE_cpt");
    for (root, needle) in [
        (&foreign, "owned by uid 65534"),
        (&link, "is not a directory (a symlink"),
        (&open, "writable by other users"),
    ] {
        for extra in [&[][..], &["--reset", "--reason", "op"][..]] {
            let o = Command::new(cpt)
                .args(["abort", "--domain", "x", "--ipc-root"])
                .arg(root)
                .args(extra)
                .output()
                .unwrap();
            let t = text(&o);
            assert_eq!(o.status.code(), Some(2), "{}: {t}", root.display());
            assert!(t.contains(needle), "{}: {t}", root.display());
            assert!(!t.contains("ABORT latched"), "{}: {t}", root.display());
        }
        assert!(
            !root.join("sim_x.abort.reset").exists(),
            "a reset request was written into {}",
            root.display()
        );
        // cpt run refuses the same roots, with the same words.
        let o = Command::new(cpt)
            .args(["run", "--domain", "x", "--ipc-root"])
            .arg(root)
            .arg("--out")
            .arg(base.join("out"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let t = text(&o);
        assert!(!o.status.success(), "{}: {t}", root.display());
        assert!(t.contains(needle), "cpt run on {}: {t}", root.display());
    }
    let _ = std::fs::remove_dir_all(&base);
}
