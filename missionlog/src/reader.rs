//! Reading a mission log back: what `cpt log summary`, `cpt plot` and
//! `cpt replay` work from.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cpt_protocol::MissionConfig;
use serde::Deserialize;
use serde_json::Value;

use super::{
    CommandRecord, SampleRecord, Topic, LOG_TIME_ORIGIN_FACT, METADATA_NAME, MISSION_ATTACHMENT,
};

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LogReadError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a cpt mission log (MCAP): {why}")]
    NotMcap { path: PathBuf, why: String },
    #[error("{path}: message {sequence} on {topic} is malformed: {why}")]
    Record {
        path: PathBuf,
        topic: &'static str,
        sequence: u32,
        why: String,
    },
    #[error("{path}: has no attachment {name:?} (needed to rebuild the {what})")]
    MissingAttachment {
        path: PathBuf,
        name: &'static str,
        what: &'static str,
    },
    #[error("{path}: embedded {name}: {why}")]
    Embedded {
        path: PathBuf,
        name: &'static str,
        why: String,
    },
}

/// A behavior switch.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Switch {
    #[serde(skip)]
    pub t_ns: u64,
    pub from: String,
    pub to: String,
    pub reason: String,
}

/// A detection, at the navigated position.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct Detection {
    #[serde(skip)]
    pub t_ns: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub concentration: f64,
}

/// The end of a tracking episode.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct EpisodeEnd {
    #[serde(skip)]
    pub t_ns: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub listed: bool,
}

/// The declared source.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct Declared {
    #[serde(skip)]
    pub t_ns: u64,
    pub x_m: f64,
    pub y_m: f64,
    /// Declared at `declaration.at_time_s` without the rule agreeing
    /// (false in logs written before it was recorded).
    #[serde(default)]
    pub low_confidence: bool,
    /// Which of the mission's declarations (0 the first; absent in logs
    /// written before several were possible: their one declaration).
    #[serde(default)]
    pub index: Option<u8>,
    /// The map's 95 % region at the declaration, m² (0 without a map;
    /// absent in older logs).
    #[serde(default)]
    pub region_m2: Option<f64>,
    /// Probability of a source there against none (absent in older logs).
    #[serde(default)]
    pub confidence: Option<f64>,
}

/// An abort: the watchdog's latched abort or the planner's cage abort.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct AbortRecord {
    #[serde(skip)]
    pub t_ns: u64,
    pub source: String,
    pub cause: String,
    pub outside_m: f64,
    /// An abort latched (`false`: the message that cleared one, or a
    /// change of the latch record while none was latched). Logs written
    /// before the field was read have only latched entries.
    #[serde(default = "latched_by_default")]
    pub latched: bool,
    /// The watchdog's word on its latch file (absent for the planner's).
    #[serde(default)]
    pub latch_record: Option<String>,
}

fn latched_by_default() -> bool {
    true
}

#[derive(Deserialize)]
struct Point {
    x_m: f64,
    y_m: f64,
}

#[derive(Deserialize)]
struct ListRecord {
    points: Vec<Point>,
}

#[derive(Deserialize)]
struct LogRecord {
    dropped: u64,
    #[serde(rename = "final")]
    last: bool,
}

