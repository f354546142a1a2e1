//! `cpt top`: live view of a running stack.

use std::process::ExitCode;

use super::{failed, CmdResult, DomainArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Stop after this many seconds (0: until Ctrl-C).
    #[arg(long, default_value_t = 0.0)]
    pub seconds: f64,
}

pub fn run(a: &Args) -> CmdResult {
    let d = &a.domain;
    d.existing()?;
    cpt::top::run(&d.domain, &d.root.ipc_root, d.vehicle, a.seconds, 0).map_err(failed)?;
    Ok(ExitCode::SUCCESS)
}
