//! `cpt-sim`: the HIL stand-in for the vehicle. A fixed-rate physics loop
//! (absolute deadlines, the physics step divided by the time-warp factor)
//! steps the [`World`] under the newest `Command`, publishes each raw
//! instrument reading when it falls due, then the simulator clock and the
//! truth for the evaluator.
//!
//! Safety: a latched `Abort` wins over any command and triggers the safe
//! action (hold heading, `safety.safe_speed_mps`); with neither a command
//! nor a watchdog heartbeat within its budget the simulator takes the safe
//! action on its own.
//!
//! `--sync`: at each sample instant the simulator waits (bounded) for the
//! command computed from that sample before it steps on, which makes a run
//! through the four processes deterministic and identical to `cpt sim`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use cpt_protocol::sample::{RawFlow, RawFluorometer, RawHeading, RawNav};
use cpt_protocol::time::{liveness_budget, WATCHDOG_SILENCE};
use cpt_protocol::wire::{self, services, Process};
use cpt_protocol::{Command, Nanos};
use cpt_runtime::daemon::{self, DaemonArgs, Signals, Ticker};
use cpt_runtime::ipc::{self, Pub, Sub, Wake};
use cpt_runtime::loopstats::Heartbeat;

use cpt_simulator::{Scenario, World};

mod bytes;

#[derive(Parser, Debug)]
#[command(
    name = "cpt-sim",
    version,
    about = "cpt HIL vehicle simulator: world, vehicle and instruments over iceoryx2"
)]
pub struct Args {
    #[command(flatten)]
    pub common: DaemonArgs,
    /// Scenario file layered over the mission.
    #[arg(long, default_value = "config/scenarios/default.toml")]
    pub scenario: PathBuf,
    /// World seed (default: the scenario's, else 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Wait for each sample's command before stepping on (deterministic HIL).
    #[arg(long)]
    pub sync: bool,
    /// Byte-level HIL: emulate the front seat (Bluefin SPI on this TCP
    /// address) and the instruments (ECO lines on a pty linked at
    /// `--tty-link`, PD0 over UDP to `interface.flow.port`) instead of
    /// publishing raw readings over iceoryx2. Needs `[interface]`.
    #[arg(long, value_name = "ADDR")]
    pub frontseat_listen: Option<std::net::SocketAddr>,
    /// Where the fluorometer's pty is linked (the mission's
    /// `interface.fluorometer.port.path`).
    #[arg(long, value_name = "PATH")]
    pub tty_link: Option<PathBuf>,
    /// Byte-level HIL: inject a fault into the emulated bytes,
    /// `KIND@START_S[+DURATION_S]` in mission seconds; KIND is
    /// fluorometer-silent, fluorometer-garbage, flow-silent or
    /// frontseat-drop. Repeatable.
    #[arg(long, value_name = "FAULT", requires = "frontseat_listen")]
    pub byte_fault: Vec<cpt_protocol::interface::ByteFault>,
}

/// Wall time `--sync` waits for a sample's command before it steps on with
/// the last one (a miss is logged and counted).
const SYNC_WAIT: Duration = Duration::from_secs(2);

