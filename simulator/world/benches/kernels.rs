//! Where a plume step's time goes, kernel by kernel: standard-normal draws
//! (the dispersion kicks, three per filament-step) by the scalar ziggurat
//! of `rng` (baseline, same run) and by every variant of the batched lanes
//! this CPU runs, in ns per normal; and one flow-field step (the default
//! scenario's grid) per variant, in µs. Best of several repetitions.
//!
//! `cargo bench -p cpt-simulator --bench kernels`

// A benchmark times the pure code against the wall clock, outside the
// purity rules of the crate it measures.
#![allow(clippy::disallowed_methods)]

use std::path::Path;
use std::time::Instant;

use cpt_protocol::config::MissionConfig;
use cpt_simulator::flow::FlowField;
use cpt_simulator::isa::Isa;
use cpt_simulator::normals::NormalLanes;
use cpt_simulator::rng::{Rng, Stream};
use cpt_simulator::Scenario;

/// Three kicks for 11 000 filaments: one step of the paper-scale mission.
const PER_STEP: usize = 33_000;
const STEPS: usize = 300;
const REPEATS: usize = 5;

fn best_ns_per_value(mut f: impl FnMut(&mut [f64])) -> f64 {
    let mut buf = vec![0.0; PER_STEP];
    let mut best = f64::INFINITY;
    let mut sink = 0.0;
    for _ in 0..REPEATS {
        let t = Instant::now();
        for _ in 0..STEPS {
            f(&mut buf);
            sink += buf[PER_STEP / 2];
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e9 / (PER_STEP * STEPS) as f64);
    }
    std::hint::black_box(sink);
    best
}

fn main() {
    let mut scalar = Rng::new(1, Stream::Dispersion);
    let base = best_ns_per_value(|b| {
        for x in b.iter_mut() {
            *x = scalar.normal();
        }
    });
    println!("normals: scalar ziggurat (baseline)   {base:6.2} ns/normal");
    for isa in Isa::available() {
        let mut lanes = NormalLanes::with_isa(1, Stream::Dispersion, isa);
        let ns = best_ns_per_value(|b| lanes.fill(b));
        println!(
            "normals: {:<28} {ns:6.2} ns/normal  ({:.1}x baseline)",
            format!("{isa:?} lanes"),
            base / ns
        );
    }

    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mission = MissionConfig::load(&root.join("mission.toml")).unwrap_or_else(|e| panic!("{e}"));
    let sc = Scenario::load_for(&root.join("scenarios/default.toml"), &mission)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut portable = None;
    for isa in Isa::available() {
        let mut f = FlowField::new(&mission.oparea, &sc.flow, sc.plume.step_s, 0.0, 1);
        f.use_isa(isa);
        let (nx, ny) = f.grid_size();
        let mut best = f64::INFINITY;
        for _ in 0..REPEATS {
            let t = Instant::now();
            for _ in 0..STEPS {
                f.advance();
            }
            best = best.min(t.elapsed().as_secs_f64() * 1e6 / STEPS as f64);
        }
        let vs = portable.map_or(String::new(), |p: f64| {
            format!("  ({:.1}x portable)", p / best)
        });
        println!(
            "flow step ({nx} x {ny} nodes, {} substeps): {:<9} {best:6.2} us{vs}",
            f.substeps(),
            format!("{isa:?}"),
        );
        portable.get_or_insert(best);
    }
}
