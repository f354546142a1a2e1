//! Plume physics: spread, advection, step-size independence, the bottom
//! source's downflow bias, the bucket grid, the cap, and the default
//! scenario's detectability.
//!
//! Dispersion term: each step adds σ_v·sqrt(dt)·N(0, I), so after a travel
//! time t each crossflow coordinate has variance n·σ_v²·dt = σ_v²·t
//! (diffusivity K = σ_v²/2, σ² = 2Kt), whatever the step. The time-averaged
//! concentration profile adds the filament's own R² = R0² + γt.

mod common;

use std::path::Path;

use cpt_protocol::angle::unit_of_compass_deg;
use cpt_protocol::config::MissionConfig;
use cpt_protocol::Command;
use cpt_simulator::flow::FlowField;
use cpt_simulator::plume::{self, Plume};
use cpt_simulator::{Scenario, World};

const SIGMA_V: f64 = 0.21;
const U: f64 = 0.05;

fn build(step_s: f64, edit: impl Fn(&mut Scenario)) -> (FlowField, Plume, Scenario) {
    let m = common::mission();
    let mut s = common::base();
    s.plume.step_s = step_s;
    edit(&mut s);
    let f = FlowField::new(&m.oparea, &s.flow, step_s, 0.0, 11);
    let p = Plume::new(&m.oparea, &s.flow, &s.plume, step_s, 0.0, 11);
    (f, p, s)
}

fn run(f: &mut FlowField, p: &mut Plume, secs: f64) {
    let n = (secs / p.step_s()).round() as usize;
    for _ in 0..n {
        p.step(f);
        f.advance();
    }
}

/// (mean of cross² / (σ_v² age), mean of along / age) over filaments older
/// than `min_age`.
fn spread_stats(p: &Plume, s: &Scenario, min_age: f64) -> (f64, f64, usize) {
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let f = p.filaments();
    let t = p.time_s();
    let (mut r, mut a, mut n) = (0.0, 0.0, 0usize);
    for fil in f.iter() {
        let age = t - fil.birth_s;
        if age < min_age {
            continue;
        }
        let dx = fil.x_m - s.plume.source_x_m;
        let dy = fil.y_m - s.plume.source_y_m;
        let cross = dx * un - dy * ue;
        let along = dx * ue + dy * un;
        r += cross * cross / (SIGMA_V * SIGMA_V * age);
        a += along / age;
        n += 1;
    }
    (r / n as f64, a / n as f64, n)
}

#[test]
fn crossflow_variance_grows_as_sigma_v_squared_t_at_any_step_and_advection_matches_the_flow() {
    for step in [0.5, 2.0] {
        let (mut f, mut p, s) = build(step, |s| s.plume.release_rate_hz = 1.5);
        run(&mut f, &mut p, 900.0);
        let (ratio, speed, n) = spread_stats(&p, &s, 100.0);
        assert!(n > 800, "{n} filaments");
        // chi-square(1) mean over n independent walks: std error sqrt(2/n).
        assert!(
            (ratio - 1.0).abs() < 4.0 * (2.0 / n as f64).sqrt(),
            "step {step}: <cross² / (σ_v² t)> = {ratio:.3} over {n}"
        );
        assert!(
            (speed - U).abs() < 0.002,
            "step {step}: along speed {speed:.4}"
        );
    }
}

