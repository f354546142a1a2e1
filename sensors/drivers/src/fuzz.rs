//! A deterministic fuzz harness for every parser and framer, usable on a
//! stable toolchain (no `cargo fuzz`): `run(target, inputs, seed)`.
//!
//! Each input is one of a corpus of valid frames, written by this crate's
//! own encoders from random values, then mutated: bit flips, byte
//! replacements, truncation, duplication of a range, insertion of random
//! bytes, pure noise of random length, and field edits that keep the
//! checksum right (so the parse gets past the checksum to the field
//! checks). About one input in eight is left valid. The framer targets
//! feed a stream of several frames, split at random points.
//!
//! Every input ends in exactly one outcome: accepted, rejected (counted by
//! its [`Reject`]) or a panic (caught with `catch_unwind`, counted; the
//! parsers promise there are none). A framer input that yields no frame
//! at all counts as [`Reject::Format`] (nothing framed), or
//! [`Reject::Length`] when an incomplete ensemble is left waiting.
//!
//! This is a harness, not a per-frame path: it allocates freely. The same
//! seed gives the same inputs and the same [`Report`].

use std::fmt;
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::framing::{LineFramer, Pd0Framer};
use crate::text::LineBuf;
use crate::{eco, nmea, pd0, pd6, Date, Reject, TimeOfDay};

cpt_protocol::closed_enum! {
    /// What is fuzzed.
    pub enum Target: "fuzz target" {
        /// [`nmea::parse`].
        Nmea = 0 => "nmea",
        /// [`eco::parse`].
        Eco = 1 => "eco",
        /// [`pd6::parse`].
        Pd6 = 2 => "pd6",
        /// [`pd0::parse`].
        Pd0 = 3 => "pd0",
        /// Text streams through [`LineFramer`], each line then parsed.
        LineFramer = 4 => "line_framer",
        /// Byte streams through [`Pd0Framer`], each ensemble then parsed.
        Pd0Framer = 5 => "pd0_framer",
    }
}

/// The outcome of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Report {
    /// What was fuzzed (a [`Target`]'s name, or an outside parser's).
    pub target: &'static str,
    /// Inputs run.
    pub inputs: u64,
    /// Inputs accepted.
    pub accepted: u64,
    /// Indexed by `Reject as usize`.
    pub rejected: [u64; Reject::ALL.len()],
    /// Inputs that panicked (the parsers promise none).
    pub panics: u64,
}

impl Report {
    /// Rejections for one reason.
    pub fn rejected(&self, r: Reject) -> u64 {
        self.rejected.get(r as usize).copied().unwrap_or(0)
    }

    /// Rejections for every reason.
    pub fn total_rejected(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// Reasons seen at least once.
    pub fn distinct_reasons(&self) -> usize {
        self.rejected.iter().filter(|&&n| n > 0).count()
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} inputs, {} accepted, {} rejected, {} panics",
            self.target,
            self.inputs,
            self.accepted,
            self.total_rejected(),
            self.panics
        )?;
        for r in Reject::ALL {
            let n = self.rejected(r);
            if n > 0 {
                write!(f, "; {r} {n}")?;
            }
        }
        Ok(())
    }
}

/// Longest line of the line-framer target: short enough that duplicated
/// ranges make some lines too long.
const FUZZ_LINE_BYTES: usize = 160;
/// Buffer of the PD0-framer target (the project's largest ensemble).
const FUZZ_ENSEMBLE_BYTES: usize = cpt_protocol::interface::MAX_ENSEMBLE_BYTES;
/// Valid frames generated per run.
const CORPUS_SIZE: usize = 96;
/// Most mutations stacked on one input.
const MAX_MUTATIONS: u64 = 3;
/// One input in this many is left unmutated.
const VALID_ONE_IN: u64 = 8;
/// Longest pure-noise input, bytes.
const MAX_NOISE_BYTES: u64 = 400;
/// Cells of a generated ensemble, most of the time (sometimes the maximum).
const TYPICAL_CELLS: u64 = 40;

