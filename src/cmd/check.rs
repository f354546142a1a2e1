//! `cpt check`: validate a mission file without starting anything; with
//! `--ports`, open every port its `[interface]` names and show what arrives,
//! decoded by the same drivers the daemons use.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use cpt_backseat::spi;
use cpt_drivers::framing::LineFramer;
use cpt_drivers::text::LineBuf;
use cpt_drivers::Counters;
use cpt_ingest::decode::{FlowDecoder, FluorometerDecoder, NavDecoder, Raw};
use cpt_protocol::config::MissionConfig;
use cpt_protocol::geo::{format_dm, LatLon};
use cpt_protocol::interface::{Port, MAX_LINE_BYTES};
use cpt_protocol::Nanos;
use cpt_runtime::daemon::monotonic_ns;
use cpt_runtime::port::{ByteStream, PortSet};

use super::{failed, invalid, load_mission, CmdResult};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mission file (TOML).
    pub file: PathBuf,
    /// Open every port of the file's `[interface]` (serial ttys, UDP, the
    /// front seat's TCP) and report, per port, what arrives within
    /// `--seconds`: bytes, frames accepted, rejections by reason and the
    /// last reading. To the front seat it sends one `$BPLOG,ALL,ON` (the
    /// request to stream its sentences) and nothing else. Exit 1 unless
    /// every port delivered a valid frame.
    #[arg(long)]
    pub ports: bool,
    /// How long to listen with `--ports`, seconds.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub seconds: f64,
}

pub fn run(a: &Args) -> CmdResult {
    let cfg = load_mission(&a.file)?;
    println!("ok: {}: {}", a.file.display(), cfg.summary());
    if !a.ports {
        return Ok(ExitCode::SUCCESS);
    }
    if !(a.seconds.is_finite() && (0.1..=3600.0).contains(&a.seconds)) {
        return Err(invalid(format!(
            "--seconds ({}) must be in [0.1, 3600]",
            a.seconds
        )));
    }
    check_ports(&cfg, Duration::from_secs_f64(a.seconds))
}

/// What reads one port.
enum Reader {
    Fluorometer(FluorometerDecoder),
    Flow(Box<FlowDecoder>),
    Nav(NavDecoder),
    /// The front seat's sentences, parsed by the Bluefin SPI codec.
    FrontSeat {
        framer: LineFramer<MAX_LINE_BYTES>,
        counters: Counters,
        /// Sentences seen, by id.
        ids: Vec<([u8; 3], u64)>,
        last_position: Option<LatLon>,
        asked: bool,
    },
}

/// One port under check: what reads it and the last reading.
struct Probe {
    name: &'static str,
    port: Port,
    reader: Reader,
    last: Option<Raw>,
}

impl Probe {
    fn new(name: &'static str, port: &Port, reader: Reader) -> Probe {
        Probe {
            name,
            port: port.clone(),
            reader,
            last: None,
        }
    }

    fn counters(&self) -> Counters {
        match &self.reader {
            Reader::Fluorometer(d) => d.counters,
            Reader::Flow(d) => d.counters,
            Reader::Nav(d) => d.counters,
            Reader::FrontSeat { counters, .. } => *counters,
        }
    }

    fn push(&mut self, bytes: &[u8], reception: Nanos) {
        let last = &mut self.last;
        match &mut self.reader {
            Reader::Fluorometer(d) => d.push(bytes, reception, |r| *last = Some(r)),
            Reader::Flow(d) => d.push(bytes, reception, |r| *last = Some(r)),
            Reader::Nav(d) => d.push(bytes, reception, |r| *last = Some(r)),
            Reader::FrontSeat {
                framer,
                counters,
                ids,
                last_position,
                ..
            } => framer.push(bytes, |line| {
                let r = line
                    .map_err(cpt_drivers::ParseError::frame)
                    .and_then(spi::parse_bf);
                counters.record(&r);
                let Ok(bf) = r else { return };
                let id = match bf {
                    spi::Bf::Nvg(n) => {
                        *last_position = Some(LatLon {
                            lat_deg: n.lat_deg,
                            lon_deg: n.lon_deg,
                        });
                        *b"NVG"
                    }
                    spi::Bf::Nvr(_) => *b"NVR",
                    spi::Bf::Ctl { .. } => *b"CTL",
                    spi::Bf::Mis { .. } => *b"MIS",
                    spi::Bf::Msc { .. } => *b"MSC",
                    spi::Bf::Ack(_) => *b"ACK",
                    spi::Bf::Sht { .. } => *b"SHT",
                    spi::Bf::Ignored(id) => id,
                };
                match ids.iter_mut().find(|(i, _)| *i == id) {
                    Some((_, n)) => *n += 1,
                    None => ids.push((id, 1)),
                }
            }),
        }
    }

