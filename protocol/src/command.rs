//! What the planner asks of the vehicle.

/// Heading, speed and (optionally) altitude setpoint for the vehicle's
/// autopilot.
///
/// `heading_deg` is a compass heading (clockwise from north) in `[0, 360)`;
/// `speed_mps` is the commanded speed through the water. Every command the
/// planner emits is finite and inside the configured envelope.
/// `altitude_m` is an altitude above the bed to hold, never below the
/// mission's `verify.min_altitude_m`; `None` leaves the vertical to the
/// vehicle (its own mission altitude, or `interface.frontseat.vertical`).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Command {
    pub heading_deg: f64,
    pub speed_mps: f64,
    pub altitude_m: Option<f64>,
}
