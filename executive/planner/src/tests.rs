//! Planner tests: behaviors in isolation (tables), one conformance suite run
//! against every behavior, and scripted missions against a corridor plume.

use super::behaviors::{Reacquire, LEAVES};
use super::geometry::{FlowFrame, Rect};
use super::*;
use crate::scripted::{CorridorPlume, EventTally, ScriptedMission};
use cpt_protocol::angle::diff_deg;
use std::path::Path;

/// The shipped mission with the values the scripted corridor plume and
/// these tables were written for (the shipped defaults are tuned on the
/// simulated plume by `cpt bench`, and may move).
fn default_config() -> MissionConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
    let mut cfg = MissionConfig::load(&path).expect("the shipped mission file is valid");
    cfg.detection.threshold = 1.0;
    cfg.track.lambda_s = 10.0;
    // The shipped 10 m reaches plumes near the edges; the corner turns of
    // these scripted tables were laid out for 20 m (at 10 m the scripted
    // vehicle in an east current ends 30.1 m outside at a corner: the
    // book's "The planner", "Which way the Cage turns").
    cfg.find.boundary_margin_m = 20.0;
    // The paper's bounds, which these tables were written for (the
    // shipped `area` has a test of its own; in this uniform, steady flow
    // the chord covers the area as well as it does: the difference was
    // measured in the simulated, meandering water, the book's
    // "Find-Plume's bounds").
    cfg.find.bounds = cpt_protocol::config::FindBounds::Chord;
    cfg.find.listen_in_transit = false;
    cfg.declaration.max_heading_off_upflow_deg = Some(45.0);
    cfg.declaration.point_after_loss_s = None;
    // The paper's rule, which these tables test (the map has tests of its
    // own, in map.rs and through the simulator in tests/sim.rs).
    cfg.declaration.rule = cpt_protocol::config::DeclarationRule::Paper;
    cfg.declaration.at_time_s = None;
    // The paper's single source (several have tests of their own, in
    // tests/several_sources.rs).
    cfg.declaration.max_sources = 1;
    cfg.declaration.search_after_last_s = None;
    // The paper's cloverleaves (the information pattern needs the map).
    cfg.reacquire.pattern = cpt_protocol::config::ReacquirePattern::Cloverleaf;
    cfg.map = None;
    cfg
}

fn obs(t_s: f64, p: V2, flow: V2, c: f64) -> Observation {
    Observation {
        t: Nanos::from_secs_f64(t_s),
        position_m: Some(p),
        heading_deg: Some(0.0),
        flow_mps: Some(flow),
        concentration: Some(c),
        altitude_m: None,
    }
}

fn heading_of(v: V2) -> f64 {
    compass_of(v)
}

/// Flow toward 135 deg (south-east) at 7 cm/s, as in MSN007r2.
fn se_flow() -> V2 {
    V2::new(0.07, -0.07) / 2f64.sqrt() * 2f64.sqrt()
}

fn switched_to(out: &Output, b: Behavior) -> bool {
    out.events
        .as_slice()
        .iter()
        .any(|e| matches!(e, Event::Switched { to, .. } if *to == b))
}

/// A planner already searching (Go-To done) at `p`.
fn planner_in_find(cfg: &MissionConfig, p: V2, flow: V2) -> (Planner, f64) {
    let mut cfg = cfg.clone();
    cfg.start.x_m = p.x;
    cfg.start.y_m = p.y;
    let mut pl = Planner::new(&cfg).unwrap();
    let out = pl.step(&obs(0.0, p, flow, 0.0));
    assert_eq!(out.behavior, Behavior::FindPlume);
    (pl, 0.0)
}

#[test]
fn goto_heads_straight_at_its_target() {
    let cfg = default_config();
    let start = V2::new(cfg.start.x_m, cfg.start.y_m);
    // (vehicle position, expected compass heading to the start point)
    let cases = [
        (start + V2::new(0.0, -100.0), 0.0),
        (start + V2::new(-100.0, 0.0), 90.0),
        (start + V2::new(0.0, 60.0), 180.0),
        (start + V2::new(300.0, 0.0), 270.0),
        (start + V2::new(-30.0, -30.0), 45.0),
        (start + V2::new(30.0, 30.0), 225.0),
    ];
    for (p, want) in cases {
        let mut pl = Planner::new(&cfg).unwrap();
        let out = pl.step(&obs(0.0, p, se_flow(), 100.0));
        assert_eq!(
            out.behavior,
            Behavior::GoToStart,
            "detections are ignored in Go-To"
        );
        assert!(
            diff_deg(out.command.heading_deg, want).abs() < 1e-9,
            "from {p:?}: {} want {want}",
            out.command.heading_deg
        );
        assert_eq!(out.command.speed_mps, cfg.vehicle.speed_mps);
    }
}

#[test]
fn find_plume_follows_table_1_in_the_flow_frame() {
    let mut cfg = default_config();
    cfg.find.boundary_margin_m = 0.0;
    let east = V2::new(0.05, 0.0); // downflow = +x, so the paper's frame is the local one
                                   // Beyond X_max: upflow search at eta * 125 from downflow; beyond Y_max: eta = -1.
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
    let out = pl.step(&obs(1.0, V2::new(151.0, 51.0), east, 0.0));
    assert!(pl.find_state().upflow_search());
    // psi = -125 deg from downflow (east): toward the south-west, compass 215.
    // (The Cage overrides it while outside, so check the behavior's state.)
    assert!(out.cage_active);
    let out = pl.step(&obs(2.0, V2::new(149.0, 49.0), east, 0.0));
    assert!(!out.cage_active);
    assert!(
        (out.command.heading_deg - 215.0).abs() < 1e-9,
        "{}",
        out.command.heading_deg
    );
    // Beyond X_min: downflow search; beyond Y_min: eta = +1 -> 60 deg toward +y.
    let out = pl.step(&obs(3.0, V2::new(-151.0, -51.0), east, 0.0));
    assert!(!pl.find_state().upflow_search());
    assert!(out.cage_active);
    let out = pl.step(&obs(4.0, V2::new(-149.0, -49.0), east, 0.0));
    assert!(
        (out.command.heading_deg - 30.0).abs() < 1e-9,
        "{}",
        out.command.heading_deg
    );
}