    /// The last reading (or what the front seat sent), in words.
    fn last_words(&self) -> String {
        if let Reader::FrontSeat {
            ids, last_position, ..
        } = &self.reader
        {
            let mut s: Vec<String> = ids
                .iter()
                .map(|(id, n)| format!("{} {n}", String::from_utf8_lossy(id)))
                .collect();
            if let Some(p) = last_position {
                s.push(format!("last position {}", format_dm(*p)));
            }
            return s.join(", ");
        }
        match self.last {
            Some(Raw::Fluorometer(f)) => format!("last concentration {:.4}", f.concentration),
            Some(Raw::Flow(f)) => {
                let speed = f.east_mps.hypot(f.north_mps);
                let toward = f.east_mps.atan2(f.north_mps).to_degrees().rem_euclid(360.0);
                format!("last current {speed:.3} m/s toward {toward:.0} deg")
            }
            Some(Raw::Nav(n)) => format!("last fix ({:.1}, {:.1}) m", n.x_m, n.y_m),
            Some(Raw::Heading(h)) => format!("last heading {:.1} deg", h.heading_deg),
            None => String::new(),
        }
    }
}

/// The ports of a mission's `[interface]`, named as the daemons name them.
pub fn interface_ports(cfg: &MissionConfig) -> Result<Vec<(&'static str, Port)>, super::CliError> {
    let iface = cfg
        .interface
        .as_ref()
        .ok_or_else(|| invalid("the mission file has no [interface] section: no ports"))?;
    let mut v = Vec::new();
    if let Some(f) = &iface.frontseat {
        v.push(("frontseat", f.port.clone()));
    }
    if let Some(f) = &iface.fluorometer {
        v.push(("fluorometer", f.port.clone()));
    }
    if let Some(f) = &iface.flow {
        v.push(("flow", f.port.clone()));
    }
    if let Some(n) = &iface.nav {
        v.push(("nav", n.port.clone()));
    }
    Ok(v)
}

fn check_ports(cfg: &MissionConfig, listen: Duration) -> CmdResult {
    let iface = cfg
        .interface
        .as_ref()
        .ok_or_else(|| invalid("--ports: the mission file has no [interface] section"))?;
    let t = &iface.timing;
    let mut probes: Vec<Probe> = Vec::new();
    if let Some(f) = &iface.frontseat {
        let reader = Reader::FrontSeat {
            framer: LineFramer::default(),
            counters: Counters::default(),
            ids: Vec::new(),
            last_position: None,
            asked: false,
        };
        probes.push(Probe::new("frontseat", &f.port, reader));
    }
    if let Some(f) = &iface.fluorometer {
        let reader = Reader::Fluorometer(FluorometerDecoder::new(f, t).map_err(failed)?);
        probes.push(Probe::new("fluorometer", &f.port, reader));
    }
    if let Some(f) = &iface.flow {
        let reader = Reader::Flow(Box::new(FlowDecoder::new(f, t).map_err(failed)?));
        probes.push(Probe::new("flow", &f.port, reader));
    }
    if let Some(n) = &iface.nav {
        let reader = Reader::Nav(NavDecoder::new(cfg.frame(), n.heading, t).map_err(failed)?);
        probes.push(Probe::new("nav", &n.port, reader));
    }
    let streams = probes
        .iter()
        .map(|p| ByteStream::new(p.name, &p.port).map_err(|e| failed(e.to_string())))
        .collect::<Result<Vec<_>, _>>()?;
    let mut set = PortSet::new(streams);
    println!(
        "listening {:.1} s on {} port(s)...",
        listen.as_secs_f64(),
        probes.len()
    );
    let mut ask = LineBuf::new();
    spi::write_log(&mut ask, "ALL", true).map_err(|_| failed("BPLOG does not fit a line"))?;
    let end = monotonic_ns().saturating_add(listen.as_nanos() as u64);
    loop {
        let now = monotonic_ns();
        if now >= end {
            break;
        }
        // Ask the front seat to stream, once connected.
        for (stream, probe) in set.ports.iter_mut().zip(probes.iter_mut()) {
            if let Reader::FrontSeat { asked, .. } = &mut probe.reader {
                if !*asked && stream.is_open() {
                    *asked = stream.write(ask.as_bytes(), now);
                }
            }
        }
        let deadline = now.saturating_add(20_000_000).min(end);
        set.poll_until(deadline, |i, bytes, rx| {
            if let Some(p) = probes.get_mut(i) {
                p.push(bytes, Nanos(rx));
            }
        });
    }
    let mut all_ok = true;
    for (stream, p) in set.ports.iter().zip(&probes) {
        let k = p.counters();
        let ok = k.accepted > 0;
        all_ok &= ok;
        let rejected = if k.total_rejected() > 0 {
            format!(" ({})", k.reasons())
        } else {
            String::new()
        };
        let verdict = match (ok, stream.last_error.as_deref()) {
            (true, _) => format!("; {}", p.last_words()),
            (false, Some(e)) => format!("; NOTHING VALID ARRIVED; last error: {e}"),
            (false, None) => "; NOTHING VALID ARRIVED".to_string(),
        };
        println!(
            "{:<11} {} ({}): {} bytes, {} frames accepted, {} rejected{rejected}{verdict}",
            p.name,
            p.port.describe(),
            if stream.is_open() { "open" } else { "NOT OPEN" },
            stream.counters.bytes,
            k.accepted,
            k.total_rejected(),
        );
    }
    Ok(if all_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
