//! Instrument bytes to raw readings: framing, parsing, calibration and
//! time alignment of one port, per `[interface]` (pure).
//!
//! * Fluorometer (`eco`): one line, one reading; the configured channel's
//!   counts through the calibration. ECO lines carry whole seconds, so the
//!   reading's time is its reception time less `latency_ms`.
//! * ADCP (`pd0`): one ensemble, one reading: the mean of the configured
//!   depth cells' earth-coordinate velocity, referenced to the ground by
//!   bottom track (water profile minus bottom track). (`pd6`): one reading
//!   per `:BE` line, with the `:WE` line before it (BE minus WE). Time:
//!   the ensemble's own clock (hundredths) mapped onto the receiver's.
//! * Navigation (`nmea`): GGA/RMC positions in the mission's local frame,
//!   HDT (or HDG with variation) headings; time: the sentence's UTC time
//!   of day mapped onto the receiver's clock.
//!
//! Every frame is counted: accepted, or rejected by reason
//! ([`cpt_drivers::Counters`]).

use cpt_drivers::framing::{LineFramer, Pd0Framer};
use cpt_drivers::timing::{AlignConfig, Stamp, TimeAligner};
use cpt_drivers::{eco, nmea, pd0, pd6, Counters, ParseError, Reject};
use cpt_protocol::geo::{LatLon, LocalFrame};
use cpt_protocol::interface::{
    FlowFormat, FlowPort, FluorometerPort, Timing, MAX_ENSEMBLE_BYTES, MAX_LINE_BYTES,
};
use cpt_protocol::sample::{RawFlow, RawFluorometer, RawHeading, RawNav};
use cpt_protocol::Nanos;

/// A decoded reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Raw {
    Nav(RawNav),
    Heading(RawHeading),
    Fluorometer(RawFluorometer),
    Flow(RawFlow),
}

impl Raw {
    /// The reading's time, ns.
    pub fn t_ns(&self) -> u64 {
        match self {
            Raw::Nav(x) => x.t_ns,
            Raw::Heading(x) => x.t_ns,
            Raw::Fluorometer(x) => x.t_ns,
            Raw::Flow(x) => x.t_ns,
        }
    }
}

fn aligner(t: &Timing, latency: Nanos) -> Result<TimeAligner, String> {
    let cfg = AlignConfig::from_timing(t, latency.0)
        .ok_or_else(|| format!("interface.timing {t:?}: not usable by the time aligner"))?;
    TimeAligner::new(cfg).map_err(|field| format!("interface.timing.{field}: not usable"))
}

/// The fluorometer's decoder.
pub struct FluorometerDecoder {
    framer: LineFramer<MAX_LINE_BYTES>,
    channel: u8,
    cal: eco::Calibration,
    time: TimeAligner,
    pub counters: Counters,
}

impl FluorometerDecoder {
    pub fn new(cfg: &FluorometerPort, timing: &Timing) -> Result<FluorometerDecoder, String> {
        Ok(FluorometerDecoder {
            framer: LineFramer::default(),
            channel: cfg.channel,
            cal: eco::Calibration {
                scale_factor: cfg.scale_factor,
                dark_counts: cfg.dark_counts,
            },
            time: aligner(timing, Nanos::from_secs_f64(cfg.latency_ms / 1e3))?,
            counters: Counters::default(),
        })
    }

    /// Bytes received at `reception`; each reading to `out`.
    pub fn push(&mut self, bytes: &[u8], reception: Nanos, mut out: impl FnMut(Raw)) {
        let (channel, cal) = (self.channel, self.cal);
        let (time, counters) = (&mut self.time, &mut self.counters);
        self.framer.push(bytes, |line| {
            let r = line
                .map_err(ParseError::frame)
                .and_then(eco::parse)
                .and_then(|l| {
                    let counts = l
                        .counts(channel)
                        .ok_or(ParseError::at(Reject::FieldCount, 2 * channel + 2))?;
                    let t = time
                        .align(reception, Stamp::None)
                        .map_err(ParseError::frame)?;
                    Ok(RawFluorometer {
                        t_ns: t.0,
                        concentration: cal.concentration(counts),
                    })
                });
            counters.record(&r);
            if let Ok(f) = r {
                out(Raw::Fluorometer(f));
            }
        });
    }
}

/// The ADCP's decoder.
pub struct FlowDecoder {
    format: FlowFormat,
    lines: LineFramer<MAX_LINE_BYTES>,
    ensembles: Pd0Framer<MAX_ENSEMBLE_BYTES>,
    first_cell: u16,
    last_cell: u16,
    water: Option<pd6::Velocity>,
    time: TimeAligner,
    pub counters: Counters,
}

impl FlowDecoder {
    pub fn new(cfg: &FlowPort, timing: &Timing) -> Result<FlowDecoder, String> {
        Ok(FlowDecoder {
            format: cfg.format,
            lines: LineFramer::default(),
            ensembles: Pd0Framer::default(),
            first_cell: cfg.first_cell,
            last_cell: cfg.last_cell,
            water: None,
            time: aligner(timing, Nanos::ZERO)?,
            counters: Counters::default(),
        })
    }