#[test]
fn find_plume_switches_to_track_in_on_detection() {
    let cfg = default_config();
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), se_flow());
    let out = pl.step(&obs(
        1.0,
        V2::new(1.0, 0.0),
        se_flow(),
        cfg.detection.threshold,
    ));
    assert!(switched_to(&out, Behavior::TrackIn));
    assert_eq!(out.behavior, Behavior::TrackIn);
    // Track-In heads straight upflow: the flow goes to 135, so 315.
    assert!(
        (out.command.heading_deg - 315.0).abs() < 1e-6,
        "{}",
        out.command.heading_deg
    );
}

#[test]
fn track_out_turns_back_toward_the_side_the_plume_was_on() {
    let cfg = default_config();
    let east = V2::new(0.05, 0.0);
    // (cross-flow offset of the vehicle from its detections at the loss,
    //  expected side of beta: +1 turns the upflow heading toward +y)
    for (vehicle_y, want_side) in [(-3.0, 1.0), (3.0, -1.0)] {
        let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
        for (i, y) in [0.0, 0.0, vehicle_y].iter().enumerate() {
            pl.step(&obs(
                1.0 + i as f64 * 0.1,
                V2::new(-(i as f64), *y),
                east,
                5.0,
            ));
        }
        let out = pl.step(&obs(1.3, V2::new(-3.0, vehicle_y), east, 0.0));
        assert_eq!(out.behavior, Behavior::TrackOut);
        assert_eq!(pl.track_state().side(), want_side);
        // Upflow is west (270); beta toward +y (north) adds to it. One tick
        // (0.1 s) after the last detection beta has ramped 1/100 of lambda.
        let t = &cfg.track;
        let beta = t.beta_start_deg + (t.beta_end_deg - t.beta_start_deg) * 0.1 / t.lambda_s;
        let want = 270.0 + want_side * beta;
        assert!(
            (out.command.heading_deg - want).abs() < 1e-6,
            "{}",
            out.command.heading_deg
        );
    }
}

#[test]
fn track_out_beta_ramps_over_lambda_then_reacquires() {
    let cfg = default_config();
    let east = V2::new(0.05, 0.0);
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
    pl.step(&obs(1.0, V2::new(0.0, 0.0), east, 5.0));
    let out = pl.step(&obs(1.1, V2::new(-0.1, 0.0), east, 0.0));
    assert_eq!(out.behavior, Behavior::TrackOut);
    let half = 1.0 + cfg.track.lambda_s / 2.0;
    let out = pl.step(&obs(half, V2::new(-5.0, 0.0), east, 0.0));
    let beta = diff_deg(out.command.heading_deg, 270.0).abs();
    let want = 0.5 * (cfg.track.beta_start_deg + cfg.track.beta_end_deg);
    assert!((beta - want).abs() < 1e-6, "beta {beta} want {want}");
    let out = pl.step(&obs(
        1.0 + cfg.track.lambda_s,
        V2::new(-15.0, 0.0),
        east,
        0.0,
    ));
    assert!(
        switched_to(&out, Behavior::Reacquire),
        "{:?}",
        out.events.as_slice()
    );
    assert_eq!(pl.reacquire_state().center(), V2::new(0.0, 0.0));
}

#[test]
fn cloverleaf_leaves_point_upflow_across_and_downflow() {
    let flow = FlowFrame::from_flow(V2::new(0.0, -0.1)).unwrap(); // toward south
    let c = V2::new(10.0, 20.0);
    let pts = Reacquire::cloverleaf(c, 40.0, &flow);
    // Leaf axes: upflow (north), +cross (east, since down is south), downflow, -cross.
    let axes = [0.0, 90.0, 180.0, 270.0];
    for k in 0..LEAVES {
        let (a, b, back) = (pts[3 * k], pts[1 + 3 * k], pts[2 + 3 * k]);
        assert_eq!(back, c);
        assert!(((a - c).norm() - 40.0).abs() < 1e-9 && ((b - c).norm() - 40.0).abs() < 1e-9);
        let mid = heading_of((a + b) / 2.0 - c);
        assert!(diff_deg(mid, axes[k]).abs() < 1e-9, "leaf {k}: axis {mid}");
        // Equilateral leaf: the far side is as long as the leaf.
        assert!(((a - b).norm() - 40.0).abs() < 1e-9);
    }
}

#[test]
fn reacquire_gives_up_after_n_re_cloverleaves() {
    let cfg = default_config();
    let east = V2::new(0.05, 0.0);
    let mut mission = ScriptedMission::new(&cfg, None, east);
    mission.vehicle.p = V2::new(0.0, 0.0);
    // Start searching at the origin, one detection, then nothing.
    let mut cfg2 = cfg.clone();
    cfg2.start.x_m = 0.0;
    cfg2.start.y_m = 0.0;
    mission.planner = Planner::new(&cfg2).unwrap();
    mission.step();
    let mut o = mission.observe();
    o.concentration = Some(5.0);
    mission.step_with(&o);
    let mut tally = EventTally::default();
    let mut last = Behavior::TrackIn;
    for _ in 0..20_000 {
        let tick = mission.step();
        tally.add(&tick.output);
        last = tick.output.behavior;
        if last == Behavior::FindPlume {
            break;
        }
    }
    assert_eq!(last, Behavior::FindPlume);
    assert_eq!(tally.cloverleaves, cfg.reacquire.n_re as usize);
    assert_eq!(tally.entered(Behavior::Reacquire), 1);
}

