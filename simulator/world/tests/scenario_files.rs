//! Scenario files: the shipped ones load; bad ones are rejected with errors
//! that name file, field, value and requirement, and never panic.

// A test harness writes the files it feeds the loader; the purity rules bind the crate, not its tests.
#![allow(clippy::disallowed_methods)]

mod common;

use std::path::Path;

use cpt_protocol::config::MissionConfig;
use cpt_simulator::{Scenario, ScenarioError, World};

fn violations(text: &str) -> Vec<String> {
    match Scenario::from_toml_str_for(text, Path::new("bad.toml"), &common::mission()) {
        Err(ScenarioError::Invalid { violations, .. }) => {
            violations.iter().map(|v| v.to_string()).collect()
        }
        other => panic!("expected violations, got {other:?}"),
    }
}

fn with(replace: &str, by: &str) -> String {
    assert!(
        common::SCENARIO.contains(replace),
        "fixture lacks {replace:?}"
    );
    common::SCENARIO.replacen(replace, by, 1)
}

#[test]
fn every_shipped_campaign_loads_and_each_draw_is_a_valid_world() {
    let dir = common::config_dir();
    let mission = MissionConfig::load(&dir.join("mission.toml")).unwrap();
    let mut n = 0;
    for entry in std::fs::read_dir(dir.join("campaigns")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::load_for(&path, &mission).unwrap_or_else(|e| panic!("{e}"));
            assert!(s.campaign.is_some(), "{}: no [campaign]", path.display());
            for seed in 1..=200 {
                let d = s.for_seed(seed, &mission.oparea);
                let mut v = d.validate();
                v.extend(d.check_against(&mission));
                assert!(v.is_empty(), "{} seed {seed}: {v:?}", path.display());
                let a = &mission.oparea;
                assert!(a.contains(d.plume.source_x_m, d.plume.source_y_m));
            }
            n += 1;
        }
    }
    assert!(n >= 1, "no campaign shipped");
}

#[test]
fn every_shipped_scenario_loads_against_the_default_mission() {
    let dir = common::config_dir();
    let mission = MissionConfig::load(&dir.join("mission.toml")).unwrap();
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir.join("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::load_for(&path, &mission).unwrap_or_else(|e| panic!("{e}"));
            // Source inside the OpArea, not on an edge.
            let a = &mission.oparea;
            let (x, y) = (s.plume.source_x_m, s.plume.source_y_m);
            assert!(
                a.contains(x, y),
                "{}: source outside the OpArea",
                path.display()
            );
            assert!(a.distance_outside_m(x, y) == 0.0);
            let edge = (x - a.x_min_m)
                .min(a.x_max_m - x)
                .min(y - a.y_min_m)
                .min(a.y_max_m - y);
            assert!(
                edge >= 10.0,
                "{}: source {edge} m from an edge",
                path.display()
            );
            names.push(path.file_stem().unwrap().to_string_lossy().to_string());
        }
    }
    names.sort();
    for want in [
        "default",
        "nw_fast_12",
        "nw_nominal_07",
        "nw_slow_03",
        "se_fast_12",
        "se_nominal_07",
        "se_slow_03",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing from {names:?}"
        );
    }
}

