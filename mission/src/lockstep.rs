//! One mission, planner and simulated world in one thread, lockstep, as
//! fast as the machine allows: the engine behind `cpt sim` (and the
//! campaigns). The same ingestion code and the same planner as the daemons.
//!
//! Each physics step of the world under the current command yields the
//! readings that fell due; they are offered to the ingestion stage; at each
//! release of the fixed sample rate the stage's `SensorSample` goes to the
//! planner, whose command the world flies until the next sample. The world
//! and everything it reports depend only on the mission, scenario, seed and
//! commands, so a run is reproducible bit for bit.

use crate::bytelink::ByteLink;
use crate::outcome::{MapAtEstimate, MissionRun, Outcome, TrackPoint};
use cpt_ingest::Ingestor;
use cpt_missionlog::{self, CommandKind, CommandRecord, LogWriter, SampleRecord};
use cpt_planner::{Behavior, Event, Observation, Planner, V2};
use cpt_protocol::sample::{RawFlow, RawFluorometer, RawHeading, RawNav, SensorSample};
use cpt_protocol::wire::{Header, StatusMsg};
use cpt_protocol::{Command, MissionConfig, Nanos};
use cpt_simulator::isa::Isa;
use cpt_simulator::{Readings, Scenario, World};

/// What to keep besides the figures.
#[derive(Clone, Copy, Debug, Default)]
pub struct Record {
    /// Keep the trajectory, detections and a final plume snapshot (for the
    /// plot).
    pub trajectory: bool,
    /// Keep every sample and command (for comparison and replay).
    pub stream: bool,
    /// Keep a fingerprint of the plume (its filament positions) every
    /// [`PLUME_CHECKPOINT_S`] of mission time.
    pub plume_checkpoints: bool,
    /// The simulator's kernel variant (default: the best this CPU runs);
    /// changes speed only, never a result.
    pub kernels: Option<Isa>,
    /// How readings and commands reach the planner.
    pub link: Link,
}

/// How the simulated vehicle reaches the planner (`--interface`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Link {
    /// The readings as numbers, the command as numbers (the raw iceoryx2
    /// path's values).
    #[default]
    Ipc,
    /// Through the vehicle's byte formats and the daemons' drivers
    /// ([`crate::bytelink`]): the instruments' quantisation, the front
    /// seat's sentences.
    Bytes,
}

impl Link {
    /// The name `--interface` and bench.json use.
    pub fn name(self) -> &'static str {
        match self {
            Link::Ipc => "ipc",
            Link::Bytes => "bytes",
        }
    }
}

/// The `[interface]` the byte link decodes with: the one `cpt run
/// --interface bytes` writes for this scenario and seed (its ports unused).
pub fn byte_interface(
    mission: &MissionConfig,
    scenario: &Scenario,
    seed: u64,
) -> Result<cpt_protocol::interface::Interface, SetupError> {
    if mission.interface.is_some() {
        return Err(SetupError::Link(crate::bytelink::LinkError(
            "the mission file has its own [interface]; the simulated vehicle's is written for it \
             (as by cpt run --interface bytes): remove the file's"
                .into(),
        )));
    }
    let any: std::net::SocketAddr = ([127, 0, 0, 1], 9).into();
    let altitude_m = scenario.for_seed(seed, &mission.oparea).vehicle.altitude_m;
    let text = crate::bytelink::byte_hil_interface(
        any,
        any,
        std::path::Path::new("/dev/null"),
        altitude_m,
    );
    #[derive(serde::Deserialize)]
    struct Doc {
        interface: cpt_protocol::interface::Interface,
    }
    toml::from_str::<Doc>(&text)
        .map(|d| d.interface)
        .map_err(|e| SetupError::Link(crate::bytelink::LinkError(e.to_string())))
}

/// Interval of the plume fingerprints, mission seconds.
pub const PLUME_CHECKPOINT_S: u64 = 60;

/// Why a mission could not start.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    World(#[from] cpt_simulator::SetupError),
    #[error("mission invalid: {}", .0.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("; "))]
    Mission(Vec<cpt_protocol::Violation>),
    #[error(transparent)]
    Link(#[from] crate::bytelink::LinkError),
}

