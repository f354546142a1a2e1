//! `cpt replay-bytes`: fly the planner on recorded bytes (`cpt record`,
//! `cpt-sensors --record`, `cpt-frontseat --record`, `cpt run --interface
//! bytes --record-bytes`): the same drivers, time aligner, ingestion and
//! planner as the daemons, in lockstep, as fast as the machine goes. The
//! commands go nowhere (the recorded vehicle flew its own); the mission log
//! says what this planner would have done with that data.

use std::path::PathBuf;
use std::process::ExitCode;

use cpt_backseat::spi;
use cpt_drivers::framing::LineFramer;
use cpt_drivers::timing::{AlignConfig, TimeAligner};
use cpt_drivers::Counters;
use cpt_ingest::decode::{FlowDecoder, FluorometerDecoder, NavDecoder, Raw};
use cpt_ingest::Ingestor;
use cpt_missionlog::{CommandKind, CommandRecord, LogMeta, LogWriter, Overflow, SampleRecord};
use cpt_planner::{Event, Observation, Planner};
use cpt_protocol::interface::MAX_LINE_BYTES;
use cpt_protocol::wire::{Header, StatusMsg};
use cpt_protocol::Nanos;
use cpt_runtime::record::{self, Recording};

use super::{create_dir, failed, invalid, io, load_mission, CmdResult};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Byte recordings (MCAP) of one mission: the instruments' and the
    /// front seat's, in any order.
    #[arg(required = true)]
    pub recordings: Vec<PathBuf>,
    /// The mission file the recordings were made with (its `[interface]`
    /// says how each port's bytes decode).
    #[arg(long)]
    pub config: PathBuf,
    /// Output directory: mission.mcap (the replayed mission's log).
    #[arg(long, default_value = "out/replay-bytes")]
    pub out: PathBuf,
    /// Instead of flying the planner here: write FILE, the mission file
    /// with each `[interface]` port replaced by a replay port
    /// (`kind = "replay"`) of its recorded stream, for the vehicle
    /// profile's daemons to re-fly the recording in real time.
    #[arg(long, value_name = "FILE")]
    pub daemons_mission: Option<PathBuf>,
}

/// The `[interface]` sections with a port, and the recorded stream each
/// reads.
const PORT_SECTIONS: [&str; 4] = ["frontseat", "fluorometer", "flow", "nav"];

/// `--daemons-mission`: the mission file with its ports replayed from the
/// recordings; checked by loading it as the daemons will.
fn write_daemons_mission(a: &Args, recs: &[Recording], to: &std::path::Path) -> CmdResult {
    let text = std::fs::read_to_string(&a.config)
        .map_err(|e| failed(format!("{}: {e}", a.config.display())))?;
    let mut doc: toml::Table =
        toml::from_str(&text).map_err(|e| invalid(format!("{}: {e}", a.config.display())))?;
    let iface = doc
        .get_mut("interface")
        .and_then(toml::Value::as_table_mut)
        .ok_or_else(|| invalid(format!("{}: no [interface] section", a.config.display())))?;
    let mut replaced = Vec::new();
    for name in PORT_SECTIONS {
        let Some(section) = iface.get_mut(name).and_then(toml::Value::as_table_mut) else {
            continue;
        };
        let rec = recs
            .iter()
            .find(|r| {
                r.streams
                    .iter()
                    .any(|s| s.name == name && s.direction == "rx")
            })
            .ok_or_else(|| {
                invalid(format!(
                    "interface.{name}: none of the recordings has its received stream {name:?}"
                ))
            })?;
        let file = std::fs::canonicalize(&rec.path).unwrap_or_else(|_| rec.path.clone());
        let mut port = toml::Table::new();
        port.insert("kind".into(), "replay".into());
        port.insert("file".into(), file.display().to_string().into());
        port.insert("stream".into(), name.into());
        section.insert("port".into(), toml::Value::Table(port));
        replaced.push(format!("{name} <- {}", file.display()));
    }
    let body = toml::to_string(&doc).map_err(failed)?;
    let header = format!(
        "# Written by cpt replay-bytes --daemons-mission from {}: every port\n# replays its recorded stream at the pace it was received. Run the\n# vehicle profile's daemons on it (cpt-vehicle.target, or by hand) to\n# re-fly the recording in real time.\n\n",
        a.config.display()
    );
    std::fs::write(to, header + &body)
        .map_err(|e| io(format!("{}: cannot write: {e}", to.display())))?;
    load_mission(to)?;
    println!("wrote {} ({})", to.display(), replaced.join(", "));
    Ok(ExitCode::SUCCESS)
}

/// One recorded stream's decoder.
enum Decode {
    Fluorometer(FluorometerDecoder),
    Flow(Box<FlowDecoder>),
    Nav(NavDecoder),
    FrontSeat {
        framer: LineFramer<MAX_LINE_BYTES>,
        time: TimeAligner,
        counters: Counters,
    },
    /// Bytes sent (the payload's own requests): not an input.
    Skip,
}

