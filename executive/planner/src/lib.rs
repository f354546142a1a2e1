//! The CPT planner of Farrell, Pang, Li, Arrieta (OCEANS 2003), section III.
//!
//! Contract:
//! * [`Planner::step`] takes one [`Observation`] (sample time, position,
//!   heading, measured flow, concentration, each with its own validity) and
//!   returns one [`Output`]: a [`Command`] that is always finite and inside
//!   the vehicle envelope, the active [`Behavior`], whether the Cage is
//!   overriding, and the tick's [`Event`]s.
//! * Pure: no clock (time is the observation's sample time), no I/O, no
//!   allocation after [`Planner::new`]; the same inputs give the same
//!   outputs, bit for bit.
//! * Coordination (III.G, Figure 2): exactly one of Go-To, Find-Plume,
//!   Track-In/Out, Reacquire, Fly-By is active; the Cage (III.F) overrides the
//!   heading whenever the vehicle is outside the OpArea during the search
//!   (not during the Go-To transits, whose end points may lie outside it) and,
//!   once the vehicle has been inside the OpArea, ends the mission beyond
//!   `cage.abort_outside_m`. Every switch is an event
//!   with its reason.
//! * Invalid input never reaches the command: a bad position, a missing or
//!   stale flow estimate where the behavior needs one, or time not moving
//!   forward yields the safe command (last heading, `safety.safe_speed_mps`)
//!   and a fault event on the rising edge; an invalid concentration counts
//!   as "no detection" and is a fault too.

pub mod behaviors;
pub mod declaration;
pub mod geometry;
pub mod map;
pub mod scripted;

use cpt_protocol::config::{MissionConfig, Violation};
use cpt_protocol::{Command, Nanos, MAX_SOURCES};

use behaviors::{Ctx, FindPlume, FlyBy, GoTo, Proposal, Reacquire, TrackPlume};
pub use cpt_protocol::codes::Behavior;
use cpt_protocol::config::DeclarationRule;
use declaration::DeclarationList;
pub use geometry::V2;
use geometry::{compass_of, rotate, FlowFrame, Rect};
use map::SourceMap;

cpt_protocol::closed_enum! {
    /// Why the planner switched behavior.
    pub enum SwitchReason: "switch reason" {
        /// Go-To reached the search start.
        ReachedStart = 0 => "reached_start",
        /// Chemical detected (d in Figure 2).
        Detection = 1 => "detection",
        /// Track-In ended: no detection this tick.
        ContactLost = 2 => "contact_lost",
        /// Track-Out lasted lambda without contact (d-bar in Figure 2); the
        /// declaration list did not agree.
        LambdaExpired = 3 => "lambda_expired",
        /// `n_re` cloverleaves without contact.
        ReacquireExhausted = 4 => "reacquire_exhausted",
        /// The declaration list agreed (III.H).
        SourceDeclared = 5 => "source_declared",
        /// Fly-By passes done.
        FlyByComplete = 6 => "flyby_complete",
        /// Go-To reached home: the mission is complete.
        ReachedHome = 7 => "reached_home",
        /// More than `cage.abort_outside_m` outside the OpArea.
        CageAbort = 8 => "cage_abort",
        /// Several sources: `declaration.search_after_last_s` of search
        /// after the latest declaration's Fly-By found no other.
        SearchDone = 9 => "search_done",
    }
}

cpt_protocol::closed_enum! {
    /// Input faults, each raised and cleared as an edge.
    pub enum Fault: "planner fault" {
        /// Sample time did not move forward.
        TimeNotIncreasing = 0 => "time_not_increasing",
        /// Position missing or not finite.
        PositionInvalid = 1 => "position_invalid",
        /// No flow estimate, or one older than `flow.max_age_s`, while the
        /// active behavior steers in the flow frame.
        FlowUnavailable = 2 => "flow_unavailable",
        /// Concentration missing or not finite (treated as no detection).
        ConcentrationInvalid = 3 => "concentration_invalid",
        /// A behavior proposed a command outside the envelope (a bug guard).
        CommandRejected = 4 => "command_rejected",
    }
}

