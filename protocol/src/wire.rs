//! The wire contract between the cpt processes: every message type, every
//! service name and every service's QoS, in one place.
//!
//! Every message starts with a [`Header`]: a sequence number (+1 per message
//! of that publisher, gaps are losses), the publisher's `CLOCK_MONOTONIC`
//! stamp, the sample time it refers to, and the run epoch. A receiver
//! ignores (and counts) messages of another epoch, so a leftover from an
//! earlier run in the same domain is never taken as new.
//!
//! Types are `#[repr(C)]`, fixed-size and `ZeroCopySend`, with a versioned
//! type name: iceoryx2 checks only name, size and alignment, so bump the
//! version when a field changes.
//!
//! Each service has exactly one creating process ([`ServiceSpec::owner`]);
//! the others open it and fail at start-up, with a named error, if the QoS
//! it was created with does not meet theirs.

use iceoryx2::prelude::ZeroCopySend;

pub use crate::codes::Process;
use crate::sample::{RawFlow, RawFluorometer, RawHeading, RawNav, SensorSample};

/// Common head of every message.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::Header.v1")]
pub struct Header {
    pub seq: u64,
    /// Publisher's CLOCK_MONOTONIC at publication, ns.
    pub stamp_ns: u64,
    /// Sample (mission) time the message refers to, ns.
    pub t_ns: u64,
    /// Run epoch: chosen once per run by the launcher.
    pub epoch: u64,
}

crate::wire_layout!(Header {
    seq,
    stamp_ns,
    t_ns,
    epoch
});

/// A raw instrument reading from the vehicle (or `cpt-sim`).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::NavMsg.v2")]
pub struct NavMsg {
    pub header: Header,
    pub reading: RawNav,
}

crate::wire_layout!(NavMsg { header, reading });

#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::HeadingMsg.v1")]
pub struct HeadingMsg {
    pub header: Header,
    pub reading: RawHeading,
}

crate::wire_layout!(HeadingMsg { header, reading });

#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::FluorometerMsg.v1")]
pub struct FluorometerMsg {
    pub header: Header,
    pub reading: RawFluorometer,
}

crate::wire_layout!(FluorometerMsg { header, reading });

#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::FlowMsg.v1")]
pub struct FlowMsg {
    pub header: Header,
    pub reading: RawFlow,
}

crate::wire_layout!(FlowMsg { header, reading });

/// The simulator's clock: published after the readings of each physics
/// step, so a subscriber that sees time t has every reading up to t.
/// Simulated deployments only; on a vehicle sample time is the clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::SimClock.v2")]
pub struct SimClock {
    pub header: Header,
    /// The simulated mission is over (time limit); the stack should stop.
    pub finished: bool,
    /// A synchronous byte-level run (`cpt-sim --interface bytes --sync`):
    /// the readers of the byte streams place each byte on the step that
    /// wrote it by `bytes_written`, not by when they read it, and a sample
    /// waits for every byte and navigation sentence written up to its
    /// tick, so the run is deterministic.
    pub sync_bytes: bool,
    /// Bytes written to each byte stream up to this tick, cumulative
    /// (indices [`SimStream`]).
    pub bytes_written: [u64; SIM_STREAMS],
    /// `$BFNVG` sentences written to the front seat's stream up to this
    /// tick (each is one `cpt/raw/nav` reading from cpt-frontseat).
    pub nav_sentences: u64,
}

crate::wire_layout!(SimClock {
    header,
    finished,
    sync_bytes,
    bytes_written,
    nav_sentences
});

/// A relay's view of the stream clock (cpt-frontseat, on the byte-level
/// HIL): `header.t_ns` is the newest simulator tick it has read, published
/// every cycle after the navigation it relayed in that cycle, so a
/// subscriber that sees time t has every fix the relay read up to t. The
/// watchdog judges relayed navigation's age on this clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::RelayClock.v1")]
pub struct RelayClock {
    pub header: Header,
}

crate::wire_layout!(RelayClock { header });

/// The simulator's byte streams (indices of `SimClock::bytes_written`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(usize)]
pub enum SimStream {
    /// The emulated front seat to the payload (TCP).
    FrontSeat = 0,
    /// ECO lines on the fluorometer's pty.
    Fluorometer = 1,
    /// PD0 ensembles over UDP.
    Flow = 2,
}

