//! `cpt replay`, `cpt plot` and `cpt log summary`: what can be done with a
//! mission log.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use cpt_mission::logtools;
use cpt_mission::plot;
use cpt_missionlog::MissionLog;
use cpt_protocol::Nanos;

use super::{failed, invalid, CmdResult};

#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// Mission log (mission.mcap from cpt run or cpt sim).
    pub log: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct PlotArgs {
    /// Mission log (mission.mcap from cpt run or cpt sim).
    pub log: PathBuf,
    /// Output file (default: trajectory.png beside the log).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(clap::Subcommand, Debug)]
pub enum LogCmd {
    /// Print what the mission did: behaviors, detections, declaration,
    /// aborts, loop statistics, and whether the log was closed.
    Summary {
        /// Mission log (mission.mcap).
        log: PathBuf,
    },
}

fn read(path: &Path) -> Result<MissionLog, super::CliError> {
    cpt_missionlog::read(path).map_err(invalid)
}

pub fn replay(a: &ReplayArgs) -> CmdResult {
    let log = read(&a.log)?;
    let r = logtools::replay(&log).map_err(invalid)?;
    // A log cut short (a killed writer, a torn file) replays only in part:
    // say so and exit 2, whatever the part shows.
    let incomplete = match (&log.truncated, log.closed) {
        (Some(why), _) => Some(format!("truncated: {why}")),
        (None, false) => Some("not closed by its writer (killed or still writing)".to_string()),
        (None, true) => None,
    };
    Ok(match r.divergence {
        None if incomplete.is_some() => {
            println!(
                "INCOMPLETE: identical for the {} commands the log holds, but the log is {}",
                r.compared,
                incomplete.unwrap_or_default()
            );
            ExitCode::from(super::EXIT_INVALID)
        }
        None => {
            println!("identical ({} commands)", r.compared);
            ExitCode::SUCCESS
        }
        Some(d) => {
            println!(
                "DIVERGED at sample {} (seq {}, t {:.3} s) after {} identical commands: {}",
                d.index,
                d.sample_seq,
                Nanos(d.t_ns).as_secs_f64(),
                r.compared,
                d.what
            );
            ExitCode::FAILURE
        }
    })
}

pub fn summary(cmd: &LogCmd) -> CmdResult {
    let LogCmd::Summary { log } = cmd;
    print!("{}", logtools::summary(&read(log)?));
    Ok(ExitCode::SUCCESS)
}

pub fn plot(a: &PlotArgs) -> CmdResult {
    let log = read(&a.log)?;
    let mission = log.mission().map_err(invalid)?;
    let run = logtools::run_from_log(&log, &mission);
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.log.with_file_name("trajectory.png"));
    let title = format!(
        "{} / {} seed {}: {} (from the log, navigated track)",
        mission.mission.name,
        log.facts
            .get("scenario")
            .and_then(|s| Path::new(s).file_stem())
            .map_or(String::from("vehicle"), |s| s
                .to_string_lossy()
                .into_owned()),
        log.facts.get("seed").map_or("?", String::as_str),
        run.outcome.name()
    );
    plot::trajectory(&run, &mission.oparea, &title, &out).map_err(failed)?;
    println!("wrote {}", out.display());
    let lk = out.with_file_name("likelihood.png");
    for path in plot::likelihoods(&run, &mission.oparea, &title, &lk).map_err(failed)? {
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
