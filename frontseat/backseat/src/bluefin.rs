//! The Bluefin SPI driver: cpt as the payload of a Huxley front seat.
//!
//! Sequence (after goby3's driver, with its known slips avoided):
//! 1. On connect: `$BPLOG,ACK,ON` (without it no acknowledgements come),
//!    then `$BPLOG,ALL,ON`.
//! 2. `$BPSTS` every `heartbeat` of the stream clock: `1` while driving,
//!    `0` in the safe action or after an abort, with the reason as text.
//! 3. Control is the front seat's to give: `$BFCTL,…,1` (SPI 1.10 and
//!    later), or, by configuration, a `$BFMIS` whose status says
//!    `Running`, or any `$BFMSC`. `$BFCTL,…,0` takes it back.
//! 4. While in control and driving, one `$BPRMB` per command (heading,
//!    the configured depth or altitude, speed in m/s).
//! 5. Safe action: the `$BPRMB` stop form at speed 0, else heading hold at
//!    the safe speed; sent on entry and with every heartbeat.
//! 6. Abort: `$BPABT` with the cause, resent every second until the front
//!    seat acknowledges it, and the stop request; the abort is latched
//!    here too (only a new connection after an operator's reset clears it).
//! 7. Acknowledgements: `LOG`, `STS` and `ABT` are tracked; one not
//!    acknowledged within [`ACK_TIMEOUT`] counts as missing, and
//!    [`UNRESPONSIVE_AFTER`] missing in a row make the front seat
//!    unresponsive (a fault the daemon reports). Every `$BFACK` with
//!    status 0 or 1 is a refusal, counted and reported.

use cpt_drivers::{ParseError, TimeOfDay};
use cpt_protocol::interface::Vertical;
use cpt_protocol::Nanos;

use crate::spi::{self, AckStatus, Bf, Id, VerticalRequest};
use crate::{Event, FrontSeat, Mode, NavUpdate, Outbox, Request, Status};

/// An acknowledgement later than this is missing.
pub const ACK_TIMEOUT: Nanos = Nanos::from_secs(5);
/// Missing acknowledgements in a row that make the front seat unresponsive.
pub const UNRESPONSIVE_AFTER: u32 = 3;
/// Interval of `$BPABT` until acknowledged.
pub const ABORT_RESEND: Nanos = Nanos::from_secs(1);

/// How the front seat says the payload may steer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grant {
    /// `$BFCTL,…,1` / `…,0`.
    Ctl,
    /// `$BFMIS` with `Running` in its status.
    MisRunning,
    /// Any `$BFMSC`.
    Msc,
}

/// Tracked requests awaiting acknowledgement.
const PENDING: usize = 8;

#[derive(Clone, Copy, Debug)]
struct Pending {
    id: Id,
    of_time: Option<TimeOfDay>,
    sent: Nanos,
}

pub struct Bluefin {
    heartbeat: Nanos,
    vertical: VerticalRequest,
    grant: Grant,
    status: Status,
    next_heartbeat: Nanos,
    last_mode: Option<Mode>,
    abort_latched: bool,
    next_abort: Nanos,
    pending: [Option<Pending>; PENDING],
    missing_in_row: u32,
}

impl Bluefin {
    pub fn new(heartbeat: Nanos, vertical: Vertical, grant: Grant) -> Bluefin {
        Bluefin {
            heartbeat,
            vertical: match vertical {
                Vertical::Depth { depth_m } => VerticalRequest::Depth(depth_m),
                Vertical::Altitude { altitude_m } => VerticalRequest::Altitude(altitude_m),
            },
            grant,
            status: Status::default(),
            next_heartbeat: Nanos::ZERO,
            last_mode: None,
            abort_latched: false,
            next_abort: Nanos::ZERO,
            pending: [None; PENDING],
            missing_in_row: 0,
        }
    }

    fn track(&mut self, id: Id, of_time: Option<TimeOfDay>, now: Nanos) {
        let slot = self
            .pending
            .iter()
            .position(Option::is_none)
            .unwrap_or_else(|| {
                // Full: the oldest is given up as missing.
                self.status.acks_missing += 1;
                self.oldest_pending()
            });
        self.pending[slot] = Some(Pending {
            id,
            of_time,
            sent: now,
        });
    }

    fn oldest_pending(&self) -> usize {
        let mut best = 0;
        for (i, p) in self.pending.iter().enumerate() {
            if let (Some(p), Some(b)) = (p, &self.pending[best]) {
                if p.sent < b.sent {
                    best = i;
                }
            }
        }
        best
    }

    fn send(
        &mut self,
        out: &mut Outbox,
        write: impl FnOnce(&mut cpt_drivers::text::LineBuf) -> Result<(), cpt_drivers::EncodeError>,
    ) -> bool {
        let Some(line) = out.push_line() else {
            return false;
        };
        if write(line).is_err() {
            out.undo();
            return false;
        }
        true
    }

    fn steer_safe(&mut self, tod: TimeOfDay, req: &Request, out: &mut Outbox) {
        let v = self.vertical;
        if req.safe_speed_mps <= 0.0 {
            self.send(out, |l| spi::write_rmb_stop(l, tod));
        } else {
            self.send(out, |l| {
                spi::write_rmb(l, tod, req.hold_heading_deg, v, req.safe_speed_mps)
            });
        }
    }
}