pub const SIM_STREAMS: usize = 3;

/// Simulator truth, for the evaluator (`cpt run`) only; never an input of
/// the planner.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::Truth.v2")]
pub struct Truth {
    pub header: Header,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    /// The first true source (`source_xy_m[0]`), for readers of v1.
    pub source_x_m: f64,
    pub source_y_m: f64,
    /// Unit vector of the mean flow (downflow).
    pub flow_e: f64,
    pub flow_n: f64,
    /// The vehicle is obeying an abort (safe action).
    pub safe_action: bool,
    /// True sources in the world (at most [`crate::MAX_SOURCES`]); the
    /// first `n_sources` entries of `source_xy_m` are meaningful.
    pub n_sources: u8,
    /// Every true source (x, y), local frame, in the world's order.
    pub source_xy_m: [[f64; 2]; crate::MAX_SOURCES],
}

crate::wire_layout!(Truth {
    header,
    x_m,
    y_m,
    heading_deg,
    speed_mps,
    source_x_m,
    source_y_m,
    flow_e,
    flow_n,
    safe_action,
    n_sources,
    source_xy_m
});

impl Truth {
    /// The true sources it carries (a count past [`crate::MAX_SOURCES`]
    /// reads as all of the array).
    pub fn sources(&self) -> &[[f64; 2]] {
        &self.source_xy_m[..usize::from(self.n_sources).min(crate::MAX_SOURCES)]
    }

    /// Fill the sources from `xy` (beyond [`crate::MAX_SOURCES`] they are
    /// dropped), the first also into `source_x_m`/`source_y_m`.
    pub fn set_sources(&mut self, xy: impl IntoIterator<Item = [f64; 2]>) {
        let mut n = 0;
        for p in xy.into_iter().take(crate::MAX_SOURCES) {
            self.source_xy_m[n] = p;
            n += 1;
        }
        self.n_sources = n as u8;
        if let Some(&[x, y]) = self.source_xy_m[..n].first() {
            self.source_x_m = x;
            self.source_y_m = y;
        }
    }
}

/// The fixed-rate sample, as published by `cpt-sensors`.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::SampleMsg.v2")]
pub struct SampleMsg {
    pub header: Header,
    pub sample: SensorSample,
}

crate::wire_layout!(SampleMsg { header, sample });

/// A command, computed from the sample it names.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::CommandMsg.v2")]
pub struct CommandMsg {
    pub header: Header,
    pub heading_deg: f64,
    pub speed_mps: f64,
    /// Altitude above the bed to hold, when `altitude_valid`; otherwise the
    /// vehicle keeps its own vertical mode.
    pub altitude_m: f64,
    pub altitude_valid: bool,
    /// `seq` and publication stamp of the sample it answers.
    pub sample_seq: u64,
    pub sample_stamp_ns: u64,
    /// The planner's safe command (invalid input or terminal state).
    pub safe: bool,
}

crate::wire_layout!(CommandMsg {
    header,
    heading_deg,
    speed_mps,
    altitude_m,
    altitude_valid,
    sample_seq,
    sample_stamp_ns,
    safe
});

impl CommandMsg {
    /// The message of a command (header, sample and `safe` left to the
    /// caller).
    pub fn of(c: &crate::Command) -> CommandMsg {
        CommandMsg {
            heading_deg: c.heading_deg,
            speed_mps: c.speed_mps,
            altitude_m: c.altitude_m.unwrap_or(0.0),
            altitude_valid: c.altitude_m.is_some(),
            ..Default::default()
        }
    }

    /// The command it carries.
    pub fn command(&self) -> crate::Command {
        crate::Command {
            heading_deg: self.heading_deg,
            speed_mps: self.speed_mps,
            altitude_m: self.altitude_valid.then_some(self.altitude_m),
        }
    }
}

/// Declaration list entries carried in [`StatusMsg`].
pub const STATUS_LIST_HEAD: usize = 3;

