//! Plume-only throughput, for the side-by-side with pompy
//! (scripts/pompy_bench.py): the default scenario's plume (5 cm/s, 3-D
//! dispersion, meander on) held at about `--filaments` live filaments,
//! advanced `--steps` steps of 1 s (plume + flow field, no queries).
//! Prints `cpt filament-steps/s: <value>`.
//!
//! `cargo bench -p cpt-simulator --bench filaments -- --filaments 10000 --steps 300`

use std::path::Path;
use std::time::Instant;

use cpt_protocol::config::MissionConfig;
use cpt_simulator::flow::FlowField;
use cpt_simulator::plume::Plume;
use cpt_simulator::Scenario;

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let target = arg("--filaments", 10_000);
    let steps = arg("--steps", 300);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let mission = MissionConfig::load(&root.join("mission.toml")).unwrap_or_else(|e| panic!("{e}"));
    let mut s = Scenario::load_for(&root.join("scenarios/default.toml"), &mission)
        .unwrap_or_else(|e| panic!("{e}"));
    // Steady population ~ n * mean residence (~3100 s at 5 cm/s here).
    s.plume.release_rate_hz = target as f64 / 3100.0;
    s.plume.max_filaments = Some((2 * target) as u32);
    let dt = s.plume.step_s;
    let mut flow = FlowField::new(&mission.oparea, &s.flow, dt, 0.0, 1);
    let mut plume = Plume::new(&mission.oparea, &s.flow, &s.plume, dt, 0.0, 1);
    while plume.live() < target && plume.time_s() < 50_000.0 {
        plume.step(&flow);
        flow.advance();
    }
    let t = Instant::now();
    let mut fs = 0u64;
    for _ in 0..steps {
        fs += plume.live() as u64;
        plume.step(&flow);
        flow.advance();
    }
    let e = t.elapsed().as_secs_f64();
    println!(
        "cpt: {} live filaments, {steps} steps of {dt} s in {e:.3} s",
        plume.live()
    );
    println!("cpt filament-steps/s: {:.4e}", fs as f64 / e);
}
