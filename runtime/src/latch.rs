//! The watchdog's persisted abort latch: one small file per domain, written
//! and synced by `cpt-watchdog` when it latches, read by it at start-up (a
//! restarted watchdog keeps the vehicle aborted) and by `cpt abort`.
//!
//! Format: the cause code and its name on the first line (`2 nav_stale`).
//!
//! Fails closed: a file that exists but cannot be read, or whose first
//! word is not a known cause code, is a [`LatchError`], which every reader
//! must treat as latched. Only a missing file means "no abort latched".

use std::io::Write;
use std::path::{Path, PathBuf};

use cpt_protocol::codes::AbortCode;

use crate::ipc::Domain;

/// What a latch file says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LatchState {
    /// No latch file: nothing latched.
    Clear,
    Latched(AbortCode),
}

/// A latch file that exists but says nothing usable: treat as latched.
#[derive(Debug, thiserror::Error)]
pub enum LatchError {
    #[error("{path}: cannot read the abort latch: {source}")]
    Unreadable {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: abort latch holds {text:?}, expected a cause code 1-{max} and its name")]
    Unparsable {
        path: PathBuf,
        text: String,
        max: usize,
    },
}

/// Open a latch-directory file never through a symlink; for writing it is
/// created or truncated owner-only (0600).
fn open_private(path: &Path, write: bool) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    if write {
        o.write(true).create(true).truncate(true).mode(0o600);
    } else {
        o.read(true);
    }
    o.custom_flags(libc::O_NOFOLLOW).open(path)
}

/// The latch file of a domain: beside its iceoryx2 root,
/// `<ipc-root>/<kind>_<domain>.abort`.
pub fn default_path(domain: &Domain) -> PathBuf {
    let mut p = domain.root().into_os_string();
    p.push(".abort");
    PathBuf::from(p)
}

/// The longest latch file read: anything longer is not a latch.
const MAX_LATCH_BYTES: u64 = 256;

/// Read a latch file (fails closed: see the module docs).
pub fn read(path: &Path) -> Result<LatchState, LatchError> {
    use std::io::Read;
    let unreadable = |source| LatchError::Unreadable {
        path: path.to_path_buf(),
        source,
    };
    // Never through a symlink: the latch lives in the private root.
    let file = match open_private(path, false) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(LatchState::Clear),
        Err(e) => return Err(unreadable(e)),
    };
    let mut text = String::new();
    file.take(MAX_LATCH_BYTES)
        .read_to_string(&mut text)
        .map_err(unreadable)?;
    text.split_whitespace()
        .next()
        .and_then(|w| w.parse::<u8>().ok())
        .and_then(|c| AbortCode::try_from(c).ok())
        .map(LatchState::Latched)
        .ok_or_else(|| LatchError::Unparsable {
            path: path.to_path_buf(),
            text: text.trim().chars().take(64).collect(),
            max: AbortCode::ALL.len(),
        })
}

/// Persist a latch (created owner-only, 0600, never through a symlink;
/// written and synced).
pub fn write(path: &Path, cause: AbortCode) -> std::io::Result<()> {
    let mut f = open_private(path, true)?;
    writeln!(f, "{} {}", cause as u8, cause.name())?;
    f.sync_all()
}

/// Where an operator's reset leaves its reason for the watchdog.
pub fn reset_request_path(latch: &Path) -> PathBuf {
    let mut p = latch.as_os_str().to_os_string();
    p.push(".reset");
    PathBuf::from(p)
}

/// An operator's reset: the reason is written beside the latch (0600, not
/// through a symlink), then the latch is removed; a running watchdog
/// notices within its latch check, records the reason and resets.
pub fn request_reset(latch: &Path, reason: &str) -> std::io::Result<()> {
    let mut f = open_private(&reset_request_path(latch), true)?;
    writeln!(f, "{reason}")?;
    f.sync_all()?;
    std::fs::remove_file(latch)
}

/// Take the reason an operator's reset left (empty when none).
pub fn take_reset_reason(latch: &Path) -> String {
    use std::io::Read;
    let path = reset_request_path(latch);
    let mut text = String::new();
    if let Ok(f) = open_private(&path, false) {
        let _ = f.take(MAX_LATCH_BYTES).read_to_string(&mut text);
        let _ = std::fs::remove_file(&path);
    }
    text.trim().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(test: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cpt-latch-{test}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_reset_request_clears_the_latch_and_hands_over_its_reason_once() {
        let d = dir("reset");
        let p = d.join("r.abort");
        write(&p, AbortCode::Cage).unwrap();
        request_reset(&p, "vehicle recovered, cage checked").unwrap();
        assert_eq!(read(&p).unwrap(), LatchState::Clear);
        assert_eq!(take_reset_reason(&p), "vehicle recovered, cage checked");
        assert_eq!(take_reset_reason(&p), "", "taken once");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_missing_latch_is_clear_and_a_written_one_reads_back() {
        let d = dir("rw");
        let p = d.join("rw.abort");
        assert_eq!(read(&p).unwrap(), LatchState::Clear);
        write(&p, AbortCode::NavStale).unwrap();
        assert_eq!(read(&p).unwrap(), LatchState::Latched(AbortCode::NavStale));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_latch_that_cannot_be_parsed_or_read_is_an_error_not_clear() {
        let d = dir("bad");
        for (name, text) in [
            ("empty", ""),
            ("junk", "hello"),
            ("zero", "0 none"),
            ("unknown", "99 x"),
        ] {
            let p = d.join(format!("{name}.abort"));
            std::fs::write(&p, text).unwrap();
            assert!(
                matches!(read(&p), Err(LatchError::Unparsable { .. })),
                "{name}: {:?}",
                read(&p)
            );
        }
        // A directory where the file should be cannot be read as a latch.
        let p = d.join("isdir.abort");
        std::fs::create_dir_all(&p).unwrap();
        assert!(matches!(read(&p), Err(LatchError::Unreadable { .. })));
        let _ = std::fs::remove_dir_all(&d);
    }
}