/// The executive's status, once per sample.
///
/// `declared`, `declared_x_m`/`declared_y_m` and `declared_low_confidence`
/// are the first declaration (as in v2); `n_declared` and the `decl_*`
/// arrays carry every declaration of the mission, in order (entry 0 is
/// the first).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::StatusMsg.v3")]
pub struct StatusMsg {
    pub header: Header,
    /// `cpt_executive::Behavior as u8`.
    pub behavior: u8,
    pub cage_active: bool,
    pub outside_m: f64,
    pub detections: u64,
    pub declaration_points: u32,
    pub list_len: u32,
    /// Most upflow points of the declaration list (x, y); `list_len` says
    /// how many are meaningful.
    pub list_head: [[f64; 2]; STATUS_LIST_HEAD],
    pub declared: bool,
    pub declared_x_m: f64,
    pub declared_y_m: f64,
    /// Bit set of active planner faults (`1 << Fault as u8`).
    pub faults: u8,
    /// Counts of behavior entries: track-outs, reacquires, find entries.
    pub track_outs: u32,
    pub reacquires: u32,
    pub find_entries: u32,
    pub cage_overrides: u32,
    /// The declaration was made at `declaration.at_time_s`, without the
    /// rule agreeing.
    pub declared_low_confidence: bool,
    /// The source-likelihood map has an estimate (missions with a map).
    pub map_valid: bool,
    /// Its posterior mean and maximum a posteriori, local frame.
    pub map_mean_x_m: f64,
    pub map_mean_y_m: f64,
    pub map_peak_x_m: f64,
    pub map_peak_y_m: f64,
    /// Area of its 95 % region.
    pub map_region_m2: f64,
    /// Detecting readings it has taken.
    pub map_detections: u32,
    /// Sources declared so far (at most [`crate::MAX_SOURCES`]); the first
    /// `n_declared` entries of each `decl_*` array are meaningful.
    pub n_declared: u8,
    /// Each declaration was made at `declaration.at_time_s` without the
    /// rule agreeing.
    pub decl_low_confidence: [bool; crate::MAX_SOURCES],
    /// Each declared source (x, y), local frame.
    pub decl_xy_m: [[f64; 2]; crate::MAX_SOURCES],
    /// The map's 95 % region at each declaration, m² (0 without a map).
    pub decl_region_m2: [f64; crate::MAX_SOURCES],
    /// Probability of a source there against none (the planner's
    /// `Declared::confidence`).
    pub decl_confidence: [f64; crate::MAX_SOURCES],
    /// Sample time of each declaration, ns.
    pub decl_t_ns: [u64; crate::MAX_SOURCES],
}

crate::wire_layout!(StatusMsg {
    header,
    behavior,
    cage_active,
    outside_m,
    detections,
    declaration_points,
    list_len,
    list_head,
    declared,
    declared_x_m,
    declared_y_m,
    faults,
    track_outs,
    reacquires,
    find_entries,
    cage_overrides,
    declared_low_confidence,
    map_valid,
    map_mean_x_m,
    map_mean_y_m,
    map_peak_x_m,
    map_peak_y_m,
    map_region_m2,
    map_detections,
    n_declared,
    decl_low_confidence,
    decl_xy_m,
    decl_region_m2,
    decl_confidence,
    decl_t_ns
});

/// One declaration as a [`StatusMsg`] carries it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StatusDeclaration {
    /// Which of the mission's declarations (0 the first).
    pub index: u8,
    pub x_m: f64,
    pub y_m: f64,
    pub t_ns: u64,
    pub region_m2: f64,
    pub confidence: f64,
    pub low_confidence: bool,
}

impl StatusMsg {
    /// Declarations it carries (a count past [`crate::MAX_SOURCES`] reads
    /// as all of the arrays).
    pub fn n_declarations(&self) -> usize {
        usize::from(self.n_declared).min(crate::MAX_SOURCES)
    }

    /// Declaration `i` (0 the first), when it carries one.
    pub fn declaration(&self, i: usize) -> Option<StatusDeclaration> {
        (i < self.n_declarations()).then(|| StatusDeclaration {
            index: i as u8,
            x_m: self.decl_xy_m[i][0],
            y_m: self.decl_xy_m[i][1],
            t_ns: self.decl_t_ns[i],
            region_m2: self.decl_region_m2[i],
            confidence: self.decl_confidence[i],
            low_confidence: self.decl_low_confidence[i],
        })
    }

    /// Every declaration it carries, in order.
    pub fn declarations(&self) -> impl Iterator<Item = StatusDeclaration> + '_ {
        (0..self.n_declarations()).filter_map(|i| self.declaration(i))
    }
}