impl FrontSeat for Bluefin {
    fn on_connect(&mut self, now: Nanos, _tod: TimeOfDay, out: &mut Outbox) {
        let abort_sent = self.status.abort_sent;
        let keep = Status {
            acks_ok: self.status.acks_ok,
            acks_refused: self.status.acks_refused,
            acks_missing: self.status.acks_missing,
            steering_sent: self.status.steering_sent,
            heartbeats_sent: self.status.heartbeats_sent,
            lines_rejected: self.status.lines_rejected,
            abort_sent,
            ..Status::default()
        };
        self.status = Status {
            connected: true,
            ..keep
        };
        self.pending = [None; PENDING];
        self.missing_in_row = 0;
        if self.send(out, |l| spi::write_log(l, "ACK", true)) {
            self.track(*b"LOG", None, now);
        }
        if self.send(out, |l| spi::write_log(l, "ALL", true)) {
            self.track(*b"LOG", None, now);
        }
        // A new front-seat session re-learns control and hears the
        // heartbeat (and an abort still latched) at once.
        self.next_heartbeat = now;
        self.next_abort = now;
        self.last_mode = None;
    }

    fn on_disconnect(&mut self) {
        self.status.connected = false;
        self.status.in_control = false;
    }

    fn on_line(&mut self, line: &[u8], _now: Nanos) -> Result<Event, ParseError> {
        let s = match spi::parse_bf(line) {
            Ok(s) => s,
            Err(e) => {
                self.status.lines_rejected += 1;
                return Err(e);
            }
        };
        Ok(match s {
            Bf::Nvg(n) => Event::Nav(NavUpdate::from(&n)),
            Bf::Ctl { payload, .. } if self.grant == Grant::Ctl => {
                self.status.in_control = payload;
                Event::Control(payload)
            }
            Bf::Mis { running, .. } if self.grant == Grant::MisRunning => {
                self.status.in_control = running;
                Event::Control(running)
            }
            Bf::Msc { .. } if self.grant == Grant::Msc => {
                self.status.in_control = true;
                Event::Control(true)
            }
            Bf::Ack(a) => {
                let matched = self.pending.iter().position(|p| {
                    p.is_some_and(|p| p.id == a.id && (p.of_time == a.of_time || p.id == *b"LOG"))
                });
                if a.status != AckStatus::Pending {
                    if let Some(i) = matched {
                        self.pending[i] = None;
                        self.missing_in_row = 0;
                        self.status.unresponsive = false;
                    }
                }
                match a.status {
                    AckStatus::Ok => {
                        self.status.acks_ok += 1;
                        if a.id == *b"ABT" {
                            self.status.abort_acknowledged = true;
                        }
                        Event::Other
                    }
                    AckStatus::Pending => Event::Other,
                    AckStatus::Invalid | AckStatus::Failed => {
                        self.status.acks_refused += 1;
                        Event::Refused { id: a.id }
                    }
                }
            }
            Bf::Sht { .. } => Event::Shutdown,
            _ => Event::Other,
        })
    }

    fn step(&mut self, now: Nanos, tod: TimeOfDay, req: &Request, out: &mut Outbox) {
        if !self.status.connected {
            return;
        }
        // Acknowledgement timeouts.
        for p in self.pending.iter_mut() {
            if p.is_some_and(|q| now.saturating_sub(q.sent) > ACK_TIMEOUT) {
                *p = None;
                self.status.acks_missing += 1;
                self.missing_in_row += 1;
            }
        }
        if self.missing_in_row >= UNRESPONSIVE_AFTER {
            self.status.unresponsive = true;
        }
        let mode = if self.abort_latched || req.mode == Mode::Abort {
            self.abort_latched = true;
            Mode::Abort
        } else {
            req.mode
        };
        let entered = self.last_mode != Some(mode);
        self.last_mode = Some(mode);
        // A change of mode is reported at once, not at the next beat.
        let heartbeat_due = now >= self.next_heartbeat || entered;
        if heartbeat_due {
            self.next_heartbeat = now.saturating_add(self.heartbeat);
            let (ok, text) = match mode {
                Mode::Drive => (true, "cpt driving"),
                Mode::Safe => (false, "cpt safe action"),
                Mode::Abort => (false, "cpt abort"),
            };
            if self.send(out, |l| spi::write_sts(l, tod, ok, text)) {
                self.status.heartbeats_sent += 1;
                self.track(*b"STS", Some(tod), now);
            }
        }
        match mode {
            Mode::Drive => {
                if let (Some(c), true) = (req.new_command, self.status.in_control) {
                    // The planner's altitude request when it makes one,
                    // else the configured vertical mode.
                    let v = c
                        .altitude_m
                        .map_or(self.vertical, VerticalRequest::Altitude);
                    if self.send(out, |l| {
                        spi::write_rmb(l, tod, c.heading_deg, v, c.speed_mps)
                    }) {
                        self.status.steering_sent += 1;
                    }
                }
            }
            Mode::Safe => {
                if (entered || heartbeat_due) && self.status.in_control {
                    self.steer_safe(tod, req, out);
                }
            }
            Mode::Abort => {
                if !self.status.abort_acknowledged && now >= self.next_abort {
                    self.next_abort = now.saturating_add(ABORT_RESEND);
                    let reason = req.reason;
                    let mut text = cpt_drivers::text::LineBuf::new();
                    let _ =
                        std::fmt::Write::write_fmt(&mut text, format_args!("cpt abort {reason}"));
                    let text = std::str::from_utf8(text.as_bytes()).unwrap_or("cpt abort");
                    if self.send(out, |l| spi::write_abt(l, tod, text)) {
                        self.status.abort_sent = true;
                        self.track(*b"ABT", Some(tod), now);
                    }
                }
                // The stop request, while the payload still has the helm
                // (once the front seat runs its abort it refuses requests).
                if (entered || heartbeat_due) && self.status.in_control {
                    self.steer_safe(
                        tod,
                        &Request {
                            safe_speed_mps: 0.0,
                            ..*req
                        },
                        out,
                    );
                }
            }
        }
    }

    fn status(&self) -> Status {
        self.status
    }
}
