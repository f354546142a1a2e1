//! An emulated Bluefin Huxley front seat, for the simulator's byte-level
//! HIL: it reads the payload's `$BP…` sentences, acknowledges each one
//! (once `$BPLOG,ACK,ON` asked for it), streams `$BFNVG`/`$BFNVR` once the
//! payload asked for them, grants control with `$BFCTL,…,1` after the
//! payload's first good heartbeat, and takes it back (`$BFCTL,…,0`) when
//! the heartbeat stops for [`Huxley::payload_timeout`] or reports a fault.
//! A `$BPABT` or `$BPKIL` latches the vehicle's own abort.
//!
//! What the vehicle does follows [`Huxley::helm`]: the payload's request
//! while it has control, else the front seat's own safe behaviour.

use cpt_drivers::{ParseError, TimeOfDay};
use cpt_protocol::Nanos;

use crate::spi::{self, AckStatus, Bp, Nvg, Nvr, Rmb};
use crate::Outbox;

/// The UTC time of day at simulated time 0 (noon): the emulated front
/// seat and cpt-frontseat stamp sentences with it plus simulated time.
pub const SIM_UTC_START: Nanos = Nanos::from_secs(12 * 3600);

/// The protocol's time of day at simulated time `t` (wraps at midnight).
pub fn sim_tod(t: Nanos) -> TimeOfDay {
    TimeOfDay::from_ns(SIM_UTC_START.saturating_add(t).0 % cpt_drivers::DAY_NS)
        .unwrap_or(TimeOfDay::MIDNIGHT)
}

/// Who steers the emulated vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Helm {
    /// The payload's newest `$BPRMB` (heading deg, speed m/s, and the
    /// altitude above the bed when it asked for one; a depth or pitch
    /// request leaves the emulated vehicle at its own altitude).
    Payload {
        heading_deg: f64,
        speed_mps: f64,
        altitude_m: Option<f64>,
    },
    /// The payload asked for the stop form (zero rudder, pitch, RPM).
    Stop,
    /// The front seat's own behaviour: the payload has no control (not
    /// yet granted, or taken back).
    FrontSeat,
    /// The payload aborted the mission.
    Aborted,
}

pub struct Huxley {
    /// Payload heartbeat silence after which control is taken back.
    pub payload_timeout: Nanos,
    acks: bool,
    streaming: bool,
    granted: bool,
    aborted: bool,
    last_ok_heartbeat: Option<Nanos>,
    rmb: Option<Rmb>,
    /// `$BPRMB` requests taken while the payload had control.
    pub requests_taken: u64,
    pub lines_rejected: u64,
    pub revocations: u64,
}

impl Huxley {
    pub fn new(payload_timeout: Nanos) -> Huxley {
        Huxley {
            payload_timeout,
            acks: false,
            streaming: false,
            granted: false,
            aborted: false,
            last_ok_heartbeat: None,
            rmb: None,
            requests_taken: 0,
            lines_rejected: 0,
            revocations: 0,
        }
    }

    /// A new payload connection: the session starts over (an abort stays).
    pub fn on_connect(&mut self) {
        self.acks = false;
        self.streaming = false;
        self.granted = false;
        self.last_ok_heartbeat = None;
        self.rmb = None;
    }

    pub fn on_disconnect(&mut self) {
        self.on_connect();
    }

    /// One line from the payload; the acknowledgement goes to `out`.
    pub fn on_line(
        &mut self,
        line: &[u8],
        now: Nanos,
        tod: TimeOfDay,
        out: &mut Outbox,
    ) -> Result<Bp, ParseError> {
        let bp = match spi::parse_bp(line) {
            Ok(b) => b,
            Err(e) => {
                self.lines_rejected += 1;
                return Err(e);
            }
        };
        let (id, of_time) = match bp {
            Bp::Log { id, all, on } => {
                if &id == b"ACK" {
                    self.acks = on;
                } else if all || matches!(&id, b"NVG" | b"NVR") {
                    self.streaming = on;
                }
                (*b"LOG", None)
            }
            Bp::Sts { time, ok } => {
                if ok {
                    self.last_ok_heartbeat = Some(now);
                } else {
                    self.last_ok_heartbeat = None;
                }
                (*b"STS", Some(time))
            }
            Bp::Rmb(r) => {
                if self.granted {
                    self.rmb = Some(r);
                    self.requests_taken += 1;
                }
                (*b"RMB", Some(r.time))
            }
            Bp::Abt { time, .. } => {
                self.aborted = true;
                (*b"ABT", Some(time))
            }
            Bp::Kil { time } => {
                self.aborted = true;
                (*b"KIL", Some(time))
            }
            Bp::Rce { time } => {
                self.rmb = None;
                (*b"RCE", Some(time))
            }
        };
        if self.acks {
            let status = if id == *b"RMB" && !self.granted {
                AckStatus::Failed
            } else {
                AckStatus::Ok
            };
            if let Some(l) = out.push_line() {
                if spi::write_ack(l, tod, id, of_time, status).is_err() {
                    out.undo();
                }
            }
        }
        Ok(bp)
    }