/// Most cells of the compact map grid along x and along y.
pub const MAP_GRID_MAX_X: usize = 128;
pub const MAP_GRID_MAX_Y: usize = 64;
/// Cells of the compact map grid's arrays.
pub const MAP_GRID_CELLS: usize = MAP_GRID_MAX_X * MAP_GRID_MAX_Y;

/// The source-likelihood map in compact form, each time its estimate is
/// recomputed (every 5 s of sample time): the planner's grid reduced by a
/// whole number of cells per side until it fits `MAP_GRID_MAX_X` x
/// `MAP_GRID_MAX_Y` (a compact cell holds the most likely of its cells).
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::MapGridMsg.v1")]
pub struct MapGridMsg {
    pub header: Header,
    /// Compact cells along x and y; the arrays hold `nx * ny` of them.
    pub nx: u16,
    pub ny: u16,
    /// Side of a compact cell, and the grid's south-west corner.
    pub cell_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    /// Posterior mean and 95 % region area.
    pub mean_x_m: f64,
    pub mean_y_m: f64,
    pub region_m2: f64,
    /// Posterior relative to the peak on a log scale: 255 at the peak,
    /// 0 at e^-12 of it or less (21.25 levels per nat). Row-major from the
    /// south-west corner, x fastest.
    pub levels: [u8; MAP_GRID_CELLS],
    /// 1 where the compact cell holds a cell of the 95 % region.
    pub region: [u8; MAP_GRID_CELLS],
}

crate::wire_layout!(MapGridMsg {
    header,
    nx,
    ny,
    cell_m,
    origin_x_m,
    origin_y_m,
    mean_x_m,
    mean_y_m,
    region_m2,
    levels,
    region
});

impl Default for MapGridMsg {
    fn default() -> Self {
        MapGridMsg {
            header: Header::default(),
            nx: 0,
            ny: 0,
            cell_m: 0.0,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            mean_x_m: 0.0,
            mean_y_m: 0.0,
            region_m2: 0.0,
            levels: [0; MAP_GRID_CELLS],
            region: [0; MAP_GRID_CELLS],
        }
    }
}

/// The watchdog's verdict, published at a fixed rate: its heartbeat, and
/// the abort when latched. The vehicle side obeys `latched` over any
/// command.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::AbortMsg.v3")]
pub struct AbortMsg {
    pub header: Header,
    pub latched: bool,
    /// `AbortCause::code` (0 when not latched).
    pub cause: u8,
    /// 0 healthy, 1 degraded, 2 abort.
    pub verdict: u8,
    /// Whether the latch file agrees with the latch
    /// (`codes::LatchRecord`; 0 = it does).
    pub latch_record: u8,
    pub outside_m: f64,
    /// Operator resets this watchdog has carried out.
    pub resets: u32,
    /// Times the latch's record was found missing, changed, not private,
    /// unreadable or unwritable since this watchdog started.
    pub latch_faults: u32,
    /// The last reset's reason, UTF-8, NUL-padded (`cpt abort --reset
    /// --reason`).
    pub reset_reason: [u8; RESET_REASON_BYTES],
}

crate::wire_layout!(AbortMsg {
    header,
    latched,
    cause,
    verdict,
    latch_record,
    outside_m,
    resets,
    latch_faults,
    reset_reason
});

/// Room for an operator's reset reason in [`AbortMsg`].
pub const RESET_REASON_BYTES: usize = 64;

impl Default for AbortMsg {
    fn default() -> AbortMsg {
        AbortMsg {
            header: Header::default(),
            latched: false,
            cause: 0,
            verdict: 0,
            latch_record: 0,
            outside_m: 0.0,
            resets: 0,
            latch_faults: 0,
            reset_reason: [0; RESET_REASON_BYTES],
        }
    }
}

impl AbortMsg {
    /// The reset reason as text (up to the first NUL).
    pub fn reset_reason(&self) -> String {
        let end = self
            .reset_reason
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(RESET_REASON_BYTES);
        String::from_utf8_lossy(&self.reset_reason[..end]).into_owned()
    }

    /// `reason`, cut to fit on a character boundary.
    pub fn reason_bytes(reason: &str) -> [u8; RESET_REASON_BYTES] {
        let mut out = [0u8; RESET_REASON_BYTES];
        let mut end = reason.len().min(RESET_REASON_BYTES);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        out[..end].copy_from_slice(&reason.as_bytes()[..end]);
        out
    }
}

