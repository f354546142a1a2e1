//! The watchdog's decisions, independent of the planner's code and state.
//!
//! Contract:
//! * Pure: the daemon passes wall-clock monotonic time (`now`) and what it
//!   received; no clock, no I/O, no allocation.
//! * It checks navigation against the OpArea on every fix: more than
//!   `cage.abort_outside_m` outside (once the vehicle has been inside, as
//!   the planner's Cage) is an abort *on that fix*.
//! * Navigation has two budgets. Freshness is judged on the stream's own
//!   clock ([`Watchdog::on_stream_clock`]: the simulator's clock in a
//!   simulated domain, the monotonic clock on a vehicle), so an operating
//!   system stall that delays the simulator delays its clock too and is
//!   never taken for stale navigation. Liveness is judged on the wall clock
//!   with [`cpt_protocol::time::liveness_budget`]: a producer silent that
//!   long is dead or hung, however fast the world runs.
//! * Navigation relayed by another process (cpt-frontseat, on the
//!   byte-level HIL) is judged on the relay's clock
//!   ([`Watchdog::on_relay_clock`]: the newest simulator tick the relay has
//!   read), not the simulator's: a relay that falls behind the warped
//!   world (at 30x, 33 ms of wall is a second of navigation) is not stale
//!   navigation. How far the relay is behind is judged apart, as its
//!   liveness: more than the navigation's wall budget behind is an abort
//!   (`nav_stale`). A front seat that stops writing while the relay runs
//!   is stale on the relay's clock, one budget after its last fix.
//! * The executive's commands and cpt-sensors' samples are liveness
//!   streams: wall budgets with the same floor. A stream late by more than
//!   half its budget is `Degraded` first. Budgets start counting after a
//!   start-up grace.
//! * An abort is latched: the first cause is kept, later ones are ignored,
//!   and only [`Watchdog::reset`] (an explicit operator action) clears it.
//!   The daemon persists the latch and restores it with
//!   [`Watchdog::restore`] after a restart.

use cpt_protocol::codes::AbortCode;
use cpt_protocol::config::{MissionConfig, OpArea};
use cpt_protocol::time::liveness_budget;
use cpt_protocol::Nanos;

/// Why the mission was aborted. Closed set; the order is the precedence
/// when two are found in the same check (cage first).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AbortCause {
    /// Navigation put the vehicle this far outside the OpArea.
    Cage { outside_m: f64 },
    /// No navigation fix within its budget.
    NavStale,
    /// No command from the executive within its budget.
    ExecutiveSilent,
    /// A peer process's node is dead.
    PeerDead(Peer),
    /// No sample from cpt-sensors within its budget (policy "abort").
    SamplesStale,
    /// A daemon missed `abort_misses_per_window` deadlines in one window.
    DeadlineMisses(Peer),
    /// An instrument's field of the samples invalid (no reading, or one
    /// too old) for `instrument_timeout_s` of sample time (policy "abort").
    InstrumentStale(Instrument),
    /// Restored from the persisted latch after a watchdog restart; the
    /// original cause is kept.
    Restored(AbortCode),
    /// The persisted latch exists but cannot be read or parsed: fail
    /// closed, as latched (reported as the unreadable latch's own code).
    LatchUnreadable,
}

impl AbortCause {
    /// Stable code for the wire and the latch file.
    pub fn code(self) -> AbortCode {
        match self {
            AbortCause::Cage { .. } => AbortCode::Cage,
            AbortCause::NavStale => AbortCode::NavStale,
            AbortCause::ExecutiveSilent => AbortCode::ExecutiveSilent,
            AbortCause::PeerDead(_) => AbortCode::PeerDead,
            AbortCause::SamplesStale => AbortCode::SamplesStale,
            AbortCause::DeadlineMisses(_) => AbortCode::DeadlineMisses,
            AbortCause::InstrumentStale(_) => AbortCode::InstrumentStale,
            AbortCause::Restored(c) => c,
            AbortCause::LatchUnreadable => AbortCode::LatchUnreadable,
        }
    }

    pub fn name(self) -> &'static str {
        self.code().name()
    }
}

cpt_protocol::closed_enum! {
    /// The payload instruments whose fields of the samples the watchdog
    /// watches.
    pub enum Instrument: "instrument" {
        Fluorometer = 0 => "fluorometer",
        Flow = 1 => "flow",
    }
}

cpt_protocol::closed_enum! {
    /// The processes the watchdog watches.
    pub enum Peer: "peer" {
        Sim = 0 => "cpt-sim",
        Sensors = 1 => "cpt-sensors",
        Executive = 2 => "cpt-executive",
        /// The front-seat interface (byte-level HIL and the vehicle).
        Frontseat = 3 => "cpt-frontseat",
    }
}

/// Something not yet an abort.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Navigation late by more than half its budget.
    NavLate,
    /// Commands late by more than half their budget.
    CommandsLate,
    /// Outside the OpArea but within the abort distance (the planner's
    /// Cage should be bringing the vehicle back).
    OutsideOpArea,
    /// Samples stale under the "degrade" policy.
    SamplesStale,
    /// A daemon missed more deadlines in its last window than the budget.
    DeadlineMisses(Peer),
    /// An instrument stale under the "degrade" policy.
    InstrumentStale(Instrument),
}

