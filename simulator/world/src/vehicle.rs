//! REMUS-100 class kinematics.
//!
//! Contract:
//! * Speed follows the command with a first-order response; heading follows
//!   it with a first-order response (yaw time constant about 1 s) whose rate
//!   is limited to `max_turn_rate`, so a saturated turn has radius U / r_max.
//! * Ground velocity = own water velocity + the local current it is given.
//! * A non-finite command field is ignored (the last valid one is held);
//!   speed is clamped to `[0, max_speed]`. No allocation, no clock.
//! * Altitude: the vehicle holds `altitude_m` (its own mission altitude)
//!   until a command asks for another; it follows a new setpoint with a
//!   first-order response, its vertical speed limited to
//!   `max_vertical_speed_mps`. A non-finite or negative request is ignored
//!   (the last valid one held); `None` returns to the vehicle's own.
//! * Optional altitude bias over a sloping bottom (paper section IV): the
//!   altitude error approaches `lag · d(depth)/dt`, positive when the water
//!   under the vehicle deepens.

use std::f64::consts::{PI, TAU};

use cpt_protocol::angle::unit_of_compass_deg;
use cpt_protocol::Command;

use crate::flow::Velocity;
use crate::scenario::AltitudeBias;

/// Fixed parameters of the kinematic model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleParams {
    pub speed_tau_s: f64,
    pub yaw_tau_s: f64,
    pub max_turn_rate_dps: f64,
    pub max_speed_mps: f64,
    /// The vehicle's own altitude above the bed (held without a request).
    pub altitude_m: f64,
    pub altitude_tau_s: f64,
    pub max_vertical_speed_mps: f64,
    pub altitude_bias: Option<AltitudeBias>,
}

/// True vehicle state (evaluator only).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleTruth {
    pub x_m: f64,
    pub y_m: f64,
    /// Compass heading through the water.
    pub heading_deg: f64,
    pub speed_mps: f64,
    pub altitude_m: f64,
    /// Ground velocity (water velocity + current).
    pub ground: Velocity,
}

#[derive(Clone, Debug)]
pub struct Vehicle {
    p: VehicleParams,
    dt: f64,
    speed_alpha: f64,
    yaw_alpha: f64,
    alt_alpha: f64,
    hold_alpha: f64,
    max_dz: f64,
    max_dpsi: f64,
    x: f64,
    y: f64,
    /// Compass heading, radians in [0, 2π).
    psi: f64,
    speed: f64,
    /// Altitude the controller holds (before the bias).
    alt: f64,
    alt_err: f64,
    ground: Velocity,
    cmd: Command,
}

fn alpha(dt: f64, tau: f64) -> f64 {
    if tau > 0.0 {
        1.0 - (-dt / tau).exp()
    } else {
        1.0
    }
}

fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

impl Vehicle {
    /// At rest at `(x, y)` heading `heading_deg`, stepped every `dt_s`.
    pub fn new(p: VehicleParams, x: f64, y: f64, heading_deg: f64, dt_s: f64) -> Vehicle {
        let psi = heading_deg.to_radians().rem_euclid(TAU);
        Vehicle {
            p,
            dt: dt_s,
            speed_alpha: alpha(dt_s, p.speed_tau_s),
            yaw_alpha: alpha(dt_s, p.yaw_tau_s),
            alt_alpha: p.altitude_bias.map_or(1.0, |b| alpha(dt_s, b.lag_s)),
            hold_alpha: alpha(dt_s, p.altitude_tau_s),
            max_dz: p.max_vertical_speed_mps * dt_s,
            max_dpsi: p.max_turn_rate_dps.to_radians() * dt_s,
            x,
            y,
            psi,
            speed: 0.0,
            alt: p.altitude_m,
            alt_err: 0.0,
            ground: Velocity::default(),
            cmd: Command {
                heading_deg,
                speed_mps: 0.0,
                altitude_m: None,
            },
        }
    }

    pub fn params(&self) -> &VehicleParams {
        &self.p
    }

    /// Advance one step under `cmd` in the local `current`.
    pub fn step(&mut self, cmd: &Command, current: Velocity) {
        if cmd.heading_deg.is_finite() {
            self.cmd.heading_deg = cmd.heading_deg;
        }
        if cmd.speed_mps.is_finite() {
            self.cmd.speed_mps = cmd.speed_mps.clamp(0.0, self.p.max_speed_mps);
        }
        match cmd.altitude_m {
            Some(h) if h.is_finite() && h >= 0.0 => self.cmd.altitude_m = Some(h),
            Some(_) => {}
            None => self.cmd.altitude_m = None,
        }
        let setpoint = self.cmd.altitude_m.unwrap_or(self.p.altitude_m);
        self.alt += ((setpoint - self.alt) * self.hold_alpha).clamp(-self.max_dz, self.max_dz);
        let target = self.cmd.heading_deg.to_radians();
        let err = wrap_pi(target - self.psi);
        let dpsi = (err * self.yaw_alpha).clamp(-self.max_dpsi, self.max_dpsi);
        self.psi = (self.psi + dpsi).rem_euclid(TAU);
        self.speed += (self.cmd.speed_mps - self.speed) * self.speed_alpha;
        let (s, c) = self.psi.sin_cos();
        self.ground = Velocity {
            east_mps: self.speed * s + current.east_mps,
            north_mps: self.speed * c + current.north_mps,
        };
        self.x += self.ground.east_mps * self.dt;
        self.y += self.ground.north_mps * self.dt;
        if let Some(b) = &self.p.altitude_bias {
            let (oe, on) = unit_of_compass_deg(b.offshore_dir_deg);
            let depth_rate =
                b.bottom_slope * (self.ground.east_mps * oe + self.ground.north_mps * on);
            self.alt_err += (b.lag_s * depth_rate - self.alt_err) * self.alt_alpha;
        }
    }

    pub fn truth(&self) -> VehicleTruth {
        VehicleTruth {
            x_m: self.x,
            y_m: self.y,
            heading_deg: cpt_protocol::angle::wrap_deg_360(self.psi.to_degrees()),
            speed_mps: self.speed,
            altitude_m: self.altitude_m(),
            ground: self.ground,
        }
    }

    pub fn position(&self) -> (f64, f64) {
        (self.x, self.y)
    }

    pub fn heading_rad(&self) -> f64 {
        self.psi
    }

    /// Height of the fluorometer above the bed.
    pub fn altitude_m(&self) -> f64 {
        (self.alt + self.alt_err).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_pi_takes_the_short_way() {
        for (a, want) in [
            (0.1, 0.1),
            (3.5, 3.5 - TAU),
            (-3.5, TAU - 3.5),
            (PI, PI),
            (-PI, PI),
        ] {
            assert!((wrap_pi(a) - want).abs() < 1e-12, "{a}");
        }
    }
}
