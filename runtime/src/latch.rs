//! The watchdog's abort latch on disk: one small file per domain, the
//! *record* of the latch `cpt-watchdog` holds in memory. It is written
//! (atomically, synced) when the watchdog latches, read at start-up (a
//! restarted watchdog keeps the vehicle aborted) and by `cpt abort`.
//!
//! Format: the cause code and its name on the first line (`2 nav_stale`).
//!
//! Contract, all of it failing closed:
//! * The latch is the watchdog's state, the file only its record. A record
//!   that vanishes, changes, is not a private regular file of ours or
//!   cannot be written never clears an abort: the [`Keeper`] reports it
//!   ([`LatchRecord`]) and writes the record again. Only an operator's
//!   reset request ([`request_reset`]: a cause and a reason) clears it.
//! * Nothing at the path is trusted: it is opened without following links
//!   and without blocking (a FIFO or a device cannot stall the reader), and
//!   `fstat` must show a regular file owned by this user that nobody else
//!   may read or write before a byte is read. Anything else is a
//!   [`LatchError`], which every reader treats as latched. Only a missing
//!   file means "nothing recorded".
//! * The watchdog's judging loop does no latch I/O: the [`Keeper`] thread
//!   does it all and talks to the loop over bounded channels, so a stuck
//!   file system delays the record, never a verdict.

use std::io::{Read, Write};
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crossbeam::channel::{self, Receiver, RecvTimeoutError, Sender, TrySendError};

use cpt_protocol::codes::{AbortCode, LatchRecord};

use crate::ipc::Domain;

/// What a latch file says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LatchState {
    /// No latch file: nothing recorded.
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
    #[error(
        "{path}: the abort latch is {what}, not a private regular file of this user (uid {uid})"
    )]
    NotPrivate {
        path: PathBuf,
        what: String,
        uid: u32,
    },
    #[error("{path}: abort latch holds {text:?}, expected a cause code 1-{max} and its name")]
    Unparsable {
        path: PathBuf,
        text: String,
        max: usize,
    },
}

impl LatchError {
    /// How the record is reported.
    pub fn record(&self) -> LatchRecord {
        match self {
            LatchError::NotPrivate { .. } => LatchRecord::NotPrivate,
            LatchError::Unreadable { .. } | LatchError::Unparsable { .. } => {
                LatchRecord::Unreadable
            }
        }
    }
}

fn euid() -> u32 {
    // SAFETY: geteuid(2) has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// What a non-regular file is, for an error.
fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_symlink() {
        "a symlink"
    } else if t.is_char_device() || t.is_block_device() {
        "a device"
    } else {
        "not a regular file"
    }
}

/// Why `meta` is not a private regular file of this user, if it is not.
fn not_private(meta: &std::fs::Metadata) -> Option<String> {
    if !meta.file_type().is_file() {
        return Some(kind_of(meta).to_string());
    }
    if meta.uid() != euid() {
        return Some(format!("owned by uid {}", meta.uid()));
    }
    if meta.mode() & 0o077 != 0 {
        return Some(format!(
            "mode {:04o} (open to others)",
            meta.mode() & 0o7777
        ));
    }
    None
}

/// Open a file of the private root for reading: never through a symlink,
/// never blocking (a FIFO opens at once; a socket fails), and checked with
/// `fstat` to be a private regular file of ours before anything is read.
/// `Ok(None)` when there is nothing at the path.
fn open_private_file(path: &Path) -> Result<Option<std::fs::File>, LatchError> {
    let unreadable = |source| LatchError::Unreadable {
        path: path.to_path_buf(),
        source,
    };
    let refused = |what: String| LatchError::NotPrivate {
        path: path.to_path_buf(),
        what,
        uid: euid(),
    };
    let opened = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path);
    let file = match opened {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        // O_NOFOLLOW on a symlink (ELOOP), a socket (ENXIO): say what it is.
        Err(e) => {
            return Err(match std::fs::symlink_metadata(path) {
                Ok(meta) if not_private(&meta).is_some() => refused(kind_of(&meta).to_string()),
                _ => unreadable(e),
            })
        }
    };
    let meta = file.metadata().map_err(unreadable)?;
    match not_private(&meta) {
        Some(what) => Err(refused(what)),
        None => Ok(Some(file)),
    }
}

