//! The behaviors of the paper (section III A-E), each a small state machine
//! with `activate` (the edge hook the coordinator calls on a switch) and
//! `step` (one tick: a direction to fly, or a request to switch). Speed is
//! the constant v_c of the mission in every behavior, so a behavior only
//! proposes a direction. No behavior reads a clock or allocates.

use super::declaration::DeclarationList;
use super::geometry::{FlowFrame, Rect, Route, V2};
use super::{Behavior, Event, Events, SwitchReason};
use cpt_protocol::config::{FindBounds, FlyByPattern, MissionConfig, ReacquirePattern};
use cpt_protocol::Nanos;

/// What one tick of a behavior asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Proposal {
    /// Fly this unit direction at v_c.
    Steer(V2),
    /// Hand over to another behavior (which steps in the same tick).
    Switch(Behavior, SwitchReason),
}

/// What the coordinator gives a behavior each tick.
pub struct Ctx<'a> {
    pub t: Nanos,
    pub p: V2,
    /// Vehicle heading (compass degrees), if valid.
    pub heading_deg: Option<f64>,
    /// Flow-aligned frame from the filtered measured flow; the coordinator
    /// only steps a behavior that needs it when it is available.
    pub flow: Option<FlowFrame>,
    pub detecting: bool,
    pub events: &'a mut Events,
    pub declaration: &'a mut DeclarationList,
}

impl Ctx<'_> {
    fn flow(&self) -> FlowFrame {
        // The coordinator guarantees a frame for flow-using behaviors; the
        // fallback only keeps this total.
        self.flow.unwrap_or(FlowFrame {
            down: V2::new(1.0, 0.0),
            cross: V2::new(0.0, 1.0),
        })
    }
}

/// Go-To (III.A): psi = atan2 to the target, v = v_c; detections ignored.
#[derive(Clone, Debug)]
pub struct GoTo {
    route: Route<1>,
    capture_m: f64,
}

impl GoTo {
    pub fn new(capture_m: f64) -> Self {
        GoTo {
            route: Route::new(),
            capture_m,
        }
    }

    pub fn activate(&mut self, from: V2, target: V2) {
        self.route.set(from, &[target]);
    }

    /// `None` once the target is reached: within the capture radius, or
    /// past the line through it perpendicular to the transit (a vehicle
    /// with a 17 m turn radius cannot always close to a few metres; it
    /// would orbit the point).
    pub fn step(&mut self, p: V2) -> Option<V2> {
        self.route.steer(p, self.capture_m)
    }
}

/// Find-Plume (III.B, Table 1): a zigzag across the flow, legs at the upflow
/// or downflow offset from the downflow axis, reversing its along-flow sense
/// at the upflow/downflow bounds and its cross-flow sense at the cross-flow
/// bounds. Bounds are those of the OpArea shrunk by `find.boundary_margin_m`.
/// The along-flow bounds are measured on the along-flow line through the
/// vehicle (see [`Rect::chord`]); the cross-flow ones, by `find.bounds`, on
/// the cross-flow line through it (`chord`, the paper as written) or over
/// the whole area ([`Rect::shadow`], `area`). For an area aligned with the
/// flow both are exactly the paper's `X_min..X_max`, `Y_min..Y_max`.
#[derive(Clone, Debug)]
pub struct FindPlume {
    bounds: Rect,
    upflow_offset_rad: f64,
    downflow_offset_rad: f64,
    upflow_search: bool,
    /// eta: +1 toward +cross, -1 toward -cross.
    eta: f64,
    bounds_rule: FindBounds,
    /// With [`FindBounds::Area`], the sweep across the flow turns back this
    /// far short of the area's last corner (one turn radius).
    sweep_end_slack_m: f64,
}