/// Everything a mission log holds, decoded.
#[derive(Clone, Debug, Default)]
pub struct MissionLog {
    pub path: PathBuf,
    pub profile: String,
    pub facts: BTreeMap<String, String>,
    pub attachments: BTreeMap<String, Vec<u8>>,
    pub samples: Vec<SampleRecord>,
    pub commands: Vec<CommandRecord>,
    pub switches: Vec<Switch>,
    pub detections: Vec<Detection>,
    pub episode_ends: Vec<EpisodeEnd>,
    /// The declaration list as last logged, most upflow first.
    pub declaration_list: Vec<(f64, f64)>,
    /// The first declared source (`declarations[0]`).
    pub declaration: Option<Declared>,
    /// Every declared source, in the order they were declared.
    pub declarations: Vec<Declared>,
    pub aborts: Vec<AbortRecord>,
    /// Other planner events (cage override, cloverleaf, faults), as logged.
    pub events: Vec<(u64, Value)>,
    /// Loop statistics of every process, in arrival order.
    pub loop_stats: Vec<(u64, Value)>,
    pub last_status: Option<Value>,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Entries the writer dropped (queue full), as last recorded.
    pub dropped: u64,
    /// The writer's final record was found (the log was closed normally).
    pub closed: bool,
    /// The file ended early (a crash): what the reader hit.
    pub truncated: Option<String>,
    /// Files of the log's sequence read (1 for a log that was not rotated).
    pub files: u32,
    /// Where the run's wall clock was on the log's time axis: `(publish
    /// time, log time)` of the executive's commands (published in the cycle
    /// that answers the sample of that mission time), both ns on the Unix
    /// clock, at least [`WALL_MAP_SPACING_NS`] of wall time apart, and the
    /// last command's.
    /// Empty for a log without the clocks (`cpt sim`). See [`WallMap`].
    pub wall_map: Vec<(u64, u64)>,
}

/// Spacing of [`MissionLog::wall_map`]'s points (wall time): 10 a second
/// of a run, whatever its warp or length.
pub const WALL_MAP_SPACING_NS: u64 = 100_000_000;

/// An instant of a run's wall clock placed on its log's time axis (mission
/// time 0 at the log's start, as every channel is): interpolated between
/// the commands' publish and log times, extrapolated beyond the first and
/// last with the slope of the nearest stretch (the warp). Both the
/// commands' times increase; a point that would go back on either is left out.
#[derive(Clone, Debug)]
pub struct WallMap {
    points: Vec<(u64, u64)>,
}

impl WallMap {
    /// The map of `log`; `None` when it has no wall clock (a `cpt sim`
    /// log, whose log times are mission time from 0).
    pub fn of(log: &MissionLog) -> Option<WallMap> {
        let mut points: Vec<(u64, u64)> = Vec::with_capacity(log.wall_map.len());
        for &(w, l) in &log.wall_map {
            if points.last().is_none_or(|&(pw, pl)| w > pw && l >= pl) {
                points.push((w, l));
            }
        }
        (!points.is_empty()).then_some(WallMap { points })
    }

    /// The log time of wall-clock instant `unix_ns`.
    pub fn log_time(&self, unix_ns: u64) -> u64 {
        let p = &self.points;
        let i = p.partition_point(|&(w, _)| w <= unix_ns);
        // The stretch to interpolate (or extrapolate) on.
        let (a, b) = match (i, p.len()) {
            (_, 1) => return p[0].1.saturating_add(unix_ns).saturating_sub(p[0].0),
            (0, _) => (p[0], p[1]),
            (i, n) if i >= n => (p[n - 2], p[n - 1]),
            (i, _) => (p[i - 1], p[i]),
        };
        let slope = (b.1 - a.1) as f64 / (b.0 - a.0) as f64;
        let t = a.1 as f64 + (unix_ns as f64 - a.0 as f64) * slope;
        t.clamp(0.0, u64::MAX as f64) as u64
    }
}

impl MissionLog {
    /// The embedded mission file, parsed and validated.
    pub fn mission(&self) -> Result<MissionConfig, LogReadError> {
        let text = self.attachment_text(MISSION_ATTACHMENT, "planner")?;
        let label = PathBuf::from(format!("{}:{MISSION_ATTACHMENT}", self.path.display()));
        MissionConfig::from_toml_str(&text, &label).map_err(|e| LogReadError::Embedded {
            path: self.path.clone(),
            name: MISSION_ATTACHMENT,
            why: e.to_string(),
        })
    }

    /// An attachment as text.
    pub fn attachment_text(
        &self,
        name: &'static str,
        what: &'static str,
    ) -> Result<String, LogReadError> {
        let bytes = self
            .attachments
            .get(name)
            .ok_or_else(|| LogReadError::MissingAttachment {
                path: self.path.clone(),
                name,
                what,
            })?;
        String::from_utf8(bytes.clone()).map_err(|e| LogReadError::Embedded {
            path: self.path.clone(),
            name,
            why: format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        })
    }

