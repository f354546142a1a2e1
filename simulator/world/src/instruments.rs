//! Simulated instruments: navigation, heading, fluorometer, current sensor.
//!
//! Contract:
//! * Each instrument runs on its own [`Schedule`] (its rate from the
//!   mission's `[rates]`) and draws from its own random stream, so one
//!   instrument's rate or noise never changes another's readings.
//! * Each reports only what the real one does, stamped with the sample time
//!   (`t`) of the measurement: navigation a position (independent noise on
//!   every fix plus either a dead-reckoning random-walk drift or an LBL
//!   bias that stays bounded, a first-order Gauss–Markov process), the heading a
//!   compass heading, the fluorometer a concentration (first-order lag plus
//!   a noise floor; it can read slightly below zero, as real ones do after
//!   offset calibration), the current sensor a flow vector.
//! * No allocation, no clock.

use cpt_protocol::angle::wrap_deg_360;
use cpt_protocol::Nanos;

use crate::flow::Velocity;
use crate::rng::{Rng, Stream};
use crate::scenario::{FlowSensorSpec, FluorometerSpec, HeadingSpec, NavModel, NavSpec};

/// A navigation fix (local frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavFix {
    pub t: Nanos,
    pub x_m: f64,
    pub y_m: f64,
    /// Altitude above the bed (the DVL's range), m.
    pub altitude_m: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadingReading {
    pub t: Nanos,
    /// Compass degrees in [0, 360).
    pub heading_deg: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FluorometerReading {
    pub t: Nanos,
    /// Fluorometer units (compare with the mission's detection threshold).
    pub concentration: f64,
}

/// Measured current (water velocity over ground) at the vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowReading {
    pub t: Nanos,
    pub east_mps: f64,
    pub north_mps: f64,
}

/// The readings that fell due in one world step (at most one per
/// instrument: the world step is never longer than an instrument period).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Readings {
    pub nav: Option<NavFix>,
    pub heading: Option<HeadingReading>,
    pub fluorometer: Option<FluorometerReading>,
    pub flow: Option<FlowReading>,
}

impl Readings {
    pub fn is_empty(&self) -> bool {
        self.nav.is_none()
            && self.heading.is_none()
            && self.fluorometer.is_none()
            && self.flow.is_none()
    }
}

/// Fixed-rate schedule on integer nanoseconds: due at P, 2P, 3P, ...; a
/// sample is taken at the first step ending at or after its due time, and
/// due times that a long step skipped are dropped, not burst.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    period: u64,
    next: u64,
}

impl Schedule {
    pub fn from_hz(hz: f64) -> Schedule {
        let period = Nanos::from_secs_f64(1.0 / hz).0.max(1);
        Schedule {
            period,
            next: period,
        }
    }

    pub fn period(&self) -> Nanos {
        Nanos(self.period)
    }

    /// True (once) when a sample is due at time `t`.
    pub fn due(&mut self, t: Nanos) -> bool {
        if t.0 < self.next {
            return false;
        }
        let missed = (t.0 - self.next) / self.period;
        self.next += (missed + 1) * self.period;
        true
    }
}

#[derive(Clone, Debug)]
pub struct NavSensor {
    spec: NavSpec,
    pub(crate) schedule: Schedule,
    rng: Rng,
    altimeter: Rng,
    drift: [f64; 2],
    last: Nanos,
}

impl NavSensor {
    pub fn new(spec: NavSpec, hz: f64, seed: u64) -> NavSensor {
        let mut rng = Rng::new(seed, Stream::Nav);
        let drift = match spec.model {
            NavModel::DeadReckoning => [0.0; 2],
            // The bias is already wandering when the mission starts: drawn
            // from its stationary distribution.
            NavModel::Lbl => [
                spec.bias_std_m * rng.normal(),
                spec.bias_std_m * rng.normal(),
            ],
        };
        NavSensor {
            spec,
            schedule: Schedule::from_hz(hz),
            rng,
            altimeter: Rng::new(seed, Stream::Altimeter),
            drift,
            last: Nanos::ZERO,
        }
    }

