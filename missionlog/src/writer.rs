//! The log writer: a bounded lock-free queue in front of a thread that
//! encodes entries as JSON and writes them into the MCAP file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::queue::ArrayQueue;
use serde_json::{json, Value};

use super::{Entry, Topic, FLUSH_INTERVAL, LOG_TIME_ORIGIN_FACT, METADATA_NAME, PROFILE};
use cpt_planner::Behavior;
use cpt_planner::Event;
use cpt_protocol::codes::AbortCode;
use cpt_protocol::geo::{LatLon, LocalFrame};
use cpt_protocol::wire::{LoopWindow, MapGridMsg, Process, StatusMsg};

/// Entries the queue holds: 10 s of a 10 Hz mission's samples, commands,
/// statuses and events, so a writer held up by a slow disk for seconds
/// still drops nothing.
pub const QUEUE_CAPACITY: usize = 8192;

/// What a full queue does with the next entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overflow {
    /// Drop it and count it: for real-time loops, which must never wait.
    Drop,
    /// Wait for room: for lockstep runs, which must lose nothing and have
    /// no deadline.
    Wait,
}

/// What a log file starts with.
#[derive(Clone, Debug, Default)]
pub struct LogMeta {
    /// Key/value facts: mode, seed, scenario name, domain, ...
    pub facts: BTreeMap<String, String>,
    /// `(name, media type, bytes)`: the mission file, the scenario.
    pub attachments: Vec<(String, String, Vec<u8>)>,
    /// The mission's geodetic origin: with it the log also has the
    /// positions as `foxglove.LocationFix` (`/cpt/location`,
    /// `/cpt/declared_location`).
    pub origin: Option<LatLon>,
    /// The true source in the local frame (simulation), written once to
    /// `/cpt/true_source_location` at time 0.
    pub true_source_m: Option<[f64; 2]>,
    /// Where mission time 0 is on the clocks ([`LogMeta::clock`]): with it
    /// the log times are dates (a viewer shows the day of the mission)
    /// and the publish times the wall-clock instants the records were
    /// published; without it (`cpt sim`, deterministic) log times are
    /// mission time from 0 and publish times equal them.
    pub clock: Option<LogClock>,
    /// The OpArea `[x_min, x_max, y_min, y_max]` (m) and the cage abort
    /// distance outside it, drawn on `/cpt/scene` at the start.
    pub area: Option<([f64; 4], f64)>,
}

/// The log's start on the Unix clock and on the stamps' clock
/// (`CLOCK_MONOTONIC`), read together when the log is created. Mission
/// time 0 is shown as the start's date (the executive starts with its
/// stack); a stamp is placed on the Unix clock by its distance from the
/// start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LogClock {
    pub unix_at_start_ns: u64,
    pub monotonic_at_start_ns: u64,
}

impl LogClock {
    /// `monotonic_now_ns` and `unix_now_ns`: the same instant.
    pub fn at(monotonic_now_ns: u64, unix_now_ns: u64) -> LogClock {
        LogClock {
            unix_at_start_ns: unix_now_ns,
            monotonic_at_start_ns: monotonic_now_ns,
        }
    }

    /// The log time of mission time `t_ns`.
    pub fn log_time(&self, t_ns: u64) -> u64 {
        self.unix_at_start_ns.saturating_add(t_ns)
    }

    /// The Unix instant of a monotonic stamp (0: not stamped).
    pub fn publish_time(&self, stamp_ns: u64) -> Option<u64> {
        (stamp_ns != 0).then(|| {
            let t = i128::from(self.unix_at_start_ns) + i128::from(stamp_ns)
                - i128::from(self.monotonic_at_start_ns);
            t.clamp(0, i128::from(u64::MAX)) as u64
        })
    }
}

impl LogMeta {
    pub fn fact(mut self, key: &str, value: impl ToString) -> Self {
        self.facts.insert(key.to_string(), value.to_string());
        self
    }

    pub fn origin(mut self, lat_deg: f64, lon_deg: f64) -> Self {
        self.origin = Some(LatLon { lat_deg, lon_deg });
        self
    }

    /// The OpArea and the cage abort distance, for `/cpt/scene`.
    pub fn area(mut self, a: &cpt_protocol::config::OpArea, cage_m: f64) -> Self {
        self.area = Some(([a.x_min_m, a.x_max_m, a.y_min_m, a.y_max_m], cage_m));
        self
    }

    pub fn clock(mut self, clock: LogClock) -> Self {
        self.clock = Some(clock);
        self
    }

    pub fn true_source(mut self, x_m: f64, y_m: f64) -> Self {
        self.true_source_m = Some([x_m, y_m]);
        self
    }