/// Something that happened in a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    Switched {
        from: Behavior,
        to: Behavior,
        reason: SwitchReason,
    },
    /// Concentration at or above threshold while searching.
    Detection {
        at: V2,
        concentration: f64,
    },
    /// A tracking episode ended; its last detection point joined the list.
    DeclarationPoint {
        at: V2,
        along_flow_m: f64,
        list_len: u32,
    },
    /// A tracking episode ended away from upflow
    /// (`declaration.max_heading_off_upflow_deg`): its point is not listed.
    DeclarationPointSkipped {
        at: V2,
        off_upflow_deg: f64,
    },
    /// A source was declared: the `index`-th of the mission (0 first).
    SourceDeclared {
        at: V2,
        /// Declared at `declaration.at_time_s` without the rule agreeing.
        low_confidence: bool,
        index: u8,
        /// The map's 95 % region at the declaration (0 without a map).
        region_m2: f64,
        /// See [`Declared::confidence`].
        confidence: f64,
    },
    /// The source-likelihood map's estimate, recomputed (at most once per
    /// `map.update_period_s`).
    MapEstimate {
        mean: V2,
        map: V2,
        region_m2: f64,
    },
    /// A Reacquire cloverleaf was completed without contact.
    CloverleafDone {
        n: u32,
    },
    /// The vehicle left the OpArea: the Cage overrides the heading.
    CageOverride {
        outside_m: f64,
    },
    /// Back inside the OpArea.
    CageCleared,
    /// Beyond the abort distance: the mission is over.
    CageAbort {
        outside_m: f64,
    },
    FaultRaised(Fault),
    FaultCleared(Fault),
}

/// Most events one tick can produce (a detection, a chain of switches, a
/// declaration point, a declaration, cage and fault edges) with room to
/// spare; more are counted in [`Events::dropped`].
pub const MAX_EVENTS_PER_TICK: usize = 16;

/// The events of one tick, in a fixed-capacity buffer.
#[derive(Clone, Copy, Debug)]
pub struct Events {
    items: [Event; MAX_EVENTS_PER_TICK],
    len: usize,
    dropped: u32,
}

impl Events {
    fn new() -> Self {
        Events {
            items: [Event::CageCleared; MAX_EVENTS_PER_TICK],
            len: 0,
            dropped: 0,
        }
    }

    pub fn push(&mut self, e: Event) {
        if self.len < MAX_EVENTS_PER_TICK {
            self.items[self.len] = e;
            self.len += 1;
        } else {
            self.dropped += 1;
        }
    }

    pub fn as_slice(&self) -> &[Event] {
        &self.items[..self.len]
    }

    pub fn dropped(&self) -> u32 {
        self.dropped
    }
}

/// A declared source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Declared {
    /// Local frame, metres.
    pub at: V2,
    /// Sample time of the declaration.
    pub t: Nanos,
    /// The map's 95 % region at the declaration (0 without a map).
    pub region_m2: f64,
    /// Declared at `declaration.at_time_s` without the rule agreeing.
    pub low_confidence: bool,
    /// Probability that the declared source is there rather than none: with
    /// a map, from its evidence for one more source against none (the
    /// tempered likelihoods, even prior odds); without one, 1 when the
    /// list rule agreed and 0 for a low-confidence declaration.
    pub confidence: f64,
}

impl Declared {
    const NONE: Declared = Declared {
        at: V2::new(0.0, 0.0),
        t: Nanos::ZERO,
        region_m2: 0.0,
        low_confidence: false,
        confidence: 0.0,
    };
}

/// One tick's input. `None` marks an invalid or missing field.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// Sample time; must increase from tick to tick.
    pub t: Nanos,
    /// Navigation position, local frame, metres.
    pub position_m: Option<V2>,
    /// Vehicle heading, compass degrees (reported; the commands are
    /// absolute headings and do not depend on it).
    pub heading_deg: Option<f64>,
    /// Measured flow vector (toward east, toward north), m/s.
    pub flow_mps: Option<V2>,
    /// Fluorometer concentration.
    pub concentration: Option<f64>,
    /// Altitude above the bed, metres (the map's rise distance follows it).
    pub altitude_m: Option<f64>,
}

/// One tick's reading for the deferred map work.
#[derive(Clone, Copy, Debug)]
struct MapInput {
    t: Nanos,
    at: V2,
    altitude_m: Option<f64>,
    detecting: bool,
    /// The flow estimate if fresh: the deferred work may run after the
    /// next sample has moved the estimate on.
    flow: Option<V2>,
}

impl From<&cpt_protocol::sample::SensorSample> for Observation {
    /// The planner's view of a sample: invalid fields become `None`.
    fn from(s: &cpt_protocol::sample::SensorSample) -> Observation {
        let v2 = |f: &cpt_protocol::sample::Vector2| f.valid.then(|| V2::new(f.x, f.y));
        Observation {
            t: s.t(),
            position_m: v2(&s.position_m),
            heading_deg: s.heading_deg.valid.then_some(s.heading_deg.value),
            flow_mps: v2(&s.flow_mps),
            concentration: s.concentration.valid.then_some(s.concentration.value),
            altitude_m: s.altitude_m.valid.then_some(s.altitude_m.value),
        }
    }
}

