//! Several sources share the water: each releases its own filaments from
//! its own position, the concentrations add, and a further source leaves
//! the first one's plume as it was.

mod common;

use cpt_protocol::Command;
use cpt_simulator::scenario::SourceSpec;
use cpt_simulator::{Scenario, World};

const CRUISE: Command = Command {
    heading_deg: 250.0,
    speed_mps: 1.5,
    altitude_m: None,
};

fn with_second(ratio: Option<f64>) -> Scenario {
    let mut s = common::base();
    s.plume.more_sources = vec![SourceSpec {
        x_m: 20.0,
        y_m: 0.0,
        altitude_m: None,
        release_ratio: ratio,
    }];
    s
}

fn world(s: &Scenario) -> World {
    let mut w = World::new(&common::mission(), s, 7).unwrap();
    for _ in 0..3000 {
        w.step(&CRUISE);
    }
    w
}

/// Points along both plumes' axes (flow toward 135 deg) and across them.
fn probes() -> Vec<(f64, f64)> {
    let mut p = Vec::new();
    for along in [5.0, 15.0, 30.0, 60.0] {
        for across in [-6.0, -2.0, 0.0, 2.0, 6.0] {
            let (dx, dy) = (
                std::f64::consts::FRAC_1_SQRT_2,
                -std::f64::consts::FRAC_1_SQRT_2,
            );
            for (sx, sy) in [(-90.0, 30.0), (20.0, 0.0)] {
                p.push((sx + along * dx - across * dy, sy + along * dy + across * dx));
            }
        }
    }
    p
}

#[test]
fn a_second_source_leaves_the_first_plume_bit_for_bit_and_the_concentrations_add() {
    let one = world(&common::base());
    let two = world(&with_second(None));
    assert_eq!(one.plumes().len(), 1);
    assert_eq!(two.plumes().len(), 2);
    assert_eq!(two.sources().len(), 2);
    let bits = |w: &World, k: usize| -> Vec<u64> {
        w.plumes()[k]
            .filaments()
            .iter()
            .flat_map(|f| [f.x_m, f.y_m, f.z_m, f.birth_s])
            .map(f64::to_bits)
            .collect()
    };
    assert_eq!(bits(&one, 0), bits(&two, 0), "the first plume changed");
    assert_ne!(
        bits(&two, 0),
        bits(&two, 1),
        "the second plume repeats the first"
    );
    let mut downflow_of_second = 0.0;
    for (x, y) in probes() {
        for h in [0.5, 1.75] {
            let sum =
                two.plumes()[0].concentration(x, y, h) + two.plumes()[1].concentration(x, y, h);
            assert_eq!(
                two.concentration_at(x, y, h),
                sum,
                "at ({x:.1}, {y:.1}, {h})"
            );
            assert_eq!(
                two.plumes()[0].concentration(x, y, h),
                one.concentration_at(x, y, h)
            );
            if x > 0.0 {
                downflow_of_second += two.plumes()[1].concentration(x, y, h);
            }
        }
    }
    assert!(
        downflow_of_second > 0.0,
        "no dye downflow of the second source"
    );
}

#[test]
fn the_second_source_releases_from_its_own_position() {
    let two = world(&with_second(None));
    let p = &two.plumes()[1];
    let t = p.time_s();
    // The youngest filaments are still at the source.
    let young: Vec<_> = p
        .filaments()
        .iter()
        .filter(|f| t - f.birth_s < 20.0)
        .collect();
    assert!(young.len() > 3, "{} young filaments", young.len());
    for f in &young {
        let d = (f.x_m - 20.0).hypot(f.y_m);
        assert!(d < 8.0, "a young filament {d:.1} m from its source");
    }
}

#[test]
fn a_release_ratio_scales_that_source_s_concentration_and_nothing_else() {
    let full = world(&with_second(None));
    let half = world(&with_second(Some(0.5)));
    let mut compared = 0;
    for (x, y) in probes() {
        let (a, b) = (
            full.plumes()[1].concentration(x, y, 0.5),
            half.plumes()[1].concentration(x, y, 0.5),
        );
        assert!(
            (b - 0.5 * a).abs() <= 1e-12 * a.abs(),
            "({x:.1}, {y:.1}): {b} vs half of {a}"
        );
        compared += usize::from(a > 0.0);
        assert_eq!(
            full.plumes()[0].concentration(x, y, 0.5),
            half.plumes()[0].concentration(x, y, 0.5)
        );
    }
    assert!(compared > 5, "only {compared} probes saw dye");
}
