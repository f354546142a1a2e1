//! The mission log's messages: one Rust type per channel, serialised as
//! the channel's JSON and derived into its JSON schema (schemars), so the
//! JSON and the schema cannot drift apart. The Foxglove types follow
//! Foxglove's well-known schemas (`foxglove.LocationFix`, `PoseInFrame`,
//! `SceneUpdate`, `Grid`) field for field, as far as cpt uses them.
//!
//! A float that is not a number (an invalid reading's value) is written
//! as `null`, which the schemas allow where it can happen.

use schemars::{schema_for, JsonSchema};
use serde::Serialize;
use serde_json::Value;

use crate::{CommandRecord, SampleRecord, Topic};

/// The JSON schema of a channel (what Foxglove shows as the message
/// type), derived from its message type; titled with the schema's name.
pub fn schema(t: Topic) -> Value {
    let s = match t {
        Topic::Sample => schema_for!(SampleRecord),
        Topic::Command => schema_for!(CommandRecord),
        Topic::Status => schema_for!(Status<'static>),
        Topic::Behavior => schema_for!(Switch),
        Topic::Detection => schema_for!(Detection),
        Topic::DeclarationPoint => schema_for!(DeclarationPoint),
        Topic::DeclarationList => schema_for!(DeclarationList),
        Topic::Declaration => schema_for!(Declaration),
        Topic::Abort => schema_for!(Abort),
        Topic::Event => schema_for!(PlannerEvent),
        Topic::LoopStats => schema_for!(LoopStats),
        Topic::Log => schema_for!(LogRecord),
        Topic::Location | Topic::DeclaredLocation | Topic::TrueSourceLocation => {
            schema_for!(LocationFix)
        }
        Topic::Map => schema_for!(Grid),
        Topic::Pose => schema_for!(PoseInFrame),
        Topic::Scene => schema_for!(SceneUpdate),
    };
    let mut v = s.to_value();
    v["title"] = Value::from(t.schema_name());
    v
}

/// A Foxglove time (`sec` since the Unix epoch, or mission time from 0).
#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn of_ns(ns: u64) -> Time {
        Time {
            sec: u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct Vector2 {
    pub x: f64,
    pub y: f64,
}

#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    /// At `(x, y, 0)`, turned by `yaw_rad` about z (0: unturned).
    pub fn at(x: f64, y: f64, yaw_rad: f64) -> Pose {
        Pose {
            position: Vector3 { x, y, z: 0.0 },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: (yaw_rad / 2.0).sin(),
                w: (yaw_rad / 2.0).cos(),
            },
        }
    }
}

#[derive(Clone, Copy, Debug, Serialize, JsonSchema)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

impl Color {
    pub fn of([r, g, b, a]: [f64; 4]) -> Color {
        Color { r, g, b, a }
    }
}

/// `foxglove.LocationFix`.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(title = "foxglove.LocationFix")]
pub struct LocationFix {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub latitude: f64,
    pub longitude: f64,
    pub altitude: f64,
    pub position_covariance: [f64; 9],
    /// 0 unknown, 1 approximated, 2 diagonal known, 3 known.
    #[schemars(range(max = 3))]
    pub position_covariance_type: u8,
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(title = "foxglove.PoseInFrame")]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub pose: Pose,
}

/// `foxglove.LinePrimitive`.
#[derive(Debug, Serialize, JsonSchema)]
pub struct LinePrimitive {
    /// 0 line strip, 1 line loop, 2 line list.
    #[serde(rename = "type")]
    #[schemars(range(max = 2))]
    pub line_type: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

/// `foxglove.SpherePrimitive`.
#[derive(Debug, Serialize, JsonSchema)]
pub struct SpherePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

/// `foxglove.SceneEntity`: the primitive lists cpt does not use are
/// always empty.
#[derive(Debug, Serialize, JsonSchema)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub id: &'static str,
    /// 0: until replaced.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<Value>,
    pub arrows: Vec<Value>,
    pub cubes: Vec<Value>,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Vec<Value>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<Value>,
    pub texts: Vec<Value>,
    pub models: Vec<Value>,
}

