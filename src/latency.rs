//! `cpt latency`: IPC and deadline figures on this machine, in one run.
//!
//! 1. One hop of a `SensorSample`-sized message between two processes over
//!    iceoryx2: the consumer busy-polls (`iceoryx2_poll`) or sleeps on an
//!    iceoryx2 event (`iceoryx2_event`).
//! 2. The same hop over a UDP loopback socket, same payload and pacing, the
//!    consumer in a blocking `recv` (`udp`): the baseline.
//! 3. Through the real stack (the four daemons, free-running): the
//!    executive's reaction latency (sample published → command published,
//!    from its LoopStats) and the end-to-end latency from a raw navigation
//!    reading published by `cpt-sim` to the command built from it.
//! 4. The wake-up lateness of a fixed-rate loop at the rate
//!    (`clock_nanosleep` absolute deadlines), with misses and skips.
//!
//! Latencies are one clock (`CLOCK_MONOTONIC`) read by both processes.

use std::net::UdpSocket;
use std::path::Path;
use std::process::{Command as Proc, Stdio};
use std::time::{Duration, Instant};

use cpt_protocol::wire::{self, services, Process, ServiceSpec};
use cpt_protocol::Nanos;
use cpt_runtime::daemon::{self, Signals, Ticker};
use cpt_runtime::ipc::{self, Domain, DomainKind, Pub, Sub, Wake};
use cpt_runtime::loopstats::Latency;
use serde::Serialize;

/// The hop benchmark's own service (same QoS shape as the sample stream).
pub const HOP: ServiceSpec = ServiceSpec {
    name: "cpt/latency/hop",
    owner: Process::Sensors,
    max_publishers: 1,
    max_subscribers: 2,
    buffer: 64,
    history: 0,
};