/// One tick's output.
#[derive(Clone, Copy, Debug)]
pub struct Output {
    pub command: Command,
    pub behavior: Behavior,
    /// The Cage overrode the behavior's heading this tick.
    pub cage_active: bool,
    /// Distance outside the OpArea (0 inside), metres.
    pub outside_m: f64,
    pub events: Events,
}

/// Low-pass estimate of the flow vector from the measured flow.
#[derive(Clone, Debug)]
struct FlowEstimator {
    est: Option<V2>,
    updated: Nanos,
    tau_s: f64,
    max_age: Nanos,
    min_speed_mps: f64,
}

impl FlowEstimator {
    fn update(&mut self, t: Nanos, dt_s: f64, meas: Option<V2>) {
        let Some(m) = meas else { return };
        let speed = m.norm();
        if !speed.is_finite() || speed < self.min_speed_mps {
            return;
        }
        self.est = Some(match self.est {
            None => m,
            Some(e) if self.tau_s > 0.0 => e + (m - e) * (1.0 - (-dt_s / self.tau_s).exp()),
            Some(_) => m,
        });
        self.updated = t;
    }

    fn frame(&self, t: Nanos) -> Option<FlowFrame> {
        let e = self.est?;
        if t.saturating_sub(self.updated) > self.max_age {
            return None;
        }
        FlowFrame::from_flow(e)
    }
}

/// How often the map's estimate (every cell) is recomputed, s of sample
/// time.
const MAP_ESTIMATE_PERIOD_S: f64 = 5.0;

/// The information pattern flies a transect only if it is expected to
/// tell the map at least this much (nats); else the map is flat there and
/// the paper's cloverleaves are flown.
const MIN_TRANSECT_NATS: f64 = 0.01;

/// Switches one tick may chain (e.g. Track-Out -> Reacquire ... ) before
/// the planner gives up on the tick with the safe command.
const MAX_SWITCHES_PER_TICK: usize = 4;

/// The CPT planner: the coordinator that owns every behavior.
#[derive(Clone, Debug)]
pub struct Planner {
    cfg: MissionConfig,
    area: Rect,
    behavior: Behavior,
    goto: GoTo,
    find: FindPlume,
    track: TrackPlume,
    reacquire: Reacquire,
    flyby: FlyBy,
    declaration: DeclarationList,
    flow: FlowEstimator,
    map: Option<SourceMap>,
    next_estimate: Nanos,
    /// The last tick's reading, not yet taken by the map (see
    /// [`Planner::post_step`]).
    map_input: Option<MapInput>,
    /// The last tick's fresh flow estimate, not yet in the map's history.
    flow_record: Option<(Nanos, V2)>,
    /// An estimate computed by the deferred work, not yet reported.
    new_estimate: Option<map::MapEstimate>,
    /// The `map` rule agreed at the last estimate.
    map_ready: bool,
    /// The sources declared so far, in order.
    declarations: [Declared; MAX_SOURCES],
    n_declared: usize,
    /// When the search resumed after the latest declaration's Fly-By.
    search_resumed: Option<Nanos>,
    /// A declaration the map made this tick, for the switch to Fly-By:
    /// where, and whether low-confidence.
    pending: Option<(V2, bool)>,
    /// Reacquire awaits its next transect from the deferred work: when and
    /// where the vehicle was.
    transect_request: Option<(Nanos, V2)>,
    /// The map has narrowed the source down to `verify.region_m2`: the
    /// search goes on at `verify.altitude_m` (latched until declared).
    verifying: bool,
    last_t: Option<Nanos>,
    last_heading_deg: f64,
    faults: u8,
    cage_active: bool,
    /// The cage abort is armed once the vehicle has been inside the OpArea
    /// (a launch point far outside must not abort the transit in).
    cage_armed: bool,
    started: bool,
}