    pub fn attach(mut self, name: &str, media_type: &str, bytes: Vec<u8>) -> Self {
        self.attachments
            .push((name.to_string(), media_type.to_string(), bytes));
        self
    }
}

/// Why a log could not be written.
#[derive(Debug, thiserror::Error)]
pub enum LogWriteError {
    #[error("{path}: cannot create the mission log: {source}")]
    Create {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: writing the mission log failed: {why}")]
    Write { path: PathBuf, why: String },
}

/// What a finished log holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Written {
    /// Messages written.
    pub messages: u64,
    /// Entries lost to a full queue (or after a write error).
    pub dropped: u64,
    /// Maps replaced before the writer took them (real time only). Not
    /// entries: a log without some maps still replays.
    pub maps_dropped: u64,
}

struct Shared {
    queue: ArrayQueue<Entry>,
    dropped: AtomicU64,
    maps_dropped: AtomicU64,
    stop: AtomicBool,
    /// The newest map not yet written (16 kB: beside the queue, not in
    /// it), allocated at start.
    map: std::sync::Mutex<MapSlot>,
}

struct MapSlot {
    fresh: bool,
    t_ns: u64,
    grid: Box<MapGridMsg>,
}

/// Handle of a mission log being written. Dropping it without
/// [`LogWriter::finish`] still finishes the file.
pub struct LogWriter {
    shared: Arc<Shared>,
    overflow: Overflow,
    thread: Option<JoinHandle<Result<Written, LogWriteError>>>,
}

type Mcap = mcap::Writer<BufWriter<File>>;

