//! `cpt-ingest`: ingestion. Raw instrument readings in, one fixed-rate
//! [`SensorSample`] out per period.
//!
//! Contract:
//! * [`Ingestor`] is pure: no clock, no I/O, no allocation. The caller
//!   offers readings as they arrive and asks for a sample at each release
//!   of its fixed-rate loop, passing the sample time.
//! * A reading is rejected — counted per instrument and reason, never a
//!   panic — when it is not finite, out of physical range, not newer than
//!   the last accepted reading of its instrument (time going backwards or a
//!   duplicate), or already stale when it arrives.
//! * A sample field holds the newest accepted reading with its age; it is
//!   valid only while that age is within `sensors.stale_after_periods`
//!   periods of the instrument (`rates.*_hz`).
//! * The altitude above the bed rides on the navigation fix: a fix without
//!   one (NaN: no bottom lock) or with one out of range still updates the
//!   position, and the sample's altitude ages until a fix brings one. It is
//!   not counted as a rejection: a missing altitude is the instrument's
//!   normal state off the bottom, not a fault.
//! * The same code serves `cpt sim` (lockstep) and the `cpt-sensors` daemon.

pub mod clockmap;
pub mod decode;

use cpt_protocol::config::MissionConfig;
use cpt_protocol::sample::{
    RawFlow, RawFluorometer, RawHeading, RawNav, Scalar, SensorSample, Vector2,
};
use cpt_protocol::Nanos;

/// Positions farther than this from the origin are not believed, m.
pub const MAX_RANGE_M: f64 = 100_000.0;
/// Altitudes above the bed beyond this are not believed, m (a DVL's
/// bottom-track range is a few hundred metres at most).
pub const MAX_ALTITUDE_M: f64 = 1_000.0;
/// Faster water than this is not believed, m/s.
pub const MAX_FLOW_MPS: f64 = 5.0;
/// Concentrations beyond this magnitude are not believed. Slightly negative
/// readings (a noise floor around zero) are accepted as they are.
pub const MAX_CONCENTRATION: f64 = 1e12;

cpt_protocol::closed_enum! {
    /// The instruments, for counters.
    pub enum Instrument: "instrument" {
        Nav = 0 => "nav",
        Heading = 1 => "heading",
        Fluorometer = 2 => "fluorometer",
        Flow = 3 => "flow",
    }
}

/// Why a reading was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Reject {
    NonFinite = 0,
    OutOfRange = 1,
    /// Not newer than the last accepted reading of the same instrument.
    NotNewer = 2,
    /// Older than the staleness budget when it arrived.
    Stale = 3,
}

impl Reject {
    pub const ALL: [Reject; 4] = [
        Reject::NonFinite,
        Reject::OutOfRange,
        Reject::NotNewer,
        Reject::Stale,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Reject::NonFinite => "non_finite",
            Reject::OutOfRange => "out_of_range",
            Reject::NotNewer => "not_newer",
            Reject::Stale => "stale",
        }
    }
}

/// Accepted and rejected readings per instrument.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub accepted: [u64; 4],
    pub rejected: [[u64; 4]; 4],
}

impl Counters {
    pub fn rejected(&self, i: Instrument, r: Reject) -> u64 {
        self.rejected[i as usize][r as usize]
    }

    pub fn total_rejected(&self) -> u64 {
        self.rejected.iter().flatten().sum()
    }
}

/// One instrument's newest accepted reading and its staleness budget.
#[derive(Clone, Copy, Debug)]
struct Channel<const N: usize> {
    instrument: Instrument,
    budget: Nanos,
    t: Option<Nanos>,
    v: [f64; N],
}

impl<const N: usize> Channel<N> {
    fn new(instrument: Instrument, hz: f64, periods: f64) -> Self {
        Channel {
            instrument,
            budget: Nanos::from_secs_f64(periods / hz),
            t: None,
            v: [0.0; N],
        }
    }

    fn offer(
        &mut self,
        counters: &mut Counters,
        now: Nanos,
        t: Nanos,
        v: [f64; N],
        in_range: impl Fn(&[f64; N]) -> bool,
    ) -> Result<(), Reject> {
        let verdict = if v.iter().any(|x| !x.is_finite()) {
            Err(Reject::NonFinite)
        } else if !in_range(&v) {
            Err(Reject::OutOfRange)
        } else if self.t.is_some_and(|last| t <= last) {
            Err(Reject::NotNewer)
        } else if now.saturating_sub(t) > self.budget {
            Err(Reject::Stale)
        } else {
            Ok(())
        };
        let i = self.instrument as usize;
        match verdict {
            Ok(()) => {
                self.t = Some(t);
                self.v = v;
                counters.accepted[i] += 1;
            }
            Err(r) => counters.rejected[i][r as usize] += 1,
        }
        verdict
    }