#[test]
fn time_averaged_profile_width_is_sigma_v_sqrt_t_plus_filament_radius() {
    // 2-D case: source at the sampling height, no vertical walk.
    let (mut f, mut p, s) = build(1.0, |s| {
        s.plume.release_rate_hz = 2.0;
        s.plume.sigma_z_m_per_sqrt_s = 0.0;
        s.plume.source_altitude_m = 2.0;
    });
    run(&mut f, &mut p, 700.0);
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let along = 20.0;
    let t = along / U;
    let mut profile = [0.0; 61];
    for _ in 0..150 {
        run(&mut f, &mut p, 4.0);
        for (k, c) in profile.iter_mut().enumerate() {
            let off = k as f64 * 0.5 - 15.0;
            let x = s.plume.source_x_m + along * ue + off * un;
            let y = s.plume.source_y_m + along * un - off * ue;
            *c += p.concentration(x, y, 2.0);
        }
    }
    let tot: f64 = profile.iter().sum();
    let mu: f64 = profile
        .iter()
        .enumerate()
        .map(|(k, c)| (k as f64 * 0.5 - 15.0) * c)
        .sum::<f64>()
        / tot;
    let var: f64 = profile
        .iter()
        .enumerate()
        .map(|(k, c)| (k as f64 * 0.5 - 15.0 - mu).powi(2) * c)
        .sum::<f64>()
        / tot;
    let want = SIGMA_V * SIGMA_V * t + p.radius_sq_m2(t);
    assert!(
        (var.sqrt() / want.sqrt() - 1.0).abs() < 0.2,
        "profile σ {:.2} m, want {:.2} m",
        var.sqrt(),
        want.sqrt()
    );
    assert!(mu.abs() < 2.0, "profile centred at {mu:.2} m off the axis");
}

#[test]
fn a_bottom_source_reaches_the_vehicle_altitude_only_downflow() {
    let (mut f, mut p, s) = build(1.0, |s| s.plume.release_rate_hz = 2.0);
    run(&mut f, &mut p, 900.0);
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let at = |p: &Plume, along: f64, h: f64| {
        p.concentration(
            s.plume.source_x_m + along * ue,
            s.plume.source_y_m + along * un,
            h,
        )
    };
    let (mut near2, mut far2, mut near0, mut far0) = (0.0, 0.0, 0.0, 0.0);
    for _ in 0..100 {
        run(&mut f, &mut p, 3.0);
        near2 += at(&p, 2.0, 2.0);
        far2 += at(&p, 30.0, 2.0);
        near0 += at(&p, 2.0, 0.0);
        far0 += at(&p, 30.0, 0.0);
    }
    assert!(far2 > 0.0);
    assert!(
        near2 < 0.05 * far2,
        "2 m up: {near2:.3} at 2 m vs {far2:.3} at 30 m downflow"
    );
    // On the bed the bias vanishes: strongest right at the source.
    assert!(
        near0 > far0,
        "on the bed: {near0:.3} at 2 m vs {far0:.3} at 30 m"
    );
    // And no filament rises far near the source: heights ~ half-normal.
    let fl = p.filaments();
    for fil in fl.iter() {
        let age = p.time_s() - fil.birth_s;
        if age < 40.0 {
            assert!(
                fil.z_m < 6.0 * 0.05 * age.sqrt() + 1e-9,
                "z {} at age {age}",
                fil.z_m
            );
        }
    }
}

