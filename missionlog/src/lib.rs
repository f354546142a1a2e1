//! The mission log: one MCAP file per mission (`cpt run`, `cpt sim`), with
//! a JSON-schema channel per record kind, the mission file and scenario as
//! attachments and the seed and run facts as metadata. Foxglove and the
//! `mcap` readers open it as it is.
//!
//! Contract:
//! - Producers hand fixed-size [`Entry`] values to a [`LogWriter`]; in a
//!   control loop [`LogWriter::push`] never blocks and never allocates
//!   (a bounded lock-free queue; a full queue drops the entry and counts
//!   it, and the count is written to the log and returned by
//!   [`LogWriter::finish`]). Encoding and file I/O happen on the writer's
//!   own thread.
//! - Key entries ([`Entry::is_key`]: the declaration, aborts) are on disk
//!   (chunk closed, `fdatasync`) before the writer takes the next entry, so
//!   a crash a moment later loses none of them; the rest is flushed at
//!   least once per [`FLUSH_INTERVAL`].
//! - Message log times are mission (sample) time in ns; publish times are
//!   the producer's `CLOCK_MONOTONIC` stamp where it has one.
//! - Floats are written as the shortest decimal that reads back to the
//!   same bits, so a replay from the log is bit-exact.
//!
//! - A long mission's log is a sequence of files ([`writer::Rotation`]:
//!   `mission.mcap`, `mission.1.mcap`, ...), each a complete MCAP with its
//!   own summary and the mission file attached, so the writer's memory is
//!   bounded by a file's, not the mission's, and a crash leaves every file
//!   but the last closed.
//!
//! [`reader::read`] reads a finished log or one cut short by a crash (up
//! to the last complete chunk), the whole sequence of a rotated one, and
//! says which.

pub mod daemonlog;
pub mod encode;
pub mod messages;
pub mod reader;
pub mod writer;

use cpt_protocol::sample::SensorSample;
use cpt_protocol::wire::{AbortMsg, LoopStatsMsg, StatusMsg};
use serde::{Deserialize, Serialize};

use cpt_planner::{Behavior, Event, Output, Planner, V2};
use cpt_protocol::wire::STATUS_LIST_HEAD;
use cpt_protocol::MAX_SOURCES;

pub use encode::{Encoder, Output as EncoderOutput};
pub use messages::schema;
pub use reader::{read, MissionLog};
pub use writer::{sequence_path, LogClock, LogMeta, LogWriter, Overflow, Rotation, Written};

/// MCAP profile string of cpt mission logs; bumped with the record layout.
pub const PROFILE: &str = "cpt-mission-log.v1";

/// Name of the mission-file attachment (the planner of a replay is built
/// from it).
pub const MISSION_ATTACHMENT: &str = "mission.toml";
/// Name of the scenario attachment (simulated missions only).
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";
/// Name of the metadata record holding seed, mode and run facts.
pub const METADATA_NAME: &str = "cpt";

/// The metadata fact holding mission time 0 on the Unix clock (ns) when
/// the log times are dates; the reader takes it off again.
pub const LOG_TIME_ORIGIN_FACT: &str = "log_time_origin_unix_ns";

/// Longest time an entry that is not a key event stays in memory before
/// it is written out, one chunk per flush (daemons only; lockstep logs are
/// chunked by size). A few seconds make chunks of tens to hundreds of kB,
/// which compress and index well (one a second made a 10-day mission's
/// index 290 MB); a power loss loses at most this much of what is not a
/// key entry.
pub const FLUSH_INTERVAL: std::time::Duration = std::time::Duration::from_secs(5);