impl LogWriter {
    /// Create the file, write its metadata and attachments, and start the
    /// writer thread. Call at start-up: this allocates.
    pub fn create(path: &Path, meta: &LogMeta, overflow: Overflow) -> Result<Self, LogWriteError> {
        let create = |source| LogWriteError::Create {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(create)?;
        let sync_handle = file.try_clone().map_err(create)?;
        let mut w =
            Sink::start(path, file, sync_handle, meta).map_err(|why| LogWriteError::Write {
                path: path.to_path_buf(),
                why,
            })?;
        let shared = Arc::new(Shared {
            queue: ArrayQueue::new(QUEUE_CAPACITY),
            dropped: AtomicU64::new(0),
            maps_dropped: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            map: std::sync::Mutex::new(MapSlot {
                fresh: false,
                t_ns: 0,
                grid: Box::default(),
            }),
        });
        let s = Arc::clone(&shared);
        let periodic = overflow == Overflow::Drop;
        let thread = std::thread::Builder::new()
            .name("cpt-log".into())
            .spawn(move || w.run(&s, periodic))
            .map_err(create)?;
        Ok(LogWriter {
            shared,
            overflow,
            thread: Some(thread),
        })
    }

    /// Queue an entry. With [`Overflow::Drop`] this never blocks and never
    /// allocates; key entries also wake the writer.
    pub fn push(&self, e: Entry) {
        let key = e.is_key();
        match self.overflow {
            Overflow::Drop => {
                if self.shared.queue.push(e).is_err() {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Overflow::Wait => {
                let mut e = e;
                while let Err(back) = self.shared.queue.push(e) {
                    e = back;
                    self.wake();
                    std::thread::yield_now();
                }
            }
        }
        if key {
            self.wake();
        }
    }

    /// Log the source-likelihood map (compact form) at mission time
    /// `t_ns`, as `foxglove.Grid` on `/cpt/map`. One map waits beside the
    /// queue: with [`Overflow::Drop`] a map the writer has not taken yet
    /// is replaced and counted (never blocks, never
    /// allocates; counted apart from the entries, [`Written::maps_dropped`]);
    /// with [`Overflow::Wait`] this waits for the writer.
    pub fn push_map(&self, t_ns: u64, grid: &MapGridMsg) {
        loop {
            let slot = match self.overflow {
                Overflow::Drop => self.shared.map.try_lock().ok(),
                Overflow::Wait => Some(self.shared.map.lock().unwrap_or_else(|p| p.into_inner())),
            };
            let Some(mut slot) = slot else {
                // The writer is copying the last one out: this one is lost.
                self.shared.maps_dropped.fetch_add(1, Ordering::Relaxed);
                return;
            };
            if slot.fresh && self.overflow == Overflow::Wait {
                drop(slot);
                self.wake();
                std::thread::yield_now();
                continue;
            }
            if slot.fresh {
                self.shared.maps_dropped.fetch_add(1, Ordering::Relaxed);
            }
            slot.fresh = true;
            slot.t_ns = t_ns;
            *slot.grid = *grid;
            return;
        }
    }

    /// Entries dropped so far.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    fn wake(&self) {
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// Write everything queued, the summary and the footer; wait for it.
    pub fn finish(mut self) -> Result<Written, LogWriteError> {
        self.stop()
    }

    fn stop(&mut self) -> Result<Written, LogWriteError> {
        self.shared.stop.store(true, Ordering::Release);
        self.wake();
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(LogWriteError::Write {
                    path: PathBuf::new(),
                    why: "the writer thread panicked".into(),
                })
            }),
            None => Ok(Written::default()),
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        if self.thread.is_some() {
            if let Err(e) = self.stop() {
                tracing::error!("{e}");
            }
        }
    }
}

/// The writer thread's side: the MCAP writer, channel ids, buffers.
struct Sink {
    path: PathBuf,
    mcap: Option<Mcap>,
    sync_handle: File,
    channels: [u16; Topic::ALL.len()],
    sequence: [u32; Topic::ALL.len()],
    buf: Vec<u8>,
    /// Declaration-list points being gathered: (t_ns, len, points).
    list: (u64, u32, Vec<[f64; 2]>),
    /// Latest mission time written (the log time of `/cpt/log` records).
    last_t: u64,
    written: Written,
    failed: Option<String>,
    /// The mission's local frame, for the LocationFix channels.
    frame: Option<LocalFrame>,
    clock: Option<LogClock>,
    /// The map being written, copied out of [`Shared::map`].
    map: Box<MapGridMsg>,
}

impl Sink {
    fn start(path: &Path, file: File, sync_handle: File, meta: &LogMeta) -> Result<Sink, String> {
        let opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("cpt ", env!("CARGO_PKG_VERSION")));
        let mut mcap = opts
            .create(BufWriter::new(file))
            .map_err(|e| e.to_string())?;
        let mut channels = [0u16; Topic::ALL.len()];
        for t in Topic::ALL {
            let schema = serde_json::to_vec(&schema(t)).map_err(|e| e.to_string())?;
            let sid = mcap
                .add_schema(t.schema_name(), "jsonschema", &schema)
                .map_err(|e| e.to_string())?;
            channels[t as usize] = mcap
                .add_channel(sid, t.name(), "json", &BTreeMap::new())
                .map_err(|e| e.to_string())?;
        }
        let mut facts = meta.facts.clone();
        facts.insert("format".into(), PROFILE.into());
        facts.insert("cpt_version".into(), env!("CARGO_PKG_VERSION").into());
        if let Some(c) = &meta.clock {
            facts.insert(LOG_TIME_ORIGIN_FACT.into(), c.unix_at_start_ns.to_string());
        }
        mcap.write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.into(),
            metadata: facts,
        })
        .map_err(|e| e.to_string())?;
        for (name, media_type, data) in &meta.attachments {
            mcap.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: name.clone(),
                media_type: media_type.clone(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(|e| e.to_string())?;
        }
        mcap.flush().map_err(|e| e.to_string())?;
        let frame = meta.origin.map(LocalFrame::new);
        let mut sink = Sink {
            path: path.to_path_buf(),
            mcap: Some(mcap),
            sync_handle,
            channels,
            sequence: [0; Topic::ALL.len()],
            buf: Vec::with_capacity(4096),
            list: (0, 0, Vec::new()),
            last_t: 0,
            written: Written::default(),
            failed: None,
            frame,
            clock: meta.clock,
            map: Box::default(),
        };
        if let Some([x, y]) = meta.true_source_m {
            sink.write_location(Topic::TrueSourceLocation, 0, x, y);
        }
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
            entities.push(sink.line_loop("oparea", &rect(0.0), white));
            if cage.is_finite() {
                entities.push(sink.line_loop("cage_abort", &rect(cage), red));
            }
        }
        if let Some([x, y]) = meta.true_source_m {
            entities.push(sink.sphere("true_source", 0, x, y, [0.1, 0.8, 0.2, 1.0]));
        }
        if !entities.is_empty() {
            sink.write_scene(0, entities);
        }
        Ok(sink)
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
        let at = self.clock.map_or(t_ns, |c| c.log_time(t_ns));
        let v = json!({
            "timestamp": {"sec": at / 1_000_000_000, "nsec": at % 1_000_000_000},
            "frame_id": "local",
            "latitude": p.lat_deg,
            "longitude": p.lon_deg,
            "altitude": 0.0,
            "position_covariance": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            "position_covariance_type": 0,
        });
        self.write_ser(topic, t_ns, 0, &v);
    }

    /// The time of a Foxglove message at mission time `t_ns`.
    fn stamp(&self, t_ns: u64) -> Value {
        let at = self.clock.map_or(t_ns, |c| c.log_time(t_ns));
        json!({"sec": at / 1_000_000_000, "nsec": at % 1_000_000_000})
    }

    /// A `foxglove.PoseInFrame` of the vehicle: at `(x, y)` in the local
    /// frame (x east, y north), turned to its compass heading (yaw from
    /// east, counter-clockwise), or unturned without one.
    fn write_pose(&mut self, t_ns: u64, x_m: f64, y_m: f64, heading_deg: Option<f64>) {
        let yaw = heading_deg.map_or(0.0, |h| (90.0 - h).to_radians());
        let v = json!({
            "timestamp": self.stamp(t_ns),
            "frame_id": "local",
            "pose": {
                "position": {"x": x_m, "y": y_m, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": (yaw / 2.0).sin(), "w": (yaw / 2.0).cos()},
            },
        });
        self.write_ser(Topic::Pose, t_ns, 0, &v);
    }

    /// A scene entity with every primitive list Foxglove's schema has.
    fn entity(&self, id: &str, t_ns: u64) -> Value {
        json!({
            "timestamp": self.stamp(t_ns),
            "frame_id": "local",
            "id": id,
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false,
            "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
            "lines": [], "triangles": [], "texts": [], "models": [],
        })
    }

    /// A closed line through `points` (LineType LINE_LOOP = 1).
    fn line_loop(&self, id: &str, points: &[(f64, f64)], rgba: [f64; 4]) -> Value {
        let mut e = self.entity(id, 0);
        let pts: Vec<Value> = points
            .iter()
            .map(|(x, y)| json!({"x": x, "y": y, "z": 0.0}))
            .collect();
        e["lines"] = json!([{
            "type": 1,
            "pose": identity_pose(),
            "thickness": 1.0,
            "scale_invariant": false,
            "points": pts,
            "color": color(rgba),
            "colors": [],
            "indices": [],
        }]);
        e
    }

    /// A 4 m sphere at `(x, y)`.
    fn sphere(&self, id: &str, t_ns: u64, x_m: f64, y_m: f64, rgba: [f64; 4]) -> Value {
        let mut e = self.entity(id, t_ns);
        let mut pose = identity_pose();
        pose["position"] = json!({"x": x_m, "y": y_m, "z": 0.0});
        e["spheres"] =
            json!([{"pose": pose, "size": {"x": 4.0, "y": 4.0, "z": 4.0}, "color": color(rgba)}]);
        e
    }

    fn write_scene(&mut self, t_ns: u64, entities: Vec<Value>) {
        let v = json!({"deletions": [], "entities": entities});
        self.write_ser(Topic::Scene, t_ns, 0, &v);
    }

    fn run(&mut self, shared: &Shared, periodic: bool) -> Result<Written, LogWriteError> {
        let mut last_flush = Instant::now();
        let mut last_dropped = 0;
        loop {
            let stopping = shared.stop.load(Ordering::Acquire);
            let mut key = false;
            let mut n = 0;
            n += usize::from(self.take_map(shared));
            while let Some(e) = shared.queue.pop() {
                n += 1;
                key |= e.is_key();
                self.write_entry(&e);
                if key {
                    // On disk before anything else is taken.
                    break;
                }
            }
            let dropped = shared.dropped.load(Ordering::Relaxed);
            let due = periodic && last_flush.elapsed() >= FLUSH_INTERVAL;
            if key || due {
                if dropped != last_dropped {
                    self.write_log_record(dropped, false);
                    last_dropped = dropped;
                }
                self.flush(key);
                last_flush = Instant::now();
            }
            if stopping && shared.queue.is_empty() {
                self.take_map(shared);
                break;
            }
            if n == 0 && !stopping {
                std::thread::park_timeout(Duration::from_millis(20));
            }
        }
        let dropped = shared.dropped.load(Ordering::Relaxed);
        self.written.dropped = dropped;
        self.written.maps_dropped = shared.maps_dropped.load(Ordering::Relaxed);
        self.write_log_record(dropped, true);
        let finished = self.mcap.take().map(|mut m| m.finish());
        if let Some(Err(e)) = finished {
            self.failed.get_or_insert(e.to_string());
        }
        let _ = self.sync_handle.sync_data();
        match self.failed.take() {
            Some(why) => Err(LogWriteError::Write {
                path: self.path.clone(),
                why,
            }),
            None => Ok(self.written),
        }
    }

    fn flush(&mut self, sync: bool) {
        if let Some(m) = self.mcap.as_mut() {
            if let Err(e) = m.flush() {
                self.fail(e.to_string());
                return;
            }
            if sync {
                if let Err(e) = self.sync_handle.sync_data() {
                    self.fail(e.to_string());
                }
            }
        }
    }

    /// Write the waiting map, if any; whether there was one.
    fn take_map(&mut self, shared: &Shared) -> bool {
        let t_ns = {
            let mut slot = shared.map.lock().unwrap_or_else(|p| p.into_inner());
            if !slot.fresh {
                return false;
            }
            slot.fresh = false;
            *self.map = *slot.grid;
            slot.t_ns
        };
        self.write_map(t_ns);
        true
    }

    /// `foxglove.Grid` of the compact map: in the local frame (x east, y
    /// north) from the grid's south-west corner, two bytes a cell, the
    /// posterior level (255 at the peak, 0 at e^-12 of it) and whether the
    /// cell is in the 95 % region.
    fn write_map(&mut self, t_ns: u64) {
        use base64::Engine;
        let g = &*self.map;
        let n = usize::from(g.nx) * usize::from(g.ny);
        if n == 0 || n > g.levels.len() {
            return;
        }
        let mut data = Vec::with_capacity(2 * n);
        for (level, region) in g.levels[..n].iter().zip(&g.region[..n]) {
            data.push(*level);
            data.push(*region);
        }
        let at = self.clock.map_or(t_ns, |c| c.log_time(t_ns));
        let v = json!({
            "timestamp": {"sec": at / 1_000_000_000, "nsec": at % 1_000_000_000},
            "frame_id": "local",
            "pose": {
                "position": {"x": g.origin_x_m, "y": g.origin_y_m, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
            "column_count": g.nx,
            "cell_size": {"x": g.cell_m, "y": g.cell_m},
            "row_stride": 2 * u32::from(g.nx),
            "cell_stride": 2,
            // NumericType UINT8 = 1.
            "fields": [
                {"name": "posterior_level", "offset": 0, "type": 1},
                {"name": "region", "offset": 1, "type": 1},
            ],
            "data": base64::engine::general_purpose::STANDARD.encode(&data),
        });
        self.write_ser(Topic::Map, t_ns, 0, &v);
    }

    fn fail(&mut self, why: String) {
        tracing::error!(path = %self.path.display(), "mission log: {why}; later records are dropped");
        self.failed.get_or_insert(why);
        self.mcap = None;
    }

    fn write_log_record(&mut self, dropped: u64, last: bool) {
        let v = json!({
            "dropped": dropped,
            "maps_dropped": self.written.maps_dropped,
            "messages": self.written.messages,
            "final": last,
        });
        self.write_ser(Topic::Log, self.last_t, 0, &v);
    }

    fn write_entry(&mut self, e: &Entry) {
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
                let v = status_json(s);
                self.write_ser(Topic::Status, s.header.t_ns, s.header.stamp_ns, &v);
            }
            Entry::Event { t_ns, event } => {
                let (topic, v) = event_json(event);
                self.write_ser(topic, *t_ns, 0, &v);
                if let Event::SourceDeclared { at, .. } = event {
                    self.write_location(Topic::DeclaredLocation, *t_ns, at.x, at.y);
                    if at.x.is_finite() && at.y.is_finite() {
                        let e =
                            self.sphere("declared_source", *t_ns, at.x, at.y, [1.0, 0.6, 0.0, 1.0]);
                        self.write_scene(*t_ns, vec![e]);
                    }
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
                    let v = json!({
                        "t_ns": t_ns,
                        "len": len,
                        "points": self.list.2.iter().map(|p| json!({"x_m": p[0], "y_m": p[1]})).collect::<Vec<_>>(),
                    });
                    self.write_ser(Topic::DeclarationList, *t_ns, 0, &v);
                }
            }
            Entry::Abort(a) => {
                let v = json!({
                    "t_ns": a.header.t_ns,
                    "source": if a.latched { "watchdog" } else { "operator reset" },
                    "latched": a.latched,
                    "resets": a.resets,
                    "reset_reason": a.reset_reason(),
                    "cause": match AbortCode::decode_cause(a.cause) {
                        Ok(None) => "none",
                        Ok(Some(c)) => c.name(),
                        Err(_) => INVALID_CODE,
                    },
                    "cause_code": a.cause,
                    "verdict": a.verdict,
                    "outside_m": a.outside_m,
                });
                self.write_ser(Topic::Abort, a.header.t_ns, a.header.stamp_ns, &v);
            }
            Entry::LoopStats(m) => {
                let v = json!({
                    "process": Process::try_from(m.process).map_or(INVALID_CODE, Process::name),
                    "period_ns": m.period_ns,
                    "window": window_json(&m.window),
                    "total": window_json(&m.total),
                    "reaction_ns": {
                        "p50": m.reaction_ns[0], "p90": m.reaction_ns[5], "p99": m.reaction_ns[1],
                        "p999": m.reaction_ns[2], "max": m.reaction_ns[3], "count": m.reaction_ns[4],
                    },
                    "foreign_epoch": m.foreign_epoch,
                    "seq_gaps": m.seq_gaps,
                });
                self.write_ser(Topic::LoopStats, m.header.t_ns, m.header.stamp_ns, &v);
            }
        }
    }

    fn write_ser<T: serde::Serialize>(&mut self, topic: Topic, t_ns: u64, stamp_ns: u64, v: &T) {
        self.buf.clear();
        if let Err(e) = serde_json::to_writer(&mut self.buf, v) {
            self.fail(e.to_string());
            return;
        }
        self.write_buf(topic, t_ns, stamp_ns);
    }

    fn write_buf(&mut self, topic: Topic, t_ns: u64, stamp_ns: u64) {
        if topic != Topic::Log {
            self.last_t = self.last_t.max(t_ns);
        }
        let Some(m) = self.mcap.as_mut() else {
            return;
        };
        let i = topic as usize;
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        // With the clocks, dates (log: mission time from the mission's
        // start; publish: the wall-clock instant); without, mission time.
        let (log_time, publish_time) = match &self.clock {
            Some(c) => (
                c.log_time(t_ns),
                c.publish_time(stamp_ns).unwrap_or(c.log_time(t_ns)),
            ),
            None => (t_ns, t_ns),
        };
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[i],
            sequence: self.sequence[i],
            log_time,
            publish_time,
        };
        match m.write_to_known_channel(&header, &self.buf) {
            Ok(()) => self.written.messages += 1,
            Err(e) => self.fail(e.to_string()),
        }
    }
}