/// The watchdog's verdict after a check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    Healthy,
    Degraded(Fault),
    Abort(AbortCause),
}

/// Budgets: `nav` on the stream clock, the others on the wall clock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budgets {
    /// Navigation older than this on the stream clock is stale.
    pub nav: Nanos,
    /// No fix at all for this long (wall): the navigation source is dead.
    pub nav_wall: Nanos,
    /// A relay of the navigation this far behind the simulator's clock
    /// (stream time: `nav_wall` at the time warp) is dead or hung.
    pub relay_behind: Nanos,
    /// No command for this long (wall): the executive is silent.
    pub commands: Nanos,
    /// No sample for this long (wall): cpt-sensors is silent.
    pub samples: Nanos,
    pub startup_grace: Nanos,
    pub stale_samples_abort: bool,
    /// An instrument's field invalid this long in sample time is stale.
    pub instrument: Nanos,
    pub stale_instrument_abort: bool,
    pub miss_budget: u64,
    pub abort_misses: Option<u64>,
}

impl Budgets {
    /// From the mission: `watchdog.*_periods` of each stream's period; the
    /// wall budgets are [`liveness_budget`]s at the time-warp factor.
    pub fn from_mission(cfg: &MissionConfig, warp: f64) -> Budgets {
        let wd = &cfg.watchdog;
        let nav = Nanos::from_secs_f64(wd.nav_timeout_periods / cfg.rates.nav_hz);
        let commands = Nanos::from_secs_f64(wd.command_timeout_periods / cfg.rates.sample_hz);
        let samples = Nanos::from_secs_f64(wd.sample_timeout_periods / cfg.rates.sample_hz);
        let nav_wall = liveness_budget(nav, warp);
        let w = if warp.is_finite() && warp > 1.0 {
            warp
        } else {
            1.0
        };
        Budgets {
            nav,
            nav_wall,
            relay_behind: Nanos::from_secs_f64(nav_wall.as_secs_f64() * w),
            commands: liveness_budget(commands, warp),
            samples: liveness_budget(samples, warp),
            startup_grace: Nanos::from_secs_f64(wd.startup_grace_s),
            stale_samples_abort: wd.on_stale_samples == cpt_protocol::config::StalePolicy::Abort,
            instrument: Nanos::from_secs_f64(wd.instrument_timeout_s),
            stale_instrument_abort: wd.on_stale_instrument
                == cpt_protocol::config::StalePolicy::Abort,
            miss_budget: wd.miss_budget_per_window,
            // Under time warp a loop's deadline is the warped period: a
            // miss there is the simulated world running slower than asked,
            // not a control loop late in real time. Misses then degrade
            // (and are logged) but never abort.
            abort_misses: wd
                .abort_misses_per_window
                .filter(|_| !(warp.is_finite() && warp > 1.0)),
        }
    }
}

#[derive(Clone, Debug)]
pub struct Watchdog {
    area: OpArea,
    abort_outside_m: f64,
    budgets: Budgets,
    started: Option<Nanos>,
    last_nav: Option<Nanos>,
    /// The stream clock: the newest time it has shown, and its first.
    stream_now: Option<Nanos>,
    stream_start: Option<Nanos>,
    /// Stream time of the newest usable fix.
    last_nav_t: Option<Nanos>,
    last_command: Option<Nanos>,
    last_sample: Option<Nanos>,
    /// Sample time: the first sample's, the newest's, and per instrument
    /// the newest sample in which its field was valid.
    first_sample_t: Option<Nanos>,
    sample_t: Nanos,
    instrument_valid_t: [Option<Nanos>; Instrument::ALL.len()],
    window_misses: [u64; Peer::ALL.len()],
    armed: bool,
    outside_m: f64,
    latched: Option<AbortCause>,
    /// The simulated world has ended (its clock says so): its streams
    /// stop by design.
    stream_ended: bool,
    /// Relayed navigation: the relay's clock (the newest tick it has read).
    relay_now: Option<Nanos>,
}

impl Watchdog {
    pub fn new(cfg: &MissionConfig, budgets: Budgets) -> Watchdog {
        Watchdog {
            area: cfg.oparea,
            abort_outside_m: cfg.cage.abort_outside_m,
            budgets,
            started: None,
            last_nav: None,
            stream_now: None,
            stream_start: None,
            last_nav_t: None,
            last_command: None,
            last_sample: None,
            first_sample_t: None,
            sample_t: Nanos::ZERO,
            instrument_valid_t: [None; Instrument::ALL.len()],
            window_misses: [0; Peer::ALL.len()],
            armed: false,
            outside_m: 0.0,
            latched: None,
            stream_ended: false,
            relay_now: None,
        }
    }

    pub fn budgets(&self) -> Budgets {
        self.budgets
    }

