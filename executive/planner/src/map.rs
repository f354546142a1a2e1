//! The source-likelihood map: where the source is, given every detection
//! and non-detection so far (after Pang and Farrell's source-likelihood
//! mapping, with a rise term for a bottom source seen from altitude).
//!
//! Contract:
//! * A fixed grid over the OpArea plus `map.margin_m`, allocated in
//!   [`SourceMap::new`] (the flow history too: a fixed ring);
//!   [`SourceMap::observe`], [`SourceMap::record_flow`] and
//!   [`SourceMap::estimate`] allocate nothing, read no clock and do no I/O.
//!   Same readings, same map, bit for bit.
//! * The path a reading's dye came along: with `history_segment_m`, back
//!   from `p` through the water's displacement since each earlier time
//!   (the flow estimate of every tick, [`SourceMap::record_flow`], taken
//!   as the same everywhere), as straight pieces of at least that length,
//!   on along the oldest piece past the history's start; without it,
//!   straight upflow along the current flow estimate. A cell belongs to
//!   the piece between the bisectors it meets its neighbours at; a cell
//!   two pieces claim (inside a bend) takes the likelier.
//! * The model of one reading at `p`, for a source in cell `s`, with `a`
//!   the distance along that path from `p` to `s` and `c` the distance
//!   across it:
//!   - `a <= 0` or `a > max_range_m` (at most the grid's diagonal): the
//!     source cannot have reached `p`;
//!     a detection there is a false alarm (`p_false`);
//!   - else `P(detect) = p_false + p_d · rise(a) · (σ_i / σ_t) ·
//!     exp(-c² / 2σ_t²)`, with the instantaneous plume width
//!     `σ_i² = near_width² + cross_spread · a`, the width of where it may
//!     be `σ_t² = σ_i² + (a · direction_sigma)²` (the meander), and
//!     `rise(a) = 1 - exp(-(a / L)²)`, the share of on-axis readings that
//!     see a bottom source's dye once it has mixed up to the fluorometer;
//!     `L` and `p_d` follow the measured flow speed, and `L` the
//!     measured altitude above the bed at the reading (see
//!     `cpt_protocol::config::SourceMap`).
//! * One reading per `update_period_s` (a detection if any sample of the
//!   period detected): a detection multiplies each cell's likelihood by
//!   `(P / p_false)^detection_weight`, a non-detection by
//!   `((1 - P) / (1 - p_false))^non_detection_weight` (constants common to
//!   every cell dropped): only cells upflow of the reading within its cone
//!   change. Log-likelihoods, uniform prior. Counting every sample of a
//!   tracked stretch as independent evidence would pile the posterior up
//!   at whatever distance upflow makes one detection most likely, wherever
//!   the source is; one reading per period keeps the detections and the
//!   non-detections that bound the plume's upflow end in proportion.

use cpt_protocol::config::{MissionConfig, SourceMap as MapConfig, MAX_P_DETECT};
use cpt_protocol::{Nanos, MAX_SOURCES};

use super::geometry::V2;

/// The tables are rebuilt when the flow speed changes by more than this
/// fraction.
const TABLE_SPEED_TOLERANCE: f64 = 0.05;
/// Distance step of the precomputed rise and width tables.
const TABLE_STEP_M: f64 = 0.5;
/// Largest table (entries): `max_range_m` is bounded by validation, the
/// table by this.
const MAX_TABLE: usize = 40_000;
/// A reading implicates cells out to this many σ_t across the flow.
const CONE_SIGMAS: f64 = 4.0;
/// Bins of the log-posterior histogram that finds the 95 % region: 0.25
/// nats each, down to 30 nats below the peak (e^-30 of the peak is
/// nothing).
const REGION_BINS: usize = 120;
const REGION_BIN_NATS: f64 = 0.25;
/// Probability mass of the reported region.
pub const REGION_MASS: f64 = 0.95;
/// Entries of the flow history (one per `update_period_s`): at 1 s, over
/// two hours of water, longer than any mission's plume is old.
const HISTORY_LEN: usize = 8192;
/// Most straight pieces of a reading's back-trajectory; past them it goes
/// on straight.
const MAX_PIECES: usize = 256;
/// Readings kept for a rebuild after a declaration (several sources): at
/// one per second, four and a half hours; older ones drop out of it.
const STORE_LEN: usize = 16_384;
/// Readings a rebuild applies per [`SourceMap::catch_up`] (the executive
/// calls it every tick, after the command: about a millisecond of work).
pub const REBUILD_PER_CALL: usize = 32;
/// A detection counts toward the next source's `min_detections` when the
/// declared sources leave at least this share of the chance that it is
/// not theirs (`q_D` below).
const UNEXPLAINED_Q: f64 = 0.5;

/// A detection starts no track when the declared sources' plumes, as wide
/// as the map's (`direction_sigma_deg`), leave less than this share of
/// the chance that it is another's (`SourceMap::explained_at`): the
/// declared plume need only be a likely cause, not the likeliest. Over
/// two_sources seeds 50001-50200: 0.5 found 71 % of the sources (the
/// vehicle kept tracking the meandering edges of a declared plume), 0.7
/// 86.5 %, 0.8 90.8 %, 0.85 90.2 %, 0.95 86.5 % (a second plume hidden).
const TRACK_GATE_Q: f64 = 0.8;
/// [`SourceMap::leg_information`]: the points of a leg, this far apart (a
/// plume crossing's width: nearer points would count one crossing twice,
/// as independent chances).
pub const LEG_POINT_SPACING_M: f64 = 6.0;
/// ... and the cells it weighs: those within this many nats of the peak.
const LEG_WEIGHT_NATS: f64 = 8.0;

/// Points of one leg at most (a 380 m leg at the spacing).
const LEG_MAX_POINTS: usize = 64;

/// `-p ln p`, the term of an outcome of probability `p` in an entropy
/// (nats).
fn entropy_term(p: f64) -> f64 {
    if p > 0.0 {
        -p * p.ln()
    } else {
        0.0
    }
}

/// Two successive pieces turning by more than this (cosine below it) meet
/// at the later piece's normal rather than their bisector, which would
/// fold over itself.
const MIN_MITRE_COS: f64 = -0.5;

/// The water's displacement since the first record, one entry per period:
/// the back-trajectory of a reading at `t` to an earlier time `t'` is the
/// difference of their entries (the flow taken as the same everywhere, as
/// the vehicle measures it). Fixed capacity; the oldest entries are
/// overwritten.
#[derive(Clone, Debug)]
struct FlowHistory {
    displacement: Vec<V2>,
    /// Next entry to write, and entries held.
    head: usize,
    len: usize,
    total: V2,
    last: Option<Nanos>,
    next: Nanos,
    period: Nanos,
    /// Entries ever written.
    writes: u64,
}

/// The history as it stood when a reading was applied: a rebuild traces
/// the reading back through the same water.
#[derive(Clone, Copy, Debug)]
struct HistoryView {
    head: usize,
    len: usize,
    total: V2,
    writes: u64,
}

impl FlowHistory {
    fn new(period_s: f64) -> FlowHistory {
        FlowHistory {
            displacement: vec![V2::zeros(); HISTORY_LEN],
            head: 0,
            len: 0,
            total: V2::zeros(),
            last: None,
            next: Nanos::ZERO,
            period: Nanos::from_secs_f64(period_s),
            writes: 0,
        }
    }

    fn view(&self) -> HistoryView {
        HistoryView {
            head: self.head,
            len: self.len,
            total: self.total,
            writes: self.writes,
        }
    }

    /// The flow `flow` (m/s) measured at `t`: it has carried the water
    /// since the last entry.
    fn record(&mut self, t: Nanos, flow: V2) {
        if !(flow.x.is_finite() && flow.y.is_finite()) || t < self.next {
            return;
        }
        if let Some(last) = self.last {
            self.total += flow * t.saturating_sub(last).as_secs_f64();
        }
        self.last = Some(t);
        self.next = t.saturating_add(self.period);
        self.displacement[self.head] = self.total;
        self.head = (self.head + 1) % HISTORY_LEN;
        self.len = (self.len + 1).min(HISTORY_LEN);
        self.writes += 1;
    }

    /// The entries of `view` from the newest back, as far as they have not
    /// been overwritten since.
    fn newest_first(&self, view: HistoryView) -> impl Iterator<Item = V2> + '_ {
        let since = (self.writes - view.writes).min(HISTORY_LEN as u64) as usize;
        let len = view.len.min(HISTORY_LEN - since);
        (1..=len).map(move |k| self.displacement[(view.head + HISTORY_LEN - k) % HISTORY_LEN])
    }
}

/// One reading as the map took it, for a rebuild.
#[derive(Clone, Copy, Debug)]
struct Stored {
    p: V2,
    altitude_m: Option<f64>,
    detected: bool,
    flow: V2,
    history: HistoryView,
}

/// A declared source as the map explains readings with it: its position
/// and the radius of its region.
#[derive(Clone, Copy, Debug)]
struct Explainer {
    at: V2,
    radius_m: f64,
}

