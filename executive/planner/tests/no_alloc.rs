//! The planner allocates nothing per tick: a counting global allocator
//! watches 10 000 steady-state ticks of each of two scripted missions (after the
//! planner and the world are built) and must see zero allocations, the
//! source-likelihood map's updates included.

use cpt_planner::scripted::{CorridorPlume, ScriptedMission};
use cpt_planner::{Behavior, V2};
use cpt_protocol::MissionConfig;

#[global_allocator]
static GLOBAL: cpt_testkit::CountingAlloc = cpt_testkit::CountingAlloc;

#[test]
fn planner_ticks_allocate_nothing() {
    let path = cpt_testkit::config_dir().join("mission.toml");
    let cfg = MissionConfig::load(&path).unwrap();
    assert!(
        cfg.map.is_some(),
        "the shipped mission runs the source-likelihood map"
    );
    let mut estimates = 0;
    // The shipped mission listens in transit and meets this plume on the
    // way; the paper's transit (not listening) reaches Find-Plume first.
    let mut quiet = cfg.clone();
    quiet.find.listen_in_transit = false;
    let mut missions = [&cfg, &quiet].map(|c| {
        let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 11);
        plume.gaps[0] = (60.0, 72.0);
        ScriptedMission::new(c, Some(plume), V2::zeros())
    });
    let mut seen = [false; Behavior::ALL.len()];

    let ((), allocations) = cpt_testkit::allocations_during(|| {
        for mission in missions.iter_mut() {
            for _ in 0..10_000 {
                let tick = mission.step();
                seen[tick.output.behavior as usize] = true;
                estimates += tick
                    .output
                    .events
                    .as_slice()
                    .iter()
                    .filter(|e| matches!(e, cpt_planner::Event::MapEstimate { .. }))
                    .count();
            }
        }
    });

    assert_eq!(allocations, 0, "allocations in 2 x 10 000 ticks");
    assert!(estimates > 100, "the map updated {estimates} times");
    // The ticks covered the search, not just a transit.
    for b in [
        Behavior::FindPlume,
        Behavior::TrackIn,
        Behavior::TrackOut,
        Behavior::Reacquire,
    ] {
        assert!(
            seen[b as usize],
            "{b:?} not reached in 2 x 10 000 ticks: {seen:?}"
        );
    }
}
