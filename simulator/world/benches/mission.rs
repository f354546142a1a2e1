//! Cost of a paper-scale mission: OpArea 300 x 100 m, 5 cm/s, >= 10 000 live
//! filaments (the default scenario with its release rate raised), 1800 s
//! simulated, the vehicle flying a fixed zigzag, one concentration query per
//! fluorometer sample. Prints seconds per mission (CPU time of this thread,
//! one core) and filament-steps per second; the spin-up (plume history
//! before mission time 0) is reported separately.
//!
//! `cargo bench -p cpt-simulator --bench mission`

// A benchmark times the pure code against the wall clock, outside the
// purity rules of the crate it measures.
#![allow(clippy::disallowed_methods)]

use std::path::Path;
use std::time::Instant;

use cpt_protocol::config::MissionConfig;
use cpt_protocol::Command;
use cpt_simulator::{Scenario, World};

/// Release rate that gives about 11 000 live filaments at 5 cm/s.
const RELEASE_RATE_HZ: f64 = 3.5;
const MISSION_S: f64 = 1800.0;
const MISSIONS: u64 = 3;

/// CPU time of this thread (Linux), falling back to wall time.
fn cpu_s(wall: &Instant) -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or_else(|| wall.elapsed().as_secs_f64(), |ns| ns * 1e-9)
}

/// Fixed zigzag: 40 s legs alternating 30 deg either side of east or west,
/// reversing near the OpArea's x edges.
struct Zigzag {
    eastward: bool,
}

impl Zigzag {
    fn command(&mut self, t_s: f64, x_m: f64) -> Command {
        if x_m > 120.0 {
            self.eastward = false;
        } else if x_m < -120.0 {
            self.eastward = true;
        }
        let base = if self.eastward { 90.0 } else { 270.0 };
        let side = if ((t_s / 40.0) as u64).is_multiple_of(2) {
            30.0
        } else {
            -30.0
        };
        Command {
            heading_deg: cpt_protocol::angle::wrap_deg_360(base + side),
            speed_mps: 1.5,
            altitude_m: None,
        }
    }
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mission = MissionConfig::load(&root.join("mission.toml")).unwrap_or_else(|e| panic!("{e}"));
    let mut scenario = Scenario::load_for(&root.join("scenarios/default.toml"), &mission)
        .unwrap_or_else(|e| panic!("{e}"));
    scenario.plume.release_rate_hz = RELEASE_RATE_HZ;
    scenario.plume.max_filaments = Some(100_000);

    println!(
        "mission bench: OpArea 300 x 100 m, {:.0} cm/s toward {:.0} deg, release {} /s, {} s per mission, fluorometer {} Hz, kernels {:?}",
        scenario.flow.mean_speed_mps * 100.0,
        scenario.flow.direction_deg,
        RELEASE_RATE_HZ,
        MISSION_S,
        mission.rates.fluorometer_hz,
        cpt_simulator::isa::Isa::detect(),
    );
    // Seconds per mission, and the same scaled to 10 000 live filaments
    // (the seeds' meanders give 10.7k-14k).
    let mut per_mission = Vec::new();
    let mut per_10k = Vec::new();
    for seed in 1..=MISSIONS {
        let wall = Instant::now();
        let c0 = cpu_s(&wall);
        let mut w = World::new(&mission, &scenario, seed).unwrap_or_else(|e| panic!("{e}"));
        let c1 = cpu_s(&wall);
        let spinup_live = w.plume().live();

        let steps = (MISSION_S / w.dt().as_secs_f64()).round() as usize;
        let mut zig = Zigzag { eastward: false };
        let mut filament_steps = 0u64;
        let mut plume_steps = 0u64;
        let mut queries = 0u64;
        let mut detections = 0u64;
        let mut min_live = usize::MAX;
        let mut last_plume_t = w.plume().time_s();
        let threshold = mission.detection.threshold;
        for _ in 0..steps {
            let v = w.vehicle();
            let cmd = zig.command(w.time().as_secs_f64(), v.x_m);
            let live = w.plume().live();
            let r = w.step(&cmd);
            if w.plume().time_s() != last_plume_t {
                last_plume_t = w.plume().time_s();
                filament_steps += live as u64;
                plume_steps += 1;
                min_live = min_live.min(live);
            }
            if let Some(f) = r.fluorometer {
                queries += 1;
                detections += u64::from(f.concentration >= threshold);
            }
        }
        let c2 = cpu_s(&wall);
        let mission_s = c2 - c1;
        per_mission.push(mission_s);
        let mean_live = filament_steps as f64 / plume_steps as f64;
        per_10k.push(mission_s * 10_000.0 / mean_live);
        let counts = w.plume().counts();
        println!(
            "seed {seed}: spin-up {:.0} s simulated in {:.3} s ({} live after); mission {:.3} s CPU ({:.3} s wall) for {} filament-steps = {:.2e} filament-steps/s; live {}..{}, capped {}; {} fluorometer queries, {} detections",
            w.spinup_s(),
            c1 - c0,
            spinup_live,
            mission_s,
            wall.elapsed().as_secs_f64() - (c1 - c0),
            filament_steps,
            filament_steps as f64 / mission_s,
            min_live,
            counts.live,
            counts.capped,
            queries,
            detections,
        );
    }
    let range = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        format!("{:.3}-{:.3} s", v[0], v[v.len() - 1])
    };
    println!(
        "per 1800 s mission: {} over seeds 1-{MISSIONS}; scaled to 10 000 live filaments: {} (target <= 0.4 s)",
        range(&mut per_mission),
        range(&mut per_10k)
    );
}
