//! Plume-only throughput, for the side-by-side with pompy
//! (scripts/pompy_bench.py): the default scenario's plume (5 cm/s, 3-D
//! dispersion, meander on) held at about `--filaments` live filaments,
//! advanced `--steps` steps of 1 s (plume + flow field, no queries), for
//! every kernel variant this CPU runs (the portable one as the baseline).
//! Prints `cpt filament-steps/s: <value>` for the variant `cpt sim` uses.
//!
//! `cargo bench -p cpt-simulator --bench filaments -- --filaments 10000 --steps 300`

// A benchmark times the pure code against the wall clock, outside the
// purity rules of the crate it measures.
#![allow(clippy::disallowed_methods)]

use std::path::Path;
use std::time::Instant;

use cpt_protocol::config::MissionConfig;
use cpt_simulator::flow::FlowField;
use cpt_simulator::isa::Isa;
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
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mission = MissionConfig::load(&root.join("mission.toml")).unwrap_or_else(|e| panic!("{e}"));
    let mut s = Scenario::load_for(&root.join("scenarios/default.toml"), &mission)
        .unwrap_or_else(|e| panic!("{e}"));
    // Steady population ~ n * mean residence (~3100 s at 5 cm/s here).
    s.plume.release_rate_hz = target as f64 / 3100.0;
    s.plume.max_filaments = Some((2 * target) as u32);
    let dt = s.plume.step_s;
    // Every kernel variant this CPU runs, the portable one first as the
    // baseline of the same run; the last (the one `cpt sim` uses) is the
    // figure pompy_bench.py compares.
    let mut chosen = 0.0;
    let mut portable = None;
    for isa in Isa::available() {
        let mut flow = FlowField::new(&mission.oparea, &s.flow, dt, 0.0, 1);
        let mut plume = Plume::new(&mission.oparea, &s.flow, &s.plume, dt, 0.0, 1);
        plume.use_isa(isa);
        while plume.live() < target && plume.time_s() < 50_000.0 {
            plume.step(&flow);
            flow.advance();
        }
        // Timed in chunks: the median and the best chunk are robust to the
        // stalls of a shared machine.
        const CHUNKS: usize = 10;
        let per_chunk = steps.div_ceil(CHUNKS).max(1);
        let mut rates = Vec::new();
        let (mut fs, mut total_s) = (0u64, 0.0);
        let sorts0 = plume.sorts();
        for _ in 0..CHUNKS {
            let t = Instant::now();
            let mut chunk_fs = 0u64;
            for _ in 0..per_chunk {
                chunk_fs += plume.live() as u64;
                plume.step(&flow);
                flow.advance();
            }
            let e = t.elapsed().as_secs_f64();
            rates.push(chunk_fs as f64 / e);
            fs += chunk_fs;
            total_s += e;
        }
        rates.sort_by(f64::total_cmp);
        let rate = fs as f64 / total_s;
        let vs = portable.map_or(String::new(), |p: f64| {
            format!(" ({:.2}x portable)", rate / p)
        });
        println!(
            "cpt {isa:?}: {} live filaments, {} steps of {dt} s in {total_s:.3} s ({} bucket sorts); {rate:.3e} filament-steps/s{vs}; per chunk of {per_chunk} steps: median {:.3e}, best {:.3e}",
            plume.live(),
            per_chunk * CHUNKS,
            plume.sorts() - sorts0,
            rates[CHUNKS / 2],
            rates[CHUNKS - 1],
        );
        portable.get_or_insert(rate);
        chosen = rate;
    }
    println!("cpt filament-steps/s: {chosen:.4e}");
}
