//! The hot loop never allocates: a counting global allocator watches
//! thousands of steady-state steps.

mod common;

use cpt_protocol::Command;
use cpt_simulator::scenario::Meander;
use cpt_simulator::World;

#[global_allocator]
static GLOBAL: cpt_testkit::CountingAlloc = cpt_testkit::CountingAlloc;

#[test]
fn stepping_the_world_allocates_nothing() {
    let m = common::mission();
    let mut s = common::base();
    s.flow.meander = Some(Meander {
        corner_std_fraction: Some(0.5),
        corner_std_mps: None,
        period_s: 300.0,
        damping: 0.3,
    });
    s.flow.tide_rotation_dph = Some(10.0);
    let mut w = World::new(&m, &s, 1).unwrap();
    let mut seen = 0usize;
    let ((), allocations) = cpt_testkit::allocations_during(|| {
        for k in 0..5000 {
            let cmd = Command {
                heading_deg: if (k / 200) % 2 == 0 { 250.0 } else { 340.0 },
                speed_mps: 1.5,
                altitude_m: None,
            };
            let r = w.step(&cmd);
            seen += usize::from(r.fluorometer.is_some());
            std::hint::black_box(w.concentration_at(-60.0, 0.0, 2.0));
        }
    });
    assert!(seen > 0);
    assert_eq!(allocations, 0, "{allocations} allocations in 5000 steps");
}