    /// The latched abort, if any.
    pub fn latched(&self) -> Option<AbortCause> {
        self.latched
    }

    /// Distance outside the OpArea at the last fix.
    pub fn outside_m(&self) -> f64 {
        self.outside_m
    }

    fn latch(&mut self, cause: AbortCause) -> AbortCause {
        *self.latched.get_or_insert(cause)
    }

    /// Restore a persisted latch (after a restart).
    pub fn restore(&mut self, cause: AbortCause) {
        self.latched.get_or_insert(cause);
    }

    /// Operator reset: clears the latch and restarts every budget from now.
    pub fn reset(&mut self, now: Nanos) {
        self.latched = None;
        self.started = Some(now);
        self.last_nav = None;
        self.stream_start = self.stream_now;
        self.last_nav_t = None;
        self.last_command = None;
        self.last_sample = None;
        self.first_sample_t = None;
        self.instrument_valid_t = [None; Instrument::ALL.len()];
        self.window_misses = [0; Peer::ALL.len()];
    }

    /// The stream clock shows `t` (the simulator's clock message, or on a
    /// vehicle the monotonic clock, once per cycle). It never goes back.
    pub fn on_stream_clock(&mut self, t: Nanos) {
        self.stream_start.get_or_insert(t);
        self.stream_now = Some(self.stream_now.map_or(t, |s| s.max(t)));
    }

    /// The relay of the navigation (cpt-frontseat) has read the
    /// simulator's ticks up to `t`, and every fix it read up to then has
    /// been published (its `RelayClock`). From the first one on,
    /// navigation's age is taken on this clock.
    pub fn on_relay_clock(&mut self, t: Nanos) {
        self.relay_now = Some(self.relay_now.map_or(t, |r| r.max(t)));
    }

    /// The simulated world has ended (the simulator's clock message says
    /// its time limit is reached): navigation, samples and the payload
    /// instruments stop now by design, until the launcher stops the stack,
    /// and their silence is no longer a fault. Everything else is still
    /// judged (a silent executive, a dead peer, a latched abort). Never on
    /// a vehicle: its streams have no end.
    pub fn on_stream_end(&mut self) {
        self.stream_ended = true;
    }

    /// A navigation fix of stream time `t` arrived at wall time `now`.
    /// Returns the cage verdict for this fix (an abort, or whether it lies
    /// outside the OpArea); staleness is judged by [`Watchdog::check`] once
    /// every queued fix is in, never here (the first of a queue of fixes is
    /// old by design).
    pub fn on_nav(&mut self, now: Nanos, t: Nanos, x_m: f64, y_m: f64) -> Verdict {
        self.started.get_or_insert(now);
        self.on_stream_clock(t);
        if let Some(c) = self.latched {
            return Verdict::Abort(c);
        }
        if !(x_m.is_finite() && y_m.is_finite()) {
            // A fix the watchdog cannot use does not refresh the stream.
            return Verdict::Healthy;
        }
        self.last_nav = Some(now);
        self.last_nav_t = Some(self.last_nav_t.map_or(t, |l| l.max(t)));
        self.outside_m = self.area.distance_outside_m(x_m, y_m);
        self.armed |= self.outside_m == 0.0;
        if self.armed && self.outside_m > self.abort_outside_m {
            let outside_m = self.outside_m;
            return Verdict::Abort(self.latch(AbortCause::Cage { outside_m }));
        }
        if self.outside_m > 0.0 {
            Verdict::Degraded(Fault::OutsideOpArea)
        } else {
            Verdict::Healthy
        }
    }

    /// A command from the executive arrived at `now`.
    pub fn on_command(&mut self, now: Nanos) {
        self.started.get_or_insert(now);
        self.last_command = Some(now);
    }

    /// A sample from cpt-sensors arrived at `now`.
    pub fn on_sample(&mut self, now: Nanos) {
        self.started.get_or_insert(now);
        self.last_sample = Some(now);
    }

    /// What a sample of sample time `t` says of the instruments: whether
    /// each one's field is valid (`valid[Instrument as usize]`). Judged on
    /// sample time by [`Watchdog::check`], so a stalled simulator never
    /// makes an instrument stale.
    pub fn on_sample_fields(&mut self, t: Nanos, valid: [bool; Instrument::ALL.len()]) {
        self.first_sample_t.get_or_insert(t);
        self.sample_t = self.sample_t.max(t);
        for (slot, ok) in self.instrument_valid_t.iter_mut().zip(valid) {
            if ok {
                *slot = Some(slot.map_or(t, |s| s.max(t)));
            }
        }
    }

    /// The instrument stale longest beyond its budget, if any.
    fn stale_instrument(&self) -> Option<Instrument> {
        let first = self.first_sample_t?;
        Instrument::ALL.into_iter().find(|&i| {
            let since = self.instrument_valid_t[i as usize].unwrap_or(first);
            self.sample_t.saturating_sub(since) > self.budgets.instrument
        })
    }