/// The channels, in the order they are registered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Topic {
    Sample = 0,
    Command,
    Status,
    Behavior,
    Detection,
    DeclarationPoint,
    DeclarationList,
    Declaration,
    Abort,
    Event,
    LoopStats,
    Log,
    /// Foxglove's `foxglove.LocationFix`: the vehicle's navigated position,
    /// for the Map panel (needs the mission's origin in [`LogMeta`]).
    Location,
    /// `foxglove.LocationFix` of the declared source.
    DeclaredLocation,
    /// `foxglove.LocationFix` of the true source (simulation only).
    TrueSourceLocation,
    /// `foxglove.Grid` of the source-likelihood map, every
    /// [`MAP_LOG_PERIOD_NS`] of mission time.
    Map,
    /// `foxglove.PoseInFrame` of the vehicle in the local frame (position
    /// and heading), every sample with a valid position.
    Pose,
    /// `foxglove.SceneUpdate`: the OpArea and the cage abort line at the
    /// start (and the true source in simulation), the declared source.
    Scene,
}

impl Topic {
    pub const ALL: [Topic; 18] = [
        Topic::Sample,
        Topic::Command,
        Topic::Status,
        Topic::Behavior,
        Topic::Detection,
        Topic::DeclarationPoint,
        Topic::DeclarationList,
        Topic::Declaration,
        Topic::Abort,
        Topic::Event,
        Topic::LoopStats,
        Topic::Log,
        Topic::Location,
        Topic::DeclaredLocation,
        Topic::TrueSourceLocation,
        Topic::Map,
        Topic::Pose,
        Topic::Scene,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::Sample => "/cpt/sample",
            Topic::Command => "/cpt/command",
            Topic::Status => "/cpt/status",
            Topic::Behavior => "/cpt/behavior",
            Topic::Detection => "/cpt/detection",
            Topic::DeclarationPoint => "/cpt/declaration_point",
            Topic::DeclarationList => "/cpt/declaration_list",
            Topic::Declaration => "/cpt/declaration",
            Topic::Abort => "/cpt/abort",
            Topic::Event => "/cpt/event",
            Topic::LoopStats => "/cpt/loop_stats",
            Topic::Log => "/cpt/log",
            Topic::Location => "/cpt/location",
            Topic::DeclaredLocation => "/cpt/declared_location",
            Topic::TrueSourceLocation => "/cpt/true_source_location",
            Topic::Map => "/cpt/map",
            Topic::Pose => "/cpt/pose",
            Topic::Scene => "/cpt/scene",
        }
    }

    /// The schema's name: Foxglove's well-known name where the message is
    /// one of its schemas (its panels find them by name), else the topic.
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Location | Topic::DeclaredLocation | Topic::TrueSourceLocation => {
                "foxglove.LocationFix"
            }
            Topic::Map => "foxglove.Grid",
            Topic::Pose => "foxglove.PoseInFrame",
            Topic::Scene => "foxglove.SceneUpdate",
            t => t.name(),
        }
    }

    pub fn from_name(name: &str) -> Option<Topic> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// Where a command came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CommandKind {
    /// The planner's answer to the sample `sample_seq`.
    Planner,
    /// The safe command, because the watchdog's abort is latched; the
    /// planner still ran on the sample.
    Abort,
    /// The safe command, sent because no sample arrived within its budget
    /// (answers no sample: `sample_seq` 0).
    Stale,
}

/// A command as it left the executive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CommandRecord {
    pub t_ns: u64,
    pub stamp_ns: u64,
    pub sample_seq: u64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    /// Altitude request; absent (logs from before it existed) = none.
    #[serde(default)]
    pub altitude_m: Option<f64>,
    pub kind: CommandKind,
}

/// A sample as the planner received it, with its publication stamp.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SampleRecord {
    pub stamp_ns: u64,
    pub sample: SensorSample,
}

/// One record for the log, fixed-size so the queue never allocates.
#[derive(Clone, Copy, Debug)]
pub enum Entry {
    Sample(SampleRecord),
    Command(CommandRecord),
    Status(StatusMsg),
    /// A planner event of the tick at `t_ns`.
    Event {
        t_ns: u64,
        event: Event,
    },
    /// Point `index` of the declaration list (`len` points) at `t_ns`;
    /// the writer joins the points of one list into one message.
    ListPoint {
        t_ns: u64,
        index: u32,
        len: u32,
        at: V2,
    },
    /// The watchdog's abort, as received.
    Abort(AbortMsg),
    LoopStats(LoopStatsMsg),
}