    /// Control: granted after a good heartbeat, taken back when it stops.
    pub fn step(&mut self, now: Nanos, tod: TimeOfDay, out: &mut Outbox) {
        let alive = self
            .last_ok_heartbeat
            .is_some_and(|t| now.saturating_sub(t) <= self.payload_timeout);
        let want = alive && !self.aborted && self.streaming;
        if want != self.granted {
            self.granted = want;
            if !want {
                self.revocations += 1;
                self.rmb = None;
            }
            if let Some(l) = out.push_line() {
                if spi::write_ctl(l, tod, want).is_err() {
                    out.undo();
                }
            }
        }
    }

    /// The navigation sentences of one fix, when the payload asked for them.
    pub fn nav(&self, nvg: &Nvg, nvr: &Nvr, out: &mut Outbox) {
        if !self.streaming {
            return;
        }
        if let Some(l) = out.push_line() {
            if spi::write_nvg(l, nvg).is_err() {
                out.undo();
            }
        }
        if let Some(l) = out.push_line() {
            if spi::write_nvr(l, nvr).is_err() {
                out.undo();
            }
        }
    }

    pub fn helm(&self) -> Helm {
        if self.aborted {
            return Helm::Aborted;
        }
        match (self.granted, self.rmb) {
            (true, Some(r)) if r.is_stop() => Helm::Stop,
            (true, Some(r)) if !r.rudder && !r.rpm => Helm::Payload {
                heading_deg: r.horizontal,
                speed_mps: r.speed,
                altitude_m: match r.vertical {
                    spi::VerticalRequest::Altitude(a) => Some(a),
                    spi::VerticalRequest::Depth(_) | spi::VerticalRequest::Pitch(_) => None,
                },
            },
            _ => Helm::FrontSeat,
        }
    }