    /// A peer's loop statistics: deadline misses in its last window.
    pub fn on_loop_stats(&mut self, peer: Peer, window_misses: u64) -> Verdict {
        self.window_misses[peer as usize] = window_misses;
        if self
            .budgets
            .abort_misses
            .is_some_and(|a| window_misses >= a)
        {
            return Verdict::Abort(self.latch(AbortCause::DeadlineMisses(peer)));
        }
        Verdict::Healthy
    }

    /// A peer's node was found dead.
    pub fn on_peer_dead(&mut self, peer: Peer) -> Verdict {
        Verdict::Abort(self.latch(AbortCause::PeerDead(peer)))
    }

    /// Periodic check of the stream budgets.
    pub fn check(&mut self, now: Nanos) -> Verdict {
        let started = *self.started.get_or_insert(now);
        if let Some(c) = self.latched {
            return Verdict::Abort(c);
        }
        // The start-up grace covers a stream only until it first arrives:
        // once the stack is up, its streams are judged at once (a fault in
        // the first seconds of a mission is a fault).
        let in_grace = now.saturating_sub(started) < self.budgets.startup_grace;
        let judged = |seen: bool| seen || !in_grace;
        // Silence is measured from the last arrival, or from the start:
        // navigation's age on the stream clock, every producer's silence
        // on the wall clock.
        // Relayed navigation: its age on the relay's clock, and the relay's
        // distance behind the world as its liveness (stream time the wall
        // budget is worth at this warp).
        let (nav_now, relay_behind) = match (self.stream_now, self.relay_now) {
            (Some(s), Some(r)) => (Some(s.min(r)), s.saturating_sub(r)),
            (s, _) => (s, Nanos::ZERO),
        };
        let nav_age = match (nav_now, self.last_nav_t.or(self.stream_start)) {
            (Some(now_t), Some(last_t)) => now_t.saturating_sub(last_t),
            _ => Nanos::ZERO,
        };
        let nav_wall = now.saturating_sub(self.last_nav.unwrap_or(started));
        let cmd = now.saturating_sub(self.last_command.unwrap_or(started));
        let samples = now.saturating_sub(self.last_sample.unwrap_or(started));
        let streams = !self.stream_ended;
        let (nav_judged, cmd_judged, samples_judged) = (
            streams && judged(self.last_nav.is_some()),
            judged(self.last_command.is_some()),
            streams && judged(self.last_sample.is_some()),
        );
        if nav_judged
            && (nav_age > self.budgets.nav
                || nav_wall > self.budgets.nav_wall
                || relay_behind > self.budgets.relay_behind)
        {
            return Verdict::Abort(self.latch(AbortCause::NavStale));
        }
        if samples_judged && samples > self.budgets.samples {
            if self.budgets.stale_samples_abort {
                return Verdict::Abort(self.latch(AbortCause::SamplesStale));
            }
            return Verdict::Degraded(Fault::SamplesStale);
        }
        if cmd_judged && cmd > self.budgets.commands {
            return Verdict::Abort(self.latch(AbortCause::ExecutiveSilent));
        }
        if let Some(i) = self.stale_instrument().filter(|_| streams) {
            if self.budgets.stale_instrument_abort {
                return Verdict::Abort(self.latch(AbortCause::InstrumentStale(i)));
            }
            return Verdict::Degraded(Fault::InstrumentStale(i));
        }
        if nav_judged
            && (nav_age.0 > self.budgets.nav.0 / 2 || nav_wall.0 > self.budgets.nav_wall.0 / 2)
        {
            return Verdict::Degraded(Fault::NavLate);
        }
        if cmd_judged && cmd.0 > self.budgets.commands.0 / 2 {
            return Verdict::Degraded(Fault::CommandsLate);
        }
        for peer in Peer::ALL {
            if self.window_misses[peer as usize] > self.budgets.miss_budget {
                return Verdict::Degraded(Fault::DeadlineMisses(peer));
            }
        }
        if self.outside_m > 0.0 {
            return Verdict::Degraded(Fault::OutsideOpArea);
        }
        Verdict::Healthy
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn cfg() -> MissionConfig {
        MissionConfig::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml"),
        )
        .unwrap()
    }

    fn ms(v: u64) -> Nanos {
        Nanos::from_millis(v)
    }

    fn watchdog() -> Watchdog {
        let c = cfg();
        let b = Budgets {
            nav: ms(500),
            nav_wall: ms(500),
            relay_behind: ms(500),
            commands: ms(300),
            samples: ms(400),
            startup_grace: ms(1000),
            stale_samples_abort: true,
            instrument: ms(10_000),
            stale_instrument_abort: true,
            miss_budget: 5,
            abort_misses: Some(50),
        };
        Watchdog::new(&c, b)
    }

    /// Every stream alive at wall `now` (sample time `t`), the instruments
    /// as given.
    fn feed(w: &mut Watchdog, now: Nanos, t: Nanos, valid: [bool; 2]) -> Verdict {
        w.on_nav(now, t, 0.0, 0.0);
        w.on_command(now);
        w.on_sample(now);
        w.on_sample_fields(t, valid);
        w.check(now)
    }

