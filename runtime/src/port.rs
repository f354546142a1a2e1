//! Byte ports: serial ttys, UDP, TCP clients, and byte recordings played
//! back. Non-blocking, polled together to an absolute deadline, never a
//! panic on what the peer does.
//!
//! Contract:
//! * [`ByteStream::open`] never blocks: a serial device that is not there
//!   yet (a USB adapter re-enumerating, a simulator's pty not yet made)
//!   and a TCP peer that refuses are retried every `reconnect` interval;
//!   the port counts each loss and each reopen.
//! * A serial port is set raw (no echo, no line editing, no CR/LF
//!   translation) with the configured baud, character size, parity, stop
//!   bits and flow control, `VMIN = VTIME = 0`; the settings are read back
//!   and a tty that did not take them is an error naming the setting.
//! * [`PortSet::poll_until`] waits, with nanosecond resolution
//!   (`ppoll`), until an absolute `CLOCK_MONOTONIC` deadline or until a
//!   port has bytes, and hands each read to the caller with its reception
//!   time.
//! * Reception time: a UDP datagram carries the kernel's receive stamp
//!   (`SO_TIMESTAMPNS`), mapped onto `CLOCK_MONOTONIC`, so a reader that
//!   was not scheduled for a while still knows when each datagram came; a
//!   tty or TCP read is stamped when it is made (no kernel stamp exists
//!   for them).
//! * A replay port (`kind = "replay"`) plays a recording's received
//!   stream at the pace it was received: a feeder thread writes each
//!   recorded read, when it falls due, into one end of a Unix
//!   `SOCK_SEQPACKET` pair (read boundaries kept, as a datagram's), and
//!   the port reads the other end like any descriptor, so the daemon's
//!   loop, framing, time alignment and stamps are those of the real port.
//!   What the daemon writes to it is read and discarded. At the
//!   recording's end the port closes for good (never replayed twice).

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

use cpt_protocol::interface::{split_host_port, FlowControl, Parity, Port};

use crate::daemon::monotonic_ns;

/// Why a port could not be set up (at start-up: configuration, not the peer).
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    #[error("{port}: {what}: {source}")]
    Io {
        port: String,
        what: &'static str,
        #[source]
        source: io::Error,
    },
    #[error("{port}: the tty did not take {setting} (read back differently)")]
    NotTaken { port: String, setting: &'static str },
    #[error("{port}: {message}")]
    Config { port: String, message: String },
}

/// Counters of one port.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PortCounters {
    pub bytes: u64,
    pub reads: u64,
    /// Times the port was (re)opened or (re)connected.
    pub opens: u64,
    /// Times it was lost (EOF, hang-up, error).
    pub losses: u64,
    pub write_errors: u64,
    /// Datagrams longer than the read buffer, dropped.
    pub truncated: u64,
}

/// Largest read: a whole UDP datagram fits.
pub const READ_BUF: usize = 65_536;

enum Transport {
    Serial(SerialSpec),
    Udp(SocketAddr),
    Tcp { host: String, port: u16 },
    Replay(ReplaySpec),
}

/// A recorded stream to play back.
struct ReplaySpec {
    /// (reception ns on the recording's clock, bytes), in reception order.
    reads: std::sync::Arc<Vec<(u64, Vec<u8>)>>,
    /// Played to its end: never reopened.
    played: bool,
}

#[derive(Clone, Debug)]
struct SerialSpec {
    path: PathBuf,
    baud: u32,
    data_bits: u8,
    parity: Parity,
    stop_bits: u8,
    flow: FlowControl,
}

enum State {
    Closed {
        retry_at: u64,
    },
    /// A TCP connect in progress.
    Connecting(OwnedFd),
    Open(OwnedFd),
}

/// One configured port.
pub struct ByteStream {
    name: String,
    transport: Transport,
    reconnect_ns: u64,
    state: State,
    pub counters: PortCounters,
    /// The last error while (re)opening, for the log (reported once per
    /// change).
    pub last_error: Option<String>,
    /// Reception time (monotonic ns) of the last read's bytes.
    last_rx_ns: u64,
}

/// What a read gave.
#[derive(Debug, PartialEq, Eq)]
pub enum Read {
    Bytes(usize),
    /// Nothing now.
    Idle,
    /// The port is closed (it will be retried).
    Closed,
}

/// Interval between attempts to reopen a serial device or a UDP bind.
const SERIAL_RETRY_NS: u64 = 500_000_000;