#[test]
fn reacquire_returns_to_track_on_contact() {
    let cfg = default_config();
    let east = V2::new(0.05, 0.0);
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
    pl.step(&obs(1.0, V2::new(0.0, 0.0), east, 5.0));
    pl.step(&obs(1.1, V2::new(-0.1, 0.0), east, 0.0));
    pl.step(&obs(
        1.0 + cfg.track.lambda_s,
        V2::new(-15.0, 0.0),
        east,
        0.0,
    ));
    assert_eq!(pl.behavior(), Behavior::Reacquire);
    let out = pl.step(&obs(20.0, V2::new(-10.0, 0.0), east, 5.0));
    assert!(switched_to(&out, Behavior::TrackIn));
}

#[test]
fn cage_overrides_with_the_inward_normal_and_aborts_beyond_the_limit() {
    let cfg = default_config();
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), se_flow());
    // 10 m beyond the east edge: heading west, whatever Find wanted.
    let out = pl.step(&obs(1.0, V2::new(160.0, 0.0), se_flow(), 0.0));
    assert!(out.cage_active);
    assert!((out.command.heading_deg - 270.0).abs() < 1e-9);
    assert!((out.outside_m - 10.0).abs() < 1e-9);
    assert!(out.events.as_slice().iter().any(
        |e| matches!(e, Event::CageOverride { outside_m } if (*outside_m - 10.0).abs() < 1e-9)
    ));
    let out = pl.step(&obs(2.0, V2::new(140.0, 0.0), se_flow(), 0.0));
    assert!(!out.cage_active);
    assert!(out.events.as_slice().contains(&Event::CageCleared));
    // 31 m below the south edge: abort, safe command, and it stays aborted.
    let out = pl.step(&obs(3.0, V2::new(0.0, -81.0), se_flow(), 0.0));
    assert_eq!(out.behavior, Behavior::Aborted);
    assert_eq!(out.command.speed_mps, cfg.safety.safe_speed_mps);
    let out = pl.step(&obs(4.0, V2::new(0.0, 0.0), se_flow(), 50.0));
    assert_eq!(out.behavior, Behavior::Aborted);
}

#[test]
fn invalid_input_gives_the_safe_command_and_a_fault_edge() {
    let cfg = default_config();
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), se_flow());
    let good = pl.step(&obs(1.0, V2::new(0.0, 0.0), se_flow(), 0.0));
    let mut bad = obs(2.0, V2::new(f64::NAN, 0.0), se_flow(), 0.0);
    let out = pl.step(&bad);
    assert_eq!(out.command.speed_mps, cfg.safety.safe_speed_mps);
    assert_eq!(out.command.heading_deg, good.command.heading_deg);
    assert!(out
        .events
        .as_slice()
        .contains(&Event::FaultRaised(Fault::PositionInvalid)));
    bad.t = Nanos::from_secs_f64(3.0);
    let out = pl.step(&bad);
    assert!(
        out.events.as_slice().is_empty(),
        "a fault is raised once, on its edge"
    );
    let out = pl.step(&obs(4.0, V2::new(0.0, 0.0), se_flow(), 0.0));
    assert!(out
        .events
        .as_slice()
        .contains(&Event::FaultCleared(Fault::PositionInvalid)));
    // Time going backwards.
    let out = pl.step(&obs(3.5, V2::new(0.0, 0.0), se_flow(), 0.0));
    assert!(out
        .events
        .as_slice()
        .contains(&Event::FaultRaised(Fault::TimeNotIncreasing)));
    assert_eq!(out.command.speed_mps, cfg.safety.safe_speed_mps);
    // Concentration NaN: no detection, fault raised, still searching.
    let mut o = obs(5.0, V2::new(0.0, 0.0), se_flow(), 0.0);
    o.concentration = Some(f64::NAN);
    let out = pl.step(&o);
    assert_eq!(out.behavior, Behavior::FindPlume);
    assert!(out
        .events
        .as_slice()
        .contains(&Event::FaultRaised(Fault::ConcentrationInvalid)));
}

#[test]
fn stale_flow_stops_flow_frame_behaviors_but_not_goto() {
    let cfg = default_config();
    let mut pl = Planner::new(&cfg).unwrap();
    let far = V2::new(cfg.start.x_m - 100.0, cfg.start.y_m);
    let mut o = obs(0.0, far, se_flow(), 0.0);
    o.flow_mps = None;
    let out = pl.step(&o);
    assert_eq!(out.behavior, Behavior::GoToStart);
    assert_eq!(
        out.command.speed_mps, cfg.vehicle.speed_mps,
        "Go-To needs no flow"
    );
    // Arrive at the start with no flow ever measured: Find cannot steer.
    o.t = Nanos::from_secs(1);
    o.position_m = Some(V2::new(cfg.start.x_m, cfg.start.y_m));
    let out = pl.step(&o);
    assert_eq!(out.behavior, Behavior::FindPlume);
    assert_eq!(out.command.speed_mps, cfg.safety.safe_speed_mps);
    assert!(out
        .events
        .as_slice()
        .contains(&Event::FaultRaised(Fault::FlowUnavailable)));
    o.t = Nanos::from_secs(2);
    o.flow_mps = Some(se_flow());
    let out = pl.step(&o);
    assert_eq!(out.command.speed_mps, cfg.vehicle.speed_mps);
    // No fresh flow for longer than max_age: stale.
    o.flow_mps = None;
    o.t = Nanos::from_secs_f64(2.0 + cfg.flow.max_age_s + 0.5);
    let out = pl.step(&o);
    assert!(out
        .events
        .as_slice()
        .contains(&Event::FaultRaised(Fault::FlowUnavailable)));
}