    /// Fix of the true position `(x, y)` and altitude at time `t`.
    pub fn sample(&mut self, t: Nanos, x: f64, y: f64, altitude_m: f64) -> NavFix {
        let dt = t.saturating_sub(self.last).as_secs_f64();
        self.last = t;
        match self.spec.model {
            NavModel::DeadReckoning => {
                let walk = self.spec.drift_m_per_sqrt_s * dt.sqrt();
                for d in &mut self.drift {
                    *d += walk * self.rng.normal();
                }
            }
            NavModel::Lbl => {
                // Exact discretisation of the first-order Gauss–Markov
                // process: b' = φ b + σ sqrt(1 - φ²) w, φ = exp(-dt/τ);
                // stationary std σ whatever the fix rate.
                let phi = (-dt / self.spec.bias_tau_s).exp();
                let kick = self.spec.bias_std_m * (1.0 - phi * phi).max(0.0).sqrt();
                for d in &mut self.drift {
                    *d = phi * *d + kick * self.rng.normal();
                }
            }
        }
        let s = self.spec.fix_noise_std_m;
        NavFix {
            t,
            x_m: x + self.drift[0] + s * self.rng.normal(),
            y_m: y + self.drift[1] + s * self.rng.normal(),
            altitude_m: (altitude_m + self.spec.altitude_noise_std_m * self.altimeter.normal())
                .max(0.0),
        }
    }

    /// Current drift or bias, true minus reported less the fix noise
    /// (evaluator only).
    pub fn drift_m(&self) -> [f64; 2] {
        self.drift
    }
}

#[derive(Clone, Debug)]
pub struct HeadingSensor {
    spec: HeadingSpec,
    pub(crate) schedule: Schedule,
    rng: Rng,
}

impl HeadingSensor {
    pub fn new(spec: HeadingSpec, hz: f64, seed: u64) -> HeadingSensor {
        HeadingSensor {
            spec,
            schedule: Schedule::from_hz(hz),
            rng: Rng::new(seed, Stream::Heading),
        }
    }

    pub fn sample(&mut self, t: Nanos, true_heading_deg: f64) -> HeadingReading {
        HeadingReading {
            t,
            heading_deg: wrap_deg_360(
                true_heading_deg + self.spec.noise_std_deg * self.rng.normal(),
            ),
        }
    }
}

#[derive(Clone, Debug)]
pub struct Fluorometer {
    spec: FluorometerSpec,
    pub(crate) schedule: Schedule,
    rng: Rng,
    state: f64,
    last: Nanos,
}

impl Fluorometer {
    pub fn new(spec: FluorometerSpec, hz: f64, seed: u64) -> Fluorometer {
        Fluorometer {
            spec,
            schedule: Schedule::from_hz(hz),
            rng: Rng::new(seed, Stream::Fluorometer),
            state: 0.0,
            last: Nanos::ZERO,
        }
    }

    /// Reading at `t` of a sensor seeing the true concentration `c` (held
    /// since the previous sample).
    pub fn sample(&mut self, t: Nanos, c: f64) -> FluorometerReading {
        let dt = t.saturating_sub(self.last).as_secs_f64();
        self.last = t;
        let tau = self.spec.lag_tau_s;
        if tau > 0.0 {
            self.state += (c - self.state) * (1.0 - (-dt / tau).exp());
        } else {
            // Without a lag the reading is the concentration itself
            // (`state + (c - state)` can be an ulp off).
            self.state = c;
        }
        FluorometerReading {
            t,
            concentration: self.state + self.spec.noise_std * self.rng.normal(),
        }
    }
}

#[derive(Clone, Debug)]
pub struct FlowSensor {
    spec: FlowSensorSpec,
    pub(crate) schedule: Schedule,
    rng: Rng,
}

impl FlowSensor {
    pub fn new(spec: FlowSensorSpec, hz: f64, seed: u64) -> FlowSensor {
        FlowSensor {
            spec,
            schedule: Schedule::from_hz(hz),
            rng: Rng::new(seed, Stream::FlowSensor),
        }
    }

    pub fn sample(&mut self, t: Nanos, current: Velocity) -> FlowReading {
        let s = self.spec.noise_std_mps;
        FlowReading {
            t,
            east_mps: current.east_mps + s * self.rng.normal(),
            north_mps: current.north_mps + s * self.rng.normal(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_fires_once_per_period_and_drops_missed_slots() {
        let mut s = Schedule::from_hz(5.0);
        let fired: Vec<u64> = (0..=20)
            .map(|k| Nanos::from_millis(100 * k))
            .filter(|&t| s.due(t))
            .map(|t| t.0 / 1_000_000)
            .collect();
        assert_eq!(
            fired,
            vec![200, 400, 600, 800, 1000, 1200, 1400, 1600, 1800, 2000]
        );
        let mut s = Schedule::from_hz(10.0);
        assert!(!s.due(Nanos::from_millis(0)));
        assert!(s.due(Nanos::from_millis(550)));
        assert!(!s.due(Nanos::from_millis(560)));
        assert!(s.due(Nanos::from_millis(600)));
    }
}