impl Decode {
    fn push(
        &mut self,
        bytes: &[u8],
        rx: Nanos,
        frame: cpt_protocol::geo::LocalFrame,
        out: &mut Vec<Raw>,
    ) {
        match self {
            Decode::Fluorometer(d) => d.push(bytes, rx, |r| out.push(r)),
            Decode::Flow(d) => d.push(bytes, rx, |r| out.push(r)),
            Decode::Nav(d) => d.push(bytes, rx, |r| out.push(r)),
            Decode::FrontSeat {
                framer,
                time,
                counters,
            } => framer.push(bytes, |line| {
                let r = line
                    .map_err(cpt_drivers::ParseError::frame)
                    .and_then(spi::parse_bf);
                counters.record(&r);
                if let Ok(spi::Bf::Nvg(n)) = r {
                    // As cpt-frontseat does.
                    match cpt_backseat::NavUpdate::from(&n).readings(rx, time, frame) {
                        Ok((nav, heading)) => {
                            out.push(Raw::Nav(nav));
                            out.push(Raw::Heading(heading));
                        }
                        Err(why) => counters.reject(why),
                    }
                }
            }),
            Decode::Skip => {}
        }
    }

    fn counters(&self) -> Option<Counters> {
        match self {
            Decode::Fluorometer(d) => Some(d.counters),
            Decode::Flow(d) => Some(d.counters),
            Decode::Nav(d) => Some(d.counters),
            Decode::FrontSeat { counters, .. } => Some(*counters),
            Decode::Skip => None,
        }
    }
}