impl Planner {
    /// A planner for a mission; the configuration must pass validation.
    pub fn new(cfg: &MissionConfig) -> Result<Planner, Vec<Violation>> {
        let violations = cfg.validate();
        if !violations.is_empty() {
            return Err(violations);
        }
        Ok(Planner {
            area: Rect::of(&cfg.oparea),
            behavior: Behavior::GoToStart,
            goto: GoTo::new(cfg.reacquire.capture_radius_m),
            find: FindPlume::new(cfg),
            track: TrackPlume::new(cfg),
            reacquire: Reacquire::new(cfg),
            flyby: FlyBy::new(cfg),
            declaration: DeclarationList::with_outliers(
                cfg.declaration.points_compared as usize,
                cfg.declaration.along_flow_spread_m,
                cfg.declaration.rule != DeclarationRule::Map,
                if cfg.declaration.rule == DeclarationRule::Robust {
                    cfg.declaration.max_outliers as usize
                } else {
                    0
                },
            ),
            map: SourceMap::new(cfg),
            next_estimate: Nanos::ZERO,
            map_input: None,
            flow_record: None,
            new_estimate: None,
            map_ready: false,
            flow: FlowEstimator {
                est: None,
                updated: Nanos::ZERO,
                tau_s: cfg.flow.filter_tau_s,
                max_age: Nanos::from_secs_f64(cfg.flow.max_age_s),
                min_speed_mps: cfg.flow.min_speed_mps,
            },
            declarations: [Declared::NONE; MAX_SOURCES],
            n_declared: 0,
            search_resumed: None,
            pending: None,
            transect_request: None,
            verifying: false,
            last_t: None,
            last_heading_deg: 0.0,
            faults: 0,
            cage_active: false,
            cage_armed: false,
            started: false,
            cfg: cfg.clone(),
        })
    }

    pub fn behavior(&self) -> Behavior {
        self.behavior
    }

    /// The first declared source.
    pub fn declared(&self) -> Option<V2> {
        self.declarations().first().map(|d| d.at)
    }

    /// The first declaration was made at `declaration.at_time_s`, without
    /// the declaration rule agreeing.
    pub fn declared_low_confidence(&self) -> bool {
        self.declarations()
            .first()
            .is_some_and(|d| d.low_confidence)
    }

    /// Every source declared so far, in the order declared.
    pub fn declarations(&self) -> &[Declared] {
        &self.declarations[..self.n_declared]
    }

    /// The source-likelihood map, when the mission has one.
    pub fn source_map(&self) -> Option<&SourceMap> {
        self.map.as_ref()
    }

    /// The declaration list, most upflow first.
    pub fn declaration_list(&self) -> &[declaration::DeclarationPoint] {
        self.declaration.points()
    }

    /// The current flow estimate (m/s, toward east and north), if any.
    pub fn flow_estimate(&self) -> Option<V2> {
        self.flow.est
    }

    pub fn find_state(&self) -> &FindPlume {
        &self.find
    }

    pub fn track_state(&self) -> &TrackPlume {
        &self.track
    }

    pub fn reacquire_state(&self) -> &Reacquire {
        &self.reacquire
    }

    pub fn config(&self) -> &MissionConfig {
        &self.cfg
    }

    /// The command of last resort: hold the last heading at the safe speed.
    pub fn safe_command(&self) -> Command {
        Command {
            heading_deg: self.last_heading_deg,
            speed_mps: self.cfg.safety.safe_speed_mps,
            altitude_m: None,
        }
    }

    fn set_fault(&mut self, f: Fault, on: bool, events: &mut Events) {
        let bit = 1u8 << (f as u8);
        let was = self.faults & bit != 0;
        if on && !was {
            self.faults |= bit;
            events.push(Event::FaultRaised(f));
        } else if !on && was {
            self.faults &= !bit;
            events.push(Event::FaultCleared(f));
        }
    }