    fn age_ns(&self, t: Nanos) -> u64 {
        self.t.map_or(0, |r| t.saturating_sub(r).0)
    }

    fn fresh(&self, t: Nanos) -> bool {
        self.t
            .is_some_and(|r| r <= t && t.saturating_sub(r) <= self.budget)
    }
}

/// The ingestion stage.
#[derive(Clone, Debug)]
pub struct Ingestor {
    nav: Channel<2>,
    altitude: Channel<1>,
    heading: Channel<1>,
    fluoro: Channel<1>,
    flow: Channel<2>,
    seq: u64,
    now: Nanos,
    counters: Counters,
}

impl Ingestor {
    pub fn new(cfg: &MissionConfig) -> Ingestor {
        let r = &cfg.rates;
        let k = cfg.sensors.stale_after_periods;
        Ingestor {
            nav: Channel::new(Instrument::Nav, r.nav_hz, k),
            altitude: Channel::new(Instrument::Nav, r.nav_hz, k),
            heading: Channel::new(Instrument::Heading, r.heading_hz, k),
            fluoro: Channel::new(Instrument::Fluorometer, r.fluorometer_hz, k),
            flow: Channel::new(Instrument::Flow, r.flow_hz, k),
            seq: 0,
            now: Nanos::ZERO,
            counters: Counters::default(),
        }
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Staleness budget of an instrument.
    pub fn budget(&self, i: Instrument) -> Nanos {
        match i {
            Instrument::Nav => self.nav.budget,
            Instrument::Heading => self.heading.budget,
            Instrument::Fluorometer => self.fluoro.budget,
            Instrument::Flow => self.flow.budget,
        }
    }

    /// The receiver's notion of "now" for the arrival check: the latest
    /// sample time asked for (readings are stamped by the same clock).
    pub fn set_now(&mut self, now: Nanos) {
        self.now = self.now.max(now);
    }

    pub fn offer_nav(&mut self, r: &RawNav) -> Result<(), Reject> {
        let verdict = self.nav.offer(
            &mut self.counters,
            self.now,
            Nanos(r.t_ns),
            [r.x_m, r.y_m],
            |v| v[0].hypot(v[1]) <= MAX_RANGE_M,
        );
        let altitude = r.altitude_m;
        if verdict.is_ok() && altitude.is_finite() && (0.0..=MAX_ALTITUDE_M).contains(&altitude) {
            // Accepted with the fix it came on (so never older or newer).
            self.altitude.t = Some(Nanos(r.t_ns));
            self.altitude.v = [altitude];
        }
        verdict
    }

    pub fn offer_heading(&mut self, r: &RawHeading) -> Result<(), Reject> {
        self.heading.offer(
            &mut self.counters,
            self.now,
            Nanos(r.t_ns),
            [r.heading_deg],
            |v| (0.0..360.0).contains(&v[0]),
        )
    }

    pub fn offer_fluorometer(&mut self, r: &RawFluorometer) -> Result<(), Reject> {
        self.fluoro.offer(
            &mut self.counters,
            self.now,
            Nanos(r.t_ns),
            [r.concentration],
            |v| v[0].abs() <= MAX_CONCENTRATION,
        )
    }

    pub fn offer_flow(&mut self, r: &RawFlow) -> Result<(), Reject> {
        self.flow.offer(
            &mut self.counters,
            self.now,
            Nanos(r.t_ns),
            [r.east_mps, r.north_mps],
            |v| v[0].hypot(v[1]) <= MAX_FLOW_MPS,
        )
    }

    /// A decoded reading, whatever its kind.
    pub fn offer_raw(&mut self, r: &decode::Raw) -> Result<(), Reject> {
        match r {
            decode::Raw::Nav(x) => self.offer_nav(x),
            decode::Raw::Heading(x) => self.offer_heading(x),
            decode::Raw::Fluorometer(x) => self.offer_fluorometer(x),
            decode::Raw::Flow(x) => self.offer_flow(x),
        }
    }

    /// Offer the readings of `pending` stamped at or before `t_ns` (for the
    /// sample at `t_ns`) and keep the newer ones for a later sample.
    pub fn offer_due(&mut self, pending: &mut Vec<decode::Raw>, t_ns: u64) {
        pending.retain(|r| {
            if r.t_ns() > t_ns {
                return true;
            }
            let _ = self.offer_raw(r);
            false
        });
    }

    /// The sample at time `t` (the loop's release time).
    pub fn sample(&mut self, t: Nanos) -> SensorSample {
        self.set_now(t);
        self.seq += 1;
        SensorSample {
            seq: self.seq,
            t_ns: t.0,
            position_m: vector(&self.nav, t),
            heading_deg: scalar(&self.heading, t),
            flow_mps: vector(&self.flow, t),
            concentration: scalar(&self.fluoro, t),
            altitude_m: scalar(&self.altitude, t),
        }
    }
}

fn scalar(c: &Channel<1>, t: Nanos) -> Scalar {
    Scalar {
        value: c.v[0],
        age_ns: c.age_ns(t),
        valid: c.fresh(t),
    }
}

fn vector(c: &Channel<2>, t: Nanos) -> Vector2 {
    Vector2 {
        x: c.v[0],
        y: c.v[1],
        age_ns: c.age_ns(t),
        valid: c.fresh(t),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn ingestor() -> Ingestor {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
        Ingestor::new(&MissionConfig::load(&path).unwrap())
    }

    fn nav(t_s: f64, x: f64, y: f64) -> RawNav {
        RawNav {
            t_ns: Nanos::from_secs_f64(t_s).0,
            x_m: x,
            y_m: y,
            altitude_m: f64::NAN,
        }
    }

    #[test]
    fn the_altitude_rides_on_the_fix_and_a_fix_without_one_still_navigates() {
        let mut ing = ingestor();
        let at = |t_s: f64, h: f64| RawNav {
            altitude_m: h,
            ..nav(t_s, 1.0, 2.0)
        };
        ing.set_now(Nanos::from_secs(10));
        assert_eq!(ing.offer_nav(&at(10.0, 1.8)), Ok(()));
        let s = ing.sample(Nanos::from_secs(10));
        assert!(s.position_m.valid && s.altitude_m.valid);
        assert_eq!(s.altitude_m.value, 1.8);
        // No bottom lock, then a reading out of range: the fixes count,
        // the altitude keeps its last value and ages out.
        assert_eq!(ing.offer_nav(&at(10.5, f64::NAN)), Ok(()));
        assert_eq!(ing.offer_nav(&at(11.0, -3.0)), Ok(()));
        assert_eq!(ing.counters().total_rejected(), 0);
        let later = Nanos::from_secs(11);
        let s = ing.sample(later);
        assert!(s.position_m.valid);
        assert_eq!(s.altitude_m.value, 1.8);
        assert_eq!(s.altitude_m.age_ns, Nanos::from_secs(1).0);
        let budget = ing.budget(Instrument::Nav);
        let s = ing.sample(
            Nanos::from_secs(10)
                .saturating_add(budget)
                .saturating_add(Nanos(1)),
        );
        assert!(!s.altitude_m.valid);
    }

    #[test]
    fn bad_readings_are_rejected_and_counted_by_reason() {
        let mut ing = ingestor();
        ing.set_now(Nanos::from_secs(10));
        let cases = [
            (nav(10.0, 1.0, 2.0), Ok(())),
            (nav(10.1, f64::NAN, 2.0), Err(Reject::NonFinite)),
            (nav(10.1, 1e6, 0.0), Err(Reject::OutOfRange)),
            (nav(9.9, 1.0, 2.0), Err(Reject::NotNewer)),
            (nav(10.0, 1.0, 2.0), Err(Reject::NotNewer)),
            (nav(10.2, 3.0, 2.0), Ok(())),
        ];
        for (r, want) in cases {
            assert_eq!(ing.offer_nav(&r), want, "{r:?}");
        }
        ing.set_now(Nanos::from_secs(20));
        assert_eq!(ing.offer_nav(&nav(11.0, 0.0, 0.0)), Err(Reject::Stale));
        let c = ing.counters();
        assert_eq!(c.accepted[Instrument::Nav as usize], 2);
        assert_eq!(c.rejected(Instrument::Nav, Reject::NotNewer), 2);
        assert_eq!(c.total_rejected(), 5);
        let bad_heading = RawHeading {
            t_ns: Nanos::from_secs(20).0,
            heading_deg: 360.0,
        };
        assert_eq!(ing.offer_heading(&bad_heading), Err(Reject::OutOfRange));
    }

    #[test]
    fn fields_go_stale_after_their_budget_and_carry_their_age() {
        let mut ing = ingestor();
        ing.offer_nav(&nav(1.0, 5.0, 6.0)).unwrap();
        let s = ing.sample(Nanos::from_secs_f64(1.1));
        assert!(s.position_m.valid);
        assert_eq!((s.position_m.x, s.position_m.y), (5.0, 6.0));
        assert_eq!(s.position_m.age_ns, Nanos::from_secs_f64(0.1).0);
        assert!(
            !s.concentration.valid && !s.flow_mps.valid,
            "never received"
        );
        let budget = ing.budget(Instrument::Nav);
        let s = ing.sample(Nanos::from_secs(1).saturating_add(budget));
        assert!(s.position_m.valid, "at the budget still valid");
        let s = ing.sample(
            Nanos::from_secs(1)
                .saturating_add(budget)
                .saturating_add(Nanos(1)),
        );
        assert!(!s.position_m.valid, "past the budget");
        assert_eq!(s.seq, 3);
    }
}