/// Invariants every output must satisfy, whatever the behavior.
fn conformance(cfg: &MissionConfig, prev: Option<&Output>, out: &Output) -> Result<(), String> {
    let c = out.command;
    if !(c.heading_deg.is_finite() && (0.0..360.0).contains(&c.heading_deg)) {
        return Err(format!("heading {} outside [0, 360)", c.heading_deg));
    }
    let v = &cfg.vehicle;
    if !(c.speed_mps.is_finite() && (v.min_speed_mps..=v.max_speed_mps).contains(&c.speed_mps)) {
        return Err(format!("speed {} outside the envelope", c.speed_mps));
    }
    if let Some(prev) = prev {
        if prev.behavior.is_terminal() && out.behavior != prev.behavior {
            return Err(format!(
                "left terminal {:?} for {:?}",
                prev.behavior, out.behavior
            ));
        }
        if prev.behavior.is_terminal() && c.speed_mps != cfg.safety.safe_speed_mps {
            return Err("moving after a terminal state".into());
        }
    }
    let mut from = prev.map_or(Behavior::GoToStart, |p| p.behavior);
    for e in out.events.as_slice() {
        if let Event::Switched { from: f, to, .. } = e {
            if *f != from {
                return Err(format!("switch from {f:?} while in {from:?}"));
            }
            from = *to;
        }
    }
    if from != out.behavior {
        return Err(format!(
            "switch chain ends in {from:?}, output says {:?}",
            out.behavior
        ));
    }
    if out.cage_active && !out.behavior.is_caged() {
        return Err(format!("cage active in {:?}", out.behavior));
    }
    Ok(())
}

#[test]
fn every_behavior_passes_the_conformance_suite_under_corrupted_input() {
    let cfg = default_config();
    let mut ticks_per_behavior = [0usize; Behavior::ALL.len()];
    for seed in 0..6u64 {
        let source = V2::new(-100.0, 25.0);
        let mut plume = CorridorPlume::new(source, 135.0, seed);
        plume.gaps[0] = (60.0, 75.0);
        let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
        let mut corrupt = seed.wrapping_mul(2654435761) | 1;
        let mut prev: Option<Output> = None;
        let limit = Nanos::from_secs_f64(cfg.mission.time_limit_s * 1.5);
        while m.t < limit {
            let mut o = m.observe();
            corrupt = corrupt
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            match (corrupt >> 59) as u8 {
                0 => o.position_m = Some(V2::new(f64::NAN, 1.0)),
                1 => o.flow_mps = Some(V2::new(f64::INFINITY, 0.0)),
                2 => o.concentration = None,
                3 => o.flow_mps = None,
                4 => o.heading_deg = Some(f64::NAN),
                _ => {}
            }
            let tick = m.step_with(&o);
            if let Err(why) = conformance(&cfg, prev.as_ref(), &tick.output) {
                panic!("seed {seed} t {}: {why}", tick.t);
            }
            ticks_per_behavior[tick.output.behavior as usize] += 1;
            prev = Some(tick.output);
        }
    }
    for b in Behavior::ALL {
        if b == Behavior::Aborted {
            continue; // covered by the cage test
        }
        assert!(
            ticks_per_behavior[b as usize] > 0,
            "{b:?} never exercised: {ticks_per_behavior:?}"
        );
    }
}

#[test]
fn scripted_mission_finds_tracks_declares_flies_by_and_returns_home() {
    let cfg = default_config();
    for seed in 0..4u64 {
        let source = V2::new(-100.0, 25.0);
        let mut plume = CorridorPlume::new(source, 135.0, seed);
        plume.gaps[0] = (60.0, 72.0);
        let upflow_end = plume.upflow_end();
        let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
        let mut tally = EventTally::default();
        let mut max_outside: f64 = 0.0;
        let end = m.run(Nanos::from_secs_f64(cfg.mission.time_limit_s * 3.0), |t| {
            tally.add(&t.output);
            max_outside = max_outside.max(t.output.outside_m);
        });
        assert_eq!(end, Behavior::Complete, "seed {seed}: {tally:?}");
        let declared = tally.declared.expect("declared");
        let err = (declared - upflow_end).norm();
        assert!(
            err < 6.0,
            "seed {seed}: declared {declared:?}, corridor starts at {upflow_end:?} ({err:.1} m)"
        );
        assert!(tally.detections > 0 && tally.entered(Behavior::TrackIn) > 0);
        assert!(
            tally.entered(Behavior::Reacquire) > 0,
            "the gap forces a reacquire"
        );
        assert_eq!(tally.entered(Behavior::FlyBy), 1);
        assert_eq!(tally.entered(Behavior::GoToHome), 1);
        let home = V2::new(cfg.home.x_m, cfg.home.y_m);
        assert!((m.vehicle.p - home).norm() < cfg.reacquire.capture_radius_m + 2.0);
        assert!(
            max_outside < cfg.cage.abort_outside_m,
            "seed {seed}: {max_outside}"
        );
    }
}

