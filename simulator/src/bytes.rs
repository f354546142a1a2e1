//! `cpt-sim --interface bytes`: the simulator as the vehicle's byte
//! interfaces. The emulated Bluefin Huxley front seat on a TCP listener,
//! the fluorometer as ECO lines on a pty (a serial line), and the ADCP as
//! PD0 ensembles over UDP: the bytes of [`cpt_simulator::emulate`] (also
//! what the lockstep `cpt sim --interface bytes` decodes), with the
//! injected byte-level faults.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};

use cpt_backseat::huxley::Helm;
use cpt_drivers::framing::LineFramer;
use cpt_drivers::text::LineBuf;
use cpt_protocol::geo::LocalFrame;
use cpt_protocol::interface::{ByteFault, ByteFaultKind, Interface, MAX_LINE_BYTES};
use cpt_protocol::wire::SimStream;
use cpt_protocol::Nanos;
use cpt_runtime::port::Pty;
use cpt_simulator::emulate::{Emulator, Steer};
use cpt_simulator::instruments::{FlowReading, FluorometerReading, HeadingReading, NavFix};

pub struct ByteHil {
    listener: TcpListener,
    client: Option<TcpStream>,
    framer: LineFramer<MAX_LINE_BYTES>,
    /// The front seat and the instruments' formats (the same code the
    /// lockstep simulation runs).
    pub emu: Emulator,
    fluoro_pty: Pty,
    fluoro_link: PathBuf,
    adcp: UdpSocket,
    adcp_to: SocketAddr,
    pub bytes_dropped: u64,
    /// Bytes written to each stream (`wire::SimStream`), and the `$BFNVG`
    /// sentences among the front seat's: what each clock tick reports.
    pub written: [u64; cpt_protocol::wire::SIM_STREAMS],
    pub nav_sentences: u64,
    pub connections: u64,
    /// What was emitted: ECO lines, junk lines (a fault), PD0 ensembles.
    pub eco_lines: u64,
    pub junk_lines: u64,
    pub ensembles: u64,
    /// Injected faults (`--byte-fault`), and the junk generator's state.
    faults: Vec<ByteFault>,
    junk: u64,
    /// Faults seen acting, for the log (once each).
    faults_started: Vec<bool>,
}