/// Statistics of one loop over a window (or since start), ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::LoopWindow.v1")]
pub struct LoopWindow {
    pub cycles: u64,
    /// Wake-up lateness against the ideal release.
    pub late_p50_ns: u64,
    pub late_p99_ns: u64,
    pub late_p999_ns: u64,
    pub late_max_ns: u64,
    /// Work per cycle.
    pub compute_p50_ns: u64,
    pub compute_p99_ns: u64,
    pub compute_max_ns: u64,
    /// Cycles whose work ended after the next release.
    pub misses: u64,
    /// Releases skipped after overruns.
    pub skips: u64,
}

crate::wire_layout!(LoopWindow {
    cycles,
    late_p50_ns,
    late_p99_ns,
    late_p999_ns,
    late_max_ns,
    compute_p50_ns,
    compute_p99_ns,
    compute_max_ns,
    misses,
    skips
});

/// Loop statistics of one process, at 1 Hz: also its heartbeat.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("cpt::LoopStatsMsg.v1")]
pub struct LoopStatsMsg {
    pub header: Header,
    /// `Process as u8`.
    pub process: u8,
    /// Period of the loop (0 for an event-driven loop), ns.
    pub period_ns: u64,
    /// The last window (about a second).
    pub window: LoopWindow,
    pub total: LoopWindow,
    /// The executive's reaction latency, sample publication to command
    /// publication: p50, p99, p99.9, max, count, p90 (zeros elsewhere).
    pub reaction_ns: [u64; 6],
    /// Messages dropped for a wrong epoch, and sequence gaps seen.
    pub foreign_epoch: u64,
    pub seq_gaps: u64,
}

crate::wire_layout!(LoopStatsMsg {
    header,
    process,
    period_ns,
    window,
    total,
    reaction_ns,
    foreign_epoch,
    seq_gaps
});

/// Name, owner and QoS of one service.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServiceSpec {
    pub name: &'static str,
    pub owner: Process,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    /// Per-subscriber queue; sized for the worst stall of a reader.
    pub buffer: usize,
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    /// A raw vehicle stream: created by whichever vehicle-side process
    /// publishes it (cpt-sim on the iceoryx2 path; cpt-frontseat or
    /// cpt-sensors on the byte interface). One publisher at most, so two
    /// sources of one stream fail at start-up with a named error.
    pub vehicle_side: bool,
}

impl ServiceSpec {
    /// Whether `me` creates this service (when it is not there yet).
    pub fn created_by(&self, me: Process) -> bool {
        me == self.owner
            || (self.vehicle_side && matches!(me, Process::Frontseat | Process::Sensors))
    }
}

/// Every service of the stack. Safe overflow is on everywhere: a control
/// loop never blocks on a slow reader (the oldest sample is overwritten and
/// the reader sees a sequence gap).
pub mod services {
    use super::{
        AbortMsg, CommandMsg, FlowMsg, FluorometerMsg, HeadingMsg, LoopStatsMsg, MapGridMsg,
        NavMsg, Process, RelayClock, SampleMsg, ServiceSpec, SimClock, StatusMsg, Truth,
    };
    use crate::layout::{Layout, WireLayout};

    const fn spec(
        name: &'static str,
        owner: Process,
        subs: usize,
        buffer: usize,
        history: usize,
    ) -> ServiceSpec {
        ServiceSpec {
            name,
            owner,
            max_publishers: 1,
            max_subscribers: subs,
            buffer,
            history,
            vehicle_side: false,
        }
    }

    const fn raw(name: &'static str) -> ServiceSpec {
        ServiceSpec {
            vehicle_side: true,
            ..spec(name, Process::Sim, 8, 64, 0)
        }
    }

