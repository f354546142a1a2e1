//! Instruments through the world: rates, sample times, lag, noise levels.

mod common;

use cpt_protocol::{Command, Nanos};
use cpt_simulator::instruments::{Fluorometer, NavSensor};
use cpt_simulator::scenario::{FluorometerSpec, NavModel, NavSpec};
use cpt_simulator::{Readings, World};

fn collect(w: &mut World, secs: f64, cmd: &Command) -> Vec<Readings> {
    let n = (secs / w.dt().as_secs_f64()).round() as usize;
    (0..n).map(|_| w.step(cmd)).collect()
}

#[test]
fn each_instrument_reports_at_its_own_rate_stamped_with_the_sample_time() {
    let m = common::mission();
    let mut s = common::base();
    s.plume.spinup_s = Some(0.0);
    let mut w = World::new(&m, &s, 1).unwrap();
    assert_eq!(w.dt(), Nanos::from_millis(100));
    let cmd = Command {
        heading_deg: 90.0,
        speed_mps: 1.5,
        altitude_m: None,
    };
    let r = collect(&mut w, 100.0, &cmd);
    let count = |f: &dyn Fn(&Readings) -> Option<Nanos>| {
        let ts: Vec<Nanos> = r.iter().filter_map(f).collect();
        assert!(ts.windows(2).all(|p| p[0] < p[1]), "times go forward");
        ts.len()
    };
    assert_eq!(count(&|r| r.nav.map(|x| x.t)), 500);
    assert_eq!(count(&|r| r.heading.map(|x| x.t)), 1000);
    assert_eq!(count(&|r| r.fluorometer.map(|x| x.t)), 500);
    assert_eq!(count(&|r| r.flow.map(|x| x.t)), 100);
    // Stamped with the world time of the step that took them.
    let mut w2 = World::new(&m, &s, 1).unwrap();
    for _ in 0..50 {
        let got = w2.step(&cmd);
        if let Some(f) = got.flow {
            assert_eq!(f.t, w2.time());
        }
    }
}

#[test]
fn a_fast_instrument_shortens_the_physics_step() {
    let mut m = common::mission();
    m.rates.heading_hz = 50.0;
    let mut s = common::base();
    s.plume.spinup_s = Some(0.0);
    let mut w = World::new(&m, &s, 1).unwrap();
    assert_eq!(w.dt(), Nanos::from_millis(20));
    let r = collect(&mut w, 10.0, &Command::default());
    assert_eq!(r.iter().filter(|r| r.heading.is_some()).count(), 500);
}

#[test]
fn heading_and_flow_noise_have_the_configured_std_around_the_truth() {
    let m = common::mission();
    let mut s = common::base();
    s.plume.spinup_s = Some(0.0);
    s.instruments.heading.noise_std_deg = 2.0;
    s.instruments.flow.noise_std_mps = 0.01;
    let mut w = World::new(&m, &s, 4).unwrap();
    let cmd = Command {
        heading_deg: 270.0,
        speed_mps: 1.5,
        altitude_m: None,
    };
    collect(&mut w, 30.0, &cmd);
    let (mut dh, mut de) = (Vec::new(), Vec::new());
    for _ in 0..20_000 {
        let r = w.step(&cmd);
        let v = w.vehicle();
        if let Some(h) = r.heading {
            dh.push(cpt_protocol::angle::diff_deg(h.heading_deg, v.heading_deg));
        }
        if let Some(f) = r.flow {
            let truth = w.true_flow_at(v.x_m, v.y_m);
            de.push(f.east_mps - truth.east_mps);
        }
        if v.x_m < -140.0 {
            break;
        }
    }
    let (mh, sh) = common::mean_std(&dh);
    assert!(dh.len() > 500);
    assert!(
        mh.abs() < 0.3 && (sh / 2.0 - 1.0).abs() < 0.1,
        "heading {mh} ± {sh}"
    );
    let (me, se) = common::mean_std(&de);
    assert!(
        me.abs() < 0.005 && (se / 0.01 - 1.0).abs() < 0.3,
        "flow {me} ± {se}"
    );
}

#[test]
fn the_fix_carries_the_altitude_with_its_own_noise_and_the_positions_of_a_fix_without() {
    let spec = NavSpec {
        altitude_noise_std_m: 0.05,
        ..NavSpec::default()
    };
    let quiet = NavSpec {
        altitude_noise_std_m: 0.0,
        ..spec
    };
    let (mut nav, mut exact) = (NavSensor::new(spec, 1.0, 2), NavSensor::new(quiet, 1.0, 2));
    let mut e = Vec::new();
    for k in 1..=4000 {
        let (a, b) = (
            nav.sample(Nanos::from_secs(k), 3.0, 4.0, 1.8),
            exact.sample(Nanos::from_secs(k), 3.0, 4.0, 1.8),
        );
        // The altimeter draws from its own stream: the positions are
        // those of the sensor without altitude noise.
        assert_eq!((a.x_m, a.y_m), (b.x_m, b.y_m));
        assert_eq!(b.altitude_m, 1.8);
        e.push(a.altitude_m - 1.8);
    }
    let (m, s) = common::mean_std(&e);
    assert!(
        m.abs() < 0.005 && (s / 0.05 - 1.0).abs() < 0.05,
        "{m} ± {s}"
    );
}