    #[test]
    fn an_instrument_silent_beyond_its_budget_in_sample_time_aborts_naming_it() {
        let mut w = watchdog();
        // 5 s of healthy samples at 10 Hz of sample time (wall 1:1 here).
        for k in 0..50 {
            assert_eq!(
                feed(&mut w, ms(100 * k), ms(100 * k), [true; 2]),
                Verdict::Healthy
            );
        }
        // The fluorometer goes silent at 4.9 s: 10 s of sample time later
        // (not one sample sooner) the mission aborts, naming it.
        let mut k = 50;
        while ms(100 * k) <= ms(4_900 + 10_000) {
            let v = feed(&mut w, ms(100 * k), ms(100 * k), [false, true]);
            assert_eq!(v, Verdict::Healthy, "at {k}");
            k += 1;
        }
        let v = feed(&mut w, ms(100 * k), ms(100 * k), [false, true]);
        assert_eq!(
            v,
            Verdict::Abort(AbortCause::InstrumentStale(Instrument::Fluorometer))
        );
        if let Verdict::Abort(c) = v {
            assert_eq!(
                (c.code(), c.name()),
                (AbortCode::InstrumentStale, "instrument_stale")
            );
        }
        // Latched: the fluorometer coming back does not clear it.
        let v = feed(&mut w, ms(100 * k + 100), ms(100 * k + 100), [true; 2]);
        assert!(matches!(v, Verdict::Abort(AbortCause::InstrumentStale(_))));
    }

    #[test]
    fn instruments_are_judged_on_sample_time_and_the_degrade_policy_clears() {
        let mut w = watchdog();
        w.budgets.stale_instrument_abort = false;
        for k in 0..20 {
            feed(&mut w, ms(100 * k), ms(100 * k), [true; 2]);
        }
        // A simulator stalled on the wall clock: samples keep their sample
        // times, so a long wall gap with the flow field valid is no fault.
        let v = feed(&mut w, ms(2_100), ms(2_000), [true; 2]);
        assert_eq!(v, Verdict::Healthy);
        // The flow field invalid from the start of a fresh watchdog: stale
        // once 10 s of samples have shown none.
        let mut w = watchdog();
        w.budgets.stale_instrument_abort = false;
        for k in 0..=100 {
            assert_eq!(
                feed(&mut w, ms(100 * k), ms(100 * k), [true, false]),
                Verdict::Healthy
            );
        }
        assert_eq!(
            feed(&mut w, ms(10_100), ms(10_100), [true, false]),
            Verdict::Degraded(Fault::InstrumentStale(Instrument::Flow))
        );
        // Degrade clears when readings return.
        assert_eq!(
            feed(&mut w, ms(10_200), ms(10_200), [true; 2]),
            Verdict::Healthy
        );
        assert_eq!(w.latched(), None);
    }

    #[test]
    fn cage_abort_on_the_first_fix_beyond_the_limit_and_latched() {
        let mut w = watchdog();
        let limit = cfg().cage.abort_outside_m;
        assert_eq!(w.on_nav(ms(0), ms(0), 0.0, 0.0), Verdict::Healthy);
        w.on_command(ms(0));
        // (east of x_max = 150 by d, expected verdict)
        let cases = [
            (10.0, Verdict::Degraded(Fault::OutsideOpArea)),
            (limit, Verdict::Degraded(Fault::OutsideOpArea)),
        ];
        for (i, (d, want)) in cases.iter().enumerate() {
            let t = ms(10 * (i as u64 + 1));
            w.on_command(t);
            assert_eq!(w.on_nav(t, t, 150.0 + d, 0.0), *want, "{d} m outside");
        }
        let v = w.on_nav(ms(50), ms(50), 150.0 + limit + 0.1, 0.0);
        assert!(
            matches!(v, Verdict::Abort(AbortCause::Cage { outside_m }) if (outside_m - limit - 0.1).abs() < 1e-9)
        );
        // Back inside: still aborted, same cause.
        assert!(matches!(
            w.on_nav(ms(60), ms(60), 0.0, 0.0),
            Verdict::Abort(AbortCause::Cage { .. })
        ));
        assert!(matches!(
            w.on_peer_dead(Peer::Executive),
            Verdict::Abort(AbortCause::Cage { .. })
        ));
        w.reset(ms(70));
        assert_eq!(w.latched(), None);
    }

    #[test]
    fn a_launch_far_outside_does_not_abort_before_the_vehicle_was_inside() {
        let mut w = watchdog();
        w.on_command(ms(0));
        assert!(!matches!(
            w.on_nav(ms(0), ms(0), 0.0, -200.0),
            Verdict::Abort(_)
        ));
        w.on_nav(ms(10), ms(10), 0.0, 0.0);
        assert!(matches!(
            w.on_nav(ms(20), ms(20), 0.0, -200.0),
            Verdict::Abort(_)
        ));
    }

