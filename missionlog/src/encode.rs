//! Entries to Foxglove-ready JSON messages, one encoder for every output:
//! the mission log's MCAP file ([`crate::writer`]) and the live view
//! (`cpt view`, over the Foxglove WebSocket protocol) send the same bytes
//! on the same channels.

use super::{Entry, Topic};
use crate::messages as m;
use crate::writer::{LogClock, LogMeta};
use cpt_planner::Behavior;
use cpt_planner::Event;
use cpt_protocol::codes::{AbortCode, LatchRecord};
use cpt_protocol::geo::LocalFrame;
use cpt_protocol::wire::{MapGridMsg, Process, StatusMsg};
use cpt_protocol::MAX_SOURCES;

const TRUE_SOURCE_RGBA: [f64; 4] = [0.1, 0.8, 0.2, 1.0];
const DECLARED_RGBA: [f64; 4] = [1.0, 0.6, 0.0, 1.0];
/// Scene entity of each declared source, by index.
const DECLARED_IDS: [&str; MAX_SOURCES] = [
    "declared_source",
    "declared_source_1",
    "declared_source_2",
    "declared_source_3",
];
/// Height of a declared source's label above its sphere.
const DECLARED_LABEL_Z_M: f64 = 4.0;

/// Where encoded messages go.
pub trait Output {
    /// One message on `topic`: its JSON, its log time and publish time
    /// (ns; dates when the encoder has a [`LogClock`]).
    fn message(&mut self, topic: Topic, log_time: u64, publish_time: u64, json: &[u8]);
    /// A message could not be encoded.
    fn failed(&mut self, why: String);
}

/// Encodes entries into JSON messages for an [`Output`]: the channel
/// schemas are [`schema`]'s. Keeps what spans entries (the declaration
/// list being gathered, the latest mission time).
pub struct Encoder<O> {
    pub out: O,
    buf: Vec<u8>,
    /// Declaration-list points being gathered: (t_ns, len, points).
    list: (u64, u32, Vec<[f64; 2]>),
    /// Latest mission time written (the log time of `/cpt/log` records).
    last_t: u64,
    /// The mission's local frame, for the LocationFix channels.
    frame: Option<LocalFrame>,
    clock: Option<LogClock>,
    /// The stamp of the executive's latest sample or command: the publish
    /// time of what the executive derives and writes in that cycle without
    /// a stamp of its own (positions, events, the list), so every message
    /// has its wall-clock instant.
    last_stamp: u64,
    /// The latch of the watchdog's last abort message encoded (this run's):
    /// an unlatched message after a latched one is the operator's reset.
    abort_latched: bool,
}

impl<O: Output> Encoder<O> {
    /// An encoder for a log or view of `meta`; writes what `meta` says is
    /// there from the start (the true source, the OpArea's scene).
    pub fn new(meta: &LogMeta, out: O) -> Encoder<O> {
        let mut enc = Encoder {
            out,
            buf: Vec::with_capacity(4096),
            list: (0, 0, Vec::new()),
            last_t: 0,
            frame: meta.origin.map(LocalFrame::new),
            clock: meta.clock,
            last_stamp: meta.clock.map_or(0, |c| c.monotonic_at_start_ns),
            abort_latched: false,
        };
        enc.start(meta);
        enc
    }

    /// Start afresh for another log or run of `meta` (its clock, its
    /// start), on the same output.
    pub fn restart(&mut self, meta: &LogMeta) {
        self.list = (0, 0, Vec::new());
        self.last_t = 0;
        self.frame = meta.origin.map(LocalFrame::new);
        self.clock = meta.clock;
        self.abort_latched = false;
        self.start(meta);
    }

    /// Latest mission time written (ns).
    pub fn last_t(&self) -> u64 {
        self.last_t
    }

    fn start(&mut self, meta: &LogMeta) {
        if let Some([x, y]) = meta.true_source_m {
            self.write_location(Topic::TrueSourceLocation, 0, x, y);
        }
        self.scene(0, meta, &[]);
    }