fn identity_pose() -> Value {
    json!({
        "position": {"x": 0.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    })
}

fn color([r, g, b, a]: [f64; 4]) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

fn window_json(w: &LoopWindow) -> Value {
    json!({
        "cycles": w.cycles,
        "late_p50_ns": w.late_p50_ns, "late_p99_ns": w.late_p99_ns,
        "late_p999_ns": w.late_p999_ns, "late_max_ns": w.late_max_ns,
        "compute_p50_ns": w.compute_p50_ns, "compute_p99_ns": w.compute_p99_ns,
        "compute_max_ns": w.compute_max_ns,
        "misses": w.misses, "skips": w.skips,
    })
}

/// What the log says for a code that is in no table (the raw code is
/// recorded beside it).
const INVALID_CODE: &str = "invalid_code";

fn behavior_name(code: u8) -> &'static str {
    Behavior::try_from(code).map_or(INVALID_CODE, Behavior::name)
}

fn status_json(s: &StatusMsg) -> Value {
    json!({
        "t_ns": s.header.t_ns,
        "behavior": behavior_name(s.behavior),
        "cage_active": s.cage_active,
        "outside_m": s.outside_m,
        "detections": s.detections,
        "declaration_points": s.declaration_points,
        "list_len": s.list_len,
        "declared": s.declared,
        "declared_x_m": s.declared_x_m,
        "declared_y_m": s.declared_y_m,
        "faults": s.faults,
        "track_outs": s.track_outs,
        "reacquires": s.reacquires,
        "find_entries": s.find_entries,
        "cage_overrides": s.cage_overrides,
        "declared_low_confidence": s.declared_low_confidence,
        "map_valid": s.map_valid,
        "map_mean_x_m": s.map_mean_x_m,
        "map_mean_y_m": s.map_mean_y_m,
        "map_peak_x_m": s.map_peak_x_m,
        "map_peak_y_m": s.map_peak_y_m,
        "map_region_m2": s.map_region_m2,
        "map_detections": s.map_detections,
    })
}