    #[test]
    fn silent_streams_abort_after_their_budget_not_during_the_grace() {
        let mut w = watchdog();
        assert_eq!(w.check(ms(0)), Verdict::Healthy);
        assert_eq!(w.check(ms(900)), Verdict::Healthy, "grace");
        w.on_nav(ms(950), ms(950), 0.0, 0.0);
        w.on_command(ms(950));
        w.on_sample(ms(1300));
        assert_eq!(w.check(ms(1100)), Verdict::Healthy);
        assert_eq!(w.check(ms(1150)), Verdict::Degraded(Fault::CommandsLate));
        w.on_command(ms(1200));
        assert_eq!(w.check(ms(1300)), Verdict::Degraded(Fault::NavLate));
        w.on_command(ms(1400));
        assert_eq!(w.check(ms(1451)), Verdict::Abort(AbortCause::NavStale));
        assert_eq!(w.latched(), Some(AbortCause::NavStale));
    }

    #[test]
    fn a_silent_executive_aborts() {
        let mut w = watchdog();
        w.on_command(ms(0));
        for t in (0..2000).step_by(100) {
            w.on_sample(ms(t));
            w.on_nav(ms(t), ms(t), 0.0, 0.0);
        }
        assert_eq!(
            w.check(ms(2000)),
            Verdict::Abort(AbortCause::ExecutiveSilent)
        );
    }

    #[test]
    fn stale_samples_abort_or_degrade_as_configured() {
        for (abort, want) in [
            (true, Verdict::Abort(AbortCause::SamplesStale)),
            (false, Verdict::Degraded(Fault::SamplesStale)),
        ] {
            let mut w = watchdog();
            w.budgets.stale_samples_abort = abort;
            for t in (0..1500).step_by(50) {
                w.on_nav(ms(t), ms(t), 0.0, 0.0);
                w.on_command(ms(t));
                if t <= 1000 {
                    w.on_sample(ms(t));
                }
            }
            assert_eq!(w.check(ms(1450)), want);
            w.on_sample(ms(1460));
            w.on_nav(ms(1460), ms(1460), 0.0, 0.0);
            w.on_command(ms(1460));
            let after = w.check(ms(1470));
            if abort {
                assert_eq!(after, want, "latched");
            } else {
                assert_eq!(after, Verdict::Healthy, "recovers");
            }
        }
    }

    #[test]
    fn deadline_misses_degrade_past_the_budget_and_abort_at_the_limit() {
        let mut w = watchdog();
        w.on_nav(ms(0), ms(0), 0.0, 0.0);
        w.on_command(ms(0));
        w.on_sample(ms(0));
        assert_eq!(w.on_loop_stats(Peer::Sensors, 5), Verdict::Healthy);
        assert_eq!(w.check(ms(10)), Verdict::Healthy, "at the budget");
        w.on_loop_stats(Peer::Sensors, 6);
        assert_eq!(
            w.check(ms(20)),
            Verdict::Degraded(Fault::DeadlineMisses(Peer::Sensors))
        );
        w.on_loop_stats(Peer::Sensors, 0);
        assert_eq!(w.check(ms(30)), Verdict::Healthy);
        assert_eq!(
            w.on_loop_stats(Peer::Executive, 50),
            Verdict::Abort(AbortCause::DeadlineMisses(Peer::Executive))
        );
    }

    #[test]
    fn a_restored_latch_keeps_its_cause_until_reset() {
        let mut w = watchdog();
        w.restore(AbortCause::Restored(
            AbortCause::Cage { outside_m: 31.0 }.code(),
        ));
        assert_eq!(
            w.check(ms(0)),
            Verdict::Abort(AbortCause::Restored(AbortCode::Cage))
        );
        assert_eq!(AbortCause::Restored(AbortCode::Cage).name(), "cage");
        w.reset(ms(1));
        assert_eq!(w.check(ms(2)), Verdict::Healthy);
    }

    #[test]
    fn freshness_stays_on_the_stream_clock_and_liveness_budgets_keep_their_floor_under_warp() {
        let c = cfg();
        let b1 = Budgets::from_mission(&c, 1.0);
        let b30 = Budgets::from_mission(&c, 30.0);
        assert_eq!(b1.nav, b30.nav, "navigation freshness is stream time");
        assert_eq!(b1.nav_wall, b1.nav, "at 1x liveness is the budget itself");
        for (one, warped) in [
            (b1.nav_wall, b30.nav_wall),
            (b1.commands, b30.commands),
            (b1.samples, b30.samples),
        ] {
            assert_eq!(warped, liveness_budget(one, 30.0));
            assert!(warped >= one.min(cpt_protocol::time::LIVENESS_FLOOR));
        }
        assert_eq!(Budgets::from_mission(&c, f64::NAN), b1);
    }

    /// A world at 30x: 1 ms of wall time is 30 ms of stream time.
    fn warped() -> Watchdog {
        let c = cfg();
        let mut b = Budgets::from_mission(&c, 30.0);
        b.startup_grace = Nanos::ZERO;
        Watchdog::new(&c, b)
    }

