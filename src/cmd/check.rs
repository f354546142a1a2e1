//! `cpt check`: validate a mission file without starting anything.

use std::path::PathBuf;
use std::process::ExitCode;

use super::{load_mission, CmdResult};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mission file (TOML).
    pub file: PathBuf,
}

pub fn run(a: &Args) -> CmdResult {
    let cfg = load_mission(&a.file)?;
    println!("ok: {}: {}", a.file.display(), cfg.summary());
    Ok(ExitCode::SUCCESS)
}
