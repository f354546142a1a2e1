//! Vehicle kinematics: turn radius U / r_max, drift with the current,
//! first-order speed, altitude bias, and commands it ignores.

use cpt_protocol::Command;
use cpt_simulator::flow::Velocity;
use cpt_simulator::scenario::AltitudeBias;
use cpt_simulator::vehicle::{Vehicle, VehicleParams};

const DT: f64 = 0.1;

fn params() -> VehicleParams {
    VehicleParams {
        speed_tau_s: 2.0,
        yaw_tau_s: 1.0,
        max_turn_rate_dps: 5.0,
        max_speed_mps: 2.5,
        altitude_m: 2.0,
        altitude_tau_s: 4.0,
        max_vertical_speed_mps: 0.25,
        altitude_bias: None,
    }
}

#[test]
fn a_requested_altitude_is_reached_at_the_vertical_speed_limit_and_released_by_none() {
    let mut v = Vehicle::new(params(), 0.0, 0.0, 0.0, DT);
    let at = |h: Option<f64>| Command {
        heading_deg: 0.0,
        speed_mps: 1.5,
        altitude_m: h,
    };
    // 2 m -> 0.5 m: rate-limited at 0.25 m/s while the first-order
    // response would be faster (more than 1 m off with tau 4 s).
    let mut track = Vec::new();
    for _ in 0..300 {
        v.step(&at(Some(0.5)), STILL);
        track.push(v.altitude_m());
    }
    let rate = (track[0] - track[10]) / (10.0 * DT);
    assert!((rate - 0.25).abs() < 1e-9, "descent {rate} m/s");
    assert!(track.windows(2).all(|w| w[1] <= w[0] && w[1] >= 0.5));
    assert!((v.altitude_m() - 0.5).abs() < 1e-3, "{}", v.altitude_m());
    // A bad request holds the last good one; None returns to the vehicle's
    // own altitude.
    for _ in 0..50 {
        v.step(&at(Some(f64::NAN)), STILL);
        v.step(&at(Some(-1.0)), STILL);
    }
    assert!((v.altitude_m() - 0.5).abs() < 1e-3, "{}", v.altitude_m());
    for _ in 0..300 {
        v.step(&at(None), STILL);
    }
    assert!((v.altitude_m() - 2.0).abs() < 1e-3, "{}", v.altitude_m());
}

const STILL: Velocity = Velocity {
    east_mps: 0.0,
    north_mps: 0.0,
};

#[test]
fn a_saturated_turn_has_radius_speed_over_max_turn_rate() {
    let mut v = Vehicle::new(params(), 0.0, 0.0, 0.0, DT);
    let cruise = |h: f64| Command {
        heading_deg: h,
        speed_mps: 1.5,
        altitude_m: None,
    };
    for _ in 0..300 {
        v.step(&cruise(0.0), STILL);
    }
    // Keep asking for 90 deg more than we have: the rate limit binds.
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for _ in 0..(360.0 / 5.0 / DT) as usize {
        let h = v.truth().heading_deg + 90.0;
        v.step(&cruise(h), STILL);
        xs.push(v.truth().x_m);
        ys.push(v.truth().y_m);
    }
    let cx = xs.iter().sum::<f64>() / xs.len() as f64;
    let cy = ys.iter().sum::<f64>() / ys.len() as f64;
    let r = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - cx).hypot(y - cy))
        .sum::<f64>()
        / xs.len() as f64;
    let want = 1.5 / 5f64.to_radians();
    assert!(
        (r / want - 1.0).abs() < 0.02,
        "radius {r:.2} m, want {want:.2} m"
    );
}

#[test]
fn heading_settles_with_the_yaw_time_constant_for_small_steps() {
    let mut v = Vehicle::new(params(), 0.0, 0.0, 0.0, DT);
    let cmd = Command {
        heading_deg: 4.0,
        speed_mps: 1.0,
        altitude_m: None,
    };
    // 4 deg / 1 s is under the 5 deg/s limit: a pure first-order response.
    for _ in 0..10 {
        v.step(&cmd, STILL);
    }
    let h = v.truth().heading_deg;
    let want = 4.0 * (1.0 - (-1.0f64).exp());
    assert!(
        (h - want).abs() < 0.01,
        "after 1 s: {h:.3} deg, want {want:.3}"
    );
}

