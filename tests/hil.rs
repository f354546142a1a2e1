//! The process stack: the real daemons, started by the real `cpt run`, over
//! real iceoryx2 shared memory. Every test uses a domain of its own and
//! checks that no process and no shared-memory object of it is left.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use cpt_missionlog as missionlog;
use cpt_runtime::ipc::{default_ipc_root, Domain, DomainKind};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cpt() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cpt"));
    c.current_dir(root());
    c
}

/// The stack tests run one at a time: four daemons each on two cores are
/// enough load; twelve would make wall-clock budgets the thing under test.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A domain for one test, purged before and after.
struct TestDomain {
    domain: Domain,
    out: PathBuf,
    _serial: std::sync::MutexGuard<'static, ()>,
}

impl TestDomain {
    fn new(tag: &str) -> TestDomain {
        let serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
        // Five digits of the pid at most: the name counts twice in socket paths.
        let name = format!("t{}-{tag}", std::process::id() % 100_000);
        let domain = Domain::new(&name, DomainKind::Sim, &default_ipc_root()).unwrap();
        domain.purge();
        let _ = std::fs::remove_file(latch(&domain));
        let out = std::env::temp_dir().join(format!("cpt-hil-{name}"));
        let _ = std::fs::remove_dir_all(&out);
        TestDomain {
            domain,
            out,
            _serial: serial,
        }
    }

    fn name(&self) -> &str {
        &self.domain.name
    }

    /// No daemon of this domain runs and no iceoryx2 object of it is left.
    fn assert_clean(&self) {
        let ps = Command::new("pgrep")
            .args(["-f", "--", &format!("--domain {} ", self.name())])
            .output()
            .unwrap();
        // pgrep exits 1 when nothing matches, 2 or more on a usage error.
        assert!(
            ps.status.code().is_some_and(|c| c <= 1),
            "pgrep failed: {ps:?}"
        );
        let running = String::from_utf8_lossy(&ps.stdout).trim().to_string();
        assert!(
            running.is_empty(),
            "processes of {} still running: {running}",
            self.name()
        );
        let left = self.domain.leftovers();
        assert!(
            left.is_empty(),
            "left in /dev/shm or the root path: {left:?}"
        );
    }
}

impl Drop for TestDomain {
    fn drop(&mut self) {
        let _ = Command::new("pkill")
            .args(["-KILL", "-f", "--", &format!("--domain {} ", self.name())])
            .status();
        self.domain.purge();
        let _ = std::fs::remove_file(latch(&self.domain));
        let _ = std::fs::remove_dir_all(&self.out);
    }
}

/// `cpt run` of the default mission at 10x in the test's domain, output
/// piped, with `env` set for the whole stack.
fn spawn_run_10x(d: &TestDomain, env: &[(&str, &str)]) -> Child {
    cpt()
        .args(["run", "--speed", "10", "--domain", d.name(), "--out"])
        .arg(&d.out)
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn latch(d: &Domain) -> PathBuf {
    cpt_runtime::latch::default_path(d)
}

fn summary(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).unwrap()
}

/// `sample_seq != 0` rows of commands.csv: (seq, t, heading bits, speed bits).
fn commands(out: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(out.join("commands.csv")).expect("commands.csv");
    text.lines()
        .skip(1)
        .filter(|l| !l.starts_with("0,"))
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            format!("{},{},{},{}", f[0], f[1], f[4], f[5])
        })
        .collect()
}

fn check(out: &Output) -> (String, String) {
    let (o, e) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(
        !e.contains("panicked") && !o.contains("panicked"),
        "{o}\n{e}"
    );
    // Output into a pipe or a file is plain lines: no status line
    // rewritten in place.
    assert!(
        !e.contains('\r') && !o.contains('\r'),
        "a carriage return:\n{e}"
    );
    (o, e)
}

#[test]
fn a_synchronous_hil_mission_declares_and_commands_exactly_as_cpt_sim() {
    let d = TestDomain::new("sync");
    let scenario = "config/scenarios/default.toml";
    // The default mission, which declares (cpt sim says so).
    let seed = cpt_simulator::Scenario::load(&root().join(scenario))
        .unwrap()
        .seed
        .expect("the default scenario names its seed")
        .to_string();
    let seed = seed.as_str();
    let sim_out = d.out.join("sim");
    let run_out = d.out.join("run");
    let sim = cpt()
        .args(["sim", "--scenario", scenario, "--seed", seed, "--out"])
        .arg(&sim_out)
        .output()
        .unwrap();
    check(&sim);
    assert!(sim.status.success(), "cpt sim did not declare on this seed");
    let run = cpt()
        .args([
            "run",
            "--sync",
            "--speed",
            "50",
            "--scenario",
            scenario,
            "--seed",
            seed,
            "--domain",
            d.name(),
            "--out",
        ])
        .arg(&run_out)
        .output()
        .unwrap();
    let (stdout, stderr) = check(&run);
    assert!(run.status.success(), "cpt run failed:\n{stdout}\n{stderr}");
    let s = summary(&run_out);
    assert_eq!(s["outcome"], "declared");
    assert_eq!(s["declared"], summary(&sim_out)["declared"]);
    let (a, b) = (commands(&sim_out), commands(&run_out));
    assert!(a.len() > 1000, "only {} commands", a.len());
    // cpt sim stops at the terminal state; the stack keeps answering
    // samples (with the safe command) until the launcher stops it.
    assert!(
        b.len() >= a.len(),
        "the HIL run has fewer commands: {} < {}",
        b.len(),
        a.len()
    );
    if let Some(i) = (0..a.len()).find(|&i| a[i] != b[i]) {
        panic!(
            "first divergence at command {i}: sim {} vs run {}",
            a[i], b[i]
        );
    }
    let safe_speed = format!("{:016x}", 0f64.to_bits());
    assert!(
        b[a.len()..].iter().all(|c| c.ends_with(&safe_speed)),
        "commands after the end were not safe"
    );
    // The executive's log of the four-process run replays bit for bit.
    let mcap = run_out.join("mission.mcap");
    let log = missionlog::read(&mcap).unwrap();
    assert!(log.closed && log.dropped == 0, "log not closed cleanly");
    assert_eq!(log.facts["seed"], seed);
    assert!(log
        .attachments
        .contains_key(missionlog::SCENARIO_ATTACHMENT));
    assert!(log.samples.len() >= a.len());
    assert!(log.declaration.is_some());
    let replay = cpt().arg("replay").arg(&mcap).output().unwrap();
    let (stdout, stderr) = check(&replay);
    assert!(replay.status.success(), "{stdout}{stderr}");
    assert!(stdout.starts_with("identical ("), "{stdout}");
    d.assert_clean();
}