#[test]
fn bucket_grid_query_equals_the_brute_force_sum_at_every_step_between_sorts() {
    let (mut f, mut p, s) = build(1.0, |s| s.plume.release_rate_hz = 2.0);
    run(&mut f, &mut p, 600.0);
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let mut checked = 0;
    let mut max_drift = 0.0f64;
    let sorts_before = p.sorts();
    // One step more than the longest unsorted run: every phase is queried.
    for _ in 0..=plume::MAX_STEPS_UNSORTED {
        p.step(&f);
        f.advance();
        max_drift = max_drift.max(p.drift_m());
        for k in 0..400 {
            let along = (k % 40) as f64;
            let off = (k / 40) as f64 * 0.7 - 3.5;
            let x = s.plume.source_x_m + along * ue + off * un;
            let y = s.plume.source_y_m + along * un - off * ue;
            for h in [0.0, 1.0, 2.0] {
                let fast = p.concentration(x, y, h);
                let slow = p.concentration_brute_force(x, y, h, true);
                assert!(
                    (fast - slow).abs() <= 1e-12 * slow.max(1.0),
                    "({x:.1}, {y:.1}, {h}), drift {:.2} m: buckets {fast} vs brute force {slow}",
                    p.drift_m()
                );
                // The 5R cutoff changes nothing near the threshold (1.0):
                // it drops at most exp(-12.5) ≈ 4e-6 of a filament's peak,
                // which only near the source (fresh, tiny filaments with
                // peaks of thousands) reaches 1e-2, a thousandth of the sum.
                let all = p.concentration_brute_force(x, y, h, false);
                assert!(
                    all - slow < 1e-2_f64.max(1e-3 * all),
                    "cutoff drops {} at ({x:.1}, {y:.1}, {h})",
                    all - slow
                );
                if slow > 0.1 {
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 250, "only {checked} points inside the plume");
    assert!(p.sorts() > sorts_before, "no re-sort in the window");
    assert!(max_drift > 0.5, "never queried between sorts: {max_drift}");
    assert_eq!(p.concentration(f64::NAN, 0.0, 2.0), 0.0);
    assert_eq!(p.concentration(1e9, 0.0, 2.0), 0.0);
}

#[test]
fn the_cap_is_enforced_and_every_refused_filament_is_counted() {
    let (mut f, mut p, _) = build(1.0, |s| {
        s.plume.release_rate_hz = 2.0;
        s.plume.max_filaments = Some(50);
    });
    run(&mut f, &mut p, 100.0);
    let c = p.counts();
    assert_eq!(c.capacity, 50);
    assert_eq!(c.live, 50);
    assert!(c.capped > 100, "{c:?}");
    let total = (c.released + c.capped) as f64;
    assert!((total - 200.0).abs() < 4.0 * 200f64.sqrt(), "{c:?}");
}

#[test]
fn filaments_leaving_the_domain_are_removed_and_never_counted_or_summed() {
    // 0.5 m/s so the plume crosses the 380 m domain quickly.
    let (mut f, mut p, s) = build(1.0, |s| s.flow.mean_speed_mps = 0.5);
    run(&mut f, &mut p, 1500.0);
    let m = common::mission();
    let margin = s.flow.grid_margin_m;
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let mut parked_seen = false;
    // About one filament leaves every 4 s: 10 sort cycles see some parked.
    for _ in 0..10 * plume::MAX_STEPS_UNSORTED {
        p.step(&f);
        f.advance();
        let c = p.counts();
        assert!(c.removed > 100, "{c:?}");
        assert_eq!(c.released, c.live as u64 + c.removed);
        let fl = p.filaments();
        assert_eq!(fl.iter().count(), c.live);
        parked_seen |= p.filaments().iter().count() < p.entries();
        for fil in fl.iter() {
            assert!(m.oparea.distance_outside_m(fil.x_m, fil.y_m) <= margin * 2f64.sqrt());
        }
        // Queries along the axis to the downflow edge, where filaments
        // leave (and are parked until the next sort).
        for k in 0..60 {
            let along = k as f64 * 5.0;
            let (x, y) = (
                s.plume.source_x_m + along * ue,
                s.plume.source_y_m + along * un,
            );
            let fast = p.concentration(x, y, 1.0);
            let slow = p.concentration_brute_force(x, y, 1.0, true);
            assert!(
                (fast - slow).abs() <= 1e-12 * slow.max(1.0),
                "{along} m: {fast} vs {slow}"
            );
            assert!(fast.is_finite());
        }
    }
    assert!(parked_seen, "no parked filament in the window");
}

/// Concentration at which the default scenario's plume is intermittent.
const SCENARIO_CALIBRATION_LEVEL: f64 = 1.0;

#[test]
fn default_scenario_plume_is_intermittent_and_detectable_over_100_m() {
    let dir = common::config_dir();
    let mission = MissionConfig::load(&dir.join("mission.toml")).unwrap();
    let s = Scenario::load_for(Path::new(&dir.join("scenarios/default.toml")), &mission).unwrap();
    let mut w = World::new(&mission, &s, 3).unwrap();
    let (ue, un) = w.mean_flow_unit();
    let src = w.source();
    let h = s.vehicle.altitude_m;
    // The level the scenario's source strength is calibrated against
    // (default.toml); the shipped mission detects at a tenth of it, where
    // the plume is near-continuous 50 m downflow and still patchy at 5 m.
    let threshold = SCENARIO_CALIBRATION_LEVEL;
    let alongs = [5.0, 50.0, 100.0];
    let offsets: Vec<f64> = (0..31).map(|k| k as f64 * 2.0 - 30.0).collect();
    let mut hits = vec![vec![0usize; offsets.len()]; alongs.len()];
    let samples = 120;
    let idle = Command::default();
    for _ in 0..samples {
        for _ in 0..50 {
            w.step(&idle);
        }
        for (a, along) in alongs.iter().enumerate() {
            for (o, off) in offsets.iter().enumerate() {
                let x = src.x_m + along * ue + off * un;
                let y = src.y_m + along * un - off * ue;
                if w.concentration_at(x, y, h) >= threshold {
                    hits[a][o] += 1;
                }
            }
        }
    }
    let best = |a: usize| *hits[a].iter().max().unwrap() as f64 / samples as f64;
    let width = |a: usize| hits[a].iter().filter(|&&k| k * 20 >= samples).count() as f64 * 2.0;
    // Near the bottom source the dye has not risen to 2 m yet.
    assert!(best(0) < 0.25, "5 m downflow: best exceedance {}", best(0));
    // Downflow: intermittent, neither never nor always.
    for (a, along) in alongs.iter().enumerate().skip(1) {
        assert!(
            best(a) > 0.05 && best(a) < 0.9,
            "{along} m downflow: best exceedance {}",
            best(a)
        );
    }
    // Realistic width: exceedance >= 5 % over several to tens of metres.
    assert!(
        width(1) >= 6.0 && width(1) <= 50.0,
        "width at 50 m: {} m",
        width(1)
    );
}

#[test]
fn every_vector_variant_moves_the_flow_and_the_plume_to_the_same_bits() {
    for vertical in [true, false] {
        compare_variants(vertical);
    }
}

/// Every variant against the portable one in a meandering flow (so the
/// four corners of a flow cell differ and a wrong corner would show),
/// with (`vertical`) or without the vertical walk.
fn compare_variants(vertical: bool) {
    use cpt_simulator::isa::Isa;
    let variants = Isa::under_test();
    let mut runs: Vec<(FlowField, Plume)> = variants
        .iter()
        .map(|&isa| {
            // Fast flow: filaments leave (and are parked) within the run.
            let (mut f, mut p, _) = build(1.0, |s| {
                s.plume.release_rate_hz = 3.0;
                s.flow.mean_speed_mps = 0.3;
                s.flow.meander = Some(cpt_simulator::scenario::Meander {
                    corner_std_fraction: Some(0.5),
                    corner_std_mps: None,
                    period_s: 300.0,
                    damping: 0.3,
                });
                if !vertical {
                    s.plume.sigma_z_m_per_sqrt_s = 0.0;
                }
            });
            f.use_isa(isa);
            p.use_isa(isa);
            assert_eq!(p.isa(), isa);
            (f, p)
        })
        .collect();
    let bits = |f: &FlowField, p: &Plume| -> Vec<u64> {
        let flow = (0..40).flat_map(|k| {
            let v = f.velocity_at(-150.0 + 7.3 * k as f64, -45.0 + 2.2 * k as f64);
            [v.east_mps, v.north_mps]
        });
        p.filaments()
            .iter()
            .flat_map(|f| [f.x_m, f.y_m, f.z_m, f.birth_s])
            .chain(flow)
            .map(f64::to_bits)
            .collect()
    };
    for step in 0..2000 {
        for (f, p) in &mut runs {
            p.step(f);
            f.advance();
        }
        if step % 50 == 0 || step > 1990 {
            let want = bits(&runs[0].0, &runs[0].1);
            for (k, (f, p)) in runs.iter().enumerate().skip(1) {
                assert_eq!(
                    p.counts(),
                    runs[0].1.counts(),
                    "{:?} at step {step}",
                    variants[k]
                );
                assert!(
                    bits(f, p) == want,
                    "{:?} differs at step {step}",
                    variants[k]
                );
                assert_eq!(p.drift_m().to_bits(), runs[0].1.drift_m().to_bits());
            }
        }
    }
    assert!(runs[0].1.counts().removed > 100, "{:?}", runs[0].1.counts());
    println!("variants compared (vertical walk {vertical}): {variants:?}");
}

#[test]
fn a_plume_that_empties_and_refills_keeps_its_books_and_its_queries() {
    // One filament every ~600 s in 0.5 m/s water: the plume is often empty,
    // and the filaments that leave are the first entries (the lowest
    // cells, downflow to the south-east), parked ahead of the live ones.
    let (mut f, mut p, s) = build(1.0, |s| {
        s.plume.release_rate_hz = 1.0 / 600.0;
        s.flow.mean_speed_mps = 0.5;
    });
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let (mut empty, mut refilled) = (0, 0);
    for step in 0..8000 {
        let before = p.live();
        p.step(&f);
        f.advance();
        let c = p.counts();
        assert_eq!(c.released, c.live as u64 + c.removed, "step {step}");
        assert_eq!(p.filaments().iter().count(), c.live);
        empty += usize::from(c.live == 0);
        refilled += usize::from(before == 0 && c.live > 0);
        if step % 10 == 0 {
            for k in 0..20 {
                let along = k as f64 * 10.0;
                let (x, y) = (
                    s.plume.source_x_m + along * ue,
                    s.plume.source_y_m + along * un,
                );
                let fast = p.concentration(x, y, 0.5);
                let slow = p.concentration_brute_force(x, y, 0.5, true);
                assert!(
                    (fast - slow).abs() <= 1e-12 * slow.max(1.0),
                    "step {step}: {fast} vs {slow}"
                );
            }
        }
    }
    assert!(
        empty > 1000 && refilled >= 5,
        "empty {empty} steps, refilled {refilled} times"
    );
}

#[test]
fn strong_dispersion_re_sorts_early_on_the_drift_bound_and_queries_stay_exact() {
    // σ_v = 1.5 m/√s: the largest kick of a step is about 6 m, beyond the
    // 4 m drift allowance, so re-sorts come from the drift bound, not the
    // step count, and a bound that under-counted would let filaments stray
    // outside the cells the queries read.
    let (mut f, mut p, s) = build(1.0, |s| {
        s.plume.release_rate_hz = 2.0;
        s.plume.sigma_v_m_per_sqrt_s = 1.5;
    });
    run(&mut f, &mut p, 300.0);
    let (ue, un) = unit_of_compass_deg(s.flow.direction_deg);
    let (mut early, mut last_sort, mut checked) = (0, 0, 0);
    for step in 1..=60 {
        let sorts = p.sorts();
        p.step(&f);
        f.advance();
        if p.sorts() > sorts {
            early += usize::from(step - last_sort < plume::MAX_STEPS_UNSORTED as usize);
            last_sort = step;
        }
        assert!(
            p.drift_m() <= p.cell_size_m(),
            "{} > {}",
            p.drift_m(),
            p.cell_size_m()
        );
        for k in 0..200 {
            let along = (k % 20) as f64 * 2.0;
            let off = (k / 20) as f64 * 2.0 - 10.0;
            let x = s.plume.source_x_m + along * ue + off * un;
            let y = s.plume.source_y_m + along * un - off * ue;
            let fast = p.concentration(x, y, 1.0);
            let slow = p.concentration_brute_force(x, y, 1.0, true);
            assert!(
                (fast - slow).abs() <= 1e-12 * slow.max(1.0),
                "step {step}, drift {:.2} m: {fast} vs {slow}",
                p.drift_m()
            );
            checked += usize::from(slow > 0.01);
        }
    }
    assert!(early > 5, "only {early} re-sorts came early");
    assert!(checked > 500, "only {checked} points in the plume");
}