/// SplitMix64: small, fast and fully determined by its seed.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, n)` (0 when `n` is 0).
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            0
        } else {
            self.next_u64() % n
        }
    }

    /// Uniform in `[lo, hi)`.
    pub fn range_f64(&mut self, lo: f64, hi: f64) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }

    /// True with probability 1/n.
    pub fn one_in(&mut self, n: u64) -> bool {
        self.below(n) == 0
    }

    fn index(&mut self, len: usize) -> usize {
        self.below(len as u64) as usize
    }

    fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }
}

/// Run `inputs` inputs against `target`.
pub fn run(target: Target, inputs: u64, seed: u64) -> Report {
    let mut rng = Rng::new(seed ^ (target as u64).wrapping_mul(0xA076_1D64_78BD_642F));
    let corpus: Vec<Vec<u8>> = (0..CORPUS_SIZE)
        .map(|_| seed_frame(target, &mut rng))
        .collect();
    run_corpus(
        target.name(),
        target,
        &corpus,
        inputs,
        &mut rng,
        |input, splits| exercise(target, input, splits),
    )
}

/// Fuzz a parser of NMEA-framed sentences (`$...*hh`) outside this crate
/// (the front seat's, say): `frame` writes one valid sentence from random
/// values, `parse` is the parser. The mutations are those of the NMEA
/// target, checksum repairs included.
pub fn run_nmea_framed(
    name: &'static str,
    inputs: u64,
    seed: u64,
    mut frame: impl FnMut(&mut Rng) -> Vec<u8>,
    parse: impl Fn(&[u8]) -> Result<(), Reject>,
) -> Report {
    let mut rng = Rng::new(seed ^ 0x005E_ED0F_F00D);
    let corpus: Vec<Vec<u8>> = (0..CORPUS_SIZE).map(|_| frame(&mut rng)).collect();
    run_corpus(name, Target::Nmea, &corpus, inputs, &mut rng, |input, _| {
        parse(input)
    })
}

fn run_corpus(
    name: &'static str,
    mutation: Target,
    corpus: &[Vec<u8>],
    inputs: u64,
    rng: &mut Rng,
    exercise: impl Fn(&[u8], [usize; 2]) -> Result<(), Reject>,
) -> Report {
    let mut report = Report {
        target: name,
        inputs: 0,
        accepted: 0,
        rejected: [0; Reject::ALL.len()],
        panics: 0,
    };
    for _ in 0..inputs {
        let base = corpus
            .get(rng.index(corpus.len()))
            .cloned()
            .unwrap_or_default();
        let input = mutate(mutation, base, rng);
        let splits = [rng.index(input.len() + 1), rng.index(input.len() + 1)];
        let outcome = catch_unwind(AssertUnwindSafe(|| exercise(&input, splits)));
        report.inputs += 1;
        match outcome {
            Ok(Ok(())) => report.accepted += 1,
            Ok(Err(r)) => {
                if let Some(n) = report.rejected.get_mut(r as usize) {
                    *n += 1;
                }
            }
            Err(_) => report.panics += 1,
        }
    }
    report
}

/// One input through the target: its single outcome.
fn exercise(target: Target, input: &[u8], splits: [usize; 2]) -> Result<(), Reject> {
    let r = |e: crate::ParseError| e.reject;
    match target {
        Target::Nmea => nmea::parse(input).map(drop).map_err(r),
        Target::Eco => eco::parse(input).map(drop).map_err(r),
        Target::Pd6 => pd6::parse(input).map(drop).map_err(r),
        Target::Pd0 => pd0::parse(input).map(drop).map_err(r),
        Target::LineFramer => {
            let mut f = LineFramer::<FUZZ_LINE_BYTES>::new();
            let mut first: Option<Result<(), Reject>> = None;
            let mut take = |line: Result<&[u8], Reject>| {
                let outcome = line.and_then(|l| parse_text_line(l).map_err(r));
                match (&first, outcome) {
                    (None, o) | (Some(Ok(())), o @ Err(_)) => first = Some(o),
                    _ => {}
                }
            };
            for part in split3(input, splits) {
                f.push(part, &mut take);
            }
            f.push(b"\n", &mut take);
            first.unwrap_or(Err(Reject::Format))
        }
        Target::Pd0Framer => {
            let mut f = Pd0Framer::<FUZZ_ENSEMBLE_BYTES>::new();
            let mut first: Option<Result<(), Reject>> = None;
            let mut take = |frame: Result<&[u8], Reject>| {
                let outcome = frame.and_then(|e| pd0::parse(e).map(drop).map_err(r));
                match (&first, outcome) {
                    (None, o) | (Some(Ok(())), o @ Err(_)) => first = Some(o),
                    _ => {}
                }
            };
            for part in split3(input, splits) {
                f.push(part, &mut take);
            }
            let waiting = f.pending() > 0;
            first.unwrap_or(Err(if waiting {
                Reject::Length
            } else {
                Reject::Format
            }))
        }
    }
}