#[derive(Clone, Debug, Default, Serialize)]
pub struct PathStats {
    pub samples: u64,
    pub lost: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl PathStats {
    fn of(values_ns: &mut [u64], sent: u64) -> PathStats {
        values_ns.sort_unstable();
        let n = values_ns.len();
        let q = |q: f64| {
            if n == 0 {
                0.0
            } else {
                values_ns[((n - 1) as f64 * q).round() as usize] as f64 / 1000.0
            }
        };
        PathStats {
            samples: n as u64,
            lost: sent.saturating_sub(n as u64),
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: values_ns.last().map_or(0.0, |v| *v as f64 / 1000.0),
        }
    }
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct LoopFigures {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub misses: u64,
    pub skips: u64,
    pub cycles: u64,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Report {
    pub rate_hz: f64,
    pub seconds: f64,
    pub load: bool,
    /// `cpt-executive --spin-us` used for the stack paths.
    pub executive_spin_us: u64,
    /// SCHED_FIFO priority requested for the measuring thread, its peers
    /// and the stack's daemons (None: SCHED_OTHER).
    pub rt_priority: Option<u8>,
    /// Whether SCHED_FIFO was granted to the measuring thread.
    pub realtime: bool,
    pub payload_bytes: usize,
    pub iceoryx2_poll: PathStats,
    pub iceoryx2_event: PathStats,
    pub udp: PathStats,
    pub reaction: PathStats,
    pub end_to_end: PathStats,
    #[serde(rename = "loop")]
    pub fixed_rate_loop: LoopFigures,
}

impl Report {
    /// The figures as `cpt latency` prints them.
    pub fn table(&self, rate_hz: f64) -> String {
        use std::fmt::Write;
        let mut t = String::new();
        let _ = writeln!(
            t,
            "{:<16} {:>8} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "path", "samples", "lost", "p50 us", "p90 us", "p99 us", "p99.9 us", "max us"
        );
        for (name, p) in [
            ("iceoryx2_poll", &self.iceoryx2_poll),
            ("iceoryx2_event", &self.iceoryx2_event),
            ("udp", &self.udp),
            ("reaction", &self.reaction),
            ("end_to_end", &self.end_to_end),
        ] {
            let _ = writeln!(
                t,
                "{:<16} {:>8} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                name, p.samples, p.lost, p.p50_us, p.p90_us, p.p99_us, p.p999_us, p.max_us
            );
        }
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
        let _ = writeln!(
            t,
            "iceoryx2_event / udp: p50 {:.2}, p99 {:.2}; iceoryx2_poll / udp: p50 {:.2}, p99 {:.2}",
            ratio(self.iceoryx2_event.p50_us, self.udp.p50_us),
            ratio(self.iceoryx2_event.p99_us, self.udp.p99_us),
            ratio(self.iceoryx2_poll.p50_us, self.udp.p50_us),
            ratio(self.iceoryx2_poll.p99_us, self.udp.p99_us)
        );
        let l = &self.fixed_rate_loop;
        let _ = writeln!(
            t,
            "fixed-rate loop at {rate_hz} Hz: {} cycles, lateness p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us; {} deadline misses, {} skipped releases",
            l.cycles, l.p50_us, l.p99_us, l.p999_us, l.max_us, l.misses, l.skips
        );
        t
    }
}

/// Consumer side of a hop (run as `cpt latency-peer`): receive `count`
/// messages or until `timeout`, print the latencies (ns) one per line.
pub fn peer(
    mode: &str,
    domain: &str,
    ipc_root: &Path,
    port: u16,
    (count, timeout_s): (u64, f64),
    rt_priority: Option<u8>,
) -> Result<(), String> {
    // The sleeping consumers run at the measurement's priority; the
    // polling one never sleeps, and SCHED_FIFO would let it starve the
    // core (until the kernel's RT throttling stalls it for tens of ms).
    if mode != "poll" {
        daemon::realtime(rt_priority);
    }
    // SIGINT/SIGTERM end the peer cleanly (ports and node dropped).
    let signals = Signals::install().map_err(|e| format!("signal handlers: {e}"))?;
    let deadline = Instant::now() + Duration::from_secs_f64(timeout_s.max(1.0));
    let mut lat: Vec<u64> = Vec::with_capacity(count as usize);
    match mode {
        "poll" | "event" => {
            let d = Domain::new(domain, DomainKind::Sim, ipc_root).map_err(|e| e.to_string())?;
            let cfg = d.config().map_err(|e| e.to_string())?;
            let node = ipc::node_named(&cfg, "cpt-latency-peer").map_err(|e| e.to_string())?;
            let mut sub: Sub<wire::SampleMsg> =
                Sub::observer(&node, &HOP, HOP_EPOCH).map_err(|e| e.to_string())?;
            let listener = if mode == "event" {
                Some(Wake::listener(&node, &HOP).map_err(|e| e.to_string())?)
            } else {
                None
            };
            println!("ready");
            while (lat.len() as u64) < count
                && Instant::now() < deadline
                && !signals.stop_requested()
            {
                if let Some(l) = &listener {
                    Wake::wait(l, Duration::from_millis(100));
                }
                while let Some(m) = sub.take() {
                    if m.header.seq == u64::MAX {
                        return print_all(&lat);
                    }
                    lat.push(daemon::monotonic_ns().saturating_sub(m.header.stamp_ns));
                }
            }
        }
        "udp" => {
            let sock = UdpSocket::bind(("127.0.0.1", port)).map_err(|e| e.to_string())?;
            sock.set_read_timeout(Some(Duration::from_secs(2)))
                .map_err(|e| e.to_string())?;
            println!("ready");
            let mut buf = [0u8; 2048];
            while (lat.len() as u64) < count
                && Instant::now() < deadline
                && !signals.stop_requested()
            {
                let Ok(n) = sock.recv(&mut buf) else { break };
                let now = daemon::monotonic_ns();
                if n < 16 {
                    continue;
                }
                let seq = u64::from_le_bytes(buf[0..8].try_into().unwrap_or([0; 8]));
                if seq == u64::MAX {
                    break;
                }
                let stamp = u64::from_le_bytes(buf[8..16].try_into().unwrap_or([0; 8]));
                lat.push(now.saturating_sub(stamp));
            }
        }
        other => return Err(format!("unknown peer mode {other:?}")),
    }
    print_all(&lat)
}

fn print_all(lat: &[u64]) -> Result<(), String> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    for v in lat {
        let _ = writeln!(out, "{v}");
    }
    Ok(())
}

fn spawn_peer(
    mode: &str,
    domain: &str,
    ipc_root: &Path,
    port: u16,
    count: u64,
    rate_hz: f64,
    rt_priority: Option<u8>,
) -> Result<std::process::Child, String> {
    // The peer gives up this long after it started: the whole run plus a
    // margin, so that a long run never loses its tail.
    let timeout_s = count as f64 / rate_hz + PEER_TIMEOUT_MARGIN_S;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut peer = Proc::new(exe);
    crate::stack::die_with_launcher(&mut peer);
    let mut child = peer
        .args([
            "latency-peer",
            "--mode",
            mode,
            "--domain",
            domain,
            "--port",
            &port.to_string(),
            "--count",
            &count.to_string(),
            "--timeout-s",
            &timeout_s.to_string(),
        ])
        .args(rt_priority.map(|p| format!("--rt-priority={p}")))
        .arg("--ipc-root")
        .arg(ipc_root)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| e.to_string())?;
    // Wait for "ready".
    use std::io::BufRead;
    let stdout = child.stdout.take().ok_or("no peer stdout")?;
    let mut reader = std::io::BufReader::new(stdout);
    let mut line = String::new();
    reader.read_line(&mut line).map_err(|e| e.to_string())?;
    if line.trim() != "ready" {
        return Err(format!("latency peer did not start: {line:?}"));
    }
    child.stdout = None;
    // Put the reader back by keeping it alive in a thread that collects.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut v = Vec::new();
        for l in reader.lines().map_while(Result::ok) {
            if let Ok(x) = l.trim().parse::<u64>() {
                v.push(x);
            }
        }
        let _ = tx.send(v);
    });
    PEER_RESULTS.with(|r| r.borrow_mut().push(rx));
    Ok(child)
}

