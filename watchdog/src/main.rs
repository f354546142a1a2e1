//! `cpt-watchdog`: the independent safety monitor. Its own subscription to
//! navigation and to the executive's commands, a fixed-rate loop on
//! absolute deadlines, the pure [`Watchdog`] core, and a latched `Abort`
//! published every cycle (its heartbeat) and immediately on the fix that
//! breaches the cage.
//!
//! * Dead peers: every [`PEER_SCAN`] the node list of the domain is read;
//!   a dead `cpt-sim`, `cpt-sensors`, `cpt-executive` or `cpt-frontseat`
//!   node is an abort,
//!   and its stale resources are removed.
//! * The latch is this daemon's state; its record (`--latch-file`) is
//!   written and synced when it latches and restored at start-up, so a
//!   restarted watchdog keeps the vehicle aborted. All latch I/O is the
//!   [`latch::Keeper`] thread's: nothing at the latch path can block the
//!   verdicts. A record that vanishes, changes or cannot be written is
//!   logged and published (`AbortMsg::latch_record`) and the abort stays
//!   latched. Only an operator clears it: `cpt abort --reset --reason`
//!   leaves a request the keeper hands over, for the cause latched.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use cpt_monitor::{AbortCause, Budgets, Peer, Verdict, Watchdog};
use cpt_protocol::codes::{LatchRecord, VerdictCode};
use cpt_protocol::wire::{self, services, Process};
use cpt_protocol::Nanos;
use cpt_runtime::daemon::{self, DaemonArgs, Ticker};
use cpt_runtime::ipc::{self, Pub, Sub};
use cpt_runtime::latch::{self, LatchState, Order, Report};
use cpt_runtime::loopstats::Heartbeat;
use cpt_runtime::onchange::ChangeLog;

#[derive(Parser, Debug)]
#[command(
    name = "cpt-watchdog",
    version,
    about = "cpt watchdog: cage abort, stale streams, dead peers; latched"
)]
pub struct Args {
    #[command(flatten)]
    pub common: DaemonArgs,
    /// Where the latched abort is persisted (default: beside the domain's
    /// iceoryx2 root, `<ipc-root>/<kind>_<domain>.abort`).
    #[arg(long)]
    pub latch_file: Option<PathBuf>,
    /// Loop rate, Hz (wall).
    #[arg(long, default_value_t = 50.0)]
    pub rate_hz: f64,
    /// Start the domain afresh: when no process of it is alive, give it a
    /// new salt (its names in /dev/shm) before anything opens it. For the
    /// unit that starts first (systemd's cpt-watchdog.service); a restart
    /// while the stack runs keeps the salt. `cpt run` renews it itself.
    #[arg(long)]
    pub renew_domain: bool,
}

/// Interval of the dead-peer scan, ns.
pub const PEER_SCAN: Nanos = Nanos::from_millis(100);

/// The shortest time between two journal lines of the verdict.
const VERDICT_LOG_INTERVAL: Nanos = Nanos::from_millis(1000);

/// How long start-up waits for the latch keeper's first read of the
/// record (a non-blocking open and at most 512 bytes): past it, the record
/// is taken as unreadable and the abort latched.
const LATCH_STARTUP_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// Example command lines of the manual page (`--man`).
const EXAMPLES: &[(&str, &str)] = &[
    (
        "cpt-watchdog --config /etc/cpt/mission.toml --domain cpt --vehicle --renew-domain",
        "the watchdog of a vehicle stack (the first daemon of the domain: it renews its salt)",
    ),
    (
        "cpt abort --domain cpt --vehicle",
        "show what it has latched",
    ),
];

fn main() -> ExitCode {
    let args = Args::parse();
    if args.common.man {
        return cpt_runtime::manual::print_daemon_page(
            &<Args as clap::CommandFactory>::command(),
            EXAMPLES,
        );
    }
    daemon::main_with(args.common.log_format, || run(&args))
}