/// A text line by its first byte: `$`/`!` NMEA, `:` PD6, else ECO.
fn parse_text_line(line: &[u8]) -> Result<(), crate::ParseError> {
    let first = line.iter().find(|&&b| b != b' ').copied();
    match first {
        Some(b'$' | b'!') => nmea::parse(line).map(drop),
        Some(b':') => pd6::parse(line).map(drop),
        _ => eco::parse(line).map(drop),
    }
}

fn split3(input: &[u8], splits: [usize; 2]) -> [&[u8]; 3] {
    let a = splits[0].min(splits[1]).min(input.len());
    let b = splits[0].max(splits[1]).min(input.len());
    let (head, rest) = input.split_at(a);
    let (mid, tail) = rest.split_at(b - a);
    [head, mid, tail]
}

fn line(buf: &LineBuf) -> Vec<u8> {
    buf.as_bytes().to_vec()
}

fn random_time(rng: &mut Rng) -> TimeOfDay {
    let ms = rng.below(crate::DAY_NS / 1_000_000);
    TimeOfDay::from_ns(ms * 1_000_000).unwrap_or(TimeOfDay::MIDNIGHT)
}

fn random_date(rng: &mut Rng) -> Date {
    let year = 2000 + rng.below(79) as u16;
    let month = 1 + rng.below(12) as u8;
    let day = 1 + rng.below(28) as u8;
    Date::new(year, month, day).unwrap_or(Date {
        year: 2000,
        month: 1,
        day: 1,
    })
}

fn maybe<T>(rng: &mut Rng, v: impl FnOnce(&mut Rng) -> T) -> Option<T> {
    if rng.one_in(4) {
        None
    } else {
        Some(v(rng))
    }
}

fn nmea_frame(rng: &mut Rng) -> Vec<u8> {
    const TALKERS: [[u8; 2]; 5] = [*b"GP", *b"GN", *b"IN", *b"HE", *b"GL"];
    let fmt = nmea::NmeaFormat {
        talker: TALKERS[rng.index(TALKERS.len())],
        minute_decimals: rng.below(8) as u8,
        time_decimals: rng.below(4) as u8,
        decimals: 1 + rng.below(3) as u8,
    };
    let lat = rng.range_f64(-89.9, 89.9);
    let lon = rng.range_f64(-179.9, 179.9);
    let sentence = match rng.below(4) {
        0 => nmea::Sentence::Gga(nmea::Gga {
            time: random_time(rng),
            lat_deg: lat,
            lon_deg: lon,
            quality: nmea::FixQuality::ALL[1 + rng.index(8)],
            satellites: maybe(rng, |rng| rng.below(25) as u8),
            hdop: maybe(rng, |rng| rng.range_f64(0.5, 5.0)),
            altitude_m: maybe(rng, |rng| rng.range_f64(-50.0, 500.0)),
            geoid_separation_m: maybe(rng, |rng| rng.range_f64(-100.0, 100.0)),
            dgps_age_s: maybe(rng, |rng| rng.range_f64(0.0, 30.0)).filter(|_| rng.one_in(2)),
            dgps_station: maybe(rng, |rng| rng.below(1024) as u16).filter(|_| rng.one_in(2)),
        }),
        1 => nmea::Sentence::Rmc(nmea::Rmc {
            time: random_time(rng),
            date: random_date(rng),
            lat_deg: lat,
            lon_deg: lon,
            speed_knots: maybe(rng, |rng| rng.range_f64(0.0, 12.0)),
            course_deg: maybe(rng, |rng| rng.range_f64(0.0, 359.0)),
            variation_deg: maybe(rng, |rng| rng.range_f64(-30.0, 30.0)),
            mode: maybe(rng, |_| nmea::FaaMode::Autonomous),
        }),
        2 => nmea::Sentence::Hdt(nmea::Hdt {
            heading_deg: rng.range_f64(0.0, 359.0),
        }),
        _ => nmea::Sentence::Hdg(nmea::Hdg {
            sensor_deg: rng.range_f64(0.0, 359.0),
            deviation_deg: maybe(rng, |rng| rng.range_f64(-5.0, 5.0)),
            variation_deg: maybe(rng, |rng| rng.range_f64(-30.0, 30.0)),
        }),
    };
    let mut buf = LineBuf::new();
    match nmea::write_sentence(&sentence, &fmt, &mut buf) {
        Ok(_) => line(&buf),
        Err(_) => b"$GPHDT,1.0,T*0C\r\n".to_vec(),
    }
}

