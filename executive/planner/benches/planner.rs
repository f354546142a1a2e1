//! Planner cost per tick: `cargo bench -p cpt-planner --bench planner`.
//!
//! Records the observations of scripted missions (corridor plume, kinematic
//! vehicle; every behavior is visited), then replays them through fresh
//! planners and times batches of ticks. Prints the median and p99 of the
//! per-tick cost over batches, and the same for a baseline in the same run:
//! a bare Go-To (one atan2 per tick), so the figure can be read as a ratio
//! on a noisy machine. Target: median <= 2 us per tick.

// A benchmark times the pure code against the wall clock, outside the
// purity rules of the crate it measures.
#![allow(clippy::disallowed_methods)]

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use cpt_planner::scripted::{CorridorPlume, ScriptedMission};
use cpt_planner::Observation;
use cpt_planner::{Planner, V2};
use cpt_protocol::angle::compass_deg_of;
use cpt_protocol::{MissionConfig, Nanos};

const BATCH: usize = 200;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
    let cfg = MissionConfig::load(&path).expect("config/mission.toml");
    let mut traces: Vec<Vec<Observation>> = Vec::new();
    for seed in 0..8 {
        let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, seed);
        plume.gaps[0] = (60.0, 72.0);
        let mut m = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
        let mut obs = Vec::new();
        while m.t < Nanos::from_secs_f64(cfg.mission.time_limit_s) {
            let o = m.observe();
            obs.push(o);
            if m.step_with(&o).output.behavior.is_terminal() {
                break;
            }
        }
        traces.push(obs);
    }
    let ticks: usize = traces.iter().map(|t| t.len()).sum();

    let mut per_tick = Vec::new();
    let mut baseline = Vec::new();
    for _round in 0..20 {
        for obs in &traces {
            let mut planner = Planner::new(&cfg).unwrap();
            for chunk in obs.chunks(BATCH) {
                let t0 = Instant::now();
                for o in chunk {
                    black_box(planner.step(black_box(o)));
                }
                per_tick.push(t0.elapsed().as_nanos() as f64 / chunk.len() as f64);

                let target = V2::new(cfg.start.x_m, cfg.start.y_m);
                let t0 = Instant::now();
                for o in chunk {
                    let p = black_box(o).position_m.unwrap_or_default();
                    let d = target - p;
                    black_box(compass_deg_of(d.x, d.y));
                }
                baseline.push(t0.elapsed().as_nanos() as f64 / chunk.len() as f64);
            }
        }
    }
    per_tick.sort_by(f64::total_cmp);
    baseline.sort_by(f64::total_cmp);
    let (p50, p99) = (percentile(&per_tick, 0.5), percentile(&per_tick, 0.99));
    let (b50, b99) = (percentile(&baseline, 0.5), percentile(&baseline, 0.99));
    println!(
        "planner: {} recorded ticks x 20 rounds, batches of {BATCH}",
        ticks
    );
    println!(
        "  planner tick        median {:8.1} ns   p99 {:8.1} ns",
        p50, p99
    );
    println!(
        "  baseline (Go-To)    median {:8.1} ns   p99 {:8.1} ns",
        b50, b99
    );
    println!("  ratio planner/base  median {:8.1}x", p50 / b50);
    println!(
        "  target median <= 2000 ns: {}",
        if p50 <= 2000.0 { "met" } else { "MISSED" }
    );
}