fn event_json(e: &Event) -> (Topic, Value) {
    match *e {
        Event::Switched { from, to, reason } => (
            Topic::Behavior,
            json!({"from": from.name(), "to": to.name(), "reason": reason.name()}),
        ),
        Event::Detection { at, concentration } => (
            Topic::Detection,
            json!({"x_m": at.x, "y_m": at.y, "concentration": concentration}),
        ),
        Event::DeclarationPoint {
            at,
            along_flow_m,
            list_len,
        } => (
            Topic::DeclarationPoint,
            json!({"x_m": at.x, "y_m": at.y, "along_flow_m": along_flow_m, "listed": true, "list_len": list_len}),
        ),
        Event::DeclarationPointSkipped { at, off_upflow_deg } => (
            Topic::DeclarationPoint,
            json!({"x_m": at.x, "y_m": at.y, "off_upflow_deg": off_upflow_deg, "listed": false}),
        ),
        Event::SourceDeclared { at, low_confidence } => (
            Topic::Declaration,
            json!({"x_m": at.x, "y_m": at.y, "low_confidence": low_confidence}),
        ),
        Event::MapEstimate {
            mean,
            map,
            region_m2,
        } => (
            Topic::Event,
            json!({"event": "map_estimate", "mean_x_m": mean.x, "mean_y_m": mean.y,
                   "map_x_m": map.x, "map_y_m": map.y, "region95_m2": region_m2}),
        ),
        Event::CageAbort { outside_m } => (
            Topic::Abort,
            json!({"source": "planner", "latched": true, "cause": "cage", "outside_m": outside_m}),
        ),
        Event::CloverleafDone { n } => (Topic::Event, json!({"event": "cloverleaf_done", "n": n})),
        Event::CageOverride { outside_m } => (
            Topic::Event,
            json!({"event": "cage_override", "outside_m": outside_m}),
        ),
        Event::CageCleared => (Topic::Event, json!({"event": "cage_cleared"})),
        Event::FaultRaised(f) => (
            Topic::Event,
            json!({"event": "fault_raised", "fault": f.name()}),
        ),
        Event::FaultCleared(f) => (
            Topic::Event,
            json!({"event": "fault_cleared", "fault": f.name()}),
        ),
    }
}