fn eco_frame(rng: &mut Rng) -> Vec<u8> {
    const WAVELENGTHS: [u16; 5] = [695, 700, 460, 580, 595];
    let n = 1 + rng.below(3) as u8;
    let mut channels = [(0u16, 0u32); 3];
    for c in channels.iter_mut().take(usize::from(n)) {
        *c = (
            WAVELENGTHS[rng.index(WAVELENGTHS.len())],
            rng.below(u64::from(eco::MAX_COUNTS_12BIT) + 1) as u32,
        );
    }
    let clock = !rng.one_in(8);
    let e = eco::EcoLine {
        date: clock.then(|| random_date(rng)),
        time: clock.then(|| random_time(rng)),
        channels,
        n,
        extra: maybe(rng, |rng| 400 + rng.below(200) as u32),
    };
    let mut buf = LineBuf::new();
    match eco::write_eco(&e, &mut buf) {
        Ok(_) => line(&buf),
        Err(_) => b"01/01/24\t00:00:00\t695\t100\t500\r\n".to_vec(),
    }
}

fn velocity_mm_s(rng: &mut Rng) -> Option<f64> {
    if rng.one_in(10) {
        None
    } else {
        Some((rng.below(6001) as f64 - 3000.0) / 1000.0)
    }
}

fn pd6_frame(rng: &mut Rng) -> Vec<u8> {
    let p = match rng.below(5) {
        0 => pd6::Pd6::Attitude(pd6::Attitude {
            pitch_deg: rng.range_f64(-20.0, 20.0),
            roll_deg: rng.range_f64(-20.0, 20.0),
            heading_deg: rng.range_f64(0.0, 359.0),
        }),
        1 => pd6::Pd6::TimeScaling(pd6::TimeScaling {
            date: random_date(rng),
            time: random_time(rng),
            salinity_ppt: rng.range_f64(0.0, 40.0),
            temperature_c: rng.range_f64(-2.0, 30.0),
            depth_m: rng.range_f64(0.0, 300.0),
            sound_speed_m_s: rng.range_f64(1450.0, 1550.0),
            bit: rng.below(3) as u16,
        }),
        2 => pd6::Pd6::PressureRange(pd6::PressureRange {
            pressure_kpa: rng.range_f64(100.0, 3000.0),
            beam_range: [0.0; 4].map(|_: f64| rng.range_f64(0.0, 100.0)),
        }),
        3 => {
            let reference = pd6::Reference::ALL[rng.index(2)];
            let axes = pd6::Axes::ALL[rng.index(3)];
            pd6::Pd6::Velocity(pd6::Velocity {
                reference,
                axes,
                v_m_s: [velocity_mm_s(rng), velocity_mm_s(rng), velocity_mm_s(rng)],
                error_m_s: if axes == pd6::Axes::Instrument {
                    velocity_mm_s(rng)
                } else {
                    None
                },
            })
        }
        _ => pd6::Pd6::Distance(pd6::Distance {
            reference: pd6::Reference::ALL[rng.index(2)],
            east_m: rng.range_f64(-1e4, 1e4),
            north_m: rng.range_f64(-1e4, 1e4),
            up_m: rng.range_f64(-10.0, 10.0),
            range_m: rng.range_f64(0.0, 100.0),
            since_good_s: rng.range_f64(0.0, 10.0),
        }),
    };
    let mut buf = LineBuf::new();
    match pd6::write_pd6(&p, &mut buf) {
        Ok(_) => line(&buf),
        Err(_) => b":SA, +0.00, +0.00,  0.00\r\n".to_vec(),
    }
}

