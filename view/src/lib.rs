//! `cpt view`: a running stack's channels, live, in Foxglove.
//!
//! A process of its own, outside the real-time path: it subscribes to the
//! stack's iceoryx2 services as an observer (it publishes nothing into the
//! domain and no daemon waits for it), encodes what arrives with the
//! mission log's own [`Encoder`], and serves it with Foxglove's WebSocket
//! server. A channel has the same name, schema and JSON as in the mission
//! log, so the shipped layout (`config/foxglove/cpt-mission.json`) works
//! on a live mission as on its log.
//!
//! What the stack publishes on iceoryx2 gives these channels:
//! `/cpt/sample`, `/cpt/command`, `/cpt/status`, `/cpt/abort`,
//! `/cpt/loop_stats`, `/cpt/location`, `/cpt/pose`, `/cpt/map`,
//! `/cpt/scene` and `/cpt/declared_location`. The planner's events
//! (`/cpt/behavior`, `/cpt/detection`, the declaration list) live only in
//! the executive's log; the status carries the behavior and the counts.
//!
//! Times: mission time is placed on the Unix clock at the first message
//! of a run (its epoch), so the live view shows the day and the hour; a
//! new run in the domain (another epoch) starts afresh.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use cpt_missionlog::{
    schema, CommandKind, CommandRecord, Encoder, EncoderOutput, Entry, LogClock, LogMeta,
    SampleRecord, Topic,
};
use cpt_protocol::wire::{self, services, Header, MapGridMsg};
use cpt_protocol::MissionConfig;
use cpt_runtime::daemon::{self, Signals};
use cpt_runtime::ipc::{self, Domain, Sub};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

/// The channels `cpt view` serves (the rest of [`Topic::ALL`] are the
/// executive's log only).
pub const LIVE_TOPICS: [Topic; 10] = [
    Topic::Sample,
    Topic::Command,
    Topic::Status,
    Topic::Abort,
    Topic::LoopStats,
    Topic::Location,
    Topic::DeclaredLocation,
    Topic::Map,
    Topic::Pose,
    Topic::Scene,
];

/// Wall time between two full scenes (the OpArea, the cage line, the
/// declared source): a client that connects mid-mission has them within
/// this.
const SCENE_PERIOD: Duration = Duration::from_secs(2);

/// What `cpt view` serves and for how long.
pub struct ViewOptions {
    /// Address to bind (`127.0.0.1`: this computer only; `0.0.0.0`: every
    /// interface, for a Foxglove on the operator's laptop).
    pub host: String,
    /// TCP port (0: any free port; the chosen one is passed to
    /// `on_listening`).
    pub port: u16,
    /// Stop after this many seconds of wall time (0: until SIGINT/SIGTERM).
    pub seconds: f64,
    /// Epoch to follow (0: any run).
    pub epoch: u64,
}

/// What a view served.
#[derive(Debug, Default)]
pub struct ViewSummary {
    /// Messages sent per channel name.
    pub messages: BTreeMap<&'static str, u64>,
    /// Runs (epochs) seen.
    pub runs: u64,
}

/// The Foxglove channels as the encoder's output.
#[derive(Default)]
struct LiveOut {
    channels: Vec<Option<Arc<RawChannel>>>,
    sent: [u64; Topic::ALL.len()],
}

impl EncoderOutput for LiveOut {
    fn message(&mut self, topic: Topic, log_time: u64, _publish_time: u64, json: &[u8]) {
        if let Some(Some(c)) = self.channels.get(topic as usize) {
            c.log_with_meta(
                json,
                PartialMetadata {
                    log_time: Some(log_time),
                },
            );
            self.sent[topic as usize] += 1;
        }
    }

    fn failed(&mut self, why: String) {
        tracing::warn!("cpt view: a message could not be encoded: {why}");
    }
}

/// The run being followed; its clock is anchored at its first message.
struct Run {
    epoch: u64,
    enc: Encoder<LiveOut>,
    declared: Option<[f64; 2]>,
    abort_latched: bool,
    last_t: u64,
}

/// Before the first message, and after.
enum Follow {
    Waiting(LiveOut),
    Following(Box<Run>),
}