/// The paper's sign(): +1 for x >= 0.
fn sign(x: f64) -> f64 {
    if x >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

impl FindPlume {
    pub fn new(cfg: &MissionConfig) -> Self {
        FindPlume {
            bounds: Rect::of(&cfg.oparea).shrunk(cfg.find.boundary_margin_m),
            upflow_offset_rad: cfg.find.upflow_offset_deg.to_radians(),
            downflow_offset_rad: cfg.find.downflow_offset_deg.to_radians(),
            upflow_search: true,
            eta: 1.0,
            bounds_rule: cfg.find.bounds,
            sweep_end_slack_m: cfg.vehicle.turn_radius_m(),
        }
    }

    pub fn upflow_search(&self) -> bool {
        self.upflow_search
    }

    /// The sweep's sense across the flow (the paper's eta): +1 toward
    /// `+cross`, -1 toward `-cross`.
    pub fn sweep_sense(&self) -> f64 {
        self.eta
    }

    /// Start toward the side with more room: upflow when more of the area
    /// lies upflow, and across toward the farther cross-flow bound.
    pub fn activate(&mut self, p: V2, flow: &FlowFrame) {
        let (a0, a1) = self.bounds.chord(p, flow.down);
        self.upflow_search = -a0 >= a1;
        let (c0, c1) = match self.bounds_rule {
            FindBounds::Chord => self.bounds.chord(p, flow.cross),
            FindBounds::Area => self.bounds.shadow(p, flow.cross),
        };
        self.eta = if -c0 > c1 { -1.0 } else { 1.0 };
    }

    pub fn step(&mut self, ctx: &Ctx) -> Proposal {
        if ctx.detecting {
            return Proposal::Switch(Behavior::TrackIn, SwitchReason::Detection);
        }
        let flow = ctx.flow();
        let (a0, a1) = self.bounds.chord(ctx.p, flow.down);
        if a1 < 0.0 {
            self.upflow_search = true; // x_c > X_max
        }
        if a0 > 0.0 {
            self.upflow_search = false; // x_c < X_min
        }
        match self.bounds_rule {
            FindBounds::Chord => {
                let (c0, c1) = self.bounds.chord(ctx.p, flow.cross);
                if c1 < 0.0 || c0 > 0.0 {
                    self.eta = sign(0.5 * (c0 + c1)); // sign((Y_max + Y_min)/2 - y_c)
                }
            }
            FindBounds::Area => {
                // The sweep across the flow ends where the whole area
                // does: at its last corner across the flow, less up to one
                // turn radius (none for an area aligned with the flow,
                // whose last "corner" is an edge; all of it at 45 deg).
                // Measured against also turning it where the paper's chord
                // would, or at edges facing across the flow: the
                // book's "Find-Plume's bounds".
                let (c0, c1) = self.bounds.shadow(ctx.p, flow.cross);
                let oblique = 2.0 * (flow.down.x * flow.down.y).abs();
                let slack = (self.sweep_end_slack_m * oblique).min(0.25 * (c1 - c0));
                if c1 < slack || c0 > -slack {
                    self.eta = sign(0.5 * (c0 + c1));
                }
            }
        }
        Proposal::Steer(self.heading(&flow))
    }

    fn heading(&self, flow: &FlowFrame) -> V2 {
        let offset = if self.upflow_search {
            self.upflow_offset_rad
        } else {
            self.downflow_offset_rad
        };
        flow.at_offset_from_down(offset, self.eta)
    }
}

/// Track-In / Track-Out (III.D, Table 3): upflow while detecting; after a
/// loss, upflow +/- beta(t) for lambda, the sign chosen so the vehicle turns
/// back toward the side its recent detections lay on (alternating when they
/// say nothing, as when the track ran straight up the plume); contact within
/// lambda resumes Track-In.
///
/// The declaration list (III.H) receives the last detection point when a
/// tracking episode ends, that is when Track-Out runs out without contact.
/// The paper says "each time that the Track-In ends"; taken literally at the
/// sample level, every sub-threshold reading of an intermittent signal would
/// add a point a fraction of a metre from the last and the list would agree
/// at once, wherever the vehicle is. Counting only losses that outlast
/// lambda makes each point the upflow end of a tracked stretch, which is
/// what the declaration rule compares.
#[derive(Clone, Debug)]
pub struct TrackPlume {
    lambda: Nanos,
    beta_start_rad: f64,
    beta_end_rad: f64,
    tracking_in: bool,
    t_last: Nanos,
    p_last: V2,
    /// Exponentially weighted sum and weight of this episode's detection
    /// points: their centroid tells on which side of the vehicle the plume
    /// lay when contact was lost.
    contact_sum: V2,
    contact_n: f64,
    side: f64,
    /// When the current (or last) Track-Out began.
    out_since: Nanos,
    /// The vehicle heading off upflow at the last detection, degrees
    /// (0 when the heading was not valid).
    off_upflow_deg: f64,
    max_off_upflow_deg: Option<f64>,
    /// Whether the last loss of contact put a point on the list.
    last_listed: bool,
    /// How long a loss lasts before its point is listed (at most lambda).
    point_after: Nanos,
    /// The current loss has had its listing decision.
    loss_decided: bool,
    /// The list rule agreed here (taken by the coordinator's declaration).
    declared: Option<V2>,
}

/// Below this cross-flow offset of the contact's centroid the side of the
/// plume is unknown and Track-Out alternates sides (counter-turning).
pub const TRACK_OUT_SIDE_DEADBAND_M: f64 = 1.0;

/// A Track-Out shorter than lambda / this is a dropout, not a cast.
const BRIEF_DROPOUT_FRACTION_OF_LAMBDA: u64 = 4;

/// Weight kept by older detections at each new one in the contact centroid
/// (about the last ten detections count).
const CONTACT_MEMORY: f64 = 0.9;

impl TrackPlume {
    pub fn new(cfg: &MissionConfig) -> Self {
        TrackPlume {
            lambda: Nanos::from_secs_f64(cfg.track.lambda_s),
            beta_start_rad: cfg.track.beta_start_deg.to_radians(),
            beta_end_rad: cfg.track.beta_end_deg.to_radians(),
            tracking_in: true,
            t_last: Nanos::ZERO,
            p_last: V2::zeros(),
            contact_sum: V2::zeros(),
            contact_n: 0.0,
            side: -1.0,
            out_since: Nanos::ZERO,
            off_upflow_deg: 0.0,
            max_off_upflow_deg: cfg.declaration.max_heading_off_upflow_deg,
            last_listed: true,
            point_after: Nanos::from_secs_f64(
                cfg.declaration
                    .point_after_loss_s
                    .unwrap_or(cfg.track.lambda_s)
                    .min(cfg.track.lambda_s),
            ),
            loss_decided: false,
            declared: None,
        }
    }

    /// A tracking episode begins (from Find-Plume or Reacquire); the
    /// detection that started it is noted by the `step` of the same tick.
    pub fn activate(&mut self) {
        self.tracking_in = true;
        self.contact_sum = V2::zeros();
        self.contact_n = 0.0;
    }

    fn note_detection(&mut self, ctx: &Ctx, flow: &FlowFrame) {
        self.t_last = ctx.t;
        self.p_last = ctx.p;
        self.off_upflow_deg = ctx.heading_deg.map_or(0.0, |h| {
            cpt_protocol::angle::diff_deg(h, super::geometry::compass_of(flow.up())).abs()
        });
        self.contact_sum = self.contact_sum * CONTACT_MEMORY + ctx.p;
        self.contact_n = self.contact_n * CONTACT_MEMORY + 1.0;
    }

    /// Last detection point and time of the current or last contact.
    pub fn last_detection(&self) -> (V2, Nanos) {
        (self.p_last, self.t_last)
    }

    pub fn mode(&self) -> Behavior {
        if self.tracking_in {
            Behavior::TrackIn
        } else {
            Behavior::TrackOut
        }
    }

    /// beta(t): linear from `beta_start` at the loss to `beta_end` at lambda.
    pub fn beta_rad(&self, t: Nanos) -> f64 {
        let frac = (t.saturating_sub(self.t_last).0 as f64 / self.lambda.0.max(1) as f64).min(1.0);
        self.beta_start_rad + (self.beta_end_rad - self.beta_start_rad) * frac
    }

    pub fn side(&self) -> f64 {
        self.side
    }

    /// Where the list rule agreed, once.
    pub fn take_declared(&mut self) -> Option<V2> {
        self.declared.take()
    }

    /// Whether the last finished tracking episode put a point on the
    /// declaration list (always, under the paper's rule).
    pub fn last_episode_listed(&self) -> bool {
        self.last_listed
    }

    /// The side of the plume at the loss of contact, so that Track-Out
    /// turns back across it. When the detections say nothing (they lie on
    /// the vehicle's own track), counter-turn: the other side than the last
    /// cast if that cast ran long enough to cross the plume, the same side
    /// after a brief dropout (an intermittent signal must not make the
    /// vehicle dither).
    fn choose_side(&mut self, t: Nanos, p: V2, flow: &FlowFrame) {
        let centroid = self.contact_sum / self.contact_n.max(1.0);
        let offset = (centroid - p).dot(&flow.cross);
        let last_cast = self.t_last.saturating_sub(self.out_since);
        self.side = if offset.abs() > TRACK_OUT_SIDE_DEADBAND_M {
            sign(offset)
        } else if last_cast.0 >= self.lambda.0 / BRIEF_DROPOUT_FRACTION_OF_LAMBDA {
            -self.side
        } else {
            self.side
        };
        self.out_since = t;
    }

    pub fn step(&mut self, ctx: &mut Ctx) -> Proposal {
        let flow = ctx.flow();
        if ctx.detecting {
            if !self.tracking_in {
                // Contact regained within lambda: back to Track-In, same
                // tracking episode.
                self.tracking_in = true;
                return Proposal::Switch(Behavior::TrackIn, SwitchReason::Detection);
            }
            self.note_detection(ctx, &flow);
            return Proposal::Steer(flow.up());
        }
        if self.tracking_in {
            self.choose_side(ctx.t, ctx.p, &flow);
            self.tracking_in = false;
            self.loss_decided = false;
            return Proposal::Switch(Behavior::TrackOut, SwitchReason::ContactLost);
        }
        let lost_for = ctx.t.saturating_sub(self.t_last);
        if !self.loss_decided && lost_for >= self.point_after {
            self.loss_decided = true;
            if let Some(at) = self.list_point(ctx, &flow) {
                self.declared = Some(at);
                return Proposal::Switch(Behavior::FlyBy, SwitchReason::SourceDeclared);
            }
        }
        if lost_for < self.lambda {
            return Proposal::Steer(flow.at_offset_from_up(self.beta_rad(ctx.t), self.side));
        }
        // Track-Out lasted lambda: the tracking episode is over.
        Proposal::Switch(Behavior::Reacquire, SwitchReason::LambdaExpired)
    }

    /// The loss has lasted `point_after`: its last detection point joins
    /// the list (if the vehicle was flying upflow there, when so
    /// configured) and the declaration function runs (III.H).
    fn list_point(&mut self, ctx: &mut Ctx, flow: &FlowFrame) -> Option<V2> {
        let aligned = self
            .max_off_upflow_deg
            .is_none_or(|tol| self.off_upflow_deg <= tol);
        self.last_listed = aligned;
        if aligned {
            let along = ctx.declaration.add(self.p_last, flow);
            ctx.events.push(Event::DeclarationPoint {
                at: self.p_last,
                along_flow_m: along,
                list_len: ctx.declaration.len() as u32,
            });
        } else {
            ctx.events.push(Event::DeclarationPointSkipped {
                at: self.p_last,
                off_upflow_deg: self.off_upflow_deg,
            });
        }
        ctx.declaration.check(flow)
    }
}

/// Where Reacquire and Fly-By waypoints may lie: the OpArea less the
/// capture radius, so that each is reachable without crossing the edge (a
/// waypoint outside could never be reached under the Cage).
fn waypoint_area(cfg: &MissionConfig) -> Rect {
    Rect::of(&cfg.oparea).shrunk(cfg.reacquire.capture_radius_m)
}

/// Leaves of one cloverleaf.
pub const LEAVES: usize = 4;
/// Half-angle of each leaf at the centre: with 30 degrees a leaf's far
/// side is as long as `d_leaf` (an equilateral petal), whose corners a
/// vehicle with turn radius <= d_leaf / 2 can fly.
pub const LEAF_HALF_ANGLE_DEG: f64 = 30.0;
const CLOVERLEAF_POINTS: usize = 3 * LEAVES;

/// Reacquire (III.C, Table 2, Figure 3): cloverleaves around the last
/// detection point. Each cloverleaf flies four leaves: upflow, to +cross,
/// downflow, to -cross, each out along one side of the leaf, across its far
/// end and back through the centre. The first leaf is flown straight from
/// where Track-Out left the vehicle (upflow of the centre): going back to
/// the centre first would meet the plume where it was just lost, heading
/// downflow, and tracking would lose it at the same spot again. After `n_re`
/// cloverleaves without contact the search reverts to Find-Plume.
///
/// With `reacquire.pattern = "information"` and a candidate from the map,
/// Reacquire flies cross-flow transects instead, one after another, each
/// chosen by the planner's deferred work (see [`Reacquire::candidates`])
/// as the one the map expects to learn most from per second; after
/// `4 · n_re` without contact (about a cloverleaf's flight each pair) the
/// search reverts to Find-Plume, and where no transect would teach the map
/// anything the cloverleaves are flown.
#[derive(Clone, Debug)]
pub struct Reacquire {
    route: Route<CLOVERLEAF_POINTS>,
    inside: Rect,
    center: V2,
    d_leaf_m: f64,
    capture_m: f64,
    n: u32,
    n_re: u32,
    pattern: ReacquirePattern,
    transect_half_m: f64,
    /// Flying transects (the information pattern with a candidate).
    transecting: bool,
    /// Transects flown without contact.
    transects: u32,
    /// The last transect is done (or none begun): the next is awaited
    /// from the deferred work.
    awaiting: bool,
}

/// The legs the information pattern chooses among: cross-flow transects
/// through the candidate and at [`TRANSECT_STEP_M`] steps from it, from
/// `TRANSECT_DOWNFLOW` steps downflow to five upflow ...
pub const TRANSECTS: usize = 8;
const TRANSECT_DOWNFLOW: usize = 2;
pub const TRANSECT_STEP_M: f64 = 8.0;
/// ... and legs along the flow past it, [`ALONG_OFFSETS_M`] across from its
/// axis, from [`ALONG_DOWNFLOW_M`] downflow to [`ALONG_UPFLOW_M`] upflow of
/// it, flown either way (up the plume, or down it to meet the dye where it
/// first rises to the vehicle).
pub const ALONG_OFFSETS_M: [f64; 3] = [-4.0, 0.0, 4.0];
pub const ALONG_DOWNFLOW_M: f64 = 25.0;
pub const ALONG_UPFLOW_M: f64 = 15.0;
pub const LEG_CANDIDATES: usize = TRANSECTS + 2 * ALONG_OFFSETS_M.len();

impl Reacquire {
    pub fn new(cfg: &MissionConfig) -> Self {
        Reacquire {
            route: Route::new(),
            inside: waypoint_area(cfg),
            center: V2::zeros(),
            d_leaf_m: cfg.reacquire.d_leaf_m,
            capture_m: cfg.reacquire.capture_radius_m,
            n: 0,
            n_re: cfg.reacquire.n_re,
            pattern: cfg.reacquire.pattern,
            transect_half_m: cfg.reacquire.transect_half_m,
            transecting: false,
            transects: 0,
            awaiting: false,
        }
    }

    /// The waypoints of one cloverleaf around `center` in the flow frame.
    pub fn cloverleaf(center: V2, d_leaf_m: f64, flow: &FlowFrame) -> [V2; CLOVERLEAF_POINTS] {
        let half = LEAF_HALF_ANGLE_DEG.to_radians();
        let mut pts = [center; CLOVERLEAF_POINTS];
        let axes = [flow.up(), flow.cross, flow.down, -flow.cross];
        for (k, axis) in axes.iter().enumerate() {
            pts[3 * k] = center + super::geometry::rotate(*axis, -half) * d_leaf_m;
            pts[1 + 3 * k] = center + super::geometry::rotate(*axis, half) * d_leaf_m;
            pts[2 + 3 * k] = center;
        }
        pts
    }

    /// Start around `center`; `candidate`: it is the map's (the
    /// information pattern's transects, when configured, need one).
    pub fn activate(&mut self, p: V2, center: V2, flow: &FlowFrame, candidate: bool) {
        self.center = center;
        self.n = 0;
        self.transects = 0;
        self.transecting = candidate && self.pattern == ReacquirePattern::Information;
        if self.transecting {
            self.route.set(p, &[]);
            self.awaiting = true;
        } else {
            self.plan(p, flow);
        }
    }

    /// A transect is awaited from the deferred work.
    pub fn wants_transect(&self) -> bool {
        self.transecting && self.awaiting
    }

    /// The legs to choose among, from `p` around the map's candidate
    /// `center` in the flow frame (see [`TRANSECTS`] and
    /// [`ALONG_OFFSETS_M`]): the transects `transect_half_m` to either side
    /// of the flow's line, flown from the end nearer `p`, then the legs
    /// along the flow, each both ways. Every end is kept inside the OpArea
    /// (less the capture radius, as every waypoint); a leg the OpArea
    /// leaves shorter than two capture radii is `None`.
    pub fn candidates(
        &self,
        p: V2,
        center: V2,
        flow: &FlowFrame,
    ) -> [Option<(V2, V2)>; LEG_CANDIDATES] {
        let mut out = [None; LEG_CANDIDATES];
        let leg = |a: V2, b: V2| {
            let (a, b) = (self.inside.clamp(a), self.inside.clamp(b));
            ((b - a).norm() >= 2.0 * self.capture_m).then_some((a, b))
        };
        for (k, slot) in out[..TRANSECTS].iter_mut().enumerate() {
            let steps = k as f64 - TRANSECT_DOWNFLOW as f64;
            let mid = center + flow.up() * (steps * TRANSECT_STEP_M);
            let half = flow.cross * self.transect_half_m;
            *slot = leg(mid + half, mid - half).map(|(a, b)| {
                if (a - p).norm() <= (b - p).norm() {
                    (a, b)
                } else {
                    (b, a)
                }
            });
        }
        for (k, off) in ALONG_OFFSETS_M.iter().enumerate() {
            let axis = center + flow.cross * *off;
            let down = axis + flow.down * ALONG_DOWNFLOW_M;
            let up = axis + flow.up() * ALONG_UPFLOW_M;
            out[TRANSECTS + 2 * k] = leg(down, up);
            out[TRANSECTS + 2 * k + 1] = leg(up, down);
        }
        out
    }

    /// The deferred work's choice: fly this transect (`Some`), or, where
    /// none would teach the map anything, the paper's cloverleaves around
    /// the candidate (`None`).
    pub fn take_transect(&mut self, p: V2, center: V2, leg: Option<(V2, V2)>, flow: &FlowFrame) {
        if !self.wants_transect() {
            return;
        }
        self.center = center;
        self.awaiting = false;
        match leg {
            Some((a, b)) => self.route.set(p, &[a, b]),
            None => {
                self.transecting = false;
                self.n = 0;
                self.plan(p, flow);
            }
        }
    }

    /// Come back to an unfinished cloverleaf where it was left, keeping
    /// its count, after a contact that did not count (a crossing that never
    /// flew upflow): restarting the pattern on every such contact can loop
    /// forever over one spot. Returns false when there is nothing to resume.
    pub fn resume(&mut self, p: V2) -> bool {
        if self.transecting && self.awaiting {
            return true;
        }
        if self.route.is_done() {
            return false;
        }
        self.route.restart_leg_from(p);
        true
    }

    fn plan(&mut self, p: V2, flow: &FlowFrame) {
        let mut pts = Self::cloverleaf(self.center, self.d_leaf_m, flow);
        for q in pts.iter_mut() {
            *q = self.inside.clamp(*q);
        }
        self.route.set(p, &pts);
    }

    pub fn completed(&self) -> u32 {
        self.n
    }

    pub fn center(&self) -> V2 {
        self.center
    }

    pub fn step(&mut self, ctx: &mut Ctx) -> Proposal {
        if ctx.detecting {
            return Proposal::Switch(Behavior::TrackIn, SwitchReason::Detection);
        }
        if self.transecting {
            if let Some(dir) = self.route.steer(ctx.p, self.capture_m) {
                return Proposal::Steer(dir);
            }
            if !self.awaiting {
                self.transects += 1;
                if self.transects >= 4 * self.n_re {
                    return Proposal::Switch(Behavior::FindPlume, SwitchReason::ReacquireExhausted);
                }
                self.awaiting = true;
            }
            // Until the next transect is chosen (the next tick's deferred
            // work): toward the candidate.
            let to = self.center - ctx.p;
            let dir = if to.norm() > self.capture_m {
                to / to.norm()
            } else {
                ctx.flow().up()
            };
            return Proposal::Steer(dir);
        }
        loop {
            if let Some(dir) = self.route.steer(ctx.p, self.capture_m) {
                return Proposal::Steer(dir);
            }
            self.n += 1;
            ctx.events.push(Event::CloverleafDone { n: self.n });
            if self.n >= self.n_re {
                return Proposal::Switch(Behavior::FindPlume, SwitchReason::ReacquireExhausted);
            }
            // The next cloverleaf is laid out along the current flow.
            self.plan(ctx.p, &ctx.flow());
        }
    }
}

const FLYBY_POINTS: usize = 8;

/// Fly-By (III.E): passes past the declared source at a lateral offset, for
/// a side-scan sonar that images to either side of its track: along the
/// flow on both sides, across it on both sides, or both. Waypoints are kept
/// inside the OpArea (see [`waypoint_area`]).
#[derive(Clone, Debug)]
pub struct FlyBy {
    route: Route<FLYBY_POINTS>,
    area: Rect,
    capture_m: f64,
}

impl FlyBy {
    pub fn new(cfg: &MissionConfig) -> Self {
        FlyBy {
            route: Route::new(),
            area: waypoint_area(cfg),
            capture_m: cfg.reacquire.capture_radius_m,
        }
    }

    /// The passes' end points, in flying order.
    pub fn passes(
        source: V2,
        flow: &FlowFrame,
        offset_m: f64,
        leg_length_m: f64,
        pattern: FlyByPattern,
    ) -> ([V2; FLYBY_POINTS], usize) {
        let h = 0.5 * leg_length_m;
        let (d, c) = (flow.down, flow.cross);
        let along = [
            source + d * h + c * offset_m,
            source - d * h + c * offset_m,
            source - d * h - c * offset_m,
            source + d * h - c * offset_m,
        ];
        let across = [
            source + c * h + d * offset_m,
            source - c * h + d * offset_m,
            source - c * h - d * offset_m,
            source + c * h - d * offset_m,
        ];
        let mut pts = [source; FLYBY_POINTS];
        let n = match pattern {
            FlyByPattern::Along => {
                pts[..4].copy_from_slice(&along);
                4
            }
            FlyByPattern::Across => {
                pts[..4].copy_from_slice(&across);
                4
            }
            FlyByPattern::AlongAndAcross => {
                pts[..4].copy_from_slice(&along);
                pts[4..].copy_from_slice(&across);
                8
            }
        };
        (pts, n)
    }

    /// Plan the passes over `source`; `region_m2` is the area of the
    /// declared region (0 when unknown): with a swath configured, the legs
    /// are at least four times its radius long.
    pub fn activate(
        &mut self,
        cfg: &cpt_protocol::config::FlyBy,
        p: V2,
        source: V2,
        region_m2: f64,
        flow: &FlowFrame,
    ) {
        let leg = match cfg.swath_half_width_m {
            Some(_) => cfg
                .leg_length_m
                .max(4.0 * (region_m2.max(0.0) / std::f64::consts::PI).sqrt()),
            None => cfg.leg_length_m,
        };
        let (mut pts, n) = Self::passes(source, flow, cfg.offset_m, leg, cfg.pattern);
        for q in pts.iter_mut() {
            *q = self.area.clamp(*q);
        }
        self.route.set(p, &pts[..n]);
    }

    pub fn step(&mut self, p: V2) -> Proposal {
        match self.route.steer(p, self.capture_m) {
            Some(dir) => Proposal::Steer(dir),
            None => Proposal::Switch(Behavior::GoToHome, SwitchReason::FlyByComplete),
        }
    }
}