/// One straight piece of a reading's back-trajectory: from `from` (at
/// `a0` metres along the path from the reading) a `length` upflow along
/// `dir`; `start` and `end` are the normals of the lines that bound its
/// cells (the bisectors with its neighbours).
#[derive(Clone, Copy, Debug)]
struct Piece {
    from: V2,
    dir: V2,
    a0: f64,
    length: f64,
    start: V2,
    end: V2,
}

/// The map's estimate of the source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapEstimate {
    /// Maximum a posteriori: the centre of the most likely cell.
    pub map: V2,
    /// Posterior mean.
    pub mean: V2,
    /// Area of the smallest set of cells holding 95 % of the posterior
    /// tempered by `map.region_tempering`.
    pub region_m2: f64,
    /// Log-posterior (relative to the peak) at and above which a cell is
    /// in the region.
    pub region_floor: f64,
    /// Readings taken: detections and non-detections.
    pub detections: u32,
    pub non_detections: u32,
    /// Log evidence (nats) for a source somewhere on the grid (uniform
    /// prior over its cells) against none: every cell's log-likelihood is
    /// relative to "no source" (a reading no source explains is a false
    /// alarm or a miss), so this is the log of their mean likelihood.
    pub evidence_nats: f64,
    /// `1 / (1 + e^-evidence)`: the probability of a source against none,
    /// at even prior odds.
    pub confidence: f64,
}

/// A copy of the map for plots and logs (allocates: not for the loop).
#[derive(Clone, Debug, PartialEq)]
pub struct MapSnapshot {
    /// South-west corner of the grid.
    pub origin: V2,
    pub nx: usize,
    pub ny: usize,
    pub cell_m: f64,
    /// Posterior of each cell relative to the most likely (1 at the peak),
    /// row-major from the south-west corner, x fastest.
    pub relative: Vec<f64>,
    /// Cells in the reported 95 % region, same order.
    pub in_region: Vec<bool>,
    pub estimate: Option<MapEstimate>,
}

#[derive(Clone, Debug)]
pub struct SourceMap {
    cfg: MapConfig,
    /// How far upflow a reading implicates cells: `max_range_m`, at most
    /// the grid's diagonal.
    range_m: f64,
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    logp: Vec<f64>,
    /// rise(a) · σ_i/σ_t · p_detect, and 1/(2σ_t²), per TABLE_STEP_M.
    gain: Vec<f64>,
    inv_two_var: Vec<f64>,
    /// The same for the declared sources' plumes, with
    /// `explain_direction_sigma_deg`.
    explain_gain: Vec<f64>,
    explain_inv_two_var: Vec<f64>,
    /// The flow speed and the altitude the tables were made for.
    table_speed: f64,
    table_altitude: f64,
    /// Cone half-width CONE_SIGMAS · σ_t at the far end.
    max_half_width_m: f64,
    next_reading: Nanos,
    /// The first detection of the period: where, and at what altitude.
    pending_detection: Option<(V2, Option<f64>)>,
    detections: u32,
    non_detections: u32,
    peak: f64,
    estimate: Option<MapEstimate>,
    /// The estimate was last more than `stable_m` from here, at this time.
    anchor: Option<(V2, Nanos)>,
    hist: [f64; REGION_BINS],
    /// Log of the density the region is drawn from (the tempered
    /// posterior, blurred by the navigation error), relative to its peak,
    /// as of the last estimate; and a grid of scratch for the blur.
    region_logp: Vec<f64>,
    /// The floor of the declared estimate's region, kept by
    /// [`SourceMap::explain`] for `in_region` until the next estimate.
    declared_floor: Option<f64>,
    scratch: Vec<f64>,
    /// The navigation error's Gaussian, one side, in cells (empty: none).
    kernel: Vec<f64>,
    history: FlowHistory,
    /// The pieces of the reading being applied, and the most likely
    /// detection probability each cell is given by them (0: untouched).
    pieces: Vec<Piece>,
    implied: Vec<f64>,
    /// Several sources: every reading taken (a ring of STORE_LEN; empty
    /// for one source), how many were ever stored, and how many of them
    /// the grid holds (fewer while it is rebuilt).
    store: Vec<Stored>,
    stored: u64,
    applied: u64,
    /// The declared sources, which explain readings, and the cells within
    /// `source_separation_m` of one (no further source is sought there).
    explainers: [Explainer; MAX_SOURCES],
    n_explainers: usize,
    excluded: Vec<bool>,
    /// Detecting readings the declared sources explain.
    explained_detections: u32,
}

impl SourceMap {
    /// The map of a mission with a `[map]` section; `None` without one.
    pub fn new(cfg: &MissionConfig) -> Option<SourceMap> {
        let m = cfg.map?;
        let multi = cfg.declaration.max_sources > 1;
        let a = &cfg.oparea;
        let x0 = a.x_min_m - m.margin_m;
        let y0 = a.y_min_m - m.margin_m;
        let nx = ((a.x_max_m + m.margin_m - x0) / m.cell_m).ceil().max(1.0) as usize;
        let ny = ((a.y_max_m + m.margin_m - y0) / m.cell_m).ceil().max(1.0) as usize;
        // No cell of the grid is farther from a reading than its diagonal:
        // a longer reach changes nothing but the cost.
        let range_m = m
            .max_range_m
            .min((nx as f64 * m.cell_m).hypot(ny as f64 * m.cell_m));
        let n_table = ((range_m / TABLE_STEP_M).ceil() as usize + 2).min(MAX_TABLE);
        let theta = m.direction_sigma_deg.to_radians();
        let far = range_m;
        let far_var = m.near_width_m * m.near_width_m
            + m.cross_spread_m2_per_m * far
            + (far * theta) * (far * theta);
        Some(SourceMap {
            cfg: m,
            range_m,
            x0,
            y0,
            nx,
            ny,
            logp: vec![0.0; nx * ny],
            gain: vec![0.0; n_table],
            inv_two_var: vec![0.0; n_table],
            explain_gain: vec![0.0; if multi { n_table } else { 0 }],
            explain_inv_two_var: vec![0.0; if multi { n_table } else { 0 }],
            table_speed: 0.0,
            table_altitude: 0.0,
            max_half_width_m: CONE_SIGMAS * far_var.sqrt(),
            next_reading: Nanos::ZERO,
            pending_detection: None,
            detections: 0,
            non_detections: 0,
            peak: 0.0,
            estimate: None,
            anchor: None,
            hist: [0.0; REGION_BINS],
            region_logp: vec![f64::NEG_INFINITY; nx * ny],
            declared_floor: None,
            scratch: vec![0.0; nx * ny],
            kernel: navigation_kernel(m.navigation_sigma_m / m.cell_m),
            history: FlowHistory::new(m.update_period_s),
            pieces: Vec::with_capacity(MAX_PIECES),
            implied: vec![0.0; nx * ny],
            store: Vec::with_capacity(if multi { STORE_LEN } else { 0 }),
            stored: 0,
            applied: 0,
            explainers: [Explainer {
                at: V2::zeros(),
                radius_m: 0.0,
            }; MAX_SOURCES],
            n_explainers: 0,
            excluded: vec![false; if multi { nx * ny } else { 0 }],
            explained_detections: 0,
        })
    }

    /// Cells along x and y, and the side of one.
    pub fn shape(&self) -> (usize, usize, f64) {
        (self.nx, self.ny, self.cfg.cell_m)
    }

    /// South-west corner of the grid.
    pub fn origin(&self) -> V2 {
        V2::new(self.x0, self.y0)
    }

    /// Log-posterior of every cell (row-major from the south-west corner,
    /// x fastest), up to a constant.
    pub fn log_posterior(&self) -> &[f64] {
        &self.logp
    }

    fn centre(&self, i: usize, j: usize) -> V2 {
        V2::new(
            self.x0 + (i as f64 + 0.5) * self.cfg.cell_m,
            self.y0 + (j as f64 + 0.5) * self.cfg.cell_m,
        )
    }

    /// Take one sample at `p` (navigation position) with the flow estimate
    /// `flow` (m/s). The samples of one `update_period_s` make one reading:
    /// a detection at the first detecting sample's position if any
    /// detected, else a non-detection at the last position. Readings are
    /// weighted alike (`detection_weight`, `non_detection_weight`): each is
    /// one look at the plume, however many samples it spans. `altitude_m`
    /// is the measured altitude above the bed (`None`: unknown, taken as
    /// `reference_altitude_m`). Returns true when the map changed.
    pub fn observe(
        &mut self,
        t: Nanos,
        p: V2,
        altitude_m: Option<f64>,
        detected: bool,
        flow: V2,
    ) -> bool {
        let speed = flow.norm();
        if !(speed.is_finite() && speed > 0.0 && p.x.is_finite() && p.y.is_finite()) {
            return false;
        }
        let altitude_m = altitude_m.filter(|h| h.is_finite() && *h >= 0.0);
        if detected && self.pending_detection.is_none() {
            self.pending_detection = Some((p, altitude_m));
        }
        if t < self.next_reading {
            return false;
        }
        self.next_reading = t.saturating_add(Nanos::from_secs_f64(self.cfg.update_period_s));
        let (at, h, hit) = match self.pending_detection.take() {
            Some((q, h)) => (q, h, true),
            None => (p, altitude_m, false),
        };
        let history = self.history.view();
        if self.store.capacity() == 0 {
            self.apply(at, h, hit, flow, history);
            return true;
        }
        let r = Stored {
            p: at,
            altitude_m: h,
            detected: hit,
            flow,
            history,
        };
        let slot = (self.stored % STORE_LEN as u64) as usize;
        if slot < self.store.len() {
            self.store[slot] = r;
        } else {
            self.store.push(r);
        }
        self.stored += 1;
        self.catch_up();
        true
    }