/// The JSON schema of a channel (what Foxglove shows as the message type).
pub(crate) fn schema(t: Topic) -> Value {
    let num = json!({"type": "number"});
    let int = json!({"type": "integer"});
    let boolean = json!({"type": "boolean"});
    let string = json!({"type": "string"});
    let obj = |props: &[(&str, &Value)]| {
        let m: serde_json::Map<String, Value> = props
            .iter()
            .map(|(k, v)| ((*k).to_string(), (*v).clone()))
            .collect();
        json!({"type": "object", "properties": m})
    };
    let scalar = obj(&[("value", &num), ("age_ns", &int), ("valid", &boolean)]);
    let vector = obj(&[
        ("x", &num),
        ("y", &num),
        ("age_ns", &int),
        ("valid", &boolean),
    ]);
    let window = obj(&[
        ("cycles", &int),
        ("late_p50_ns", &int),
        ("late_p99_ns", &int),
        ("late_p999_ns", &int),
        ("late_max_ns", &int),
        ("compute_p50_ns", &int),
        ("compute_p99_ns", &int),
        ("compute_max_ns", &int),
        ("misses", &int),
        ("skips", &int),
    ]);
    let point = obj(&[("x_m", &num), ("y_m", &num)]);
    let mut s = match t {
        Topic::Sample => {
            let sample = obj(&[
                ("seq", &int),
                ("t_ns", &int),
                ("position_m", &vector),
                ("heading_deg", &scalar),
                ("flow_mps", &vector),
                ("concentration", &scalar),
                ("altitude_m", &scalar),
            ]);
            obj(&[("stamp_ns", &int), ("sample", &sample)])
        }
        Topic::Command => obj(&[
            ("t_ns", &int),
            ("stamp_ns", &int),
            ("sample_seq", &int),
            ("heading_deg", &num),
            ("speed_mps", &num),
            ("altitude_m", &json!({"type": ["number", "null"]})),
            (
                "kind",
                &json!({"type": "string", "enum": ["planner", "abort", "stale"]}),
            ),
        ]),
        Topic::Status => obj(&[
            ("t_ns", &int),
            ("behavior", &string),
            ("cage_active", &boolean),
            ("outside_m", &num),
            ("detections", &int),
            ("declaration_points", &int),
            ("list_len", &int),
            ("declared", &boolean),
            ("declared_x_m", &num),
            ("declared_y_m", &num),
            ("faults", &int),
            ("track_outs", &int),
            ("reacquires", &int),
            ("find_entries", &int),
            ("cage_overrides", &int),
            ("declared_low_confidence", &boolean),
            ("map_valid", &boolean),
            ("map_mean_x_m", &num),
            ("map_mean_y_m", &num),
            ("map_peak_x_m", &num),
            ("map_peak_y_m", &num),
            ("map_region_m2", &num),
            ("map_detections", &int),
        ]),
        Topic::Behavior => obj(&[("from", &string), ("to", &string), ("reason", &string)]),
        Topic::Detection => obj(&[("x_m", &num), ("y_m", &num), ("concentration", &num)]),
        Topic::DeclarationPoint => obj(&[
            ("x_m", &num),
            ("y_m", &num),
            ("along_flow_m", &num),
            ("off_upflow_deg", &num),
            ("listed", &boolean),
            ("list_len", &int),
        ]),
        Topic::DeclarationList => obj(&[
            ("t_ns", &int),
            ("len", &int),
            ("points", &json!({"type": "array", "items": point})),
        ]),
        Topic::Declaration => point.clone(),
        Topic::Abort => obj(&[
            ("t_ns", &int),
            ("source", &string),
            ("latched", &boolean),
            ("cause", &string),
            ("cause_code", &int),
            ("verdict", &int),
            ("outside_m", &num),
        ]),
        Topic::Event => obj(&[
            ("event", &string),
            ("n", &int),
            ("outside_m", &num),
            ("fault", &string),
        ]),
        Topic::LoopStats => {
            let reaction = obj(&[
                ("p50", &int),
                ("p90", &int),
                ("p99", &int),
                ("p999", &int),
                ("max", &int),
                ("count", &int),
            ]);
            obj(&[
                ("process", &string),
                ("period_ns", &int),
                ("window", &window),
                ("total", &window),
                ("reaction_ns", &reaction),
                ("foreign_epoch", &int),
                ("seq_gaps", &int),
            ])
        }
        Topic::Log => obj(&[
            ("dropped", &int),
            ("maps_dropped", &int),
            ("messages", &int),
            ("final", &boolean),
        ]),
        // Foxglove's foxglove.PoseInFrame.
        Topic::Pose => {
            let time = obj(&[("sec", &int), ("nsec", &int)]);
            let v3 = obj(&[("x", &num), ("y", &num), ("z", &num)]);
            let q = obj(&[("x", &num), ("y", &num), ("z", &num), ("w", &num)]);
            obj(&[
                ("timestamp", &time),
                ("frame_id", &string),
                ("pose", &obj(&[("position", &v3), ("orientation", &q)])),
            ])
        }
        // Foxglove's foxglove.SceneUpdate, as far as it is used here (line
        // loops and spheres; the other primitive lists are empty).
        Topic::Scene => {
            let time = obj(&[("sec", &int), ("nsec", &int)]);
            let v3 = obj(&[("x", &num), ("y", &num), ("z", &num)]);
            let q = obj(&[("x", &num), ("y", &num), ("z", &num), ("w", &num)]);
            let pose = obj(&[("position", &v3), ("orientation", &q)]);
            let rgba = obj(&[("r", &num), ("g", &num), ("b", &num), ("a", &num)]);
            let array = |items: &Value| json!({"type": "array", "items": items});
            let line = obj(&[
                ("type", &int),
                ("pose", &pose),
                ("thickness", &num),
                ("scale_invariant", &boolean),
                ("points", &array(&v3)),
                ("color", &rgba),
                ("colors", &array(&rgba)),
                ("indices", &array(&int)),
            ]);
            let sphere = obj(&[("pose", &pose), ("size", &v3), ("color", &rgba)]);
            let any = json!({"type": "object"});
            let entity = obj(&[
                ("timestamp", &time),
                ("frame_id", &string),
                ("id", &string),
                ("lifetime", &time),
                ("frame_locked", &boolean),
                ("metadata", &array(&any)),
                ("arrows", &array(&any)),
                ("cubes", &array(&any)),
                ("spheres", &array(&sphere)),
                ("cylinders", &array(&any)),
                ("lines", &array(&line)),
                ("triangles", &array(&any)),
                ("texts", &array(&any)),
                ("models", &array(&any)),
            ]);
            obj(&[("deletions", &array(&any)), ("entities", &array(&entity))])
        }
        // Foxglove's foxglove.Grid, as its JSON schema has it.
        Topic::Map => {
            let time = obj(&[("sec", &int), ("nsec", &int)]);
            let v3 = obj(&[("x", &num), ("y", &num), ("z", &num)]);
            let q = obj(&[("x", &num), ("y", &num), ("z", &num), ("w", &num)]);
            let field = obj(&[("name", &string), ("offset", &int), ("type", &int)]);
            json!({
                "type": "object",
                "properties": {
                    "timestamp": time,
                    "frame_id": string,
                    "pose": obj(&[("position", &v3), ("orientation", &q)]),
                    "column_count": int,
                    "cell_size": obj(&[("x", &num), ("y", &num)]),
                    "row_stride": int,
                    "cell_stride": int,
                    "fields": {"type": "array", "items": field},
                    "data": {"type": "string", "contentEncoding": "base64"},
                },
            })
        }
        // Foxglove's foxglove.LocationFix, as its JSON schema has it.
        Topic::Location | Topic::DeclaredLocation | Topic::TrueSourceLocation => {
            let time = obj(&[("sec", &int), ("nsec", &int)]);
            json!({
                "type": "object",
                "properties": {
                    "timestamp": time,
                    "frame_id": string,
                    "latitude": num,
                    "longitude": num,
                    "altitude": num,
                    "position_covariance": {"type": "array", "items": num, "minItems": 9, "maxItems": 9},
                    "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
                },
            })
        }
    };
    s["title"] = json!(t.schema_name());
    s
}