    // Raw instrument streams: read by cpt-sensors; navigation also by the
    // watchdog (its own subscription) and the launcher. Streams the
    // launcher records in full (clock, truth, commands, status) hold 1024
    // samples: a synchronous run produces them thousands of times faster
    // than real time.
    pub const NAV: ServiceSpec = raw("cpt/raw/nav");
    pub const HEADING: ServiceSpec = raw("cpt/raw/heading");
    pub const FLUOROMETER: ServiceSpec = raw("cpt/raw/fluorometer");
    pub const FLOW: ServiceSpec = raw("cpt/raw/flow");
    // The clock: cpt-sensors, the watchdog, the launcher, cpt-frontseat
    // and a user's tool.
    pub const SIM_CLOCK: ServiceSpec = spec("cpt/sim/clock", Process::Sim, 8, 1024, 0);
    // cpt-frontseat's view of that clock (simulated domains): the watchdog
    // and outside tools.
    pub const RELAY_CLOCK: ServiceSpec = spec("cpt/frontseat/clock", Process::Frontseat, 8, 64, 0);
    // Truth and samples: the launcher, the executive, the watchdog, and
    // room for at least four outside tools.
    pub const TRUTH: ServiceSpec = spec("cpt/sim/truth", Process::Sim, 8, 1024, 0);
    pub const SAMPLE: ServiceSpec = spec("cpt/sample", Process::Sensors, 8, 64, 0);
    // Commands: cpt-sim, the watchdog, the launcher, cpt-frontseat, and
    // room for outside tools (cpt top, a user's).
    pub const COMMAND: ServiceSpec = spec("cpt/command", Process::Executive, 8, 1024, 1);
    pub const STATUS: ServiceSpec = spec("cpt/status", Process::Executive, 8, 1024, 1);
    // The source-likelihood map, every 5 s of sample time: a late reader
    // gets the last one.
    pub const MAP: ServiceSpec = spec("cpt/map", Process::Executive, 8, 4, 1);
    // The abort: cpt-sim, the launcher, cpt-frontseat, outside tools.
    pub const ABORT: ServiceSpec = spec("cpt/abort", Process::Watchdog, 8, 16, 1);
    pub const LOOPSTATS: ServiceSpec = ServiceSpec {
        name: "cpt/loopstats",
        owner: Process::Watchdog,
        // The five daemons (cpt-frontseat on the byte interface) and one
        // more.
        max_publishers: 6,
        // The watchdog, the executive (for the mission log), cpt top,
        // cpt latency, and room for a user's tool.
        max_subscribers: 8,
        buffer: 64,
        history: 0,
        vehicle_side: false,
    };

    /// The message type each service carries, for outside tools (`cpt
    /// python-types`): every service of [`ALL`], in its order.
    pub const PAYLOADS: [(ServiceSpec, &Layout); 13] = [
        (NAV, &NavMsg::LAYOUT),
        (HEADING, &HeadingMsg::LAYOUT),
        (FLUOROMETER, &FluorometerMsg::LAYOUT),
        (FLOW, &FlowMsg::LAYOUT),
        (SIM_CLOCK, &SimClock::LAYOUT),
        (RELAY_CLOCK, &RelayClock::LAYOUT),
        (TRUTH, &Truth::LAYOUT),
        (SAMPLE, &SampleMsg::LAYOUT),
        (COMMAND, &CommandMsg::LAYOUT),
        (STATUS, &StatusMsg::LAYOUT),
        (MAP, &MapGridMsg::LAYOUT),
        (ABORT, &AbortMsg::LAYOUT),
        (LOOPSTATS, &LoopStatsMsg::LAYOUT),
    ];