#[test]
fn a_current_that_pushes_the_vehicle_out_is_a_latched_cage_abort() {
    let d = TestDomain::new("cage");
    let run = cpt()
        .args([
            "run",
            "--speed",
            "20",
            "--scenario",
            "tests/data/cage_push.toml",
            "--domain",
            d.name(),
            "--out",
        ])
        .arg(&d.out)
        .output()
        .unwrap();
    let (stdout, stderr) = check(&run);
    assert!(
        !run.status.success(),
        "cpt run must fail on an abort:\n{stdout}"
    );
    assert!(
        stdout.contains("ABORTED by the watchdog: cage"),
        "{stdout}\n{stderr}"
    );
    let s = summary(&d.out);
    assert_eq!(s["outcome"], "aborted");
    assert_eq!(s["abort_cause"], "cage");
    assert_eq!(
        s["vehicle_safe_action"], true,
        "the vehicle must obey the abort"
    );
    let log = missionlog::read(&d.out.join("mission.mcap")).unwrap();
    assert!(
        log.aborts
            .iter()
            .any(|a| a.source == "watchdog" && a.cause == "cage" && a.outside_m > 30.0),
        "no cage abort in the log: {:?}",
        log.aborts
    );
    assert!(log
        .commands
        .iter()
        .any(|c| c.kind == missionlog::CommandKind::Abort));
    // Every message of the HIL log fits its channel's schema, the
    // watchdog's abort and the daemons' loop statistics among them.
    let checked = cpt_testkit::json_schema::validate_mcap(
        &std::fs::read(d.out.join("mission.mcap")).unwrap(),
    )
    .unwrap();
    for t in [
        "/cpt/abort",
        "/cpt/loop_stats",
        "/cpt/command",
        "/cpt/scene",
    ] {
        assert!(
            checked.get(t).is_some_and(|n| *n > 0),
            "no {t}: {checked:?}"
        );
    }
    // Every daemon's log lines, as foxglove.Log in time order, the
    // watchdog's abort among them at ERROR, each fitting its schema.
    let bytes = std::fs::read(d.out.join(missionlog::daemonlog::DAEMON_LOG)).unwrap();
    cpt_testkit::json_schema::validate_mcap(&bytes).unwrap();
    let (mut daemons, mut abort_line, mut last) = (std::collections::BTreeSet::new(), false, 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.topic, missionlog::daemonlog::TOPIC);
        assert_eq!(m.channel.schema.as_ref().unwrap().name, "foxglove.Log");
        assert!(m.log_time >= last, "out of time order");
        last = m.log_time;
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let name = v["name"].as_str().unwrap();
        daemons.insert(name.split('/').next().unwrap().to_string());
        abort_line |= name.starts_with("cpt-watchdog")
            && v["level"] == 4
            && v["message"].as_str().unwrap().contains("ABORT latched");
    }
    assert!(abort_line, "no ERROR line of the watchdog's abort");
    for p in ["cpt-sim", "cpt-sensors", "cpt-executive", "cpt-watchdog"] {
        assert!(daemons.contains(p), "no line of {p}: {daemons:?}");
    }
    // Commands under the abort replay too (as the planner's safe command).
    let replay = cpt()
        .arg("replay")
        .arg(d.out.join("mission.mcap"))
        .output()
        .unwrap();
    let (rout, rerr) = check(&replay);
    assert!(replay.status.success(), "{rout}{rerr}");
    d.assert_clean();

    // The latch survives the stack: a restarted watchdog comes up aborted.
    let status = cpt()
        .args(["abort", "--domain", d.name()])
        .output()
        .unwrap();
    assert_eq!(status.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&status.stdout).contains("cause cage"));
    let mut wd = spawn_watchdog(&d);
    let restored = wait_for_log(
        &d.out.join("restart.log"),
        "restored a latched abort",
        Duration::from_secs(20),
    );
    if !restored {
        stop(&mut wd);
        panic!("the restarted watchdog did not restore the latch");
    }
    // The latch is the watchdog's state: its file deleted, the abort stays
    // latched, the deletion is logged and the record written again.
    let recorded = wait_for_log(
        &d.out.join("restart.log"),
        "latch recorded (cage)",
        Duration::from_secs(20),
    );
    std::fs::remove_file(latch(&d.domain)).unwrap();
    let noticed = wait_for_log(
        &d.out.join("restart.log"),
        "the latch file is gone: written again",
        Duration::from_secs(20),
    );
    let (code, text) = abort_status(d.name(), Duration::from_secs(30));
    if !(recorded && noticed)
        || code != Some(1)
        || !text.contains("watchdog: ABORT latched, cause cage")
    {
        stop(&mut wd);
        panic!("a deleted latch file cleared the abort or went unnoticed (recorded {recorded}, noticed {noticed}): {text}");
    }
    assert_eq!(
        cpt_runtime::latch::read(&latch(&d.domain)).unwrap(),
        cpt_runtime::latch::LatchState::Latched(cpt_protocol::codes::AbortCode::Cage)
    );
    // A reset without a reason is refused; with one, the running watchdog
    // records it and clears its latch.
    let bare = cpt()
        .args(["abort", "--reset", "--domain", d.name()])
        .output()
        .unwrap();
    assert!(!bare.status.success(), "a reset needs --reason");
    let reset = cpt()
        .args([
            "abort",
            "--reset",
            "--reason",
            "cage checked by the operator",
        ])
        .args(["--domain", d.name()])
        .output()
        .unwrap();
    assert!(reset.status.success(), "{}", check(&reset).1);
    let noticed = wait_for_log(
        &d.out.join("restart.log"),
        "cage checked by the operator",
        Duration::from_secs(20),
    );
    stop(&mut wd);
    assert!(
        noticed,
        "the running watchdog did not record the reset's reason"
    );
    let status = cpt()
        .args(["abort", "--domain", d.name()])
        .output()
        .unwrap();
    assert!(status.status.success(), "still latched after --reset");
    d.assert_clean();
}

fn spawn_watchdog(d: &TestDomain) -> Child {
    std::fs::create_dir_all(&d.out).unwrap();
    let log = std::fs::File::create(d.out.join("restart.log")).unwrap();
    Command::new(Path::new(env!("CARGO_BIN_EXE_cpt")).with_file_name("cpt-watchdog"))
        .args(["--domain", d.name(), "--config", "config/mission.toml"])
        .current_dir(root())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap()
}