    pub fn push(&mut self, bytes: &[u8], reception: Nanos, mut out: impl FnMut(Raw)) {
        let (time, counters) = (&mut self.time, &mut self.counters);
        match self.format {
            FlowFormat::Pd0 => {
                let (first, last) = (self.first_cell, self.last_cell);
                self.ensembles.push(bytes, |frame| {
                    let r = frame
                        .map_err(ParseError::frame)
                        .and_then(pd0::parse)
                        .and_then(|e| {
                            let [east_mps, north_mps] =
                                e.water_velocity_over_ground(first, last)
                                    .ok_or(ParseError::frame(Reject::NotValid))?;
                            let t = time
                                .align(
                                    reception,
                                    e.variable.rtc.unix_ns().map_or(
                                        Stamp::TimeOfDay(e.variable.rtc.time),
                                        Stamp::Absolute,
                                    ),
                                )
                                .map_err(ParseError::frame)?;
                            Ok(RawFlow {
                                t_ns: t.0,
                                east_mps,
                                north_mps,
                            })
                        });
                    counters.record(&r);
                    if let Ok(f) = r {
                        out(Raw::Flow(f));
                    }
                });
            }
            FlowFormat::Pd6 => {
                let water = &mut self.water;
                self.lines.push(bytes, |line| {
                    let parsed = line.map_err(ParseError::frame).and_then(pd6::parse);
                    let r = match parsed {
                        Ok(pd6::Pd6::Velocity(v))
                            if v.axes == pd6::Axes::Earth
                                && v.reference == pd6::Reference::Water =>
                        {
                            *water = Some(v);
                            counters.accepted += 1;
                            return;
                        }
                        Ok(pd6::Pd6::Velocity(v))
                            if v.axes == pd6::Axes::Earth
                                && v.reference == pd6::Reference::Bottom =>
                        {
                            water
                                .take()
                                .and_then(|w| pd6::water_over_ground(&v, &w))
                                .ok_or(ParseError::frame(Reject::NotValid))
                                .and_then(|[east_mps, north_mps]| {
                                    let t = time
                                        .align(reception, Stamp::None)
                                        .map_err(ParseError::frame)?;
                                    Ok(RawFlow {
                                        t_ns: t.0,
                                        east_mps,
                                        north_mps,
                                    })
                                })
                        }
                        Ok(_) => {
                            // Attitude, timing, distances: understood, not used.
                            counters.accepted += 1;
                            return;
                        }
                        Err(e) => Err(e),
                    };
                    counters.record(&r);
                    if let Ok(f) = r {
                        out(Raw::Flow(f));
                    }
                });
            }
        }
    }
}

/// An NMEA navigation port's decoder.
pub struct NavDecoder {
    framer: LineFramer<MAX_LINE_BYTES>,
    frame: LocalFrame,
    heading: bool,
    time: TimeAligner,
    pub counters: Counters,
}

impl NavDecoder {
    pub fn new(frame: LocalFrame, heading: bool, timing: &Timing) -> Result<NavDecoder, String> {
        Ok(NavDecoder {
            framer: LineFramer::default(),
            frame,
            heading,
            time: aligner(timing, Nanos::ZERO)?,
            counters: Counters::default(),
        })
    }

    pub fn push(&mut self, bytes: &[u8], reception: Nanos, mut out: impl FnMut(Raw)) {
        let (time, counters, frame, heading) =
            (&mut self.time, &mut self.counters, self.frame, self.heading);
        self.framer.push(bytes, |line| {
            let msg = line.map_err(ParseError::frame).and_then(nmea::parse);
            let r = msg.and_then(|m| match m.sentence {
                nmea::Sentence::Gga(g) => {
                    let t = time
                        .align(reception, Stamp::TimeOfDay(g.time))
                        .map_err(ParseError::frame)?;
                    let (x_m, y_m) = frame.to_local(LatLon {
                        lat_deg: g.lat_deg,
                        lon_deg: g.lon_deg,
                    });
                    // GGA's altitude is the antenna's above the geoid, not
                    // the vehicle's above the bed.
                    Ok(Some(Raw::Nav(RawNav {
                        t_ns: t.0,
                        x_m,
                        y_m,
                        altitude_m: f64::NAN,
                    })))
                }
                nmea::Sentence::Rmc(_) => Ok(None),
                nmea::Sentence::Hdt(h) if heading => Ok(Some(Raw::Heading(RawHeading {
                    // HDT has no time of its own: its reception.
                    t_ns: reception.0,
                    heading_deg: h.heading_deg,
                }))),
                nmea::Sentence::Hdg(h) if heading => match h.true_heading_deg() {
                    Some(deg) => Ok(Some(Raw::Heading(RawHeading {
                        t_ns: reception.0,
                        heading_deg: deg,
                    }))),
                    None => Err(ParseError::frame(Reject::NotValid)),
                },
                _ => Ok(None),
            });
            counters.record(&r);
            if let Ok(Some(raw)) = r {
                out(raw);
            }
        });
    }
}
