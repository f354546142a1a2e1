//! The source-likelihood map with several sources: after a declaration it
//! explains the readings the declared source accounts for and finds the
//! next source in what is left; one source stays one.

use cpt_planner::map::{MapEstimate, SourceMap};
use cpt_planner::V2;
use cpt_protocol::{MissionConfig, Nanos};

/// The shipped mission, looking for up to three sources.
fn mission() -> MissionConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
    let mut cfg = MissionConfig::load(&path).unwrap();
    cfg.declaration.max_sources = 3;
    cfg
}

/// True with probability `p` (xorshift64 on `rng`).
fn chance(rng: &mut u64, p: f64) -> bool {
    *rng ^= *rng << 13;
    *rng ^= *rng >> 7;
    *rng ^= *rng << 17;
    ((*rng >> 11) as f64 / (1u64 << 53) as f64) < p
}

/// Probability that a reading at `p` detects the plume of a bottom source
/// at `s` in water flowing east: a rise over 7 m, the width growing as
/// 1 + 1.5 a m², two readings in three on the axis.
fn p_detect(p: V2, s: V2) -> f64 {
    let (a, c) = (p.x - s.x, p.y - s.y);
    if a <= 0.0 {
        return 0.0;
    }
    let var = 1.0 + 1.5 * a;
    0.67 * (1.0 - (-(a / 7.0) * (a / 7.0)).exp()) * (-c * c / (2.0 * var)).exp()
}

/// A lawnmower survey of the OpArea (legs across the east-going flow every
/// 4 m, a reading every 2 m, one a second) over the plumes of `sources`,
/// whose dye adds: a reading detects unless every plume misses it.
fn survey(map: &mut SourceMap, t: &mut Nanos, rng: &mut u64, sources: &[V2]) {
    let flow = V2::new(0.05, 0.0);
    for leg in 0..60 {
        let x = -120.0 + 4.0 * leg as f64;
        for step in 0..46 {
            let y = -45.0 + 2.0 * step as f64;
            let p = V2::new(x, y);
            let miss: f64 = sources.iter().map(|s| 1.0 - p_detect(p, *s)).product();
            let hit = chance(rng, 1.0 - miss);
            *t = t.saturating_add(Nanos::from_secs(1));
            map.record_flow(*t, flow);
            map.observe(*t, p, None, hit, flow);
        }
    }
}

/// Finish a rebuild and make an estimate.
fn settle(map: &mut SourceMap, t: Nanos) -> MapEstimate {
    let mut calls = 0;
    while map.rebuilding() {
        map.catch_up();
        calls += 1;
        assert!(calls < 100_000, "the rebuild never ends");
    }
    map.update_estimate(t).expect("an estimate")
}

/// Declare the map's estimate: it explains readings from now on.
fn declare(map: &mut SourceMap, e: &MapEstimate) {
    map.explain(e.mean, e.region_m2);
    assert!(map.rebuilding() || e.detections == 0);
}