fn pd0_frame(rng: &mut Rng) -> Vec<u8> {
    let n_cells = if rng.one_in(16) {
        pd0::MAX_CELLS as u8
    } else {
        1 + rng.below(TYPICAL_CELLS) as u8
    };
    let mut velocity_mm_s = [[pd0::BAD_VELOCITY; pd0::BEAMS]; pd0::MAX_CELLS];
    for cell in velocity_mm_s.iter_mut().take(usize::from(n_cells)) {
        for v in cell.iter_mut() {
            *v = if rng.one_in(12) {
                pd0::BAD_VELOCITY
            } else {
                rng.below(4001) as i16 - 2000
            };
        }
    }
    // Keep the profile valid: cell 1 beam 1 good.
    if let Some(v) = velocity_mm_s.first_mut().and_then(|c| c.first_mut()) {
        *v = 1;
    }
    let bottom = !rng.one_in(4);
    let e = pd0::Ensemble {
        fixed: pd0::FixedLeader {
            firmware_version: 50,
            firmware_revision: 40,
            system_config: 0x4A4A,
            n_beams: 4,
            pings_per_ensemble: 1,
            cell_length_cm: 50 + rng.below(400) as u16,
            blank_cm: 176,
            ex: 0b0000_0111 | ((rng.below(4) as u8) << 3),
            bin1_distance_cm: 100 + rng.below(500) as u16,
            serial_number: Some(rng.below(100_000) as u32),
            beam_angle_deg: Some(20),
        },
        variable: pd0::VariableLeader {
            ensemble_number: rng.below(1 << 24) as u32,
            rtc: pd0::Rtc {
                date: random_date(rng),
                time: TimeOfDay::from_ns(rng.below(8_640_000) * 10_000_000)
                    .unwrap_or(TimeOfDay::MIDNIGHT),
            },
            bit_result: 0,
            sound_speed_m_s: 1500,
            transducer_depth_m: rng.below(3000) as f64 / 10.0,
            heading_deg: rng.below(36_000) as f64 / 100.0,
            pitch_deg: (rng.below(4000) as f64 - 2000.0) / 100.0,
            roll_deg: (rng.below(4000) as f64 - 2000.0) / 100.0,
            salinity_ppt: 35,
            temperature_c: (rng.below(3000) as f64) / 100.0,
            pressure_dapa: Some(rng.below(1_000_000) as u32),
        },
        n_cells,
        velocity_mm_s,
        bottom_mm_s: bottom.then(|| [0; pd0::BEAMS].map(|_: i16| rng.below(4001) as i16 - 2000)),
        bottom_range_cm: bottom.then(|| [0; pd0::BEAMS].map(|_: u32| rng.below(20_000) as u32)),
    };
    let mut out = vec![0u8; pd0::ensemble_bytes(pd0::MAX_CELLS, true)];
    match pd0::write_ensemble(&e, &mut out) {
        Ok(n) => {
            out.truncate(n);
            out
        }
        Err(_) => Vec::new(),
    }
}