impl Follow {
    /// The run a message of `h` belongs to: the current one, or a new
    /// one (its clock anchored now) when the epoch changed.
    fn run_for(&mut self, h: &Header, meta: &LogMeta, runs: &mut u64) -> &mut Run {
        let anchored = || {
            // Mission time h.t_ns is now.
            let clock = LogClock::at(
                daemon::monotonic_ns().saturating_sub(h.t_ns),
                unix_now_ns().saturating_sub(h.t_ns),
            );
            meta.clone().clock(clock)
        };
        match self {
            Follow::Following(r) if r.epoch == h.epoch => {}
            Follow::Following(r) => {
                *runs += 1;
                r.enc.restart(&anchored());
                r.epoch = h.epoch;
                r.declared = None;
                r.abort_latched = false;
                r.last_t = h.t_ns;
            }
            Follow::Waiting(out) => {
                *runs += 1;
                let out = std::mem::take(out);
                *self = Follow::Following(Box::new(Run {
                    epoch: h.epoch,
                    enc: Encoder::new(&anchored(), out),
                    declared: None,
                    abort_latched: false,
                    last_t: h.t_ns,
                }));
            }
        }
        match self {
            Follow::Following(r) => r,
            Follow::Waiting(_) => unreachable!("a run was just made"),
        }
    }

    fn out(&self) -> &LiveOut {
        match self {
            Follow::Waiting(o) => o,
            Follow::Following(r) => &r.enc.out,
        }
    }
}

fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The subscriptions, as `cpt top` opens them (observers, any epoch
/// unless one is asked for).
struct Subs {
    samples: Sub<wire::SampleMsg>,
    commands: Sub<wire::CommandMsg>,
    status: Sub<wire::StatusMsg>,
    abort: Sub<wire::AbortMsg>,
    stats: Sub<wire::LoopStatsMsg>,
    map: Sub<MapGridMsg>,
}

impl Subs {
    fn open(node: &ipc::StackNode, epoch: u64) -> Result<Subs, String> {
        let e = |e: ipc::IpcError| e.to_string();
        let mut s = Subs {
            samples: Sub::observer(node, &services::SAMPLE, epoch).map_err(e)?,
            commands: Sub::observer(node, &services::COMMAND, epoch).map_err(e)?,
            status: Sub::observer(node, &services::STATUS, epoch).map_err(e)?,
            abort: Sub::observer(node, &services::ABORT, epoch).map_err(e)?,
            stats: Sub::observer(node, &services::LOOPSTATS, epoch).map_err(e)?,
            map: Sub::observer(node, &services::MAP, epoch).map_err(e)?,
        };
        let any = epoch == 0;
        s.samples.accept_any_epoch(any);
        s.commands.accept_any_epoch(any);
        s.status.accept_any_epoch(any);
        s.abort.accept_any_epoch(any);
        s.stats.accept_any_epoch(any);
        s.map.accept_any_epoch(any);
        Ok(s)
    }
}

/// Serve `domain`'s channels until `opts.seconds` or a signal;
/// `on_listening` gets the bound port once clients can connect.
pub fn run(
    domain: &Domain,
    mission: &MissionConfig,
    opts: &ViewOptions,
    on_listening: impl FnOnce(u16),
) -> Result<ViewSummary, String> {
    let cfg = domain.config().map_err(|e| e.to_string())?;
    let node = ipc::node_named(&cfg, "cpt-view").map_err(|e| e.to_string())?;
    let mut subs = Subs::open(&node, opts.epoch)?;
    let signals = Signals::install().map_err(|e| e.to_string())?;

    let ctx = Context::new();
    let mut channels: Vec<Option<Arc<RawChannel>>> = vec![None; Topic::ALL.len()];
    for t in LIVE_TOPICS {
        let schema_json = serde_json::to_vec(&schema(t)).map_err(|e| e.to_string())?;
        let c = ChannelBuilder::new(t.name())
            .context(&ctx)
            .message_encoding("json")
            .schema(Schema::new(t.schema_name(), "jsonschema", schema_json))
            .build_raw()
            .map_err(|e| format!("channel {}: {e}", t.name()))?;
        channels[t as usize] = Some(c);
    }
    let server = WebSocketServer::new()
        .name(format!("cpt {}", env!("CARGO_PKG_VERSION")))
        .bind(opts.host.clone(), opts.port)
        .context(&ctx)
        .start_blocking()
        .map_err(|e| format!("cannot serve on {}:{}: {e}", opts.host, opts.port))?;
    on_listening(server.port());

    let meta = LogMeta::default()
        .origin(mission.origin.lat_deg, mission.origin.lon_deg)
        .area(&mission.oparea, mission.cage.abort_outside_m);
    let mut follow = Follow::Waiting(LiveOut {
        channels,
        sent: [0; Topic::ALL.len()],
    });
    let mut summary = ViewSummary::default();
    let start = Instant::now();
    let mut last_scene = Instant::now();
    let mut entries: Vec<(Header, Entry)> = Vec::new();
    while !signals.stop_requested()
        && (opts.seconds <= 0.0 || start.elapsed().as_secs_f64() < opts.seconds)
    {
        std::thread::sleep(Duration::from_millis(10));
        let latched = match &follow {
            Follow::Following(r) => r.abort_latched,
            Follow::Waiting(_) => false,
        };
        entries.clear();
        while let Some(m) = subs.samples.take() {
            let sample = SampleRecord {
                stamp_ns: m.header.stamp_ns,
                sample: m.sample,
            };
            entries.push((m.header, Entry::Sample(sample)));
        }
        while let Some(m) = subs.commands.take() {
            entries.push((m.header, Entry::Command(command_record(&m, latched))));
        }
        while let Some(m) = subs.status.take() {
            entries.push((m.header, Entry::Status(m)));
        }
        while let Some(m) = subs.abort.take() {
            entries.push((m.header, Entry::Abort(m)));
        }
        while let Some(m) = subs.stats.take() {
            entries.push((m.header, Entry::LoopStats(m)));
        }
        let map = subs.map.latest();
        // Mission-time order within the batch, as a log has them.
        entries.sort_by_key(|(h, _)| h.t_ns);
        for (h, e) in &entries {
            let r = follow.run_for(h, &meta, &mut summary.runs);
            r.last_t = r.last_t.max(h.t_ns);
            r.enc.entry(e);
            match e {
                Entry::Status(s) if s.declared => {
                    let at = [s.declared_x_m, s.declared_y_m];
                    if r.declared != Some(at) {
                        r.declared = Some(at);
                        r.enc.declared_source(h.t_ns, at[0], at[1]);
                    }
                }
                Entry::Abort(a) => r.abort_latched = a.latched,
                _ => {}
            }
        }
        if let Some(g) = map {
            let r = follow.run_for(&g.header, &meta, &mut summary.runs);
            r.enc.map(g.header.t_ns, &g);
        }
        if last_scene.elapsed() >= SCENE_PERIOD {
            last_scene = Instant::now();
            if let Follow::Following(r) = &mut follow {
                r.enc.scene(r.last_t, &meta, r.declared);
            }
        }
    }
    let out = follow.out();
    for t in LIVE_TOPICS {
        summary.messages.insert(t.name(), out.sent[t as usize]);
    }
    drop(server.stop());
    Ok(summary)
}

/// A command as the log records it. Its kind is inferred (the executive
/// logs it from its own state): no sample answered is a stale-input safe
/// command, a safe command while the abort is latched an abort's, any
/// other the planner's.
fn command_record(m: &wire::CommandMsg, abort_latched: bool) -> CommandRecord {
    let kind = if m.sample_seq == 0 {
        CommandKind::Stale
    } else if m.safe && abort_latched {
        CommandKind::Abort
    } else {
        CommandKind::Planner
    };
    CommandRecord {
        t_ns: m.header.t_ns,
        stamp_ns: m.header.stamp_ns,
        sample_seq: m.sample_seq,
        heading_deg: m.heading_deg,
        speed_mps: m.speed_mps,
        altitude_m: m.altitude_valid.then_some(m.altitude_m),
        kind,
    }
}
