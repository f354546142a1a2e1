//! The Bluefin SPI parsers under the drivers' fuzz harness
//! ([`cpt_drivers::fuzz::run_nmea_framed`]): valid sentences of both
//! directions, written by [`crate::spi`]'s own writers from random values,
//! then mutated; each input parsed by [`spi::parse_bf`] or
//! [`spi::parse_bp`] by its talker.

use cpt_drivers::fuzz::{run_nmea_framed, Report, Rng};
use cpt_drivers::text::LineBuf;
use cpt_drivers::{Reject, TimeOfDay, DAY_NS};

use crate::spi::{self, AckStatus, Nvg, Nvr, VerticalRequest};

/// The target's name in reports.
pub const TARGET: &str = "bluefin_spi";

fn time(rng: &mut Rng) -> TimeOfDay {
    TimeOfDay::from_ns(rng.below(DAY_NS / 1_000_000) * 1_000_000).unwrap_or(TimeOfDay::MIDNIGHT)
}

/// One valid sentence of either direction.
fn sentence(rng: &mut Rng) -> Vec<u8> {
    let mut l = LineBuf::new();
    let t = time(rng);
    let _ = match rng.below(10) {
        0 | 1 => spi::write_nvg(
            &mut l,
            &Nvg {
                time: t,
                lat_deg: rng.range_f64(-89.0, 89.0),
                lon_deg: rng.range_f64(-179.0, 179.0),
                quality: rng.below(2) as u32,
                altitude_m: rng.one_in(4).then(|| rng.range_f64(0.0, 100.0)),
                depth_m: rng.range_f64(0.0, 300.0),
                heading_deg: rng.range_f64(0.0, 360.0),
                roll_deg: rng.range_f64(-30.0, 30.0),
                pitch_deg: rng.range_f64(-30.0, 30.0),
                nav_time: time(rng),
            },
        ),
        2 => spi::write_nvr(
            &mut l,
            &Nvr {
                time: t,
                east_mps: rng.range_f64(-3.0, 3.0),
                north_mps: rng.range_f64(-3.0, 3.0),
                down_mps: rng.range_f64(-1.0, 1.0),
            },
        ),
        3 => spi::write_ctl(&mut l, t, rng.one_in(2)),
        4 => spi::write_ack(
            &mut l,
            t,
            *b"RMB",
            Some(time(rng)),
            [AckStatus::Ok, AckStatus::Failed, AckStatus::Pending][rng.below(3) as usize],
        ),
        5 => spi::write_sht(&mut l, t),
        6 => spi::write_sts(&mut l, t, rng.one_in(2), "cpt driving"),
        7 => spi::write_rmb(
            &mut l,
            t,
            rng.range_f64(0.0, 360.0),
            if rng.one_in(2) {
                VerticalRequest::Depth(rng.range_f64(0.0, 100.0))
            } else {
                VerticalRequest::Altitude(rng.range_f64(1.0, 10.0))
            },
            rng.range_f64(0.0, 2.5),
        ),
        8 => spi::write_abt(&mut l, t, "nav_stale"),
        _ => spi::write_log(&mut l, "ALL", rng.one_in(2)),
    };
    l.as_bytes().to_vec()
}

/// One input through the parser its talker names (a `BF` sentence is the
/// payload's input, a `BP` one the emulated front seat's).
fn parse(input: &[u8]) -> Result<(), Reject> {
    let r = |e: cpt_drivers::ParseError| e.reject;
    if input.get(1..3) == Some(b"BP") {
        spi::parse_bp(input).map(drop).map_err(r)
    } else {
        spi::parse_bf(input).map(drop).map_err(r)
    }
}

/// Run `inputs` mutated sentences.
pub fn run(inputs: u64, seed: u64) -> Report {
    run_nmea_framed(TARGET, inputs, seed, sentence, parse)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spi_parsers_survive_mutation_and_count_every_rejection() {
        let r = run(20_000, 0x00C0_FFEE);
        assert_eq!(r.panics, 0, "{r}");
        assert_eq!(r.accepted + r.total_rejected(), 20_000, "{r}");
        assert!(r.accepted >= 1_000, "the valid share is accepted: {r}");
        for reason in [Reject::Checksum, Reject::Format, Reject::BadField] {
            assert!(r.rejected(reason) > 0, "no {reason}: {r}");
        }
    }
}