fn stop(child: &mut Child) {
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "daemon ignored SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_for_log(path: &Path, needle: &str, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if std::fs::read_to_string(path).is_ok_and(|t| t.contains(needle)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

#[test]
fn killing_the_executive_mid_mission_makes_the_watchdog_abort() {
    let d = TestDomain::new("kill");
    let mut run = spawn_run_10x(&d, &[]);
    // Wait until the mission runs (the executive logs its first switch).
    let log = d.out.join("cpt-executive.log");
    assert!(
        wait_for_log(&log, "behavior", Duration::from_secs(60)),
        "mission never started"
    );
    // ... and its log holds samples on disk (flushed at least every 5 s).
    let mcap = d.out.join("mission.mcap");
    let start = Instant::now();
    while missionlog::read(&mcap).map_or(true, |l| l.samples.is_empty()) {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no sample reached the log on disk"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let pattern = format!(
        "cpt-executive --config config/mission.toml --domain {} ",
        d.name()
    );
    let killed = Command::new("pkill")
        .args(["-KILL", "-f", "--", &pattern])
        .status()
        .unwrap();
    assert!(killed.success(), "no executive to kill");
    let start = Instant::now();
    let out = loop {
        if let Some(_status) = run.try_wait().unwrap() {
            break run.wait_with_output().unwrap();
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "cpt run did not end after the kill"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let (stdout, stderr) = check(&out);
    assert!(!out.status.success(), "{stdout}");
    let s = summary(&d.out);
    let cause = s["abort_cause"].as_str().unwrap_or("");
    assert!(
        cause == "peer_dead" || cause == "executive_silent",
        "abort cause {cause:?}:\n{stdout}\n{stderr}"
    );
    assert_eq!(s["vehicle_safe_action"], true);
    // The killed executive never closed its log: what it wrote is readable.
    let log = missionlog::read(&mcap).unwrap();
    assert!(!log.closed, "a killed writer cannot have closed the log");
    assert!(!log.samples.is_empty());
    d.assert_clean();
}

// Under CPU load the reader of the ports is scheduled late; each datagram's
// kernel receive stamp placed on the simulator's clock (ClockMap) keeps
// the reception times true, so the aligner rejects nothing.
#[test]
fn a_mission_over_the_byte_interface_declares_through_the_real_drivers_and_front_seat() {
    // Five processes: the simulator speaks Bluefin SPI over TCP to
    // cpt-frontseat, writes ECO lines to a pty and PD0 ensembles over UDP
    // that cpt-sensors' drivers read.
    let d = TestDomain::new("bytes");
    let out = d.out.join("bytes");
    let run = cpt()
        .args([
            "run",
            "--interface",
            "bytes",
            "--record-bytes",
            "--speed",
            "30",
            "--domain",
            d.name(),
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let (stdout, stderr) = check(&run);
    let logs = || log_tails(&out);
    assert!(
        run.status.success(),
        "cpt run failed:\n{stdout}\n{stderr}\n{}",
        logs()
    );
    let s = summary(&out);
    assert_eq!(s["outcome"], "declared", "{s}\n{}", logs());
    let err = s["error_m"].as_f64().unwrap();
    assert!(err < 10.0, "declared {err} m from the source");
    // One time axis: at 30x, the declaration in mission.mcap and the
    // executive's switch to Fly-By in daemons.mcap (its log line, placed
    // by the run's wall map) are within 1 s of each other; the publish
    // times are the wall clock, 30 times slower.
    let mission = std::fs::read(out.join("mission.mcap")).unwrap();
    let declared = mcap::MessageStream::new(&mission)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == "/cpt/declaration")
        .expect("a declaration in mission.mcap");
    let daemons = std::fs::read(out.join(missionlog::daemonlog::DAEMON_LOG)).unwrap();
    let switch = mcap::MessageStream::new(&daemons)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let text = v["message"].as_str().unwrap_or("");
            v["name"]
                .as_str()
                .unwrap_or("")
                .starts_with("cpt-executive")
                && text.contains("behavior")
                && text.contains("to=\"flyby\"")
        })
        .expect("the executive's switch to flyby in daemons.mcap");
    let apart_s = (declared.log_time as f64 - switch.log_time as f64).abs() / 1e9;
    assert!(
        apart_s < 1.0,
        "declaration and switch {apart_s:.3} s apart on the log time axis"
    );
    let v: serde_json::Value = serde_json::from_slice(&switch.data).unwrap();
    let stamp = v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
        + v["timestamp"]["nsec"].as_u64().unwrap();
    assert_eq!(
        stamp, switch.log_time,
        "the line's timestamp is its log time"
    );
    let lag_s = (declared.log_time - declared.publish_time.min(declared.log_time)) as f64 / 1e9;
    assert!(
        declared.publish_time < declared.log_time && lag_s > 100.0,
        "publish time is the wall clock: {lag_s:.1} s behind the mission's clock at 30x"
    );
    assert_ports_decoded(
        &std::fs::read_to_string(out.join("cpt-sensors.log")).unwrap(),
        true,
    );
    let fs = std::fs::read_to_string(out.join("cpt-frontseat.log")).unwrap();
    let stop = fs
        .lines()
        .find(|l| l.contains("cpt-frontseat stopping"))
        .unwrap();
    for want in [
        "acks_missing=0",
        "acks_refused=0",
        "sentences_rejected=0",
        "abort_sent=false",
    ] {
        assert!(stop.contains(want), "{want}: {stop}");
    }
    assert!(fs.contains("front seat control granted=true"), "{fs}");
    d.assert_clean();

    // The recorded bytes fly the planner again, offline: every frame
    // decodes, it declares near the true source, and twice gives the same
    // mission log, byte for byte.
    for log in ["cpt-sensors", "cpt-frontseat"] {
        let text = std::fs::read_to_string(out.join(format!("{log}.log"))).unwrap();
        let line = text
            .lines()
            .find(|l| l.contains("byte recording written"))
            .unwrap_or_else(|| panic!("{log} wrote no recording:\n{text}"));
        assert!(line.contains("dropped=0"), "{line}");
    }
    let replay = |dir: &str| {
        let o = replay_bytes(&out)
            .arg("--out")
            .arg(out.join(dir))
            .output()
            .unwrap();
        let (o_out, o_err) = check(&o);
        assert!(o.status.success(), "{o_out}\n{o_err}");
        o_out
    };
    let said = replay("replay-a");
    for stream in ["fluorometer", "flow", "frontseat"] {
        let row = said
            .lines()
            .find(|l| l.trim_start().starts_with(stream))
            .unwrap_or_else(|| panic!("no {stream} row:\n{said}"));
        assert!(
            row.contains(" 0 rejected") && !row.contains(" 0 frames accepted"),
            "{row}"
        );
    }
    let declared = said
        .lines()
        .find_map(|l| l.strip_prefix("declared source ("))
        .unwrap_or_else(|| panic!("the replay declared nothing:\n{said}"));
    let xy: Vec<f64> = declared
        .split(')')
        .next()
        .unwrap()
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let (sx, sy) = (
        s["source"]["x_m"].as_f64().unwrap(),
        s["source"]["y_m"].as_f64().unwrap(),
    );
    let miss = (xy[0] - sx).hypot(xy[1] - sy);
    assert!(
        miss < 10.0,
        "the replay declared {miss:.1} m from the source:\n{said}"
    );
    replay("replay-b");
    assert_eq!(
        std::fs::read(out.join("replay-a/mission.mcap")).unwrap(),
        std::fs::read(out.join("replay-b/mission.mcap")).unwrap(),
        "two replays of the same bytes differ"
    );
    replay_with_the_daemons(&out);
}

/// A synchronous byte-level run (`--interface bytes --sync`) of the default
/// mission, recording its bytes with `record`, in `d`'s domain.
fn sync_byte_run(d: &TestDomain, out: &Path, record: bool) -> serde_json::Value {
    let mut c = cpt();
    c.args([
        "run",
        "--interface",
        "bytes",
        "--sync",
        "--domain",
        d.name(),
    ]);
    if record {
        c.arg("--record-bytes");
    }
    let run = c.arg("--out").arg(out).output().unwrap();
    let (stdout, stderr) = check(&run);
    assert!(
        run.status.success(),
        "cpt run failed:\n{stdout}\n{stderr}\n{}",
        log_tails(out)
    );
    let s = summary(out);
    assert_eq!(s["outcome"], "declared", "{s}");
    // No sample went without its command and its front-seat request, and
    // none without the bytes written before it (the stop may leave the
    // simulator waiting once).
    let misses = logged(out, "cpt-sim", "cpt-sim stopping", "sync_misses");
    assert!(misses <= 1, "{misses} sync misses\n{}", log_tails(out));
    // The launcher stops cpt-frontseat before cpt-sensors: a sample in
    // flight then waits for navigation that no longer comes. Any earlier
    // wait that ran out is a defect.
    let t_s = |line: &str| -> f64 {
        let at = line.find(" t_s=").expect("t_s") + 5;
        line[at..].split(' ').next().unwrap().parse().unwrap()
    };
    let read = |log: &str| std::fs::read_to_string(out.join(format!("{log}.log"))).unwrap();
    let (sim, sensors) = (read("cpt-sim"), read("cpt-sensors"));
    let end = t_s(sim
        .lines()
        .find(|l| l.contains("cpt-sim stopping"))
        .unwrap());
    for l in sensors.lines().filter(|l| l.contains("taken as lost")) {
        assert!(t_s(l) > end - 2.0, "a sample waited in mid-mission: {l}");
    }
    s
}

#[test]
fn a_synchronous_byte_level_mission_is_deterministic_matches_cpt_sim_through_the_bytes_and_replays_bit_for_bit(
) {
    // Five processes over the byte interface, the simulator waiting at
    // each sample for the front seat's request of its command and the
    // readers placing each byte on the step that wrote it: twice the same
    // mission, command for command, the same as the lockstep simulation
    // through the same formats, and the planner flown offline on the
    // first run's recorded bytes commands exactly what the stack did.
    let d = TestDomain::new("bsync");
    let (a_out, b_out) = (d.out.join("a"), d.out.join("b"));
    let a = sync_byte_run(&d, &a_out, true);
    let b = sync_byte_run(&d, &b_out, false);
    assert_eq!(a["declared"], b["declared"]);
    let (ca, cb) = (commands(&a_out), commands(&b_out));
    assert!(ca.len() > 1000, "only {} commands", ca.len());
    // The runs end when the launcher stops them: compare what both have.
    let n = ca.len().min(cb.len());
    if let Some(i) = (0..n).find(|&i| ca[i] != cb[i]) {
        panic!("first divergence at command {i}: {} vs {}", ca[i], cb[i]);
    }
    // The same mission in lockstep through the same formats and the same
    // drivers (`cpt sim --interface bytes`): the same commands, bit for
    // bit, and the same declared source.
    let sim_out = d.out.join("sim");
    let sim = cpt()
        .args(["sim", "--interface", "bytes", "--out"])
        .arg(&sim_out)
        .output()
        .unwrap();
    let (s_out, s_err) = check(&sim);
    assert!(sim.status.success(), "{s_out}\n{s_err}");
    let cs = commands(&sim_out);
    assert!(
        cs.len() > 1000 && ca.len() >= cs.len(),
        "{} {}",
        cs.len(),
        ca.len()
    );
    if let Some(i) = (0..cs.len()).find(|&i| cs[i] != ca[i]) {
        panic!(
            "first divergence from cpt sim --interface bytes at command {i}: {} vs {}",
            cs[i], ca[i]
        );
    }
    assert_eq!(summary(&sim_out)["declared"], a["declared"]);
    // And the source the iceoryx2 raw path declares for this seed (`cpt
    // sim`): the formats' quantisation, amplified by the closed loop,
    // moves the point by less than the success radius.
    let raw_out = d.out.join("raw");
    let raw = cpt().args(["sim", "--out"]).arg(&raw_out).output().unwrap();
    check(&raw);
    assert!(raw.status.success(), "cpt sim did not declare");
    let xy = |s: &serde_json::Value| {
        let d = &s["declared"];
        (d["x_m"].as_f64().unwrap(), d["y_m"].as_f64().unwrap())
    };
    let ((bx, by), (rx, ry)) = (xy(&a), xy(&summary(&raw_out)));
    let apart = (bx - rx).hypot(by - ry);
    assert!(
        apart < 10.0,
        "byte and raw paths declared {apart:.1} m apart"
    );
    let replayed = a_out.join("replay");
    let o = replay_bytes(&a_out)
        .arg("--out")
        .arg(&replayed)
        .output()
        .unwrap();
    let (o_out, o_err) = check(&o);
    assert!(o.status.success(), "{o_out}\n{o_err}");
    let live = missionlog::read(&a_out.join("mission.mcap")).unwrap();
    let offline = missionlog::read(&replayed.join("mission.mcap")).unwrap();
    let by_t = |log: &missionlog::MissionLog| -> std::collections::BTreeMap<u64, (u64, u64)> {
        log.commands
            .iter()
            .map(|c| (c.t_ns, (c.heading_deg.to_bits(), c.speed_mps.to_bits())))
            .collect()
    };
    let (l, r) = (by_t(&live), by_t(&offline));
    let common: Vec<u64> = l.keys().filter(|t| r.contains_key(t)).copied().collect();
    assert!(common.len() > 1000, "{} common commands", common.len());
    for t in &common {
        assert_eq!(l[t], r[t], "live and replayed commands differ at {t} ns");
    }
    assert_eq!(
        live.declaration.map(|x| (x.x_m.to_bits(), x.y_m.to_bits())),
        offline
            .declaration
            .map(|x| (x.x_m.to_bits(), x.y_m.to_bits()))
    );
    d.assert_clean();
}

/// `cpt replay-bytes` of a byte-level run's recordings in `out`.
fn replay_bytes(out: &Path) -> Command {
    let mut c = cpt();
    c.arg("replay-bytes")
        .arg(out.join("bytes-sensors.mcap"))
        .arg(out.join("bytes-frontseat.mcap"))
        .arg("--config")
        .arg(out.join("hil-bytes/mission.toml"));
    c
}

/// cpt-sensors' report of each of its ports in its log: every frame
/// decoded (some, none rejected), and, with `no_losses`, the port never
/// lost.
fn assert_ports_decoded(sensors_log: &str, no_losses: bool) {
    for port in ["fluorometer", "flow"] {
        let line = sensors_log
            .lines()
            .find(|l| l.contains(&format!("port=\"{port}\"")))
            .unwrap_or_else(|| panic!("no report of port {port}:\n{sensors_log}"));
        assert!(
            line.contains("rejected=0") && (!no_losses || line.contains("losses=0")),
            "{line}"
        );
        assert!(!line.contains("frames=0 "), "nothing decoded: {line}");
    }
}

/// Every position the front seat sent in the byte-level run in `out` (the
/// `$BFNVG` fixes of its recording), placed on the mission's frame as
/// cpt-frontseat places them: as bits.
fn recorded_fixes(out: &Path) -> std::collections::HashSet<(u64, u64)> {
    use cpt_backseat::spi::{parse_bf, Bf};
    let cfg =
        cpt_protocol::config::MissionConfig::load(&out.join("hil-bytes/mission.toml")).unwrap();
    let frame = cfg.frame();
    let rec = cpt_runtime::record::read(&out.join("bytes-frontseat.mcap")).unwrap();
    let rx = rec
        .streams
        .iter()
        .position(|s| s.name == "frontseat" && s.direction != "tx")
        .expect("the front seat's received stream");
    let mut framer =
        cpt_drivers::framing::LineFramer::<{ cpt_protocol::interface::MAX_LINE_BYTES }>::default();
    let mut fixes = std::collections::HashSet::new();
    for (_, _, bytes) in rec.reads.iter().filter(|r| r.0 == rx) {
        framer.push(bytes, |l| {
            if let Ok(Bf::Nvg(n)) = l.map_err(|_| ()).and_then(|l| parse_bf(l).map_err(|_| ())) {
                let (x, y) = frame.to_local(cpt_protocol::geo::LatLon {
                    lat_deg: n.lat_deg,
                    lon_deg: n.lon_deg,
                });
                fixes.insert((x.to_bits(), y.to_bits()));
            }
        });
    }
    fixes
}

/// The recordings of a byte-level run re-flown by the vehicle profile's
/// own daemons (no simulator): `cpt replay-bytes --daemons-mission` turns
/// every port into a replay port of its recorded stream; cpt-watchdog,
/// cpt-executive, cpt-sensors and cpt-frontseat run on it in a vehicle
/// domain for some seconds of the recording. Every frame decodes, nothing
/// aborts, and every navigated position the executive receives is one the
/// front seat sent in the original run, bit for bit (the same bytes
/// through the same drivers).
fn replay_with_the_daemons(out: &Path) {
    let mission = out.join("replay-daemons.toml");
    let o = replay_bytes(out)
        .arg("--daemons-mission")
        .arg(&mission)
        .output()
        .unwrap();
    let (o_out, o_err) = check(&o);
    assert!(o.status.success(), "{o_out}\n{o_err}");
    let name = format!("rpd{}", std::process::id() % 100_000);
    let domain = Domain::new(&name, DomainKind::Vehicle, &default_ipc_root()).unwrap();
    domain.purge();
    // Whatever happens below, the daemons are stopped and the domain
    // purged (a failed assertion must not leave them behind).
    let mut stack = VehicleStack {
        domain,
        daemons: Vec::new(),
    };
    let dir = out.join("replay-daemons");
    std::fs::create_dir_all(&dir).unwrap();
    let bin = |d: &str| Path::new(env!("CARGO_BIN_EXE_cpt")).with_file_name(d);
    let spawn = |d: &str, extra: &[&std::ffi::OsStr]| {
        let log = std::fs::File::create(dir.join(format!("{d}.log"))).unwrap();
        Command::new(bin(d))
            .args(["--domain", &name, "--vehicle", "--config"])
            .arg(&mission)
            .args(extra)
            .current_dir(root())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap()
    };
    let latch = dir.join("abort.latch");
    let log = dir.join("mission.mcap");
    stack.daemons = vec![
        spawn(
            "cpt-watchdog",
            &["--latch-file".as_ref(), latch.as_os_str()],
        ),
        spawn("cpt-executive", &["--log".as_ref(), log.as_os_str()]),
        spawn("cpt-sensors", &[]),
        spawn("cpt-frontseat", &[]),
    ];
    // Some seconds of the recording (it plays at the pace it was made).
    let ticks = dir.join("cpt-executive.log");
    assert!(
        wait_for_log(&ticks, "find_plume", Duration::from_secs(30)),
        "the replayed mission did not start its search"
    );
    std::thread::sleep(Duration::from_secs(8));
    for d in stack.daemons.iter_mut().rev() {
        stop(d);
    }
    let text = |d: &str| std::fs::read_to_string(dir.join(format!("{d}.log"))).unwrap();
    assert!(
        !text("cpt-watchdog").contains("ABORT"),
        "{}",
        text("cpt-watchdog")
    );
    // (The replay port closes at the recording's end: not a loss here,
    // since the daemons stop first; not asserted either way.)
    assert_ports_decoded(&text("cpt-sensors"), false);
    let fs = text("cpt-frontseat");
    let stop_line = fs
        .lines()
        .find(|l| l.contains("cpt-frontseat stopping"))
        .unwrap();
    assert!(
        stop_line.contains("nav_rejected=0") && !stop_line.contains("nav_sent=0 "),
        "{stop_line}"
    );
    // Against every fix the front seat sent in the original run, not the
    // fixes its samples happened to hold: a sample holds the newest fix,
    // and which fix is newest when a sample is made depends on the
    // scheduling of both runs (seen once beside two busy loops).
    let seen = recorded_fixes(out);
    assert!(seen.len() >= 50, "{} recorded fixes", seen.len());
    let replayed = missionlog::read(&log).unwrap();
    let valid: Vec<_> = replayed
        .samples
        .iter()
        .filter(|s| s.sample.position_m.valid)
        .collect();
    assert!(valid.len() >= 50, "{} samples with a position", valid.len());
    for s in &valid {
        let p = &s.sample.position_m;
        assert!(
            seen.contains(&(p.x.to_bits(), p.y.to_bits())),
            "a position the original run never had: {p:?}"
        );
    }
    stack.domain.purge();
    assert!(
        stack.domain.leftovers().is_empty(),
        "{:?}",
        stack.domain.leftovers()
    );
}

/// Daemons of a vehicle domain, killed (if still running) and the domain
/// purged when dropped.
struct VehicleStack {
    domain: Domain,
    daemons: Vec<Child>,
}

impl Drop for VehicleStack {
    fn drop(&mut self) {
        for d in self.daemons.iter_mut() {
            if d.try_wait().ok().flatten().is_none() {
                let _ = d.kill();
                let _ = d.wait();
            }
        }
        self.domain.purge();
    }
}

/// The last lines of every daemon's log in `out` (for a failure message).
fn log_tails(out: &Path) -> String {
    [
        "cpt-sim",
        "cpt-frontseat",
        "cpt-sensors",
        "cpt-watchdog",
        "cpt-executive",
    ]
    .map(|p| {
        let text = std::fs::read_to_string(out.join(format!("{p}.log"))).unwrap_or_default();
        let tail: Vec<&str> = text.lines().filter(|l| !l.contains("iceoryx2")).collect();
        format!(
            "== {p}\n{}",
            tail[tail.len().saturating_sub(12)..].join("\n")
        )
    })
    .join("\n")
}

/// Field `key=value` of the first line of `log` (a daemon's log in `out`)
/// that contains `needle`, as a number.
fn logged(out: &Path, log: &str, needle: &str, key: &str) -> u64 {
    let text = std::fs::read_to_string(out.join(format!("{log}.log"))).unwrap();
    let line = text
        .lines()
        .find(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("no {needle:?} in {log}.log:\n{text}"));
    let at = line
        .find(&format!(" {key}="))
        .unwrap_or_else(|| panic!("no {key} in {line}"));
    line[at + key.len() + 2..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{key} in {line}"))
}

/// A byte-level HIL run of the default mission at 30x with `faults`, in a
/// domain of its own (an abort stays latched in its domain).
fn byte_run(name: &str, faults: &[&str]) -> (TestDomain, PathBuf, serde_json::Value) {
    let d = TestDomain::new(name);
    let out = d.out.join(name);
    let mut c = cpt();
    c.args(["run", "--interface", "bytes", "--domain", d.name(), "--out"])
        .arg(&out);
    for f in faults {
        c.args(["--byte-fault", f]);
    }
    let run = c.output().unwrap();
    let (stdout, stderr) = check(&run);
    assert!(
        out.join("summary.json").exists(),
        "{name}: no summary\n{stdout}\n{stderr}"
    );
    let s = summary(&out);
    (d, out, s)
}

#[test]
fn byte_level_faults_end_in_the_documented_safe_state() {
    let contains = |out: &Path, log: &str, needle: &str| {
        let text = std::fs::read_to_string(out.join(format!("{log}.log"))).unwrap();
        assert!(
            text.contains(needle),
            "{needle:?} not in {log}.log:\n{text}"
        );
    };
    // Line noise on the fluorometer's serial line for a minute: every junk
    // line is rejected and counted, no valid line is lost, nothing aborts.
    // Then the line goes silent: instrument_stale, 10 s of sample time later.
    let (d, out, s) = byte_run(
        "bf-fl",
        &["fluorometer-garbage@30+60", "fluorometer-silent@100"],
    );
    assert_eq!(s["outcome"], "aborted", "{s}");
    assert_eq!(s["abort_cause"], "instrument_stale", "{s}");
    assert_eq!(s["vehicle_safe_action"], true, "{}", log_tails(&out));
    contains(&out, "cpt-watchdog", "InstrumentStale(Fluorometer)");
    let written = logged(&out, "cpt-sim", "byte interface emitted", "eco_lines");
    let junk = logged(&out, "cpt-sim", "byte interface emitted", "junk_lines");
    assert!(junk >= 250, "a minute of noise before 5 Hz lines: {junk}");
    let port = "port=\"fluorometer\"";
    assert_eq!(logged(&out, "cpt-sensors", port, "frames"), written);
    assert_eq!(logged(&out, "cpt-sensors", port, "rejected"), junk);
    // The abort reached the vehicle through its front seat.
    contains(&out, "cpt-frontseat", "abort_sent=true");
    contains(&out, "cpt-sim", "the payload aborted the mission ($BPABT)");
    d.assert_clean();
    drop(d);

    // The ADCP goes silent.
    let (d, out, s) = byte_run("bf-adcp", &["flow-silent@60"]);
    assert_eq!(s["abort_cause"], "instrument_stale", "{s}");
    assert_eq!(s["vehicle_safe_action"], true, "{}", log_tails(&out));
    contains(&out, "cpt-watchdog", "InstrumentStale(Flow)");
    d.assert_clean();
    drop(d);

    // The front seat drops the TCP connection for 10 s: navigation stops,
    // the watchdog aborts on it, cpt-frontseat reconnects and delivers the
    // abort, which the front seat latches.
    let (d, out, s) = byte_run("bf-fs", &["frontseat-drop@60+10"]);
    assert_eq!(s["abort_cause"], "nav_stale", "{s}");
    assert_eq!(s["vehicle_safe_action"], true, "{}", log_tails(&out));
    assert_eq!(
        logged(&out, "cpt-frontseat", "cpt-frontseat stopping", "losses"),
        1
    );
    assert_eq!(
        logged(&out, "cpt-frontseat", "cpt-frontseat stopping", "opens"),
        2
    );
    contains(&out, "cpt-frontseat", "abort_sent=true");
    contains(&out, "cpt-sim", "the payload aborted the mission ($BPABT)");
    d.assert_clean();
}

#[test]
fn every_daemon_answers_help_and_version_and_refuses_a_bad_mission_file_by_name() {
    let bad = std::env::temp_dir().join(format!("cpt-bad-{}.toml", std::process::id()));
    std::fs::write(&bad, "[origin]\nlat_deg = 1\n").unwrap();
    for daemon in [
        "cpt-sim",
        "cpt-sensors",
        "cpt-executive",
        "cpt-watchdog",
        "cpt-frontseat",
    ] {
        let exe = Path::new(env!("CARGO_BIN_EXE_cpt")).with_file_name(daemon);
        for flag in ["--help", "--version"] {
            let out = Command::new(&exe).arg(flag).output().unwrap();
            assert!(out.status.success(), "{daemon} {flag}");
            assert!(
                String::from_utf8_lossy(&out.stdout).contains(daemon),
                "{daemon} {flag}"
            );
        }
        let out = Command::new(&exe)
            .args([
                "--domain",
                &format!("t{}-bad", std::process::id()),
                "--config",
            ])
            .arg(&bad)
            .current_dir(root())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{daemon} accepted a bad mission file"
        );
        assert!(!stderr.contains("panicked"), "{daemon}: {stderr}");
        assert!(
            stderr.contains(bad.to_str().unwrap()) && stderr.contains("missing field"),
            "{daemon}: {stderr}"
        );
    }
    let _ = std::fs::remove_file(&bad);
}

fn signal(pattern: &str, sig: &str) -> bool {
    Command::new("pkill")
        .args([sig, "-f", "--", pattern])
        .status()
        .unwrap()
        .success()
}

fn wait_run(mut run: Child, limit: Duration) -> Output {
    let start = Instant::now();
    loop {
        if run.try_wait().unwrap().is_some() {
            return run.wait_with_output().unwrap();
        }
        assert!(start.elapsed() < limit, "cpt run did not end");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_stalled_sensors_process_is_stale_for_the_executive_and_the_watchdog_and_stays_aborted() {
    let d = TestDomain::new("stall");
    let run = spawn_run_10x(&d, &[]);
    assert!(wait_for_log(
        &d.out.join("cpt-executive.log"),
        "behavior",
        Duration::from_secs(60)
    ));
    let sensors = format!(
        "cpt-sensors --config config/mission.toml --domain {} ",
        d.name()
    );
    assert!(signal(&sensors, "-STOP"), "no cpt-sensors to stop");
    let wd_log = d.out.join("cpt-watchdog.log");
    let aborted = wait_for_log(&wd_log, "ABORT latched", Duration::from_secs(20));
    assert!(signal(&sensors, "-CONT"));
    assert!(aborted, "the watchdog never aborted on stale samples");
    let out = wait_run(run, Duration::from_secs(60));
    let (stdout, stderr) = check(&out);
    assert!(!out.status.success());
    let s = summary(&d.out);
    assert_eq!(s["abort_cause"], "samples_stale", "{stdout}\n{stderr}");
    let exec_log = std::fs::read_to_string(d.out.join("cpt-executive.log")).unwrap();
    assert!(
        exec_log.contains("no sample within"),
        "the executive did not see the samples go stale"
    );
    // Policy "abort": samples came back (SIGCONT) and the latch held.
    assert_eq!(s["outcome"], "aborted");
    d.assert_clean();
}

#[test]
fn an_injected_slow_cycle_is_a_recorded_deadline_miss() {
    let d = TestDomain::new("slow");
    // cpt-sim's 100th cycle takes 60 ms more (10 ms period at 10x).
    let run = spawn_run_10x(
        &d,
        &[
            (cpt_runtime::daemon::SLOW_CYCLE_AT_ENV, "100"),
            (cpt_runtime::daemon::SLOW_CYCLE_MS_ENV, "60"),
        ],
    );
    let wd_log = d.out.join("cpt-watchdog.log");
    let reported = wait_for_log(&wd_log, "deadline misses reported", Duration::from_secs(30));
    let sim_log = d.out.join("cpt-sim.log");
    let warned = wait_for_log(&sim_log, "deadline missed", Duration::from_secs(5));
    // Stop the mission early: the test is about the accounting.
    let cpt_run = format!("cpt run --speed 10 --domain {} ", d.name());
    signal(&cpt_run, "-INT");
    let out = wait_run(run, Duration::from_secs(30));
    check(&out);
    assert!(warned, "cpt-sim did not log the miss");
    assert!(
        reported,
        "the miss did not reach the watchdog through LoopStats"
    );
    let wd = std::fs::read_to_string(&wd_log).unwrap();
    // cpt-sim's report (on a busy machine another daemon may report a
    // real miss of its own first).
    let line = wd
        .lines()
        .find(|l| l.contains("deadline misses reported") && l.contains("cpt-sim"))
        .unwrap_or_else(|| panic!("no report of cpt-sim's miss:\n{wd}"));
    // At least the injected miss; on a busy machine a 10 ms cycle at 10x
    // can miss for real as well, and those are counted too.
    let misses = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("misses="))
        .and_then(|n| n.parse::<u64>().ok());
    assert!(line.contains("cpt-sim") && misses >= Some(1), "{line}");
    // ... and the mission log, through the executive's LoopStats stream.
    let log = missionlog::read(&d.out.join("mission.mcap")).unwrap();
    let sim_misses = log
        .loop_stats
        .iter()
        .filter(|(_, v)| v["process"] == "cpt-sim")
        .filter_map(|(_, v)| v["total"]["misses"].as_u64())
        .max();
    assert!(
        sim_misses >= Some(1),
        "the log's cpt-sim LoopStats show no miss: {sim_misses:?}"
    );
    let processes: std::collections::BTreeSet<&str> = log
        .loop_stats
        .iter()
        .filter_map(|(_, v)| v["process"].as_str())
        .collect();
    assert!(processes.len() >= 3, "LoopStats of {processes:?} only");
    d.assert_clean();
}

fn count_in(path: &Path, needle: &str) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.matches(needle).count())
}

/// The pgrep pattern of a daemon of the test's domain.
fn daemon_of(d: &TestDomain, name: &str) -> String {
    format!("{name} --config config/mission.toml --domain {} ", d.name())
}

#[test]
fn a_killed_watchdog_is_restarted_and_the_run_reports_it() {
    let d = TestDomain::new("wdkill");
    let run = spawn_run_10x(&d, &[]);
    let wd_log = d.out.join("cpt-watchdog.log");
    assert!(wait_for_log(
        &d.out.join("cpt-executive.log"),
        "behavior",
        Duration::from_secs(60)
    ));
    assert!(
        signal(&daemon_of(&d, "cpt-watchdog"), "-KILL"),
        "no watchdog"
    );
    // The restarted watchdog appends to the same log.
    let start = Instant::now();
    while count_in(&wd_log, "cpt-watchdog ready") < 2 {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the watchdog was not restarted"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // End the mission early (Ctrl-C): the report must count the death.
    let _ = Command::new("kill")
        .args(["-INT", &run.id().to_string()])
        .status();
    let out = wait_run(run, Duration::from_secs(60));
    let (stdout, stderr) = check(&out);
    assert!(
        stderr.contains("cpt-watchdog restarted (1 of 3)"),
        "{stderr}"
    );
    assert!(
        !out.status.success(),
        "a daemon died: exit status 1\n{stdout}"
    );
    let s = summary(&d.out);
    assert_eq!(s["daemon_exits"], 1, "{stdout}");
    assert_eq!(s["watchdog_restarts"], 1);
    assert_eq!(s["stop_reason"], "interrupted");
    d.assert_clean();
}

#[test]
fn the_daemons_die_with_a_killed_cpt_run() {
    let d = TestDomain::new("runkill");
    let mut run = spawn_run_10x(&d, &[]);
    assert!(wait_for_log(
        &d.out.join("cpt-executive.log"),
        "behavior",
        Duration::from_secs(60)
    ));
    run.kill().unwrap();
    let _ = run.wait();
    let pattern = format!("--domain {} ", d.name());
    let start = Instant::now();
    loop {
        let ps = Command::new("pgrep")
            .args(["-f", "--", &pattern])
            .output()
            .unwrap();
        if ps.stdout.is_empty() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "daemons outlived their launcher: {}",
            String::from_utf8_lossy(&ps.stdout)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_tool_attached_to_cpt_map_receives_the_source_likelihood_map() {
    use cpt_protocol::wire::{self, services};
    use cpt_runtime::ipc::{node_named, Sub};
    let d = TestDomain::new("map");
    let mut run = cpt()
        .args([
            "run",
            "--sync",
            "--speed",
            "50",
            "--domain",
            d.name(),
            "--out",
        ])
        .arg(&d.out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut maps: Vec<wire::MapGridMsg> = Vec::new();
    {
        // An outside tool: its own node, an observer of cpt/map, any epoch;
        // attached once the stack is up (each run starts its domain on a
        // fresh salt).
        assert!(
            wait_for_log(
                &d.out.join("cpt-executive.log"),
                "cpt-executive ready",
                Duration::from_secs(60)
            ),
            "the executive never came up"
        );
        let cfg = d.domain.config().unwrap();
        let node = node_named(&cfg, "test-map-reader").unwrap();
        let mut sub: Sub<wire::MapGridMsg> =
            Sub::observer(&node, &services::MAP, 0).expect("cpt/map opened");
        sub.accept_any_epoch(true);
        let start = Instant::now();
        while run.try_wait().unwrap().is_none() {
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "cpt run did not end"
            );
            while let Some(m) = sub.take() {
                maps.push(m);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        while let Some(m) = sub.take() {
            maps.push(m);
        }
    }
    let out = run.wait_with_output().unwrap();
    let (stdout, stderr) = check(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    // The map the declaration was made from: the last published before
    // it (the mission then looks for another source in a map that
    // explains the declared one).
    let s = summary(&d.out);
    let declared_ns = (s["declarations"][0]["time_s"].as_f64().unwrap() * 1e9).round() as u64;
    let received = maps.len();
    assert!(received >= 2, "only {received} maps");
    let m = *maps
        .iter()
        .rfind(|m| m.header.t_ns <= declared_ns)
        .expect("no map before the declaration");
    assert!(
        maps.iter().any(|m| m.header.t_ns > declared_ns),
        "no map after the declaration (the search for another source)"
    );
    let (nx, ny) = (usize::from(m.nx), usize::from(m.ny));
    assert!(nx > 10 && ny > 5 && nx <= wire::MAP_GRID_MAX_X && ny <= wire::MAP_GRID_MAX_Y);
    let cells = &m.levels[..nx * ny];
    assert!(cells.contains(&255), "no peak in the grid");
    let region = m.region[..nx * ny].iter().filter(|r| **r == 1).count();
    assert!(
        region > 0 && region < nx * ny / 4,
        "{region} region cells of {}",
        nx * ny
    );
    // The map's mean is where the run declared the source.
    let (dx, dy) = (
        s["declared"]["x_m"].as_f64().unwrap() - m.mean_x_m,
        s["declared"]["y_m"].as_f64().unwrap() - m.mean_y_m,
    );
    assert!(dx.hypot(dy) < 1e-9, "declared vs map mean: {dx}, {dy}");
    // The run's containment figure is this grid's, for the true source
    // (the campaign's source_in_map_region, at the grid's resolution).
    let inside = cpt_missionlog::grid_region_contains(
        &m,
        s["source"]["x_m"].as_f64().unwrap(),
        s["source"]["y_m"].as_f64().unwrap(),
    );
    assert_eq!(s["source_in_map_region"], inside, "{s}");
    // A point far outside the OpArea is in no region.
    assert!(!cpt_missionlog::grid_region_contains(&m, 1e6, 1e6));
    d.assert_clean();
}

#[test]
fn ctrl_c_on_cpt_run_stops_the_stack_and_the_summary_says_so() {
    let d = TestDomain::new("ctrlc");
    let run = spawn_run_10x(&d, &[]);
    // Once the mission runs (the simulator says so in its log).
    assert!(
        wait_for_log(
            &d.out.join("cpt-sim.log"),
            "mission time starts",
            Duration::from_secs(60)
        ),
        "the mission never started"
    );
    // SAFETY: kill(2) on our child.
    unsafe {
        libc::kill(run.id() as libc::pid_t, libc::SIGINT);
    }
    let out = wait_run(run, Duration::from_secs(60));
    let (stdout, stderr) = check(&out);
    let s = summary(&d.out);
    assert_eq!(s["stop_reason"], "interrupted", "{s}\n{stdout}\n{stderr}");
    assert_eq!(s["outcome"], "stopped", "{s}");
    assert!(!out.status.success(), "an interrupted run is no success");
    d.assert_clean();
}

/// `cpt soak --parallel 2` flies its missions two at a time, each stack in
/// a domain of its own, counts what a nominal mission must never show and
/// leaves nothing behind.
#[test]
fn a_parallel_soak_flies_every_mission_in_its_own_domain_and_leaves_nothing() {
    let d = TestDomain::new("soak");
    let run = cpt()
        .args([
            "soak",
            "--runs",
            "3",
            "--parallel",
            "2",
            "--time-limit-s",
            "60",
            "--speed",
            "30",
            "--seed",
            "7",
            "--out",
        ])
        .arg(&d.out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = run.id();
    let out = run.wait_with_output().unwrap();
    let (o, e) = check(&out);
    assert!(out.status.success(), "{o}\n{e}");
    let soak: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.out.join("soak.json")).unwrap()).unwrap();
    assert_eq!(soak["runs"], 3, "{soak}");
    assert_eq!(soak["parallel"], 2, "{soak}");
    assert_eq!(soak["aborts"], 0, "{soak}");
    assert_eq!(soak["daemon_exits"], 0, "{soak}");
    assert_eq!(soak["missions_with_log_loss"], 0, "{soak}");
    let seeds: Vec<u64> = soak["missions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [7, 8, 9], "{soak}");
    for seed in seeds {
        assert!(d.out.join(format!("runs/{seed}/mission.mcap")).exists());
        let name = format!("s{}-{seed}", pid % 10_000);
        let domain = Domain::new(&name, DomainKind::Sim, &default_ipc_root()).unwrap();
        assert!(
            domain.leftovers().is_empty(),
            "{name}: {:?}",
            domain.leftovers()
        );
        assert!(
            !domain.root().exists() && !domain.salt_path().exists(),
            "{name}"
        );
    }
}

/// Put `what` at `path` where a latch file would be: something that is
/// not a private regular file of ours.
fn plant_at_latch(path: &Path, what: &str) {
    use std::os::unix::fs::PermissionsExt;
    let _ = std::fs::remove_file(path);
    let _ = std::fs::remove_dir_all(path);
    match what {
        "fifo" => {
            let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
            // SAFETY: a valid NUL-terminated path.
            assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        }
        "socket" => {
            let l = std::os::unix::net::UnixListener::bind(path).unwrap();
            std::mem::forget(l);
        }
        "directory" => std::fs::create_dir(path).unwrap(),
        "symlink" => std::os::unix::fs::symlink("/dev/null", path).unwrap(),
        "0644 file" => {
            std::fs::write(path, "1 cage\n").unwrap();
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644)).unwrap();
        }
        _ => unreachable!(),
    }
}

/// `cpt abort --domain NAME`, which must answer within `limit` (a FIFO at
/// the latch path once hung it): its exit code and output.
fn abort_status(name: &str, limit: Duration) -> (Option<i32>, String) {
    let mut child = cpt()
        .args(["abort", "--domain", name])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("cpt abort --domain {name} hung for {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    let (out, err) = check(&o);
    (o.status.code(), format!("{out}{err}"))
}

#[test]
fn anything_but_a_private_file_at_the_latch_path_aborts_before_the_first_command_and_hangs_nothing()
{
    for what in ["fifo", "socket", "directory", "symlink", "0644 file"] {
        let d = TestDomain::new("plant");
        cpt_runtime::ipc::ensure_private_dir(&d.domain.parent).unwrap();
        let path = latch(&d.domain);
        plant_at_latch(&path, what);
        let run = cpt()
            .args(["run", "--speed", "30", "--domain", d.name(), "--out"])
            .arg(&d.out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let o = wait_run(run, Duration::from_secs(120));
        let (stdout, stderr) = check(&o);
        assert!(!o.status.success(), "{what}: {stdout}{stderr}");
        let s = summary(&d.out);
        assert_eq!(s["abort_cause"], "latch_unreadable", "{what}: {s}");
        // The watchdog's first verdict was the abort, and the executive,
        // which waits for it, never sent a planner command.
        let log = missionlog::read(&d.out.join("mission.mcap")).unwrap();
        let first = log.aborts.first().expect("no abort in the log");
        assert_eq!(
            (first.source.as_str(), first.cause.as_str()),
            ("watchdog", "latch_unreadable"),
            "{what}: {:?}",
            log.aborts
        );
        assert!(!log.commands.is_empty(), "{what}: no command logged");
        assert!(
            log.commands
                .iter()
                .all(|c| c.kind != missionlog::CommandKind::Planner),
            "{what}: a planner command went out with an unreadable latch"
        );
        // The record now holds the abort, except where nothing can be
        // renamed over the path (a directory): reported unwritable.
        if what == "directory" {
            assert!(
                log.aborts
                    .iter()
                    .any(|a| a.latch_record.as_deref() == Some("unwritable")),
                "{what}: {:?}",
                log.aborts
            );
        } else {
            assert_eq!(
                cpt_runtime::latch::read(&path).unwrap(),
                cpt_runtime::latch::LatchState::Latched(
                    cpt_protocol::codes::AbortCode::LatchUnreadable
                ),
                "{what}"
            );
        }
        let (code, text) = abort_status(d.name(), Duration::from_secs(30));
        assert_eq!(code, Some(1), "{what}: {text}");
        let _ = std::fs::remove_dir_all(&path);
        d.assert_clean();
    }
}