impl ByteStream {
    /// A port from its configuration; `name` labels it in logs and errors.
    /// Bad configuration is an error here; an absent peer is not (it is
    /// retried).
    pub fn new(name: &str, port: &Port) -> Result<ByteStream, PortError> {
        let cfg_err = |message: String| PortError::Config {
            port: name.to_string(),
            message,
        };
        let (transport, reconnect_ns) = match port {
            Port::Serial {
                path,
                baud,
                data_bits,
                parity,
                stop_bits,
                flow_control,
            } => (
                Transport::Serial(SerialSpec {
                    path: path.clone(),
                    baud: *baud,
                    data_bits: *data_bits,
                    parity: *parity,
                    stop_bits: *stop_bits,
                    flow: *flow_control,
                }),
                SERIAL_RETRY_NS,
            ),
            Port::Udp { bind } => (
                Transport::Udp(
                    bind.parse()
                        .map_err(|e| cfg_err(format!("bind {bind:?}: {e}")))?,
                ),
                SERIAL_RETRY_NS,
            ),
            Port::Tcp {
                connect,
                reconnect_s,
            } => {
                let (host, port) = split_host_port(connect)
                    .ok_or_else(|| cfg_err(format!("connect {connect:?}: not host:port")))?;
                (
                    Transport::Tcp {
                        host: host.to_string(),
                        port,
                    },
                    (reconnect_s * 1e9) as u64,
                )
            }
            Port::Replay { file, stream } => {
                let rec = crate::record::read(file).map_err(cfg_err)?;
                let rx = |s: &crate::record::RecordedPort| s.direction == "rx";
                let i = rec
                    .streams
                    .iter()
                    .position(|s| rx(s) && s.name == *stream)
                    .ok_or_else(|| {
                        let have: Vec<&str> = rec
                            .streams
                            .iter()
                            .filter(|s| rx(s))
                            .map(|s| s.name.as_str())
                            .collect();
                        cfg_err(format!(
                            "{}: no received stream {stream:?} (it has {have:?})",
                            file.display()
                        ))
                    })?;
                let reads = rec
                    .reads
                    .into_iter()
                    .filter(|(k, _, _)| *k == i)
                    .map(|(_, t, b)| (t, b))
                    .collect();
                (
                    Transport::Replay(ReplaySpec {
                        reads: std::sync::Arc::new(reads),
                        played: false,
                    }),
                    u64::MAX,
                )
            }
        };
        let mut s = ByteStream {
            name: name.to_string(),
            transport,
            reconnect_ns,
            state: State::Closed { retry_at: 0 },
            counters: PortCounters::default(),
            last_error: None,
            last_rx_ns: 0,
        };
        // A serial port whose settings the tty refuses is a configuration
        // error, found now rather than as silence.
        if let Transport::Serial(spec) = &s.transport {
            if Path::new(&spec.path).exists() {
                let fd = open_serial(&s.name, spec)?;
                s.state = State::Open(fd);
                s.counters.opens += 1;
            }
        }
        Ok(s)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn is_open(&self) -> bool {
        matches!(self.state, State::Open(_))
    }

    /// The descriptor to poll, and whether for writability (a connect in
    /// progress) rather than input.
    fn poll_fd(&self) -> Option<(RawFd, bool)> {
        match &self.state {
            State::Open(fd) => Some((fd.as_raw_fd(), false)),
            State::Connecting(fd) => Some((fd.as_raw_fd(), true)),
            State::Closed { .. } => None,
        }
    }

    /// Try to (re)open when due. Never blocks.
    pub fn service(&mut self, now: u64) {
        match &self.state {
            State::Closed { retry_at } if now >= *retry_at => {
                let r = match &self.transport {
                    Transport::Serial(spec) => open_serial(&self.name, spec).map(State::Open),
                    Transport::Udp(addr) => open_udp(&self.name, *addr).map(State::Open),
                    Transport::Tcp { host, port } => start_connect(&self.name, host, *port),
                    Transport::Replay(spec) if spec.played => return,
                    Transport::Replay(spec) => open_replay(&self.name, spec).map(State::Open),
                };
                match r {
                    Ok(st) => {
                        if matches!(st, State::Open(_)) {
                            self.counters.opens += 1;
                            self.note_ok();
                        }
                        self.state = st;
                    }
                    Err(e) => {
                        self.note_err(e.to_string());
                        self.state = State::Closed {
                            retry_at: now.saturating_add(self.reconnect_ns),
                        };
                    }
                }
            }
            State::Connecting(fd) => match connect_result(fd.as_raw_fd()) {
                Ok(true) => {
                    let State::Connecting(fd) =
                        std::mem::replace(&mut self.state, State::Closed { retry_at: 0 })
                    else {
                        return;
                    };
                    self.state = State::Open(fd);
                    self.counters.opens += 1;
                    self.note_ok();
                }
                Ok(false) => {}
                Err(e) => {
                    self.note_err(format!("{}: connect: {e}", self.name));
                    self.state = State::Closed {
                        retry_at: now.saturating_add(self.reconnect_ns),
                    };
                }
            },
            _ => {}
        }
    }

    fn note_err(&mut self, e: String) {
        if self.last_error.as_deref() != Some(e.as_str()) {
            tracing::warn!(port = %self.name, "{e}: retrying");
            self.last_error = Some(e);
        }
    }

    fn note_ok(&mut self) {
        if self.last_error.take().is_some() || self.counters.opens > 1 {
            tracing::info!(port = %self.name, opens = self.counters.opens, "port open");
        }
    }

    /// Read what is there into `buf` (non-blocking).
    pub fn read(&mut self, buf: &mut [u8], now: u64) -> Read {
        let State::Open(fd) = &self.state else {
            return Read::Closed;
        };
        if matches!(self.transport, Transport::Udp(_)) {
            return match recv_stamped(fd.as_raw_fd(), buf) {
                Ok(Some((n, rx, truncated))) => {
                    self.last_rx_ns = rx.unwrap_or(now);
                    if truncated {
                        self.counters.truncated += 1;
                        return Read::Idle;
                    }
                    self.counters.bytes += n as u64;
                    self.counters.reads += 1;
                    Read::Bytes(n)
                }
                Ok(None) => Read::Idle,
                Err(e) => {
                    // A UDP socket has no peer to lose; an error (an ICMP
                    // report, say) is counted and the socket kept.
                    self.note_err(format!("{}: recvmsg: {e}", self.name));
                    Read::Idle
                }
            };
        }
        // SAFETY: reading into a valid, exclusively borrowed buffer of
        // `buf.len()` bytes from a descriptor this port owns.
        let n = unsafe { libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n > 0 {
            self.last_rx_ns = now;
            self.counters.bytes += n as u64;
            self.counters.reads += 1;
            return Read::Bytes(n as usize);
        }
        let err = io::Error::last_os_error();
        if let (0, Transport::Replay(spec)) = (n, &mut self.transport) {
            // The feeder closed its end: the recording has been played.
            spec.played = true;
            tracing::info!(port = %self.name, reads = self.counters.reads, "recording played to its end");
            self.state = State::Closed { retry_at: u64::MAX };
            return Read::Closed;
        }
        if n == 0 && matches!(self.transport, Transport::Serial(_)) {
            // A raw tty with VMIN = VTIME = 0 reads 0 when it has nothing;
            // a hung-up one (adapter unplugged, pty master closed) says so
            // in poll.
            if hung_up(fd.as_raw_fd()) {
                self.lose(now, "hung up".into());
                return Read::Closed;
            }
            return Read::Idle;
        }
        let closed = n == 0 && !matches!(self.transport, Transport::Udp(_))
            || (n < 0
                && !matches!(
                    err.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ));
        if closed {
            // EOF on a stream, a hung-up tty, a reset connection.
            self.lose(
                now,
                if n == 0 {
                    "closed by the peer".into()
                } else {
                    err.to_string()
                },
            );
            return Read::Closed;
        }
        Read::Idle
    }

    /// Reception time (monotonic ns) of the bytes the last
    /// [`ByteStream::read`] gave: the kernel's stamp for a datagram, the
    /// read's own time otherwise.
    pub fn last_reception_ns(&self) -> u64 {
        self.last_rx_ns
    }

    /// Append everything readable now to `out` (non-blocking; reopens a
    /// closed port when due), and for each read the offset in `out` where
    /// its bytes end and their reception time (monotonic ns).
    pub fn read_all(&mut self, out: &mut Vec<u8>, reads: &mut Vec<(usize, u64)>) {
        let mut buf = [0u8; READ_BUF];
        let now = monotonic_ns();
        self.service(now);
        while let Read::Bytes(n) = self.read(&mut buf, now) {
            out.extend_from_slice(&buf[..n]);
            reads.push((out.len(), self.last_rx_ns));
        }
    }

    /// Write all of `bytes` (a command sentence); a port that cannot take
    /// it now is counted, and a broken one closed and retried.
    pub fn write(&mut self, bytes: &[u8], now: u64) -> bool {
        let State::Open(fd) = &self.state else {
            self.counters.write_errors += 1;
            return false;
        };
        let raw = fd.as_raw_fd();
        let mut off = 0;
        while off < bytes.len() {
            // SAFETY: writing from a valid slice to a descriptor this port
            // owns; MSG_NOSIGNAL-like behaviour comes from SIGPIPE being
            // ignored by the daemons (a closed peer gives EPIPE here).
            let n = unsafe { libc::write(raw, bytes[off..].as_ptr().cast(), bytes.len() - off) };
            if n > 0 {
                off += n as usize;
                continue;
            }
            let err = io::Error::last_os_error();
            if err.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            self.counters.write_errors += 1;
            if err.kind() != io::ErrorKind::WouldBlock {
                self.lose(now, format!("write: {err}"));
            }
            return false;
        }
        true
    }

    /// Give the port up and retry it after the reconnect interval.
    pub fn lose(&mut self, now: u64, why: String) {
        if matches!(self.state, State::Open(_) | State::Connecting(_)) {
            self.counters.losses += 1;
            tracing::warn!(port = %self.name, "port lost: {why}");
        }
        self.state = State::Closed {
            retry_at: now.saturating_add(self.reconnect_ns),
        };
    }
}

/// Several ports polled together.
/// Wake descriptors a [`PortSet`] takes.
pub const MAX_WAKE_FDS: usize = 4;

#[derive(Default)]
pub struct PortSet {
    pub ports: Vec<ByteStream>,
    fds: Vec<libc::pollfd>,
    which: Vec<usize>,
    /// Other descriptors that end the wait when readable (iceoryx2
    /// listeners' sockets: [`crate::ipc::Wake::fd`]); never read here.
    wake_fds: Vec<libc::c_int>,
}

impl PortSet {
    pub fn new(ports: Vec<ByteStream>) -> PortSet {
        let n = ports.len();
        PortSet {
            ports,
            fds: Vec::with_capacity(n + MAX_WAKE_FDS),
            which: Vec::with_capacity(n),
            wake_fds: Vec::with_capacity(MAX_WAKE_FDS),
        }
    }

    /// Also end [`PortSet::poll_until`]'s wait when `fd` is readable; the
    /// caller consumes what made it so. At most [`MAX_WAKE_FDS`]; more are
    /// ignored (false).
    pub fn wake_on(&mut self, fd: libc::c_int) -> bool {
        if self.wake_fds.len() == MAX_WAKE_FDS {
            return false;
        }
        self.wake_fds.push(fd);
        true
    }

    /// Wait until `deadline_ns` (monotonic) or until some port has bytes
    /// (then read them all: `on_bytes(port index, bytes, reception ns)`).
    /// Returns after the first batch of reads or at the deadline.
    pub fn poll_until(&mut self, deadline_ns: u64, mut on_bytes: impl FnMut(usize, &[u8], u64)) {
        let mut buf = [0u8; READ_BUF];
        let now = monotonic_ns();
        self.fds.clear();
        self.which.clear();
        for (i, p) in self.ports.iter_mut().enumerate() {
            p.service(now);
            if let Some((fd, out)) = p.poll_fd() {
                self.fds.push(libc::pollfd {
                    fd,
                    events: if out { libc::POLLOUT } else { libc::POLLIN },
                    revents: 0,
                });
                self.which.push(i);
            }
        }
        for &fd in &self.wake_fds {
            self.fds.push(libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            });
        }
        // Closed ports are retried at least every 100 ms.
        let wait = deadline_ns
            .saturating_sub(now)
            .min(if self.which.len() < self.ports.len() {
                100_000_000
            } else {
                u64::MAX
            });
        let ts = libc::timespec {
            tv_sec: (wait / 1_000_000_000) as libc::time_t,
            tv_nsec: (wait % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: `fds` is a valid array of `fds.len()` pollfd structures.
        let n = unsafe {
            libc::ppoll(
                self.fds.as_mut_ptr(),
                self.fds.len() as libc::nfds_t,
                &ts,
                std::ptr::null(),
            )
        };
        if n <= 0 {
            return;
        }
        // The wake descriptors are last and have no port.
        for k in 0..self.which.len() {
            let re = self.fds[k].revents;
            if re == 0 {
                continue;
            }
            let i = self.which[k];
            let p = &mut self.ports[i];
            if self.fds[k].events == libc::POLLOUT {
                p.service(monotonic_ns());
                continue;
            }
            loop {
                let t = monotonic_ns();
                match p.read(&mut buf, t) {
                    Read::Bytes(n) => on_bytes(i, &buf[..n], p.last_rx_ns),
                    Read::Idle | Read::Closed => break,
                }
            }
        }
    }
}

/// A replay port's descriptor: one end of a Unix `SOCK_SEQPACKET` pair
/// (non-blocking); a feeder thread writes the recorded reads into the
/// other at their times, relative to now, and discards what comes back.
fn open_replay(name: &str, spec: &ReplaySpec) -> Result<OwnedFd, PortError> {
    let mut fds = [0 as libc::c_int; 2];
    // SAFETY: socketpair(2) writes two descriptors into `fds`.
    let r = unsafe {
        libc::socketpair(
            libc::AF_UNIX,
            libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC,
            0,
            fds.as_mut_ptr(),
        )
    };
    if r != 0 {
        return Err(io_err(name, "socketpair")(io::Error::last_os_error()));
    }
    // SAFETY: both descriptors were just made and are owned here alone.
    let (ours, theirs) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    // SAFETY: fcntl(2) on a descriptor owned here.
    let set = unsafe {
        let fl = libc::fcntl(ours.as_raw_fd(), libc::F_GETFL);
        fl >= 0 && libc::fcntl(ours.as_raw_fd(), libc::F_SETFL, fl | libc::O_NONBLOCK) == 0
    };
    if !set {
        return Err(io_err(name, "O_NONBLOCK")(io::Error::last_os_error()));
    }
    let reads = std::sync::Arc::clone(&spec.reads);
    std::thread::Builder::new()
        .name(format!("cpt-replay-{name}"))
        .spawn(move || feed_replay(&theirs, &reads, monotonic_ns()))
        .map_err(io_err(name, "replay thread"))?;
    Ok(ours)
}

/// Write each recorded read into `fd` when it falls due (`start` plus its
/// distance from the first read), reading and discarding what the port's
/// owner writes meanwhile. At the end, shut the writing side (the reader
/// gets its end of file after the last read) and go on discarding until
/// the reader closes, so a write never meets a closed peer while the port
/// is still open. Returns early when the reader has gone.
fn feed_replay(fd: &OwnedFd, reads: &[(u64, Vec<u8>)], start: u64) {
    let raw = fd.as_raw_fd();
    let first = reads.first().map_or(0, |r| r.0);
    let mut sink = [0u8; 4096];
    // Discard what arrives until `until` (monotonic ns); false when the
    // reader has gone.
    let mut drain_until = |until: u64| -> bool {
        loop {
            let now = monotonic_ns();
            if now >= until {
                return true;
            }
            let wait = (until - now).min(100_000_000);
            let ts = libc::timespec {
                tv_sec: (wait / 1_000_000_000) as libc::time_t,
                tv_nsec: (wait % 1_000_000_000) as libc::c_long,
            };
            let mut p = libc::pollfd {
                fd: raw,
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd.
            let n = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
            if n > 0 {
                if p.revents & (libc::POLLHUP | libc::POLLERR) != 0 {
                    return false;
                }
                // SAFETY: reading into a valid local buffer from our fd.
                let got = unsafe { libc::read(raw, sink.as_mut_ptr().cast(), sink.len()) };
                if got == 0 {
                    return false;
                }
            }
        }
    };
    for (rx, bytes) in reads {
        let due = start.saturating_add(rx.saturating_sub(first));
        if !drain_until(due) {
            return;
        }
        // SAFETY: writing a valid slice to our fd; a reader that has gone
        // gives EPIPE (SIGPIPE is ignored by the daemons) and ends the feed.
        let n = unsafe { libc::send(raw, bytes.as_ptr().cast(), bytes.len(), libc::MSG_NOSIGNAL) };
        if n < 0 {
            return;
        }
    }
    // SAFETY: shutdown(2) of our own socket's sending side.
    unsafe {
        libc::shutdown(raw, libc::SHUT_WR);
    }
    while drain_until(monotonic_ns().saturating_add(1_000_000_000)) {}
}

fn io_err<'a>(port: &'a str, what: &'static str) -> impl FnOnce(io::Error) -> PortError + 'a {
    move |source| PortError::Io {
        port: port.to_string(),
        what,
        source,
    }
}

fn cvt(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

fn baud_constant(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        1200 => libc::B1200,
        2400 => libc::B2400,
        4800 => libc::B4800,
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115_200 => libc::B115200,
        230_400 => libc::B230400,
        460_800 => libc::B460800,
        921_600 => libc::B921600,
        1_000_000 => libc::B1000000,
        _ => return None,
    })
}

/// Open a tty non-blocking and set it raw with the configured line
/// settings, checked by reading them back.
fn open_serial(name: &str, s: &SerialSpec) -> Result<OwnedFd, PortError> {
    use std::os::unix::ffi::OsStrExt;
    let path =
        std::ffi::CString::new(s.path.as_os_str().as_bytes()).map_err(|_| PortError::Config {
            port: name.to_string(),
            message: "path contains a NUL byte".into(),
        })?;
    // SAFETY: a NUL-terminated path; the descriptor is owned below.
    let fd = cvt(unsafe {
        libc::open(
            path.as_ptr(),
            libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
        )
    })
    .map_err(io_err(name, "open"))?;
    // SAFETY: `fd` was just opened and is owned by nobody else.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    let raw = fd.as_raw_fd();
    // SAFETY: termios is plain data; tcgetattr fills it.
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    cvt(unsafe { libc::tcgetattr(raw, &mut t) }).map_err(io_err(name, "tcgetattr (not a tty?)"))?;
    // SAFETY: cfmakeraw only edits the struct.
    unsafe { libc::cfmakeraw(&mut t) };
    let speed = baud_constant(s.baud).ok_or_else(|| PortError::Config {
        port: name.to_string(),
        message: format!("baud {} not supported", s.baud),
    })?;
    // SAFETY: editing a valid termios struct.
    unsafe {
        libc::cfsetispeed(&mut t, speed);
        libc::cfsetospeed(&mut t, speed);
    }
    t.c_cflag &= !libc::CSIZE;
    t.c_cflag |= match s.data_bits {
        5 => libc::CS5,
        6 => libc::CS6,
        7 => libc::CS7,
        _ => libc::CS8,
    };
    t.c_cflag &= !(libc::PARENB | libc::PARODD);
    match s.parity {
        Parity::None => {}
        Parity::Even => t.c_cflag |= libc::PARENB,
        Parity::Odd => t.c_cflag |= libc::PARENB | libc::PARODD,
    }
    if s.stop_bits == 2 {
        t.c_cflag |= libc::CSTOPB;
    } else {
        t.c_cflag &= !libc::CSTOPB;
    }
    t.c_cflag &= !libc::CRTSCTS;
    t.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY);
    match s.flow {
        FlowControl::None => {}
        FlowControl::Hardware => t.c_cflag |= libc::CRTSCTS,
        FlowControl::Software => t.c_iflag |= libc::IXON | libc::IXOFF,
    }
    t.c_cflag |= libc::CREAD | libc::CLOCAL;
    t.c_cc[libc::VMIN] = 0;
    t.c_cc[libc::VTIME] = 0;
    cvt(unsafe { libc::tcsetattr(raw, libc::TCSANOW, &t) }).map_err(io_err(name, "tcsetattr"))?;
    let mut back: libc::termios = unsafe { std::mem::zeroed() };
    cvt(unsafe { libc::tcgetattr(raw, &mut back) }).map_err(io_err(name, "tcgetattr"))?;
    let not_taken = |setting| PortError::NotTaken {
        port: name.to_string(),
        setting,
    };
    if back.c_cflag & libc::CSIZE != t.c_cflag & libc::CSIZE {
        return Err(not_taken("data_bits"));
    }
    if back.c_cflag & (libc::PARENB | libc::PARODD) != t.c_cflag & (libc::PARENB | libc::PARODD) {
        return Err(not_taken("parity"));
    }
    if back.c_cflag & libc::CSTOPB != t.c_cflag & libc::CSTOPB {
        return Err(not_taken("stop_bits"));
    }
    // SAFETY: reading fields of a valid termios struct.
    if unsafe { libc::cfgetispeed(&back) } != speed {
        return Err(not_taken("baud"));
    }
    if back.c_lflag & (libc::ICANON | libc::ECHO) != 0 {
        return Err(not_taken("raw mode"));
    }
    Ok(fd)
}

fn open_udp(name: &str, addr: SocketAddr) -> Result<OwnedFd, PortError> {
    let s = UdpSocket::bind(addr).map_err(io_err(name, "bind"))?;
    s.set_nonblocking(true)
        .map_err(io_err(name, "set_nonblocking"))?;
    let on: libc::c_int = 1;
    // SAFETY: setting an int socket option on a socket this function owns.
    cvt(unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&on as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    })
    .map_err(io_err(name, "setsockopt SO_TIMESTAMPNS"))?;
    Ok(OwnedFd::from(s))
}

/// One datagram into `buf`: its length, its kernel receive time mapped onto
/// `CLOCK_MONOTONIC` (None if the kernel gave no stamp) and whether it was
/// longer than `buf`; `None` when nothing is queued.
fn recv_stamped(fd: RawFd, buf: &mut [u8]) -> io::Result<Option<(usize, Option<u64>, bool)>> {
    // Room for one SCM_TIMESTAMPNS control message, aligned for cmsghdr.
    let mut control = [0u64; 8];
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // SAFETY: msghdr is plain data; the fields used are set below.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: `msg` points at a valid buffer and control area for the
    // duration of the call.
    let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        let e = io::Error::last_os_error();
        return match e.kind() {
            io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(None),
            _ => Err(e),
        };
    }
    let mut stamp = None;
    // SAFETY: walking the control messages the kernel wrote into
    // `control`, with the libc macros that bound them by msg_controllen.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                stamp = Some(realtime_to_monotonic(ts));
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Ok(Some((
        n as usize,
        stamp,
        msg.msg_flags & libc::MSG_TRUNC != 0,
    )))
}