    pub fn granted(&self) -> bool {
        self.granted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bluefin::{Bluefin, Grant};
    use crate::{Event, FrontSeat, Mode, Request};
    use cpt_protocol::interface::Vertical;
    use cpt_protocol::Command;

    fn tod(t: Nanos) -> TimeOfDay {
        TimeOfDay::from_ns(12 * 3600 * 1_000_000_000 + t.0).unwrap()
    }

    /// The payload driver and the emulated front seat, wired back to back.
    struct Pair {
        bs: Bluefin,
        fs: Huxley,
        now: Nanos,
        to_fs: Outbox,
        to_bs: Outbox,
        events: Vec<Event>,
    }

    impl Pair {
        fn new() -> Pair {
            let mut p = Pair {
                bs: Bluefin::new(
                    Nanos::from_secs(1),
                    Vertical::Altitude { altitude_m: 2.0 },
                    Grant::Ctl,
                ),
                fs: Huxley::new(Nanos::from_secs(3)),
                now: Nanos::ZERO,
                to_fs: Outbox::default(),
                to_bs: Outbox::default(),
                events: Vec::new(),
            };
            p.fs.on_connect();
            p.bs.on_connect(p.now, tod(p.now), &mut p.to_fs);
            p
        }

        fn step(&mut self, req: &Request) {
            let t = tod(self.now);
            self.bs.step(self.now, t, req, &mut self.to_fs);
            let lines: Vec<Vec<u8>> = self.to_fs.lines().map(<[u8]>::to_vec).collect();
            self.to_fs.clear();
            for l in lines {
                self.fs.on_line(&l, self.now, t, &mut self.to_bs).unwrap();
            }
            self.fs.step(self.now, t, &mut self.to_bs);
            let lines: Vec<Vec<u8>> = self.to_bs.lines().map(<[u8]>::to_vec).collect();
            self.to_bs.clear();
            for l in lines {
                self.events.push(self.bs.on_line(&l, self.now).unwrap());
            }
            self.now = self.now.saturating_add(Nanos::from_millis(100));
        }
    }

    fn drive(c: Option<Command>) -> Request {
        Request {
            mode: Mode::Drive,
            new_command: c,
            safe_speed_mps: 0.0,
            hold_heading_deg: 0.0,
            reason: "",
        }
    }

    const CMD: Command = Command {
        heading_deg: 135.0,
        speed_mps: 1.5,
        altitude_m: None,
    };

    #[test]
    fn the_front_seat_grants_control_after_a_good_heartbeat_and_obeys_the_request() {
        let mut p = Pair::new();
        p.step(&drive(None));
        p.step(&drive(None));
        assert!(p.bs.status().in_control && p.fs.granted());
        assert!(p.events.contains(&Event::Control(true)));
        p.step(&drive(Some(CMD)));
        assert_eq!(
            p.fs.helm(),
            Helm::Payload {
                heading_deg: 135.0,
                speed_mps: 1.5,
                altitude_m: Some(2.0),
            }
        );
        let s = p.bs.status();
        assert_eq!((s.acks_refused, s.acks_missing, s.steering_sent), (0, 0, 1));
        assert!(s.acks_ok >= 4, "LOG, LOG, STS, RMB acknowledged: {s:?}");
    }

    #[test]
    fn the_planners_altitude_request_replaces_the_configured_vertical_while_it_lasts() {
        let mut p = Pair::new();
        p.step(&drive(None));
        p.step(&drive(None));
        let low = Command {
            altitude_m: Some(1.0),
            ..CMD
        };
        p.step(&drive(Some(low)));
        let payload = |altitude_m| Helm::Payload {
            heading_deg: 135.0,
            speed_mps: 1.5,
            altitude_m,
        };
        assert_eq!(p.fs.helm(), payload(Some(1.0)));
        // No request: the configured 2 m again.
        p.step(&drive(Some(CMD)));
        assert_eq!(p.fs.helm(), payload(Some(2.0)));
    }

    #[test]
    fn a_silent_payload_loses_control_and_the_vehicle_falls_back() {
        let mut p = Pair::new();
        for _ in 0..3 {
            p.step(&drive(Some(CMD)));
        }
        assert!(p.fs.granted());
        // The payload stops talking: after the timeout the front seat
        // takes control back on its own.
        let t0 = p.now;
        let mut out = Outbox::default();
        while p.now.saturating_sub(t0) <= Nanos::from_secs(4) {
            p.fs.step(p.now, tod(p.now), &mut out);
            p.now = p.now.saturating_add(Nanos::from_millis(100));
        }
        assert!(!p.fs.granted());
        assert_eq!(p.fs.helm(), Helm::FrontSeat);
        assert_eq!(p.fs.revocations, 1);
    }

    #[test]
    fn the_watchdogs_abort_becomes_the_front_seats_abort_and_stays_latched() {
        let mut p = Pair::new();
        for _ in 0..3 {
            p.step(&drive(Some(CMD)));
        }
        let abort = Request {
            mode: Mode::Abort,
            reason: "cage",
            ..drive(None)
        };
        p.step(&abort);
        assert_eq!(p.fs.helm(), Helm::Aborted);
        assert!(p.bs.status().abort_sent && p.bs.status().abort_acknowledged);
        // Commands after the abort change nothing: the latch holds.
        p.step(&drive(Some(CMD)));
        assert_eq!(p.fs.helm(), Helm::Aborted);
        assert_eq!(p.bs.status().steering_sent, 2);
    }

    #[test]
    fn the_safe_action_reports_a_fault_and_the_front_seat_takes_over() {
        let mut p = Pair::new();
        for _ in 0..3 {
            p.step(&drive(Some(CMD)));
        }
        let safe = Request {
            mode: Mode::Safe,
            ..drive(None)
        };
        p.step(&safe);
        // The stop request went out, and the fault heartbeat with it: the
        // front seat takes control back and flies its own safe behaviour.
        assert!(
            p.fs.last_ok_heartbeat.is_none(),
            "the heartbeat reports the fault"
        );
        assert_eq!(p.fs.helm(), Helm::FrontSeat);
        assert_eq!(p.fs.revocations, 1);
    }

    #[test]
    fn an_unanswering_front_seat_is_unresponsive_after_three_missing_acks() {
        let mut bs = Bluefin::new(
            Nanos::from_secs(1),
            Vertical::Depth { depth_m: 10.0 },
            Grant::Ctl,
        );
        let mut out = Outbox::default();
        bs.on_connect(Nanos::ZERO, tod(Nanos::ZERO), &mut out);
        let mut now = Nanos::ZERO;
        while now < Nanos::from_secs(8) {
            out.clear();
            bs.step(now, tod(now), &drive(None), &mut out);
            now = now.saturating_add(Nanos::from_millis(100));
        }
        assert!(bs.status().unresponsive);
        assert!(bs.status().acks_missing >= 3);
    }
}