impl Entry {
    /// Entries that are synced to disk as soon as the writer sees them.
    pub fn is_key(&self) -> bool {
        matches!(
            self,
            Entry::Abort(_)
                | Entry::Event {
                    event: Event::SourceDeclared { .. } | Event::CageAbort { .. },
                    ..
                }
        )
    }
}

/// Queue one tick: the sample the planner received, the command that
/// answered it, the planner's events and the status after the tick. The
/// executive daemon and the lockstep engine both log through this.
pub fn push_tick(
    log: &LogWriter,
    sample: SampleRecord,
    command: CommandRecord,
    out: &Output,
    planner: &Planner,
    status: StatusMsg,
) {
    log.push(Entry::Sample(sample));
    log.push(Entry::Command(command));
    push_events(log, command.t_ns, out, planner);
    log.push(Entry::Status(status));
}

/// Queue the planner events of one tick (and the declaration list when it
/// changed); shared by the executive daemon and the lockstep engine.
pub fn push_events(log: &LogWriter, t_ns: u64, out: &Output, planner: &Planner) {
    let mut list_changed = false;
    for e in out.events.as_slice() {
        list_changed |= matches!(e, Event::DeclarationPoint { .. });
        log.push(Entry::Event { t_ns, event: *e });
    }
    if list_changed {
        let list = planner.declaration_list();
        let len = list.len() as u32;
        for (i, p) in list.iter().enumerate() {
            log.push(Entry::ListPoint {
                t_ns,
                index: i as u32,
                len,
                at: p.at,
            });
        }
    }
}

/// Fold one tick's output into the running status (counters, list head,
/// every declaration, faults). Allocation-free.
pub fn update_status(st: &mut StatusMsg, planner: &Planner, out: &Output) {
    st.behavior = out.behavior as u8;
    st.cage_active = out.cage_active;
    st.outside_m = out.outside_m;
    for e in out.events.as_slice() {
        match *e {
            Event::Detection { .. } => st.detections += 1,
            Event::DeclarationPoint { .. } => st.declaration_points += 1,
            Event::CageOverride { .. } => st.cage_overrides += 1,
            Event::Switched { to, .. } => match to {
                Behavior::TrackOut => st.track_outs += 1,
                Behavior::Reacquire => st.reacquires += 1,
                Behavior::FindPlume => st.find_entries += 1,
                _ => {}
            },
            _ => {}
        }
    }
    let list = planner.declaration_list();
    st.list_len = list.len() as u32;
    for (i, p) in list.iter().take(STATUS_LIST_HEAD).enumerate() {
        st.list_head[i] = [p.at.x, p.at.y];
    }
    if let Some(d) = planner.declared() {
        st.declared = true;
        st.declared_x_m = d.x;
        st.declared_y_m = d.y;
    }
    let declarations = planner.declarations();
    st.n_declared = declarations.len().min(MAX_SOURCES) as u8;
    for (i, d) in declarations.iter().take(MAX_SOURCES).enumerate() {
        st.decl_xy_m[i] = [d.at.x, d.at.y];
        st.decl_t_ns[i] = d.t.0;
        st.decl_region_m2[i] = d.region_m2;
        st.decl_confidence[i] = d.confidence;
        st.decl_low_confidence[i] = d.low_confidence;
    }
    st.faults = planner
        .active_faults()
        .fold(0u8, |acc, f| acc | (1 << f as u8));
    st.declared_low_confidence = planner.declared_low_confidence();
    if let Some(e) = planner.source_map().and_then(|m| m.estimate()) {
        st.map_valid = true;
        st.map_mean_x_m = e.mean.x;
        st.map_mean_y_m = e.mean.y;
        st.map_peak_x_m = e.map.x;
        st.map_peak_y_m = e.map.y;
        st.map_region_m2 = e.region_m2;
        st.map_detections = e.detections;
    }
}

