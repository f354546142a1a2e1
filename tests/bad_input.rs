//! No value that validation accepts can panic a consumer: every numeric
//! key of the shipped mission and scenario files is set, one at a time, to
//! extreme values (huge, tiny, subnormal, signed zero, negative, NaN,
//! infinite). Each edited file is either refused with an error that names
//! the file and the key (or the requirement it broke), or accepted and then used: the planner steps, the watchdog's
//! budgets and the daemons' liveness budgets are computed, the simulated
//! world is built and steps.

use std::path::Path;

use cpt_monitor::Budgets;
use cpt_planner::scripted::ScriptedMission;
use cpt_planner::V2;
use cpt_protocol::time::liveness_budget;
use cpt_protocol::{Command, MissionConfig, Nanos};
use cpt_simulator::{Scenario, World};

const EXTREMES: [f64; 10] = [
    1e308,
    -1e308,
    1e-300,
    5e-324,
    0.0,
    -0.0,
    -1.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Dotted paths of every number in a TOML table.
fn numeric_keys(v: &toml::Value, prefix: &str, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                numeric_keys(v, &p, out);
            }
        }
        toml::Value::Float(_) | toml::Value::Integer(_) => out.push(prefix.to_string()),
        _ => {}
    }
}

/// TOML text for a float, including the non-finite ones.
fn toml_float(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{x:e}")
    }
}

/// `text` with the number at `key` replaced by `x` (a float literal, so
/// an integer key gets a type error: refused, never a panic).
fn with_value(text: &str, key: &str, x: f64) -> String {
    let mut v = doc(text);
    let mut t = &mut v;
    let parts: Vec<&str> = key.split('.').collect();
    for p in &parts[..parts.len() - 1] {
        t = t.get_mut(*p).unwrap();
    }
    let last = parts[parts.len() - 1];
    t.as_table_mut()
        .unwrap()
        .insert(last.to_string(), toml::Value::String("@@".into()));
    toml::to_string(&v)
        .unwrap()
        .replace("\"@@\"", &toml_float(x))
}

/// Use an accepted mission the way every consumer does.
fn exercise_mission(cfg: &MissionConfig, scenario: &Scenario) {
    let mut m = ScriptedMission::new(cfg, None, V2::zeros());
    for _ in 0..20 {
        let out = m.step().output;
        assert!(out.command.heading_deg.is_finite() && out.command.speed_mps.is_finite());
    }
    for warp in [1.0, 30.0, 1000.0] {
        let b = Budgets::from_mission(cfg, warp);
        assert!(b.nav > Nanos::ZERO && b.commands > Nanos::ZERO && b.samples > Nanos::ZERO);
        let stale = Nanos::from_secs_f64(cfg.sensors.stale_after_periods / cfg.rates.sample_hz);
        let _ = std::time::Duration::from_nanos(liveness_budget(stale, warp).0);
        // cpt run's wall backstop and cpt-sim's physics period.
        let _ = std::time::Duration::from_secs_f64(cfg.mission.time_limit_s / warp * 2.0 + 60.0);
        let _ = std::time::Duration::from_secs_f64(1.0 / cfg.rates.sample_hz / warp);
    }
    if let Ok(mut s) = Scenario::from_toml_str_for(
        &toml::to_string(&scenario_value()).unwrap(),
        Path::new("default.toml"),
        cfg,
    ) {
        s.plume.spinup_s = Some(0.0);
        s.plume.max_filaments = Some(2000);
        world_steps(cfg, &s);
    }
    let _ = scenario;
}

fn world_steps(cfg: &MissionConfig, s: &Scenario) {
    if let Ok(mut w) = World::new(cfg, s, 1) {
        for _ in 0..20 {
            let _ = w.step(&Command {
                heading_deg: 90.0,
                speed_mps: cfg.vehicle.speed_mps,
                altitude_m: None,
            });
        }
    }
}

fn doc(text: &str) -> toml::Value {
    toml::Value::Table(toml::from_str::<toml::Table>(text).unwrap())
}

fn scenario_value() -> toml::Value {
    doc(&std::fs::read_to_string(root().join("config/scenarios/default.toml")).unwrap())
}