/// A `CLOCK_REALTIME` instant (a kernel receive stamp) on `CLOCK_MONOTONIC`:
/// its age now on the real-time clock, before the monotonic now. A step of
/// the real-time clock between the stamp and now shifts it; one in the
/// future is now.
fn realtime_to_monotonic(ts: libc::timespec) -> u64 {
    let ns = |t: libc::timespec| t.tv_sec as i128 * 1_000_000_000 + t.tv_nsec as i128;
    let mut real = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the struct.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut real) };
    let mono = monotonic_ns();
    let age = (ns(real) - ns(ts)).clamp(0, mono as i128);
    mono - age as u64
}

/// Start a non-blocking connect; `Open` if it completed at once.
fn start_connect(name: &str, host: &str, port: u16) -> Result<State, PortError> {
    // Name resolution of a numeric address never blocks; a host name goes
    // through the resolver once per attempt.
    let addr = (host, port)
        .to_socket_addrs()
        .map_err(io_err(name, "resolve"))?
        .next()
        .ok_or_else(|| PortError::Config {
            port: name.to_string(),
            message: format!("{host}: no address"),
        })?;
    let (domain, storage, len) = sockaddr(addr);
    // SAFETY: creating a socket; the descriptor is owned below.
    let fd = cvt(unsafe {
        libc::socket(
            domain,
            libc::SOCK_STREAM | libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC,
            0,
        )
    })
    .map_err(io_err(name, "socket"))?;
    // SAFETY: just created, owned by nobody else.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    let one: libc::c_int = 1;
    // SAFETY: setting an int option on our socket. Commands are small and
    // must not wait for Nagle.
    unsafe {
        libc::setsockopt(
            fd.as_raw_fd(),
            libc::IPPROTO_TCP,
            libc::TCP_NODELAY,
            (&one as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
    // SAFETY: `storage` holds a valid sockaddr of `len` bytes.
    let r = unsafe {
        libc::connect(
            fd.as_raw_fd(),
            (&storage as *const libc::sockaddr_storage).cast(),
            len,
        )
    };
    if r == 0 {
        if self_connected(fd.as_raw_fd()) {
            return Err(PortError::Config {
                port: name.to_string(),
                message: "connected to itself (no listener yet)".into(),
            });
        }
        return Ok(State::Open(fd));
    }
    let e = io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EINPROGRESS) {
        Ok(State::Connecting(fd))
    } else {
        Err(PortError::Io {
            port: name.to_string(),
            what: "connect",
            source: e,
        })
    }
}

/// Wait until `fd` is readable (or hung up), at most `timeout_ms`
/// milliseconds; whether it is.
pub fn wait_readable(fd: RawFd, timeout_ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd.
    let n = unsafe { libc::poll(&mut p, 1, timeout_ms.max(0)) };
    n > 0
}

/// A descriptor that polls as hung up or in error.
fn hung_up(fd: RawFd) -> bool {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, zero timeout.
    let n = unsafe { libc::poll(&mut p, 1, 0) };
    n > 0 && p.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0
}

/// Whether a non-blocking connect finished: Ok(true) connected,
/// Ok(false) still in progress.
fn connect_result(fd: RawFd) -> io::Result<bool> {
    let mut p = libc::pollfd {
        fd,
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: one valid pollfd, zero timeout.
    if cvt(unsafe { libc::poll(&mut p, 1, 0) })? == 0 {
        return Ok(false);
    }
    let mut err: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: reading an int option into a correctly sized buffer.
    cvt(unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_ERROR,
            (&mut err as *mut libc::c_int).cast(),
            &mut len,
        )
    })?;
    if err != 0 {
        return Err(io::Error::from_raw_os_error(err));
    }
    if self_connected(fd) {
        // A connect to a local port nobody listens on can pick that very
        // port as its source and connect to itself (TCP simultaneous
        // open): it would read back its own sentences.
        return Err(io::Error::other("connected to itself (no listener yet)"));
    }
    Ok(true)
}

/// The socket's local and peer addresses are the same.
fn self_connected(fd: RawFd) -> bool {
    // SAFETY: sockaddr_storage is plain data; the calls fill at most `len`.
    unsafe {
        let mut a: libc::sockaddr_storage = std::mem::zeroed();
        let mut b: libc::sockaddr_storage = std::mem::zeroed();
        let mut la = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        let mut lb = la;
        if libc::getsockname(fd, (&mut a as *mut libc::sockaddr_storage).cast(), &mut la) != 0
            || libc::getpeername(fd, (&mut b as *mut libc::sockaddr_storage).cast(), &mut lb) != 0
        {
            return false;
        }
        let n = la as usize;
        la == lb
            && std::slice::from_raw_parts((&a as *const libc::sockaddr_storage).cast::<u8>(), n)
                == std::slice::from_raw_parts((&b as *const libc::sockaddr_storage).cast::<u8>(), n)
    }
}

fn sockaddr(addr: SocketAddr) -> (libc::c_int, libc::sockaddr_storage, libc::socklen_t) {
    // SAFETY: sockaddr_storage is plain data, large enough for both.
    let mut storage: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    match addr {
        SocketAddr::V4(a) => {
            let sin = libc::sockaddr_in {
                sin_family: libc::AF_INET as libc::sa_family_t,
                sin_port: a.port().to_be(),
                sin_addr: libc::in_addr {
                    s_addr: u32::from_ne_bytes(a.ip().octets()),
                },
                sin_zero: [0; 8],
            };
            // SAFETY: sockaddr_in fits in sockaddr_storage.
            unsafe {
                std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin);
            }
            (
                libc::AF_INET,
                storage,
                std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
            )
        }
        SocketAddr::V6(a) => {
            let sin6 = libc::sockaddr_in6 {
                sin6_family: libc::AF_INET6 as libc::sa_family_t,
                sin6_port: a.port().to_be(),
                sin6_flowinfo: a.flowinfo(),
                sin6_addr: libc::in6_addr {
                    s6_addr: a.ip().octets(),
                },
                sin6_scope_id: a.scope_id(),
            };
            // SAFETY: sockaddr_in6 fits in sockaddr_storage.
            unsafe {
                std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin6);
            }
            (
                libc::AF_INET6,
                storage,
                std::mem::size_of::<libc::sockaddr_in6>() as libc::socklen_t,
            )
        }
    }
}