/// The map in compact form for `cpt/map`, as of its last estimate; false
/// (and `g` unchanged but for its arrays) before the first estimate.
/// Allocation-free.
pub fn fill_map_grid(
    g: &mut cpt_protocol::wire::MapGridMsg,
    map: &cpt_planner::map::SourceMap,
) -> bool {
    use cpt_protocol::wire::{MAP_GRID_MAX_X, MAP_GRID_MAX_Y};
    let (Some(est), Some((nx, ny, k))) = (
        map.estimate(),
        map.compact(MAP_GRID_MAX_X, MAP_GRID_MAX_Y, &mut g.levels, &mut g.region),
    ) else {
        return false;
    };
    let (_, _, cell) = map.shape();
    let o = map.origin();
    g.nx = nx as u16;
    g.ny = ny as u16;
    g.cell_m = cell * k as f64;
    g.origin_x_m = o.x;
    g.origin_y_m = o.y;
    g.mean_x_m = est.mean.x;
    g.mean_y_m = est.mean.y;
    g.region_m2 = est.region_m2;
    true
}

/// Mission time between two maps in the log (`/cpt/map`): 10 s, about
/// 180 maps in a 30-minute mission.
pub const MAP_LOG_PERIOD_NS: u64 = 10_000_000_000;

/// The source-likelihood map in compact form, refilled whenever the map
/// has taken a reading (the executive publishes it on iceoryx2), and into
/// the mission log every [`MAP_LOG_PERIOD_NS`]. The executive and the
/// lockstep engine both feed through this. Allocates at start only.
#[derive(Default)]
pub struct MapGridFeed {
    grid: Box<cpt_protocol::wire::MapGridMsg>,
    readings: Option<(u32, u32)>,
    next_log_ns: u64,
}

impl MapGridFeed {
    /// After the planner's deferred work of the tick at `t_ns`: the grid,
    /// refilled, when the map has taken a reading since the last call
    /// (logged into `log` when the period is due).
    pub fn update(
        &mut self,
        planner: &cpt_planner::Planner,
        t_ns: u64,
        log: Option<&LogWriter>,
    ) -> Option<&cpt_protocol::wire::MapGridMsg> {
        let map = planner.source_map()?;
        let readings = map.estimate().map(|e| (e.detections, e.non_detections));
        if readings.is_none() || readings == self.readings {
            return None;
        }
        self.readings = readings;
        if !fill_map_grid(&mut self.grid, map) {
            return None;
        }
        if let Some(l) = log {
            if t_ns >= self.next_log_ns {
                self.next_log_ns = t_ns.saturating_add(MAP_LOG_PERIOD_NS);
                l.push_map(t_ns, &self.grid);
            }
        }
        Some(&self.grid)
    }
}

/// Whether `(x_m, y_m)` lies in a compact cell of the grid's 95 % region
/// (false outside the grid). A compact cell counts when it holds any cell
/// of the region, so this is the region at the grid's resolution.
pub fn grid_region_contains(g: &cpt_protocol::wire::MapGridMsg, x_m: f64, y_m: f64) -> bool {
    if !(g.cell_m > 0.0 && x_m.is_finite() && y_m.is_finite()) {
        return false;
    }
    let fx = (x_m - g.origin_x_m) / g.cell_m;
    let fy = (y_m - g.origin_y_m) / g.cell_m;
    if fx < 0.0 || fy < 0.0 || fx >= f64::from(g.nx) || fy >= f64::from(g.ny) {
        return false;
    }
    let i = fy as usize * usize::from(g.nx) + fx as usize;
    g.region.get(i).is_some_and(|&c| c == 1)
}

#[cfg(test)]
mod tests;