    /// Apply stored readings the grid does not hold yet, at most
    /// [`REBUILD_PER_CALL`]: one in the course of a search, the backlog
    /// while the grid is rebuilt after a declaration. Allocation-free.
    pub fn catch_up(&mut self) {
        let oldest = self.stored.saturating_sub(STORE_LEN as u64);
        self.applied = self.applied.max(oldest);
        for _ in 0..REBUILD_PER_CALL {
            if self.applied >= self.stored {
                break;
            }
            let r = self.store[(self.applied % STORE_LEN as u64) as usize];
            self.apply(r.p, r.altitude_m, r.detected, r.flow, r.history);
            self.applied += 1;
        }
    }

    /// The grid is being rebuilt after a declaration: it does not hold
    /// every reading yet, and no estimate is made.
    pub fn rebuilding(&self) -> bool {
        self.applied < self.stored
    }

    /// Rebuild the rise and width tables for flow speed `u` and altitude
    /// `h` when either has changed by more than TABLE_SPEED_TOLERANCE
    /// since they were made.
    fn tables_for(&mut self, u: f64, h: f64) {
        let near =
            |now: f64, made: f64| made > 0.0 && (now / made - 1.0).abs() <= TABLE_SPEED_TOLERANCE;
        if near(u, self.table_speed) && near(h, self.table_altitude) {
            return;
        }
        self.table_speed = u;
        self.table_altitude = h;
        let m = &self.cfg;
        let ratio = u / m.reference_speed_mps;
        let rise_l = m.rise_length_m
            * ratio.powf(m.rise_speed_exponent)
            * (h / m.reference_altitude_m).powf(m.rise_altitude_exponent);
        let pd = (m.p_detect * ratio.powf(m.p_detect_speed_exponent)).min(MAX_P_DETECT);
        let theta = m.direction_sigma_deg.to_radians();
        let theta_x = m.explain_direction_sigma_deg.to_radians();
        for k in 0..self.gain.len() {
            let dist = k as f64 * TABLE_STEP_M;
            let var_i = m.near_width_m * m.near_width_m + m.cross_spread_m2_per_m * dist;
            let var_t = var_i + (dist * theta) * (dist * theta);
            // The rise length is uncertain (the vehicle's altitude, the
            // mixing): the share is averaged over L / spread, L and
            // L · spread.
            let rise = if rise_l > 0.0 {
                let f = m.rise_length_spread;
                [rise_l / f, rise_l, rise_l * f]
                    .iter()
                    .map(|l| 1.0 - (-(dist / l) * (dist / l)).exp())
                    .sum::<f64>()
                    / 3.0
            } else {
                1.0
            };
            self.gain[k] = pd * rise * (var_i / var_t).sqrt();
            self.inv_two_var[k] = 0.5 / var_t;
            if k < self.explain_gain.len() {
                let var_x = var_i + (dist * theta_x) * (dist * theta_x);
                self.explain_gain[k] = pd * rise * (var_i / var_x).sqrt();
                self.explain_inv_two_var[k] = 0.5 / var_x;
            }
        }
    }

    /// Record the flow estimate of a tick, listening or not: the history a
    /// reading's back-trajectory follows (with `history_segment_m`). Call
    /// it before the tick's [`SourceMap::observe`].
    pub fn record_flow(&mut self, t: Nanos, flow: V2) {
        if self.cfg.history_segment_m.is_some() {
            self.history.record(t, flow);
        }
    }

    /// The back-trajectory of a reading at `p` into `self.pieces`, out to
    /// `range_m`: straight upflow along `down` without a history; else
    /// back through the recorded displacement of the water in pieces of
    /// at least `history_segment_m`, then on along the oldest piece.
    fn trace_back(&mut self, p: V2, down: V2, view: HistoryView) {
        self.pieces.clear();
        let range = self.range_m;
        let (mut from, mut a, mut dir) = (p, 0.0, -down);
        let push = |pieces: &mut Vec<Piece>, from: V2, dir: V2, a0: f64, length: f64| {
            pieces.push(Piece {
                from,
                dir,
                a0,
                length,
                start: dir,
                end: dir,
            })
        };
        if let Some(segment_m) = self.cfg.history_segment_m {
            let newest = view.total;
            for d in self.history.newest_first(view) {
                if a >= range || self.pieces.len() + 1 >= MAX_PIECES {
                    break;
                }
                // Where the water at the reading was at that entry's time.
                let step = p - (newest - d) - from;
                let chord = step.norm();
                if chord < segment_m {
                    continue;
                }
                let u = step / chord;
                let length = chord.min(range - a);
                push(&mut self.pieces, from, u, a, length);
                from += u * length;
                a += length;
                dir = u;
            }
        }
        if a < range {
            push(&mut self.pieces, from, dir, a, range - a);
        }
        for k in 1..self.pieces.len() {
            let (a, b) = (self.pieces[k - 1].dir, self.pieces[k].dir);
            if a.dot(&b) < MIN_MITRE_COS {
                // The water turned back on itself: each piece keeps its
                // own square ends (the cells both claim take the likelier,
                // those neither does lie outside the turn).
                self.pieces[k - 1].end = a;
                self.pieces[k].start = b;
            } else {
                let n = mitre(a, b);
                self.pieces[k - 1].end = n;
                self.pieces[k].start = n;
            }
        }
    }

