//! The vehicle's byte interfaces as the simulator emulates them (pure): a
//! Bluefin Huxley front seat ([`Huxley`]: `$BFNVG`/`$BFNVR` navigation,
//! control granted after the payload's first good heartbeat, `$BPRMB`
//! obeyed, `$BPABT` latched), the fluorometer's ECO lines and the ADCP's
//! PD0 ensembles, each with its format's quantisation: 1 ms time stamps,
//! 0.01° heading and 1e-6 minutes of arc in `$BFNVG`, whole counts from the
//! fluorometer, mm/s from the ADCP.
//!
//! `cpt-sim --interface bytes` writes these bytes to a TCP socket, a pty
//! and UDP datagrams; the lockstep simulation (`cpt sim --interface
//! bytes`) hands them straight to the same decoders the daemons run. Both
//! take the vehicle's command from [`Emulator::steer`].

use cpt_backseat::huxley::{sim_tod, Helm, Huxley};
use cpt_backseat::spi::{Nvg, Nvr};
use cpt_backseat::Outbox;
use cpt_drivers::eco::EcoLine;
use cpt_drivers::pd0;
use cpt_drivers::text::LineBuf;
use cpt_protocol::geo::LocalFrame;
use cpt_protocol::interface::{FlowPort, FluorometerPort};
use cpt_protocol::{Command, Nanos};

use crate::instruments::{FlowReading, FluorometerReading, HeadingReading, NavFix};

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

/// The date the emulated instruments' clocks show at simulated time 0.
pub const SIM_DATE: cpt_drivers::Date = match cpt_drivers::Date::new(2026, 1, 1) {
    Some(d) => d,
    None => panic!("a valid date"),
};

/// The front seat and the instruments, as bytes.
pub struct Emulator {
    pub huxley: Huxley,
    /// The front seat's sentences not yet sent to the payload.
    pub out: Outbox,
    frame: LocalFrame,
    scale_factor: f64,
    dark_counts: f64,
    first_cell: u16,
    last_cell: u16,
    ensemble_no: u32,
    heading_deg: f64,
}

/// The vehicle's command from its front seat.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steer {
    pub command: Command,
    /// The front seat flies its own behaviour (the payload has no control).
    pub front_seat_in_control: bool,
    pub aborted: bool,
}

impl Emulator {
    pub fn new(frame: LocalFrame, fluorometer: &FluorometerPort, flow: &FlowPort) -> Emulator {
        Emulator {
            huxley: Huxley::new(PAYLOAD_TIMEOUT),
            out: Outbox::default(),
            frame,
            scale_factor: fluorometer.scale_factor,
            dark_counts: fluorometer.dark_counts,
            first_cell: flow.first_cell,
            last_cell: flow.last_cell,
            ensemble_no: 0,
            heading_deg: 0.0,
        }
    }

    /// One line from the payload (the front seat's answer goes to `out`).
    pub fn on_payload_line(&mut self, line: &[u8], t: Nanos) {
        let _ = self.huxley.on_line(line, t, sim_tod(t), &mut self.out);
    }

    /// The front seat's own step (control given or taken back).
    pub fn step(&mut self, t: Nanos) {
        self.huxley.step(t, sim_tod(t), &mut self.out);
    }

    /// The compass: `$BFNVG` carries the newest heading.
    pub fn heading(&mut self, h: &HeadingReading) {
        self.heading_deg = h.heading_deg;
    }

    /// One navigation fix as `$BFNVG` + `$BFNVR` into `out` (when the
    /// payload asked for them).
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
    }

    /// One fluorometer reading as an ECO line (false: not encodable).
    pub fn eco_line(&self, f: &FluorometerReading, line: &mut LineBuf) -> bool {
        let counts = (f.concentration / self.scale_factor + self.dark_counts)
            .round()
            .clamp(0.0, f64::from(ECO_MAX_COUNTS)) as u32;
        let e = EcoLine {
            date: None,
            time: Some(sim_tod(f.t)),
            channels: [(DYE_WAVELENGTH_NM, counts), (0, 0), (0, 0)],
            n: 1,
            extra: Some(THERMISTOR_COUNTS),
        };
        line.clear();
        cpt_drivers::eco::write_eco(&e, line).is_ok()
    }

    /// One ADCP ensemble: earth-coordinate water-profile cells (water
    /// relative to the ADCP) and bottom track (the bottom relative to the
    /// ADCP), so water-profile minus bottom track is the current. Its
    /// length in `buf`, if it fits.
    pub fn ensemble(
        &mut self,
        f: &FlowReading,
        ground_e: f64,
        ground_n: f64,
        buf: &mut [u8],
    ) -> Option<usize> {
        self.ensemble_no = self.ensemble_no.wrapping_add(1);
        let wp = [f.east_mps - ground_e, f.north_mps - ground_n];
        let bt = [-ground_e, -ground_n];
        let cells = self.last_cell.max(self.first_cell);
        let e = earth_ensemble(self.ensemble_no, f.t, self.heading_deg, cells, wp, bt);
        pd0::write_ensemble(&e, buf).ok()
    }

    pub fn helm(&self) -> Helm {
        self.huxley.helm()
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

/// The date the emulated instruments' clocks show at simulated time `t`
/// (the day turns at midnight, 12 h of mission after the start).
pub fn sim_date(t: Nanos) -> cpt_drivers::Date {
    let days = cpt_backseat::huxley::SIM_UTC_START.saturating_add(t).0 / cpt_drivers::DAY_NS;
    cpt_drivers::Date::from_days_since_unix_epoch(SIM_DATE.days_since_unix_epoch() + days as i64)
        .unwrap_or(SIM_DATE)
}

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
                date: sim_date(t),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_instruments_date_turns_at_midnight() {
        let h = |x: u64| Nanos::from_secs(x * 3600);
        assert_eq!(sim_date(Nanos::ZERO), SIM_DATE);
        assert_eq!(sim_date(h(12).saturating_sub(Nanos(1))), SIM_DATE);
        assert_eq!(sim_date(h(12)), cpt_drivers::Date::new(2026, 1, 2).unwrap());
        assert_eq!(
            sim_date(h(12 + 24 * 31)),
            cpt_drivers::Date::new(2026, 2, 2).unwrap()
        );
    }
}