    /// Mission time of the last message, s.
    pub fn duration_s(&self) -> f64 {
        let last = self
            .samples
            .last()
            .map_or(0, |s| s.sample.t_ns)
            .max(self.commands.last().map_or(0, |c| c.t_ns));
        last as f64 * 1e-9
    }
}

/// Read a mission log. A file cut short (no footer, a partial chunk) is
/// read up to its last complete record and marked [`MissionLog::truncated`].
///
/// A rotated log is read whole: `path` is its first file (`mission.mcap`)
/// and `mission.1.mcap`, `mission.2.mcap`, ... follow while they exist
/// ([`crate::writer::sequence_path`]), as one mission.
pub fn read(path: &Path) -> Result<MissionLog, LogReadError> {
    let mut log = MissionLog {
        path: path.to_path_buf(),
        ..MissionLog::default()
    };
    for n in 0.. {
        let file = crate::writer::sequence_path(path, n);
        if n > 0 && std::fs::symlink_metadata(&file).is_err() {
            break;
        }
        let bytes = std::fs::read(&file).map_err(|source| LogReadError::Io {
            path: file.clone(),
            source,
        })?;
        // Only the last file says whether the log was closed.
        log.closed = false;
        parse(&file, &bytes, &mut log)?;
        log.files += 1;
    }
    Ok(log)
}

fn parse(path: &Path, bytes: &[u8], log: &mut MissionLog) -> Result<(), LogReadError> {
    let not_mcap = |why: String| LogReadError::NotMcap {
        path: path.to_path_buf(),
        why,
    };
    if bytes.len() < mcap::MAGIC.len() || &bytes[..mcap::MAGIC.len()] != mcap::MAGIC {
        return Err(not_mcap("it does not start with the MCAP magic".into()));
    }
    let records = mcap::read::ChunkFlattener::new_with_options(
        bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| not_mcap(e.to_string()))?;
    let (profile_before, counted_before) = (log.profile.clone(), log.counts.values().sum::<u64>());
    log.profile.clear();
    let mut topics: BTreeMap<u16, Topic> = BTreeMap::new();
    // Mission time 0 on the Unix clock, when the log times are dates (the
    // metadata comes before the messages).
    let mut origin = 0u64;
    for r in records {
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                log.truncated = Some(e.to_string());
                break;
            }
        };
        use mcap::records::Record;
        match r {
            Record::Header(h) => log.profile = h.profile,
            Record::Channel(c) => {
                if let Some(t) = Topic::from_name(&c.topic) {
                    topics.insert(c.id, t);
                }
            }
            Record::Metadata(m) if m.name == METADATA_NAME => {
                log.facts = m.metadata;
                if let Some(o) = log.facts.get(LOG_TIME_ORIGIN_FACT) {
                    origin = o.parse().map_err(|_| {
                        not_mcap(format!(
                            "metadata {LOG_TIME_ORIGIN_FACT} = {o:?}: expected nanoseconds"
                        ))
                    })?;
                }
            }
            Record::Attachment { header, data, .. } => {
                log.attachments.insert(header.name, data.into_owned());
            }
            Record::Message { header, data } => {
                let Some(&topic) = topics.get(&header.channel_id) else {
                    continue;
                };
                *log.counts.entry(topic.name().to_string()).or_insert(0) += 1;
                if topic == Topic::Command && header.publish_time != header.log_time {
                    let point = (header.publish_time, header.log_time);
                    // Every point but the last at least the spacing after
                    // the one before; the last is the latest command.
                    let m = &mut log.wall_map;
                    match m.len() {
                        n if n >= 2 && m[n - 1].0 < m[n - 2].0 + WALL_MAP_SPACING_NS => {
                            m[n - 1] = point;
                        }
                        _ => m.push(point),
                    }
                }
                let t_ns = header.log_time.saturating_sub(origin);
                decode(log, topic, t_ns, &data).map_err(|why| LogReadError::Record {
                    path: path.to_path_buf(),
                    topic: topic.name(),
                    sequence: header.sequence,
                    why,
                })?;
            }
            Record::DataEnd(_) => break,
            _ => {}
        }
    }
    if log.profile.is_empty() && log.counts.values().sum::<u64>() == counted_before {
        return Err(not_mcap(
            log.truncated.clone().unwrap_or_else(|| "no records".into()),
        ));
    }
    if log.profile.is_empty() {
        log.profile = profile_before;
    }
    Ok(())
}