    fn apply(
        &mut self,
        p: V2,
        altitude_m: Option<f64>,
        detected: bool,
        flow: V2,
        history: HistoryView,
    ) {
        let speed = flow.norm();
        // A vehicle on the bed sees the source's dye at once; keep the
        // tables finite.
        let h = altitude_m
            .unwrap_or(self.cfg.reference_altitude_m)
            .max(0.01);
        self.tables_for(speed, h);
        let down = flow / speed;
        self.trace_back(p, down, history);
        let cell = self.cfg.cell_m;
        let pf = self.cfg.p_false;
        let theta = self.cfg.direction_sigma_deg.to_radians();
        let (near, spread) = (self.cfg.near_width_m, self.cfg.cross_spread_m2_per_m);
        let half_width =
            |a: f64| CONE_SIGMAS * (near * near + spread * a + (a * theta) * (a * theta)).sqrt();
        // Cells touched, as [i0, i1) x [j0, j1).
        let (mut ti0, mut ti1, mut tj0, mut tj1) = (self.nx, 0, self.ny, 0);
        let n = self.pieces.len();
        for k in 0..n {
            let pc = self.pieces[k];
            let (first, fin) = (k == 0, k + 1 == n);
            let to = pc.from + pc.dir * pc.length;
            let perp = V2::new(-pc.dir.y, pc.dir.x);
            // On the outside of a bend the piece's cells reach past its end
            // by up to the width times tan(half the turn), where the cone
            // is wider (the bisectors turn by at most 120 degrees: twice
            // the width at most).
            let w = if fin {
                self.max_half_width_m
            } else {
                let turn_cos = pc.dir.dot(&self.pieces[k + 1].dir).clamp(-1.0, 1.0);
                let tan_half = if turn_cos < MIN_MITRE_COS {
                    0.0
                } else {
                    ((1.0 - turn_cos) / (1.0 + turn_cos)).sqrt()
                };
                let at_end = half_width(pc.a0 + pc.length);
                half_width(pc.a0 + pc.length + tan_half * at_end)
            };
            let reach = [pc.from, to].map(|q| {
                [
                    q + (perp + pc.dir * 2.0) * w,
                    q - (perp + pc.dir * 2.0) * w,
                    q + (perp - pc.dir * 2.0) * w,
                    q - (perp - pc.dir * 2.0) * w,
                ]
            });
            let (lo_y, hi_y) = reach
                .iter()
                .flatten()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                    (lo.min(q.y), hi.max(q.y))
                });
            let row = |y: f64| ((y - self.y0) / cell).floor().clamp(0.0, self.ny as f64) as usize;
            let (j0, j1) = (row(lo_y), (row(hi_y) + 1).min(self.ny));
            for j in j0..j1 {
                let y = self.y0 + (j as f64 + 0.5) * cell;
                // The row's cells inside the four lines, as x bounds.
                let Some((lo_x, hi_x)) = [
                    (pc.start, pc.from, 0.0),
                    (-pc.end, to, 0.0),
                    (perp, pc.from, -w),
                    (-perp, pc.from, -w),
                ]
                .iter()
                .try_fold((f64::NEG_INFINITY, f64::INFINITY), |b, &(nrm, at, off)| {
                    row_bound(b, nrm, at, off, y)
                }) else {
                    continue;
                };
                let col = |x: f64| ((x - self.x0) / cell - 0.5).clamp(-1.0, self.nx as f64);
                let i0 = (col(lo_x).floor() as i64).max(0) as usize;
                let i1 = ((col(hi_x).ceil() as i64 + 1).max(0) as usize).min(self.nx);
                for i in i0..i1 {
                    let s = self.centre(i, j);
                    let tables = (&self.gain[..], &self.inv_two_var[..]);
                    let Some(prob) = self.piece_prob(&pc, first, fin, to, perp, s, tables) else {
                        continue;
                    };
                    let best = &mut self.implied[j * self.nx + i];
                    if prob > *best {
                        *best = prob;
                    }
                    ti0 = ti0.min(i);
                    ti1 = ti1.max(i + 1);
                    tj0 = tj0.min(j);
                    tj1 = tj1.max(j + 1);
                }
            }
        }
        // The chance that no declared source's plume made this reading
        // detect, relative to no plume at all: q_D = prod (1 - P_d) /
        // (1 - p_false), P_d the likeliest detection probability over the
        // declared source's region.
        let q_d = self.unexplained_share();
        if detected {
            if q_d >= UNEXPLAINED_Q {
                self.detections += 1;
            } else {
                self.explained_detections += 1;
            }
        } else {
            self.non_detections += 1;
        }
        let (wd, wnd) = (self.cfg.detection_weight, self.cfg.non_detection_weight);
        let ln_pf = pf.ln();
        let ln_1pf = (1.0 - pf).ln();
        // A detection with declared sources: P(detect | s, D) = 1 - (1 -
        // p_false) q_D q_s against P(detect | D) = 1 - (1 - p_false) q_D
        // (q_s = (1 - P_s) / (1 - p_false)), which is P_s / p_false with
        // none declared. A non-detection's ratio, q_s, does not depend on
        // them.
        let base = 1.0 - (1.0 - pf) * q_d;
        let ln_base = base.ln();
        for j in tj0..tj1 {
            for i in ti0..ti1 {
                let at = j * self.nx + i;
                let prob = std::mem::take(&mut self.implied[at]);
                if prob <= 0.0 {
                    continue;
                }
                let cell_logp = &mut self.logp[at];
                if detected {
                    if self.n_explainers == 0 {
                        *cell_logp += wd * (prob.ln() - ln_pf);
                    } else {
                        let q_s = (1.0 - prob) / (1.0 - pf);
                        *cell_logp += wd * ((1.0 - (1.0 - pf) * q_d * q_s).ln() - ln_base);
                    }
                } else {
                    *cell_logp += wnd * ((1.0 - prob).ln() - ln_1pf);
                }
            }
        }
    }

    /// The detection probability piece `pc` of the back-trajectory gives a
    /// source at `s` (`None` outside the piece or its cone); `first` and
    /// `fin`: the first and the last piece; `to` its far end and `perp`
    /// its normal.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn piece_prob(
        &self,
        pc: &Piece,
        first: bool,
        fin: bool,
        to: V2,
        perp: V2,
        s: V2,
        (gain, inv_two_var): (&[f64], &[f64]),
    ) -> Option<f64> {
        let d = s - pc.from;
        let along = d.dot(&pc.dir);
        if first {
            if along <= 0.0 {
                return None;
            }
        } else if d.dot(&pc.start) < 0.0 {
            return None;
        }
        let a = pc.a0 + along;
        if a <= 0.0 || a > self.range_m {
            return None;
        }
        if !fin && (s - to).dot(&pc.end) > 0.0 {
            return None;
        }
        let c = d.dot(&perp);
        let t = ((a / TABLE_STEP_M) as usize).min(gain.len() - 1);
        let q = c * c * inv_two_var[t];
        if q > 0.5 * CONE_SIGMAS * CONE_SIGMAS {
            return None;
        }
        Some((self.cfg.p_false + gain[t] * (-q).exp()).min(0.999))
    }

    /// Whether the declared sources explain a detection at `p` now (with
    /// the flow `flow`): their plumes, as wide as the map's, leave less
    /// than `TRACK_GATE_Q` of the chance that it is another's. False with
    /// none declared. Reads the map's model (the same back-trajectory and
    /// regions), for the detections that would start
    /// a track: a plume already declared is not tracked again. A
    /// detection within `source_separation_m` of a declared source is
    /// explained too: no further source is sought there (its cells are
    /// excluded), and the dye around a source, not yet risen to the
    /// vehicle, is what the rise model explains least.
    pub fn explained_at(&mut self, p: V2, flow: V2) -> bool {
        let sep = self.cfg.source_separation_m;
        if self.explainers[..self.n_explainers]
            .iter()
            .any(|e| (p - e.at).norm() <= sep)
        {
            return true;
        }
        let speed = flow.norm();
        if self.n_explainers == 0 || !(speed.is_finite() && speed > 0.0) {
            return false;
        }
        // The tables of the last reading (a second old at most): making
        // them here would change what the next reading is given.
        if self.table_speed <= 0.0 {
            return false;
        }
        self.trace_back(p, flow / speed, self.history.view());
        // The map's own plume width (`direction_sigma_deg`): as wide as
        // the map looks for a source, so dye it would credit a declared
        // source with is not chased again (the evidence for a further
        // source keeps the narrower explaining plume), and a looser share
        // than the map's (TRACK_GATE_Q).
        let tables = (&self.gain[..], &self.inv_two_var[..]);
        self.unexplained_share_by(tables, self.cfg.direction_sigma_deg) < TRACK_GATE_Q
    }

    /// What flying the straight leg `a` -> `b` is expected to tell the map
    /// about where the source is (nats): the mutual information between
    /// the source's cell, drawn from the posterior, and the leg's outcome,
    /// where along it the first detection comes (at which of its points,
    /// every [`LEG_POINT_SPACING_M`]) or none. Where a crossing comes tells
    /// where across the flow the plume lies; where a leg up the plume
    /// first meets it, how far up the source is. A cell's chance of a
    /// detection at each point comes from the map's own plume (its tables,
    /// in the flow `down`, a unit vector). 0 before the map has tables or
    /// an estimate. Allocation-free; cells below [`LEG_WEIGHT_NATS`] of
    /// the peak and those excluded are left out.
    pub fn leg_information(&self, a: V2, b: V2, down: V2) -> f64 {
        if self.table_speed <= 0.0 || self.estimate.is_none() || !self.peak.is_finite() {
            return 0.0;
        }
        let perp = V2::new(-down.y, down.x);
        let n_pts =
            (((b - a).norm() / LEG_POINT_SPACING_M).ceil() as usize + 1).clamp(2, LEG_MAX_POINTS);
        let step = (b - a) / (n_pts - 1) as f64;
        let last = self.gain.len() - 1;
        let limit = 0.5 * CONE_SIGMAS * CONE_SIGMAS;
        let pf = self.cfg.p_false;
        // The outcomes' mass over the posterior: first detection at point
        // k (k < n_pts), or none (k = n_pts).
        let mut mass = [0.0; LEG_MAX_POINTS + 1];
        let (mut z, mut h_cond) = (0.0, 0.0);
        for j in 0..self.ny {
            for i in 0..self.nx {
                let k = j * self.nx + i;
                let l = self.logp[k] - self.peak;
                if l < -LEG_WEIGHT_NATS || self.excluded.get(k).copied().unwrap_or(false) {
                    continue;
                }
                let w = l.exp();
                let src = self.centre(i, j);
                let mut silent = 1.0;
                let mut h = 0.0;
                for (n, m) in mass[..n_pts].iter_mut().enumerate() {
                    let d = a + step * n as f64 - src;
                    let along = d.dot(&down);
                    let mut p = pf;
                    if along > 0.0 {
                        let t = ((along / TABLE_STEP_M) as usize).min(last);
                        let c = d.dot(&perp);
                        let q = c * c * self.inv_two_var[t];
                        if q < limit {
                            p = (pf + self.gain[t] * (-q).exp()).min(0.999);
                        }
                    }
                    let first = silent * p;
                    *m += w * first;
                    h += entropy_term(first);
                    silent *= 1.0 - p;
                }
                mass[n_pts] += w * silent;
                h += entropy_term(silent);
                z += w;
                h_cond += w * h;
            }
        }
        if z <= 0.0 {
            return 0.0;
        }
        let h_marginal: f64 = mass[..=n_pts].iter().map(|m| entropy_term(m / z)).sum();
        (h_marginal - h_cond / z).max(0.0)
    }

    /// `q_D` of the reading whose back-trajectory `pieces` holds (1 with
    /// no source declared): for each declared source, the likeliest
    /// detection probability over the cells of its region, by the
    /// declared plumes' model (`explain_direction_sigma_deg`).
    fn unexplained_share(&self) -> f64 {
        let tables = (&self.explain_gain[..], &self.explain_inv_two_var[..]);
        self.unexplained_share_by(tables, self.cfg.explain_direction_sigma_deg)
    }

    /// [`SourceMap::unexplained_share`] by the plume of `tables` (gain and
    /// 1/(2σ_t²)), whose flow-direction uncertainty is `sigma_deg`.
    fn unexplained_share_by(&self, tables: (&[f64], &[f64]), sigma_deg: f64) -> f64 {
        let pf = self.cfg.p_false;
        let cell = self.cfg.cell_m;
        let n = self.pieces.len();
        let theta = sigma_deg.to_radians();
        let (near, spread) = (self.cfg.near_width_m, self.cfg.cross_spread_m2_per_m);
        let mut q = 1.0;
        for e in &self.explainers[..self.n_explainers] {
            let r = e.radius_m;
            let col = |x: f64| ((x - self.x0) / cell).floor().clamp(0.0, self.nx as f64) as usize;
            let row = |y: f64| ((y - self.y0) / cell).floor().clamp(0.0, self.ny as f64) as usize;
            let (i0, i1) = (col(e.at.x - r), (col(e.at.x + r) + 1).min(self.nx));
            let (j0, j1) = (row(e.at.y - r), (row(e.at.y + r) + 1).min(self.ny));
            let mut p_d = pf;
            for (k, pc) in self.pieces.iter().enumerate() {
                let to = pc.from + pc.dir * pc.length;
                // Pieces whose cone cannot reach the region are skipped.
                let along = (e.at - pc.from).dot(&pc.dir).clamp(0.0, pc.length);
                let a = pc.a0 + pc.length;
                let reach = CONE_SIGMAS
                    * (near * near + spread * a + (a * theta) * (a * theta)).sqrt()
                    + 2.0 * r
                    + 2.0 * cell;
                if (e.at - (pc.from + pc.dir * along)).norm() > reach {
                    continue;
                }
                let perp = V2::new(-pc.dir.y, pc.dir.x);
                for j in j0..j1 {
                    for i in i0..i1 {
                        let s = self.centre(i, j);
                        if (s - e.at).norm() > r {
                            continue;
                        }
                        if let Some(prob) =
                            self.piece_prob(pc, k == 0, k + 1 == n, to, perp, s, tables)
                        {
                            p_d = p_d.max(prob);
                        }
                    }
                }
            }
            q *= (1.0 - p_d) / (1.0 - pf);
        }
        q
    }

    /// A source was declared (several sources): from now on the readings
    /// it accounts for are explained, and no further source is sought
    /// within `source_separation_m` of it. The grid is rebuilt from every
    /// stored reading, [`REBUILD_PER_CALL`] per [`SourceMap::catch_up`];
    /// until it holds them all there is no estimate. Allocation-free.
    pub fn explain(&mut self, at: V2, region_m2: f64) {
        if self.store.capacity() == 0 || self.n_explainers >= MAX_SOURCES {
            return;
        }
        let sep = self.cfg.source_separation_m;
        let radius_m = (region_m2.max(0.0) / std::f64::consts::PI)
            .sqrt()
            .clamp(self.cfg.cell_m, sep.max(self.cfg.cell_m));
        self.explainers[self.n_explainers] = Explainer { at, radius_m };
        self.n_explainers += 1;
        for j in 0..self.ny {
            for i in 0..self.nx {
                if (self.centre(i, j) - at).norm() <= sep {
                    self.excluded[j * self.nx + i] = true;
                }
            }
        }
        // The region stays readable until the next estimate replaces it.
        self.declared_floor = self.estimate.map(|e| e.region_floor);
        self.logp.fill(0.0);
        self.detections = 0;
        self.non_detections = 0;
        self.explained_detections = 0;
        self.estimate = None;
        self.anchor = None;
        // The tables evolve with the readings as they did the first time.
        self.table_speed = 0.0;
        self.table_altitude = 0.0;
        self.applied = 0;
    }

    /// Sources the map explains readings with.
    pub fn explained_sources(&self) -> usize {
        self.n_explainers
    }

    /// Detecting readings the declared sources explain (not counted in
    /// the estimate's `detections`).
    pub fn explained_detections(&self) -> u32 {
        self.explained_detections
    }

    /// Recompute the estimate (every cell: call it at a low rate) and
    /// follow its stability. `t` is the sample time.
    pub fn update_estimate(&mut self, t: Nanos) -> Option<MapEstimate> {
        // Cells near a declared source are that source: the estimate is
        // of the next one, among the others.
        let excluded = |k: usize| self.excluded.get(k).copied().unwrap_or(false);
        let peak = self
            .logp
            .iter()
            .enumerate()
            .filter(|(k, _)| !excluded(*k))
            .map(|(_, l)| *l)
            .fold(f64::NEG_INFINITY, f64::max);
        if !peak.is_finite() {
            self.estimate = None;
            return None;
        }
        self.peak = peak;
        let (mut z, mut sx, mut sy) = (0.0, 0.0, 0.0);
        let mut included = 0usize;
        let kappa = self.cfg.region_tempering;
        let mut best = None;
        for j in 0..self.ny {
            for i in 0..self.nx {
                let k = j * self.nx + i;
                if excluded(k) {
                    self.region_logp[k] = 0.0;
                    continue;
                }
                included += 1;
                let l = self.logp[k] - peak;
                if l == 0.0 && best.is_none() {
                    best = Some((i, j));
                }
                let w = l.exp();
                let c = self.centre(i, j);
                z += w;
                sx += w * c.x;
                sy += w * c.y;
                // The region's density: the tempered posterior ...
                self.region_logp[k] = (l * kappa).exp();
            }
        }
        // ... blurred by the navigation error, then as logs relative to
        // its peak.
        self.blur_region_density();
        let top = self.region_logp.iter().copied().fold(0.0, f64::max);
        self.hist = [0.0; REGION_BINS];
        let mut zt = 0.0;
        for v in self.region_logp.iter_mut() {
            let w = *v;
            *v = (w / top).ln();
            let b = ((-*v / REGION_BIN_NATS) as usize).min(REGION_BINS - 1);
            zt += w;
            self.hist[b] += w;
        }
        // Smallest set holding REGION_MASS: the top bins, whole.
        let mut mass = 0.0;
        let mut floor_bin = REGION_BINS - 1;
        for (b, m) in self.hist.iter().enumerate() {
            mass += m;
            if mass >= REGION_MASS * zt {
                floor_bin = b;
                break;
            }
        }
        let region_floor = -((floor_bin + 1) as f64) * REGION_BIN_NATS;
        let cells = self
            .region_logp
            .iter()
            .filter(|&&l| l > region_floor)
            .count();
        let cell = self.cfg.cell_m;
        let best = best.unwrap_or((0, 0));
        let evidence_nats = peak + (z / included.max(1) as f64).ln();
        let est = MapEstimate {
            map: self.centre(best.0, best.1),
            mean: V2::new(sx / z, sy / z),
            region_m2: cells as f64 * cell * cell,
            region_floor,
            detections: self.detections,
            non_detections: self.non_detections,
            evidence_nats,
            confidence: 1.0 / (1.0 + (-evidence_nats).exp()),
        };
        match self.anchor {
            Some((at, _)) if (est.mean - at).norm() <= self.cfg.stable_m => {}
            _ => self.anchor = Some((est.mean, t)),
        }
        self.estimate = Some(est);
        self.estimate
    }

    /// Blur `region_logp` (linear weights here) by the navigation kernel,
    /// along x then y, truncated at the grid's edges.
    fn blur_region_density(&mut self) {
        if self.kernel.is_empty() {
            return;
        }
        let (nx, ny) = (self.nx, self.ny);
        // Rows (x, stride 1) into the scratch, then columns (y, stride
        // nx) back.
        convolve(
            &self.region_logp,
            &mut self.scratch,
            &self.kernel,
            nx,
            1,
            ny,
            nx,
        );
        convolve(
            &self.scratch,
            &mut self.region_logp,
            &self.kernel,
            ny,
            nx,
            nx,
            1,
        );
    }

    /// The last estimate computed.
    pub fn estimate(&self) -> Option<MapEstimate> {
        self.estimate
    }

    /// A copy of the map as of the last estimate.
    pub fn snapshot(&self) -> MapSnapshot {
        // Relative to the peak of the last estimate, as the region and
        // `in_region` are (readings taken since may have moved the cells).
        let peak = self.peak;
        let floor = self.estimate.map_or(f64::NEG_INFINITY, |e| e.region_floor);
        MapSnapshot {
            origin: V2::new(self.x0, self.y0),
            nx: self.nx,
            ny: self.ny,
            cell_m: self.cfg.cell_m,
            relative: self
                .logp
                .iter()
                .enumerate()
                .map(|(k, l)| {
                    if self.excluded.get(k).copied().unwrap_or(false) {
                        0.0
                    } else {
                        (l - peak).exp()
                    }
                })
                .collect(),
            in_region: self
                .region_logp
                .iter()
                .map(|l| self.estimate.is_some() && *l > floor)
                .collect(),
            estimate: self.estimate,
        }
    }

    /// The map as of the last estimate in compact form, written into
    /// `levels` and `region` (row-major, x fastest) with at most `max_x` x
    /// `max_y` cells: the grid reduced by a whole number `k` of cells per
    /// side, a compact cell the most likely of its cells on a log scale
    /// (255 at the peak, 0 at e^-12 of it or less), 1 in `region` where
    /// one of them is in the 95 % region. Returns (nx, ny, k) of the
    /// compact grid, or None before the first estimate or when the slices
    /// are too short. Allocation-free.
    pub fn compact(
        &self,
        max_x: usize,
        max_y: usize,
        levels: &mut [u8],
        region: &mut [u8],
    ) -> Option<(usize, usize, usize)> {
        let e = self.estimate?;
        if max_x == 0 || max_y == 0 {
            return None;
        }
        let k = self.nx.div_ceil(max_x).max(self.ny.div_ceil(max_y)).max(1);
        let (cx, cy) = (self.nx.div_ceil(k), self.ny.div_ceil(k));
        if levels.len() < cx * cy || region.len() < cx * cy {
            return None;
        }
        for v in levels[..cx * cy]
            .iter_mut()
            .chain(region[..cx * cy].iter_mut())
        {
            *v = 0;
        }
        for j in 0..self.ny {
            for i in 0..self.nx {
                let l = self.logp[j * self.nx + i] - self.peak;
                let level = (255.0 * (1.0 + l / 12.0)).round().clamp(0.0, 255.0) as u8;
                let c = (j / k) * cx + i / k;
                levels[c] = levels[c].max(level);
                if self.region_logp[j * self.nx + i] > e.region_floor {
                    region[c] = 1;
                }
            }
        }
        Some((cx, cy, k))
    }

    /// Whether `p` lies in the 95 % region of the last estimate (after a
    /// declaration, until the next estimate: of the one declared).
    pub fn in_region(&self, p: V2) -> bool {
        let Some(floor) = self
            .estimate
            .map(|e| e.region_floor)
            .or(self.declared_floor)
        else {
            return false;
        };
        let cell = self.cfg.cell_m;
        let (fi, fj) = ((p.x - self.x0) / cell, (p.y - self.y0) / cell);
        if !(fi >= 0.0 && fj >= 0.0) {
            return false;
        }
        let (i, j) = (fi as usize, fj as usize);
        if i >= self.nx || j >= self.ny {
            return false;
        }
        self.region_logp[j * self.nx + i] > floor
    }

    /// The `map` rule: enough detections, a small region, an estimate that
    /// has stayed within `stable_m` for `stable_s`.
    pub fn ready_to_declare(&self, t: Nanos) -> bool {
        let (Some(e), Some((_, since))) = (self.estimate, self.anchor) else {
            return false;
        };
        if self.rebuilding() {
            return false;
        }
        // A further source needs evidence that it is there at all: the
        // first is known to be (the mission is about it).
        if self.n_explainers > 0 && e.evidence_nats < self.cfg.extra_source_evidence_nats {
            return false;
        }
        let stable_s = t.saturating_sub(since).as_secs_f64();
        e.detections >= self.cfg.min_detections
            && ((e.region_m2 <= self.cfg.declare_region_m2 && stable_s >= self.cfg.stable_s)
                || self
                    .cfg
                    .wide_region_m2
                    .is_some_and(|r| e.region_m2 <= r && stable_s >= self.cfg.wide_stable_s))
    }
}