thread_local! {
    static PEER_RESULTS: std::cell::RefCell<Vec<std::sync::mpsc::Receiver<Vec<u64>>>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn collect_peer(mut child: std::process::Child) -> Vec<u64> {
    let _ = child.wait();
    PEER_RESULTS
        .with(|r| r.borrow_mut().pop())
        .and_then(|rx| rx.recv_timeout(Duration::from_secs(30)).ok())
        .unwrap_or_default()
}

/// Run epoch of the hop's messages (the peer drops any other).
const HOP_EPOCH: u64 = 1;

/// Seconds a hop's peer waits beyond the run's own length.
const PEER_TIMEOUT_MARGIN_S: f64 = 60.0;

fn hop_iceoryx2(
    mode: &str,
    domain: &Domain,
    (rate_hz, count): (f64, u64),
    rt_priority: Option<u8>,
    signals: &Signals,
) -> Result<PathStats, String> {
    let cfg = domain.config().map_err(|e| e.to_string())?;
    let node = ipc::node_named(&cfg, "cpt-latency").map_err(|e| e.to_string())?;
    let mut publ: Pub<wire::SampleMsg> =
        Pub::new(&node, &HOP, Process::Sensors, HOP_EPOCH).map_err(|e| e.to_string())?;
    let notifier = Wake::notifier(&node, &HOP).map_err(|e| e.to_string())?;
    let child = spawn_peer(
        mode,
        &domain.name,
        &domain.parent,
        0,
        count,
        rate_hz,
        rt_priority,
    )?;
    std::thread::sleep(Duration::from_millis(100));
    let mut ticker = Ticker::new(Nanos::from_secs_f64(1.0 / rate_hz));
    for i in 0..count {
        if signals.stop_requested() {
            break;
        }
        ticker.wait();
        publ.send(wire::SampleMsg::default(), i, daemon::monotonic_ns());
        let _ = notifier.notify();
        ticker.finish();
    }
    std::thread::sleep(Duration::from_millis(50));
    let mut end = wire::SampleMsg::default();
    end.header.seq = u64::MAX;
    // Of the hop's epoch, or the peer would drop it as foreign.
    end.header.epoch = HOP_EPOCH;
    // The end marker bypasses the sequence: send it raw.
    for _ in 0..3 {
        publ.send_raw(end);
        let _ = notifier.notify();
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut lat = collect_peer(child);
    Ok(PathStats::of(&mut lat, count))
}

fn hop_udp(
    rate_hz: f64,
    count: u64,
    rt_priority: Option<u8>,
    signals: &Signals,
) -> Result<PathStats, String> {
    let probe = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    let port = probe.local_addr().map_err(|e| e.to_string())?.port();
    drop(probe);
    let child = spawn_peer(
        "udp",
        "unused",
        Path::new("/tmp"),
        port,
        count,
        rate_hz,
        rt_priority,
    )?;
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    sock.connect(("127.0.0.1", port))
        .map_err(|e| e.to_string())?;
    let mut buf = vec![0u8; std::mem::size_of::<wire::SampleMsg>()];
    let mut ticker = Ticker::new(Nanos::from_secs_f64(1.0 / rate_hz));
    for i in 0..count {
        if signals.stop_requested() {
            break;
        }
        ticker.wait();
        buf[0..8].copy_from_slice(&i.to_le_bytes());
        buf[8..16].copy_from_slice(&daemon::monotonic_ns().to_le_bytes());
        let _ = sock.send(&buf);
        ticker.finish();
    }
    buf[0..8].copy_from_slice(&u64::MAX.to_le_bytes());
    for _ in 0..3 {
        let _ = sock.send(&buf);
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut lat = collect_peer(child);
    Ok(PathStats::of(&mut lat, count))
}

fn fixed_rate_loop(rate_hz: f64, count: u64, signals: &Signals) -> LoopFigures {
    let mut t = Ticker::new(Nanos::from_secs_f64(1.0 / rate_hz));
    let mut lat = Latency::default();
    for _ in 0..count {
        if signals.stop_requested() {
            break;
        }
        let woke = t.wait();
        lat.record(woke.saturating_sub(t_ideal(&t)));
        t.finish();
    }
    let [p50, p99, p999, max, n, _p90] = lat.summary();
    LoopFigures {
        p50_us: p50 as f64 / 1000.0,
        p99_us: p99 as f64 / 1000.0,
        p999_us: p999 as f64 / 1000.0,
        max_us: max as f64 / 1000.0,
        misses: t.deadline_misses,
        skips: t.skipped_releases,
        cycles: n,
    }
}

/// The release the ticker just woke for (it has advanced to the next).
fn t_ideal(t: &Ticker) -> u64 {
    t.next_release_ns().saturating_sub(t.period().0)
}

/// The stack, free-running at real time, observed for `seconds`.
fn through_stack(
    seconds: f64,
    ipc_root: &Path,
    spin_us: u64,
    rt_priority: Option<u8>,
    signals: &Signals,
) -> Result<(PathStats, PathStats), String> {
    let name = format!("lat-{}", std::process::id());
    let domain = Domain::new(&name, DomainKind::Sim, ipc_root).map_err(|e| e.to_string())?;
    let cfg = domain.config().map_err(|e| e.to_string())?;
    let epoch = daemon::monotonic_ns();
    let exe_dir = std::env::current_exe().map_err(|e| e.to_string())?;
    let exe_dir = exe_dir.parent().ok_or("no exe dir")?.to_path_buf();
    let mut kids = Vec::new();
    for p in [
        Process::Watchdog,
        Process::Sim,
        Process::Sensors,
        Process::Executive,
    ] {
        let mut cmd = Proc::new(exe_dir.join(p.name()));
        crate::stack::die_with_launcher(&mut cmd);
        if p == Process::Executive {
            cmd.args(["--spin-us", &spin_us.to_string()]);
        }
        if let Some(prio) = rt_priority {
            cmd.args(["--rt-priority", &prio.to_string()]);
        }
        let child = cmd
            .args([
                "--config",
                "config/mission.toml",
                "--domain",
                &name,
                "--epoch",
                &epoch.to_string(),
            ])
            .arg("--ipc-root")
            .arg(ipc_root)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("{}: {e} (cargo build --release first)", p.name()))?;
        kids.push(child);
    }
    let node = ipc::node_named(&cfg, "cpt-latency").map_err(|e| e.to_string())?;
    let mut nav: Sub<wire::NavMsg> =
        Sub::observer(&node, &services::NAV, epoch).map_err(|e| e.to_string())?;
    let mut cmds: Sub<wire::CommandMsg> =
        Sub::observer(&node, &services::COMMAND, epoch).map_err(|e| e.to_string())?;
    let mut stats: Sub<wire::LoopStatsMsg> =
        Sub::observer(&node, &services::LOOPSTATS, epoch).map_err(|e| e.to_string())?;
    let mut nav_stamp: std::collections::VecDeque<(u64, u64)> = std::collections::VecDeque::new();
    let mut e2e = Vec::new();
    let mut reaction = [0u64; 6];
    let mut commands = 0u64;
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds && !signals.stop_requested() {
        std::thread::sleep(Duration::from_millis(2));
        while let Some(m) = nav.take() {
            nav_stamp.push_back((m.header.t_ns, m.header.stamp_ns));
            if nav_stamp.len() > 256 {
                nav_stamp.pop_front();
            }
        }
        while let Some(c) = cmds.take() {
            if c.sample_seq == 0 {
                continue;
            }
            commands += 1;
            if let Some(&(_, s)) = nav_stamp.iter().find(|(t, _)| *t == c.header.t_ns) {
                e2e.push(c.header.stamp_ns.saturating_sub(s));
            }
        }
        while let Some(s) = stats.take() {
            // The executive's histogram since start: keep the newest.
            if s.process == Process::Executive as u8 && s.reaction_ns[4] > 0 {
                reaction = s.reaction_ns;
            }
        }
    }
    for k in &kids {
        // SAFETY: kill(2) on our children.
        unsafe {
            libc::kill(k.id() as libc::pid_t, libc::SIGTERM);
        }
    }
    for mut k in kids {
        let _ = k.wait();
    }
    drop((nav, cmds, stats, node));
    let _ = domain.clean_dead_nodes();
    domain.purge();
    let us = |v: u64| v as f64 / 1000.0;
    let reaction = PathStats {
        samples: reaction[4],
        lost: 0,
        p50_us: us(reaction[0]),
        p90_us: us(reaction[5]),
        p99_us: us(reaction[1]),
        p999_us: us(reaction[2]),
        max_us: us(reaction[3]),
    };
    // Navigation comes at 5 Hz, samples at 10: half the commands have a
    // reading of their own sample time.
    let expected = commands / 2;
    Ok((reaction, PathStats::of(&mut e2e, expected)))
}

/// Run everything; `load` adds a CPU hog per core for the duration.
pub fn run(
    rate_hz: f64,
    seconds: f64,
    load: bool,
    ipc_root: &Path,
    spin_us: u64,
    rt_priority: Option<u8>,
) -> Result<Report, String> {
    // Ctrl-C or SIGTERM ends the measurement early, still cleaning up (the
    // peers, the stack's daemons and every shared-memory object).
    let signals = Signals::install().map_err(|e| format!("signal handlers: {e}"))?;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut hogs = Vec::new();
    if load {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        for _ in 0..n {
            let s = std::sync::Arc::clone(&stop);
            hogs.push(std::thread::spawn(move || {
                let mut x = 1u64;
                while !s.load(std::sync::atomic::Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            }));
        }
    }
    // After the hogs exist (they must not inherit SCHED_FIFO): the
    // measuring thread, and the peers it spawns, run at this priority.
    let realtime = daemon::realtime(rt_priority);
    if rt_priority.is_some() && !realtime {
        eprintln!("  warning: SCHED_FIFO not permitted: measuring under SCHED_OTHER");
    }
    let count = (rate_hz * seconds).max(10.0) as u64;
    let domain = Domain::new(
        &format!("latency-{}", std::process::id()),
        DomainKind::Sim,
        ipc_root,
    )
    .map_err(|e| e.to_string())?;
    eprintln!("  iceoryx2 hop, polling consumer ({count} messages at {rate_hz} Hz)");
    let interrupted = || -> Result<(), String> {
        if signals.stop_requested() {
            Err("interrupted: no figures written (everything was cleaned up)".into())
        } else {
            Ok(())
        }
    };
    let hops = (|| {
        let poll = hop_iceoryx2("poll", &domain, (rate_hz, count), rt_priority, &signals)?;
        interrupted()?;
        eprintln!("  iceoryx2 hop, event-driven consumer");
        let event = hop_iceoryx2("event", &domain, (rate_hz, count), rt_priority, &signals)?;
        Ok::<_, String>((poll, event))
    })();
    let _ = domain.clean_dead_nodes();
    domain.purge();
    let measured = (|| {
        let (poll, event) = hops?;
        interrupted()?;
        eprintln!("  UDP loopback hop");
        let udp = hop_udp(rate_hz, count, rt_priority, &signals)?;
        interrupted()?;
        eprintln!("  the stack: reaction and end-to-end latency ({seconds} s)");
        let (reaction, end_to_end) =
            through_stack(seconds, ipc_root, spin_us, rt_priority, &signals)?;
        interrupted()?;
        eprintln!("  fixed-rate loop at {rate_hz} Hz");
        let fixed_rate_loop = fixed_rate_loop(rate_hz, count, &signals);
        interrupted()?;
        Ok::<_, String>((poll, event, udp, reaction, end_to_end, fixed_rate_loop))
    })();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for h in hogs {
        let _ = h.join();
    }
    let (poll, event, udp, reaction, end_to_end, fixed_rate_loop) = measured?;
    Ok(Report {
        rate_hz,
        seconds,
        load,
        executive_spin_us: spin_us,
        rt_priority,
        realtime,
        payload_bytes: std::mem::size_of::<wire::SampleMsg>(),
        iceoryx2_poll: poll,
        iceoryx2_event: event,
        udp,
        reaction,
        end_to_end,
        fixed_rate_loop,
    })
}