fn offer(ing: &mut Ingestor, r: &Readings) {
    // Rejections are counted by the ingestor; a simulated instrument that
    // produces a bad reading is exactly what the counters are for.
    if let Some(n) = r.nav {
        let _ = ing.offer_nav(&RawNav {
            t_ns: n.t.0,
            x_m: n.x_m,
            y_m: n.y_m,
            altitude_m: n.altitude_m,
        });
    }
    if let Some(h) = r.heading {
        let _ = ing.offer_heading(&RawHeading {
            t_ns: h.t.0,
            heading_deg: h.heading_deg,
        });
    }
    if let Some(f) = r.fluorometer {
        let _ = ing.offer_fluorometer(&RawFluorometer {
            t_ns: f.t.0,
            concentration: f.concentration,
        });
    }
    if let Some(f) = r.flow {
        let _ = ing.offer_flow(&RawFlow {
            t_ns: f.t.0,
            east_mps: f.east_mps,
            north_mps: f.north_mps,
        });
    }
}

/// Run one mission to its end: declared and home, aborted, or the time
/// limit.
pub fn run(
    mission: &MissionConfig,
    scenario: &Scenario,
    seed: u64,
    record: Record,
) -> Result<MissionRun, SetupError> {
    run_logged(mission, scenario, seed, record, None)
}

/// [`run`], writing every sample, command, status and planner event to a
/// mission log as well.
pub fn run_logged(
    mission: &MissionConfig,
    scenario: &Scenario,
    seed: u64,
    record: Record,
    log: Option<&LogWriter>,
) -> Result<MissionRun, SetupError> {
    run_observed(mission, scenario, seed, record, log, &mut |_, _| {})
}

/// The most points of the trajectory a run keeps for its plot: past it
/// every other point is dropped and the track is kept at half the rate,
/// so a 10-day mission's plot costs what a 3-hour one's does.
pub const MAX_TRACK_POINTS: usize = 100_000;

/// Keep every other element (the first among them).
fn thin<T>(v: &mut Vec<T>) {
    let mut i = 0usize;
    v.retain(|_| {
        i += 1;
        i % 2 == 1
    });
}