/// The latch file of a domain: beside its iceoryx2 root,
/// `<ipc-root>/<kind>_<domain>.abort`.
pub fn default_path(domain: &Domain) -> PathBuf {
    let mut p = domain.root().into_os_string();
    p.push(".abort");
    PathBuf::from(p)
}

/// The longest latch or request file read: anything longer is refused.
const MAX_FILE_BYTES: u64 = 512;

/// Read at most [`MAX_FILE_BYTES`] of a checked file as UTF-8.
fn read_text(path: &Path, file: std::fs::File) -> Result<String, LatchError> {
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES)
        .read_to_end(&mut bytes)
        .map_err(|source| LatchError::Unreadable {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// Read a latch file (fails closed: see the module docs).
pub fn read(path: &Path) -> Result<LatchState, LatchError> {
    let Some(file) = open_private_file(path)? else {
        return Ok(LatchState::Clear);
    };
    let text = read_text(path, file)?;
    parse_cause(&text)
        .map(LatchState::Latched)
        .ok_or_else(|| LatchError::Unparsable {
            path: path.to_path_buf(),
            text: text.trim().chars().take(64).collect(),
            max: AbortCode::ALL.len(),
        })
}

/// The cause code that starts `text`, if it is one.
fn parse_cause(text: &str) -> Option<AbortCode> {
    text.split_whitespace()
        .next()
        .and_then(|w| w.parse::<u8>().ok())
        .and_then(|c| AbortCode::try_from(c).ok())
}

/// Write `text` to `path` atomically: a fresh 0600 file beside it (never
/// through a symlink), synced, renamed over whatever is at the path, and
/// the directory synced. A reader sees the old record or the new one,
/// never half of one.
fn write_atomically(path: &Path, text: &str) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(&tmp)
        .and_then(|mut f| f.write_all(text.as_bytes()).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    std::fs::File::open(dir).and_then(|d| d.sync_all())
}

/// Persist a latch (atomically, owner-only, synced).
pub fn write(path: &Path, cause: AbortCode) -> std::io::Result<()> {
    write_atomically(path, &format!("{} {}\n", cause as u8, cause.name()))
}

/// Remove a latch's record (nothing there is not an error).
fn remove(path: &Path) -> std::io::Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Where an operator's reset request waits for the watchdog.
pub fn reset_request_path(latch: &Path) -> PathBuf {
    let mut p = latch.as_os_str().to_os_string();
    p.push(".reset");
    PathBuf::from(p)
}

/// The longest reset reason, bytes.
pub const MAX_REASON_BYTES: usize = 200;

/// A reset reason is 1-[`MAX_REASON_BYTES`] bytes of printable UTF-8
/// (no control characters: it goes into logs and journals).
pub fn check_reason(reason: &str) -> Result<(), String> {
    if reason.trim().is_empty() {
        return Err("a reset reason must not be empty".into());
    }
    if reason.len() > MAX_REASON_BYTES {
        return Err(format!(
            "a reset reason is at most {MAX_REASON_BYTES} bytes (this one has {})",
            reason.len()
        ));
    }
    if let Some(c) = reason.chars().find(|c| c.is_control()) {
        return Err(format!("a reset reason must be printable: it holds {c:?}"));
    }
    Ok(())
}

/// An operator's reset request: clear the abort of `cause`, for `reason`.
/// Written atomically beside the latch (0600); the watchdog takes it,
/// clears its latch if the cause is the one latched, and removes the
/// request and the latch file. The latch file itself is left alone here:
/// it is the watchdog's record, and the request is the only way to clear.
pub fn request_reset(latch: &Path, cause: AbortCode, reason: &str) -> std::io::Result<()> {
    check_reason(reason).map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    write_atomically(
        &reset_request_path(latch),
        &format!("{} {}\n{reason}\n", cause as u8, cause.name()),
    )
}

/// Whether a reset request is waiting beside `latch`.
pub fn reset_pending(latch: &Path) -> bool {
    std::fs::symlink_metadata(reset_request_path(latch)).is_ok()
}

/// A reset request, as the watchdog reads it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResetRequest {
    /// The cause the operator saw latched.
    pub cause: AbortCode,
    pub reason: String,
}

/// Take the reset request beside `latch` (read, then removed, whatever it
/// held): `None` when there is none, an error naming what is wrong with
/// one that cannot be honoured.
fn take_reset_request(latch: &Path) -> Option<Result<ResetRequest, String>> {
    let path = reset_request_path(latch);
    let read = match open_private_file(&path) {
        Ok(None) => return None,
        Ok(Some(f)) => read_text(&path, f).map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    };
    let _ = remove(&path);
    Some(read.and_then(|text| {
        let (head, reason) = text.split_once('\n').unwrap_or((&text, ""));
        let reason = reason.strip_suffix('\n').unwrap_or(reason);
        let cause = parse_cause(head)
            .ok_or_else(|| format!("{}: names no abort cause ({head:?})", path.display()))?;
        check_reason(reason).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(ResetRequest {
            cause,
            reason: reason.to_string(),
        })
    }))
}

/// What the watchdog's loop tells the keeper.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    /// The watchdog latched (or restored) an abort of this cause.
    Latched(AbortCode),
    /// The operator's reset cleared the latch.
    Cleared,
}

