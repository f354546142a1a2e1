//! Same seed → bit-identical; commands never change the plume.

mod common;

use cpt_protocol::Command;
use cpt_simulator::scenario::Meander;
use cpt_simulator::{Readings, World};

fn scenario() -> cpt_simulator::Scenario {
    let mut s = common::base();
    s.flow.meander = Some(Meander {
        corner_std_fraction: Some(0.5),
        corner_std_mps: None,
        period_s: 300.0,
        damping: 0.3,
    });
    s.plume.spinup_s = Some(300.0);
    s
}

fn zigzag(k: usize) -> Command {
    Command {
        heading_deg: if (k / 300).is_multiple_of(2) {
            250.0
        } else {
            340.0
        },
        speed_mps: 1.5,
        altitude_m: None,
    }
}

fn fingerprint(w: &World) -> Vec<u64> {
    let f = w.plume().filaments();
    f.iter()
        .flat_map(|p| [p.x_m, p.y_m, p.z_m, p.birth_s])
        .map(|v| v.to_bits())
        .chain([w.true_flow_at(3.0, 4.0).east_mps.to_bits()])
        .collect()
}

fn run(seed: u64, cmd: impl Fn(usize) -> Command) -> (Vec<Readings>, Vec<u64>) {
    let m = common::mission();
    let mut w = World::new(&m, &scenario(), seed).unwrap();
    let r = (0..2000).map(|k| w.step(&cmd(k))).collect();
    (r, fingerprint(&w))
}

#[test]
fn the_same_seed_gives_bit_identical_readings_and_plume() {
    let (ra, pa) = run(42, zigzag);
    let (rb, pb) = run(42, zigzag);
    assert_eq!(pa, pb);
    let bits = |r: &[Readings]| -> Vec<u64> {
        r.iter()
            .flat_map(|x| {
                [
                    x.nav.map(|n| n.x_m.to_bits()),
                    x.heading.map(|h| h.heading_deg.to_bits()),
                    x.fluorometer.map(|f| f.concentration.to_bits()),
                    x.flow.map(|f| f.north_mps.to_bits()),
                ]
            })
            .flatten()
            .collect()
    };
    assert_eq!(bits(&ra), bits(&rb));
    let (_, pc) = run(43, zigzag);
    assert_ne!(pa, pc, "another seed, another plume");
}

#[test]
fn vehicle_commands_do_not_change_the_plume_or_the_flow() {
    let (_, flying) = run(5, zigzag);
    let (_, parked) = run(5, |_| Command::default());
    let (_, circling) = run(5, |k| Command {
        heading_deg: (k % 360) as f64,
        speed_mps: 2.0,
        altitude_m: None,
    });
    assert_eq!(flying, parked);
    assert_eq!(flying, circling);
}
