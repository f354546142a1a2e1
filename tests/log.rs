//! Mission logs of `cpt sim`: complete, replayable bit for bit, readable by
//! the summary and the plot; a tampered log is caught by the replay.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cpt_missionlog::{self as missionlog, CommandKind, Entry, LogMeta, LogWriter, Overflow};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run cpt")
}

fn text(o: &Output) -> String {
    let s = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!s.contains("panicked"), "{s}");
    s
}

/// The default scenario's seed: the demonstration mission, which
/// declares (the scenario file says why that seed).
fn default_seed() -> String {
    let path = root().join("config/scenarios/default.toml");
    let s = cpt_simulator::Scenario::load(&path).unwrap();
    s.seed
        .expect("the default scenario names its seed")
        .to_string()
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpt-log-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The default mission (the default scenario's seed, which declares), its
/// log read back.
fn sim_log(out: &Path) -> missionlog::MissionLog {
    let o = cpt(&[
        "sim",
        "--scenario",
        "config/scenarios/default.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(o.status.success(), "the mission did not declare:\n{t}");
    missionlog::read(&out.join("mission.mcap")).unwrap()
}

#[test]
fn a_sim_log_holds_the_whole_mission_and_replays_identically() {
    let out = out_dir("sim");
    let log = sim_log(&out);
    assert!(log.closed && log.truncated.is_none() && log.dropped == 0);
    assert_eq!(log.facts["seed"], default_seed());
    assert_eq!(log.facts["mode"], "sim");
    assert!(log.attachments.contains_key(missionlog::MISSION_ATTACHMENT));
    assert!(log
        .attachments
        .contains_key(missionlog::SCENARIO_ATTACHMENT));
    assert!(log.samples.len() > 1000);
    assert_eq!(log.samples.len(), log.commands.len());
    assert!(log.commands.iter().all(|c| c.kind == CommandKind::Planner));
    assert!(!log.detections.is_empty() && !log.switches.is_empty());
    assert!(!log.declaration_list.is_empty());
    // The source-likelihood map as foxglove.Grid, every 10 s of mission
    // time once the map has an estimate.
    let maps = log.counts.get("/cpt/map").copied().unwrap_or(0);
    let last_t = log.samples.last().unwrap().sample.t_ns;
    assert!(
        maps >= 10 && maps <= last_t / missionlog::MAP_LOG_PERIOD_NS + 1,
        "{maps} maps in {last_t} ns"
    );
    // The log's declaration is the one summary.json reports.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let d = log.declaration.expect("a declaration in the log");
    assert_eq!(summary["declared"]["x_m"].as_f64().unwrap(), d.x_m);
    assert_eq!(summary["declared"]["y_m"].as_f64().unwrap(), d.y_m);
    // The log's commands are commands.csv's, bit for bit.
    let csv = std::fs::read_to_string(out.join("commands.csv")).unwrap();
    for (line, c) in csv.lines().skip(1).zip(&log.commands) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f[4], format!("{:016x}", c.heading_deg.to_bits()), "{line}");
        assert_eq!(f[5], format!("{:016x}", c.speed_mps.to_bits()), "{line}");
    }

    let mcap = out.join("mission.mcap");
    let o = cpt(&["replay", mcap.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert_eq!(
        t.trim(),
        format!("identical ({} commands)", log.commands.len())
    );

    let o = cpt(&["log", "summary", mcap.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("closed normally") && t.contains("DECLARED"),
        "{t}"
    );
    assert!(t.contains(&format!("{} samples", log.samples.len())), "{t}");

    let png = out.join("replot.png");
    // The map is rebuilt from the logged samples: likelihood.png beside.
    let likelihood = out.join("likelihood.png");
    let _ = std::fs::remove_file(&likelihood);
    let o = cpt(&[
        "plot",
        mcap.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(
        &std::fs::read(&likelihood).expect("likelihood.png from the log")[..8],
        b"\x89PNG\r\n\x1a\n"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Write `log` back with command `i` changed by one ulp of heading.
fn tamper(log: &missionlog::MissionLog, i: usize, path: &Path) {
    let mut meta = LogMeta::default();
    for (k, v) in &log.facts {
        meta = meta.fact(k, v);
    }
    for (name, bytes) in &log.attachments {
        meta = meta.attach(name, "application/toml", bytes.clone());
    }
    let w = LogWriter::create(path, &meta, Overflow::Wait).unwrap();
    for (k, (s, c)) in log.samples.iter().zip(&log.commands).enumerate() {
        w.push(Entry::Sample(*s));
        let mut c = *c;
        if k == i {
            c.heading_deg = f64::from_bits(c.heading_deg.to_bits() + 1);
        }
        w.push(Entry::Command(c));
    }
    w.finish().unwrap();
}

#[test]
fn a_replay_names_the_first_command_that_differs_by_one_ulp() {
    let out = out_dir("tamper");
    let log = sim_log(&out);
    let bad = out.join("tampered.mcap");
    let i = log.samples.len() / 2;
    tamper(&log, i, &bad);
    let o = cpt(&["replay", bad.to_str().unwrap()]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains(&format!("DIVERGED at sample {i} "))
            && t.contains(&format!("after {i} identical")),
        "{t}"
    );
    // The same log cut in the middle (a torn copy): the part it holds
    // replays identically, but the replay says the log is incomplete and
    // exits 2.
    let torn = out.join("torn.mcap");
    let bytes = std::fs::read(out.join("mission.mcap")).unwrap();
    std::fs::write(&torn, &bytes[..bytes.len() / 2]).unwrap();
    let o = cpt(&["replay", torn.to_str().unwrap()]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(t.contains("INCOMPLETE") && t.contains("truncated"), "{t}");
    // A file that is no log at all: exit 2, named.
    let o = cpt(&["replay", "config/mission.toml"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("config/mission.toml") && t.contains("not a cpt mission log"),
        "{t}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The Python interpreter with the official `mcap` reader (PyPI `mcap`;
/// `CPT_MCAP_PYTHON`, which `.ci/run` sets, or as `python_with` finds it).
fn mcap_python() -> String {
    cpt_testkit::python_with("mcap", "mcap>=1.1,<2", "CPT_MCAP_PYTHON", "mcap-venv")
}

#[test]
fn the_official_python_mcap_reader_opens_a_sim_log() {
    let python = mcap_python();
    let out = out_dir("python");
    let log = sim_log(&out);
    let o = Command::new(&python)
        .arg(root().join("scripts/mcap_check.py"))
        .arg(out.join("mission.mcap"))
        .output()
        .expect("run the Python mcap reader");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let seen: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        seen["counts"]["/cpt/sample"].as_u64(),
        Some(log.samples.len() as u64)
    );
    assert_eq!(
        seen["counts"]["/cpt/command"].as_u64(),
        Some(log.commands.len() as u64)
    );
    assert_eq!(seen["encodings"]["/cpt/sample"][0], "jsonschema");
    assert_eq!(seen["metadata"]["cpt"]["seed"], default_seed().as_str());
    assert_eq!(
        seen["attachments"],
        serde_json::json!([
            missionlog::MISSION_ATTACHMENT,
            missionlog::SCENARIO_ATTACHMENT
        ])
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Every message of a `cpt sim` log fits the JSON schema its channel
/// carries (derived from the message's type), and those schemas are the
/// ones `cpt schema log` publishes.
#[test]
fn every_message_of_a_sim_log_fits_its_channels_schema() {
    let out = out_dir("schema");
    let _ = sim_log(&out);
    let bytes = std::fs::read(out.join("mission.mcap")).unwrap();
    let o = cpt(&["schema", "log"]);
    assert!(o.status.success(), "{}", text(&o));
    let published: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for t in missionlog::Topic::ALL {
        assert_eq!(missionlog::schema(t), published[t.name()], "{}", t.name());
    }
    let checked = cpt_testkit::json_schema::validate_mcap(&bytes).unwrap();
    for t in [
        "/cpt/sample",
        "/cpt/command",
        "/cpt/status",
        "/cpt/behavior",
        "/cpt/detection",
        "/cpt/declaration_point",
        "/cpt/declaration_list",
        "/cpt/declaration",
        "/cpt/event",
        "/cpt/log",
        "/cpt/location",
        "/cpt/declared_location",
        "/cpt/true_source_location",
        "/cpt/pose",
        "/cpt/map",
        "/cpt/scene",
    ] {
        assert!(
            checked.get(t).is_some_and(|n| *n > 0),
            "no {t}: {checked:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The default mission, logged in files of at most a minute of mission
/// time each, reads and replays as the one-file log does: every sample,
/// command, switch, detection and the declaration, in order; each file is
/// a complete MCAP of its own.
#[test]
fn a_rotated_sim_log_reads_and_replays_exactly_as_the_unrotated_one() {
    let whole_out = out_dir("whole");
    let whole = sim_log(&whole_out);
    let out = out_dir("rotated");
    std::fs::create_dir_all(&out).unwrap();
    let mission = out.join("mission-rotated.toml");
    let shipped = std::fs::read_to_string(root().join("config/mission.toml")).unwrap();
    std::fs::write(&mission, format!("{shipped}\n[log]\nrotate_s = 60.0\n")).unwrap();
    let o = cpt(&[
        "sim",
        "--config",
        mission.to_str().unwrap(),
        "--scenario",
        "config/scenarios/default.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let first = out.join("mission.mcap");
    let rotated = missionlog::read(&first).unwrap();
    let minutes = whole.duration_s() / 60.0;
    assert!(
        f64::from(rotated.files) >= minutes.floor(),
        "{} files for {minutes:.1} minutes",
        rotated.files
    );
    assert!(rotated.closed && rotated.truncated.is_none() && rotated.dropped == 0);
    assert_eq!(rotated.samples, whole.samples);
    assert_eq!(rotated.commands, whole.commands);
    assert_eq!(rotated.switches, whole.switches);
    assert_eq!(rotated.detections, whole.detections);
    assert_eq!(rotated.aborts, whole.aborts);
    assert_eq!(rotated.declaration, whole.declaration);
    assert_eq!(rotated.counts, whole.counts);
    // Each file stands alone: its summary, its schemas, the mission file.
    for n in 0..rotated.files {
        let p = missionlog::sequence_path(&first, n);
        let bytes = std::fs::read(&p).unwrap();
        let summary = mcap::Summary::read(&bytes)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .unwrap_or_else(|| panic!("{}: no summary", p.display()));
        assert!(!summary.channels.is_empty(), "{}", p.display());
        assert!(
            summary
                .attachment_indexes
                .iter()
                .any(|a| a.name == missionlog::MISSION_ATTACHMENT),
            "{}",
            p.display()
        );
    }
    let o = cpt(&["replay", first.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert_eq!(
        t.trim(),
        format!("identical ({} commands)", whole.commands.len())
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&whole_out);
}
