//! The rise prior of the source-likelihood map, measured on the simulated
//! plume: `cargo run --release -p cpt-simulator --example probe_plume --
//! [FLOW_MPS]` (default 0.05). The paper_water water at that flow speed
//! (turbulence scaled as the campaign scales it), a bottom source at
//! (-100, 40) flowing toward 135 deg, probed every 2 s of 4000 s at fixed
//! points along and across the plume at 1, 1.5 and 2 m altitude; prints the
//! share of probes at or above the default mission's threshold (0.1).
//! A calibration tool, outside the test run.
use cpt_protocol::config::MissionConfig;
use cpt_protocol::Command;
use cpt_simulator::{Scenario, World};
use std::path::Path;
fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let m = MissionConfig::load(&root.join("mission.toml")).unwrap();
    let speed: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.05);
    let mut s = Scenario::load_for(&root.join("campaigns/paper_water.toml"), &m).unwrap();
    // The campaign's scaling, applied by hand at a fixed geometry.
    s.campaign = None;
    let k = speed / s.flow.mean_speed_mps;
    s.plume.sigma_v_m_per_sqrt_s *= k.sqrt();
    s.plume.sigma_z_m_per_sqrt_s *= k.sqrt();
    s.plume.release_rate_hz *= k;
    s.flow.diffusivity_m2ps *= k;
    s.flow.mean_speed_mps = speed;
    s.plume.source_x_m = -100.0;
    s.plume.source_y_m = 40.0;
    let mut w = World::new(&m, &s, 3).unwrap();
    let (ue, un) = (135f64.to_radians().sin(), 135f64.to_radians().cos());
    let (ce, cn) = (-un, ue);
    let dists = [
        2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0, 100.0, 120.0,
    ];
    let crosses = [0.0, 3.0, 6.0, 10.0, 15.0];
    let alts = [1.0, 1.5, 2.0];
    let mut hits = vec![0u32; dists.len() * crosses.len() * alts.len()];
    let mut n = 0u32;
    let hold = Command {
        heading_deg: 0.0,
        speed_mps: 0.0,
        altitude_m: None,
    };
    for step in 0..40000 {
        w.step(&hold);
        if step % 20 != 0 {
            continue;
        }
        n += 1;
        for (ia, &a) in alts.iter().enumerate() {
            for (id, &d) in dists.iter().enumerate() {
                for (ic, &c) in crosses.iter().enumerate() {
                    let x = -100.0 + ue * d + ce * c;
                    let y = 40.0 + un * d + cn * c;
                    if w.concentration_at(x, y, a) >= 0.1 {
                        hits[(ia * dists.len() + id) * crosses.len() + ic] += 1;
                    }
                }
            }
        }
    }
    for (ia, a) in alts.iter().enumerate() {
        println!("altitude {a} (P(c>=0.1), rows distance, cols cross {crosses:?})");
        for (id, d) in dists.iter().enumerate() {
            let row: Vec<String> = (0..crosses.len())
                .map(|ic| {
                    format!(
                        "{:.3}",
                        hits[(ia * dists.len() + id) * crosses.len() + ic] as f64 / n as f64
                    )
                })
                .collect();
            println!("  {d:5.0} m  {}", row.join(" "));
        }
    }
}
