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
//!
//! `/cpt/abort` is the watchdog's latch as its messages report it, sent
//! when the latch changes and once a second otherwise ([`gate`]), not
//! each of its 50 a second.
//!
//! The stack's presence: every [`LIVENESS_PERIOD`] the view looks for the
//! stack's daemons' nodes in the domain. While none is alive it holds
//! nothing of the domain (no node, no port), so the stack's launcher can
//! remove every object of it; it says so to every client with a Foxglove
//! status (warning, id [`STACK_STATUS_ID`]), sends no scene, and either
//! waits for a new run (opening the domain again, removing the status,
//! following the new run) or, with [`ViewOptions::exit_with_stack`],
//! ends. It never creates the domain's root, salt or node counter while
//! it waits: it reads them or waits for them.
//!
//! Clients connect to a [`shim`] on the public port, which lets clients
//! that offer only the protocol's old subprotocol name
//! (`foxglove.websocket.v1`) in; the Foxglove server itself listens on a
//! loopback port.

pub mod gate;
pub mod shim;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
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
use foxglove::websocket::{ServerListener, Status};
use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer,
    WebSocketServerHandle,
};

use gate::AbortGate;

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

/// How often the view looks for the stack's daemons in the domain (a
/// directory listing and a lock test per node, no syscall on the stack's
/// side). The
/// stack's launcher gives an observer `cpt_mission::hil::OBSERVER_RELEASE`
/// (5 s) to let go once its daemons are stopped; 250 ms is 20 looks in
/// that, and a status in the client within a quarter of a second.
pub const LIVENESS_PERIOD: Duration = Duration::from_millis(250);

/// How long the view keeps serving after it told its clients that the
/// stack went away, before it ends (`--exit-with-stack`): the status is
/// queued for each client, not yet on the wire, and the server's stop
/// closes connections without sending what is queued. A status is one
/// small frame; a second leaves a loaded machine time to send it.
pub const EXIT_LINGER: Duration = Duration::from_secs(1);

/// The id of the view's status about the stack (replaced or removed by
/// that id).
pub const STACK_STATUS_ID: &str = "cpt-view-stack";

/// The main loop's period: what arrives waits at most this for the view.
const POLL: Duration = Duration::from_millis(10);

/// What `cpt view` serves and for how long.
pub struct ViewOptions {
    /// Address to bind (`127.0.0.1`: this computer only; `0.0.0.0`: every
    /// interface, for a Foxglove on the operator's laptop).
    pub host: String,
    /// TCP port (0: any free port; the chosen one is passed as
    /// [`ViewEvent::Listening`]).
    pub port: u16,
    /// Stop after this many seconds of wall time (0: until SIGINT/SIGTERM).
    pub seconds: f64,
    /// Epoch to follow (0: any run).
    pub epoch: u64,
    /// End when the stack goes away (its daemons' nodes are gone) instead
    /// of waiting for a new run.
    pub exit_with_stack: bool,
}

/// What a view served.
#[derive(Debug, Default)]
pub struct ViewSummary {
    /// Messages sent per channel name.
    pub messages: BTreeMap<&'static str, u64>,
    /// Runs (epochs) seen.
    pub runs: u64,
    /// Times the stack went away while the view followed it.
    pub stack_stops: u64,
}