    /// The whole scene at mission time `t_ns`: the OpArea and the cage
    /// abort line (`meta.area`), the true source, every declared source
    /// (`declared`, in order; at most `MAX_SOURCES`). A log has it once at
    /// the start (and each declared source when it comes); a live view
    /// sends it again for clients that join late.
    pub fn scene(&mut self, t_ns: u64, meta: &LogMeta, declared: &[[f64; 2]]) {
        let mut entities = Vec::new();
        if let Some(([x0, x1, y0, y1], cage)) = meta.area {
            let white = [0.9, 0.9, 0.9, 1.0];
            let red = [0.9, 0.1, 0.1, 1.0];
            let rect = |m: f64| {
                [
                    (x0 - m, y0 - m),
                    (x1 + m, y0 - m),
                    (x1 + m, y1 + m),
                    (x0 - m, y1 + m),
                ]
            };
            entities.push(self.line_loop("oparea", &rect(0.0), white));
            if cage.is_finite() {
                entities.push(self.line_loop("cage_abort", &rect(cage), red));
            }
        }
        if let Some([x, y]) = meta.true_source_m {
            entities.push(self.sphere("true_source", 0, x, y, TRUE_SOURCE_RGBA));
        }
        for (i, &[x, y]) in declared.iter().enumerate().take(MAX_SOURCES) {
            if x.is_finite() && y.is_finite() {
                entities.push(self.declared_entity(t_ns, i, x, y));
            }
        }
        if !entities.is_empty() {
            self.write_scene(t_ns, entities);
        }
    }

    /// Declared source `index` (0 the first) at `(x, y)`: its LocationFix
    /// and its sphere in the scene, labelled with its number (entity
    /// `declared_source` for the first, `declared_source_<index>` for the
    /// others, so each stays in the scene when the next comes). An index
    /// past `MAX_SOURCES` is not drawn.
    pub fn declared_source(&mut self, t_ns: u64, index: usize, x_m: f64, y_m: f64) {
        if index >= MAX_SOURCES {
            return;
        }
        self.write_location(Topic::DeclaredLocation, t_ns, x_m, y_m);
        if x_m.is_finite() && y_m.is_finite() {
            let e = self.declared_entity(t_ns, index, x_m, y_m);
            self.write_scene(t_ns, vec![e]);
        }
    }

    /// The sphere of declared source `index` (below `MAX_SOURCES`), with
    /// its number as a label and as metadata (`index`, 0 the first).
    fn declared_entity(&self, t_ns: u64, index: usize, x_m: f64, y_m: f64) -> m::SceneEntity {
        let id = DECLARED_IDS[index.min(MAX_SOURCES - 1)];
        let mut e = self.sphere(id, t_ns, x_m, y_m, DECLARED_RGBA);
        e.metadata
            .push(serde_json::json!({"key": "index", "value": index.to_string()}));
        e.texts.push(serde_json::json!({
            "pose": m::Pose::at(x_m, y_m, DECLARED_LABEL_Z_M),
            "billboard": true,
            "font_size": 14.0,
            "scale_invariant": true,
            "color": m::Color::of(DECLARED_RGBA),
            "text": format!("declared {}", index + 1),
        }));
        e
    }

    /// A `foxglove.LocationFix` of local position `(x, y)` at mission time
    /// `t_ns`, when the log knows its origin.
    fn write_location(&mut self, topic: Topic, t_ns: u64, x_m: f64, y_m: f64) {
        let Some(frame) = &self.frame else {
            return;
        };
        if !(x_m.is_finite() && y_m.is_finite()) {
            return;
        }
        let p = frame.to_geodetic(x_m, y_m);
        let v = m::LocationFix {
            timestamp: self.stamp(t_ns),
            frame_id: FRAME,
            latitude: p.lat_deg,
            longitude: p.lon_deg,
            altitude: 0.0,
            position_covariance: [0.0; 9],
            position_covariance_type: 0,
        };
        self.write_ser(topic, t_ns, 0, &v);
    }

    /// The time of a Foxglove message at mission time `t_ns`.
    fn stamp(&self, t_ns: u64) -> m::Time {
        m::Time::of_ns(self.clock.map_or(t_ns, |c| c.log_time(t_ns)))
    }

    /// A `foxglove.PoseInFrame` of the vehicle: at `(x, y)` in the local
    /// frame (x east, y north), turned to its compass heading (yaw from
    /// east, counter-clockwise), or unturned without one.
    fn write_pose(&mut self, t_ns: u64, x_m: f64, y_m: f64, heading_deg: Option<f64>) {
        let yaw = heading_deg.map_or(0.0, |h| (90.0 - h).to_radians());
        let v = m::PoseInFrame {
            timestamp: self.stamp(t_ns),
            frame_id: FRAME,
            pose: m::Pose::at(x_m, y_m, yaw),
        };
        self.write_ser(Topic::Pose, t_ns, 0, &v);
    }