#[test]
fn find_plume_covers_the_oparea_when_nothing_is_detected() {
    let cfg = default_config();
    for flow in [
        V2::new(0.05, -0.05),
        V2::new(-0.06, 0.04),
        V2::new(0.05, 0.0),
    ] {
        let mut m = ScriptedMission::new(&cfg, None, flow);
        // 10 x 10 m cells of the OpArea passed within 10 m of the track.
        let a = &cfg.oparea;
        let (nx, ny) = (
            ((a.x_max_m - a.x_min_m) / 10.0) as usize,
            ((a.y_max_m - a.y_min_m) / 10.0) as usize,
        );
        let mut seen = vec![false; nx * ny];
        let mut max_outside: f64 = 0.0;
        m.run(Nanos::from_secs_f64(cfg.mission.time_limit_s), |t| {
            max_outside = max_outside.max(t.output.outside_m);
            for (i, cell) in seen.iter_mut().enumerate() {
                let c = V2::new(
                    a.x_min_m + 10.0 * ((i % nx) as f64 + 0.5),
                    a.y_min_m + 10.0 * ((i / nx) as f64 + 0.5),
                );
                if (c - t.p).norm() < 10.0 {
                    *cell = true;
                }
            }
        });
        assert_eq!(
            m.planner.behavior(),
            Behavior::FindPlume,
            "flow {flow:?}: {max_outside:.1} m outside"
        );
        let covered = seen.iter().filter(|s| **s).count() as f64 / seen.len() as f64;
        assert!(
            covered > 0.6,
            "flow {flow:?}: covered {:.0} %",
            covered * 100.0
        );
        assert!(
            max_outside < cfg.cage.abort_outside_m,
            "flow {flow:?}: {max_outside}"
        );
    }
}

/// Find-Plume with nothing detected for `time_s` in a uniform flow: where
/// the sweep across the flow reversed, as the distance (m) of the vehicle
/// from the nearer end of the OpArea's extent across the flow, the
/// farthest it went outside, and the commands.
fn find_plume_reversals(
    cfg: &MissionConfig,
    flow: V2,
    time_s: f64,
) -> (Vec<f64>, f64, Vec<Command>) {
    let down = flow / flow.norm();
    let cross = V2::new(-down.y, down.x);
    let a = &cfg.oparea;
    let across = [
        V2::new(a.x_min_m, a.y_min_m),
        V2::new(a.x_min_m, a.y_max_m),
        V2::new(a.x_max_m, a.y_min_m),
        V2::new(a.x_max_m, a.y_max_m),
    ]
    .map(|c| c.dot(&cross));
    let lo = across.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = across.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut reversals = Vec::new();
    let mut commands = Vec::new();
    let mut max_outside: f64 = 0.0;
    let mut sense = None;
    let mut m = ScriptedMission::new(cfg, None, flow);
    let limit = Nanos::from_secs_f64(time_s);
    loop {
        let t = m.step();
        if t.t >= limit {
            break;
        }
        max_outside = max_outside.max(t.output.outside_m);
        commands.push(t.output.command);
        if t.output.behavior == Behavior::FindPlume {
            let eta = m.planner.find_state().sweep_sense();
            if sense.is_some_and(|s| s != eta) {
                let c = t.p.dot(&cross);
                reversals.push((c - lo).min(hi - c));
            }
            sense = Some(eta);
        }
    }
    (reversals, max_outside, commands)
}

#[test]
fn the_sweep_across_an_oparea_oblique_to_the_flow_turns_only_at_its_ends() {
    use cpt_protocol::config::FindBounds;
    let mut cfg = default_config();
    cfg.find.boundary_margin_m = 10.0;
    // The paper's water: along-shore flows 40-70 deg off the OpArea's long
    // axis (toward 320-340 and 129-150 deg). The ends of the area across
    // the flow are its corners: the sweep turns within the margin, one
    // turn radius and the turn (17 m) of them.
    let near_end_m = cfg.find.boundary_margin_m + 2.0 * cfg.vehicle.turn_radius_m();
    for toward_deg in [325.0f64, 333.0, 140.0] {
        let (e, n) = cpt_protocol::angle::unit_of_compass_deg(toward_deg);
        let flow = V2::new(e, n) * 0.06;
        cfg.find.bounds = FindBounds::Area;
        let (area, outside, _) = find_plume_reversals(&cfg, flow, 1800.0);
        cfg.find.bounds = FindBounds::Chord;
        let (chord, _, _) = find_plume_reversals(&cfg, flow, 1800.0);
        assert!(
            !area.is_empty() && area.iter().all(|d| *d < near_end_m),
            "toward {toward_deg} deg: reversals {area:.0?} m from the ends"
        );
        // The paper's chord ends at every long edge.
        assert!(
            chord.iter().any(|d| *d > near_end_m),
            "toward {toward_deg} deg: the chord's reversals {chord:.0?} m from the ends"
        );
        assert!(outside < cfg.cage.abort_outside_m, "{outside:.1} m outside");
    }
    // For an area aligned with the flow both rules are the paper's,
    // command for command.
    let east = V2::new(0.06, 0.0);
    cfg.find.bounds = FindBounds::Area;
    let (_, _, area) = find_plume_reversals(&cfg, east, 1200.0);
    cfg.find.bounds = FindBounds::Chord;
    let (_, _, chord) = find_plume_reversals(&cfg, east, 1200.0);
    assert_eq!(area, chord);
}

#[test]
fn a_plume_crossed_on_the_way_to_the_start_is_tracked_with_listen_in_transit_and_ignored_without() {
    for listen in [false, true] {
        let mut cfg = default_config();
        cfg.find.listen_in_transit = listen;
        let mut pl = Planner::new(&cfg).unwrap();
        let east = V2::new(0.05, 0.0);
        let p = V2::new(-100.0, -30.0);
        assert_eq!(
            pl.step(&obs(0.0, p, east, 0.0)).behavior,
            Behavior::GoToStart
        );
        let out = pl.step(&obs(0.1, p, east, 5.0));
        let detected = out
            .events
            .as_slice()
            .iter()
            .any(|e| matches!(e, Event::Detection { .. }));
        if listen {
            assert_eq!(out.behavior, Behavior::TrackIn);
            assert!(detected);
            assert_eq!(heading_of(-east), out.command.heading_deg, "upflow");
        } else {
            assert_eq!(out.behavior, Behavior::GoToStart, "the paper's Go-To");
            assert!(!detected);
        }
    }
}