#[test]
fn shipped_scenarios_put_the_start_downflow_of_the_source() {
    let dir = common::config_dir();
    let mission = MissionConfig::load(&dir.join("mission.toml")).unwrap();
    for entry in std::fs::read_dir(dir.join("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        let s = Scenario::load_for(&path, &mission).unwrap();
        let (sx, sy) = s
            .start
            .map_or((mission.start.x_m, mission.start.y_m), |p| (p.x_m, p.y_m));
        let (ue, un) = cpt_protocol::angle::unit_of_compass_deg(s.flow.direction_deg);
        let along = (sx - s.plume.source_x_m) * ue + (sy - s.plume.source_y_m) * un;
        assert!(
            along > 50.0,
            "{}: start only {along:.0} m downflow",
            path.display()
        );
    }
}

#[test]
fn validator_names_field_value_and_requirement() {
    let cases: &[(&str, &str, &str)] = &[
        (
            "mean_speed_mps = 0.05",
            "mean_speed_mps = -0.05",
            "flow.mean_speed_mps (-0.05) must be in [0.0001, 5]",
        ),
        (
            "q_per_filament = 14.0",
            "q_per_filament = nan",
            "plume.q_per_filament (NaN) must be a finite number",
        ),
        (
            "source_x_m = -90.0",
            "source_x_m = -400.0",
            "plume.source_x_m, plume.source_y_m (-400, 30) must lie inside the simulated domain x [-190, 190], y [-90, 90] m (the OpArea plus flow.grid_margin_m)",
        ),
        (
            "max_filaments = 20000",
            "max_filaments = 0",
            "plume.max_filaments (0) must be in [1, 20000000]",
        ),
        (
            "step_s = 1.0",
            "step_s = 0.0",
            "plume.step_s (0) must be in [0.01, 10]",
        ),
    ];
    cpt_testkit::assert_each_edit_is_refused(common::SCENARIO, cases, violations);
}

#[test]
fn every_violation_is_reported_at_once_with_the_file_name() {
    let text = with("mean_speed_mps = 0.05", "mean_speed_mps = 0.0")
        .replace("sigma_v_m_per_sqrt_s = 0.21", "sigma_v_m_per_sqrt_s = -1.0")
        .replace("release_rate_hz = 0.5", "release_rate_hz = inf")
        + "\n[start]\nx_m = 500.0\ny_m = 0.0\n";
    let err =
        Scenario::from_toml_str_for(&text, Path::new("bad.toml"), &common::mission()).unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("bad.toml: "), "{msg}");
    for f in [
        "flow.mean_speed_mps (0)",
        "plume.sigma_v_m_per_sqrt_s (-1)",
        "plume.release_rate_hz (inf)",
        "start (500, 0) must lie inside the OpArea",
    ] {
        assert!(msg.contains(f), "{f} missing from {msg}");
    }
}

#[test]
fn meander_needs_exactly_one_corner_std() {
    let both = format!(
        "{}\n[flow.meander]\ncorner_std_fraction = 0.5\ncorner_std_mps = 0.02\nperiod_s = 600.0\ndamping = 0.3\n",
        common::SCENARIO
    );
    // TOML: [flow.meander] after [plume] is still a sub-table of flow.
    let got = violations(&both);
    assert!(
        got.iter().any(|g| g
            == "flow.meander.corner_std_fraction, flow.meander.corner_std_mps (0.5, 0.02) exactly one of the two must be given"),
        "{got:?}"
    );
    let neither = both
        .replace("corner_std_fraction = 0.5\n", "")
        .replace("corner_std_mps = 0.02\n", "");
    let got = violations(&neither);
    assert!(
        got.iter()
            .any(|g| g.contains("(absent, absent) exactly one")),
        "{got:?}"
    );
}

#[test]
fn unknown_keys_and_syntax_errors_name_file_line_and_key() {
    let err = Scenario::from_toml_str(
        &with("q_per_filament = 14.0", "q = 14.0"),
        Path::new("typo.toml"),
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("typo.toml: "), "{msg}");
    assert!(msg.contains("unknown field `q`"), "{msg}");
    assert!(msg.contains("line "), "{msg}");
    let err =
        Scenario::from_toml_str("[flow]\nmean_speed_mps = = 1\n", Path::new("s.toml")).unwrap_err();
    assert!(matches!(err, ScenarioError::Syntax { .. }), "{err}");
}

#[test]
fn missing_files_directories_and_binary_garbage_are_errors_not_panics() {
    let m = common::mission();
    let err = Scenario::load_for(Path::new("/nonexistent/scenario.toml"), &m).unwrap_err();
    assert!(
        err.to_string()
            .contains("/nonexistent/scenario.toml: cannot read"),
        "{err}"
    );
    let dir = common::config_dir();
    let err = Scenario::load(&dir).unwrap_err();
    assert!(matches!(err, ScenarioError::IsDirectory { .. }), "{err}");
    let tmp = std::env::temp_dir().join(format!("cpt-sim-garbage-{}.toml", std::process::id()));
    std::fs::write(&tmp, [0xff, 0xfe, 0x00, 0x41]).unwrap();
    let err = Scenario::load(&tmp).unwrap_err();
    std::fs::remove_file(&tmp).ok();
    assert!(matches!(err, ScenarioError::NotText { .. }), "{err}");
}