/// A pseudo-terminal pair: the master side (for a simulator or a test to
/// write instrument bytes into) and the path of the slave (the "serial
/// port" a driver opens).
pub struct Pty {
    pub master: OwnedFd,
    pub slave_path: PathBuf,
}

impl Pty {
    /// A new pty pair; the master is non-blocking. The slave is set raw
    /// here once, so bytes pass unchanged even before a driver opens it.
    pub fn open() -> io::Result<Pty> {
        // SAFETY: posix_openpt returns a new descriptor we own.
        let m =
            cvt(unsafe { libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC) })?;
        // SAFETY: just opened.
        let master = unsafe { OwnedFd::from_raw_fd(m) };
        // SAFETY: valid master descriptor.
        cvt(unsafe { libc::grantpt(m) })?;
        cvt(unsafe { libc::unlockpt(m) })?;
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: the buffer is valid for its length.
        let r = unsafe { libc::ptsname_r(m, name.as_mut_ptr(), name.len()) };
        if r != 0 {
            return Err(io::Error::from_raw_os_error(r));
        }
        // SAFETY: ptsname_r wrote a NUL-terminated string.
        let slave = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        // SAFETY: F_SETFL on our descriptor.
        unsafe {
            let fl = libc::fcntl(m, libc::F_GETFL);
            libc::fcntl(m, libc::F_SETFL, fl | libc::O_NONBLOCK);
        }
        // Keep the line raw from the start: open the slave, set it raw.
        let c = std::ffi::CString::new(slave.clone()).map_err(|_| io::Error::other("pty name"))?;
        // SAFETY: NUL-terminated path.
        let s = cvt(unsafe {
            libc::open(c.as_ptr(), libc::O_RDWR | libc::O_NOCTTY | libc::O_CLOEXEC)
        })?;
        // SAFETY: just opened; closed at the end of this scope.
        let s = unsafe { OwnedFd::from_raw_fd(s) };
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        cvt(unsafe { libc::tcgetattr(s.as_raw_fd(), &mut t) })?;
        unsafe { libc::cfmakeraw(&mut t) };
        cvt(unsafe { libc::tcsetattr(s.as_raw_fd(), libc::TCSANOW, &t) })?;
        Ok(Pty {
            master,
            slave_path: PathBuf::from(slave),
        })
    }

    /// Write bytes to the master (what the instrument sends); bytes the
    /// line cannot take now are dropped and counted by the caller, as on
    /// a real serial line with nobody reading.
    pub fn write(&self, bytes: &[u8]) -> usize {
        // SAFETY: valid slice, descriptor we own.
        let n = unsafe { libc::write(self.master.as_raw_fd(), bytes.as_ptr().cast(), bytes.len()) };
        n.max(0) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn read_all(p: &mut ByteStream, want: usize) -> Vec<u8> {
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        let end = monotonic_ns() + 5_000_000_000;
        while got.len() < want && monotonic_ns() < end {
            p.service(monotonic_ns());
            match p.read(&mut buf, monotonic_ns()) {
                Read::Bytes(n) => got.extend_from_slice(&buf[..n]),
                _ => {
                    let mut fds = [libc::pollfd {
                        fd: p.poll_fd().map_or(-1, |f| f.0),
                        events: libc::POLLIN,
                        revents: 0,
                    }];
                    unsafe { libc::poll(fds.as_mut_ptr(), 1, 20) };
                }
            }
        }
        got
    }

    #[test]
    fn a_serial_port_over_a_pty_passes_bytes_unchanged_with_the_configured_settings() {
        let pty = Pty::open().unwrap();
        let port = Port::Serial {
            path: pty.slave_path.clone(),
            baud: 19200,
            data_bits: 8,
            parity: Parity::None,
            stop_bits: 2,
            flow_control: FlowControl::None,
        };
        let mut p = ByteStream::new("fluorometer", &port).unwrap();
        assert!(p.is_open(), "an existing tty opens at once");
        // Every byte value, including CR, LF, XON/XOFF and DEL, unchanged.
        let bytes: Vec<u8> = (0..=255u8).collect();
        assert_eq!(pty.write(&bytes), 256);
        assert_eq!(read_all(&mut p, 256), bytes);
        assert_eq!(p.counters.bytes, 256);
    }

    #[test]
    fn a_serial_port_that_appears_later_is_opened_when_it_does() {
        let dir = std::env::temp_dir().join(format!("cpt-port-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("tty");
        let port = Port::Serial {
            path: link.clone(),
            baud: 9600,
            data_bits: 8,
            parity: Parity::None,
            stop_bits: 1,
            flow_control: FlowControl::None,
        };
        let mut p = ByteStream::new("nav", &port).unwrap();
        assert!(!p.is_open());
        p.service(monotonic_ns());
        assert!(!p.is_open() && p.last_error.is_some());
        let pty = Pty::open().unwrap();
        std::os::unix::fs::symlink(&pty.slave_path, &link).unwrap();
        p.service(monotonic_ns() + SERIAL_RETRY_NS);
        assert!(p.is_open());
        pty.write(b"$GPHDT,1.0,T*00\r\n");
        assert_eq!(read_all(&mut p, 17), b"$GPHDT,1.0,T*00\r\n");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_setting_the_tty_does_not_take_is_a_named_error() {
        // Linux ptys force 8 data bits without parity: the read-back
        // check catches it, as it would a UART driver that cannot do 7E1.
        let pty = Pty::open().unwrap();
        let port = Port::Serial {
            path: pty.slave_path.clone(),
            baud: 9600,
            data_bits: 8,
            parity: Parity::Even,
            stop_bits: 1,
            flow_control: FlowControl::None,
        };
        let e = ByteStream::new("nav", &port)
            .err()
            .expect("parity is refused");
        assert_eq!(
            e.to_string(),
            "nav: the tty did not take parity (read back differently)"
        );
    }

    #[test]
    fn a_tty_path_that_is_not_a_tty_is_a_named_error() {
        let f = std::env::temp_dir().join(format!("cpt-notatty-{}", std::process::id()));
        std::fs::write(&f, b"x").unwrap();
        let port = Port::Serial {
            path: f.clone(),
            baud: 9600,
            data_bits: 8,
            parity: Parity::None,
            stop_bits: 1,
            flow_control: FlowControl::None,
        };
        let e = ByteStream::new("flow", &port)
            .err()
            .expect("a regular file is no tty");
        let text = e.to_string();
        assert!(
            text.contains("flow") && text.contains("tcgetattr"),
            "{text}"
        );
        let _ = std::fs::remove_file(&f);
    }

    #[test]
    fn udp_datagrams_arrive_on_the_bound_port() {
        let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = probe.local_addr().unwrap();
        drop(probe);
        let mut p = ByteStream::new(
            "flow",
            &Port::Udp {
                bind: addr.to_string(),
            },
        )
        .unwrap();
        p.service(monotonic_ns());
        assert!(p.is_open());
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b":BE,+00100,-00050,+00000,A\r\n", addr).unwrap();
        assert_eq!(read_all(&mut p, 28), b":BE,+00100,-00050,+00000,A\r\n");
    }

    /// A readable wake descriptor ends the wait long before the deadline,
    /// and is neither read nor taken for a port's bytes; an unreadable one
    /// lets the wait run to the deadline.
    #[test]
    fn a_wake_descriptor_ends_the_ports_wait() {
        let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = probe.local_addr().unwrap();
        drop(probe);
        let port = ByteStream::new(
            "flow",
            &Port::Udp {
                bind: addr.to_string(),
            },
        )
        .unwrap();
        let mut set = PortSet::new(vec![port]);
        let wake = UdpSocket::bind("127.0.0.1:0").unwrap();
        set.wake_on(std::os::fd::AsRawFd::as_raw_fd(&wake));
        // Nothing pending: the wait lasts to its deadline (50 ms).
        let t0 = monotonic_ns();
        set.poll_until(t0 + 50_000_000, |_, _, _| panic!("no port has bytes"));
        assert!(monotonic_ns() - t0 >= 50_000_000);
        // Pending on the wake socket: back at once, however far the deadline.
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"x", wake.local_addr().unwrap()).unwrap();
        let t0 = monotonic_ns();
        set.poll_until(t0 + 60_000_000_000, |_, _, _| panic!("no port has bytes"));
        assert!(
            monotonic_ns() - t0 < 30_000_000_000,
            "the wake did not end the wait"
        );
        // Left for its owner to read.
        let mut b = [0u8; 4];
        assert_eq!(wake.recv(&mut b).unwrap(), 1);
    }

    #[test]
    fn a_datagram_carries_its_kernel_reception_time_not_the_time_it_was_read() {
        let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = probe.local_addr().unwrap();
        drop(probe);
        let mut p = ByteStream::new(
            "flow",
            &Port::Udp {
                bind: addr.to_string(),
            },
        )
        .unwrap();
        p.service(monotonic_ns());
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        // The stamp must fall between a time read before the send and one
        // read before the datagram is read: the gaps (sleeps, which a
        // loaded machine only lengthens) are far wider than the error of
        // mapping the real-time stamp onto the monotonic clock.
        let before_send = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        tx.send_to(b"late reader", addr).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(30));
        let before_read = monotonic_ns();
        let mut out = Vec::new();
        let mut reads = Vec::new();
        p.read_all(&mut out, &mut reads);
        assert_eq!(out, b"late reader");
        assert_eq!(reads.len(), 1);
        let (end, rx) = reads[0];
        assert_eq!(end, 11);
        assert!(
            before_send < rx && rx < before_read,
            "stamp {rx} not between the send ({before_send}) and the read ({before_read})"
        );
        // One datagram per read: two datagrams, two stamps, in order.
        tx.send_to(b"one", addr).unwrap();
        tx.send_to(b"two", addr).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(5));
        out.clear();
        reads.clear();
        p.read_all(&mut out, &mut reads);
        assert_eq!(out, b"onetwo");
        assert_eq!(reads.iter().map(|r| r.0).collect::<Vec<_>>(), [3, 6]);
        assert!(reads[0].1 <= reads[1].1);
        // A datagram longer than the reader's buffer is dropped and counted,
        // never cut into a false frame.
        tx.send_to(&[b'x'; 300], addr).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let mut small = [0u8; 256];
        assert_eq!(p.read(&mut small, monotonic_ns()), Read::Idle);
        assert_eq!(p.counters.truncated, 1);
    }

    #[test]
    fn a_tcp_client_reconnects_after_its_peer_goes_away() {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let port = Port::Tcp {
            connect: addr.to_string(),
            reconnect_s: 0.05,
        };
        let mut p = ByteStream::new("frontseat", &port).unwrap();
        let end = monotonic_ns() + 5_000_000_000;
        while !p.is_open() && monotonic_ns() < end {
            p.service(monotonic_ns());
        }
        assert!(p.is_open());
        let (mut peer, _) = l.accept().unwrap();
        peer.write_all(b"$BFNVG\r\n").unwrap();
        assert_eq!(read_all(&mut p, 8), b"$BFNVG\r\n");
        assert!(p.write(b"$BPRMB\r\n", monotonic_ns()));
        drop(peer);
        // The loss is seen as EOF, then the port reconnects.
        let mut buf = [0u8; 16];
        let end = monotonic_ns() + 5_000_000_000;
        while p.read(&mut buf, monotonic_ns()) != Read::Closed && monotonic_ns() < end {}
        assert_eq!(p.counters.losses, 1);
        let end = monotonic_ns() + 5_000_000_000;
        while !p.is_open() && monotonic_ns() < end {
            p.service(monotonic_ns());
        }
        let (mut peer, _) = l.accept().unwrap();
        assert!(p.is_open());
        assert_eq!(p.counters.opens, 2);
        peer.write_all(b"again\n").unwrap();
        assert_eq!(read_all(&mut p, 6), b"again\n");
    }

    /// A replay port gives the recorded stream's reads, each whole, in
    /// order and never before its time; discards what is written to it;
    /// closes for good at the end; and a stream the recording does not
    /// have is a configuration error naming the file and what it has.
    #[test]
    fn a_replay_port_plays_the_recorded_stream_at_its_pace_once() {
        use crate::record::{ByteRecorder, RecordClock, RecordedPort};
        let path = std::env::temp_dir().join(format!("cpt-replay-{}.mcap", std::process::id()));
        let streams = [
            RecordedPort {
                name: "flow".into(),
                port: "udp 0.0.0.0:5001".into(),
                direction: "rx".into(),
            },
            RecordedPort {
                name: "frontseat".into(),
                port: "tcp 10.0.0.1:29500".into(),
                direction: "tx".into(),
            },
        ];
        let rec = ByteRecorder::create(&path, RecordClock::Monotonic, 0, &streams, &[]).unwrap();
        rec.record(0, 1_000_000_000, b"first datagram");
        rec.record(1, 1_010_000_000, b"$BPRMB,sent,not replayed\r\n");
        rec.record(0, 1_060_000_000, b"second");
        rec.record(0, 1_120_000_000, b"third");
        rec.finish().unwrap();

        let port = Port::Replay {
            file: path.clone(),
            stream: "flow".into(),
        };
        let mut set = PortSet::new(vec![ByteStream::new("flow", &port).unwrap()]);
        let mut got: Vec<(Vec<u8>, u64)> = Vec::new();
        let end = monotonic_ns() + 10_000_000_000;
        while got.len() < 3 && monotonic_ns() < end {
            set.poll_until(monotonic_ns() + 50_000_000, |_, b, t| {
                got.push((b.to_vec(), t))
            });
            // Written bytes go nowhere and cost nothing, while the port is
            // open (its end included: the last reads are not lost to it).
            if set.ports[0].is_open() {
                assert!(set.ports[0].write(b"$BPLOG,ALL,ON*00\r\n", monotonic_ns()));
            }
        }
        let bytes: Vec<&[u8]> = got.iter().map(|(b, _)| b.as_slice()).collect();
        assert_eq!(bytes, [&b"first datagram"[..], b"second", b"third"]);
        // Never early: 60 ms and 120 ms after the first, as recorded.
        assert!(
            got[1].1 - got[0].1 >= 55_000_000,
            "{:?}",
            got[1].1 - got[0].1
        );
        assert!(
            got[2].1 - got[0].1 >= 115_000_000,
            "{:?}",
            got[2].1 - got[0].1
        );
        // The end: closed, and not played again.
        let end = monotonic_ns() + 5_000_000_000;
        while set.ports[0].is_open() && monotonic_ns() < end {
            set.poll_until(monotonic_ns() + 50_000_000, |_, b, _| {
                panic!("played again: {b:?}")
            });
        }
        assert!(!set.ports[0].is_open());
        set.poll_until(monotonic_ns() + 300_000_000, |_, b, _| {
            panic!("played again: {b:?}")
        });
        assert_eq!(set.ports[0].counters.opens, 1);
        assert_eq!(set.ports[0].counters.reads, 3);

        let missing = Port::Replay {
            file: path.clone(),
            stream: "fluorometer".into(),
        };
        let e = ByteStream::new("fluorometer", &missing)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains(&path.display().to_string())
                && e.contains("\"fluorometer\"")
                && e.contains("flow"),
            "{e}"
        );
        let _ = std::fs::remove_file(&path);
        let e = ByteStream::new("flow", &port).err().unwrap().to_string();
        assert!(e.contains(&path.display().to_string()), "{e}");
    }
}