fn seed_frame(target: Target, rng: &mut Rng) -> Vec<u8> {
    match target {
        Target::Nmea => nmea_frame(rng),
        Target::Eco => eco_frame(rng),
        Target::Pd6 => pd6_frame(rng),
        Target::Pd0 => pd0_frame(rng),
        Target::LineFramer => {
            let mut s = Vec::new();
            for _ in 0..1 + rng.below(4) {
                let l = match rng.below(3) {
                    0 => nmea_frame(rng),
                    1 => eco_frame(rng),
                    _ => pd6_frame(rng),
                };
                s.extend_from_slice(&l);
            }
            s
        }
        Target::Pd0Framer => {
            let mut s = Vec::new();
            for _ in 0..1 + rng.below(3) {
                s.extend_from_slice(&pd0_frame(rng));
            }
            s
        }
    }
}

/// Bytes worth trying in a text field or a structural byte.
const INTERESTING_BYTES: [u8; 16] = [
    0, 0xFF, 0x7F, 0x80, b',', b'*', b'$', b'-', b'.', b'\n', b'\r', b'\t', b' ', b':', b'V', b'9',
];

/// Tokens worth trying as a whole text field.
const TOKENS: [&[u8]; 22] = [
    b"",
    b"-",
    b".",
    b"0",
    b"-0",
    b"+1",
    b"999999999999",
    b"4294967296",
    b"-32768",
    b"32768",
    b"1e5",
    b"nan",
    b"inf",
    b"A",
    b"V",
    b"N",
    b"W",
    b"99/99/99",
    b"13/45/99",
    b"25:61:61",
    b"5960.0000",
    b"\xc3\xa9",
];

fn mutate(target: Target, mut b: Vec<u8>, rng: &mut Rng) -> Vec<u8> {
    if rng.one_in(VALID_ONE_IN) {
        return b;
    }
    for _ in 0..1 + rng.below(MAX_MUTATIONS) {
        match rng.below(7) {
            0 => {
                for _ in 0..1 + rng.below(8) {
                    if !b.is_empty() {
                        let i = rng.index(b.len());
                        if let Some(x) = b.get_mut(i) {
                            *x ^= 1 << rng.below(8);
                        }
                    }
                }
            }
            1 => {
                for _ in 0..1 + rng.below(4) {
                    if !b.is_empty() {
                        let i = rng.index(b.len());
                        let v = if rng.one_in(2) {
                            INTERESTING_BYTES[rng.index(INTERESTING_BYTES.len())]
                        } else {
                            rng.byte()
                        };
                        if let Some(x) = b.get_mut(i) {
                            *x = v;
                        }
                    }
                }
            }
            2 => {
                let n = rng.index(b.len() + 1);
                b.truncate(n);
            }
            3 => {
                if !b.is_empty() {
                    let start = rng.index(b.len());
                    let end = start + 1 + rng.index(b.len() - start);
                    let piece: Vec<u8> = b.get(start..end).unwrap_or(&[]).to_vec();
                    let at = rng.index(b.len() + 1);
                    b.splice(at..at, piece);
                }
            }
            4 => {
                let at = rng.index(b.len() + 1);
                let piece: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.byte()).collect();
                b.splice(at..at, piece);
            }
            5 => {
                let n = rng.below(MAX_NOISE_BYTES + 1);
                b = (0..n).map(|_| rng.byte()).collect();
            }
            _ => field_edit(target, &mut b, rng),
        }
    }
    // Half the time, repair the checksum so the damage reaches the fields.
    if rng.one_in(2) {
        match target {
            Target::Nmea | Target::LineFramer => fix_nmea_checksums(&mut b),
            Target::Pd0 | Target::Pd0Framer => fix_pd0_checksum(&mut b),
            Target::Eco | Target::Pd6 => {}
        }
    }
    b
}

