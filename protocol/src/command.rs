//! What the planner asks of the vehicle.

/// Heading and speed setpoint for the vehicle's autopilot.
///
/// `heading_deg` is a compass heading (clockwise from north) in `[0, 360)`;
/// `speed_mps` is the commanded speed through the water. Every command the
/// planner emits is finite and inside the configured envelope.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Command {
    pub heading_deg: f64,
    pub speed_mps: f64,
}