/// Example command lines of the manual page (`--man`).
const EXAMPLES: &[(&str, &str)] = &[(
    "cpt-sim --config config/mission.toml --scenario config/scenarios/default.toml --warp 30",
    "the simulated vehicle of a HIL bench at 30x (cpt run starts it so)",
)];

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
    let st = c.start()?;
    let (mission, signals, domain, cfg) = (st.mission, st.signals, st.domain, st.ipc);
    let scenario = Scenario::load_for(&args.scenario, &mission).map_err(|e| e.to_string())?;
    let seed = args.seed.or(scenario.seed).unwrap_or(1);
    let mut world = World::new(&mission, &scenario, seed).map_err(|e| e.to_string())?;
    let node = ipc::node(&cfg, Process::Sim).map_err(|e| e.to_string())?;
    let me = Process::Sim;
    let e = c.epoch;
    let err = |e: ipc::IpcError| e.to_string();
    let mut hil = match args.frontseat_listen {
        Some(addr) => {
            let iface = mission
                .interface
                .as_ref()
                .ok_or("--frontseat-listen needs an [interface] section in the mission file")?;
            let link = args
                .tty_link
                .as_deref()
                .ok_or("--frontseat-listen needs --tty-link")?;
            Some(bytes::ByteHil::new(
                iface,
                mission.frame(),
                addr,
                link,
                args.byte_fault.clone(),
            )?)
        }
        None => None,
    };
    // On the byte interface the raw streams are cpt-frontseat's and
    // cpt-sensors' to publish.
    let raw = hil.is_none();
    let mut nav: Option<Pub<wire::NavMsg>> = raw
        .then(|| Pub::new(&node, &services::NAV, me, e))
        .transpose()
        .map_err(err)?;
    let mut heading: Option<Pub<wire::HeadingMsg>> = raw
        .then(|| Pub::new(&node, &services::HEADING, me, e))
        .transpose()
        .map_err(err)?;
    let mut fluoro: Option<Pub<wire::FluorometerMsg>> = raw
        .then(|| Pub::new(&node, &services::FLUOROMETER, me, e))
        .transpose()
        .map_err(err)?;
    let mut flow: Option<Pub<wire::FlowMsg>> = raw
        .then(|| Pub::new(&node, &services::FLOW, me, e))
        .transpose()
        .map_err(err)?;
    let mut clock: Pub<wire::SimClock> =
        Pub::new(&node, &services::SIM_CLOCK, me, e).map_err(err)?;
    let mut truth: Pub<wire::Truth> = Pub::new(&node, &services::TRUTH, me, e).map_err(err)?;
    let clock_ev = Wake::notifier(&node, &services::SIM_CLOCK).map_err(err)?;
    let mut commands: Sub<wire::CommandMsg> =
        Sub::new(&node, &services::COMMAND, me, e).map_err(err)?;
    let command_ev = Wake::listener(&node, &services::COMMAND).map_err(err)?;
    let mut aborts: Sub<wire::AbortMsg> = Sub::new(&node, &services::ABORT, me, e).map_err(err)?;
    let mut stats: Pub<wire::LoopStatsMsg> =
        Pub::new(&node, &services::LOOPSTATS, me, e).map_err(err)?;

    let warp = c.warp();
    let rt = daemon::realtime(c.rt_priority);
    let period = Nanos((world.dt().0 as f64 / warp).max(1.0) as u64);
    // Safe action on its own when the executive's commands stop for this
    // long (wall), or the watchdog's heartbeat for WATCHDOG_SILENCE: the
    // vehicle never flies on unmonitored.
    let command_budget = liveness_budget(
        Nanos::from_secs_f64(mission.watchdog.command_timeout_periods / mission.rates.sample_hz),
        warp,
    );
    let grace = Nanos::from_secs_f64(mission.watchdog.startup_grace_s);
    let limit = Nanos::from_secs_f64(mission.mission.time_limit_s);
    let sample_period = Nanos::from_secs_f64(1.0 / mission.rates.sample_hz);
    let mut next_sample = sample_period;
    tracing::info!(
        domain = %domain.name, seed, warp, sync = args.sync, realtime = rt,
        period_us = period.0 / 1000, kernels = cpt_simulator::isa::Isa::detect().name(),
        "cpt-sim ready: spin-up {:.0} s done", world.spinup_s()
    );
    daemon::notify_ready();

    // Start barrier: the world does not move until the executive answers
    // (it then has its sample subscription, and cpt-sensors, whose sample
    // service it opened, has its clock subscription), so no sample of the
    // mission is lost to start-up order.
    let barrier_end = daemon::monotonic_ns() + ipc::OPEN_DEADLINE.as_nanos() as u64;
    // A synchronous byte-level run also waits for the executive, so the
    // mission starts with every daemon reading.
    let sync_bytes = args.sync && hil.is_some();
    let mut executive_up = false;
    // ... and not before the watchdog judges: its first verdict, not only
    // its process (a watchdog stuck at start-up must not let the mission
    // fly unmonitored).
    let mut watchdog_judging = false;
    // The newest verdict the barrier took: the first the mission obeys,
    // and a heartbeat (a watchdog that stops right after it is silent from
    // then, not only once the start-up grace has passed).
    let mut barrier_verdict = None;
    loop {
        while let Some(a) = aborts.take() {
            barrier_verdict = Some(a);
            watchdog_judging = true;
        }
        clock.send(
            tick(false, sync_bytes, hil.as_ref()),
            0,
            daemon::monotonic_ns(),
        );
        let _ = clock_ev.notify();
        executive_up |= commands.take().is_some();
        if let Some(h) = hil.as_mut() {
            h.service(Nanos::ZERO);
            if matches!(h.helm(), cpt_backseat::huxley::Helm::Payload { .. })
                && (executive_up || !sync_bytes)
                && watchdog_judging
            {
                break;
            }
        } else if executive_up && watchdog_judging {
            break;
        }
        if signals.stop_requested() {
            break;
        }
        if daemon::monotonic_ns() > barrier_end && !watchdog_judging {
            return Err(format!(
                "no verdict from cpt-watchdog within {:?}: the mission does not start without a judging watchdog",
                ipc::OPEN_DEADLINE
            ));
        }
        if daemon::monotonic_ns() > barrier_end {
            tracing::warn!(
                "no executive within {:?}: starting anyway",
                ipc::OPEN_DEADLINE
            );
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    tracing::info!("stack up: mission time starts");

    let start = daemon::monotonic_ns();
    let (mut last_cmd_wall, mut last_beat_wall) = (start, start);
    let (mut cmd_seen, mut beat_seen) = (false, false);
    let mut cmd = Command {
        heading_deg: world.vehicle().heading_deg,
        speed_mps: mission.safety.safe_speed_mps,
        altitude_m: None,
    };
    let mut abort_latched = false;
    let mut safe_action = false;
    let mut sync_misses = 0u64;
    let mut await_requests = true;
    let mut requests_seen = hil.as_ref().map_or(0, |h| h.emu.huxley.requests_taken);
    let mut ticker = Ticker::new(period);
    let mut heartbeat = Heartbeat::new(start);
    while !signals.stop_requested() {
        let now = if args.sync {
            daemon::monotonic_ns()
        } else {
            ticker.wait()
        };
        if let Some(h) = hil.as_mut() {
            // The vehicle obeys its front seat only; the front seat's own
            // rule (the payload's heartbeat) replaces the silence budgets.
            h.service(world.time());
            let s = h.steer(world.vehicle().heading_deg, mission.safety.safe_speed_mps);
            if s.aborted && !abort_latched {
                tracing::warn!("the payload aborted the mission ($BPABT): safe action");
            } else if s.front_seat_in_control != safe_action && !s.aborted {
                tracing::warn!(
                    front_seat_in_control = s.front_seat_in_control,
                    "helm changed hands"
                );
            }
            cmd = s.command;
            abort_latched = s.aborted;
            safe_action = s.front_seat_in_control || s.aborted;
            (last_cmd_wall, last_beat_wall) = (now, now);
            (cmd_seen, beat_seen) = (true, true);
        } else if let Some(m) = commands.latest() {
            cmd = m.command();
            last_cmd_wall = now;
            cmd_seen = true;
        }
        // On the byte interface the abort reaches the vehicle through its
        // front seat (cpt-frontseat's $BPABT), not from this queue.
        while let Some(a) = barrier_verdict
            .take()
            .or_else(|| aborts.take())
            .filter(|_| hil.is_none())
        {
            last_beat_wall = now;
            beat_seen = true;
            // The watchdog holds the latch; the vehicle follows it, so an
            // operator's reset there releases the vehicle here.
            if a.latched != abort_latched {
                abort_latched = a.latched;
                if a.latched {
                    tracing::warn!(
                        cause = a.cause,
                        outside_m = a.outside_m,
                        "abort from the watchdog: safe action"
                    );
                } else {
                    tracing::warn!("abort reset by the operator: commands obeyed again");
                }
            }
        }
        // The grace covers a stream only until it first arrives.
        let past_grace = now.saturating_sub(start) > grace.0;
        let watchdog_silent =
            (beat_seen || past_grace) && now.saturating_sub(last_beat_wall) > WATCHDOG_SILENCE.0;
        let executive_silent =
            (cmd_seen || past_grace) && now.saturating_sub(last_cmd_wall) > command_budget.0;
        if (watchdog_silent || executive_silent) && !safe_action && !abort_latched {
            tracing::warn!(
                watchdog_silent,
                executive_silent,
                "no watchdog heartbeat or no command within budget: safe action"
            );
        }
        safe_action =
            abort_latched || watchdog_silent || executive_silent || (hil.is_some() && safe_action);
        let applied = if safe_action && hil.is_none() {
            Command {
                heading_deg: world.vehicle().heading_deg,
                speed_mps: mission.safety.safe_speed_mps,
                altitude_m: None,
            }
        } else {
            cmd
        };

        let finished = world.time() >= limit;
        if !finished {
            let r = world.step(&applied);
            let stamp = daemon::monotonic_ns();
            if let Some(h) = hil.as_mut() {
                let v = world.vehicle();
                let (ge, gn) = (v.ground.east_mps, v.ground.north_mps);
                if let Some(x) = r.heading {
                    h.heading(&x);
                }
                if let Some(n) = r.nav {
                    h.nav(&n, ge, gn);
                }
                if let Some(f) = r.fluorometer {
                    h.fluorometer(&f);
                }
                if let Some(f) = r.flow {
                    h.flow(&f, ge, gn);
                }
            }
            if let (Some(n), Some(p)) = (r.nav, nav.as_mut()) {
                let reading = RawNav {
                    t_ns: n.t.0,
                    x_m: n.x_m,
                    y_m: n.y_m,
                    altitude_m: n.altitude_m,
                };
                p.send(
                    wire::NavMsg {
                        reading,
                        ..Default::default()
                    },
                    n.t.0,
                    stamp,
                );
            }
            if let (Some(h), Some(p)) = (r.heading, heading.as_mut()) {
                let reading = RawHeading {
                    t_ns: h.t.0,
                    heading_deg: h.heading_deg,
                };
                p.send(
                    wire::HeadingMsg {
                        reading,
                        ..Default::default()
                    },
                    h.t.0,
                    stamp,
                );
            }
            if let (Some(f), Some(p)) = (r.fluorometer, fluoro.as_mut()) {
                let reading = RawFluorometer {
                    t_ns: f.t.0,
                    concentration: f.concentration,
                };
                p.send(
                    wire::FluorometerMsg {
                        reading,
                        ..Default::default()
                    },
                    f.t.0,
                    stamp,
                );
            }
            if let (Some(f), Some(p)) = (r.flow, flow.as_mut()) {
                let reading = RawFlow {
                    t_ns: f.t.0,
                    east_mps: f.east_mps,
                    north_mps: f.north_mps,
                };
                p.send(
                    wire::FlowMsg {
                        reading,
                        ..Default::default()
                    },
                    f.t.0,
                    stamp,
                );
            }
            let v = world.vehicle();
            let src = world.source();
            let (fe, fn_) = world.mean_flow_unit();
            let t = world.time();
            let mut m = wire::Truth {
                x_m: v.x_m,
                y_m: v.y_m,
                heading_deg: v.heading_deg,
                speed_mps: v.speed_mps,
                source_x_m: src.x_m,
                source_y_m: src.y_m,
                flow_e: fe,
                flow_n: fn_,
                safe_action,
                ..Default::default()
            };
            // Every true source (the first is `world.source()`).
            m.set_sources(world.sources().iter().map(|s| [s.x_m, s.y_m]));
            truth.send(m, t.0, stamp);
        }
        let t = world.time();
        clock.send(
            tick(t >= limit, sync_bytes, hil.as_ref()),
            t.0,
            daemon::monotonic_ns(),
        );
        let _ = clock_ev.notify();

        if args.sync && !finished && t >= next_sample {
            next_sample = next_sample.saturating_add(sample_period);
            if !wait_for_command(&mut commands, &command_ev, t, &mut cmd, &signals) && !safe_action
            {
                sync_misses += 1;
                tracing::warn!(
                    t_s = t.as_secs_f64(),
                    sync_misses,
                    "no command for this sample within {SYNC_WAIT:?}"
                );
            } else if let Some(h) = hil.as_mut() {
                // The vehicle obeys its front seat: wait for the request
                // cpt-frontseat makes of that command (one `$BPRMB` per
                // command while the payload steers), so the next step
                // flies it, as the iceoryx2 path's does.
                if await_requests && !wait_for_request(h, requests_seen, t, &signals) {
                    sync_misses += 1;
                    await_requests = false;
                    tracing::warn!(
                        t_s = t.as_secs_f64(),
                        sync_misses,
                        "no front-seat request for this sample's command within {SYNC_WAIT:?}: \
                         not waiting for one until the next arrives"
                    );
                }
                await_requests |= h.emu.huxley.requests_taken > requests_seen;
                requests_seen = h.emu.huxley.requests_taken;
            }
            last_cmd_wall = daemon::monotonic_ns();
        }
        if finished && args.sync {
            std::thread::sleep(Duration::from_millis(20));
        }
        if !args.sync {
            ticker.finish();
        }
        let now = daemon::monotonic_ns();
        if heartbeat.due(now) {
            stats.send(
                {
                    let mut m = wire::LoopStatsMsg {
                        process: Process::Sim as u8,
                        period_ns: ticker.period().0,
                        foreign_epoch: commands.foreign_epoch + aborts.foreign_epoch,
                        seq_gaps: commands.seq_gaps + aborts.seq_gaps,
                        ..Default::default()
                    };
                    ticker.accounting.publish_into(&mut m);
                    m
                },
                t.0,
                now,
            );
            // systemd hears that the loop runs, whatever the vehicle does.
            daemon::notify_watchdog();
        }
    }
    daemon::notify_stopping();
    tracing::info!(
        t_s = world.time().as_secs_f64(),
        cycles = ticker.cycles,
        deadline_misses = ticker.deadline_misses,
        skipped = ticker.skipped_releases,
        sync_misses,
        "cpt-sim stopping"
    );
    Ok(())
}

/// The clock tick: with the byte streams' counts on the byte interface.
fn tick(finished: bool, sync_bytes: bool, hil: Option<&bytes::ByteHil>) -> wire::SimClock {
    wire::SimClock {
        finished,
        sync_bytes,
        bytes_written: hil.map_or([0; wire::SIM_STREAMS], |h| h.written),
        nav_sentences: hil.map_or(0, |h| h.nav_sentences),
        ..Default::default()
    }
}

/// Serve the front seat until it has taken a request after the
/// `seen`-th, the payload no longer steers, or [`SYNC_WAIT`] has passed
/// (false).
fn wait_for_request(h: &mut bytes::ByteHil, seen: u64, t: Nanos, signals: &Signals) -> bool {
    use cpt_backseat::huxley::Helm;
    let deadline = daemon::monotonic_ns() + SYNC_WAIT.as_nanos() as u64;
    loop {
        h.service(t);
        if h.emu.huxley.requests_taken > seen
            || !matches!(h.helm(), Helm::Payload { .. } | Helm::Stop)
        {
            return true;
        }
        let now = daemon::monotonic_ns();
        if now >= deadline || signals.stop_requested() {
            return false;
        }
        // Until the front seat's socket has bytes: at most 5 ms, so a
        // stop request is seen.
        h.wait_for_payload(((deadline - now) / 1_000_000).clamp(1, 5) as i32);
    }
}

/// Wait for the command whose sample time is `t`; true when it came.
fn wait_for_command(
    commands: &mut Sub<wire::CommandMsg>,
    ev: &ipc::EventListener,
    t: Nanos,
    cmd: &mut Command,
    signals: &Signals,
) -> bool {
    let deadline = daemon::monotonic_ns() + SYNC_WAIT.as_nanos() as u64;
    loop {
        while let Some(m) = commands.take() {
            *cmd = m.command();
            if m.header.t_ns >= t.0 {
                return true;
            }
        }
        let now = daemon::monotonic_ns();
        if now >= deadline || signals.stop_requested() {
            return false;
        }
        Wake::wait(
            ev,
            Duration::from_millis(5).min(Duration::from_nanos(deadline - now)),
        );
    }
}