#[test]
fn a_go_to_that_starts_with_a_reversal_near_an_edge_turns_the_way_that_stays_inside() {
    // Launched 6 m inside the south-west corner's west edge, heading west
    // (265.5 deg), the start far east: the short way round (left, by the
    // south) sweeps its 17 m turn radius outside both edges, 30 m from the
    // corner; the other way keeps to the west edge.
    let cfg = default_config();
    let mut pl = Planner::new(&cfg).unwrap();
    let p = V2::new(-144.0, -42.7);
    let mut o = obs(0.0, p, V2::new(0.05, 0.0), 0.0);
    o.heading_deg = Some(265.5);
    let out = pl.step(&o);
    assert_eq!(out.behavior, Behavior::GoToStart);
    // 90 deg off the heading to the right (north), not the bearing (east).
    assert!(
        diff_deg(out.command.heading_deg, 355.5).abs() < 1e-9,
        "{}",
        out.command.heading_deg
    );
    // Once the start lies within 90 deg of the heading: straight at it.
    o.t = Nanos::from_secs(10);
    o.heading_deg = Some(20.0);
    let out = pl.step(&o);
    let bearing = compass_of(V2::new(cfg.start.x_m, cfg.start.y_m) - p);
    assert!(diff_deg(out.command.heading_deg, bearing).abs() < 1e-9);
    // In open water the short way, as before.
    let mut pl = Planner::new(&cfg).unwrap();
    let mut o = obs(0.0, V2::new(-60.0, 0.0), V2::new(0.05, 0.0), 0.0);
    o.heading_deg = Some(265.5);
    let out = pl.step(&o);
    let bearing = compass_of(V2::new(cfg.start.x_m, cfg.start.y_m) - V2::new(-60.0, 0.0));
    assert!(diff_deg(out.command.heading_deg, bearing).abs() < 1e-9);
}

#[test]
fn cage_brings_the_vehicle_back_from_outside() {
    let cfg = default_config();
    let east = V2::new(0.05, 0.0);
    let mut m = ScriptedMission::new(&cfg, None, V2::zeros());
    m.vehicle.current_mps = east;
    let mut cfg2 = cfg.clone();
    cfg2.start.x_m = 140.0;
    cfg2.start.y_m = 0.0;
    m.planner = Planner::new(&cfg2).unwrap();
    m.vehicle.p = V2::new(140.0, 0.0);
    m.step();
    // A navigation fix puts the vehicle 8 m outside, heading away: the turn
    // back (radius 17 m) stays inside the 30 m abort distance.
    m.vehicle.p = V2::new(158.0, 0.0);
    m.vehicle.heading_deg = 90.0;
    let mut tally = EventTally::default();
    let mut back_at = None;
    for _ in 0..2000 {
        let tick = m.step();
        tally.add(&tick.output);
        assert_ne!(tick.output.behavior, Behavior::Aborted);
        if !tick.output.cage_active && tick.output.outside_m == 0.0 {
            back_at = Some(tick.t);
            break;
        }
    }
    assert!(back_at.is_some(), "vehicle never came back inside");
    assert_eq!(tally.cage_overrides, 1);
}

#[test]
fn same_inputs_give_bit_identical_commands() {
    let cfg = default_config();
    let run = || {
        let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 7);
        plume.gaps[0] = (50.0, 60.0);
        let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
        let mut out = Vec::new();
        m.run(Nanos::from_secs_f64(cfg.mission.time_limit_s), |t| {
            out.push((
                t.output.command.heading_deg.to_bits(),
                t.output.command.speed_mps.to_bits(),
                t.output.behavior,
            ))
        });
        out
    };
    let (a, b) = (run(), run());
    assert!(a.len() > 1000);
    assert_eq!(a, b);
}

#[test]
fn declaration_without_flyby_goes_straight_home() {
    let mut cfg = default_config();
    cfg.flyby = None;
    let plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 3);
    let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let mut tally = EventTally::default();
    let end = m.run(Nanos::from_secs_f64(cfg.mission.time_limit_s * 3.0), |t| {
        tally.add(&t.output)
    });
    assert_eq!(end, Behavior::Complete);
    assert_eq!(tally.entered(Behavior::FlyBy), 0);
    assert!(tally
        .switches
        .contains(&(Behavior::TrackOut, Behavior::GoToHome)));
}

#[test]
fn scripted_missions_declare_near_the_upflow_end_in_every_flow_direction() {
    let cfg = default_config();
    let area = Rect::of(&cfg.oparea);
    for flow_deg in [0.0, 45.0, 90.0, 135.0, 160.0, 200.0, 250.0, 300.0, 330.0] {
        for seed in [1u64, 2] {
            let (e, n) = cpt_protocol::angle::unit_of_compass_deg(flow_deg);
            let up = -V2::new(e, n);
            let (_, room) = area.shrunk(15.0).chord(V2::zeros(), up);
            let mut plume = CorridorPlume::new(up * (0.8 * room), flow_deg, seed);
            plume.gaps[0] = (60.0, 72.0);
            let end = plume.upflow_end();
            let down = plume.down;
            let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
            let mut tally = EventTally::default();
            let last = m.run(Nanos::from_secs(5400), |t| tally.add(&t.output));
            assert_eq!(
                last,
                Behavior::Complete,
                "flow {flow_deg} seed {seed}: {tally:?}"
            );
            let d = tally.declared.unwrap() - end;
            let along = d.dot(&down);
            assert!(
                along.abs() < 5.0 && d.norm() < 10.0,
                "flow {flow_deg} seed {seed}: {along:.1} m along, {:.1} m in all",
                d.norm()
            );
        }
    }
}

