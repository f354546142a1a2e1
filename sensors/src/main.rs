//! `cpt-sensors`: the ingestion daemon. Subscribes to the raw instrument
//! streams, validates every reading ([`Ingestor`]) and publishes one
//! `SensorSample` per `rates.sample_hz` period, then notifies the executive.
//!
//! Time base: in a simulated domain the samples follow the simulator's
//! clock (`cpt/sim/clock`): a sample at sample time t holds exactly the
//! readings stamped up to t, whatever the scheduling, so a HIL run is
//! reproducible. On a vehicle (`--vehicle`) the loop runs on absolute wall
//! deadlines and sample time is the monotonic clock.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use cpt_protocol::wire::{self, services, Process};
use cpt_protocol::Nanos;
use cpt_runtime::daemon::{self, DaemonArgs, Ticker};
use cpt_runtime::ipc::{self, Message, Pub, Sub, Wake};
use cpt_runtime::loopstats::Heartbeat;

use cpt_ingest::Ingestor;

#[derive(Parser, Debug)]
#[command(
    name = "cpt-sensors",
    version,
    about = "cpt sensor ingestion: raw readings in, fixed-rate SensorSample out"
)]
pub struct Args {
    #[command(flatten)]
    pub common: DaemonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    daemon::main_with(args.common.log_format, || run(&args))
}

/// A raw stream with one message held back: the first one stamped after
/// the sample being built.
struct Stream<T: Message> {
    sub: Sub<T>,
    held: Option<T>,
}

impl<T: Message> Stream<T> {
    /// Hand every reading stamped at or before `t` to `offer`.
    fn feed(&mut self, t: u64, mut offer: impl FnMut(&T)) {
        loop {
            let Some(m) = self.held.take().or_else(|| self.sub.take()) else {
                return;
            };
            if m.header().t_ns > t {
                self.held = Some(m);
                return;
            }
            offer(&m);
        }
    }
}

