//! `cpt-backseat`: cpt's side of a front-seat (backseat) protocol, pure.
//!
//! A vehicle's autopilot (the front seat) owns the actuators; a payload
//! computer running cpt (the back seat) asks it for a heading, a speed and
//! a depth or altitude, and reads its navigation. [`FrontSeat`] is that
//! conversation as a state machine: lines in (with the stream clock's time
//! as data), sentences out through an [`Outbox`], and the front seat's
//! state ([`Status`]). The Bluefin Standard Payload Interface is the one
//! implemented ([`bluefin::Bluefin`]); a REMUS RECON- or Iver-style driver
//! is another implementation of the same trait.
//!
//! [`huxley::Huxley`] is the other end: an emulated Bluefin front seat for
//! the simulator's byte-level HIL, speaking the same sentences.
//!
//! Contract: no clock, no I/O, no allocation per line or step (sentences
//! are written into fixed [`LineBuf`]s). What the front seat sends is
//! never a panic: a bad sentence is a [`cpt_drivers::ParseError`], counted.

pub mod bluefin;
pub mod fuzz;
pub mod huxley;
pub mod spi;

use cpt_drivers::text::LineBuf;
use cpt_drivers::timing::{Stamp, TimeAligner};
use cpt_drivers::{ParseError, Reject, TimeOfDay};
use cpt_protocol::geo::{LatLon, LocalFrame};
use cpt_protocol::sample::{RawHeading, RawNav};
use cpt_protocol::{Command, Nanos};

/// What the payload wants of the vehicle this step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    /// Follow the executive's commands.
    Drive,
    /// The safe action: the executive or the watchdog is silent (hold
    /// heading at the safe speed; at speed 0 the protocol's stop).
    Safe,
    /// The watchdog's latched abort: the front seat's own abort.
    Abort,
}

/// One step's request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Request {
    pub mode: Mode,
    /// A command that arrived since the last step (one per sample).
    pub new_command: Option<Command>,
    /// The safe action's speed, m/s, and the heading to hold.
    pub safe_speed_mps: f64,
    pub hold_heading_deg: f64,
    /// Why, for the heartbeat text and the abort (`cage`, `nav_stale`...).
    pub reason: &'static str,
}

/// Sentences to write, in order.
pub struct Outbox {
    lines: [LineBuf; Outbox::CAPACITY],
    n: usize,
    /// Sentences that did not fit (a bug, counted rather than lost silently).
    pub overflow: u64,
}

impl Default for Outbox {
    fn default() -> Self {
        Outbox {
            lines: [LineBuf::new(); Outbox::CAPACITY],
            n: 0,
            overflow: 0,
        }
    }
}

impl Outbox {
    pub const CAPACITY: usize = 16;

    /// A line to write into, or `None` when full.
    pub fn push_line(&mut self) -> Option<&mut LineBuf> {
        if self.n == Self::CAPACITY {
            self.overflow += 1;
            return None;
        }
        self.n += 1;
        let l = &mut self.lines[self.n - 1];
        l.clear();
        Some(l)
    }

    /// Drop the line just taken (its encoder failed).
    pub fn undo(&mut self) {
        self.n = self.n.saturating_sub(1);
    }

    pub fn lines(&self) -> impl Iterator<Item = &[u8]> {
        self.lines[..self.n].iter().map(|l| l.as_bytes())
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn clear(&mut self) {
        self.n = 0;
    }
}

/// Navigation from the front seat, geodetic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavUpdate {
    /// When the solution was computed (the front seat's UTC time of day).
    pub nav_time: TimeOfDay,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub heading_deg: f64,
    pub depth_m: f64,
    pub altitude_m: Option<f64>,
}

impl NavUpdate {
    /// The raw navigation and heading readings of this update, received
    /// at `received` (the stream clock): the solution's own time mapped
    /// onto the reception clock by `time`, the position in the mission's
    /// local `frame`. What cpt-frontseat publishes, what `cpt replay-bytes`
    /// and the lockstep byte-level simulation offer to ingestion.
    pub fn readings(
        &self,
        received: Nanos,
        time: &mut TimeAligner,
        frame: LocalFrame,
    ) -> Result<(RawNav, RawHeading), Reject> {
        let t = time.align(received, Stamp::TimeOfDay(self.nav_time))?;
        let (x_m, y_m) = frame.to_local(LatLon {
            lat_deg: self.lat_deg,
            lon_deg: self.lon_deg,
        });
        Ok((
            RawNav {
                t_ns: t.0,
                x_m,
                y_m,
                altitude_m: self.altitude_m.unwrap_or(f64::NAN),
            },
            RawHeading {
                t_ns: t.0,
                heading_deg: self.heading_deg,
            },
        ))
    }
}

impl From<&spi::Nvg> for NavUpdate {
    fn from(n: &spi::Nvg) -> NavUpdate {
        NavUpdate {
            nav_time: n.nav_time,
            lat_deg: n.lat_deg,
            lon_deg: n.lon_deg,
            heading_deg: n.heading_deg,
            depth_m: n.depth_m,
            altitude_m: n.altitude_m,
        }
    }
}

/// What a line from the front seat meant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    Nav(NavUpdate),
    /// The front seat gave (true) or took back (false) control.
    Control(bool),
    /// Payload power is about to be cut.
    Shutdown,
    /// An acknowledgement that says a request failed.
    Refused {
        id: [u8; 3],
    },
    /// Understood, nothing to do.
    Other,
}

/// The front seat as the payload sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Status {
    pub connected: bool,
    /// The front seat accepts the payload's requests.
    pub in_control: bool,
    /// The abort was sent and acknowledged.
    pub abort_acknowledged: bool,
    pub abort_sent: bool,
    /// No acknowledgement for several requests in a row.
    pub unresponsive: bool,
    pub acks_ok: u64,
    pub acks_refused: u64,
    pub acks_missing: u64,
    pub steering_sent: u64,
    pub heartbeats_sent: u64,
    pub lines_rejected: u64,
}

/// A backseat protocol.
pub trait FrontSeat {
    /// The transport came up: reset and queue the opening sentences.
    fn on_connect(&mut self, now: Nanos, tod: TimeOfDay, out: &mut Outbox);
    /// The transport went down.
    fn on_disconnect(&mut self);
    /// One line from the front seat.
    fn on_line(&mut self, line: &[u8], now: Nanos) -> Result<Event, ParseError>;
    /// Periodic work: heartbeat, steering, abort, acknowledgement
    /// timeouts. `now` is the stream clock, `tod` the UTC time of day the
    /// protocol stamps sentences with.
    fn step(&mut self, now: Nanos, tod: TimeOfDay, req: &Request, out: &mut Outbox);
    fn status(&self) -> Status;
}