pub fn run(a: &Args) -> CmdResult {
    let cfg = load_mission(&a.config)?;
    let iface = cfg.interface.as_ref().ok_or_else(|| {
        invalid(format!(
            "{}: no [interface] section: nothing says how the recorded bytes decode",
            a.config.display()
        ))
    })?;
    let recs: Vec<Recording> = a
        .recordings
        .iter()
        .map(|p| record::read(p).map_err(invalid))
        .collect::<Result<_, _>>()?;
    if let Some(to) = &a.daemons_mission {
        return write_daemons_mission(a, &recs, to);
    }
    let clock = recs.first().map(|r| r.clock.clone()).unwrap_or_default();
    if let Some(r) = recs.iter().find(|r| r.clock != clock) {
        return Err(invalid(format!(
            "{}: clock {:?}, but {} has {clock:?}: not one mission's recordings",
            r.path.display(),
            r.clock,
            recs[0].path.display()
        )));
    }
    // A simulated domain's receptions carry the warp's scheduling delays.
    let warp = recs
        .iter()
        .find_map(|r| r.facts.get("warp").and_then(|w| w.parse::<f64>().ok()))
        .filter(|w| clock == "simulated" && w.is_finite() && *w > 0.0)
        .unwrap_or(1.0);
    let timing = iface.timing.on_warped_clock(warp);
    // One decoder per recorded stream, by its name.
    let mut decoders: Vec<Vec<Decode>> = Vec::new();
    for r in &recs {
        let mut v = Vec::new();
        for s in &r.streams {
            let d = match (s.name.as_str(), s.direction.as_str()) {
                (_, "tx") => Decode::Skip,
                ("fluorometer", _) => match &iface.fluorometer {
                    Some(f) => {
                        Decode::Fluorometer(FluorometerDecoder::new(f, &timing).map_err(failed)?)
                    }
                    None => Decode::Skip,
                },
                ("flow", _) => match &iface.flow {
                    Some(f) => {
                        Decode::Flow(Box::new(FlowDecoder::new(f, &timing).map_err(failed)?))
                    }
                    None => Decode::Skip,
                },
                ("nav", _) => match &iface.nav {
                    Some(n) => Decode::Nav(
                        NavDecoder::new(cfg.frame(), n.heading, &timing).map_err(failed)?,
                    ),
                    None => Decode::Skip,
                },
                ("frontseat", _) => Decode::FrontSeat {
                    framer: LineFramer::default(),
                    time: AlignConfig::from_timing(&timing, 0)
                        .ok_or("interface.timing: not usable")
                        .and_then(TimeAligner::new)
                        .map_err(|e| failed(e.to_string()))?,
                    counters: Counters::default(),
                },
                (other, _) => {
                    eprintln!("{}: stream {other:?} is not decoded", r.path.display());
                    Decode::Skip
                }
            };
            v.push(d);
        }
        decoders.push(v);
    }
    // Every read of every recording, in reception order.
    let mut reads: Vec<(usize, usize, u64, &[u8])> = recs
        .iter()
        .enumerate()
        .flat_map(|(k, r)| {
            r.reads
                .iter()
                .map(move |(i, t, b)| (k, *i, *t, b.as_slice()))
        })
        .collect();
    reads.sort_by_key(|r| r.2);
    let (Some(first), Some(last)) = (reads.first().map(|r| r.2), reads.last().map(|r| r.2)) else {
        return Err(invalid("the recordings hold no bytes"));
    };

    create_dir(&a.out)?;
    let log_path = a.out.join("mission.mcap");
    let mut meta = LogMeta::default()
        .origin(cfg.origin.lat_deg, cfg.origin.lon_deg)
        .area(&cfg.oparea, cfg.cage.abort_outside_m)
        .rotation(cpt_missionlog::Rotation::from_config(&cfg.log))
        .fact("mode", "replay-bytes")
        .fact("launcher", "cpt replay-bytes")
        .fact("recording_clock", &clock)
        .fact("mission_file", a.config.display())
        .attach(
            cpt_missionlog::MISSION_ATTACHMENT,
            "application/toml",
            std::fs::read(&a.config).map_err(|e| failed(format!("{}: {e}", a.config.display())))?,
        );
    for (i, p) in a.recordings.iter().enumerate() {
        meta = meta.fact(&format!("recording_{i}"), p.display());
    }
    // The first recording's clocks make the log times the dates of the
    // recording (as the recording's own log times are): deterministic,
    // so two replays still give the same bytes.
    let fact = |k: &str| recs.first()?.facts.get(k)?.parse::<u64>().ok();
    if let (Some(unix), Some(clock)) = (fact("unix_at_start_ns"), fact("clock_at_start_ns")) {
        meta = meta.clock(cpt_missionlog::LogClock {
            unix_at_start_ns: unix.saturating_sub(clock),
            monotonic_at_start_ns: 0,
        });
    }
    let log = LogWriter::create(&log_path, &meta, Overflow::Wait).map_err(io)?;

    let mut planner = Planner::new(&cfg).map_err(|v| {
        invalid(
            v.iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join("; "),
        )
    })?;
    let mut ingest = Ingestor::new(&cfg);
    let period = Nanos::from_secs_f64(1.0 / cfg.rates.sample_hz);
    // Samples on the period's grid, as cpt-sensors makes them in a
    // simulated domain (from one period on); on a vehicle from the first
    // byte on.
    let mut next = if clock == "simulated" {
        period.0
    } else {
        first.saturating_add(period.0)
    };
    let frame = cfg.frame();
    let mut pending: Vec<Raw> = Vec::new();
    let mut fresh: Vec<Raw> = Vec::new();
    let mut status = StatusMsg::default();
    let (mut samples, mut declared, mut detections) = (0u64, None, 0u64);
    let mut it = reads.iter().peekable();
    while next <= last.saturating_add(period.0) {
        // Bytes received up to this sample.
        while let Some(&&(k, i, t, bytes)) = it.peek() {
            if t > next {
                break;
            }
            it.next();
            if let Some(d) = decoders.get_mut(k).and_then(|v| v.get_mut(i)) {
                d.push(bytes, Nanos(t), frame, &mut fresh);
            }
            pending.append(&mut fresh);
        }
        ingest.set_now(Nanos(next));
        ingest.offer_due(&mut pending, next);
        let sample = ingest.sample(Nanos(next));
        let step = planner.step(&Observation::from(&sample));
        planner.post_step();
        samples += 1;
        for e in step.events.as_slice() {
            match e {
                Event::Detection { .. } => detections += 1,
                Event::SourceDeclared {
                    at, low_confidence, ..
                } if declared.is_none() => {
                    declared = Some((*at, *low_confidence, next));
                }
                _ => {}
            }
        }
        cpt_missionlog::update_status(&mut status, &planner, &step);
        status.header = Header {
            seq: sample.seq,
            t_ns: next,
            ..Header::default()
        };
        let command = CommandRecord {
            t_ns: next,
            stamp_ns: 0,
            sample_seq: sample.seq,
            heading_deg: step.command.heading_deg,
            speed_mps: step.command.speed_mps,
            altitude_m: step.command.altitude_m,
            kind: CommandKind::Planner,
        };
        cpt_missionlog::push_tick(
            &log,
            SampleRecord {
                stamp_ns: 0,
                sample,
            },
            command,
            &step,
            &planner,
            status,
        );
        next = next.saturating_add(period.0);
    }
    log.finish().map_err(io)?;
    println!(
        "replayed {} reads from {} recording(s) ({clock} clock): {samples} samples, {detections} detections",
        reads.len(),
        recs.len()
    );
    for (r, ds) in recs.iter().zip(&decoders) {
        for (s, d) in r.streams.iter().zip(ds) {
            if let Some(k) = d.counters() {
                let why = k.reasons();
                println!(
                    "  {:<11} {} frames accepted, {} rejected{}",
                    s.name,
                    k.accepted,
                    k.total_rejected(),
                    if why.is_empty() {
                        String::new()
                    } else {
                        format!(" ({why})")
                    }
                );
            }
        }
        if let Some(why) = &r.truncated {
            println!(
                "  {}: cut short ({why}); replayed what it holds",
                r.path.display()
            );
        }
    }
    match declared {
        Some((at, low, t)) => {
            let p = frame.to_geodetic(at.x, at.y);
            println!(
                "declared source ({:.1}, {:.1}) m  {}  at {:.0} s{}",
                at.x,
                at.y,
                cpt_protocol::geo::format_dm(p),
                Nanos(t).as_secs_f64(),
                if low { " (low confidence)" } else { "" }
            );
        }
        None => println!("no source declared"),
    }
    println!("wrote {}", log_path.display());
    Ok(ExitCode::SUCCESS)
}