fn run(args: &Args) -> Result<(), String> {
    let c = &args.common;
    let st = c.start()?;
    let (mission, signals, domain, cfg) = (st.mission, st.signals, st.domain, st.ipc);
    let node = ipc::node(&cfg, Process::Sensors).map_err(|e| e.to_string())?;
    let (me, e) = (Process::Sensors, c.epoch);
    let err = |e: ipc::IpcError| e.to_string();
    // The clock subscription comes first: the executive opens the sample
    // service only once it exists, and cpt-sim starts the mission only once
    // the executive answers, so no clock tick is missed.
    let sim_clock = if c.vehicle {
        None
    } else {
        Some((
            Sub::<wire::SimClock>::new(&node, &services::SIM_CLOCK, me, e).map_err(err)?,
            Wake::listener(&node, &services::SIM_CLOCK).map_err(err)?,
        ))
    };
    let mut samples: Pub<wire::SampleMsg> =
        Pub::new(&node, &services::SAMPLE, me, e).map_err(err)?;
    let sample_ev = Wake::notifier(&node, &services::SAMPLE).map_err(err)?;
    let mut nav = Stream::<wire::NavMsg> {
        sub: Sub::new(&node, &services::NAV, me, e).map_err(err)?,
        held: None,
    };
    let mut heading = Stream::<wire::HeadingMsg> {
        sub: Sub::new(&node, &services::HEADING, me, e).map_err(err)?,
        held: None,
    };
    let mut fluoro = Stream::<wire::FluorometerMsg> {
        sub: Sub::new(&node, &services::FLUOROMETER, me, e).map_err(err)?,
        held: None,
    };
    let mut flow = Stream::<wire::FlowMsg> {
        sub: Sub::new(&node, &services::FLOW, me, e).map_err(err)?,
        held: None,
    };
    let mut stats: Pub<wire::LoopStatsMsg> =
        Pub::new(&node, &services::LOOPSTATS, me, e).map_err(err)?;
    // Event-driven on the sim clock: lateness is wake-up minus the tick's
    // publication, compute the time to build and publish the samples.
    let mut clock_accounting = cpt_runtime::loopstats::LoopAccounting::new();

    let mut ingest = Ingestor::new(&mission);
    let period = Nanos::from_secs_f64(1.0 / mission.rates.sample_hz);
    let rt = daemon::realtime(c.rt_priority);
    tracing::info!(domain = %domain.name, realtime = rt, sim_clock = sim_clock.is_some(), "cpt-sensors ready");
    daemon::notify_ready();

    let mut next_sample = period;
    let mut ticker = Ticker::new(Nanos((period.0 as f64 / c.warp()) as u64));
    let mut heartbeat = Heartbeat::new(daemon::monotonic_ns());
    let mut published = 0u64;
    let mut clock_sub = sim_clock;
    let mut last_tick_stamp = 0u64;
    let mut woke_at = 0u64;
    while !signals.stop_requested() {
        // The instants at which a sample falls due in this wake-up.
        let mut due: [u64; 8] = [0; 8];
        let mut n_due = 0;
        match clock_sub.as_mut() {
            Some((clock, ev)) => {
                Wake::wait(ev, Duration::from_millis(20));
                woke_at = daemon::monotonic_ns();
                while let Some(tick) = clock.take() {
                    last_tick_stamp = tick.header.stamp_ns;
                    let t = Nanos(tick.header.t_ns);
                    if t >= next_sample && n_due < due.len() {
                        due[n_due] = t.0;
                        n_due += 1;
                        next_sample = next_sample.saturating_add(period);
                    }
                }
            }
            None => {
                let now = ticker.wait();
                due[0] = now;
                n_due = 1;
            }
        }
        for &t in &due[..n_due] {
            ingest.set_now(Nanos(t));
            nav.feed(t, |m| {
                let _ = ingest.offer_nav(&m.reading);
            });
            heading.feed(t, |m| {
                let _ = ingest.offer_heading(&m.reading);
            });
            fluoro.feed(t, |m| {
                let _ = ingest.offer_fluorometer(&m.reading);
            });
            flow.feed(t, |m| {
                let _ = ingest.offer_flow(&m.reading);
            });
            let sample = ingest.sample(Nanos(t));
            samples.send(
                wire::SampleMsg {
                    sample,
                    ..Default::default()
                },
                t,
                daemon::monotonic_ns(),
            );
            let _ = sample_ev.notify();
            published += 1;
        }
        if clock_sub.is_none() {
            ticker.finish();
        } else if n_due > 0 {
            let now = daemon::monotonic_ns();
            clock_accounting.record(
                woke_at.saturating_sub(last_tick_stamp),
                now.saturating_sub(woke_at),
                false,
                0,
            );
        }
        let now = daemon::monotonic_ns();
        if heartbeat.due(now) {
            let k = ingest.counters();
            stats.send(
                {
                    let mut m = wire::LoopStatsMsg {
                        process: Process::Sensors as u8,
                        period_ns: if clock_sub.is_some() {
                            0
                        } else {
                            ticker.period().0
                        },
                        foreign_epoch: nav.sub.foreign_epoch + fluoro.sub.foreign_epoch,
                        seq_gaps: nav.sub.seq_gaps
                            + fluoro.sub.seq_gaps
                            + heading.sub.seq_gaps
                            + flow.sub.seq_gaps,
                        ..Default::default()
                    };
                    if clock_sub.is_some() {
                        clock_accounting.publish_into(&mut m);
                    } else {
                        ticker.accounting.publish_into(&mut m);
                    }
                    m
                },
                0,
                now,
            );
            if k.total_rejected() > 0 {
                tracing::debug!(rejected = k.total_rejected(), "readings rejected so far");
            }
            daemon::notify_watchdog();
        }
    }
    daemon::notify_stopping();
    let k = ingest.counters();
    tracing::info!(published, accepted = ?k.accepted, rejected = k.total_rejected(), "cpt-sensors stopping");
    Ok(())
}
