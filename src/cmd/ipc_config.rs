//! `cpt ipc-config`: the iceoryx2 configuration of a domain, as an
//! `iceoryx2.toml` an outside tool loads (the `iox2` CLI, the Python or C++
//! bindings): its root path and its prefix, salt included. Reading the salt
//! needs the stack's user (it is kept 0600 in the private IPC root).

use std::path::PathBuf;
use std::process::ExitCode;

use super::{failed, CmdResult, DomainArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Write the file here instead of standard output (mode 0600: the
    /// prefix is the domain's secret).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(a: &Args) -> CmdResult {
    let d = &a.domain;
    let domain = d.existing()?;
    let cfg = domain.config().map_err(failed)?;
    let text = toml::to_string(&cfg).map_err(|e| failed(format!("iceoryx2 config: {e}")))?;
    let text = format!(
        "# iceoryx2 configuration of the cpt domain {:?} ({}), written by `cpt ipc-config`.\n\
         # The prefix holds the domain's salt: keep this file private.\n{text}",
        d.domain,
        if d.vehicle { "vehicle" } else { "simulated" }
    );
    match &a.out {
        None => print!("{text}"),
        Some(path) => {
            use std::io::Write;
            use std::os::unix::fs::OpenOptionsExt;
            std::fs::OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(true)
                .mode(0o600)
                .open(path)
                .and_then(|mut f| f.write_all(text.as_bytes()))
                .map_err(|e| failed(format!("{}: {e}", path.display())))?;
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