#[test]
fn truncated_scenario_text_never_panics() {
    let m = common::mission();
    let text = common::SCENARIO;
    let mut built = 0;
    for cut in (0..text.len()).step_by(7) {
        if !text.is_char_boundary(cut) {
            continue;
        }
        // Either a clean error or a valid scenario; a few valid ones must
        // also build (building them all would only slow the test down).
        if let Ok(s) = Scenario::from_toml_str_for(&text[..cut], Path::new("cut.toml"), &m) {
            if built < 3 {
                let mut s = s;
                s.plume.spinup_s = Some(0.0);
                assert!(World::new(&m, &s, 1).is_ok());
                built += 1;
            }
        }
    }
}

#[test]
fn world_refuses_an_invalid_scenario_instead_of_panicking() {
    let mut s = common::base();
    s.plume.sigma_v_m_per_sqrt_s = f64::NAN;
    s.flow.grid_spacing_m = 0.0;
    let err = World::new(&common::mission(), &s, 1).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("plume.sigma_v_m_per_sqrt_s (NaN)"), "{msg}");
    assert!(msg.contains("flow.grid_spacing_m (0)"), "{msg}");
}

/// The longest run of digits in `s`: a float printed in full (1e-300 as
/// 0.000…) is hundreds long, one printed through `Num` at most 17.
fn longest_digit_run(s: &str) -> usize {
    s.split(|c: char| !c.is_ascii_digit())
        .map(str::len)
        .max()
        .unwrap_or(0)
}

/// Each key outside its physical range is refused with the range named
/// and the value printed short.
#[test]
fn every_key_outside_its_physical_range_is_refused_with_the_range() {
    let edits: &[(&str, &str, &str)] = &[
        (
            "direction_deg = 135.0",
            "direction_deg = 1e308",
            "flow.direction_deg (1e308) must be in [0, 360)",
        ),
        (
            "direction_deg = 135.0",
            "direction_deg = 360.0",
            "flow.direction_deg (360) must be in [0, 360)",
        ),
        (
            "direction_deg = 135.0",
            "direction_deg = -45.0",
            "flow.direction_deg (-45) must be in [0, 360)",
        ),
        (
            "mean_speed_mps = 0.05",
            "mean_speed_mps = 1e-300",
            "flow.mean_speed_mps (1e-300) must be in [0.0001, 5]",
        ),
        (
            "grid_spacing_m = 10.0",
            "grid_spacing_m = 1e-300",
            "flow.grid_spacing_m (1e-300) must be in [0.5, 1000]",
        ),
        (
            "step_s = 1.0",
            "step_s = 1e-300",
            "plume.step_s (1e-300) must be in [0.01, 10]",
        ),
    ];
    cpt_testkit::assert_each_edit_is_refused(common::SCENARIO, edits, violations);
    let appended: &[(&str, &str)] = &[
        (
            "[vehicle]\nmax_turn_rate_dps = 1e-300",
            "vehicle.max_turn_rate_dps (1e-300) must be in [0.5, 45]",
        ),
        (
            "[vehicle]\nmax_turn_rate_dps = 360.0",
            "vehicle.max_turn_rate_dps (360) must be in [0.5, 45]",
        ),
        (
            "[vehicle]\nmax_vertical_speed_mps = 1e-300",
            "vehicle.max_vertical_speed_mps (1e-300) must be in [0.01, 5]",
        ),
        (
            "[vehicle]\nmax_vertical_speed_mps = 10.0",
            "vehicle.max_vertical_speed_mps (10) must be in [0.01, 5]",
        ),
        (
            "[vehicle.altitude_bias]\noffshore_dir_deg = 1e308\nbottom_slope = 0.05\nlag_s = 10.0",
            "vehicle.altitude_bias.offshore_dir_deg (1e308) must be in [0, 360)",
        ),
        (
            "[start]\nx_m = 120.0\ny_m = -30.0\nheading_deg = 1e308",
            "start.heading_deg (1e308) must be in [0, 360)",
        ),
        (
            "[start]\nx_m = 120.0\ny_m = -30.0\nheading_deg = 360.0",
            "start.heading_deg (360) must be in [0, 360)",
        ),
        (
            "[campaign]\nflow_direction_deg = [[-1e308, 10.0]]",
            "campaign.flow_direction_deg[0][0] (-1e308) must be in [-360, 360]",
        ),
        (
            "[campaign]\nflow_direction_deg = [[-10.0, 360.0]]",
            "campaign.flow_direction_deg[0] ([-10, 360]) must be at most a full turn (360 degrees) wide",
        ),
        (
            "[start]\nx_m = 120.0\ny_m = -30.0\n[campaign]\nstart_heading_deg = [0.0, 1e308]",
            "campaign.start_heading_deg[1] (1e308) must be in [-360, 360]",
        ),
        (
            "[campaign]\nstart_heading_deg = [0.0, 10.0]",
            "campaign.start_heading_deg ([0, 10]) needs campaign.start_x_m and campaign.start_y_m or a [start] section (the drawn start has no position otherwise)",
        ),
        (
            "[campaign]\nflow_speed_mps = [1e-300, 0.1]",
            "campaign.flow_speed_mps[0] (1e-300) must be in [0.0001, 5]",
        ),
        (
            "[campaign]\naltitude_m = [1.0, 1e308]",
            "campaign.altitude_m[1] (1e308) must be in [0, 1000]",
        ),
    ];
    for &(section, want) in appended {
        let got = violations(&format!("{}\n{section}\n", common::SCENARIO));
        assert!(
            got.iter().any(|g| g == want),
            "{section:?}: want {want:?}, got {got:?}"
        );
    }
    // However many requirements a tiny or huge value breaks, each message
    // prints it short.
    for (from, to) in [
        ("grid_spacing_m = 10.0", "grid_spacing_m = 1e-300"),
        ("source_x_m = -90.0", "source_x_m = 1e-300"),
        ("source_x_m = -90.0", "source_x_m = 1e300"),
        ("release_rate_hz = 0.5", "release_rate_hz = 1e300"),
        ("step_s = 1.0", "step_s = 1e-300"),
        ("grid_margin_m = 40.0", "grid_margin_m = 1e300"),
    ] {
        let got = match Scenario::from_toml_str_for(
            &with(from, to),
            Path::new("bad.toml"),
            &common::mission(),
        ) {
            Err(ScenarioError::Invalid { violations, .. }) => violations,
            Ok(_) => Vec::new(),
            Err(e) => panic!("{to}: {e}"),
        };
        for g in got.iter().map(|v| v.to_string()) {
            assert!(longest_digit_run(&g) <= 17, "{to}: long number in {g:?}");
        }
    }
}

