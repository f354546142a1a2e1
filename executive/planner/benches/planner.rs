//! Planner cost per tick: `cargo bench -p cpt-planner --bench planner`.
//!
//! Records the observations of scripted missions (corridor plume, kinematic
//! vehicle; every behavior is visited), then replays them through fresh
//! planners and times batches of ticks. Prints the median and p99 of the
//! per-tick cost over batches, and the same for a baseline in the same run:
//! a bare Go-To (one atan2 per tick), so the figure can be read as a ratio
//! on a noisy machine. Target: p99 <= 2 us per tick without the map.
//! Then the shipped mission with its source-likelihood map: the tick with
//! the map, and the map's own cost per reading (one a second) and per
//! estimate (every cell, every 5 s), timed call by call.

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
    let with_map = MissionConfig::load(&path).expect("config/mission.toml");
    let mut without = with_map.clone();
    without.map = None;
    without.declaration.rule = cpt_protocol::config::DeclarationRule::Paper;
    without.declaration.at_time_s = None;
    // The list rules look for one source (several need the map).
    without.declaration.max_sources = 1;
    without.declaration.search_after_last_s = None;
    println!("without the map (paper rule):");
    ticks(&without);
    println!("with the source-likelihood map (config/mission.toml):");
    ticks(&with_map);
    split(&with_map);
    // Reacquire's information pattern: the transect choice is deferred
    // work too (post_step).
    let mut informed = with_map.clone();
    informed.reacquire.pattern = cpt_protocol::config::ReacquirePattern::Information;
    println!("with the map and Reacquire's information pattern:");
    split(&informed);
    map_costs(&with_map);
    // The baseline: the map's paths straight up the current flow, before
    // they followed the flow's history.
    let mut straight = with_map.clone();
    if let Some(m) = straight.map.as_mut() {
        m.history_segment_m = None;
    }
    println!("the same map with straight paths (the baseline, before the flow history):");
    map_costs(&straight);
}

/// With the map: the command path (`step`) and the deferred work
/// (`post_step`, which the executive runs after sending the command),
/// timed call by call (the timer's own cost, some tens of ns, included).
fn split(cfg: &MissionConfig) {
    let traces = traces(cfg);
    let mut step = Vec::new();
    let mut post = Vec::new();
    for _round in 0..5 {
        for obs in &traces {
            let mut planner = Planner::new(cfg).unwrap();
            for o in obs {
                let t0 = Instant::now();
                black_box(planner.step(black_box(o)));
                let t1 = Instant::now();
                planner.post_step();
                let t2 = Instant::now();
                step.push((t1 - t0).as_nanos() as f64);
                post.push((t2 - t1).as_nanos() as f64);
            }
        }
    }
    step.sort_by(f64::total_cmp);
    post.sort_by(f64::total_cmp);
    println!(
        "  command path (step)     median {:8.1} ns   p99 {:8.1} ns   p99.9 {:8.1} ns",
        percentile(&step, 0.5),
        percentile(&step, 0.99),
        percentile(&step, 0.999)
    );
    println!(
        "  deferred (post_step)    median {:8.1} ns   p99 {:8.1} ns   max {:8.1} us",
        percentile(&post, 0.5),
        percentile(&post, 0.99),
        post.last().copied().unwrap_or(0.0) / 1e3
    );
}

/// Observations of eight scripted missions (every behavior visited).
fn traces(cfg: &MissionConfig) -> Vec<Vec<Observation>> {
    let mut traces: Vec<Vec<Observation>> = Vec::new();
    for seed in 0..8 {
        let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, seed);
        plume.gaps[0] = (60.0, 72.0);
        let mut m = ScriptedMission::new(cfg, Some(plume), V2::zeros());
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
    traces
}

/// The map's cost per reading and per estimate, timed call by call over
/// the recorded missions.
fn map_costs(cfg: &MissionConfig) {
    use cpt_planner::map::SourceMap;
    let traces = traces(cfg);
    let mut reading = Vec::new();
    let mut estimate = Vec::new();
    for _round in 0..5 {
        for obs in &traces {
            let mut map = SourceMap::new(cfg).expect("a [map] section");
            let mut next_estimate = Nanos::ZERO;
            for o in obs {
                let (Some(p), Some(flow)) = (o.position_m, o.flow_mps) else {
                    continue;
                };
                let hit = o
                    .concentration
                    .is_some_and(|c| c >= cfg.detection.threshold);
                let t0 = Instant::now();
                map.record_flow(o.t, flow);
                let changed = map.observe(o.t, p, o.altitude_m, hit, flow);
                let dt = t0.elapsed().as_nanos() as f64;
                if changed {
                    reading.push(dt);
                }
                if o.t >= next_estimate {
                    next_estimate = o.t.saturating_add(Nanos::from_secs(5));
                    let t0 = Instant::now();
                    black_box(map.update_estimate(o.t));
                    estimate.push(t0.elapsed().as_nanos() as f64);
                }
            }
        }
    }
    reading.sort_by(f64::total_cmp);
    estimate.sort_by(f64::total_cmp);
    let (nx, ny, _) = SourceMap::new(cfg).unwrap().shape();
    println!("  map ({nx} x {ny} cells):");
    println!(
        "    per reading         median {:8.1} us   p99 {:8.1} us   ({} readings)",
        percentile(&reading, 0.5) / 1e3,
        percentile(&reading, 0.99) / 1e3,
        reading.len()
    );
    println!(
        "    per estimate        median {:8.1} us   p99 {:8.1} us   ({} estimates)",
        percentile(&estimate, 0.5) / 1e3,
        percentile(&estimate, 0.99) / 1e3,
        estimate.len()
    );
}

fn ticks(cfg: &MissionConfig) {
    let traces = traces(cfg);
    let ticks: usize = traces.iter().map(|t| t.len()).sum();

    let mut per_tick = Vec::new();
    let mut baseline = Vec::new();
    for _round in 0..20 {
        for obs in &traces {
            let mut planner = Planner::new(cfg).unwrap();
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
    println!("  {} recorded ticks x 20 rounds, batches of {BATCH}", ticks);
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
        "  target p99 <= 2000 ns without the map: {}",
        if cfg.map.is_some() {
            "(not judged with the map)"
        } else if p99 <= 2000.0 {
            "met"
        } else {
            "MISSED"
        }
    );
}