#[test]
fn a_contact_lost_off_upflow_adds_no_declaration_point() {
    let cfg = default_config();
    let tol = cfg.declaration.max_heading_off_upflow_deg.unwrap();
    let east = V2::new(0.05, 0.0); // upflow is west, 270
                                   // (vehicle heading at the last detection, listed?)
    for (heading, listed) in [(270.0, true), (270.0 + tol - 1.0, true), (180.0, false)] {
        let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
        let mut o = obs(1.0, V2::new(0.0, 0.0), east, 5.0);
        o.heading_deg = Some(heading);
        pl.step(&o);
        pl.step(&obs(1.1, V2::new(-0.1, 0.0), east, 0.0));
        let out = pl.step(&obs(
            1.0 + cfg.track.lambda_s,
            V2::new(-15.0, 0.0),
            east,
            0.0,
        ));
        let ev = out.events.as_slice();
        assert_eq!(
            ev.iter()
                .any(|e| matches!(e, Event::DeclarationPoint { .. })),
            listed,
            "heading {heading}: {ev:?}"
        );
        assert_eq!(pl.declaration_list().len(), usize::from(listed));
        assert_eq!(
            ev.iter()
                .any(|e| matches!(e, Event::DeclarationPointSkipped { .. })),
            !listed
        );
    }
}

#[test]
fn the_papers_rule_lists_every_episode() {
    let mut cfg = default_config();
    cfg.declaration.max_heading_off_upflow_deg = None;
    let east = V2::new(0.05, 0.0);
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
    let mut o = obs(1.0, V2::new(0.0, 0.0), east, 5.0);
    o.heading_deg = Some(90.0); // flying downflow
    pl.step(&o);
    pl.step(&obs(1.1, V2::new(0.1, 0.0), east, 0.0));
    pl.step(&obs(
        1.0 + cfg.track.lambda_s,
        V2::new(15.0, 0.0),
        east,
        0.0,
    ));
    assert_eq!(pl.declaration_list().len(), 1);
}

#[test]
fn a_brief_dropout_keeps_the_track_out_side_and_a_long_cast_alternates_it() {
    let cfg = default_config();
    let east = V2::new(0.05, 0.0);
    let (mut pl, _) = planner_in_find(&cfg, V2::new(0.0, 0.0), east);
    let mut t = 1.0;
    let mut step = |pl: &mut Planner, dt: f64, c: f64| {
        t += dt;
        pl.step(&obs(t, V2::new(-t, 0.0), east, c));
    };
    step(&mut pl, 0.1, 5.0);
    step(&mut pl, 0.1, 0.0); // first loss
    let first = pl.track_state().side();
    step(&mut pl, 0.1, 5.0); // regained after 0.1 s: a dropout
    step(&mut pl, 0.1, 0.0);
    assert_eq!(
        pl.track_state().side(),
        first,
        "dropout must not flip the side"
    );
    step(&mut pl, cfg.track.lambda_s * 0.6, 0.0); // a long cast
    step(&mut pl, 0.1, 5.0);
    step(&mut pl, 0.1, 0.0);
    assert_eq!(
        pl.track_state().side(),
        -first,
        "after a long cast, counter-turn"
    );
}

fn listed(out: &Output) -> Option<V2> {
    out.events.as_slice().iter().find_map(|e| match e {
        Event::DeclarationPoint { at, .. } => Some(*at),
        _ => None,
    })
}

/// Detect at `p` at `t`, then lose contact: the sample 0.1 s later is
/// below the threshold.
fn contact_then_loss(pl: &mut Planner, t: f64, p: V2, flow: V2) {
    pl.step(&obs(t, p, flow, 5.0));
    let out = pl.step(&obs(t + 0.1, p - V2::new(0.1, 0.0), flow, 0.0));
    assert_eq!(out.behavior, Behavior::TrackOut);
}

#[test]
fn a_loss_lists_its_point_after_point_after_loss_s_even_when_contact_returns_within_lambda() {
    let east = V2::new(0.05, 0.0);
    let mut cfg = default_config();
    cfg.declaration.max_heading_off_upflow_deg = None;
    cfg.track.lambda_s = 20.0;
    cfg.declaration.point_after_loss_s = Some(3.0);
    let (mut pl, _) = planner_in_find(&cfg, V2::zeros(), east);
    contact_then_loss(&mut pl, 1.0, V2::zeros(), east);
    // A dropout shorter than 3 s lists nothing.
    let out = pl.step(&obs(3.0, V2::new(-3.0, 0.0), east, 0.0));
    assert_eq!(listed(&out), None);
    // At 3 s of loss the last detection point joins the list, once.
    let out = pl.step(&obs(4.0, V2::new(-4.5, 0.0), east, 0.0));
    assert_eq!(listed(&out), Some(V2::zeros()));
    assert_eq!(
        out.behavior,
        Behavior::TrackOut,
        "still casting within lambda"
    );
    let out = pl.step(&obs(5.0, V2::new(-6.0, 0.0), east, 0.0));
    assert_eq!(listed(&out), None, "a loss lists its point once");
    // Contact within lambda, then a second loss: a second point.
    contact_then_loss(&mut pl, 6.0, V2::new(-8.0, 0.0), east);
    let out = pl.step(&obs(9.2, V2::new(-12.0, 0.0), east, 0.0));
    assert_eq!(listed(&out), Some(V2::new(-8.0, 0.0)));
    assert_eq!(pl.declaration_list().len(), 2);
}