/// `foxglove.SceneUpdate`.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(title = "foxglove.SceneUpdate")]
pub struct SceneUpdate {
    pub deletions: Vec<Value>,
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.PackedElementField`.
#[derive(Debug, Serialize, JsonSchema)]
pub struct PackedElementField {
    pub name: &'static str,
    pub offset: u32,
    /// Foxglove's NumericType (1: UINT8).
    #[serde(rename = "type")]
    #[schemars(range(min = 1, max = 8))]
    pub numeric_type: u8,
}

/// `foxglove.Grid`.
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(title = "foxglove.Grid")]
pub struct Grid {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub pose: Pose,
    pub column_count: u32,
    pub cell_size: Vector2,
    pub row_stride: u32,
    pub cell_stride: u32,
    pub fields: Vec<PackedElementField>,
    /// The cells, base64.
    #[schemars(extend("contentEncoding" = "base64"))]
    pub data: String,
}

/// `foxglove.Log`: one of the daemons' log lines (`daemons.mcap`).
#[derive(Debug, Serialize, JsonSchema)]
#[schemars(title = "foxglove.Log")]
pub struct LogLine<'a> {
    pub timestamp: Time,
    /// 0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    #[schemars(range(max = 5))]
    pub level: u8,
    pub message: &'a str,
    /// `<daemon>/<target>`.
    pub name: &'a str,
    pub file: &'a str,
    pub line: u32,
}

/// One declaration in `/cpt/status` (`StatusMsg`'s `decl_*` entries).
#[derive(Clone, Copy, Debug, Default, Serialize, JsonSchema)]
pub struct StatusDeclaration {
    /// Which of the mission's declarations (0 the first).
    pub index: u8,
    pub x_m: f64,
    pub y_m: f64,
    /// Sample time of the declaration.
    pub t_ns: u64,
    /// The map's 95 % region at the declaration, m² (0 without a map).
    pub region_m2: f64,
    /// Probability of a source there against none.
    pub confidence: f64,
    /// Declared at `declaration.at_time_s`, without the rule agreeing.
    pub low_confidence: bool,
}

/// `/cpt/status`: the executive's status after a tick. `declared`,
/// `declared_x_m`/`declared_y_m` and `declared_low_confidence` are the
/// first declaration; `declarations` lists every one.
#[derive(Debug, Serialize, JsonSchema)]
pub struct Status<'a> {
    pub t_ns: u64,
    pub behavior: &'static str,
    pub cage_active: bool,
    pub outside_m: f64,
    pub detections: u64,
    pub declaration_points: u32,
    pub list_len: u32,
    pub declared: bool,
    pub declared_x_m: f64,
    pub declared_y_m: f64,
    /// Bit set of active planner faults (`1 << Fault as u8`).
    pub faults: u8,
    pub track_outs: u32,
    pub reacquires: u32,
    pub find_entries: u32,
    pub cage_overrides: u32,
    pub declared_low_confidence: bool,
    pub map_valid: bool,
    pub map_mean_x_m: f64,
    pub map_mean_y_m: f64,
    pub map_peak_x_m: f64,
    pub map_peak_y_m: f64,
    pub map_region_m2: f64,
    pub map_detections: u32,
    /// Every declaration so far, in order (at most `MAX_SOURCES`).
    pub declarations: &'a [StatusDeclaration],
}

/// `/cpt/behavior`: a switch of behavior.
#[derive(Debug, Serialize, JsonSchema)]
pub struct Switch {
    pub from: &'static str,
    pub to: &'static str,
    pub reason: &'static str,
}

/// `/cpt/detection`.
#[derive(Debug, Serialize, JsonSchema)]
pub struct Detection {
    pub x_m: f64,
    pub y_m: f64,
    pub concentration: f64,
}

/// `/cpt/declaration_point`: a tracking episode's end, listed (with its
/// distance along the flow and the list's length) or skipped (with how
/// far off upflow the vehicle was heading).
#[derive(Debug, Serialize, JsonSchema)]
pub struct DeclarationPoint {
    pub x_m: f64,
    pub y_m: f64,
    pub listed: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub along_flow_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub list_len: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub off_upflow_deg: Option<f64>,
}

#[derive(Debug, Serialize, JsonSchema)]
pub struct Point {
    pub x_m: f64,
    pub y_m: f64,
}

/// `/cpt/declaration_list`: the whole list, most upflow first.
#[derive(Debug, Serialize, JsonSchema)]
pub struct DeclarationList {
    pub t_ns: u64,
    pub len: u32,
    pub points: Vec<Point>,
}

/// `/cpt/declaration`.
#[derive(Debug, Serialize, JsonSchema)]
pub struct Declaration {
    pub x_m: f64,
    pub y_m: f64,
    /// Declared at `declaration.at_time_s`, without the rule agreeing.
    pub low_confidence: bool,
    /// Which of the mission's declarations this is (0 the first).
    pub index: u8,
    /// The map's 95 % region at the declaration, m² (0 without a map).
    pub region_m2: f64,
    /// Probability of a source there against none (the planner's
    /// `Declared::confidence`).
    pub confidence: f64,
}

/// `/cpt/abort`: the watchdog's abort message as received (every field),
/// or the planner's cage abort (source `planner`: no code, verdict or
/// resets).
#[derive(Debug, Serialize, JsonSchema)]
pub struct Abort {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_ns: Option<u64>,
    /// Who says so: `watchdog` for the watchdog's message (latched or not:
    /// its latch, its record and its resets as it reports them);
    /// `operator reset` for the watchdog's first unlatched message after a
    /// latched one of the same run (an operator's reset cleared the latch,
    /// `resets` and `reset_reason` say which); `planner` for the planner's
    /// own cage abort.
    pub source: &'static str,
    pub latched: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resets: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reset_reason: Option<String>,
    /// The cause's name, `none`, or `invalid_code`.
    pub cause: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cause_code: Option<u8>,
    /// 0 healthy, 1 degraded, 2 abort.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verdict: Option<u8>,
    pub outside_m: f64,
    /// Whether the latch file agrees with the watchdog's latch: `ok`,
    /// `pending`, `missing`, `not_private`, `unreadable`, `unwritable`,
    /// `disagrees` or `invalid_code`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latch_record: Option<&'static str>,
    /// Faults of the latch's record seen by this watchdog.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latch_faults: Option<u32>,
}

/// `/cpt/event`: the planner's other events.
#[derive(Debug, Serialize, JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum PlannerEvent {
    MapEstimate {
        mean_x_m: f64,
        mean_y_m: f64,
        map_x_m: f64,
        map_y_m: f64,
        region95_m2: f64,
    },
    CloverleafDone {
        n: u32,
    },
    CageOverride {
        outside_m: f64,
    },
    CageCleared,
    FaultRaised {
        fault: &'static str,
    },
    FaultCleared {
        fault: &'static str,
    },
}

/// A loop's statistics over a window (ns).
#[derive(Debug, Serialize, JsonSchema)]
pub struct Window {
    pub cycles: u64,
    pub late_p50_ns: u64,
    pub late_p99_ns: u64,
    pub late_p999_ns: u64,
    pub late_max_ns: u64,
    pub compute_p50_ns: u64,
    pub compute_p99_ns: u64,
    pub compute_max_ns: u64,
    pub misses: u64,
    pub skips: u64,
}

impl From<&cpt_protocol::wire::LoopWindow> for Window {
    fn from(w: &cpt_protocol::wire::LoopWindow) -> Window {
        Window {
            cycles: w.cycles,
            late_p50_ns: w.late_p50_ns,
            late_p99_ns: w.late_p99_ns,
            late_p999_ns: w.late_p999_ns,
            late_max_ns: w.late_max_ns,
            compute_p50_ns: w.compute_p50_ns,
            compute_p99_ns: w.compute_p99_ns,
            compute_max_ns: w.compute_max_ns,
            misses: w.misses,
            skips: w.skips,
        }
    }
}

/// The executive's reaction latency (sample publication to command
/// publication), ns.
#[derive(Debug, Serialize, JsonSchema)]
pub struct Reaction {
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
    pub count: u64,
}

/// `/cpt/loop_stats`: a daemon's `LoopStats`.
#[derive(Debug, Serialize, JsonSchema)]
pub struct LoopStats {
    pub process: &'static str,
    pub period_ns: u64,
    pub window: Window,
    pub total: Window,
    pub reaction_ns: Reaction,
    pub foreign_epoch: u64,
    pub seq_gaps: u64,
}

/// `/cpt/log`: the writer's own counts.
#[derive(Debug, Serialize, JsonSchema)]
pub struct LogRecord {
    pub dropped: u64,
    pub maps_dropped: u64,
    pub messages: u64,
    /// The record written as the log closed.
    #[serde(rename = "final")]
    pub last: bool,
}