#[test]
fn at_rest_the_vehicle_drifts_with_the_current() {
    let mut v = Vehicle::new(params(), 10.0, 20.0, 90.0, DT);
    let current = Velocity {
        east_mps: 0.05,
        north_mps: -0.02,
    };
    for _ in 0..1000 {
        v.step(&Command::default(), current);
    }
    let t = v.truth();
    assert!(
        (t.x_m - 15.0).abs() < 1e-9 && (t.y_m - 18.0).abs() < 1e-9,
        "{t:?}"
    );
    assert!((t.ground.east_mps - 0.05).abs() < 1e-12);
}

#[test]
fn ground_velocity_is_water_velocity_plus_current() {
    let mut v = Vehicle::new(params(), 0.0, 0.0, 90.0, DT);
    let current = Velocity {
        east_mps: 0.0,
        north_mps: 0.1,
    };
    let east = Command {
        heading_deg: 90.0,
        speed_mps: 1.5,
        altitude_m: None,
    };
    for _ in 0..600 {
        v.step(&east, current);
    }
    let t = v.truth();
    assert!((t.speed_mps - 1.5).abs() < 1e-6);
    assert!((t.ground.east_mps - 1.5).abs() < 1e-6 && (t.ground.north_mps - 0.1).abs() < 1e-9);
    // Speed followed a first-order response with tau 2 s.
    let mut v = Vehicle::new(params(), 0.0, 0.0, 90.0, DT);
    for _ in 0..20 {
        v.step(&east, STILL);
    }
    let want = 1.5 * (1.0 - (-1.0f64).exp());
    assert!((v.truth().speed_mps - want).abs() < 1e-9);
}

#[test]
fn non_finite_commands_are_ignored_and_speed_is_clamped() {
    let mut v = Vehicle::new(params(), 0.0, 0.0, 0.0, DT);
    let go = Command {
        heading_deg: 0.0,
        speed_mps: 9.0,
        altitude_m: None,
    };
    for _ in 0..300 {
        v.step(&go, STILL);
    }
    assert!(
        (v.truth().speed_mps - 2.5).abs() < 1e-6,
        "clamped to max speed"
    );
    let bad = Command {
        heading_deg: f64::NAN,
        speed_mps: f64::INFINITY,
        altitude_m: None,
    };
    for _ in 0..100 {
        v.step(&bad, STILL);
    }
    let t = v.truth();
    assert!(t.x_m.is_finite() && t.y_m.is_finite());
    assert!(
        (t.speed_mps - 2.5).abs() < 1e-6 && t.heading_deg.abs() < 1e-9,
        "{t:?}"
    );
}

#[test]
fn altitude_rises_offshore_and_drops_onshore_over_a_slope() {
    let mut p = params();
    p.altitude_bias = Some(AltitudeBias {
        offshore_dir_deg: 180.0,
        bottom_slope: 0.05,
        lag_s: 10.0,
    });
    let run = |heading: f64| {
        let mut v = Vehicle::new(p, 0.0, 0.0, heading, DT);
        let cmd = Command {
            heading_deg: heading,
            speed_mps: 1.5,
            altitude_m: None,
        };
        for _ in 0..1200 {
            v.step(&cmd, STILL);
        }
        v.altitude_m()
    };
    let off = run(180.0);
    let on = run(0.0);
    // Steady error lag * slope * speed = 10 * 0.05 * 1.5 = 0.75 m.
    assert!((off - 2.75).abs() < 0.01, "offshore altitude {off}");
    assert!((on - 1.25).abs() < 0.01, "onshore altitude {on}");
    assert!(
        (run(90.0) - 2.0).abs() < 1e-9,
        "along-shore keeps the altitude"
    );
}