/// What the keeper tells the watchdog's loop.
#[derive(Debug)]
pub enum Report {
    /// The record found at start-up (sent first, once).
    Startup(Result<LatchState, LatchError>),
    /// The record's state changed (`detail` says what was found or what
    /// failed, for the log).
    Record { record: LatchRecord, detail: String },
    /// A record appeared while nothing was latched: fail closed, latch it.
    Appeared(Result<AbortCode, LatchError>),
    /// An operator's valid reset request.
    Reset(ResetRequest),
    /// A reset request that was refused (and removed), and why.
    ResetRefused(String),
}

/// How often the keeper checks the record and looks for reset requests.
pub const KEEPER_PERIOD: Duration = Duration::from_millis(100);

/// Room in each direction between the loop and the keeper: orders come
/// only on latch changes, reports only on changes of the record.
const CHANNEL_CAPACITY: usize = 64;

/// The thread that does all of the watchdog's latch I/O.
pub struct Keeper {
    orders: Sender<Order>,
    reports: Receiver<Report>,
    _thread: std::thread::JoinHandle<()>,
}

impl Keeper {
    /// Start the keeper of the latch at `path`: it reads the record at once
    /// and reports it ([`Report::Startup`]), then checks it every
    /// [`KEEPER_PERIOD`].
    pub fn start(path: PathBuf) -> std::io::Result<Keeper> {
        let (orders, order_rx) = channel::bounded(CHANNEL_CAPACITY);
        let (report_tx, reports) = channel::bounded(CHANNEL_CAPACITY);
        let thread = std::thread::Builder::new()
            .name("latch".into())
            .spawn(move || keep(&path, &order_rx, &report_tx))?;
        Ok(Keeper {
            orders,
            reports,
            _thread: thread,
        })
    }

    /// Hand an order to the keeper without blocking; false when it cannot
    /// take it (its queue is full: the keeper is stuck).
    pub fn order(&self, o: Order) -> bool {
        match self.orders.try_send(o) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
        }
    }

    /// The next report, if any (never blocks).
    pub fn report(&self) -> Option<Report> {
        self.reports.try_recv().ok()
    }

    /// Wait at most `d` for the next report.
    pub fn report_within(&self, d: Duration) -> Option<Report> {
        self.reports.recv_timeout(d).ok()
    }
}

