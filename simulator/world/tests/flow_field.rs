//! Flow field: mean flow, meander amplitude independent of the step,
//! bounded interior, tide rotation.

mod common;

use cpt_simulator::flow::{CornerNoise, FlowField};
use cpt_simulator::rng::{Rng, Stream};
use cpt_simulator::scenario::Meander;

fn corner_std(h: f64, seconds: f64) -> f64 {
    let mut rng = Rng::new(5, Stream::FlowNoise);
    let mut n = CornerNoise::new(0.02, 60.0, 0.5, &mut rng);
    let steps = (seconds / h) as usize;
    let (mut s2, mut k) = (0.0, 0usize);
    for i in 0..steps {
        n.advance(h, &mut rng);
        // Sample every 10 s of simulated time whatever the step.
        if (i + 1) % ((10.0 / h) as usize).max(1) == 0 {
            for c in 0..8 {
                s2 += n.value(c) * n.value(c);
                k += 1;
            }
        }
    }
    (s2 / k as f64).sqrt()
}

#[test]
fn meander_std_matches_g_sqrt_omega_over_4_zeta_at_any_step() {
    let mut rng = Rng::new(1, Stream::FlowNoise);
    let n = CornerNoise::new(0.02, 60.0, 0.5, &mut rng);
    assert!((n.stationary_std() - 0.02).abs() < 1e-12);
    let fine = corner_std(0.5, 60_000.0);
    let coarse = corner_std(5.0, 60_000.0);
    for (h, s) in [(0.5, fine), (5.0, coarse)] {
        assert!(
            (s / 0.02 - 1.0).abs() < 0.06,
            "step {h} s: std {s:.4} m/s, want 0.02"
        );
    }
    assert!((fine / coarse - 1.0).abs() < 0.08, "{fine} vs {coarse}");
}

#[test]
fn without_meander_the_field_is_the_mean_flow_everywhere() {
    let m = common::mission();
    let s = common::base();
    let mut f = FlowField::new(&m.oparea, &s.flow, 1.0, 0.0, 1);
    for _ in 0..100 {
        f.advance();
    }
    let want = f.mean_velocity_at(f.time_s());
    assert!((want.direction_deg() - 135.0).abs() < 1e-9);
    assert!((want.speed_mps() - 0.05).abs() < 1e-12);
    for (x, y) in [(0.0, 0.0), (-149.0, 49.0), (170.0, -80.0), (1e4, -1e4)] {
        let v = f.velocity_at(x, y);
        assert!((v.east_mps - want.east_mps).abs() < 1e-12, "{x},{y}: {v:?}");
        assert!(
            (v.north_mps - want.north_mps).abs() < 1e-12,
            "{x},{y}: {v:?}"
        );
    }
}

#[test]
fn with_meander_the_interior_averages_to_the_mean_and_stays_bounded() {
    let m = common::mission();
    let mut s = common::base();
    s.flow.meander = Some(Meander {
        corner_std_fraction: Some(0.5),
        corner_std_mps: None,
        period_s: 120.0,
        damping: 0.5,
    });
    // A coarse grid keeps 40 000 steps cheap in a debug build.
    s.flow.grid_spacing_m = 40.0;
    let mut f = FlowField::new(&m.oparea, &s.flow, 1.0, 0.0, 2);
    let (mut se, mut sn, mut k) = (0.0, 0.0, 0usize);
    let mut max_speed: f64 = 0.0;
    let mut varies = false;
    for i in 0..40_000 {
        f.advance();
        if i % 10 == 0 {
            let v = f.velocity_at(0.0, 0.0);
            se += v.east_mps;
            sn += v.north_mps;
            k += 1;
            max_speed = max_speed.max(v.speed_mps());
            varies |= (v.speed_mps() - 0.05).abs() > 0.005;
        }
    }
    let (me, mn) = (se / k as f64, sn / k as f64);
    let want = f.mean_velocity_at(0.0);
    assert!(varies, "meander did not move the interior flow");
    assert!((me - want.east_mps).abs() < 0.004, "mean east {me}");
    assert!((mn - want.north_mps).abs() < 0.004, "mean north {mn}");
    assert!(max_speed < 0.05 + 10.0 * 0.025, "unstable: {max_speed} m/s");
}

#[test]
fn tide_rotates_the_mean_direction_at_the_configured_rate() {
    let m = common::mission();
    let mut s = common::base();
    s.flow.tide_rotation_dph = Some(30.0);
    let f = FlowField::new(&m.oparea, &s.flow, 1.0, 0.0, 1);
    assert!((f.mean_direction_deg_at(0.0) - 135.0).abs() < 1e-9);
    assert!((f.mean_direction_deg_at(3600.0) - 165.0).abs() < 1e-9);
    assert!((f.mean_direction_deg_at(-7200.0) - 75.0).abs() < 1e-9);
}

#[test]
fn substeps_keep_a_fine_grid_stable() {
    let m = common::mission();
    let mut s = common::base();
    s.flow.grid_spacing_m = 3.0;
    s.flow.diffusivity_m2ps = 10.0;
    s.flow.meander = Some(Meander {
        corner_std_fraction: None,
        corner_std_mps: Some(0.05),
        period_s: 60.0,
        damping: 0.2,
    });
    let mut f = FlowField::new(&m.oparea, &s.flow, 2.0, 0.0, 3);
    assert!(f.substeps() >= 8, "{} substeps", f.substeps());
    for _ in 0..50 {
        f.advance();
    }
    let v = f.velocity_at(3.0, -7.0);
    assert!(v.speed_mps().is_finite() && v.speed_mps() < 1.0, "{v:?}");
}
