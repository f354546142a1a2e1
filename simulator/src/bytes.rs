//! `cpt-sim --interface bytes`: the simulator as the vehicle's byte
//! interfaces. An emulated Bluefin Huxley front seat on a TCP listener
//! ([`Huxley`]: `$BFNVG`/`$BFNVR` navigation at the nav rate, control
//! granted after the payload's first good heartbeat, `$BPRMB` obeyed,
//! `$BPABT` latched), the fluorometer as ECO lines on a pty (a serial
//! line), and the ADCP as PD0 ensembles over UDP. The formats'
//! quantisation is the instruments': 1 ms time stamps and 1e-6 minutes of
//! arc in `$BFNVG`, whole counts from the fluorometer, mm/s from the ADCP.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};

use cpt_backseat::huxley::{sim_tod, Helm, Huxley};
use cpt_backseat::spi::{Nvg, Nvr};
use cpt_backseat::Outbox;
use cpt_drivers::eco::EcoLine;
use cpt_drivers::framing::LineFramer;
use cpt_drivers::pd0;
use cpt_drivers::text::LineBuf;
use cpt_protocol::geo::LocalFrame;
use cpt_protocol::interface::{ByteFault, ByteFaultKind, Interface, MAX_LINE_BYTES};
use cpt_protocol::wire::SimStream;
use cpt_protocol::{Command, Nanos};
use cpt_runtime::port::Pty;
use cpt_simulator::instruments::{FlowReading, FluorometerReading, HeadingReading, NavFix};

/// The emulated front seat takes control back after this much silence of
/// the payload's heartbeat (simulated time).
pub const PAYLOAD_TIMEOUT: Nanos = Nanos::from_secs(5);

/// Wavelength the emulated fluorometer prints for its dye channel, nm
/// (a Rhodamine WT emission band).
const DYE_WAVELENGTH_NM: u16 = 580;
/// The thermistor column of the emulated ECO line (raw counts).
const THERMISTOR_COUNTS: u32 = 540;
/// Saturation of an ECO channel, counts.
const ECO_MAX_COUNTS: u32 = 4130;