impl ByteHil {
    /// Listen for the payload on `frontseat`, make the fluorometer's pty
    /// (linked at `tty_link`, the path the mission's
    /// `interface.fluorometer.port` names), and send PD0 to the address
    /// the mission's `interface.flow.port` binds.
    pub fn new(
        iface: &Interface,
        frame: LocalFrame,
        frontseat: SocketAddr,
        tty_link: &Path,
        faults: Vec<ByteFault>,
    ) -> Result<ByteHil, String> {
        use cpt_protocol::interface::Port;
        let listener = TcpListener::bind(frontseat)
            .map_err(|e| format!("front seat listen {frontseat}: {e}"))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| format!("front seat listen: {e}"))?;
        let fl = iface
            .fluorometer
            .as_ref()
            .ok_or("no [interface.fluorometer]")?;
        let flow = iface.flow.as_ref().ok_or("no [interface.flow]")?;
        let Port::Udp { bind } = &flow.port else {
            return Err(
                "the byte-level HIL sends PD0 over UDP: interface.flow.port must be udp".into(),
            );
        };
        let adcp_to: SocketAddr = bind
            .parse()
            .map_err(|e| format!("interface.flow.port.bind {bind:?}: {e}"))?;
        let adcp = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("ADCP socket: {e}"))?;
        let fluoro_pty = Pty::open().map_err(|e| format!("fluorometer pty: {e}"))?;
        let _ = std::fs::remove_file(tty_link);
        std::os::unix::fs::symlink(&fluoro_pty.slave_path, tty_link).map_err(|e| {
            format!(
                "link {} -> {}: {e}",
                tty_link.display(),
                fluoro_pty.slave_path.display()
            )
        })?;
        Ok(ByteHil {
            listener,
            client: None,
            framer: LineFramer::default(),
            emu: Emulator::new(frame, fl, flow),
            fluoro_pty,
            fluoro_link: tty_link.to_path_buf(),
            adcp,
            adcp_to,
            bytes_dropped: 0,
            written: [0; cpt_protocol::wire::SIM_STREAMS],
            nav_sentences: 0,
            connections: 0,
            eco_lines: 0,
            junk_lines: 0,
            ensembles: 0,
            faults_started: vec![false; faults.len()],
            faults,
            junk: 0x9E37_79B9_7F4A_7C15,
        })
    }

    /// Whether an injected fault of `kind` acts at simulated time `t`.
    fn fault(&mut self, kind: ByteFaultKind, t: Nanos) -> bool {
        let t_s = t.as_secs_f64();
        let mut on = false;
        for (f, started) in self.faults.iter().zip(self.faults_started.iter_mut()) {
            if f.kind == kind && f.active(t_s) {
                if !*started {
                    *started = true;
                    tracing::warn!(fault = %f, t_s, "injecting a byte-level fault");
                }
                on = true;
            }
        }
        on
    }

    /// A burst of line noise: 8–71 bytes of anything but a line break,
    /// then one (xorshift64, deterministic).
    fn junk_line(&mut self, out: &mut [u8; 80]) -> usize {
        let mut next = || {
            self.junk ^= self.junk << 13;
            self.junk ^= self.junk >> 7;
            self.junk ^= self.junk << 17;
            self.junk
        };
        let n = 8 + (next() % 64) as usize;
        for b in out.iter_mut().take(n) {
            *b = match (next() & 0xFF) as u8 {
                b'\r' | b'\n' => b'#',
                x => x,
            };
        }
        out[n] = b'\r';
        out[n + 1] = b'\n';
        n + 2
    }

    /// Accept the payload, read its sentences, answer them; `t` is
    /// simulated time.
    pub fn service(&mut self, t: Nanos) {
        let dropped = self.fault(ByteFaultKind::FrontseatDrop, t);
        if dropped && self.client.take().is_some() {
            tracing::warn!("the emulated front seat drops the payload's connection");
            self.emu.huxley.on_disconnect();
        }
        if self.client.is_none() && !dropped {
            if let Ok((s, peer)) = self.listener.accept() {
                let _ = s.set_nonblocking(true);
                let _ = s.set_nodelay(true);
                tracing::info!(%peer, "payload connected to the emulated front seat");
                self.client = Some(s);
                self.framer.reset();
                self.emu.huxley.on_connect();
                self.connections += 1;
            }
        }
        let mut buf = [0u8; 4096];
        let mut lost = false;
        if let Some(s) = self.client.as_mut() {
            loop {
                match s.read(&mut buf) {
                    Ok(0) => {
                        lost = true;
                        break;
                    }
                    Ok(n) => {
                        let emu = &mut self.emu;
                        self.framer.push(&buf[..n], |l| {
                            if let Ok(l) = l {
                                emu.on_payload_line(l, t);
                            }
                        });
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(_) => {
                        lost = true;
                        break;
                    }
                }
            }
        }
        if lost {
            tracing::warn!("payload disconnected from the emulated front seat");
            self.client = None;
            self.emu.huxley.on_disconnect();
        }
        self.emu.step(t);
        self.flush();
    }

    fn flush(&mut self) {
        if let Some(s) = self.client.as_mut() {
            for l in self.emu.out.lines() {
                if s.write_all(l).is_err() {
                    self.bytes_dropped += l.len() as u64;
                } else {
                    self.written[SimStream::FrontSeat as usize] += l.len() as u64;
                    if l.starts_with(b"$BFNVG") {
                        self.nav_sentences += 1;
                    }
                }
            }
        }
        self.emu.out.clear();
    }

    pub fn heading(&mut self, h: &HeadingReading) {
        self.emu.heading(h);
    }

    /// One navigation fix as `$BFNVG` + `$BFNVR`.
    pub fn nav(&mut self, n: &NavFix, ground_e: f64, ground_n: f64) {
        self.emu.nav(n, ground_e, ground_n);
        self.flush();
    }

    /// One fluorometer reading as an ECO line on the pty.
    pub fn fluorometer(&mut self, f: &FluorometerReading) {
        if self.fault(ByteFaultKind::FluorometerSilent, f.t) {
            return;
        }
        if self.fault(ByteFaultKind::FluorometerGarbage, f.t) {
            let mut junk = [0u8; 80];
            let n = self.junk_line(&mut junk);
            let w = self.fluoro_pty.write(&junk[..n]);
            self.bytes_dropped += (n - w) as u64;
            self.written[SimStream::Fluorometer as usize] += w as u64;
            self.junk_lines += 1;
        }
        let mut line = LineBuf::new();
        if self.emu.eco_line(f, &mut line) {
            let b = line.as_bytes();
            let n = self.fluoro_pty.write(b);
            self.bytes_dropped += (b.len() - n) as u64;
            self.written[SimStream::Fluorometer as usize] += n as u64;
            self.eco_lines += 1;
        }
    }

    /// One ADCP ensemble over UDP: earth-coordinate water-profile cells
    /// (water relative to the ADCP) and bottom track (the bottom relative
    /// to the ADCP), so water-profile minus bottom track is the current.
    pub fn flow(&mut self, f: &FlowReading, ground_e: f64, ground_n: f64) {
        if self.fault(ByteFaultKind::FlowSilent, f.t) {
            return;
        }
        let mut buf = [0u8; 2048];
        if let Some(n) = self.emu.ensemble(f, ground_e, ground_n, &mut buf) {
            if self.adcp.send_to(&buf[..n], self.adcp_to).is_err() {
                self.bytes_dropped += n as u64;
            } else {
                self.written[SimStream::Flow as usize] += n as u64;
                self.ensembles += 1;
            }
        }
    }

    pub fn helm(&self) -> Helm {
        self.emu.helm()
    }

    /// Sleep until the payload has sent something (or connects), at most
    /// `timeout_ms`.
    pub fn wait_for_payload(&self, timeout_ms: i32) {
        use std::os::fd::AsRawFd;
        let fd = match &self.client {
            Some(s) => s.as_raw_fd(),
            None => self.listener.as_raw_fd(),
        };
        cpt_runtime::port::wait_readable(fd, timeout_ms);
    }

    /// What the vehicle does (see [`Emulator::steer`]).
    pub fn steer(&self, hold_heading_deg: f64, safe_speed_mps: f64) -> Steer {
        self.emu.steer(hold_heading_deg, safe_speed_mps)
    }
}

impl Drop for ByteHil {
    fn drop(&mut self) {
        tracing::info!(
            eco_lines = self.eco_lines,
            junk_lines = self.junk_lines,
            ensembles = self.ensembles,
            connections = self.connections,
            bytes_dropped = self.bytes_dropped,
            "byte interface emitted"
        );
        let _ = std::fs::remove_file(&self.fluoro_link);
    }
}
