//! One monotonic nanosecond time type.
//!
//! Mission logic (Track-Out timeouts, leg durations, declaration) runs on
//! *sample time* carried in the messages, never on a clock read inside the
//! logic, so a run at 30x real time behaves exactly like one at 1x and a
//! replay is bit-identical.

use std::fmt;

/// Monotonic time or duration in nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(transparent)]
pub struct Nanos(pub u64);

impl Nanos {
    pub const ZERO: Nanos = Nanos(0);
    pub const PER_SECOND: u64 = 1_000_000_000;

    /// Whole seconds, saturating at zero for negative input and at `u64::MAX`
    /// nanoseconds for huge input; non-finite input maps to zero.
    pub fn from_secs_f64(s: f64) -> Nanos {
        if !s.is_finite() || s <= 0.0 {
            return Nanos::ZERO;
        }
        let ns = s * Self::PER_SECOND as f64;
        if ns >= u64::MAX as f64 {
            Nanos(u64::MAX)
        } else {
            Nanos(ns.round() as u64)
        }
    }

    pub const fn from_millis(ms: u64) -> Nanos {
        Nanos(ms.saturating_mul(1_000_000))
    }

    pub const fn from_secs(s: u64) -> Nanos {
        Nanos(s.saturating_mul(Self::PER_SECOND))
    }

    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / Self::PER_SECOND as f64
    }

    /// `self - earlier`, or zero when `earlier` is later.
    pub const fn saturating_sub(self, earlier: Nanos) -> Nanos {
        Nanos(self.0.saturating_sub(earlier.0))
    }

    pub const fn saturating_add(self, d: Nanos) -> Nanos {
        Nanos(self.0.saturating_add(d.0))
    }
}

/// The least wall-clock liveness budget of a process under time warp: a
/// scheduling hiccup of a few tens of milliseconds is never taken for a
/// dead process, however fast the simulated world runs.
pub const LIVENESS_FLOOR: Nanos = Nanos::from_millis(500);

/// The watchdog's heartbeat (its `AbortMsg`, at 50 Hz of wall time) may
/// be missing this long before the vehicle side and the executive treat the
/// watchdog as dead and command the safe action: a dead watchdog is a
/// fault, never a silence.
pub const WATCHDOG_SILENCE: Nanos = LIVENESS_FLOOR;

/// How long (wall time) a stream's producer may be silent before it counts
/// as dead, for a stream whose freshness budget is `stream_budget` on its
/// own clock and a world running `warp` times real time: the budget divided
/// by the warp, but never below [`LIVENESS_FLOOR`] (nor above the budget
/// itself, so at 1x it is exactly the budget). A non-positive or
/// non-finite warp counts as 1.
pub fn liveness_budget(stream_budget: Nanos, warp: f64) -> Nanos {
    let w = if warp.is_finite() && warp > 0.0 {
        warp
    } else {
        1.0
    };
    let warped = Nanos((stream_budget.0 as f64 / w) as u64);
    warped.max(stream_budget.min(LIVENESS_FLOOR))
}

impl fmt::Display for Nanos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3} s", self.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn liveness_budgets_shrink_with_the_warp_but_not_below_the_floor() {
        let b = Nanos::from_secs(1);
        assert_eq!(liveness_budget(b, 1.0), b);
        assert_eq!(liveness_budget(b, 0.0), b);
        assert_eq!(liveness_budget(b, f64::NAN), b);
        assert_eq!(liveness_budget(b, 2.0), Nanos::from_millis(500));
        assert_eq!(liveness_budget(b, 30.0), LIVENESS_FLOOR);
        assert_eq!(liveness_budget(b, 1e300), LIVENESS_FLOOR);
        // A budget shorter than the floor is kept as it is at any warp.
        let short = Nanos::from_millis(200);
        assert_eq!(liveness_budget(short, 60.0), short);
    }

    #[test]
    fn seconds_round_trip_and_saturate() {
        assert_eq!(Nanos::from_secs_f64(1.5), Nanos(1_500_000_000));
        assert_eq!(Nanos::from_secs_f64(-3.0), Nanos::ZERO);
        assert_eq!(Nanos::from_secs_f64(f64::NAN), Nanos::ZERO);
        assert_eq!(Nanos::from_secs_f64(1e30), Nanos(u64::MAX));
        assert_eq!(Nanos::from_secs(2).as_secs_f64(), 2.0);
        assert_eq!(Nanos(5).saturating_sub(Nanos(9)), Nanos::ZERO);
    }
}