/// One step of what reads `[interface]`: the decoders (on the vehicle's
/// clock and on a 30x simulated one) with a valid frame each, and the
/// front-seat driver's conversions.
fn exercise_interface(cfg: &MissionConfig) {
    use cpt_ingest::decode::{FlowDecoder, FluorometerDecoder, NavDecoder};
    let Some(i) = &cfg.interface else { return };
    for t in [i.timing, i.timing.on_warped_clock(30.0)] {
        let at = Nanos::from_secs(100);
        if let Some(f) = &i.fluorometer {
            if let Ok(mut d) = FluorometerDecoder::new(f, &t) {
                d.push(b"99/99/99\t99:99:99\t580\t1050\t540\r\n", at, |_| {});
            }
        }
        if let Some(f) = &i.flow {
            if let Ok(mut d) = FlowDecoder::new(f, &t) {
                d.push(
                    b":WE,-00500,+00200,+00000,A\r\n:BE,-00450,+00200,+00000,A\r\n",
                    at,
                    |_| {},
                );
            }
        }
        if i.nav.is_some() {
            if let Ok(mut d) = NavDecoder::new(cfg.frame(), true, &t) {
                d.push(b"$GPHDT,90.0,T*0C\r\n", at, |_| {});
            }
        }
        let _ = cpt_drivers::timing::AlignConfig::from_timing(&t, 0);
    }
    if let Some(f) = &i.frontseat {
        let _ = Nanos::from_secs_f64(f.heartbeat_s);
        let _ = Nanos::from_secs_f64(f.nav_timeout_s);
        let _ = f.port.describe();
    }
}

#[test]
fn no_extreme_mission_value_panics_and_every_refusal_names_its_key() {
    for file in ["mission.toml", "vehicle.toml"] {
        extreme_mission_values(file);
    }
}

fn extreme_mission_values(file: &str) {
    let text = std::fs::read_to_string(root().join("config").join(file)).unwrap();
    let scenario_text =
        std::fs::read_to_string(root().join("config/scenarios/default.toml")).unwrap();
    let base = MissionConfig::from_toml_str(&text, Path::new(file)).unwrap();
    let scenario =
        Scenario::from_toml_str_for(&scenario_text, Path::new("default.toml"), &base).unwrap();
    let mut keys = Vec::new();
    numeric_keys(&doc(&text), "", &mut keys);
    assert!(keys.len() > 30, "{keys:?}");
    if file == "vehicle.toml" {
        assert!(
            keys.iter().any(|k| k == "interface.timing.bound_ms"),
            "{keys:?}"
        );
    }
    let (mut refused, mut accepted) = (0, 0);
    for key in &keys {
        for x in EXTREMES {
            let edited = with_value(&text, key, x);
            match MissionConfig::from_toml_str(&edited, Path::new(file)) {
                Ok(cfg) => {
                    accepted += 1;
                    exercise_mission(&cfg, &scenario);
                    exercise_interface(&cfg);
                }
                Err(e) => {
                    refused += 1;
                    let msg = e.to_string();
                    let leaf = key.rsplit('.').next().unwrap();
                    assert!(
                        // The key itself, or the requirement it broke in
                        // another key (start outside a shrunken OpArea).
                        msg.contains(file) && (msg.contains(leaf) || msg.contains("invalid value")),
                        "{key} = {x}: the error does not name the key: {msg}"
                    );
                }
            }
        }
    }
    assert!(refused > accepted, "refused {refused}, accepted {accepted}");
}

#[test]
fn no_extreme_scenario_value_panics_the_simulated_world() {
    let mission_text = std::fs::read_to_string(root().join("config/mission.toml")).unwrap();
    let mission = MissionConfig::from_toml_str(&mission_text, Path::new("mission.toml")).unwrap();
    let text = toml::to_string(&scenario_value()).unwrap();
    let mut keys = Vec::new();
    numeric_keys(&scenario_value(), "", &mut keys);
    assert!(keys.len() > 20, "{keys:?}");
    for key in &keys {
        for x in EXTREMES {
            let edited = with_value(&text, key, x);
            match Scenario::from_toml_str_for(&edited, Path::new("default.toml"), &mission) {
                Ok(mut s) => {
                    s.plume.spinup_s = Some(s.plume.spinup_s.unwrap_or(0.0).min(10.0));
                    s.plume.max_filaments = Some(s.plume.max_filaments.unwrap_or(2000).min(2000));
                    world_steps(&mission, &s);
                }
                Err(e) => {
                    let msg = e.to_string();
                    let leaf = key.rsplit('.').next().unwrap();
                    assert!(
                        // The key itself, or the requirement it broke in
                        // another key (start outside a shrunken OpArea).
                        msg.contains("default.toml")
                            && (msg.contains(leaf) || msg.contains("invalid value")),
                        "{key} = {x}: the error does not name the key: {msg}"
                    );
                }
            }
        }
    }
}