    #[test]
    fn a_stream_that_has_arrived_is_judged_at_once_even_within_the_start_up_grace() {
        let mut w = watchdog();
        // Inside the 1 s grace: everything arrived once, then the
        // executive falls silent.
        w.on_nav(ms(0), ms(0), 0.0, 0.0);
        w.on_sample(ms(0));
        w.on_command(ms(0));
        for t in (0..=400).step_by(20) {
            w.on_nav(ms(t), ms(t), 0.0, 0.0);
            w.on_sample(ms(t));
        }
        assert_eq!(
            w.check(ms(400)),
            Verdict::Abort(AbortCause::ExecutiveSilent)
        );
    }

    #[test]
    fn deadline_misses_abort_at_real_time_only() {
        let c = cfg();
        assert!(c.watchdog.abort_misses_per_window.is_some());
        for (warp, aborts) in [(1.0, true), (f64::NAN, true), (30.0, false), (60.0, false)] {
            let mut w = Watchdog::new(&c, Budgets::from_mission(&c, warp));
            let many = c.watchdog.abort_misses_per_window.unwrap() + 10;
            let v = w.on_loop_stats(Peer::Sim, many);
            assert_eq!(matches!(v, Verdict::Abort(_)), aborts, "warp {warp}");
            w.on_nav(ms(0), ms(0), 0.0, 0.0);
            w.on_command(ms(0));
            w.on_sample(ms(0));
            if !aborts {
                assert_eq!(
                    w.check(ms(1)),
                    Verdict::Degraded(Fault::DeadlineMisses(Peer::Sim))
                );
            }
        }
    }

    #[test]
    fn a_queue_of_fixes_drained_late_is_judged_by_its_newest_fix() {
        let mut w = warped();
        w.on_command(ms(0));
        w.on_sample(ms(0));
        // The watchdog slept while 64 fixes (12.8 s of stream time) queued
        // up behind the clock; it reads the clock first, then the fixes,
        // oldest first.
        w.on_stream_clock(ms(12_800));
        for k in 0..64 {
            let v = w.on_nav(ms(1), ms(k * 200), 0.0, 0.0);
            assert_eq!(v, Verdict::Healthy, "fix {k}");
        }
        assert_eq!(w.check(ms(1)), Verdict::Healthy);
    }

    #[test]
    fn a_stalled_simulator_is_not_stale_navigation() {
        let mut w = warped();
        let nav_period_wall = 200 / 30;
        // Fixes every 200 ms of stream time for a second of wall time.
        let mut t_wall = 0;
        while t_wall < 1000 {
            w.on_command(ms(t_wall));
            w.on_sample(ms(t_wall));
            w.on_nav(ms(t_wall), ms(t_wall * 30), 0.0, 0.0);
            assert_eq!(w.check(ms(t_wall)), Verdict::Healthy);
            t_wall += nav_period_wall;
        }
        // The whole simulated world stalls for 300 ms of wall time (its
        // clock stops too); the executive and cpt-sensors go on.
        for dt in (0..300).step_by(20) {
            w.on_command(ms(t_wall + dt));
            w.on_sample(ms(t_wall + dt));
            assert!(!matches!(w.check(ms(t_wall + dt)), Verdict::Abort(_)));
        }
        assert_eq!(w.latched(), None);
    }

    #[test]
    fn navigation_missing_on_the_stream_clock_aborts_long_before_the_wall_floor() {
        let mut w = warped();
        w.on_nav(ms(0), ms(0), 0.0, 0.0);
        // The simulator's clock runs on, navigation does not: its budget of
        // stream time passes in b.nav / 30 of wall time.
        let budget = w.budgets().nav;
        let mut t_wall = 0;
        let verdict = loop {
            t_wall += 1;
            w.on_command(ms(t_wall));
            w.on_sample(ms(t_wall));
            w.on_stream_clock(ms(t_wall * 30));
            let v = w.check(ms(t_wall));
            if matches!(v, Verdict::Abort(_)) {
                break v;
            }
        };
        assert_eq!(verdict, Verdict::Abort(AbortCause::NavStale));
        assert!(ms(t_wall * 30) > budget && ms((t_wall - 1) * 30) <= budget);
        assert!(ms(t_wall) < w.budgets().nav_wall);
    }

