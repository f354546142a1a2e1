//! `cpt sim` and the lockstep engine: reproducibility and the separation of
//! the world from the planner.

use std::path::{Path, PathBuf};
use std::process::Command;

use cpt_mission::lockstep::{self, Record};
use cpt_protocol::MissionConfig;
use cpt_simulator::Scenario;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn mission() -> MissionConfig {
    MissionConfig::load(&root().join("config/mission.toml")).unwrap()
}

fn scenario(cfg: &MissionConfig) -> Scenario {
    Scenario::load_for(&root().join("config/scenarios/default.toml"), cfg).unwrap()
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpt-sim-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn sim(seed: u64, out: &Path) -> serde_json::Value {
    sim_with(seed, out, &[])
}

fn sim_with(seed: u64, out: &Path, extra: &[&str]) -> serde_json::Value {
    let status = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["sim", "--seed", &seed.to_string(), "--out"])
        .arg(out)
        .args(extra)
        .current_dir(root())
        .output()
        .expect("run cpt sim");
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    for chart in ["trajectory.png", "likelihood.png"] {
        let png = std::fs::read(out.join(chart)).unwrap_or_else(|e| panic!("{chart}: {e}"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{chart}");
    }
    serde_json::from_str(&text).unwrap()
}

fn without_wall_fields(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(map) = v.as_object_mut() {
        map.retain(|k, _| !k.starts_with("wall_"));
    }
    v
}

/// The vector kernels change speed only: every variant this CPU runs gives
/// the same mission, command for command (the same seed gives the same
/// result on any machine).
#[test]
fn every_kernel_variant_flies_the_same_mission() {
    let variants = cpt_simulator::isa::Isa::under_test();
    let dirs: Vec<PathBuf> = variants
        .iter()
        .map(|i| out_dir(&format!("kernels-{}", i.name())))
        .collect();
    let runs: Vec<(serde_json::Value, Vec<u8>)> = variants
        .iter()
        .zip(&dirs)
        .map(|(i, d)| {
            let s = sim_with(5, d, &["--kernels", i.name()]);
            (
                without_wall_fields(s),
                std::fs::read(d.join("commands.csv")).unwrap(),
            )
        })
        .collect();
    for (k, (s, c)) in runs.iter().enumerate().skip(1) {
        assert_eq!(
            *s, runs[0].0,
            "{:?}: summary differs from portable",
            variants[k]
        );
        assert!(
            *c == runs[0].1,
            "{:?}: commands differ from portable",
            variants[k]
        );
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["sim", "--kernels", "sse9", "--out"])
        .arg(out_dir("kernels-bad"))
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(
        bad.status.code(),
        Some(2),
        "an unknown variant is invalid input"
    );
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("--kernels") && err.contains("sse9") && err.contains("portable"),
        "{err}"
    );
    for d in dirs {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn the_same_seed_gives_the_same_summary_apart_from_wall_fields() {
    let (a, b) = (out_dir("a"), out_dir("b"));
    let (ja, jb) = (sim(3, &a), sim(3, &b));
    for key in [
        "outcome",
        "source",
        "path_length_m",
        "seed",
        "behavior_time_s",
        "counts",
        "wall_time_s",
    ] {
        assert!(ja.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(without_wall_fields(ja.clone()), without_wall_fields(jb));
    let jc = sim(4, &out_dir("c"));
    assert_ne!(
        without_wall_fields(ja)["path_length_m"],
        without_wall_fields(jc)["path_length_m"]
    );
    for d in [a, b, out_dir("c")] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn planner_settings_leave_the_plume_realisation_unchanged() {
    let cfg = mission();
    let sc = scenario(&cfg);
    let mut other = cfg.clone();
    other.track.lambda_s *= 2.0;
    other.reacquire.d_leaf_m += 10.0;
    other.find.upflow_offset_deg = 110.0;
    let record = Record {
        plume_checkpoints: true,
        ..Record::default()
    };
    let a = lockstep::run(&cfg, &sc, 5, record).unwrap();
    let b = lockstep::run(&other, &sc, 5, record).unwrap();
    let n = a.plume_checkpoints.len().min(b.plume_checkpoints.len());
    assert!(n >= 5, "too short to compare: {n} checkpoints");
    assert_ne!(
        a.path_length_m, b.path_length_m,
        "the settings changed how the vehicle flew"
    );
    assert_eq!(a.plume_checkpoints[..n], b.plume_checkpoints[..n]);
    let c = lockstep::run(&cfg, &sc, 6, record).unwrap();
    assert_ne!(
        a.plume_checkpoints[0], c.plume_checkpoints[0],
        "another seed, another plume"
    );
}

/// The mission-level oracle of the simulator issue, on the shipped mission
/// and default scenario: the main job's mission (the scenario's default
/// seed) declares within 10 m, and a fixed campaign of seeds 1-40 keeps
/// its measured quality (14 of 40 within 10 m, none beyond 25 m, with
/// `cpt bench`'s figures in the book's campaign results). Deterministic: the same seeds give
/// the same missions; a change to the simulator's random streams or to the
/// planner must re-measure these numbers, not loosen them blindly.
#[test]
fn the_default_mission_declares_within_10_m_and_a_40_seed_campaign_keeps_its_quality() {
    let cfg = mission();
    let sc = scenario(&cfg);
    let demo = sc.seed.expect("the default scenario names its seed");
    let run = lockstep::run(&cfg, &sc, demo, Record::default()).unwrap();
    let (e, _, _) = run.errors().expect("the default mission declares");
    assert!(e < 10.0, "seed {demo} declared {e:.1} m from the source");
    let mut within = 0;
    for seed in 1..=40 {
        let run = lockstep::run(&cfg, &sc, seed, Record::default()).unwrap();
        if let Some((e, _, _)) = run.errors() {
            assert!(e <= 25.0, "seed {seed}: false declaration {e:.1} m away");
            within += usize::from(e < 10.0);
        }
    }
    assert!(
        within >= 14,
        "only {within} of 40 seeds declared within 10 m"
    );
}

/// The lockstep byte link (`cpt sim --interface bytes`) really goes
/// through the formats: every flow sample is a whole number of mm/s (the
/// ADCP's PD0 resolution) and every concentration a whole number of the
/// calibration's units per count, which the raw path's values are not; it
/// is deterministic; and it finds the default source, where the raw path
/// does.
#[test]
fn the_byte_link_carries_the_formats_quantisation_and_declares_the_default_source() {
    let cfg = mission();
    let sc = scenario(&cfg);
    let seed = sc.seed.unwrap_or(1);
    let record = |link| Record {
        stream: true,
        link,
        ..Record::default()
    };
    let bytes = lockstep::run(&cfg, &sc, seed, record(lockstep::Link::Bytes)).unwrap();
    let again = lockstep::run(&cfg, &sc, seed, record(lockstep::Link::Bytes)).unwrap();
    let raw = lockstep::run(&cfg, &sc, seed, record(lockstep::Link::Ipc)).unwrap();
    let bits = |r: &cpt_mission::outcome::MissionRun| -> Vec<(u64, u64, u64)> {
        r.stream
            .iter()
            .map(|(s, c)| (s.t_ns, c.heading_deg.to_bits(), c.speed_mps.to_bits()))
            .collect()
    };
    assert_eq!(
        bits(&bytes),
        bits(&again),
        "the byte link is not deterministic"
    );
    assert!(bytes.stream.len() > 1000);
    // Whole mm/s, whole counts (scale_factor 0.001 in the byte HIL's
    // interface), within float rounding.
    let whole = |v: f64, unit: f64| ((v / unit) - (v / unit).round()).abs() < 1e-6;
    let quantised = |r: &cpt_mission::outcome::MissionRun| {
        let (mut flow, mut conc, mut n) = (true, true, 0);
        for (s, _) in &r.stream {
            if s.flow_mps.valid && s.concentration.valid {
                n += 1;
                flow &= whole(s.flow_mps.x, 1e-3) && whole(s.flow_mps.y, 1e-3);
                conc &= whole(s.concentration.value, 1e-3);
            }
        }
        assert!(n > 1000, "{n} samples with flow and concentration");
        (flow, conc)
    };
    assert_eq!(quantised(&bytes), (true, true));
    assert_eq!(quantised(&raw), (false, false));
    assert_ne!(bits(&bytes), bits(&raw));
    assert_eq!(bytes.outcome, cpt_mission::outcome::Outcome::Declared);
    let (err, _, _) = bytes.errors().unwrap();
    assert!(err < 10.0, "declared {err:.1} m from the source");
    // The same source as the raw path's: the formats move the declared
    // point (the closed loop amplifies their quantisation), by less than
    // the success radius.
    let apart = (bytes.declared.unwrap() - raw.declared.unwrap()).norm();
    assert!(
        apart < 10.0,
        "the two declared points are {apart:.1} m apart"
    );
    assert_eq!(bytes.rejected_readings, 0);
}

/// A turn of more than 90 degrees near an OpArea corner, turned the short
/// way, swept a turn diameter outside and ended these any_direction
/// missions in the cage abort (30.0-31.0 m outside, during Reacquire and
/// the Fly-By); every behavior now turns the way that stays nearer the
/// OpArea.
#[test]
fn reversals_near_the_oparea_corners_no_longer_end_in_the_cage_abort() {
    let cfg = mission();
    let sc = Scenario::load_for(&root().join("config/campaigns/any_direction.toml"), &cfg).unwrap();
    for seed in [161, 541, 554] {
        let r = lockstep::run(&cfg, &sc, seed, Record::default()).unwrap();
        assert_ne!(
            r.outcome,
            cpt_mission::outcome::Outcome::Aborted,
            "seed {seed}"
        );
        assert_eq!(r.counts.cage_aborts, 0, "seed {seed}");
    }
}

/// Reacquire's information pattern flies its legs in place of the
/// cloverleaves once the map holds a candidate (another path), declares
/// the default scenario's source (none falsely), stays out of the cage
/// abort and, run again, flies the same mission bit for bit.
#[test]
fn the_information_pattern_flies_other_paths_declares_and_is_deterministic() {
    let clover = mission();
    assert_eq!(
        clover.reacquire.pattern,
        cpt_protocol::config::ReacquirePattern::Cloverleaf
    );
    let mut informed = clover.clone();
    informed.reacquire.pattern = cpt_protocol::config::ReacquirePattern::Information;
    let sc = scenario(&clover);
    for seed in 1..=3 {
        let a = lockstep::run(&clover, &sc, seed, Record::default()).unwrap();
        let b = lockstep::run(&informed, &sc, seed, Record::default()).unwrap();
        let again = lockstep::run(&informed, &sc, seed, Record::default()).unwrap();
        assert_eq!(
            b.path_length_m.to_bits(),
            again.path_length_m.to_bits(),
            "seed {seed}"
        );
        assert_eq!(b.time_to_declare_s, again.time_to_declare_s, "seed {seed}");
        // Declared, and not falsely (> 25 m): the legs lose one to two
        // points within 10 m over a campaign (the book's "Where the map
        // learns most"), seed 3 here is one of them at 10.1 m.
        let err = (b.declared.expect("declared") - b.source).norm();
        assert!(err <= 25.0, "seed {seed}: declared {err:.1} m off");
        assert_eq!(b.counts.cage_aborts, 0, "seed {seed}");
        assert_ne!(
            a.path_length_m.to_bits(),
            b.path_length_m.to_bits(),
            "seed {seed}: no effect"
        );
    }
}