/// The ends of the ranges above are accepted; a campaign's directions may
/// straddle north and each draw is reduced into [0, 360).
#[test]
fn the_ends_of_every_physical_range_are_accepted() {
    let m = common::mission();
    for (from, to) in [
        ("direction_deg = 135.0", "direction_deg = 0.0"),
        ("direction_deg = 135.0", "direction_deg = 359.999"),
    ] {
        Scenario::from_toml_str_for(&with(from, to), Path::new("ok.toml"), &m)
            .unwrap_or_else(|e| panic!("{to}: {e}"));
    }
    for section in [
        "[vehicle]\nmax_turn_rate_dps = 0.5\nmax_vertical_speed_mps = 0.01",
        "[vehicle]\nmax_turn_rate_dps = 45.0\nmax_vertical_speed_mps = 5.0",
        "[vehicle.altitude_bias]\noffshore_dir_deg = 0.0\nbottom_slope = 0.05\nlag_s = 10.0",
        "[start]\nx_m = 120.0\ny_m = -30.0\nheading_deg = 359.999",
        "[start]\nx_m = 120.0\ny_m = -30.0\n[campaign]\nflow_direction_deg = [[-360.0, 0.0], [0.0, 360.0]]\nstart_heading_deg = [-10.0, 10.0]",
    ] {
        let text = format!("{}\n{section}\n", common::SCENARIO);
        Scenario::from_toml_str_for(&text, Path::new("ok.toml"), &m)
            .unwrap_or_else(|e| panic!("{section:?}: {e}"));
    }
    let text = format!(
        "{}\n[start]\nx_m = 120.0\ny_m = -30.0\n[campaign]\nflow_direction_deg = [[-360.0, -350.0]]\nstart_heading_deg = [-10.0, 10.0]\n",
        common::SCENARIO
    );
    let s = Scenario::from_toml_str_for(&text, Path::new("ok.toml"), &m).unwrap();
    for seed in 1..=50 {
        let d = s.for_seed(seed, &m.oparea);
        let dir = d.flow.direction_deg;
        assert!((0.0..=10.0).contains(&dir), "seed {seed}: {dir}");
        let h = d.start.unwrap().heading_deg.unwrap();
        assert!((0.0..360.0).contains(&h), "seed {seed}: {h}");
        assert!(d.validate().is_empty(), "seed {seed}: {:?}", d.validate());
    }
}