fn run(args: &Args) -> Result<(), String> {
    let c = &args.common;
    if args.renew_domain {
        match c.domain().and_then(|d| d.renew_salt()) {
            Ok(()) => tracing::info!("the domain starts afresh: new salt"),
            Err(e) => tracing::warn!("{e}: the domain keeps its salt"),
        }
    }
    let st = c.start()?;
    let (mission, signals, domain, cfg) = (st.mission, st.signals, st.domain, st.ipc);
    let latch_file = args
        .latch_file
        .clone()
        .unwrap_or_else(|| latch::default_path(&domain));
    // Clean what dead processes of an earlier run left before opening.
    let cleaned = domain.clean_dead_nodes().map_err(|e| e.to_string())?;
    let node = ipc::node(&cfg, Process::Watchdog).map_err(|e| e.to_string())?;
    let (me, e) = (Process::Watchdog, c.epoch);
    let err = |e: ipc::IpcError| e.to_string();
    let mut abort: Pub<wire::AbortMsg> = Pub::new(&node, &services::ABORT, me, e).map_err(err)?;
    let mut samples: Sub<wire::SampleMsg> =
        Sub::creating(&node, &services::SAMPLE, e).map_err(err)?;
    let mut stats_pub: Pub<wire::LoopStatsMsg> =
        Pub::new(&node, &services::LOOPSTATS, me, e).map_err(err)?;
    let mut loopstats: Sub<wire::LoopStatsMsg> =
        Sub::new(&node, &services::LOOPSTATS, me, e).map_err(err)?;
    // The watchdog never waits for another process: it creates the
    // streams it judges if their owners are not up yet (same QoS table).
    let mut nav: Sub<wire::NavMsg> = Sub::creating(&node, &services::NAV, e).map_err(err)?;
    // cpt-frontseat's clock, when it relays the navigation (the byte-level
    // HIL): never on a vehicle, whose stream clock is the monotonic one.
    let mut relay_clock: Option<Sub<wire::RelayClock>> = if c.vehicle {
        None
    } else {
        Some(Sub::creating(&node, &services::RELAY_CLOCK, e).map_err(err)?)
    };
    let mut commands: Sub<wire::CommandMsg> =
        Sub::creating(&node, &services::COMMAND, e).map_err(err)?;
    // Navigation freshness is judged on the stream's own clock: the
    // simulator's in a simulated domain, the monotonic clock on a vehicle.
    let mut sim_clock: Option<Sub<wire::SimClock>> = if c.vehicle {
        None
    } else {
        Some(Sub::creating(&node, &services::SIM_CLOCK, e).map_err(err)?)
    };

    let mut wd = Watchdog::new(&mission, Budgets::from_mission(&mission, c.warp()));
    let keeper = latch::Keeper::start(latch_file.clone())
        .map_err(|e| format!("cannot start the latch keeper: {e}"))?;
    match keeper.report_within(LATCH_STARTUP_WAIT) {
        Some(Report::Startup(Ok(LatchState::Clear))) => {}
        Some(Report::Startup(Ok(LatchState::Latched(code)))) => {
            wd.restore(AbortCause::Restored(code));
            tracing::warn!(
                latch = %latch_file.display(),
                cause = code.name(),
                "restored a latched abort: cleared only by `cpt abort --reset`"
            );
        }
        Some(Report::Startup(Err(e))) => {
            // Fail closed: a latch that cannot be read is a latched abort.
            wd.restore(AbortCause::LatchUnreadable);
            tracing::error!("{e}: treated as a latched abort");
        }
        other => {
            wd.restore(AbortCause::LatchUnreadable);
            tracing::error!(
                latch = %latch_file.display(),
                "the latch record was not read within {LATCH_STARTUP_WAIT:?} ({other:?}): treated as a latched abort"
            );
        }
    }
    let rate = if args.rate_hz.is_finite() && args.rate_hz > 0.0 {
        args.rate_hz
    } else {
        50.0
    };
    let rt = daemon::realtime(c.rt_priority);
    let b = wd.budgets();
    tracing::info!(
        domain = %domain.name, realtime = rt, cleaned_dead_nodes = cleaned,
        nav_budget_ms = b.nav.0 / 1_000_000, command_budget_ms = b.commands.0 / 1_000_000,
        "cpt-watchdog ready"
    );
    daemon::notify_ready();

    let mut ticker = Ticker::new(Nanos::from_secs_f64(1.0 / rate));
    let mut next_scan = daemon::monotonic_ns();
    // The record is ordered for every latch, a restored one too (which
    // writes over an unreadable record what the latch now holds).
    let mut persisted = false;
    // What each AbortMsg carries besides the verdict.
    let mut extra = Extra {
        t_ns: 0,
        resets: 0,
        reset_reason: [0u8; wire::RESET_REASON_BYTES],
        latch_record: LatchRecord::Ok,
        latch_faults: 0,
    };
    // The journal gets a verdict change at most once a second (with the
    // number of flips it stands for): at the OpArea's edge the verdict
    // may flip every cycle.
    let mut verdict_log = ChangeLog::new(VERDICT_LOG_INTERVAL);
    let mut published_abort = false;
    let mut heartbeat = Heartbeat::new(daemon::monotonic_ns());
    while !signals.stop_requested() {
        let now = ticker.wait();
        // Drain everything queued before judging: what waited in a queue
        // arrived, however late this loop woke.
        match sim_clock.as_mut() {
            Some(clock) => {
                while let Some(m) = clock.take() {
                    wd.on_stream_clock(Nanos(m.header.t_ns));
                    if m.finished {
                        wd.on_stream_end();
                    }
                }
            }
            None => wd.on_stream_clock(Nanos(now)),
        }
        // The relay's clock before the fixes: every fix it read up to a
        // clock it published is already queued.
        if let Some(r) = relay_clock.as_mut() {
            while let Some(m) = r.take() {
                wd.on_relay_clock(Nanos(m.header.t_ns));
            }
        }
        while let Some(m) = nav.take() {
            extra.t_ns = m.header.t_ns;
            let arrived = daemon::monotonic_ns();
            // On a vehicle a fix is as fresh as its arrival.
            let t = if c.vehicle { arrived } else { m.header.t_ns };
            let v = wd.on_nav(Nanos(arrived), Nanos(t), m.reading.x_m, m.reading.y_m);
            if matches!(v, Verdict::Abort(_)) && !published_abort {
                // Publish on the fix that breached, not at the next cycle.
                publish(&mut abort, &wd, v, &extra);
                published_abort = true;
            }
        }
        while commands.take().is_some() {
            wd.on_command(Nanos(daemon::monotonic_ns()));
        }
        while let Some(m) = samples.take() {
            wd.on_sample(Nanos(daemon::monotonic_ns()));
            let s = &m.sample;
            // Valid and finite: a NaN concentration is no reading.
            let valid = [
                s.concentration.valid && s.concentration.value.is_finite(),
                s.flow_mps.valid && s.flow_mps.x.is_finite() && s.flow_mps.y.is_finite(),
            ];
            wd.on_sample_fields(s.t(), valid);
        }
        while let Some(m) = loopstats.take() {
            let peer = match Process::try_from(m.process) {
                Ok(Process::Sim) => Some(Peer::Sim),
                Ok(Process::Sensors) => Some(Peer::Sensors),
                Ok(Process::Executive) => Some(Peer::Executive),
                Ok(Process::Frontseat) => Some(Peer::Frontseat),
                Ok(Process::Watchdog) => None,
                Err(e) => {
                    tracing::warn!("loop statistics: {e}");
                    None
                }
            };
            if let Some(peer) = peer {
                if m.window.misses > 0 {
                    tracing::warn!(
                        peer = peer.name(),
                        misses = m.window.misses,
                        "deadline misses reported"
                    );
                }
                wd.on_loop_stats(peer, m.window.misses);
            }
        }
        let mut dead_found = false;
        if now >= next_scan {
            next_scan = now + PEER_SCAN.0;
            let peers = Peer::ALL;
            let dead = ipc::dead_nodes(&cfg, &peers.map(Peer::name));
            for (peer, is_dead) in peers.into_iter().zip(dead) {
                if is_dead {
                    tracing::error!(peer = peer.name(), "peer process dead");
                    wd.on_peer_dead(peer);
                    dead_found = true;
                }
            }
        }
        // What the latch keeper found since the last cycle (never blocks).
        while let Some(r) = keeper.report() {
            match r {
                Report::Startup(_) => {}
                Report::Record { record, detail } => {
                    if record == LatchRecord::Ok {
                        tracing::info!(record = record.name(), "{detail}");
                    } else {
                        extra.latch_faults += 1;
                        tracing::error!(
                            record = record.name(),
                            latched = wd.latched().map(|c| c.name()),
                            "{detail}: the abort stays as it is until an operator's reset"
                        );
                    }
                    extra.latch_record = record;
                }
                Report::Appeared(found) if wd.latched().is_none() => {
                    extra.latch_faults += 1;
                    let cause = match found {
                        Ok(code) => {
                            tracing::error!(cause = code.name(), "a latch record appeared: latched");
                            AbortCause::Restored(code)
                        }
                        Err(e) => {
                            tracing::error!("{e}: appeared while nothing was latched: latched");
                            AbortCause::LatchUnreadable
                        }
                    };
                    wd.restore(cause);
                }
                Report::Appeared(_) => {}
                Report::Reset(req) => match wd.latched() {
                    Some(cause) if cause.code() == req.cause => {
                        tracing::warn!(reason = %req.reason, cause = cause.name(), "abort reset by the operator");
                        extra.resets += 1;
                        extra.reset_reason = wire::AbortMsg::reason_bytes(&req.reason);
                        wd.reset(Nanos(now));
                        if !keeper.order(Order::Cleared) {
                            tracing::error!("the latch keeper takes no orders: the latch file stays");
                        }
                        persisted = false;
                        published_abort = false;
                    }
                    Some(cause) => tracing::error!(
                        requested = req.cause.name(),
                        latched = cause.name(),
                        "a reset request for another cause than the one latched: refused, the abort stays latched"
                    ),
                    None => tracing::warn!("a reset request while nothing is latched: discarded"),
                },
                Report::ResetRefused(why) => {
                    tracing::error!("reset request refused: {why}");
                }
            }
        }
        let mut verdict = wd.check(Nanos(daemon::monotonic_ns()));
        if let Some(cause) = wd.latched() {
            verdict = Verdict::Abort(cause);
            if !published_abort {
                // The abort goes out first; the slow housekeeping (fsync of
                // the latch, stale-node cleanup) comes after it.
                publish(&mut abort, &wd, verdict, &extra);
                published_abort = true;
            }
            if !persisted {
                // The cause whole (which instrument, which peer): the
                // verdict line that also names it is rate-limited, and a
                // stack stopped within its window never writes it.
                tracing::error!(
                    cause = cause.name(),
                    detail = ?cause,
                    outside_m = wd.outside_m(),
                    "ABORT latched"
                );
                // Retried every cycle while the keeper's queue is full.
                persisted = keeper.order(Order::Latched(cause.code()));
                if !persisted && extra.latch_record != LatchRecord::Pending {
                    extra.latch_record = LatchRecord::Pending;
                    extra.latch_faults += 1;
                    tracing::error!(
                        "the latch keeper takes no orders: the abort is not recorded yet"
                    );
                }
            }
        }
        if dead_found {
            let _ = domain.clean_dead_nodes();
        }
        if let Some(line) = verdict_log.observe(Nanos(now), std::mem::discriminant(&verdict)) {
            tracing::info!(?verdict, changes = line.changes, "verdict");
        }
        publish(&mut abort, &wd, verdict, &extra);
        ticker.finish();
        if heartbeat.due(now) {
            let mut m = wire::LoopStatsMsg {
                process: Process::Watchdog as u8,
                period_ns: ticker.period().0,
                foreign_epoch: nav.foreign_epoch + commands.foreign_epoch,
                seq_gaps: nav.seq_gaps,
                ..Default::default()
            };
            ticker.accounting.publish_into(&mut m);
            stats_pub.send(m, extra.t_ns, daemon::monotonic_ns());
        }
        // systemd's watchdog hears that this loop runs, whatever its
        // verdict: an aborted mission is not a hung process.
        daemon::notify_watchdog();
    }
    daemon::notify_stopping();
    tracing::info!(
        cycles = ticker.cycles,
        deadline_misses = ticker.deadline_misses,
        latched = wd.latched().map(|c| c.name()),
        "cpt-watchdog stopping"
    );
    Ok(())
}

/// What an `AbortMsg` carries besides the verdict.
struct Extra {
    t_ns: u64,
    resets: u32,
    reset_reason: [u8; wire::RESET_REASON_BYTES],
    latch_record: LatchRecord,
    latch_faults: u32,
}

fn publish(abort: &mut Pub<wire::AbortMsg>, wd: &Watchdog, v: Verdict, x: &Extra) {
    let latched = wd.latched();
    abort.send(
        wire::AbortMsg {
            latched: latched.is_some(),
            cause: latched.map_or(0, |c| c.code() as u8),
            verdict: match v {
                Verdict::Healthy => VerdictCode::Healthy,
                Verdict::Degraded(_) => VerdictCode::Degraded,
                Verdict::Abort(_) => VerdictCode::Abort,
            } as u8,
            latch_record: x.latch_record as u8,
            outside_m: wd.outside_m(),
            resets: x.resets,
            latch_faults: x.latch_faults,
            reset_reason: x.reset_reason,
            ..Default::default()
        },
        x.t_ns,
        daemon::monotonic_ns(),
    );
}