/// Replace one field of a text frame, or one structural value of a PD0
/// ensemble, and repair the checksum.
fn field_edit(target: Target, b: &mut Vec<u8>, rng: &mut Rng) {
    match target {
        Target::Pd0 | Target::Pd0Framer => {
            if b.len() < 8 {
                return;
            }
            // Structural bytes first: the data type count, the offsets, the
            // fixed leader's cell count, then anywhere.
            let at = match rng.below(4) {
                0 => 5,
                1 => 6 + 2 * rng.index(usize::from(b.get(5).copied().unwrap_or(1)).max(1)),
                2 => {
                    let fl = usize::from(u16::from_le_bytes([
                        b.get(6).copied().unwrap_or(0),
                        b.get(7).copied().unwrap_or(0),
                    ]));
                    fl + 9
                }
                _ => rng.index(b.len()),
            };
            let v = if rng.one_in(2) {
                INTERESTING_BYTES[rng.index(INTERESTING_BYTES.len())]
            } else {
                rng.byte()
            };
            if let Some(x) = b.get_mut(at) {
                *x = v;
            }
            fix_pd0_checksum(b);
        }
        _ => {
            let seps: &[u8] = b",\t ";
            let bounds: Vec<usize> = b
                .iter()
                .enumerate()
                .filter(|(_, c)| seps.contains(c) || **c == b'*')
                .map(|(i, _)| i)
                .collect();
            if bounds.is_empty() {
                return;
            }
            let k = rng.index(bounds.len());
            let start = bounds.get(k).map_or(0, |i| i + 1);
            let end = bounds.get(k + 1).copied().unwrap_or(b.len()).max(start);
            let token: Vec<u8> = if rng.one_in(3) {
                (0..1 + rng.below(12))
                    .map(|_| b"0123456789.-+"[rng.index(13)])
                    .collect()
            } else {
                TOKENS[rng.index(TOKENS.len())].to_vec()
            };
            if end <= b.len() {
                b.splice(start..end, token);
            }
            fix_nmea_checksums(b);
        }
    }
}

/// Rewrite the checksum of every `$...*HH` in the bytes.
fn fix_nmea_checksums(b: &mut [u8]) {
    let mut i = 0;
    while i < b.len() {
        if b.get(i) == Some(&b'$') {
            let star = b
                .get(i + 1..)
                .and_then(|r| r.iter().position(|&c| c == b'*' || c == b'\n'))
                .map(|p| p + i + 1);
            if let Some(s) = star.filter(|&s| b.get(s) == Some(&b'*')) {
                let sum = nmea::checksum(b.get(i + 1..s).unwrap_or(&[]));
                let hex = |n: u8| b"0123456789ABCDEF"[usize::from(n & 0xF)];
                if let Some(d) = b.get_mut(s + 1..s + 3) {
                    d.copy_from_slice(&[hex(sum >> 4), hex(sum)]);
                }
                i = s;
            }
        }
        i += 1;
    }
}

/// Rewrite the checksum where the header's byte count says it is.
fn fix_pd0_checksum(b: &mut [u8]) {
    let Some(&[lo, hi]) = b.get(2..4) else {
        return;
    };
    let count = usize::from(u16::from_le_bytes([lo, hi]));
    let Some(body) = b.get(..count) else {
        return;
    };
    let sum = pd0::checksum(body);
    if let Some(d) = b.get_mut(count..count + 2) {
        d.copy_from_slice(&sum.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_is_deterministic_and_spread() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<u64> = (0..100).map(|_| a.next_u64()).collect();
        let ys: Vec<u64> = (0..100).map(|_| b.next_u64()).collect();
        assert_eq!(xs, ys);
        let mut r = Rng::new(1);
        let mut seen = [0u32; 10];
        for _ in 0..10_000 {
            seen[r.below(10) as usize] += 1;
        }
        assert!(seen.iter().all(|&n| (800..1200).contains(&n)), "{seen:?}");
    }

    #[test]
    fn every_corpus_frame_is_accepted() {
        let mut rng = Rng::new(3);
        for t in Target::ALL {
            for _ in 0..200 {
                let f = seed_frame(t, &mut rng);
                assert_eq!(
                    exercise(t, &f, [0, f.len()]),
                    Ok(()),
                    "{t}: {}",
                    f.escape_ascii()
                );
            }
        }
    }

    #[test]
    fn a_run_is_reproducible() {
        assert_eq!(run(Target::Nmea, 500, 42), run(Target::Nmea, 500, 42));
        assert_ne!(run(Target::Nmea, 500, 42), run(Target::Nmea, 500, 43));
    }
}