/// [`run_logged`], handing every sample and the command that answered it
/// to `on_command` as the mission runs (what [`Record::stream`] would keep).
pub fn run_observed(
    mission: &MissionConfig,
    scenario: &Scenario,
    seed: u64,
    record: Record,
    log: Option<&LogWriter>,
    on_command: &mut dyn FnMut(&SensorSample, &Command),
) -> Result<MissionRun, SetupError> {
    let mut planner = Planner::new(mission).map_err(SetupError::Mission)?;
    let isa = record.kernels.unwrap_or_else(Isa::detect);
    let mut world = World::with_kernels(mission, scenario, seed, isa)?;
    let mut ingest = Ingestor::new(mission);
    let mut link = match record.link {
        Link::Ipc => None,
        Link::Bytes => {
            let iface = byte_interface(mission, scenario, seed)?;
            let mut l = Box::new(ByteLink::new(mission, &iface)?);
            // The payload connects before mission time starts, as cpt-sim's
            // start barrier waits for (the executive sends its safe
            // command while it has no sample).
            l.connect(Nanos::ZERO, planner.safe_command())?;
            Some(l)
        }
    };

    let period = Nanos::from_secs_f64(1.0 / mission.rates.sample_hz);
    let limit = Nanos::from_secs_f64(mission.mission.time_limit_s);
    let mut next_sample = period;
    // Until the first sample: hold the initial heading at the safe speed
    // (cpt-sim starts the same way).
    let mut cmd = Command {
        heading_deg: world.vehicle().heading_deg,
        speed_mps: mission.safety.safe_speed_mps,
        altitude_m: None,
    };
    let mut behavior = planner.behavior();
    let mut last_sample_t = Nanos::ZERO;

    let src = world.source();
    let mut out = MissionRun::empty(seed);
    out.source = V2::new(src.x_m, src.y_m);
    out.sources = world
        .sources()
        .iter()
        .map(|s| V2::new(s.x_m, s.y_m))
        .collect();
    out.geometry = Some(world.geometry());
    out.flow_axis = unit(world.mean_flow_unit());
    let checkpoint = Nanos::from_secs(PLUME_CHECKPOINT_S);
    let mut next_checkpoint = checkpoint;
    let mut find_entries = 0u64;
    let mut status = StatusMsg::default();
    let mut map_feed = cpt_missionlog::MapGridFeed::default();
    let truth = world.vehicle();
    let mut last_pos = V2::new(truth.x_m, truth.y_m);

    // Every how many samples (detections) a point is kept for the plot:
    // the first, then every stride-th after it (so a thinning, which keeps
    // every other point from the first, stays on the same grid).
    let (mut track_stride, mut detection_stride) = (1u64, 1u64);
    let mut map_at_estimate = MapAtEstimate::default();
    while world.time() < limit {
        if let Some(l) = link.as_mut() {
            // The vehicle obeys its front seat.
            l.service(world.time());
            cmd = l.steer(world.vehicle().heading_deg).command;
        }
        let readings = world.step(&cmd);
        let t = world.time();
        let v = world.vehicle();
        let pos = V2::new(v.x_m, v.y_m);
        out.path_length_m += (pos - last_pos).norm();
        last_pos = pos;
        if record.plume_checkpoints && t >= next_checkpoint {
            next_checkpoint = next_checkpoint.saturating_add(checkpoint);
            out.plume_checkpoints.push(fingerprint(&world));
        }
        match link.as_mut() {
            Some(l) => {
                l.readings(t, &readings, v.ground.east_mps, v.ground.north_mps);
                l.payload_cycle(t, None);
            }
            None => {
                ingest.set_now(t);
                offer(&mut ingest, &readings);
            }
        }
        if t < next_sample {
            continue;
        }
        if let Some(l) = link.as_mut() {
            l.offer(&mut ingest, t);
        }
        next_sample = next_sample.saturating_add(period);
        out.live_filaments(world.live_filaments());

        let sample = ingest.sample(t);
        let step = planner.step(&Observation::from(&sample));
        if let Some(l) = log {
            let command = CommandRecord {
                t_ns: t.0,
                stamp_ns: 0,
                sample_seq: sample.seq,
                heading_deg: step.command.heading_deg,
                speed_mps: step.command.speed_mps,
                altitude_m: step.command.altitude_m,
                kind: CommandKind::Planner,
            };
            cpt_missionlog::update_status(&mut status, &planner, &step);
            status.header = Header {
                seq: sample.seq,
                t_ns: t.0,
                ..Header::default()
            };
            let sample = SampleRecord {
                stamp_ns: 0,
                sample,
            };
            cpt_missionlog::push_tick(l, sample, command, &step, &planner, status);
            // The deferred map work (the next step would do it first; the
            // same bits either way), then the map into the log when due.
            planner.post_step();
            map_feed.update(&planner, t.0, Some(l));
        }
        if behavior == Behavior::FlyBy {
            let d = (pos - out.source).norm();
            out.flyby_closest_m = Some(out.flyby_closest_m.map_or(d, |c: f64| c.min(d)));
        }
        out.time_in_s[behavior as usize] += t.saturating_sub(last_sample_t).as_secs_f64();
        last_sample_t = t;
        behavior = step.behavior;
        cmd = step.command;
        if let Some(l) = link.as_mut() {
            // cpt-frontseat's request of the command, taken by the front
            // seat before the next step (as cpt-sim --sync waits for).
            l.payload_cycle(t, Some(cmd));
            l.service(t);
        }
        out.samples += 1;
        on_command(&sample, &cmd);
        if record.stream {
            out.stream.push((sample, cmd));
        }
        if record.trajectory && (out.samples - 1).is_multiple_of(track_stride) {
            out.track.push(TrackPoint {
                t,
                x_m: pos.x,
                y_m: pos.y,
                behavior,
            });
            if out.track.len() >= MAX_TRACK_POINTS {
                thin(&mut out.track);
                track_stride *= 2;
            }
        }
        for e in step.events.as_slice() {
            match *e {
                Event::Detection { .. } => {
                    out.counts.detections += 1;
                    out.time_to_first_detection_s.get_or_insert(t.as_secs_f64());
                    if record.trajectory
                        && (out.counts.detections - 1).is_multiple_of(detection_stride)
                    {
                        // The true position, as the paper's figures plot
                        // detections on the navigated track.
                        out.detections.push(pos);
                        if out.detections.len() >= MAX_TRACK_POINTS {
                            thin(&mut out.detections);
                            detection_stride *= 2;
                        }
                    }
                }
                Event::Switched { to, .. } => match to {
                    Behavior::TrackOut => out.counts.track_outs += 1,
                    Behavior::Reacquire => out.counts.reacquires += 1,
                    Behavior::FindPlume => {
                        find_entries += 1;
                        if find_entries > 1 {
                            out.counts.find_reentries += 1;
                        }
                    }
                    _ => {}
                },
                Event::DeclarationPoint { .. } => out.counts.declaration_points += 1,
                Event::DeclarationPointSkipped { .. } => out.counts.declaration_points_skipped += 1,
                Event::SourceDeclared {
                    at,
                    low_confidence,
                    region_m2,
                    index,
                    ..
                } => {
                    out.declarations = planner.declarations().to_vec();
                    out.declaration_maps.extend(map_at_estimate.take());
                    if index > 0 {
                        // The first declaration's figures stay the first's.
                        continue;
                    }
                    out.declared = Some(at);
                    out.low_confidence = low_confidence;
                    // The declared estimate's region (the map, explaining
                    // it now, keeps it readable until its next estimate).
                    if let Some(m) = planner.source_map() {
                        out.map_region_m2 = (region_m2 > 0.0).then_some(region_m2);
                        out.source_in_map_region = Some(m.in_region(out.nearest_source(at)));
                    }
                    out.time_to_declare_s = Some(t.as_secs_f64());
                    out.path_to_declare_m = Some(out.path_length_m);
                    let d = world.nav_drift_m();
                    out.nav_offset_at_declare = Some(V2::new(d[0], d[1]));
                    out.flow_axis = unit(world.mean_flow_unit());
                }
                Event::CloverleafDone { .. } => out.counts.cloverleaves += 1,
                Event::CageOverride { .. } => out.counts.cage_overrides += 1,
                Event::CageAbort { .. } => out.counts.cage_aborts += 1,
                Event::FaultRaised(_) => out.counts.faults += 1,
                _ => {}
            }
        }
        if record.trajectory {
            // The map each declaration is made from: the declaring step
            // clears it for the next source, so keep a copy of every new
            // estimate (the deferred map work done now: same bits).
            planner.post_step();
            map_at_estimate.update(&planner);
        }
        if behavior.is_terminal() {
            break;
        }
    }
    out.duration_s = world.time().as_secs_f64();
    out.outcome = if planner.behavior() == Behavior::Aborted {
        Outcome::Aborted
    } else if out.declared.is_some() {
        Outcome::Declared
    } else {
        Outcome::Timeout
    };
    if out.declared.is_none() {
        out.flow_axis = unit(world.mean_flow_unit());
    }
    out.declaration_list = planner.declaration_list().iter().map(|p| p.at).collect();
    out.rejected_readings =
        ingest.counters().total_rejected() + link.as_ref().map_or(0, |l| l.rejected());
    out.filaments_capped = world.capped_filaments();
    if record.trajectory {
        out.map_snapshot = planner.source_map().map(|m| m.snapshot());
        out.plume_snapshot = world
            .plumes()
            .iter()
            .flat_map(|p| p.filaments().iter().map(|f| (f.x_m, f.y_m)))
            .collect();
    }
    Ok(out)
}