    /// Relayed navigation (the byte-level HIL at 30x): the simulator
    /// ticks every 100 ms of its time and writes a fix every 200 ms. The
    /// relay reads each tick and fix `relay_delay_ms` of wall time after
    /// it is written (none after `relay_dies_ms` of wall), dating the fix
    /// one step early (read before its tick: the time aligner's offset).
    /// No fix is written from `front_seat_stops_ms` of stream time on. The
    /// wall time and the relay's clock (ms) at the first abort, if any,
    /// within `wall_ms`.
    fn relayed(
        relay_delay_ms: u64,
        front_seat_stops_ms: u64,
        relay_dies_ms: u64,
        wall_ms: u64,
    ) -> Option<(u64, u64)> {
        let mut w = warped();
        // Up before mission time starts.
        w.on_relay_clock(ms(0));
        w.on_nav(ms(0), ms(0), 0.0, 0.0);
        let mut relay_t = 0;
        let mut queue = std::collections::VecDeque::new();
        let wall_of = |t_ms: u64| Nanos(ms(t_ms).0 / 30);
        for t in (0..=wall_ms * 30).step_by(10) {
            let wall = wall_of(t);
            w.on_command(wall);
            w.on_sample(wall);
            if t % 100 == 0 {
                let fix = t % 200 == 0 && t < front_seat_stops_ms;
                queue.push_back((wall.saturating_add(ms(relay_delay_ms)), t, fix));
            }
            w.on_stream_clock(ms(t));
            while queue.front().is_some_and(|&(due, _, _)| due <= wall) {
                let (_, tick, fix) = queue.pop_front().unwrap();
                if wall >= ms(relay_dies_ms) {
                    continue;
                }
                if fix {
                    w.on_nav(wall, ms(tick.saturating_sub(100)), 0.0, 0.0);
                }
                w.on_relay_clock(ms(tick));
                relay_t = tick;
            }
            if let Verdict::Abort(c) = w.check(wall) {
                assert_eq!(c, AbortCause::NavStale);
                return Some((wall.0 / 1_000_000, relay_t));
            }
        }
        None
    }

    #[test]
    fn a_relay_behind_the_warped_world_is_judged_by_its_liveness_not_the_simulators_clock() {
        // 100 ms of wall behind at 30x is 3 s of navigation on the
        // simulator's clock (three times the budget), but the relay
        // delivers every fix: no abort.
        assert_eq!(relayed(100, u64::MAX, u64::MAX, 5_000), None);
        // A relay further behind than the wall floor is dead or hung.
        let floor = warped().budgets().nav_wall.0 / 1_000_000;
        let (at, _) = relayed(floor + 100, u64::MAX, u64::MAX, 5_000).expect("a late relay aborts");
        assert!(at >= floor && at <= floor + 5, "{at} ms");
        // A relay that dies at 2 s of wall: stale within the floor.
        let (at, _) = relayed(10, u64::MAX, 2_000, 5_000).expect("a dead relay aborts");
        assert!(at > 2_000 && at <= 2_000 + floor + 5, "{at} ms");
    }

    #[test]
    fn a_front_seat_that_stops_writing_is_stale_on_the_relays_clock_through_a_slow_relay() {
        let budget_ms = warped().budgets().nav.0 / 1_000_000;
        // The front seat's last fix at 60 s of stream time (2 s of wall),
        // dated 59.7 s: stale once a budget of the relay's clock has
        // passed after that, far sooner than the wall floor, however
        // slow the relay.
        for delay in [0, 10, 30, 100] {
            let (_, relay_ms) =
                relayed(delay, 60_000, u64::MAX, 10_000).expect("stale navigation aborts");
            // The last fix, written at 59.8 s, is dated 59.7 s.
            let stale_after_ms = relay_ms - 59_700;
            assert!(
                stale_after_ms > budget_ms && stale_after_ms <= budget_ms + 100,
                "delay {delay} ms: aborted {stale_after_ms} ms of relay time after the last fix"
            );
        }
    }

    /// At the simulated world's end its streams stop by design (the
    /// launcher is about to stop the stack): no stale abort however long
    /// that takes, but a silent executive is still one. (A loaded machine
    /// took over a second to stop a finished mission: 3 nav_stale aborts in
    /// a 1000-mission soak.)
    #[test]
    fn the_end_of_the_simulated_world_is_no_stale_stream_but_a_silent_executive_still_aborts() {
        let mut w = warped();
        w.on_nav(ms(0), ms(0), 0.0, 0.0);
        w.on_sample(ms(0));
        w.on_stream_clock(ms(100));
        w.on_stream_end();
        let budgets = w.budgets();
        let long = [budgets.nav_wall, budgets.samples, budgets.instrument]
            .into_iter()
            .max()
            .unwrap()
            .0
            / 1_000_000
            * 10;
        for t in (0..=long).step_by(10) {
            w.on_command(ms(t));
            w.on_stream_clock(ms(100));
            assert!(!matches!(w.check(ms(t)), Verdict::Abort(_)), "{t} ms");
        }
        let silent = long + budgets.commands.0 / 1_000_000 + 10;
        assert_eq!(
            w.check(ms(silent)),
            Verdict::Abort(AbortCause::ExecutiveSilent)
        );
    }

    #[test]
    fn a_dead_navigation_source_aborts_on_the_wall_floor_even_with_a_stopped_clock() {
        let mut w = warped();
        w.on_nav(ms(0), ms(0), 0.0, 0.0);
        let floor = w.budgets().nav_wall;
        for t in (0..=floor.0 / 1_000_000).step_by(10) {
            w.on_command(ms(t));
            w.on_sample(ms(t));
            assert!(!matches!(w.check(ms(t)), Verdict::Abort(_)), "{t} ms");
        }
        let after = floor.0 / 1_000_000 + 20;
        w.on_command(ms(after));
        w.on_sample(ms(after));
        assert_eq!(w.check(ms(after)), Verdict::Abort(AbortCause::NavStale));
    }
}
