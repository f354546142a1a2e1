//! Shared fixtures: a paper-like mission and a small, fast scenario.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use cpt_protocol::config::MissionConfig;
use cpt_simulator::Scenario;

pub const MISSION: &str = cpt_testkit::MINIMAL_MISSION;

/// Steady 5 cm/s toward 135 deg, no meander, short spin-up.
pub const SCENARIO: &str = r#"
seed = 7

[flow]
mean_speed_mps = 0.05
direction_deg = 135.0
grid_spacing_m = 10.0
grid_margin_m = 40.0
diffusivity_m2ps = 2.0

[plume]
source_x_m = -90.0
source_y_m = 30.0
release_rate_hz = 0.5
q_per_filament = 14.0
sigma_v_m_per_sqrt_s = 0.21
sigma_z_m_per_sqrt_s = 0.05
gamma_m2ps = 0.0005
step_s = 1.0
max_filaments = 20000
spinup_s = 200.0
"#;

pub fn mission() -> MissionConfig {
    MissionConfig::from_toml_str(MISSION, Path::new("mission-fixture.toml")).unwrap()
}

pub fn scenario(text: &str) -> Scenario {
    Scenario::from_toml_str(text, Path::new("scenario-fixture.toml"))
        .unwrap_or_else(|e| panic!("{e}"))
}

pub fn base() -> Scenario {
    scenario(SCENARIO)
}

/// Repository `config/` directory.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// Mean and standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, v.sqrt())
}