/// What the view tells its caller as it goes (`cpt view` prints them).
#[derive(Debug)]
pub enum ViewEvent {
    /// Clients can connect on this port.
    Listening(u16),
    /// The stack's daemons are in the domain: the view subscribed.
    StackUp,
    /// No daemon of the stack is alive: the view let go of the domain.
    StackGone,
    /// The stack is up but its services could not be opened (the view
    /// tries again at its next look).
    OpenFailed(String),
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
    /// Every declared source the status has said, in order.
    declared: Vec<[f64; 2]>,
    abort_latched: bool,
    abort_gate: AbortGate,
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
                r.declared.clear();
                r.abort_latched = false;
                r.abort_gate = AbortGate::default();
                r.last_t = h.t_ns;
            }
            Follow::Waiting(out) => {
                *runs += 1;
                let out = std::mem::take(out);
                *self = Follow::Following(Box::new(Run {
                    epoch: h.epoch,
                    enc: Encoder::new(&anchored(), out),
                    declared: Vec::with_capacity(cpt_protocol::MAX_SOURCES),
                    abort_latched: false,
                    abort_gate: AbortGate::default(),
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

/// The view's hold on the domain while the stack is there. Dropped as a
/// whole when it goes: the ports before the node (field order), so the
/// last process on a service removes it.
struct Attached {
    subs: Subs,
    /// Held, not used: the ports are this node's.
    _node: ipc::StackNode,
    cfg: ipc::Config,
}

impl Attached {
    /// Open the domain when its stack is there; `Ok(None)` when it is not
    /// (no domain yet, or no daemon alive in it).
    fn open(domain: &Domain, epoch: u64) -> Result<Option<Attached>, String> {
        let Some(cfg) = domain.existing_config().map_err(|e| e.to_string())? else {
            return Ok(None);
        };
        if !ipc::stack_alive(&cfg) {
            return Ok(None);
        }
        let node = ipc::node_named(&cfg, "cpt-view").map_err(|e| e.to_string())?;
        let subs = Subs::open(&node, epoch)?;
        Ok(Some(Attached {
            subs,
            _node: node,
            cfg,
        }))
    }

    fn stack_alive(&self) -> bool {
        ipc::stack_alive(&self.cfg)
    }
}

/// Counts the clients that connected, so one that connects while the
/// stack is away is told so too (a status goes to the clients connected
/// when it is published).
#[derive(Default)]
struct Connects(AtomicU64);

impl ServerListener for Connects {
    fn on_client_connect(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

/// The status the clients see while the stack is away.
fn stack_status(domain: &Domain, seen: bool, exiting: bool) -> Status {
    let what = if seen {
        format!(
            "The stack in domain {:?} has stopped (no cpt daemon alive in it)",
            domain.name
        )
    } else {
        format!("No stack running in domain {:?} yet", domain.name)
    };
    let then = if exiting {
        "cpt view is ending (--exit-with-stack)."
    } else {
        "cpt view waits for a new run in the domain and follows it when it comes."
    };
    Status::warning(format!("{what}: {then}")).with_id(STACK_STATUS_ID)
}

/// Serve `domain`'s channels until `opts.seconds`, a signal or (with
/// `opts.exit_with_stack`) the stack's end; `on_event` hears when clients
/// can connect and when the stack comes and goes.
pub fn run(
    domain: &Domain,
    mission: &MissionConfig,
    opts: &ViewOptions,
    mut on_event: impl FnMut(ViewEvent),
) -> Result<ViewSummary, String> {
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
    let connects = Arc::new(Connects::default());
    let server = WebSocketServer::new()
        .name(format!("cpt {}", env!("CARGO_PKG_VERSION")))
        .bind("127.0.0.1", 0)
        .context(&ctx)
        .listener(connects.clone())
        .start_blocking()
        .map_err(|e| format!("cannot start the Foxglove server on a loopback port: {e}"))?;
    let upstream = std::net::SocketAddr::from(([127, 0, 0, 1], server.port()));
    let shim = match shim::Shim::start(&opts.host, opts.port, upstream) {
        Ok(s) => s,
        Err(e) => {
            drop(server.stop());
            return Err(format!("cannot serve on {}:{}: {e}", opts.host, opts.port));
        }
    };
    on_event(ViewEvent::Listening(shim.port()));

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
    let mut attached: Option<Attached> = None;
    // Looked for at once, then every LIVENESS_PERIOD.
    let mut next_look = Instant::now();
    // The status the clients have while the stack is away, and the
    // connections it went to.
    let mut status_shown: Option<Status> = None;
    let mut told_connects = 0;
    let mut seen_stack = false;
    let mut exit_at: Option<Instant> = None;
    while !signals.stop_requested()
        && (opts.seconds <= 0.0 || start.elapsed().as_secs_f64() < opts.seconds)
        && exit_at.is_none_or(|t| Instant::now() < t)
    {
        std::thread::sleep(POLL);
        if Instant::now() >= next_look && exit_at.is_none() {
            next_look = Instant::now() + LIVENESS_PERIOD;
            match &mut attached {
                Some(a) if !a.stack_alive() => {
                    // What is still queued, then let go of the domain.
                    take_all(a, &mut entries, &follow);
                    encode(&entries, &mut follow, &meta, &mut summary.runs);
                    attached = None;
                    summary.stack_stops += 1;
                    on_event(ViewEvent::StackGone);
                    if opts.exit_with_stack {
                        exit_at = Some(Instant::now() + EXIT_LINGER);
                    }
                }
                Some(_) => {}
                None => match Attached::open(domain, opts.epoch) {
                    Ok(Some(a)) => {
                        attached = Some(a);
                        seen_stack = true;
                        if status_shown.take().is_some() {
                            server.remove_status(vec![STACK_STATUS_ID.to_string()]);
                        }
                        on_event(ViewEvent::StackUp);
                    }
                    Ok(None) => {}
                    // Ctrl-C while waiting for the services: no warning.
                    Err(_) if signals.stop_requested() => {}
                    Err(e) => on_event(ViewEvent::OpenFailed(e)),
                },
            }
            if attached.is_none() {
                let status = stack_status(domain, seen_stack, exit_at.is_some());
                let connected = connects.0.load(Ordering::Relaxed);
                if status_shown.as_ref() != Some(&status) || connected != told_connects {
                    told_connects = connected;
                    server.publish_status(status.clone());
                    status_shown = Some(status);
                }
            }
        }
        let Some(a) = &mut attached else {
            continue;
        };
        take_all(a, &mut entries, &follow);
        encode(&entries, &mut follow, &meta, &mut summary.runs);
        if let Some(g) = a.subs.map.latest() {
            let r = follow.run_for(&g.header, &meta, &mut summary.runs);
            r.enc.map(g.header.t_ns, &g);
        }
        if last_scene.elapsed() >= SCENE_PERIOD {
            last_scene = Instant::now();
            if let Follow::Following(r) = &mut follow {
                r.enc.scene(r.last_t, &meta, &r.declared);
            }
        }
    }
    drop(attached);
    let out = follow.out();
    for t in LIVE_TOPICS {
        summary.messages.insert(t.name(), out.sent[t as usize]);
    }
    stop(server, shim);
    Ok(summary)
}

fn stop(server: WebSocketServerHandle, shim: shim::Shim) {
    shim.stop();
    drop(server.stop());
}

/// Everything queued on the subscriptions but the map, in mission-time
/// order within the batch, as a log has them.
fn take_all(a: &mut Attached, entries: &mut Vec<(Header, Entry)>, follow: &Follow) {
    let latched = match follow {
        Follow::Following(r) => r.abort_latched,
        Follow::Waiting(_) => false,
    };
    let subs = &mut a.subs;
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
    entries.sort_by_key(|(h, _)| h.t_ns);
}

/// Encode a batch on the clients' channels: each entry in its run; each
/// declared source when the status first says where; of the watchdog's
/// abort messages those its run's [`AbortGate`] passes.
fn encode(entries: &[(Header, Entry)], follow: &mut Follow, meta: &LogMeta, runs: &mut u64) {
    for (h, e) in entries {
        let r = follow.run_for(h, meta, runs);
        r.last_t = r.last_t.max(h.t_ns);
        match e {
            Entry::Abort(a) => {
                r.abort_latched = a.latched;
                if r.abort_gate.pass(a) {
                    r.enc.entry(e);
                }
            }
            Entry::Status(s) => {
                r.enc.entry(e);
                // Each declaration once, when the status first carries it.
                for d in s.declarations().skip(r.declared.len()) {
                    r.declared.push([d.x_m, d.y_m]);
                    r.enc
                        .declared_source(h.t_ns, usize::from(d.index), d.x_m, d.y_m);
                }
            }
            _ => r.enc.entry(e),
        }
    }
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