/// The keeper's loop: see [`Keeper`].
fn keep(path: &Path, orders: &Receiver<Order>, reports: &Sender<Report>) {
    let send = |r: Report| reports.send(r).is_ok();
    let startup = read(path);
    // What the record must say: the loop restores what was found, and an
    // unreadable record is a latched `latch_unreadable`.
    let mut expected = match &startup {
        Ok(LatchState::Clear) => None,
        Ok(LatchState::Latched(c)) => Some(*c),
        Err(_) => Some(AbortCode::LatchUnreadable),
    };
    if !send(Report::Startup(startup)) {
        return;
    }
    let mut record = LatchRecord::Ok;
    let note = |record_now: LatchRecord, detail: String, record: &mut LatchRecord| {
        if record_now != *record {
            *record = record_now;
            return send(Report::Record {
                record: record_now,
                detail,
            });
        }
        true
    };
    // Every order is answered (the log says when the record holds the
    // latch), not only a change of the record.
    let answer = |done: std::io::Result<()>, ok: String, record: &mut LatchRecord| {
        let (r, detail) = match done {
            Ok(()) => (LatchRecord::Ok, ok),
            Err(e) => (LatchRecord::Unwritable, format!("{}: {e}", path.display())),
        };
        *record = r;
        send(Report::Record { record: r, detail })
    };
    loop {
        // Orders first: a check never judges the record against a latch
        // the loop has already left.
        match orders.recv_timeout(KEEPER_PERIOD) {
            Ok(Order::Latched(c)) => {
                expected = Some(c);
                if !answer(
                    write(path, c),
                    format!("latch recorded ({})", c.name()),
                    &mut record,
                ) {
                    return;
                }
                continue;
            }
            Ok(Order::Cleared) => {
                expected = None;
                let _ = remove(&reset_request_path(path));
                if !answer(
                    remove(path),
                    "latch record removed (reset)".into(),
                    &mut record,
                ) {
                    return;
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => return,
            Err(RecvTimeoutError::Timeout) => {}
        }
        let found = read(path);
        match expected {
            Some(c) => {
                if let Some(req) = take_reset_request(path) {
                    let r = match req {
                        Ok(req) => Report::Reset(req),
                        Err(why) => Report::ResetRefused(why),
                    };
                    if !send(r) {
                        return;
                    }
                }
                let problem = match &found {
                    Ok(LatchState::Latched(f)) if *f == c => None,
                    Ok(LatchState::Latched(f)) => Some((
                        LatchRecord::Disagrees,
                        format!(
                            "{}: holds {} while {} is latched",
                            path.display(),
                            f.name(),
                            c.name()
                        ),
                    )),
                    Ok(LatchState::Clear) => Some((
                        LatchRecord::Missing,
                        format!("{}: the latch file is gone", path.display()),
                    )),
                    Err(e) => Some((e.record(), e.to_string())),
                };
                let Some((r, detail)) = problem else {
                    if !note(
                        LatchRecord::Ok,
                        "latch record confirmed".into(),
                        &mut record,
                    ) {
                        return;
                    }
                    continue;
                };
                // The record is wrong: write it again (a rename replaces a
                // FIFO, a socket, a symlink or a foreign file at the path).
                let (r, detail) = match write(path, c) {
                    Ok(()) => (r, format!("{detail}: written again")),
                    Err(e) => (
                        LatchRecord::Unwritable,
                        format!("{detail}; cannot write it again: {e}"),
                    ),
                };
                if !note(r, detail, &mut record) {
                    return;
                }
            }
            None => {
                if let Some(req) = take_reset_request(path) {
                    let why = match req {
                        Ok(_) => "a reset request while nothing is latched: discarded".into(),
                        Err(why) => why,
                    };
                    if !send(Report::ResetRefused(why)) {
                        return;
                    }
                }
                let appeared = match found {
                    Ok(LatchState::Clear) => None,
                    Ok(LatchState::Latched(c)) => Some(Ok(c)),
                    Err(e) => Some(Err(e)),
                };
                if let Some(a) = appeared {
                    // The loop latches it and orders the record written.
                    expected = Some(match &a {
                        Ok(c) => *c,
                        Err(_) => AbortCode::LatchUnreadable,
                    });
                    if !send(Report::Appeared(a)) {
                        return;
                    }
                } else if !note(LatchRecord::Ok, "no latch recorded".into(), &mut record) {
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(test: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cpt-latch-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_missing_latch_is_clear_and_a_written_one_reads_back() {
        let d = dir("rw");
        let p = d.join("rw.abort");
        assert_eq!(read(&p).unwrap(), LatchState::Clear);
        write(&p, AbortCode::NavStale).unwrap();
        assert_eq!(read(&p).unwrap(), LatchState::Latched(AbortCode::NavStale));
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_latch_that_cannot_be_parsed_is_an_error_not_clear() {
        let d = dir("bad");
        for (name, text) in [
            ("empty", ""),
            ("junk", "hello"),
            ("zero", "0 none"),
            ("unknown", "99 x"),
        ] {
            let p = d.join(format!("{name}.abort"));
            std::fs::write(&p, text).unwrap();
            std::fs::set_permissions(&p, std::os::unix::fs::PermissionsExt::from_mode(0o600))
                .unwrap();
            assert!(
                matches!(read(&p), Err(LatchError::Unparsable { .. })),
                "{name}: {:?}",
                read(&p)
            );
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    /// Plant each thing that is not a private regular file of ours at `p`:
    /// made beside it and renamed over it, so a keeper checking the path
    /// meanwhile never finds it empty (a directory cannot be renamed over
    /// a file: it is made where nothing is).
    fn plant(p: &Path, what: &str) {
        use std::os::unix::fs::PermissionsExt;
        let tmp = p.with_extension("planting");
        let _ = std::fs::remove_file(&tmp);
        match what {
            "fifo" => {
                let c = std::ffi::CString::new(tmp.as_os_str().as_encoded_bytes()).unwrap();
                // SAFETY: a valid NUL-terminated path.
                assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
            }
            "socket" => {
                let l = std::os::unix::net::UnixListener::bind(&tmp).unwrap();
                std::mem::forget(l);
            }
            "directory" => {
                std::fs::create_dir(p).unwrap();
                return;
            }
            "symlink" => {
                let target = p.with_extension("target");
                write(&target, AbortCode::Cage).unwrap();
                std::os::unix::fs::symlink(&target, &tmp).unwrap();
            }
            "0644 file" => {
                std::fs::write(&tmp, "1 cage\n").unwrap();
                std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o644)).unwrap();
            }
            _ => unreachable!(),
        }
        std::fs::rename(&tmp, p).unwrap();
    }

    const PLANTED: [&str; 5] = ["fifo", "socket", "directory", "symlink", "0644 file"];

    #[test]
    fn anything_but_a_private_regular_file_is_refused_without_blocking() {
        let d = dir("planted");
        for what in PLANTED {
            let p = d.join(format!("{}.abort", what.replace(' ', "_")));
            plant(&p, what);
            // A FIFO with no writer would block a plain open forever; the
            // test thread would hang, and the harness time it out.
            let r = read(&p);
            assert!(
                matches!(r, Err(LatchError::NotPrivate { .. })),
                "{what}: {r:?}"
            );
            assert_eq!(r.unwrap_err().record(), LatchRecord::NotPrivate, "{what}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn reasons_are_one_to_two_hundred_printable_bytes() {
        assert!(check_reason("vehicle recovered, cage checked").is_ok());
        assert!(check_reason(&"x".repeat(MAX_REASON_BYTES)).is_ok());
        assert!(check_reason("é").is_ok());
        for bad in [
            String::new(),
            "   ".to_string(),
            "x".repeat(MAX_REASON_BYTES + 1),
            "line\nbreak".to_string(),
            "bell\u{7}".to_string(),
            "x".repeat(100_000),
        ] {
            assert!(check_reason(&bad).is_err(), "{bad:?}");
        }
    }

    fn next(k: &Keeper) -> Report {
        k.report_within(Duration::from_secs(10))
            .expect("a report from the keeper")
    }

    /// The next report, which must be one of the record's state.
    fn next_record(k: &Keeper) -> (LatchRecord, String) {
        match next(k) {
            Report::Record { record, detail } => (record, detail),
            other => panic!("expected a record report, got {other:?}"),
        }
    }

    #[test]
    fn the_keeper_restores_what_it_finds_and_takes_only_a_reset_of_the_latched_cause() {
        let d = dir("keeper");
        let p = d.join("k.abort");
        write(&p, AbortCode::Cage).unwrap();
        let k = Keeper::start(p.clone()).unwrap();
        assert!(matches!(
            next(&k),
            Report::Startup(Ok(LatchState::Latched(AbortCode::Cage)))
        ));
        // A request for another cause is passed on (the loop refuses it),
        // and an invalid one is refused here; neither clears anything.
        request_reset(&p, AbortCode::NavStale, "wrong cause").unwrap();
        match next(&k) {
            Report::Reset(r) => assert_eq!(r.cause, AbortCode::NavStale),
            other => panic!("{other:?}"),
        }
        write_atomically(&reset_request_path(&p), "1 cage\n\n").unwrap();
        assert!(matches!(next(&k), Report::ResetRefused(_)));
        assert!(!reset_pending(&p), "a refused request is removed");
        request_reset(&p, AbortCode::Cage, "vehicle recovered").unwrap();
        match next(&k) {
            Report::Reset(r) => {
                assert_eq!(r.cause, AbortCode::Cage);
                assert_eq!(r.reason, "vehicle recovered");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(read(&p).unwrap(), LatchState::Latched(AbortCode::Cage));
        assert!(k.order(Order::Cleared));
        assert_eq!(next_record(&k).0, LatchRecord::Ok);
        assert_eq!(read(&p).unwrap(), LatchState::Clear);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_vanished_or_replaced_record_is_reported_and_written_again() {
        let d = dir("vanish");
        let p = d.join("v.abort");
        let k = Keeper::start(p.clone()).unwrap();
        assert!(matches!(next(&k), Report::Startup(Ok(LatchState::Clear))));
        assert!(k.order(Order::Latched(AbortCode::NavStale)));
        let latched = LatchState::Latched(AbortCode::NavStale);
        assert_eq!(
            next_record(&k).0,
            LatchRecord::Ok,
            "every order is answered"
        );
        assert_eq!(read(&p).unwrap(), latched);
        // Deleted: reported missing and written again.
        std::fs::remove_file(&p).unwrap();
        let (r, detail) = next_record(&k);
        assert_eq!(r, LatchRecord::Missing, "{detail}");
        assert!(detail.contains("written again"), "{detail}");
        let (r, _) = next_record(&k);
        assert_eq!(r, LatchRecord::Ok);
        assert_eq!(read(&p).unwrap(), latched);
        // Each planted thing is reported and replaced by the record.
        for what in ["fifo", "socket", "symlink", "0644 file"] {
            plant(&p, what);
            let (r, detail) = next_record(&k);
            assert_eq!(r, LatchRecord::NotPrivate, "{what}: {detail}");
            let (r, _) = next_record(&k);
            assert_eq!(r, LatchRecord::Ok, "{what}");
            assert_eq!(read(&p).unwrap(), latched, "{what}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_directory_at_the_path_is_latched_and_reported_unwritable() {
        let d = dir("isdir");
        let p = d.join("d.abort");
        plant(&p, "directory");
        let k = Keeper::start(p.clone()).unwrap();
        assert!(matches!(
            next(&k),
            Report::Startup(Err(LatchError::NotPrivate { .. }))
        ));
        // The loop latches `latch_unreadable` and orders its record: a
        // directory cannot be renamed over.
        assert!(k.order(Order::Latched(AbortCode::LatchUnreadable)));
        let (r, detail) = next_record(&k);
        assert_eq!(r, LatchRecord::Unwritable, "{detail}");
        // Once the path is free the record is written.
        std::fs::remove_dir(&p).unwrap();
        let (r, _) = next_record(&k);
        assert_eq!(r, LatchRecord::Missing);
        let (r, _) = next_record(&k);
        assert_eq!(r, LatchRecord::Ok);
        assert_eq!(
            read(&p).unwrap(),
            LatchState::Latched(AbortCode::LatchUnreadable)
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_record_that_cannot_be_written_is_reported_unwritable() {
        // A directory that does not exist (as a read-only file system, the
        // rename cannot happen; root ignores a 0500 mode, so the test
        // takes a path nobody can create).
        let p = PathBuf::from("/proc/cpt-latch-test/x.abort");
        let k = Keeper::start(p).unwrap();
        assert!(matches!(next(&k), Report::Startup(Ok(LatchState::Clear))));
        assert!(k.order(Order::Latched(AbortCode::Cage)));
        let (r, detail) = next_record(&k);
        assert_eq!(r, LatchRecord::Unwritable, "{detail}");
    }

    #[test]
    fn a_record_that_appears_while_clear_is_latched() {
        let d = dir("appear");
        let p = d.join("a.abort");
        let k = Keeper::start(p.clone()).unwrap();
        assert!(matches!(next(&k), Report::Startup(Ok(LatchState::Clear))));
        plant(&p, "fifo");
        assert!(matches!(next(&k), Report::Appeared(Err(_))));
        let _ = std::fs::remove_dir_all(&d);
    }
}