fn nearest(p: V2, sources: &[V2]) -> (usize, f64) {
    sources
        .iter()
        .enumerate()
        .map(|(i, s)| (i, (p - s).norm()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap()
}

fn threshold() -> f64 {
    mission().map.unwrap().extra_source_evidence_nats
}

/// The map places a bottom source a few metres downflow (the rise), and
/// a survey that never tracks up to it leaves that bias whole: within
/// this of the true one is found here (a mission's success radius is
/// 10 m; its readings near the source come from tracking to it).
const FOUND_M: f64 = 12.0;

#[test]
fn two_separated_sources_give_two_declarations_and_no_third() {
    let sources = [V2::new(-70.0, 20.0), V2::new(30.0, -25.0)];
    let mut map = SourceMap::new(&mission()).unwrap();
    let (mut t, mut rng) = (Nanos::ZERO, 0x9e37_79b9_7f4a_7c15u64);
    survey(&mut map, &mut t, &mut rng, &sources);
    let first = settle(&mut map, t);
    let (i, err) = nearest(first.mean, &sources);
    assert!(
        err < FOUND_M,
        "first estimate {:?} is {err:.1} m from source {i}",
        first.mean
    );
    declare(&mut map, &first);

    let second = settle(&mut map, t);
    let (j, err) = nearest(second.mean, &sources);
    assert_ne!(
        i, j,
        "the second estimate {:?} is the first source again",
        second.mean
    );
    assert!(
        err < FOUND_M,
        "second estimate {:?} is {err:.1} m from source {j}",
        second.mean
    );
    assert!(
        second.evidence_nats >= threshold(),
        "evidence for the second source {:.1} nats, below {}",
        second.evidence_nats,
        threshold()
    );
    declare(&mut map, &second);

    let third = settle(&mut map, t);
    assert!(
        third.evidence_nats < threshold(),
        "evidence for a third source {:.1} nats at {:?}",
        third.evidence_nats,
        third.mean
    );
    assert!(!map.ready_to_declare(t.saturating_add(Nanos::from_secs(1000))));
}

#[test]
fn one_source_stays_one_however_long_the_search_goes_on() {
    let sources = [V2::new(-40.0, 5.0)];
    let mut map = SourceMap::new(&mission()).unwrap();
    let (mut t, mut rng) = (Nanos::ZERO, 0x2545_f491_4f6c_dd1du64);
    survey(&mut map, &mut t, &mut rng, &sources);
    let first = settle(&mut map, t);
    assert!(nearest(first.mean, &sources).1 < FOUND_M);
    declare(&mut map, &first);
    for round in 0..4 {
        let e = settle(&mut map, t);
        assert!(
            e.evidence_nats < threshold(),
            "round {round}: evidence for a second source {:.1} nats at {:?}",
            e.evidence_nats,
            e.mean
        );
        assert!(
            !map.ready_to_declare(t),
            "round {round}: ready to declare a phantom"
        );
        // The detections the declared source explains are not counted
        // toward another's.
        assert!(map.explained_detections() > 0);
        survey(&mut map, &mut t, &mut rng, &sources);
    }
}

#[test]
fn a_source_directly_upflow_of_a_declared_one_is_still_found() {
    // The east-going plume of the upflow source runs over the other one,
    // which the vehicle met first and declared.
    let sources = [V2::new(-80.0, 0.0), V2::new(10.0, 0.0)];
    let mut map = SourceMap::new(&mission()).unwrap();
    let (mut t, mut rng) = (Nanos::ZERO, 0x0123_4567_89ab_cdefu64);
    map.explain(sources[1] + V2::new(5.0, 0.0), 250.0);
    survey(&mut map, &mut t, &mut rng, &sources);
    let e = settle(&mut map, t);
    let (j, err) = nearest(e.mean, &sources);
    assert_eq!(
        j, 0,
        "the estimate {:?} is the declared source again",
        e.mean
    );
    assert!(
        err < FOUND_M,
        "estimate {:?} is {err:.1} m from the upflow source",
        e.mean
    );
    assert!(e.evidence_nats >= threshold());
}

#[test]
fn detections_on_a_declared_plume_are_explained_and_others_are_not() {
    let sources = [V2::new(-40.0, 5.0)];
    let mut map = SourceMap::new(&mission()).unwrap();
    let (mut t, mut rng) = (Nanos::ZERO, 7u64);
    survey(&mut map, &mut t, &mut rng, &sources);
    let flow = V2::new(0.05, 0.0);
    assert!(
        !map.explained_at(V2::new(0.0, 5.0), flow),
        "nothing is explained before a declaration"
    );
    let first = settle(&mut map, t);
    declare(&mut map, &first);
    settle(&mut map, t);
    assert!(
        map.explained_at(V2::new(0.0, 5.0), flow),
        "40 m down the declared plume"
    );
    assert!(
        !map.explained_at(V2::new(0.0, -40.0), flow),
        "45 m across it"
    );
    assert!(!map.explained_at(V2::new(-80.0, 5.0), flow), "upflow of it");
}

#[test]
fn one_source_mission_keeps_no_readings_and_explains_nothing() {
    let mut cfg = mission();
    cfg.declaration.max_sources = 1;
    let sources = [V2::new(-40.0, 5.0)];
    let mut one = SourceMap::new(&cfg).unwrap();
    let mut three = SourceMap::new(&mission()).unwrap();
    let (mut t1, mut r1) = (Nanos::ZERO, 11u64);
    let (mut t3, mut r3) = (Nanos::ZERO, 11u64);
    survey(&mut one, &mut t1, &mut r1, &sources);
    survey(&mut three, &mut t3, &mut r3, &sources);
    // Until a declaration both maps are the same, bit for bit.
    assert_eq!(one.log_posterior(), three.log_posterior());
    let e = settle(&mut one, t1);
    one.explain(e.mean, e.region_m2);
    assert!(!one.rebuilding(), "a one-source map has nothing to rebuild");
    assert_eq!(one.explained_sources(), 0);
}
