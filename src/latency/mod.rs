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

mod hops;
mod stack;

use std::path::Path;

use cpt_protocol::wire::{self};
use cpt_protocol::Nanos;
use cpt_runtime::daemon::{self, Signals, Ticker};
use cpt_runtime::ipc::{Domain, DomainKind};
use cpt_runtime::loopstats::Latency;
use serde::Serialize;

use hops::{hop_iceoryx2, hop_udp};
pub use hops::{peer, HOP};
use stack::{through_bytes, through_stack};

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
    /// Through the byte interface at real time: a sample's bytes out of
    /// the simulator to the `$BPRMB` written for it (cpt-frontseat's
    /// measure).
    pub byte_path: PathStats,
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
            ("byte_path", &self.byte_path),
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
    let hogs = load.then(crate::load::Hogs::per_core);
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
        eprintln!("  the byte path: sample bytes out to $BPRMB back, at real time ({seconds} s)");
        let byte_path = through_bytes(seconds, ipc_root, &signals)?;
        interrupted()?;
        eprintln!("  fixed-rate loop at {rate_hz} Hz");
        let fixed_rate_loop = fixed_rate_loop(rate_hz, count, &signals);
        interrupted()?;
        Ok::<_, String>((
            poll,
            event,
            udp,
            reaction,
            end_to_end,
            byte_path,
            fixed_rate_loop,
        ))
    })();
    drop(hogs);
    let (poll, event, udp, reaction, end_to_end, byte_path, fixed_rate_loop) = measured?;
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
        byte_path,
        fixed_rate_loop,
    })
}