#[test]
fn without_point_after_loss_s_only_a_loss_that_ends_the_episode_lists_a_point() {
    let east = V2::new(0.05, 0.0);
    let mut cfg = default_config();
    cfg.declaration.max_heading_off_upflow_deg = None;
    cfg.declaration.point_after_loss_s = None;
    let lambda = cfg.track.lambda_s;
    let (mut pl, _) = planner_in_find(&cfg, V2::zeros(), east);
    contact_then_loss(&mut pl, 1.0, V2::zeros(), east);
    let out = pl.step(&obs(1.0 + lambda * 0.9, V2::new(-9.0, 0.0), east, 0.0));
    assert_eq!(listed(&out), None);
    let out = pl.step(&obs(1.0 + lambda, V2::new(-10.0, 0.0), east, 0.0));
    assert_eq!(listed(&out), Some(V2::zeros()));
    assert!(switched_to(&out, Behavior::Reacquire));
}

#[test]
fn the_paper_preset_lists_every_track_in_end_at_once() {
    let east = V2::new(0.05, 0.0);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission-paper.toml");
    let cfg = MissionConfig::load(&path).expect("the paper preset is valid");
    assert_eq!(cfg.declaration.point_after_loss_s, Some(0.0));
    assert_eq!(cfg.declaration.max_heading_off_upflow_deg, None);
    let (mut pl, _) = planner_in_find(&cfg, V2::zeros(), east);
    pl.step(&obs(1.0, V2::zeros(), east, 5.0));
    let out = pl.step(&obs(1.1, V2::new(-0.1, 0.0), east, 0.0));
    assert_eq!(out.behavior, Behavior::TrackOut);
    assert_eq!(listed(&out), Some(V2::zeros()));
}

#[test]
fn verification_asks_for_its_altitude_once_the_map_has_narrowed_down_and_never_after_the_declaration(
) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
    let mut cfg = MissionConfig::load(&path).unwrap();
    cfg.verify = Some(cpt_protocol::config::Verify {
        altitude_m: 1.0,
        min_altitude_m: 0.8,
        region_m2: 2000.0,
    });
    let plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 1);
    let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    let (mut before, mut during, mut after) = (0u32, 0u32, 0u32);
    let mut declared = false;
    let mut first_request = None;
    let end = m.run(Nanos::from_secs_f64(cfg.mission.time_limit_s * 3.0), |t| {
        let out = &t.output;
        let asked = out.command.altitude_m;
        if declared {
            after += u32::from(asked.is_some());
        } else if let Some(h) = asked {
            assert_eq!(h, 1.0);
            assert!(out.behavior.listens(), "{:?} asked for {h}", out.behavior);
            during += 1;
            first_request.get_or_insert(t.t);
        } else if first_request.is_none() {
            before += 1;
        }
        declared |= out
            .events
            .as_slice()
            .iter()
            .any(|e| matches!(e, Event::SourceDeclared { .. }));
    });
    assert_eq!(end, Behavior::Complete);
    assert!(declared, "the map declared");
    assert!(
        before > 100 && during > 10,
        "{before} ticks before, {during} verifying"
    );
    assert_eq!(after, 0, "altitude asked for after the declaration");
    let planner = Planner::new(&cfg).unwrap();
    assert_eq!(planner.safe_command().altitude_m, None);
}

/// The information pattern's legs: transects across the flow, through and
/// upflow of the candidate, each flown from its end nearer the vehicle,
/// and legs along the flow past it; every end inside the OpArea (less the
/// capture radius, as every waypoint) however near a corner the candidate
/// lies.
#[test]
fn reacquire_transects_lie_across_the_flow_and_inside_the_oparea() {
    let mut cfg = default_config();
    cfg.reacquire.pattern = cpt_protocol::config::ReacquirePattern::Information;
    let r = Reacquire::new(&cfg);
    let inside = Rect::of(&cfg.oparea).shrunk(cfg.reacquire.capture_radius_m);
    let a = &cfg.oparea;
    for (flow, center) in [
        (V2::new(1.0, 0.0), V2::new(0.0, 0.0)),
        (
            V2::new(0.6, -0.8),
            V2::new(a.x_max_m - 3.0, a.y_min_m + 2.0),
        ),
        (
            V2::new(-0.7, 0.7),
            V2::new(a.x_min_m + 1.0, a.y_max_m - 1.0),
        ),
    ] {
        let frame = FlowFrame::from_flow(flow).unwrap();
        let p = center + frame.down * 30.0;
        let legs: Vec<_> = r
            .candidates(p, center, &frame)
            .into_iter()
            .flatten()
            .collect();
        assert!(!legs.is_empty(), "no transect around {center:?}");
        let transects = r.candidates(p, center, &frame);
        for (k, (s, e)) in transects
            .iter()
            .enumerate()
            .filter_map(|(k, l)| Some((k, (*l)?)))
        {
            assert!(inside.contains(s) && inside.contains(e), "{s:?} -> {e:?}");
            if k < super::behaviors::TRANSECTS {
                let along = (e - s).normalize().dot(&frame.down);
                // Clamping into the area may tilt a transect, never along it.
                assert!(along.abs() < 0.8, "transect along the flow: {along}");
                assert!((s - p).norm() <= (e - p).norm() + 1e-9);
            }
        }
    }
    // Through the candidate and upflow of it: the middle of the unclamped
    // set spans from two steps downflow to five upflow.
    let frame = FlowFrame::from_flow(V2::new(1.0, 0.0)).unwrap();
    let mids: Vec<f64> = r
        .candidates(V2::new(50.0, 0.0), V2::zeros(), &frame)
        .into_iter()
        .take(super::behaviors::TRANSECTS)
        .flatten()
        .map(|(s, e)| 0.5 * (s.x + e.x))
        .collect();
    assert_eq!(mids.len(), super::behaviors::TRANSECTS);
    let step = super::behaviors::TRANSECT_STEP_M;
    assert!(
        (mids[0] - 2.0 * step).abs() < 1e-9 && (mids[mids.len() - 1] + 5.0 * step).abs() < 1e-9
    );
}
