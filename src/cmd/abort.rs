//! `cpt abort`: show or clear the watchdog's latched abort of a domain.
//! Fails closed: a latch file that cannot be read or parsed is reported as
//! an error (exit 1), never as "no abort latched".

use std::path::PathBuf;
use std::process::ExitCode;

use cpt_runtime::latch::{self, LatchState};

use super::{failed, CmdResult, DomainArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Clear the latch (operator action; needs --reason).
    #[arg(long, requires = "reason")]
    pub reset: bool,
    /// Why the abort may be cleared: recorded by the watchdog and in the
    /// mission log (at most 64 bytes are carried).
    #[arg(long, value_name = "TEXT")]
    pub reason: Option<String>,
    /// The watchdog's latch file, when not the domain's default.
    #[arg(long, value_name = "FILE")]
    pub latch_file: Option<PathBuf>,
}

pub fn run(a: &Args) -> CmdResult {
    let d = a.domain.open()?;
    let name = &a.domain.domain;
    let path = a
        .latch_file
        .clone()
        .unwrap_or_else(|| latch::default_path(&d));
    let state = latch::read(&path);
    match state {
        Ok(LatchState::Clear) => {
            println!("domain {name}: no abort latched ({})", path.display());
            Ok(ExitCode::SUCCESS)
        }
        Ok(LatchState::Latched(code)) if !a.reset => {
            println!(
                "domain {name}: ABORT latched, cause {code} ({}); clear with --reset",
                path.display()
            );
            Ok(ExitCode::FAILURE)
        }
        Err(e) if !a.reset => Err(failed(format!(
            "{e}: the watchdog treats it as a latched abort; clear with --reset"
        ))),
        latched => {
            let reason = a.reason.as_deref().unwrap_or_default();
            latch::request_reset(&path, reason)
                .map_err(|e| failed(format!("{}: {e}", path.display())))?;
            let cause = match latched {
                Ok(LatchState::Latched(code)) => code.name(),
                _ => "unreadable latch",
            };
            println!(
                "domain {name}: abort ({cause}) cleared; a running watchdog resets within 0.5 s"
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