/// The normal of the line between two successive pieces going `a` then
/// `b` (turning by at most 120 degrees: sharper turns keep square ends):
/// their bisector.
fn mitre(a: V2, b: V2) -> V2 {
    let m = a + b;
    m / m.norm()
}

/// Narrow the x bounds `(lo, hi)` of a row at `y` to the half-plane
/// `(s - at) · nrm >= off`; `None` when nothing of the row is left.
fn row_bound(b: (f64, f64), nrm: V2, at: V2, off: f64, y: f64) -> Option<(f64, f64)> {
    // nrm.x · x >= off + nrm · at - nrm.y · y
    let rhs = off + nrm.dot(&at) - nrm.y * y;
    let (lo, hi) = if nrm.x.abs() < 1e-12 {
        if rhs > 0.0 {
            return None;
        }
        b
    } else if nrm.x > 0.0 {
        (b.0.max(rhs / nrm.x), b.1)
    } else {
        (b.0, b.1.min(rhs / nrm.x))
    };
    (lo <= hi).then_some((lo, hi))
}

/// Convolve `lines` lines of `len` samples (`stride` apart; line `l`
/// starts at `l * line_stride`) of `src` with the symmetric `kernel` (one
/// side, tap 0 the centre) into `dst`, truncated at the ends.
fn convolve(
    src: &[f64],
    dst: &mut [f64],
    kernel: &[f64],
    len: usize,
    stride: usize,
    lines: usize,
    line_stride: usize,
) {
    for l in 0..lines {
        let at = |i: usize| l * line_stride + i * stride;
        for i in 0..len {
            let mut acc = src[at(i)] * kernel[0];
            for (d, w) in kernel.iter().enumerate().skip(1) {
                if i >= d {
                    acc += src[at(i - d)] * w;
                }
                if i + d < len {
                    acc += src[at(i + d)] * w;
                }
            }
            dst[at(i)] = acc;
        }
    }
}