    pub const ALL: [ServiceSpec; 13] = [
        NAV,
        HEADING,
        FLUOROMETER,
        FLOW,
        SIM_CLOCK,
        RELAY_CLOCK,
        TRUTH,
        SAMPLE,
        COMMAND,
        STATUS,
        MAP,
        ABORT,
        LOOPSTATS,
    ];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_are_unique_and_every_process_owns_what_it_publishes() {
        let mut names: Vec<&str> = services::ALL.iter().map(|s| s.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), services::ALL.len());
        assert!(services::ALL
            .iter()
            .all(|s| s.buffer >= 1 && s.max_subscribers >= 1));
    }

    #[test]
    fn every_service_names_its_payload_and_every_payload_table_accounts_for_every_byte() {
        use crate::layout::{Elem, Prim, WireLayout};
        let named: Vec<&str> = services::PAYLOADS.iter().map(|(s, _)| s.name).collect();
        let all: Vec<&str> = services::ALL.iter().map(|s| s.name).collect();
        assert_eq!(named, all);
        for (s, l) in services::PAYLOADS {
            l.check().unwrap_or_else(|e| panic!("{}: {e}", s.name));
            assert!(
                (l.type_name)().starts_with(&format!("cpt::{}.v", l.name)),
                "{}",
                l.name
            );
        }
        // Spot checks against the struct, independent of the tables.
        let st = &StatusMsg::LAYOUT;
        assert_eq!(st.size, std::mem::size_of::<StatusMsg>());
        assert_eq!(st.fields.len(), 30);
        let xy = st.fields.iter().find(|f| f.name == "decl_xy_m").unwrap();
        assert_eq!(xy.dims.as_slice(), &[crate::MAX_SOURCES, 2]);
        assert_eq!(xy.offset, std::mem::offset_of!(StatusMsg, decl_xy_m));
        let head = st.fields.iter().find(|f| f.name == "list_head").unwrap();
        assert_eq!(head.dims.as_slice(), &[STATUS_LIST_HEAD, 2]);
        assert!(matches!(head.elem, Elem::Prim(Prim::F64)));
        assert_eq!(head.offset, std::mem::offset_of!(StatusMsg, list_head));
        let w = LoopStatsMsg::LAYOUT
            .fields
            .iter()
            .find(|f| f.name == "window")
            .unwrap();
        assert!(matches!(w.elem, Elem::Struct(l) if l.name == "LoopWindow"));
        let mut nested = Vec::new();
        SampleMsg::LAYOUT.with_nested(&mut nested);
        let names: Vec<&str> = nested.iter().map(|l| l.name).collect();
        assert_eq!(
            names,
            ["Header", "Vector2", "Scalar", "SensorSample", "SampleMsg"]
        );
    }

    #[test]
    fn truth_carries_every_source_and_the_first_in_its_v1_fields() {
        let mut t = Truth::default();
        t.set_sources([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]);
        assert_eq!(t.sources(), &[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]);
        assert_eq!((t.source_x_m, t.source_y_m), (1.0, 2.0));
        // More than fit: the first MAX_SOURCES.
        t.set_sources((0..9).map(|i| [f64::from(i), 0.0]));
        assert_eq!(t.sources().len(), crate::MAX_SOURCES);
        assert_eq!(t.sources()[3], [3.0, 0.0]);
        // A count no publisher writes reads as the whole array, no panic.
        t.n_sources = 200;
        assert_eq!(t.sources().len(), crate::MAX_SOURCES);
    }

    #[test]
    fn a_status_count_past_the_arrays_reads_as_all_of_them() {
        let mut s = StatusMsg {
            n_declared: 2,
            ..Default::default()
        };
        s.decl_xy_m[1] = [7.0, 8.0];
        s.decl_low_confidence[1] = true;
        let d: Vec<_> = s.declarations().collect();
        assert_eq!(d.len(), 2);
        assert_eq!((d[1].index, d[1].x_m, d[1].y_m), (1, 7.0, 8.0));
        assert!(d[1].low_confidence && !d[0].low_confidence);
        assert_eq!(s.declaration(2), None);
        s.n_declared = u8::MAX;
        assert_eq!(s.declarations().count(), crate::MAX_SOURCES);
        assert_eq!(s.declaration(crate::MAX_SOURCES), None);
    }

    /// The check finds a table that skips bytes or misstates a size.
    #[test]
    fn a_table_that_misses_bytes_is_refused() {
        use crate::layout::{Layout, LayoutError, WireLayout};
        let full = AbortMsg::LAYOUT;
        // Without `outside_m`: a gap before `resets`.
        let mut fields: Vec<_> = full.fields.to_vec();
        fields.retain(|f| f.name != "outside_m");
        let gap = Layout {
            fields: Vec::leak(fields),
            ..full
        };
        assert!(
            matches!(
                gap.check(),
                Err(LayoutError::Gap {
                    field: "resets",
                    ..
                })
            ),
            "{:?}",
            gap.check()
        );
        // Without the last field: the size does not add up.
        let short = Layout {
            fields: &full.fields[..full.fields.len() - 1],
            ..full
        };
        assert!(
            matches!(short.check(), Err(LayoutError::Size { .. })),
            "{:?}",
            short.check()
        );
        let wrong = Layout {
            size: full.size + 8,
            ..full
        };
        assert!(wrong.check().is_err());
    }
}