#[test]
fn nav_fix_noise_and_drift_grow_as_configured() {
    // Fix noise alone.
    let spec = NavSpec {
        drift_m_per_sqrt_s: 0.0,
        fix_noise_std_m: 1.5,
        ..NavSpec::default()
    };
    let mut nav = NavSensor::new(spec, 1.0, 2);
    let e: Vec<f64> = (1..=4000)
        .map(|k| nav.sample(Nanos::from_secs(k), 10.0, 0.0, 2.0).x_m - 10.0)
        .collect();
    let (m, s) = common::mean_std(&e);
    assert!(m.abs() < 0.1 && (s / 1.5 - 1.0).abs() < 0.05, "{m} ± {s}");
    // Drift alone: per-axis variance drift² · t across independent sensors.
    let spec = NavSpec {
        drift_m_per_sqrt_s: 0.1,
        fix_noise_std_m: 0.0,
        ..NavSpec::default()
    };
    let ends: Vec<f64> = (0..400)
        .map(|seed| {
            let mut nav = NavSensor::new(spec, 1.0, seed);
            let mut last = 0.0;
            for k in 1..=900 {
                last = nav.sample(Nanos::from_secs(k), 0.0, 0.0, 2.0).y_m;
            }
            last
        })
        .collect();
    let (_, s) = common::mean_std(&ends);
    let want = 0.1 * 900f64.sqrt();
    assert!(
        (s / want - 1.0).abs() < 0.12,
        "drift std {s:.2} m after 900 s, want {want:.2}"
    );
}

#[test]
fn lbl_bias_stays_bounded_with_its_std_and_decorrelates_over_its_time_constant() {
    let spec = NavSpec {
        model: NavModel::Lbl,
        fix_noise_std_m: 0.0,
        bias_std_m: 3.0,
        bias_tau_s: 600.0,
        ..NavSpec::default()
    };
    // Across sensors, at the start and after 10 time constants: the same
    // stationary std (a random walk would have grown by sqrt(6000 / 1)).
    let mut at0 = Vec::new();
    let mut at_end = Vec::new();
    let mut lag_products = Vec::new();
    for seed in 0..600 {
        let mut nav = NavSensor::new(spec, 1.0, seed);
        let first = nav.sample(Nanos::from_secs(1), 0.0, 0.0, 2.0).x_m;
        at0.push(first);
        let mut at_tau = 0.0;
        let mut last = 0.0;
        for k in 2..=6000 {
            last = nav.sample(Nanos::from_secs(k), 0.0, 0.0, 2.0).x_m;
            if k == 601 {
                at_tau = last;
            }
        }
        at_end.push(last);
        lag_products.push(first * at_tau);
    }
    let (_, s0) = common::mean_std(&at0);
    let (_, s1) = common::mean_std(&at_end);
    assert!((s0 / 3.0 - 1.0).abs() < 0.1, "bias std at start {s0:.2}");
    assert!(
        (s1 / 3.0 - 1.0).abs() < 0.1,
        "bias std after 6000 s {s1:.2}"
    );
    // Autocorrelation after one time constant: exp(-1) = 0.37.
    let (rho, _) = common::mean_std(&lag_products);
    let rho = rho / 9.0;
    assert!(
        (rho - (-1f64).exp()).abs() < 0.1,
        "autocorrelation at tau {rho:.2}"
    );
}

#[test]
fn fluorometer_lags_a_step_with_its_time_constant_and_has_a_noise_floor() {
    let spec = FluorometerSpec {
        lag_tau_s: 0.5,
        noise_std: 0.0,
    };
    let mut f = Fluorometer::new(spec, 5.0, 1);
    let mut out = Vec::new();
    for k in 1..=10 {
        out.push(f.sample(Nanos::from_millis(200 * k), 1.0).concentration);
    }
    // After 0.6 s of a unit step: 1 - exp(-0.6 / 0.5).
    let want = 1.0 - (-1.2f64).exp();
    assert!((out[2] - want).abs() < 1e-12, "{} vs {want}", out[2]);
    assert!(out.windows(2).all(|p| p[1] > p[0]) && out[9] > 0.98);
    let spec = FluorometerSpec {
        lag_tau_s: 0.0,
        noise_std: 0.05,
    };
    let mut f = Fluorometer::new(spec, 5.0, 1);
    let z: Vec<f64> = (1..=5000)
        .map(|k| f.sample(Nanos::from_millis(200 * k), 0.0).concentration)
        .collect();
    let (m, s) = common::mean_std(&z);
    assert!(
        m.abs() < 0.005 && (s / 0.05 - 1.0).abs() < 0.05,
        "{m} ± {s}"
    );
}

#[test]
fn the_fluorometer_reads_the_plume_at_the_vehicle() {
    let m = common::mission();
    let mut s = common::base();
    s.plume.spinup_s = Some(1500.0);
    s.instruments.fluorometer.lag_tau_s = 0.0;
    s.instruments.fluorometer.noise_std = 0.0;
    // Park the vehicle 40 m downflow of the source, at 2 m.
    let (ue, un) = cpt_protocol::angle::unit_of_compass_deg(135.0);
    s.start = Some(cpt_simulator::scenario::StartSpec {
        x_m: -90.0 + 40.0 * ue,
        y_m: 30.0 + 40.0 * un,
        heading_deg: None,
    });
    s.flow.mean_speed_mps = 0.05;
    let mut w = World::new(&m, &s, 9).unwrap();
    let mut seen = 0.0;
    for _ in 0..3000 {
        let before = w.vehicle();
        let r = w.step(&Command::default());
        if let Some(f) = r.fluorometer {
            let v = w.vehicle();
            let truth = w.concentration_at(v.x_m, v.y_m, v.altitude_m);
            assert_eq!(f.concentration, truth);
            seen += truth;
        }
        let _ = before;
    }
    assert!(seen > 0.0, "the parked vehicle never saw dye");
}