pub struct ByteHil {
    listener: TcpListener,
    client: Option<TcpStream>,
    framer: LineFramer<MAX_LINE_BYTES>,
    pub huxley: Huxley,
    out: Outbox,
    frame: LocalFrame,
    fluoro_pty: Pty,
    fluoro_link: PathBuf,
    scale_factor: f64,
    dark_counts: f64,
    adcp: UdpSocket,
    adcp_to: SocketAddr,
    first_cell: u16,
    last_cell: u16,
    ensemble_no: u32,
    heading_deg: f64,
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
            huxley: Huxley::new(PAYLOAD_TIMEOUT),
            out: Outbox::default(),
            frame,
            fluoro_pty,
            fluoro_link: tty_link.to_path_buf(),
            scale_factor: fl.scale_factor,
            dark_counts: fl.dark_counts,
            adcp,
            adcp_to,
            first_cell: flow.first_cell,
            last_cell: flow.last_cell,
            ensemble_no: 0,
            heading_deg: 0.0,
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
            self.huxley.on_disconnect();
        }
        if self.client.is_none() && !dropped {
            if let Ok((s, peer)) = self.listener.accept() {
                let _ = s.set_nonblocking(true);
                let _ = s.set_nodelay(true);
                tracing::info!(%peer, "payload connected to the emulated front seat");
                self.client = Some(s);
                self.framer.reset();
                self.huxley.on_connect();
                self.connections += 1;
            }
        }
        let tod = sim_tod(t);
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
                        let (hux, out) = (&mut self.huxley, &mut self.out);
                        self.framer.push(&buf[..n], |l| {
                            if let Ok(l) = l {
                                let _ = hux.on_line(l, t, tod, out);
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
            self.huxley.on_disconnect();
        }
        self.huxley.step(t, tod, &mut self.out);
        self.flush();
    }

    fn flush(&mut self) {
        if let Some(s) = self.client.as_mut() {
            for l in self.out.lines() {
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
        self.out.clear();
    }

    pub fn heading(&mut self, h: &HeadingReading) {
        self.heading_deg = h.heading_deg;
    }

    /// One navigation fix as `$BFNVG` + `$BFNVR`.
    pub fn nav(&mut self, n: &NavFix, ground_e: f64, ground_n: f64) {
        let p = self.frame.to_geodetic(n.x_m, n.y_m);
        let tod = sim_tod(n.t);
        let nvg = Nvg {
            time: tod,
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
            quality: 0,
            altitude_m: Some(n.altitude_m),
            depth_m: 0.0,
            heading_deg: self.heading_deg.rem_euclid(360.0),
            roll_deg: 0.0,
            pitch_deg: 0.0,
            nav_time: tod,
        };
        let nvr = Nvr {
            time: tod,
            east_mps: ground_e,
            north_mps: ground_n,
            down_mps: 0.0,
        };
        self.huxley.nav(&nvg, &nvr, &mut self.out);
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
        let counts = (f.concentration / self.scale_factor + self.dark_counts)
            .round()
            .clamp(0.0, f64::from(ECO_MAX_COUNTS)) as u32;
        let mut line = LineBuf::new();
        let e = EcoLine {
            date: None,
            time: Some(sim_tod(f.t)),
            channels: [(DYE_WAVELENGTH_NM, counts), (0, 0), (0, 0)],
            n: 1,
            extra: Some(THERMISTOR_COUNTS),
        };
        if cpt_drivers::eco::write_eco(&e, &mut line).is_ok() {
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
        self.ensemble_no = self.ensemble_no.wrapping_add(1);
        let wp = [f.east_mps - ground_e, f.north_mps - ground_n];
        let bt = [-ground_e, -ground_n];
        let mut buf = [0u8; 2048];
        let cells = self.last_cell.max(self.first_cell);
        let e = earth_ensemble(self.ensemble_no, f.t, self.heading_deg, cells, wp, bt);
        if let Ok(n) = pd0::write_ensemble(&e, &mut buf) {
            if self.adcp.send_to(&buf[..n], self.adcp_to).is_err() {
                self.bytes_dropped += n as u64;
            } else {
                self.written[SimStream::Flow as usize] += n as u64;
                self.ensembles += 1;
            }
        }
    }

    pub fn helm(&self) -> Helm {
        self.huxley.helm()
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

    /// What the vehicle does: the payload's request, its stop, or (the
    /// front seat in control, or aborted) hold heading at the safe speed.
    pub fn steer(&self, hold_heading_deg: f64, safe_speed_mps: f64) -> Steer {
        let hold = |speed_mps| Command {
            heading_deg: hold_heading_deg,
            speed_mps,
            altitude_m: None,
        };
        let (command, front_seat_in_control, aborted) = match self.helm() {
            Helm::Payload {
                heading_deg,
                speed_mps,
                altitude_m,
            } => (
                Command {
                    heading_deg,
                    speed_mps,
                    altitude_m,
                },
                false,
                false,
            ),
            Helm::Stop => (hold(0.0), false, false),
            Helm::FrontSeat => (hold(safe_speed_mps), true, false),
            Helm::Aborted => (hold(safe_speed_mps), true, true),
        };
        Steer {
            command,
            front_seat_in_control,
            aborted,
        }
    }
}

/// The date the emulated instruments' clocks show at simulated time 0.
pub const SIM_DATE: cpt_drivers::Date = match cpt_drivers::Date::new(2026, 1, 1) {
    Some(d) => d,
    None => panic!("a valid date"),
};

/// mm/s, rounded as the instrument does, within its range.
fn mm_s(v: f64) -> i16 {
    (v * 1000.0).round().clamp(-32_767.0, 32_767.0) as i16
}

/// A Workhorse-like ensemble in earth coordinates: `cells` cells of the
/// same water velocity `wp` (east, north, m/s) and bottom track `bt`.
fn earth_ensemble(
    number: u32,
    t: Nanos,
    heading_deg: f64,
    cells: u16,
    wp: [f64; 2],
    bt: [f64; 2],
) -> pd0::Ensemble {
    let mut velocity = [[pd0::BAD_VELOCITY; pd0::BEAMS]; pd0::MAX_CELLS];
    let n = usize::from(cells).min(pd0::MAX_CELLS);
    for c in velocity.iter_mut().take(n) {
        *c = [mm_s(wp[0]), mm_s(wp[1]), 0, 0];
    }
    let fixed = pd0::FixedLeader {
        firmware_version: 51,
        firmware_revision: 41,
        system_config: 0x4A4A,
        n_beams: 4,
        pings_per_ensemble: 1,
        cell_length_cm: 100,
        blank_cm: 88,
        ex: 0,
        bin1_distance_cm: 250,
        serial_number: Some(1),
        beam_angle_deg: Some(20),
    }
    .with_coordinates(pd0::Coordinates::Earth);
    pd0::Ensemble {
        fixed,
        variable: pd0::VariableLeader {
            ensemble_number: number,
            rtc: pd0::Rtc {
                date: SIM_DATE,
                time: sim_tod(t),
            },
            bit_result: 0,
            sound_speed_m_s: 1500,
            transducer_depth_m: 0.0,
            heading_deg: heading_deg.rem_euclid(360.0),
            pitch_deg: 0.0,
            roll_deg: 0.0,
            salinity_ppt: 35,
            temperature_c: 15.0,
            pressure_dapa: Some(0),
        },
        n_cells: n as u8,
        velocity_mm_s: velocity,
        bottom_mm_s: Some([mm_s(bt[0]), mm_s(bt[1]), 0, 0]),
        bottom_range_cm: Some([200; pd0::BEAMS]),
    }
}

/// The vehicle's command from its front seat.
pub struct Steer {
    pub command: Command,
    /// The front seat flies its own behaviour (the payload has no control).
    pub front_seat_in_control: bool,
    pub aborted: bool,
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