fn decode(log: &mut MissionLog, topic: Topic, t_ns: u64, data: &[u8]) -> Result<(), String> {
    fn de<'a, T: Deserialize<'a>>(data: &'a [u8]) -> Result<T, String> {
        serde_json::from_slice(data).map_err(|e| e.to_string())
    }
    match topic {
        Topic::Sample => log.samples.push(de(data)?),
        Topic::Command => log.commands.push(de(data)?),
        Topic::Status => log.last_status = Some(de(data)?),
        Topic::Behavior => log.switches.push(Switch { t_ns, ..de(data)? }),
        Topic::Detection => log.detections.push(Detection { t_ns, ..de(data)? }),
        Topic::DeclarationPoint => log.episode_ends.push(EpisodeEnd { t_ns, ..de(data)? }),
        Topic::DeclarationList => {
            let l: ListRecord = de(data)?;
            log.declaration_list = l.points.iter().map(|p| (p.x_m, p.y_m)).collect();
        }
        Topic::Declaration => {
            let d = Declared { t_ns, ..de(data)? };
            log.declaration.get_or_insert(d);
            log.declarations.push(d);
        }
        Topic::Abort => log.aborts.push(AbortRecord { t_ns, ..de(data)? }),
        Topic::Event => log.events.push((t_ns, de(data)?)),
        Topic::LoopStats => log.loop_stats.push((t_ns, de(data)?)),
        Topic::Log => {
            let r: LogRecord = de(data)?;
            log.dropped = r.dropped;
            log.closed |= r.last;
        }
        // Geodetic copies of positions the log already has in metres.
        Topic::Location | Topic::DeclaredLocation | Topic::TrueSourceLocation => {}
        // The map in compact form, the pose and the scene: for viewers.
        Topic::Map | Topic::Pose | Topic::Scene => {}
    }
    Ok(())
}

#[cfg(test)]
mod wall_map_tests {
    use super::{MissionLog, WallMap};

    fn map(points: &[(u64, u64)]) -> Option<WallMap> {
        WallMap::of(&MissionLog {
            wall_map: points.to_vec(),
            ..MissionLog::default()
        })
    }

    #[test]
    fn a_wall_instant_is_placed_between_samples_and_beyond_them_at_the_warp() {
        // 30x: one wall second is 30 s of mission time.
        let m = map(&[(1_000, 5_000), (2_000, 35_000), (3_000, 65_000)]).unwrap();
        assert_eq!(m.log_time(1_500), 20_000);
        assert_eq!(m.log_time(2_000), 35_000);
        // Before the first sample and after the last: the nearest stretch's
        // slope.
        assert_eq!(m.log_time(900), 2_000);
        assert_eq!(m.log_time(4_000), 95_000);
        // Long before the log's start: never below 0.
        assert_eq!(m.log_time(0), 0);
    }

    #[test]
    fn a_single_point_shifts_and_points_that_go_back_are_left_out() {
        let m = map(&[(1_000, 5_000)]).unwrap();
        assert_eq!(m.log_time(1_200), 5_200);
        let m = map(&[(1_000, 5_000), (900, 6_000), (2_000, 4_000), (3_000, 7_000)]).unwrap();
        assert_eq!(m.log_time(2_000), 6_000);
        assert!(map(&[]).is_none(), "a cpt sim log has no wall clock");
    }
}
