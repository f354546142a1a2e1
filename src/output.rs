//! What a mission writes to its output directory besides the log:
//! `summary.json`, `trajectory.png` and `commands.csv` (the same for
//! `cpt sim` and `cpt run`).

use std::path::Path;

use cpt_protocol::MissionConfig;

use crate::lockstep::MissionRun;
use crate::plot;
use crate::report::Summary;

/// One command as `commands.csv` records it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandRow {
    /// Sample time, ns.
    pub t_ns: u64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    /// The sample it answers (0: a safe command with no sample to answer).
    pub sample_seq: u64,
}

/// Write summary.json, trajectory.png and commands.csv into `out`.
pub fn write_mission(
    out: &Path,
    summary: &Summary,
    run: &MissionRun,
    cfg: &MissionConfig,
    (scenario_path, seed): (&Path, u64),
    commands: &[CommandRow],
) -> Result<(), String> {
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(summary).map_err(|e| e.to_string())?;
    std::fs::write(&json, text + "\n")
        .map_err(|e| format!("{}: cannot write: {e}", json.display()))?;
    let title = format!(
        "{} / {} seed {}: {}",
        cfg.mission.name,
        scenario_path
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned()),
        seed,
        run.outcome.name()
    );
    plot::trajectory(run, &cfg.oparea, &title, &out.join("trajectory.png"))
        .map_err(|e| e.to_string())?;
    let csv = out.join("commands.csv");
    std::fs::write(&csv, commands_csv(commands))
        .map_err(|e| format!("{}: cannot write: {e}", csv.display()))
}

/// One row per command: the sample it answers, its time and the exact
/// bits of heading and speed.
pub fn commands_csv(commands: &[CommandRow]) -> String {
    let mut s = String::from("sample_seq,t_ns,heading_deg,speed_mps,heading_bits,speed_bits\n");
    for c in commands {
        s.push_str(&format!(
            "{},{},{},{},{:016x},{:016x}\n",
            c.sample_seq,
            c.t_ns,
            c.heading_deg,
            c.speed_mps,
            c.heading_deg.to_bits(),
            c.speed_mps.to_bits()
        ));
    }
    s
}