    /// Faults active now.
    pub fn active_faults(&self) -> impl Iterator<Item = Fault> + '_ {
        [
            Fault::TimeNotIncreasing,
            Fault::PositionInvalid,
            Fault::FlowUnavailable,
            Fault::ConcentrationInvalid,
            Fault::CommandRejected,
        ]
        .into_iter()
        .filter(|f| self.faults & (1 << (*f as u8)) != 0)
    }

    /// One planner tick.
    pub fn step(&mut self, obs: &Observation) -> Output {
        let mut events = Events::new();
        let (command, cage_active, outside_m) = self.tick(obs, &mut events);
        Output {
            command,
            behavior: self.behavior,
            cage_active,
            outside_m,
            events,
        }
    }

    fn tick(&mut self, obs: &Observation, events: &mut Events) -> (Command, bool, f64) {
        // The last tick's map work, if its caller left it.
        self.post_step();
        let forward = self.last_t.is_none_or(|prev| obs.t > prev);
        self.set_fault(Fault::TimeNotIncreasing, !forward, events);
        if !forward {
            return (self.safe_command(), false, 0.0);
        }
        let dt_s = self
            .last_t
            .map_or(0.0, |prev| obs.t.saturating_sub(prev).as_secs_f64());
        self.last_t = Some(obs.t);
        self.flow.update(obs.t, dt_s, obs.flow_mps);

        let concentration = obs.concentration.filter(|c| c.is_finite());
        self.set_fault(Fault::ConcentrationInvalid, concentration.is_none(), events);
        let detecting = concentration.is_some_and(|c| c >= self.cfg.detection.threshold);

        let p = obs
            .position_m
            .filter(|p| p.x.is_finite() && p.y.is_finite());
        self.set_fault(Fault::PositionInvalid, p.is_none(), events);
        let Some(p) = p else {
            return (self.safe_command(), false, 0.0);
        };

        if !self.started {
            self.started = true;
            let start = V2::new(self.cfg.start.x_m, self.cfg.start.y_m);
            self.goto.activate(p, start);
        }

        let outside_m = self.area.distance_outside(p);
        self.cage_armed |= outside_m == 0.0;
        if self.cage_armed
            && !self.behavior.is_terminal()
            && outside_m > self.cfg.cage.abort_outside_m
        {
            events.push(Event::CageAbort { outside_m });
            self.switch_to(Behavior::Aborted, SwitchReason::CageAbort, p, None, events);
        }
        if self.behavior.is_terminal() {
            return (self.safe_command(), false, outside_m);
        }

        let flow = self.flow.frame(obs.t);
        self.flow_record = flow.and(self.flow.est).map(|v| (obs.t, v));
        let listening = self.listening();
        if detecting && listening {
            events.push(Event::Detection {
                at: p,
                concentration: concentration.unwrap_or(0.0),
            });
        }
        if listening {
            self.update_map(obs.t, p, events);
            // This tick's reading, for the deferred map work.
            // The flow estimate goes with it: the deferred work may run
            // after the next sample has moved the estimate on.
            // No reading (an instrument silent or invalid) is no evidence:
            // it must not count against the cells upflow.
            let at = self.reading_position(p, obs);
            self.map_input = concentration.map(|_| MapInput {
                t: obs.t,
                at,
                altitude_m: obs.altitude_m,
                detecting,
                flow: flow.and(self.flow.est),
            });
        }

        // Several sources: a detection the declared sources explain does
        // not start a track (their plumes are known); one already being
        // tracked is followed as before.
        let contact = detecting
            && !(self.n_declared > 0
                && matches!(
                    self.behavior,
                    Behavior::GoToStart | Behavior::FindPlume | Behavior::Reacquire
                )
                && self.explained(p, obs));
        let mut dir = None;
        for _ in 0..MAX_SWITCHES_PER_TICK {
            let detecting = if matches!(self.behavior, Behavior::TrackIn | Behavior::TrackOut) {
                detecting
            } else {
                contact
            };
            let needs_flow = self.behavior.needs_flow();
            self.set_fault(Fault::FlowUnavailable, needs_flow && flow.is_none(), events);
            if needs_flow && flow.is_none() {
                return (self.safe_command(), false, outside_m);
            }
            let mut ctx = Ctx {
                t: obs.t,
                p,
                heading_deg: obs.heading_deg.filter(|h| h.is_finite()),
                flow,
                detecting,
                events: &mut *events,
                declaration: &mut self.declaration,
            };
            let proposal = match self.behavior {
                Behavior::GoToStart if detecting && flow.is_some() && listening => {
                    Proposal::Switch(Behavior::TrackIn, SwitchReason::Detection)
                }
                Behavior::GoToStart => match self.goto.step(p) {
                    Some(d) => Proposal::Steer(d),
                    None => Proposal::Switch(Behavior::FindPlume, SwitchReason::ReachedStart),
                },
                Behavior::FindPlume => self.find.step(&ctx),
                Behavior::TrackIn | Behavior::TrackOut => self.track.step(&mut ctx),
                Behavior::Reacquire => self.reacquire.step(&mut ctx),
                Behavior::FlyBy => self.flyby.step(p),
                Behavior::GoToHome => match self.goto.step(p) {
                    Some(d) => Proposal::Steer(d),
                    None => Proposal::Switch(Behavior::Complete, SwitchReason::ReachedHome),
                },
                Behavior::Complete | Behavior::Aborted => break,
            };
            match proposal {
                Proposal::Steer(d) => {
                    dir = Some(d);
                    break;
                }
                Proposal::Switch(to, reason) => self.switch_to(to, reason, p, flow, events),
            }
        }

        let Some(mut dir) = dir else {
            // Terminal state reached this tick, or a switch loop (a bug).
            let looped = !self.behavior.is_terminal();
            self.set_fault(Fault::CommandRejected, looped, events);
            return (self.safe_command(), false, outside_m);
        };
        if self.behavior == Behavior::Reacquire && self.reacquire.wants_transect() {
            self.transect_request = Some((obs.t, p));
        }

        let heading = obs
            .heading_deg
            .filter(|h| h.is_finite())
            .map(|h| rotate(V2::new(0.0, 1.0), -h.to_radians()));
        // A turn of more than 90 degrees near an edge (a Go-To's first turn
        // at the start or after the Fly-By, a cloverleaf's or a Fly-By
        // pass's corner, a Find-Plume leg's end), turned the short way, can
        // sweep a turn diameter outside, past the abort: it turns the way
        // that stays nearer the OpArea (a Go-To always, the other behaviors
        // with `cage.turn_inward`). Away from the edges both ways stay
        // inside and the short way is kept.
        let go_to = matches!(self.behavior, Behavior::GoToStart | Behavior::GoToHome);
        if let (Some(h), true) = (heading, go_to || self.cfg.cage.turn_inward) {
            dir = self
                .area
                .turn_toward(p, h, dir, self.cfg.vehicle.turn_radius_m());
        }
        let override_heading = self.behavior.is_caged() && outside_m > 0.0;
        if override_heading {
            let steer = match heading {
                Some(h) => self
                    .area
                    .cage_direction(p, h, self.cfg.vehicle.turn_radius_m()),
                None => self.area.inward_normal(p),
            };
            if let Some(n) = steer {
                dir = n;
            }
            if !self.cage_active {
                events.push(Event::CageOverride { outside_m });
            }
        } else if self.cage_active {
            events.push(Event::CageCleared);
        }
        self.cage_active = override_heading;

        let cmd = Command {
            heading_deg: compass_of(dir),
            speed_mps: self.cfg.vehicle.speed_mps,
            altitude_m: self.altitude_request(),
        };
        let ok = cmd.heading_deg.is_finite()
            && (0.0..360.0).contains(&cmd.heading_deg)
            && cmd.speed_mps.is_finite()
            && (self.cfg.vehicle.min_speed_mps..=self.cfg.vehicle.max_speed_mps)
                .contains(&cmd.speed_mps);
        self.set_fault(Fault::CommandRejected, !ok, events);
        if !ok {
            return (self.safe_command(), override_heading, outside_m);
        }
        self.last_heading_deg = cmd.heading_deg;
        (cmd, override_heading, outside_m)
    }

    /// The map work of the last tick: take its reading, recompute the
    /// estimate when due. The executive calls this after it has sent the
    /// tick's command (the work costs tens of microseconds, once a second,
    /// and must not delay the command); a caller that does not is served
    /// at the start of the next [`Planner::step`], before anything reads
    /// the map, so the results are the same bit for bit either way.
    pub fn post_step(&mut self) {
        if let Some((t, p)) = self.transect_request.take() {
            self.choose_transect(t, p);
        }
        if let (Some(map), Some((t, v))) = (self.map.as_mut(), self.flow_record.take()) {
            map.record_flow(t, v);
        }
        if let Some(map) = self.map.as_mut() {
            // A rebuild after a declaration, a slice per tick.
            map.catch_up();
        }
        let Some(MapInput {
            t,
            at,
            altitude_m,
            detecting,
            flow,
        }) = self.map_input.take()
        else {
            return;
        };
        if let (Some(map), Some(v)) = (self.map.as_mut(), flow) {
            map.observe(t, at, altitude_m, detecting, v);
            if t >= self.next_estimate && !map.rebuilding() {
                let period = Nanos::from_secs_f64(MAP_ESTIMATE_PERIOD_S);
                self.next_estimate = t.saturating_add(period);
                if let Some(e) = map.update_estimate(t) {
                    self.map_ready = self.cfg.declaration.rule == DeclarationRule::Map
                        && map.ready_to_declare(t);
                    self.new_estimate = Some(e);
                }
            }
        }
    }

    /// Report the map's new estimate (computed by the last tick's deferred
    /// work) and declare when the `map` rule agrees or the declaration
    /// time has come.
    /// Where the water of this tick's fluorometer reading was: the
    /// fluorometer answers `detection.response_time_s` late, so back along
    /// the velocity over ground (heading at the commanded speed through the
    /// water, plus the measured flow) by that long. Without a heading, the
    /// sample's position.
    fn reading_position(&self, p: V2, obs: &Observation) -> V2 {
        let lag = self.cfg.detection.response_time_s;
        let Some(h) = obs.heading_deg.filter(|h| h.is_finite() && lag > 0.0) else {
            return p;
        };
        let (e, n) = cpt_protocol::angle::unit_of_compass_deg(h);
        let current = obs
            .flow_mps
            .filter(|f| f.x.is_finite() && f.y.is_finite())
            .unwrap_or_else(V2::zeros);
        p - (V2::new(e, n) * self.cfg.vehicle.speed_mps + current) * lag
    }

    /// Whether the declared sources explain a detection here (see
    /// [`SourceMap::explained_at`]).
    fn explained(&mut self, p: V2, obs: &Observation) -> bool {
        let at = self.reading_position(p, obs);
        match (self.map.as_mut(), self.flow.est) {
            (Some(map), Some(v)) => map.explained_at(at, v),
            _ => false,
        }
    }

    /// Whether this tick's reading counts: in the behaviors that listen,
    /// and in the transit to the search start with
    /// `find.listen_in_transit`.
    fn listening(&self) -> bool {
        self.behavior.listens()
            || (self.behavior == Behavior::GoToStart && self.cfg.find.listen_in_transit)
    }

    /// The altitude the vehicle is asked to hold: the verification
    /// altitude while verifying and still searching, else none.
    fn altitude_request(&self) -> Option<f64> {
        let v = self.cfg.verify?;
        (self.verifying && self.behavior.listens()).then_some(v.altitude_m.max(v.min_altitude_m))
    }

    fn update_map(&mut self, t: Nanos, p: V2, events: &mut Events) {
        self.post_step();
        let min_detections = self.cfg.map.map_or(0, |m| m.min_detections);
        if let Some(e) = self.new_estimate.take() {
            events.push(Event::MapEstimate {
                mean: e.mean,
                map: e.map,
                region_m2: e.region_m2,
            });
            if let Some(v) = self.cfg.verify {
                self.verifying |= e.region_m2 <= v.region_m2 && e.detections >= min_detections;
            }
        }
        if self.search_done(t) {
            self.switch_to(
                Behavior::GoToHome,
                SwitchReason::SearchDone,
                p,
                self.flow.frame(t),
                events,
            );
            return;
        }
        let ready = self.map_ready;
        // The low-confidence fallback is for a mission that has declared
        // nothing; further sources are declared by the rule only.
        let late = self.n_declared == 0
            && self
                .cfg
                .declaration
                .at_time_s
                .is_some_and(|at| t.as_secs_f64() >= at);
        if !(ready || late) || self.n_declared >= self.max_sources() {
            return;
        }
        // The best estimate there is: the map's once it has seen the plume
        // (`map.min_detections` readings), else the list's most upflow
        // point; with neither, nothing is declared (a guess is worse than
        // no declaration).
        let best = self
            .map
            .as_ref()
            .and_then(|m| m.estimate())
            .filter(|e| e.detections >= min_detections.max(1))
            .map(|e| e.mean)
            .or_else(|| self.declaration.points().first().map(|d| d.at));
        if let Some(at) = best {
            self.pending = Some((at, !ready));
            self.switch_to(
                Behavior::FlyBy,
                SwitchReason::SourceDeclared,
                p,
                self.flow.frame(t),
                events,
            );
        }
    }

    /// The map's estimate once it has narrowed down to
    /// `map.reacquire_region_m2`: what Reacquire flies around.
    fn candidate(&self) -> Option<V2> {
        self.map
            .as_ref()
            .and_then(|m| m.estimate())
            .filter(|e| {
                self.cfg
                    .map
                    .is_some_and(|c| e.region_m2 <= c.reacquire_region_m2)
            })
            .map(|e| e.mean)
    }

    /// Reacquire's next transect (the information pattern): of its
    /// candidates around the map's current estimate, the one with the most
    /// expected information per second of flight from `p` (the transit,
    /// the transect and a half turn), if any would tell the map at least
    /// [`MIN_TRANSECT_NATS`]. Deferred work (see [`Planner::post_step`]).
    fn choose_transect(&mut self, t: Nanos, p: V2) {
        let (Some(frame), Some(map)) = (self.flow.frame(t), self.map.as_ref()) else {
            return;
        };
        let center = self.candidate().unwrap_or(self.reacquire.center());
        let speed = self.cfg.vehicle.speed_mps;
        let turn_s = std::f64::consts::PI * self.cfg.vehicle.turn_radius_m() / speed;
        let mut best: Option<((V2, V2), f64)> = None;
        for (a, b) in self
            .reacquire
            .candidates(p, center, &frame)
            .into_iter()
            .flatten()
        {
            let nats = map.leg_information(a, b, frame.down);
            if nats < MIN_TRANSECT_NATS {
                continue;
            }
            let seconds = ((a - p).norm() + (b - a).norm()) / speed + turn_s;
            let rate = nats / seconds;
            if best.is_none_or(|(_, r)| rate > r) {
                best = Some(((a, b), rate));
            }
        }
        self.reacquire
            .take_transect(p, center, best.map(|(leg, _)| leg), &frame);
    }

    /// Several sources: `declaration.search_after_last_s` of Find-Plume
    /// have passed since the search resumed after the latest declaration's
    /// Fly-By, and fewer than `max_sources` are declared.
    fn search_done(&self, t: Nanos) -> bool {
        let (Some(limit), Some(resumed)) = (
            self.cfg.declaration.search_after_last_s,
            self.search_resumed,
        ) else {
            return false;
        };
        // Only while searching: a plume in hand is followed to its end.
        self.behavior == Behavior::FindPlume
            && self.n_declared < self.max_sources()
            && t.saturating_sub(resumed).as_secs_f64() >= limit
    }

    /// `declaration.max_sources`, as a count.
    fn max_sources(&self) -> usize {
        (self.cfg.declaration.max_sources as usize).clamp(1, MAX_SOURCES)
    }

    /// Record the declaration the switch to Fly-By (or home) makes: the
    /// map's (`pending`), else the list rule's, else the list's most
    /// upflow point, else where the vehicle is.
    fn declare(&mut self, t: Nanos, p: V2, events: &mut Events) -> Declared {
        let (at, low_confidence) = match self.pending.take() {
            Some(d) => d,
            None => (
                self.track
                    .take_declared()
                    .or_else(|| self.declaration.points().first().map(|d| d.at))
                    .unwrap_or(p),
                false,
            ),
        };
        let (region_m2, confidence) = match self.map.as_ref().and_then(|m| m.estimate()) {
            Some(e) => (e.region_m2, e.confidence),
            None => (0.0, if low_confidence { 0.0 } else { 1.0 }),
        };
        let d = Declared {
            at,
            t,
            region_m2,
            low_confidence,
            confidence,
        };
        events.push(Event::SourceDeclared {
            at,
            low_confidence,
            index: self.n_declared as u8,
            region_m2,
            confidence,
        });
        if self.n_declared < MAX_SOURCES {
            self.declarations[self.n_declared] = d;
            self.n_declared += 1;
        }
        self.verifying = false;
        // The map's next estimate is of the next source.
        self.map_ready = false;
        self.new_estimate = None;
        if let Some(map) = self.map.as_mut() {
            map.explain(d.at, d.region_m2);
        }
        d
    }

    fn switch_to(
        &mut self,
        to: Behavior,
        reason: SwitchReason,
        p: V2,
        flow: Option<FlowFrame>,
        events: &mut Events,
    ) {
        // Fly-By disabled: a declaration goes straight home.
        let to = if to == Behavior::FlyBy && self.cfg.flyby.is_none() {
            Behavior::GoToHome
        } else {
            to
        };
        // After the Fly-By of a declared source (or the declaration, with
        // no Fly-By), the search goes on while the mission looks for more.
        let declared_now = usize::from(reason == SwitchReason::SourceDeclared);
        let resume = to == Behavior::GoToHome
            && (reason == SwitchReason::FlyByComplete
                || (reason == SwitchReason::SourceDeclared && self.cfg.flyby.is_none()))
            && self.n_declared + declared_now < self.max_sources()
            && self.cfg.declaration.search_after_last_s != Some(0.0);
        let to = if resume { Behavior::FindPlume } else { to };
        if resume {
            self.search_resumed = self.last_t;
        }
        let declared = (reason == SwitchReason::SourceDeclared)
            .then(|| self.declare(self.last_t.unwrap_or(Nanos::ZERO), p, events));
        let from = self.behavior;
        events.push(Event::Switched { from, to, reason });
        self.behavior = to;
        let frame = flow.unwrap_or(FlowFrame {
            down: V2::new(1.0, 0.0),
            cross: V2::new(0.0, 1.0),
        });
        match to {
            Behavior::FindPlume => self.find.activate(p, &frame),
            Behavior::TrackIn if from != Behavior::TrackOut => self.track.activate(),
            Behavior::TrackIn => {}
            Behavior::TrackOut => {}
            Behavior::Reacquire => {
                let resumed = !self.track.last_episode_listed() && self.reacquire.resume(p);
                if !resumed {
                    let (last, _) = self.track.last_detection();
                    // Around the map's estimate once it has narrowed down.
                    let candidate = self.candidate();
                    let center = candidate.unwrap_or(last);
                    self.reacquire
                        .activate(p, center, &frame, candidate.is_some());
                }
            }
            Behavior::FlyBy => {
                if let (Some(fb), Some(d)) = (&self.cfg.flyby, declared) {
                    self.flyby.activate(fb, p, d.at, d.region_m2, &frame);
                }
            }
            Behavior::GoToHome => {
                let home = V2::new(self.cfg.home.x_m, self.cfg.home.y_m);
                self.goto.activate(p, home);
            }
            Behavior::GoToStart | Behavior::Complete | Behavior::Aborted => {}
        }
        if self.cage_active && !to.is_caged() {
            self.cage_active = false;
            events.push(Event::CageCleared);
        }
    }
}

#[cfg(test)]
mod tests;