    /// A scene entity with every primitive list Foxglove's schema has.
    fn entity(&self, id: &'static str, t_ns: u64) -> m::SceneEntity {
        m::SceneEntity {
            timestamp: self.stamp(t_ns),
            frame_id: FRAME,
            id,
            lifetime: m::Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }

    /// A closed line through `points` (LineType LINE_LOOP = 1).
    fn line_loop(&self, id: &'static str, points: &[(f64, f64)], rgba: [f64; 4]) -> m::SceneEntity {
        let mut e = self.entity(id, 0);
        e.lines.push(m::LinePrimitive {
            line_type: 1,
            pose: m::Pose::at(0.0, 0.0, 0.0),
            thickness: 1.0,
            scale_invariant: false,
            points: points
                .iter()
                .map(|&(x, y)| m::Vector3 { x, y, z: 0.0 })
                .collect(),
            color: m::Color::of(rgba),
            colors: Vec::new(),
            indices: Vec::new(),
        });
        e
    }

    /// A 4 m sphere at `(x, y)`.
    fn sphere(
        &self,
        id: &'static str,
        t_ns: u64,
        x_m: f64,
        y_m: f64,
        rgba: [f64; 4],
    ) -> m::SceneEntity {
        let mut e = self.entity(id, t_ns);
        e.spheres.push(m::SpherePrimitive {
            pose: m::Pose::at(x_m, y_m, 0.0),
            size: m::Vector3 {
                x: 4.0,
                y: 4.0,
                z: 4.0,
            },
            color: m::Color::of(rgba),
        });
        e
    }

    fn write_scene(&mut self, t_ns: u64, entities: Vec<m::SceneEntity>) {
        let v = m::SceneUpdate {
            deletions: Vec::new(),
            entities,
        };
        self.write_ser(Topic::Scene, t_ns, 0, &v);
    }

    /// `foxglove.Grid` of the compact map: in the local frame (x east, y
    /// north) from the grid's south-west corner, two bytes a cell, the
    /// posterior level (255 at the peak, 0 at e^-12 of it) and whether the
    /// cell is in the 95 % region.
    pub fn map(&mut self, t_ns: u64, g: &MapGridMsg) {
        use base64::Engine;
        let n = usize::from(g.nx) * usize::from(g.ny);
        if n == 0 || n > g.levels.len() {
            return;
        }
        let mut data = Vec::with_capacity(2 * n);
        for (level, region) in g.levels[..n].iter().zip(&g.region[..n]) {
            data.push(*level);
            data.push(*region);
        }
        // NumericType UINT8 = 1.
        let field = |name, offset| m::PackedElementField {
            name,
            offset,
            numeric_type: 1,
        };
        let v = m::Grid {
            timestamp: self.stamp(t_ns),
            frame_id: FRAME,
            pose: m::Pose::at(g.origin_x_m, g.origin_y_m, 0.0),
            column_count: u32::from(g.nx),
            cell_size: m::Vector2 {
                x: g.cell_m,
                y: g.cell_m,
            },
            row_stride: 2 * u32::from(g.nx),
            cell_stride: 2,
            fields: vec![field("posterior_level", 0), field("region", 1)],
            data: base64::engine::general_purpose::STANDARD.encode(&data),
        };
        self.write_ser(Topic::Map, t_ns, 0, &v);
    }

    /// Encode one entry (a sample also gives its LocationFix and pose, a
    /// declaration its LocationFix and scene sphere).
    pub fn entry(&mut self, e: &Entry) {
        match e {
            Entry::Sample(s) => {
                self.write_ser(Topic::Sample, s.sample.t_ns, s.stamp_ns, s);
                let p = &s.sample.position_m;
                if p.valid && p.x.is_finite() && p.y.is_finite() {
                    self.write_location(Topic::Location, s.sample.t_ns, p.x, p.y);
                    let h = &s.sample.heading_deg;
                    let heading = (h.valid && h.value.is_finite()).then_some(h.value);
                    self.write_pose(s.sample.t_ns, p.x, p.y, heading);
                }
            }
            Entry::Command(c) => self.write_ser(Topic::Command, c.t_ns, c.stamp_ns, c),
            Entry::Status(s) => {
                let mut decl = [m::StatusDeclaration::default(); MAX_SOURCES];
                let v = status(s, &mut decl);
                self.write_ser(Topic::Status, s.header.t_ns, s.header.stamp_ns, &v);
            }
            Entry::Event { t_ns, event } => {
                self.write_event(*t_ns, event);
                if let Event::SourceDeclared { at, index, .. } = event {
                    self.declared_source(*t_ns, usize::from(*index), at.x, at.y);
                }
            }
            Entry::ListPoint {
                t_ns,
                index,
                len,
                at,
            } => {
                if *index == 0 {
                    self.list = (*t_ns, *len, Vec::with_capacity(*len as usize));
                }
                self.list.2.push([at.x, at.y]);
                if index + 1 == *len && self.list.2.len() == *len as usize {
                    let v = m::DeclarationList {
                        t_ns: *t_ns,
                        len: *len,
                        points: self
                            .list
                            .2
                            .iter()
                            .map(|&[x_m, y_m]| m::Point { x_m, y_m })
                            .collect(),
                    };
                    self.write_ser(Topic::DeclarationList, *t_ns, 0, &v);
                }
            }
            Entry::Abort(a) => {
                // Only an operator's reset clears the watchdog's latch.
                let reset = self.abort_latched && !a.latched;
                self.abort_latched = a.latched;
                let v = m::Abort {
                    t_ns: Some(a.header.t_ns),
                    source: if reset { "operator reset" } else { "watchdog" },
                    latched: a.latched,
                    resets: Some(a.resets),
                    reset_reason: Some(a.reset_reason()),
                    cause: match AbortCode::decode_cause(a.cause) {
                        Ok(None) => "none",
                        Ok(Some(c)) => c.name(),
                        Err(_) => INVALID_CODE,
                    },
                    cause_code: Some(a.cause),
                    verdict: Some(a.verdict),
                    outside_m: a.outside_m,
                    latch_record: Some(
                        LatchRecord::try_from(a.latch_record)
                            .map_or(INVALID_CODE, LatchRecord::name),
                    ),
                    latch_faults: Some(a.latch_faults),
                };
                self.write_ser(Topic::Abort, a.header.t_ns, a.header.stamp_ns, &v);
            }
            Entry::LoopStats(s) => {
                let r = &s.reaction_ns;
                let v = m::LoopStats {
                    process: Process::try_from(s.process).map_or(INVALID_CODE, Process::name),
                    period_ns: s.period_ns,
                    window: (&s.window).into(),
                    total: (&s.total).into(),
                    reaction_ns: m::Reaction {
                        p50: r[0],
                        p90: r[5],
                        p99: r[1],
                        p999: r[2],
                        max: r[3],
                        count: r[4],
                    },
                    foreign_epoch: s.foreign_epoch,
                    seq_gaps: s.seq_gaps,
                };
                self.write_ser(Topic::LoopStats, s.header.t_ns, s.header.stamp_ns, &v);
            }
        }
    }

    /// A planner event on its channel.
    fn write_event(&mut self, t_ns: u64, e: &Event) {
        match *e {
            Event::Switched { from, to, reason } => {
                let v = m::Switch {
                    from: from.name(),
                    to: to.name(),
                    reason: reason.name(),
                };
                self.write_ser(Topic::Behavior, t_ns, 0, &v);
            }
            Event::Detection { at, concentration } => {
                let v = m::Detection {
                    x_m: at.x,
                    y_m: at.y,
                    concentration,
                };
                self.write_ser(Topic::Detection, t_ns, 0, &v);
            }
            Event::DeclarationPoint {
                at,
                along_flow_m,
                list_len,
            } => {
                let v = m::DeclarationPoint {
                    x_m: at.x,
                    y_m: at.y,
                    listed: true,
                    along_flow_m: Some(along_flow_m),
                    list_len: Some(list_len),
                    off_upflow_deg: None,
                };
                self.write_ser(Topic::DeclarationPoint, t_ns, 0, &v);
            }
            Event::DeclarationPointSkipped { at, off_upflow_deg } => {
                let v = m::DeclarationPoint {
                    x_m: at.x,
                    y_m: at.y,
                    listed: false,
                    along_flow_m: None,
                    list_len: None,
                    off_upflow_deg: Some(off_upflow_deg),
                };
                self.write_ser(Topic::DeclarationPoint, t_ns, 0, &v);
            }
            Event::SourceDeclared {
                at,
                low_confidence,
                index,
                region_m2,
                confidence,
            } => {
                let v = m::Declaration {
                    x_m: at.x,
                    y_m: at.y,
                    low_confidence,
                    index,
                    region_m2,
                    confidence,
                };
                self.write_ser(Topic::Declaration, t_ns, 0, &v);
            }
            Event::CageAbort { outside_m } => {
                let v = m::Abort {
                    t_ns: None,
                    source: "planner",
                    latched: true,
                    resets: None,
                    reset_reason: None,
                    cause: "cage",
                    cause_code: None,
                    verdict: None,
                    outside_m,
                    latch_record: None,
                    latch_faults: None,
                };
                self.write_ser(Topic::Abort, t_ns, 0, &v);
            }
            Event::MapEstimate {
                mean,
                map,
                region_m2,
            } => self.write_planner_event(
                t_ns,
                m::PlannerEvent::MapEstimate {
                    mean_x_m: mean.x,
                    mean_y_m: mean.y,
                    map_x_m: map.x,
                    map_y_m: map.y,
                    region95_m2: region_m2,
                },
            ),
            Event::CloverleafDone { n } => {
                self.write_planner_event(t_ns, m::PlannerEvent::CloverleafDone { n })
            }
            Event::CageOverride { outside_m } => {
                self.write_planner_event(t_ns, m::PlannerEvent::CageOverride { outside_m })
            }
            Event::CageCleared => self.write_planner_event(t_ns, m::PlannerEvent::CageCleared),
            Event::FaultRaised(f) => {
                self.write_planner_event(t_ns, m::PlannerEvent::FaultRaised { fault: f.name() })
            }
            Event::FaultCleared(f) => {
                self.write_planner_event(t_ns, m::PlannerEvent::FaultCleared { fault: f.name() })
            }
        }
    }

    fn write_planner_event(&mut self, t_ns: u64, v: m::PlannerEvent) {
        self.write_ser(Topic::Event, t_ns, 0, &v);
    }

    pub(crate) fn write_ser<T: serde::Serialize>(
        &mut self,
        topic: Topic,
        t_ns: u64,
        stamp_ns: u64,
        v: &T,
    ) {
        self.buf.clear();
        if let Err(e) = serde_json::to_writer(&mut self.buf, v) {
            self.out.failed(e.to_string());
            return;
        }
        self.write_buf(topic, t_ns, stamp_ns);
    }

    fn write_buf(&mut self, topic: Topic, t_ns: u64, stamp_ns: u64) {
        if topic != Topic::Log {
            self.last_t = self.last_t.max(t_ns);
        }
        if stamp_ns != 0 && matches!(topic, Topic::Sample | Topic::Command) {
            self.last_stamp = stamp_ns;
        }
        let stamp_ns = if stamp_ns == 0 {
            self.last_stamp
        } else {
            stamp_ns
        };
        // With the clocks, dates (log: mission time from the mission's
        // start; publish: the wall-clock instant it was published, or of
        // the executive's cycle that wrote it); without, mission time.
        let (log_time, publish_time) = match &self.clock {
            Some(c) => (
                c.log_time(t_ns),
                c.publish_time(stamp_ns).unwrap_or(c.log_time(t_ns)),
            ),
            None => (t_ns, t_ns),
        };
        self.out.message(topic, log_time, publish_time, &self.buf);
    }
}

/// What the log says for a code that is in no table (the raw code is
/// recorded beside it).
const INVALID_CODE: &str = "invalid_code";

/// The frame every Foxglove message of the log is in: the mission's
/// local frame, x east, y north.
const FRAME: &str = "local";

/// The status's JSON; its declarations are written into `decl`.
fn status<'a>(s: &StatusMsg, decl: &'a mut [m::StatusDeclaration; MAX_SOURCES]) -> m::Status<'a> {
    let mut n = 0;
    for d in s.declarations() {
        decl[n] = m::StatusDeclaration {
            index: d.index,
            x_m: d.x_m,
            y_m: d.y_m,
            t_ns: d.t_ns,
            region_m2: d.region_m2,
            confidence: d.confidence,
            low_confidence: d.low_confidence,
        };
        n += 1;
    }
    m::Status {
        t_ns: s.header.t_ns,
        behavior: Behavior::try_from(s.behavior).map_or(INVALID_CODE, Behavior::name),
        cage_active: s.cage_active,
        outside_m: s.outside_m,
        detections: s.detections,
        declaration_points: s.declaration_points,
        list_len: s.list_len,
        declared: s.declared,
        declared_x_m: s.declared_x_m,
        declared_y_m: s.declared_y_m,
        faults: s.faults,
        track_outs: s.track_outs,
        reacquires: s.reacquires,
        find_entries: s.find_entries,
        cage_overrides: s.cage_overrides,
        declared_low_confidence: s.declared_low_confidence,
        map_valid: s.map_valid,
        map_mean_x_m: s.map_mean_x_m,
        map_mean_y_m: s.map_mean_y_m,
        map_peak_x_m: s.map_peak_x_m,
        map_peak_y_m: s.map_peak_y_m,
        map_region_m2: s.map_region_m2,
        map_detections: s.map_detections,
        declarations: &decl[..n],
    }
}