/// One side of a normalised Gaussian of `sigma_cells` cells, out to 3
/// sigma (tap 0 is the centre); empty for no blur.
fn navigation_kernel(sigma_cells: f64) -> Vec<f64> {
    if !(sigma_cells.is_finite() && sigma_cells > 0.0) {
        return Vec::new();
    }
    let r = (3.0 * sigma_cells).ceil() as usize + 1;
    let mut k: Vec<f64> = (0..r)
        .map(|d| (-0.5 * (d as f64 / sigma_cells).powi(2)).exp())
        .collect();
    let sum = k[0] + 2.0 * k[1..].iter().sum::<f64>();
    for v in k.iter_mut() {
        *v /= sum;
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use cpt_protocol::config::SourceMap as MapCfg;

    fn mission(map: MapCfg) -> MissionConfig {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/mission.toml");
        let mut cfg = MissionConfig::load(&path).unwrap();
        cfg.map = Some(map);
        cfg
    }

    /// Readings of a straight plume from `source` flowing east at 5 cm/s,
    /// drawn from the map's own prior (width, rise over `rise_m`, two
    /// readings in three on the axis), on lawnmower legs across the flow
    /// every 4 m from 40 m upflow to 60 m downflow of the source, with the
    /// altitude `altitude_m` reported.
    fn survey_at(map: &mut SourceMap, source: V2, rise_m: f64, altitude_m: Option<f64>) {
        let flow = V2::new(0.05, 0.0);
        let mut t = Nanos::ZERO;
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        for leg in 0..26 {
            let x = source.x - 40.0 + 4.0 * leg as f64;
            for step in 0..40 {
                let y = source.y - 40.0 + 2.0 * step as f64;
                let (a, c) = (x - source.x, y - source.y);
                let p = if a > 0.0 {
                    let var = 1.0 + 1.5 * a;
                    0.67 * (1.0 - (-(a / rise_m) * (a / rise_m)).exp())
                        * (-c * c / (2.0 * var)).exp()
                } else {
                    0.0
                };
                let hit = chance(&mut rng, p);
                t = t.saturating_add(Nanos::from_secs(1));
                map.observe(t, V2::new(x, y), altitude_m, hit, flow);
            }
        }
        map.update_estimate(t);
    }

    /// True with probability `p` (xorshift64 on `rng`).
    fn chance(rng: &mut u64, p: f64) -> bool {
        *rng ^= *rng << 13;
        *rng ^= *rng >> 7;
        *rng ^= *rng << 17;
        ((*rng >> 11) as f64 / (1u64 << 53) as f64) < p
    }

    fn survey(map: &mut SourceMap, source: V2, rise_m: f64) {
        survey_at(map, source, rise_m, None);
    }

    #[test]
    fn the_rise_follows_the_measured_altitude() {
        // Flown at 2.5 m, where the dye takes (2.5 / 1.75)^2 times the
        // reference 7 m to rise: 14.3 m.
        let cfg = MapCfg::default();
        let h = 2.5;
        let rise =
            cfg.rise_length_m * (h / cfg.reference_altitude_m).powf(cfg.rise_altitude_exponent);
        let source = V2::new(-60.0, 10.0);
        let mut known = SourceMap::new(&mission(cfg)).unwrap();
        survey_at(&mut known, source, rise, Some(h));
        let e = known.estimate().unwrap();
        // The survey's plume is patchier than the map's prior (two on-axis
        // readings in three), which leaves some metres of downflow bias
        // whatever the rise.
        assert!((e.mean - source).norm() < 5.5, "estimate {:?}", e.mean);
        assert!(known.in_region(source), "source outside the 95 % region");
        // The same readings without the altitude: taken at the reference
        // altitude, the rise is too short and the estimate sits farther
        // downflow.
        let mut unknown = SourceMap::new(&mission(cfg)).unwrap();
        survey_at(&mut unknown, source, rise, None);
        let (along_known, along_unknown) = (
            e.mean.x - source.x,
            unknown.estimate().unwrap().mean.x - source.x,
        );
        assert!(
            along_unknown > along_known + 2.0,
            "{along_known:.1} m downflow with the altitude, {along_unknown:.1} m without"
        );
    }

    /// Readings on the axis of a plume from `source` flowing west at
    /// 5 cm/s, drawn from the map's prior as in [`survey_at`], by a vehicle
    /// tracking it upflow at 1.5 m/s from `from_x` to `to_x`, with a
    /// cross-flow sweep out of the plume each 30 m (the contact lost,
    /// found again).
    fn track_up(map: &mut SourceMap, source: V2, from_x: f64, to_x: f64) {
        let flow = V2::new(-0.05, 0.0);
        let mut t = Nanos::ZERO;
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut x = from_x;
        let mut next_sweep = from_x + 30.0;
        while x < to_x {
            let mut at = vec![V2::new(x, source.y)];
            if x >= next_sweep {
                next_sweep += 30.0;
                at.extend((1..12).map(|k| V2::new(x, source.y + 2.0 * k as f64)));
                at.extend((1..12).rev().map(|k| V2::new(x, source.y + 2.0 * k as f64)));
            }
            for p in at {
                let (a, c) = (source.x - p.x, p.y - source.y);
                let prob = if a > 0.0 {
                    let var = 1.0 + 1.5 * a;
                    0.67 * (1.0 - (-(a / 7.0) * (a / 7.0)).exp()) * (-c * c / (2.0 * var)).exp()
                } else {
                    0.0
                };
                let hit = chance(&mut rng, prob);
                t = t.saturating_add(Nanos::from_secs(1));
                map.observe(t, p, None, hit, flow);
            }
            x += 1.5;
        }
        map.update_estimate(t);
    }

    #[test]
    fn a_source_far_upflow_of_the_first_detections_is_credited_with_them() {
        // The vehicle meets the plume 260 m downflow of its source and
        // tracks it up to 30 m short of it. With a reach of 150 m the
        // cells near the source were never credited with the first
        // detections, and the map settles on a small region downflow
        // of it (seen in the simulated water: declarations 100 m
        // downflow); reaching the whole grid, the source stays inside
        // the region.
        let source = V2::new(120.0, 0.0);
        let short = MapCfg {
            max_range_m: 150.0,
            ..MapCfg::default()
        };
        let mut near = SourceMap::new(&mission(short)).unwrap();
        track_up(&mut near, source, -140.0, 90.0);
        let mut whole = SourceMap::new(&mission(MapCfg::default())).unwrap();
        track_up(&mut whole, source, -140.0, 90.0);
        let (en, ew) = (near.estimate().unwrap(), whole.estimate().unwrap());
        // Measured: 150 m, mean 94 m downflow, 816 m2 without the source;
        // the whole grid, mean 8 m downflow, the source inside.
        assert!(whole.in_region(source), "whole reach: mean {:?}", ew.mean);
        assert!(
            (ew.mean - source).norm() < 15.0,
            "whole reach: {:?}",
            ew.mean
        );
        assert!(!near.in_region(source), "150 m: mean {:?}", en.mean);
        assert!(en.mean.x < source.x - 50.0, "150 m: mean {:?}", en.mean);
        // A reach past the grid's diagonal is the diagonal: the same map,
        // bit for bit.
        let far = MapCfg {
            max_range_m: 400.0,
            ..MapCfg::default()
        };
        let mut four = SourceMap::new(&mission(far)).unwrap();
        track_up(&mut four, source, -140.0, 90.0);
        assert_eq!(four.log_posterior(), whole.log_posterior());
    }

    /// Flow east at 5 cm/s for 2000 s, then north: the plume from `source`
    /// runs north from it, then east along a line the turn has carried
    /// north. Readings across that eastern line, 30-90 m east of the
    /// source, drawn from the map's prior along the water's path.
    fn bent_plume(map: &mut SourceMap, source: V2) {
        let u = 0.05;
        let turn_s = 2000.0;
        let flow_at = |t: f64| {
            if t < turn_s {
                V2::new(u, 0.0)
            } else {
                V2::new(0.0, u)
            }
        };
        let mut rng = 0x0123_4567_89ab_cdefu64;
        for k in 0..2000u64 {
            map.record_flow(Nanos::from_secs(k), flow_at(k as f64));
        }
        let mut t = turn_s;
        for leg in 0..7 {
            let x = source.x + 30.0 + 10.0 * leg as f64;
            for step in 0..30 {
                let north = u * (t - turn_s);
                let y = source.y + north - 30.0 + 2.0 * step as f64;
                // Along the path: north, then east; across: off the line.
                let (a, c) = (north + (x - source.x), y - (source.y + north));
                let var = 1.0 + 1.5 * a;
                let prob =
                    0.67 * (1.0 - (-(a / 7.0) * (a / 7.0)).exp()) * (-c * c / (2.0 * var)).exp();
                let hit = chance(&mut rng, prob);
                let now = Nanos::from_secs_f64(t);
                map.record_flow(now, flow_at(t));
                map.observe(now, V2::new(x, y), None, hit, flow_at(t));
                t += 1.0;
            }
        }
        map.update_estimate(Nanos::from_secs_f64(t));
    }

    #[test]
    fn a_plume_the_meander_has_bent_is_traced_back_round_the_bend() {
        let source = V2::new(-100.0, -30.0);
        let history = MapCfg {
            history_segment_m: Some(2.0),
            ..MapCfg::default()
        };
        let mut bent = SourceMap::new(&mission(history)).unwrap();
        bent_plume(&mut bent, source);
        let mut straight = SourceMap::new(&mission(MapCfg::default())).unwrap();
        bent_plume(&mut straight, source);
        let (eb, es) = (bent.estimate().unwrap(), straight.estimate().unwrap());
        // Through the history: near the source, and inside the region.
        assert!((eb.mean - source).norm() < 10.0, "history: {:?}", eb.mean);
        assert!(bent.in_region(source), "history: mean {:?}", eb.mean);
        // Straight up the current (northward) flow: south of the
        // readings, tens of metres east of the source.
        assert!(es.mean.x > source.x + 20.0, "straight: {:?}", es.mean);
        assert!(!straight.in_region(source), "straight: mean {:?}", es.mean);
    }

    #[test]
    fn water_that_turned_back_credits_its_path_and_nothing_past_the_turn() {
        // East at 5 cm/s for 1000 s, then west for 600 s: the water at
        // the reading came 30 m from the east, and before that from the
        // west. One detection at the origin credits cells along that
        // path, none east of where the water turned.
        let history = MapCfg {
            history_segment_m: Some(2.0),
            ..MapCfg::default()
        };
        let mut map = SourceMap::new(&mission(history)).unwrap();
        let flow_at = |k: u64| V2::new(if k < 1000 { 0.05 } else { -0.05 }, 0.0);
        for k in 0..=1600u64 {
            map.record_flow(Nanos::from_secs(k), flow_at(k));
        }
        let t = Nanos::from_secs(1600);
        assert!(map.observe(t, V2::zeros(), None, true, flow_at(1600)));
        let cell = |x: f64, y: f64| {
            let (nx, _, c) = map.shape();
            let o = map.origin();
            map.log_posterior()[((y - o.y) / c) as usize * nx + ((x - o.x) / c) as usize]
        };
        assert!(cell(15.0, 0.0) > 0.0, "on the way east");
        assert!(cell(-40.0, 0.0) > 0.0, "on the way back west");
        for x in [40.0, 60.0, 100.0] {
            assert_eq!(cell(x, 0.0), 0.0, "{x} m east, past the turn");
        }
    }

    #[test]
    fn without_a_turn_the_history_gives_the_straight_line_map() {
        // A steady flow: the pieces through the history lie on the line
        // the current flow gives; the cells they credit are the same.
        let source = V2::new(-60.0, 10.0);
        let history = MapCfg {
            history_segment_m: Some(2.0),
            ..MapCfg::default()
        };
        let mut with = SourceMap::new(&mission(history)).unwrap();
        let mut without = SourceMap::new(&mission(MapCfg::default())).unwrap();
        for k in 0..4000u64 {
            with.record_flow(Nanos::from_secs(k), V2::new(0.05, 0.0));
        }
        survey(&mut with, source, 7.0);
        survey(&mut without, source, 7.0);
        let (a, b) = (with.estimate().unwrap(), without.estimate().unwrap());
        assert!(
            (a.mean - b.mean).norm() < 0.5,
            "{:?} vs {:?}",
            a.mean,
            b.mean
        );
        assert!((a.region_m2 - b.region_m2).abs() <= 16.0);
    }

    #[test]
    fn a_wider_region_declares_only_after_the_longer_stability() {
        // The survey's region is some hundreds of m2: above a 50 m2 limit,
        // within a 5000 m2 wide one that asks for 300 s of stability.
        let cfg = MapCfg {
            declare_region_m2: 50.0,
            wide_region_m2: Some(5000.0),
            wide_stable_s: 300.0,
            ..MapCfg::default()
        };
        let mut map = SourceMap::new(&mission(cfg)).unwrap();
        survey(&mut map, V2::new(-60.0, 10.0), 7.0);
        let e = map.estimate().unwrap();
        assert!(
            e.region_m2 > 50.0 && e.region_m2 < 5000.0,
            "{} m2",
            e.region_m2
        );
        let since = map.anchor.unwrap().1;
        let at = |s: u64| since.saturating_add(Nanos::from_secs(s));
        assert!(
            !map.ready_to_declare(at(200)),
            "the 100 s rule's region is too wide"
        );
        assert!(map.ready_to_declare(at(300)));
        let narrow = MapCfg {
            wide_region_m2: None,
            ..cfg
        };
        let mut map = SourceMap::new(&mission(narrow)).unwrap();
        survey(&mut map, V2::new(-60.0, 10.0), 7.0);
        assert!(!map.ready_to_declare(at(10_000)), "no wide tier");
    }

    /// A map that has met the plume only from 20 m downflow of its source
    /// on (legs every 4 m across the flow from 20 to 60 m downflow): the
    /// source could lie anywhere upflow along the plume's axis.
    fn downflow_only(source: V2) -> SourceMap {
        let mut map = SourceMap::new(&mission(MapCfg::default())).unwrap();
        let flow = V2::new(0.05, 0.0);
        let mut t = Nanos::ZERO;
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        for leg in 0..10 {
            let x = source.x + 20.0 + 4.0 * leg as f64;
            for step in 0..30 {
                let y = source.y - 30.0 + 2.0 * step as f64;
                let (a, c) = (x - source.x, y - source.y);
                let p = 0.67 * (-c * c / (2.0 * (1.0 + 1.5 * a))).exp();
                t = t.saturating_add(Nanos::from_secs(1));
                map.observe(t, V2::new(x, y), None, chance(&mut rng, p), flow);
            }
        }
        map.update_estimate(t);
        map
    }

    #[test]
    fn a_transect_across_the_plausible_region_teaches_the_map_more_than_one_beside_it() {
        let source = V2::new(-40.0, 0.0);
        let map = downflow_only(source);
        let e = map.estimate().unwrap();
        let east = V2::new(1.0, 0.0);
        let across =
            |x: f64, y: f64| map.leg_information(V2::new(x, y - 20.0), V2::new(x, y + 20.0), east);
        // Across the flow through the source: which cells upflow remain
        // possible is what its outcome tells.
        let through = across(source.x + 5.0, source.y);
        // The same transect 70 m to the north: no cell's plume reaches it.
        let beside = across(source.x + 5.0, source.y + 70.0);
        // Along the flow far upflow, where every cell predicts nothing.
        let upflow = map.leg_information(
            V2::new(source.x - 90.0, source.y),
            V2::new(source.x - 70.0, source.y),
            east,
        );
        assert!(through > 0.05, "through the region: {through} nats");
        assert!(beside < 0.01 && upflow < 0.01, "{beside} {upflow}");
        // Where the map has already seen the plume over and over, the
        // outcome is all but known: less to learn than upflow of it.
        let surveyed = across(source.x + 40.0, source.y);
        assert!(surveyed < through, "surveyed {surveyed}, through {through}");
        // Mutual information is bounded by the outcome's entropy: at most
        // the log of its 8 outcomes (7 points, or none).
        assert!(through <= 8f64.ln() + 1e-12);
        assert!(
            e.region_m2 > 300.0,
            "the map is not yet sure: {}",
            e.region_m2
        );
    }

    #[test]
    fn the_map_finds_a_source_upflow_of_where_its_dye_first_rises_to_the_vehicle() {
        let source = V2::new(-60.0, 10.0);
        let mut map = SourceMap::new(&mission(MapCfg::default())).unwrap();
        survey(&mut map, source, 7.0);
        let e = map.estimate().unwrap();
        // The first detections lie 7 m downflow; the estimate is the
        // source, not them.
        assert!((e.mean - source).norm() < 4.0, "estimate {:?}", e.mean);
        assert!(map.in_region(source), "source outside the 95 % region");
        assert!(!map.in_region(source + V2::new(7.0, 0.0) * 3.0));
        assert!(e.region_m2 < 300.0, "region {} m2", e.region_m2);
    }

    #[test]
    fn the_region_allows_for_the_navigation_error_across_the_flow_too() {
        // The map's own region is narrow across the flow; a navigation
        // error of 3 m per axis moves the true source as far across it as
        // along it.
        let source = V2::new(-60.0, 10.0);
        let across = source + V2::new(0.0, 7.0);
        let mut own = SourceMap::new(&mission(MapCfg::default())).unwrap();
        survey(&mut own, source, 7.0);
        let with_nav = MapCfg {
            navigation_sigma_m: 3.0,
            ..MapCfg::default()
        };
        let mut nav = SourceMap::new(&mission(with_nav)).unwrap();
        survey(&mut nav, source, 7.0);
        let (e_own, e_nav) = (own.estimate().unwrap(), nav.estimate().unwrap());
        assert!(!own.in_region(across), "7 m across in the map's own region");
        assert!(nav.in_region(across) && nav.in_region(source));
        assert!(!nav.in_region(source + V2::new(0.0, 25.0)));
        assert!(
            e_nav.region_m2 > e_own.region_m2,
            "{} m2 with the navigation error, {} m2 without",
            e_nav.region_m2,
            e_own.region_m2
        );
        // The estimate itself is the map's: the blur is the region's only.
        assert_eq!(e_nav.mean, e_own.mean);
        let snap = nav.snapshot();
        let cells = snap.in_region.iter().filter(|r| **r).count() as f64;
        assert_eq!(cells * 4.0, e_nav.region_m2);
    }

    #[test]
    fn the_compact_grid_keeps_the_peak_and_the_region_in_fewer_cells() {
        let source = V2::new(-60.0, 10.0);
        let mut map = SourceMap::new(&mission(MapCfg::default())).unwrap();
        let (mut levels, mut region) = ([0u8; 64 * 32], [0u8; 64 * 32]);
        assert_eq!(
            map.compact(64, 32, &mut levels, &mut region),
            None,
            "no estimate yet"
        );
        survey(&mut map, source, 7.0);
        let (cx, cy, k) = map.compact(64, 32, &mut levels, &mut region).unwrap();
        // 160 x 60 cells of 2 m in at most 64 x 32: 3 x 3 blocks.
        assert_eq!((cx, cy, k), (54, 20, 3));
        let peak = map.estimate().unwrap().map;
        let o = map.origin();
        let cell = 2.0 * k as f64;
        let at = |p: V2| ((p.y - o.y) / cell) as usize * cx + ((p.x - o.x) / cell) as usize;
        assert_eq!(levels[at(peak)], 255);
        assert_eq!(region[at(source)], 1);
        assert_eq!(region[at(source + V2::new(0.0, 40.0))], 0);
        let in_region = region[..cx * cy].iter().filter(|r| **r == 1).count() as f64;
        let area = map.estimate().unwrap().region_m2;
        assert!(
            in_region * cell * cell >= area,
            "{in_region} compact cells for {area} m2"
        );
        assert_eq!(
            map.compact(8, 4, &mut levels[..10], &mut region),
            None,
            "slice too short"
        );
    }

    #[test]
    fn without_the_rise_term_the_estimate_sits_downflow_where_the_dye_first_shows() {
        let source = V2::new(-60.0, 10.0);
        let no_rise = MapCfg {
            rise_length_m: 0.0,
            ..MapCfg::default()
        };
        let mut map = SourceMap::new(&mission(no_rise)).unwrap();
        survey(&mut map, source, 7.0);
        let e = map.estimate().unwrap();
        let along = e.mean.x - source.x;
        assert!(along > 3.0, "estimate {along:.1} m downflow");
    }

    #[test]
    fn samples_of_one_period_make_one_reading_and_bad_input_is_no_reading() {
        let mut map = SourceMap::new(&mission(MapCfg::default())).unwrap();
        let flow = V2::new(0.05, 0.0);
        for k in 0..10u64 {
            // Ten samples in one second: one reading (a detection).
            map.observe(
                Nanos(k * 100_000_000),
                V2::new(0.0, 0.0),
                None,
                k == 3,
                flow,
            );
        }
        map.observe(Nanos::from_secs(1), V2::new(0.0, 0.0), None, false, flow);
        let e = map.update_estimate(Nanos::from_secs(1)).unwrap();
        assert_eq!((e.detections, e.non_detections), (1, 1));
        // A flow of zero or a non-finite position is no reading.
        assert!(!map.observe(
            Nanos::from_secs(5),
            V2::new(0.0, 0.0),
            None,
            true,
            V2::zeros()
        ));
        assert!(!map.observe(
            Nanos::from_secs(6),
            V2::new(f64::NAN, 0.0),
            None,
            true,
            flow
        ));
    }
}
