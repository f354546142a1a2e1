//! The shipped service profiles: the systemd units verify (where
//! `systemd-analyze` is installed), each profile's target starts exactly its
//! daemons, and the vehicle mission file is the default mission plus its
//! ports.

use std::path::{Path, PathBuf};
use std::process::Command;

use cpt_protocol::config::MissionConfig;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn unit(name: &str) -> String {
    std::fs::read_to_string(root().join("config/systemd").join(name)).unwrap()
}

/// `Wants=` of a target, as unit names.
fn wants(target: &str) -> Vec<String> {
    let text = unit(target);
    let mut v: Vec<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix("Wants="))
        .flat_map(|l| l.split_whitespace().map(str::to_string))
        .collect();
    v.sort();
    v
}

#[test]
fn each_profile_starts_its_daemons_and_the_vehicle_has_no_simulator() {
    assert_eq!(
        wants("cpt.target"),
        [
            "cpt-executive.service",
            "cpt-sensors.service",
            "cpt-sim.service",
            "cpt-watchdog.service"
        ]
    );
    assert_eq!(
        wants("cpt-vehicle.target"),
        [
            "cpt-executive.service",
            "cpt-frontseat.service",
            "cpt-sensors.service",
            "cpt-watchdog.service"
        ]
    );
    assert!(unit("cpt.target").contains("Conflicts=cpt-vehicle.target"));
    // The options come from the environment file; each profile's file
    // names its mission, domain and kind.
    let vehicle = unit("vehicle.env");
    assert!(
        vehicle.contains("CPT_VEHICLE=true")
            && vehicle.contains("CPT_CONFIG=/etc/cpt/vehicle.toml")
    );
    assert!(unit("bench.env").contains("CPT_VEHICLE=false"));
    for d in [
        "cpt-watchdog",
        "cpt-sensors",
        "cpt-executive",
        "cpt-sim",
        "cpt-frontseat",
    ] {
        let text = unit(&format!("{d}.service"));
        assert!(text.contains("EnvironmentFile=/etc/cpt/cpt.env"), "{d}");
        assert!(
            text.contains(&format!("ExecStart=/usr/local/bin/{d} ")),
            "{d}"
        );
        assert!(
            !text.contains("--domain") && !text.contains("--config"),
            "{d}: options belong in the env file"
        );
    }
}

#[test]
fn the_vehicle_mission_is_the_default_mission_plus_its_ports() {
    let vehicle = MissionConfig::load(&root().join("config/vehicle.toml")).unwrap();
    let default = MissionConfig::load(&root().join("config/mission.toml")).unwrap();
    let iface = vehicle
        .interface
        .clone()
        .expect("config/vehicle.toml has an [interface]");
    assert!(iface.frontseat.is_some() && iface.fluorometer.is_some() && iface.flow.is_some());
    let mut stripped = vehicle;
    stripped.interface = None;
    assert_eq!(
        stripped, default,
        "config/vehicle.toml drifted from config/mission.toml"
    );
}

#[test]
fn the_units_pass_systemd_analyze_verify() {
    let Ok(probe) = Command::new("systemd-analyze").arg("--version").output() else {
        eprintln!("SKIPPED: systemd-analyze is not installed");
        return;
    };
    assert!(probe.status.success());
    // The units as installed, but pointing at this build's binaries and at
    // the vehicle environment file.
    let bin = Path::new(env!("CARGO_BIN_EXE_cpt"))
        .parent()
        .unwrap()
        .to_path_buf();
    let dir = std::env::temp_dir().join(format!("cpt-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let env_file = root().join("config/systemd/vehicle.env");
    let mut paths: Vec<PathBuf> = Vec::new();
    for e in std::fs::read_dir(root().join("config/systemd")).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if !(name.ends_with(".service") || name.ends_with(".target")) {
            continue;
        }
        let text = std::fs::read_to_string(&p)
            .unwrap()
            .replace("/usr/local/bin/", &format!("{}/", bin.display()))
            .replace("/etc/cpt/cpt.env", &env_file.display().to_string());
        let to = dir.join(&name);
        std::fs::write(&to, text).unwrap();
        paths.push(to);
    }
    // Every daemon a unit starts must exist in this build.
    for d in [
        "cpt-watchdog",
        "cpt-sensors",
        "cpt-executive",
        "cpt-sim",
        "cpt-frontseat",
    ] {
        assert!(bin.join(d).exists(), "{d} not built in {}", bin.display());
    }
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(&paths)
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success() && said.trim().is_empty(), "{said}");
    // Hardened: systemd's exposure score at most 4 ("OK") for every daemon.
    for d in [
        "cpt-watchdog",
        "cpt-sensors",
        "cpt-executive",
        "cpt-sim",
        "cpt-frontseat",
    ] {
        let out = Command::new("systemd-analyze")
            .args(["security", "--offline=yes"])
            .arg(dir.join(format!("{d}.service")))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let score: f64 = text
            .lines()
            .find_map(|l| l.split("exposure level for").nth(1))
            .and_then(|rest| rest.split(':').nth(1))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{d}: no exposure level in {text}"));
        assert!(score <= 4.0, "{d}: exposure {score}\n{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_sysusers_file_makes_the_cpt_user_in_dialout() {
    let Ok(probe) = Command::new("systemd-sysusers").arg("--version").output() else {
        eprintln!("SKIPPED: systemd-sysusers is not installed");
        return;
    };
    assert!(probe.status.success());
    let image = std::env::temp_dir().join(format!("cpt-sysusers-{}", std::process::id()));
    std::fs::create_dir_all(&image).unwrap();
    let out = Command::new("systemd-sysusers")
        .arg("--dry-run")
        .arg(format!("--root={}", image.display()))
        .arg(root().join("config/systemd/cpt.sysusers"))
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&image);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{said}");
    assert!(said.contains("Creating user 'cpt'"), "{said}");
    assert!(
        !said.contains("Unknown") && !said.contains("Failed"),
        "{said}"
    );
}