impl MissionRun {
    fn live_filaments(&mut self, n: usize) {
        self.filaments_live_max = self.filaments_live_max.max(n);
    }
}

/// FNV-1a over the bits of every filament position, plume after plume.
fn fingerprint(world: &World) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let filaments = world.plumes().iter().flat_map(|p| p.filaments().iter());
    for v in filaments.flat_map(|p| [p.x_m, p.y_m, p.z_m]) {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn unit((x, y): (f64, f64)) -> V2 {
    let v = V2::new(x, y);
    let n = v.norm();
    if n > 0.0 {
        v / n
    } else {
        V2::new(1.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_every_other_point_from_the_first_and_bounds_the_track() {
        let mut v: Vec<u64> = (0..10).collect();
        thin(&mut v);
        assert_eq!(v, [0, 2, 4, 6, 8]);
        // The track's rule over a long mission: never more than the cap,
        // evenly spaced, from the first sample.
        let (mut track, mut stride) = (Vec::new(), 1u64);
        for sample in 1..=3_000_000u64 {
            if (sample - 1).is_multiple_of(stride) {
                track.push(sample);
                if track.len() >= MAX_TRACK_POINTS {
                    thin(&mut track);
                    stride *= 2;
                }
            }
        }
        assert!(track.len() < MAX_TRACK_POINTS);
        assert!(track.len() > MAX_TRACK_POINTS / 4);
        let gaps: std::collections::BTreeSet<u64> = track.windows(2).map(|w| w[1] - w[0]).collect();
        assert_eq!(gaps.len(), 1, "evenly spaced: {gaps:?}");
    }
}
