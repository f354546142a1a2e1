use std::time::{Duration, Instant};

use cpt_protocol::sample::{Scalar, SensorSample, Vector2};
use cpt_protocol::wire::{AbortMsg, Header};

use super::*;
use cpt_planner::{Behavior, SwitchReason};

fn temp_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("cpt-log-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("mission.mcap")
}

fn sample(seq: u64) -> SensorSample {
    // Values whose decimal forms are long: they must come back bit-exact.
    let f = |k: f64| (seq as f64 + k) / 3.0 + 1e-13 * k;
    SensorSample {
        seq,
        t_ns: seq * 100_000_000,
        position_m: Vector2 {
            x: f(0.1),
            y: -f(0.7),
            age_ns: 12_345,
            valid: true,
        },
        heading_deg: Scalar {
            value: f(0.3) % 360.0,
            age_ns: 0,
            valid: true,
        },
        flow_mps: Vector2 {
            x: 0.05 / f(1.0),
            y: -0.0,
            age_ns: 99,
            valid: seq.is_multiple_of(2),
        },
        concentration: Scalar {
            value: f64::MIN_POSITIVE * seq as f64,
            age_ns: 1,
            valid: true,
        },
        altitude_m: Scalar {
            value: 1.5 + f(0.9) * 1e-3,
            age_ns: 3,
            valid: !seq.is_multiple_of(3),
        },
    }
}

fn meta() -> LogMeta {
    LogMeta::default()
        .fact("mode", "test")
        .fact("seed", 42)
        .attach(MISSION_ATTACHMENT, "application/toml", b"x = 1\n".to_vec())
}

#[test]
fn a_log_reads_back_every_record_bit_for_bit_with_its_attachments() {
    let path = temp_path("roundtrip");
    let w = LogWriter::create(&path, &meta(), Overflow::Wait).unwrap();
    let n = 3000;
    for seq in 1..=n {
        let s = sample(seq);
        w.push(Entry::Sample(SampleRecord {
            stamp_ns: seq * 7,
            sample: s,
        }));
        w.push(Entry::Command(CommandRecord {
            t_ns: s.t_ns,
            stamp_ns: seq * 7 + 3,
            sample_seq: seq,
            heading_deg: s.heading_deg.value * 1.000_000_1,
            speed_mps: 1.5 - 1e-15 * seq as f64,
            altitude_m: (seq % 2 == 0).then_some(1.0 + 1e-15 * seq as f64),
            kind: if seq % 3 == 0 {
                CommandKind::Abort
            } else {
                CommandKind::Planner
            },
        }));
    }
    w.push(Entry::Event {
        t_ns: 5,
        event: Event::Switched {
            from: Behavior::GoToStart,
            to: Behavior::FindPlume,
            reason: SwitchReason::ReachedStart,
        },
    });
    for i in 0..3 {
        w.push(Entry::ListPoint {
            t_ns: 9,
            index: i,
            len: 3,
            at: V2::new(f64::from(i), -f64::from(i)),
        });
    }
    w.push(Entry::Event {
        t_ns: 10,
        event: Event::SourceDeclared {
            at: V2::new(1.25, -3.5),
            low_confidence: false,
            index: 0,
            region_m2: 0.0,
            confidence: 1.0,
        },
    });
    let written = w.finish().unwrap();
    assert_eq!(written.dropped, 0);

    let log = read(&path).unwrap();
    assert_eq!(log.profile, PROFILE);
    assert!(log.closed && log.truncated.is_none());
    assert_eq!(log.facts["seed"], "42");
    assert_eq!(log.attachments[MISSION_ATTACHMENT], b"x = 1\n");
    assert_eq!(log.samples.len(), n as usize);
    assert_eq!(log.commands.len(), n as usize);
    for (i, (s, c)) in log.samples.iter().zip(&log.commands).enumerate() {
        let seq = i as u64 + 1;
        let want = sample(seq);
        assert_eq!(s.sample, want, "sample {seq}");
        assert_eq!(s.sample.position_m.x.to_bits(), want.position_m.x.to_bits());
        assert_eq!(s.sample.flow_mps.y.to_bits(), (-0.0f64).to_bits());
        assert_eq!(c.sample_seq, seq);
        assert_eq!(
            c.heading_deg.to_bits(),
            (want.heading_deg.value * 1.000_000_1).to_bits()
        );
    }
    assert_eq!(log.switches.len(), 1);
    assert_eq!(log.switches[0].to, "find_plume");
    assert_eq!(
        log.declaration_list,
        vec![(0.0, 0.0), (1.0, -1.0), (2.0, -2.0)]
    );
    let d = log.declaration.unwrap();
    assert_eq!((d.x_m, d.y_m, d.t_ns), (1.25, -3.5, 10));
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn a_key_event_is_on_disk_before_the_log_is_closed() {
    let path = temp_path("key");
    let w = LogWriter::create(&path, &meta(), Overflow::Drop).unwrap();
    for seq in 1..=50 {
        w.push(Entry::Sample(SampleRecord {
            stamp_ns: seq,
            sample: sample(seq),
        }));
    }
    w.push(Entry::Abort(AbortMsg {
        header: Header {
            t_ns: 77,
            ..Header::default()
        },
        latched: true,
        cause: 1,
        verdict: 2,
        outside_m: 30.5,
        ..AbortMsg::default()
    }));
    // The writer is still open (as if the process died now): the file on
    // disk must already hold the abort.
    let start = Instant::now();
    let log = loop {
        let log = read(&path).unwrap();
        if !log.aborts.is_empty() || start.elapsed() > Duration::from_secs(10) {
            break log;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert_eq!(log.aborts.len(), 1, "abort not on disk within 10 s");
    assert_eq!(log.aborts[0].cause, "cage");
    assert_eq!(log.samples.len(), 50, "records before the abort are kept");
    assert!(!log.closed);
    let written = w.finish().unwrap();
    assert_eq!(written.dropped, 0);
    assert!(read(&path).unwrap().closed);
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn a_log_cut_short_is_read_up_to_the_cut_and_marked_truncated() {
    let path = temp_path("cut");
    let w = LogWriter::create(&path, &meta(), Overflow::Wait).unwrap();
    for seq in 1..=20 {
        w.push(Entry::Sample(SampleRecord {
            stamp_ns: seq,
            sample: sample(seq),
        }));
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // Cut the file at every length: reading never fails once the header
    // is there, never invents a record, and keeps more as more is kept.
    let mut kept = 0;
    let mut saw_truncated = false;
    for len in (mcap::MAGIC.len() + 1..bytes.len()).step_by(5) {
        std::fs::write(&path, &bytes[..len]).unwrap();
        match read(&path) {
            Ok(log) => {
                assert!(
                    log.samples.len() >= kept && log.samples.len() <= 20,
                    "cut at {len}"
                );
                kept = log.samples.len();
                saw_truncated |= log.truncated.is_some() && !log.closed;
                if log.samples.len() < 20 {
                    assert!(!log.closed, "cut at {len} read as a closed log");
                }
            }
            Err(e) => assert!(e.to_string().contains("not a cpt mission log"), "{e}"),
        }
    }
    assert!(saw_truncated);
    assert_eq!(kept, 20, "a log cut after its data keeps every sample");
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn a_file_that_is_not_a_log_is_refused_with_its_name() {
    let path = temp_path("garbage");
    std::fs::write(&path, b"not an mcap file at all").unwrap();
    let e = read(&path).unwrap_err().to_string();
    assert!(
        e.contains("mission.mcap") && e.contains("not a cpt mission log"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn with_an_origin_the_positions_are_also_foxglove_location_fixes() {
    use cpt_protocol::geo::{LatLon, LocalFrame};
    let path = temp_path("location");
    let origin = LatLon {
        lat_deg: 32.98083,
        lon_deg: -118.53767,
    };
    let w = LogWriter::create(
        &path,
        &meta()
            .origin(origin.lat_deg, origin.lon_deg)
            .true_source(-90.0, 30.0),
        Overflow::Wait,
    )
    .unwrap();
    for seq in 1..=20 {
        let mut s = sample(seq);
        // Every fifth sample without a valid position: no fix for it.
        s.position_m.valid = seq % 5 != 0;
        w.push(Entry::Sample(SampleRecord {
            stamp_ns: seq,
            sample: s,
        }));
    }
    w.push(Entry::Event {
        t_ns: 2_500_000_000,
        event: Event::SourceDeclared {
            at: V2::new(-84.0, 26.0),
            low_confidence: false,
            index: 0,
            region_m2: 0.0,
            confidence: 1.0,
        },
    });
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let frame = LocalFrame::new(origin);
    let mut fixes: std::collections::BTreeMap<String, Vec<(u64, serde_json::Value)>> =
        std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic.ends_with("location") {
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(
                (schema.name.as_str(), schema.encoding.as_str()),
                ("foxglove.LocationFix", "jsonschema")
            );
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            fixes
                .entry(m.channel.topic.clone())
                .or_default()
                .push((m.log_time, v));
        }
    }
    let at = |v: &serde_json::Value| {
        (
            v["latitude"].as_f64().unwrap(),
            v["longitude"].as_f64().unwrap(),
        )
    };
    let track = &fixes["/cpt/location"];
    assert_eq!(track.len(), 16, "one fix per sample with a valid position");
    for (t, v) in track {
        let seq = t / 100_000_000;
        let want = sample(seq);
        let p = frame.to_geodetic(want.position_m.x, want.position_m.y);
        assert_eq!(at(v), (p.lat_deg, p.lon_deg), "sample {seq}");
        assert_eq!(
            v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                + v["timestamp"]["nsec"].as_u64().unwrap(),
            *t
        );
    }
    let p = frame.to_geodetic(-84.0, 26.0);
    assert_eq!(fixes["/cpt/declared_location"].len(), 1);
    assert_eq!(
        at(&fixes["/cpt/declared_location"][0].1),
        (p.lat_deg, p.lon_deg)
    );
    let p = frame.to_geodetic(-90.0, 30.0);
    assert_eq!(
        at(&fixes["/cpt/true_source_location"][0].1),
        (p.lat_deg, p.lon_deg)
    );
    // The reader takes them in its stride.
    let log = read(&path).unwrap();
    assert_eq!(log.samples.len(), 20);
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// With the clocks, the log times are dates (mission time from the log's
/// start on the Unix clock, recorded as a fact) and the publish times the
/// wall-clock instants of the stamps; the reader gives back mission time.
/// Without them (cpt sim) both are mission time.
#[test]
fn log_times_are_dates_and_publish_times_wall_clock_when_the_clocks_are_known() {
    let unix0 = 1_765_800_000_000_000_000u64; // 2025-12-15
    let mono0 = 5_000_000_000u64;
    for clock in [Some(LogClock::at(mono0, unix0)), None] {
        let path = temp_path("clock");
        let mut m = meta();
        if let Some(c) = clock {
            m = m.clock(c);
        }
        let w = LogWriter::create(&path, &m, Overflow::Wait).unwrap();
        for seq in 1..=10 {
            w.push(Entry::Sample(SampleRecord {
                // Stamped 2 ms after the log's start plus 50 ms a sample
                // (mission time runs 2x faster: 100 ms a sample).
                stamp_ns: mono0 + 2_000_000 + seq * 50_000_000,
                sample: sample(seq),
            }));
        }
        w.push(Entry::Event {
            t_ns: 700_000_000,
            event: Event::SourceDeclared {
                at: V2::new(1.0, 2.0),
                low_confidence: false,
                index: 0,
                region_m2: 0.0,
                confidence: 1.0,
            },
        });
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let mut seen = 0;
        for msg in mcap::MessageStream::new(&bytes).unwrap() {
            let msg = msg.unwrap();
            if msg.channel.topic != Topic::Sample.name() {
                continue;
            }
            seen += 1;
            let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap();
            let t = v["sample"]["t_ns"].as_u64().unwrap();
            let stamp = v["stamp_ns"].as_u64().unwrap();
            match clock {
                Some(_) => {
                    assert_eq!(msg.log_time, unix0 + t);
                    assert_eq!(msg.publish_time, unix0 + (stamp - mono0));
                }
                None => assert_eq!((msg.log_time, msg.publish_time), (t, t)),
            }
        }
        assert_eq!(seen, 10);
        let log = read(&path).unwrap();
        assert_eq!(
            log.facts.get(LOG_TIME_ORIGIN_FACT).cloned(),
            clock.map(|c| c.unix_at_start_ns.to_string())
        );
        // Mission time again, whatever the log times.
        assert_eq!(log.declaration.as_ref().unwrap().t_ns, 700_000_000);
        assert_eq!(log.samples.len(), 10);
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }
    // A stamp before the start cannot go below the Unix epoch.
    let c = LogClock::at(10, 3);
    assert_eq!(c.publish_time(1), Some(0));
    assert_eq!(c.publish_time(0), None);
}

/// The map goes into the log as Foxglove's `foxglove.Grid`: its cells, two
/// bytes each (posterior level, region), base64 in the JSON, from the
/// grid's south-west corner in the local frame. A lockstep writer loses
/// none.
#[test]
fn maps_are_logged_as_foxglove_grids_cell_for_cell() {
    use base64::Engine;
    let path = temp_path("map");
    let w = LogWriter::create(&path, &meta(), Overflow::Wait).unwrap();
    let mut g = Box::<cpt_protocol::wire::MapGridMsg>::default();
    g.nx = 7;
    g.ny = 3;
    g.cell_m = 12.5;
    g.origin_x_m = -100.0;
    g.origin_y_m = 40.0;
    for k in 0..5u8 {
        for i in 0..21 {
            g.levels[i] = (i as u8).wrapping_mul(11).wrapping_add(k);
            g.region[i] = u8::from(i % 4 == usize::from(k % 4));
        }
        w.push_map(u64::from(k) * 1_000_000_000, &g);
    }
    assert_eq!(w.finish().unwrap().dropped, 0);
    let bytes = std::fs::read(&path).unwrap();
    let mut k = 0u8;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/cpt/map" {
            continue;
        }
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str()),
            ("foxglove.Grid", "jsonschema")
        );
        assert_eq!(m.log_time, u64::from(k) * 1_000_000_000);
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(v["column_count"], 7);
        assert_eq!(
            (v["row_stride"].as_u64(), v["cell_stride"].as_u64()),
            (Some(14), Some(2))
        );
        assert_eq!(v["cell_size"]["x"], 12.5);
        assert_eq!(v["pose"]["position"]["x"], -100.0);
        assert_eq!(v["pose"]["position"]["y"], 40.0);
        assert_eq!(v["pose"]["orientation"]["w"], 1.0);
        assert_eq!(v["fields"][0]["name"], "posterior_level");
        assert_eq!(v["fields"][1]["offset"], 1);
        let data = base64::engine::general_purpose::STANDARD
            .decode(v["data"].as_str().unwrap())
            .unwrap();
        assert_eq!(data.len(), 42);
        for i in 0..21 {
            assert_eq!(
                data[2 * i],
                (i as u8).wrapping_mul(11).wrapping_add(k),
                "cell {i}"
            );
            assert_eq!(
                data[2 * i + 1],
                u8::from(i % 4 == usize::from(k % 4)),
                "cell {i}"
            );
        }
        k += 1;
    }
    assert_eq!(k, 5, "one grid per map pushed");
    // The reader passes over them.
    assert!(read(&path).unwrap().closed);
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// Foxglove's 3D panel gets the vehicle as `foxglove.PoseInFrame` (its
/// position and heading in the local frame) and the scene as
/// `foxglove.SceneUpdate`: the OpArea and the cage abort line at the
/// start, the true source (simulation) and the declared source.
#[test]
fn the_pose_and_the_scene_are_foxglove_messages_in_the_local_frame() {
    let path = temp_path("scene");
    let area = cpt_protocol::config::OpArea {
        x_min_m: -150.0,
        x_max_m: 150.0,
        y_min_m: -50.0,
        y_max_m: 50.0,
    };
    let w = LogWriter::create(
        &path,
        &meta().area(&area, 30.0).true_source(-90.0, 30.0),
        Overflow::Wait,
    )
    .unwrap();
    for seq in 1..=10 {
        let mut s = sample(seq);
        s.heading_deg.value = [0.0, 90.0, 180.0, 270.0, 45.0][seq as usize % 5];
        // No heading on sample 7 (unturned), no position on sample 9.
        s.heading_deg.valid = seq != 7;
        s.position_m.valid = seq != 9;
        w.push(Entry::Sample(SampleRecord {
            stamp_ns: 0,
            sample: s,
        }));
    }
    w.push(Entry::Event {
        t_ns: 2_000_000_000,
        event: Event::SourceDeclared {
            at: V2::new(-84.0, 26.0),
            low_confidence: false,
            index: 0,
            region_m2: 0.0,
            confidence: 1.0,
        },
    });
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (mut poses, mut scenes) = (Vec::new(), Vec::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap_or_default();
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone());
        match m.channel.topic.as_str() {
            "/cpt/pose" => {
                assert_eq!(schema.as_deref(), Some("foxglove.PoseInFrame"));
                poses.push((m.log_time, v));
            }
            "/cpt/scene" => {
                assert_eq!(schema.as_deref(), Some("foxglove.SceneUpdate"));
                scenes.push((m.log_time, v));
            }
            _ => {}
        }
    }
    assert_eq!(poses.len(), 9, "one pose per sample with a position");
    for (t, v) in &poses {
        let seq = t / 100_000_000;
        let want = sample(seq);
        assert_eq!(v["frame_id"], "local");
        assert_eq!(v["pose"]["position"]["x"].as_f64(), Some(want.position_m.x));
        assert_eq!(v["pose"]["position"]["y"].as_f64(), Some(want.position_m.y));
        let (z, w) = (
            v["pose"]["orientation"]["z"].as_f64().unwrap(),
            v["pose"]["orientation"]["w"].as_f64().unwrap(),
        );
        let yaw_deg = (2.0 * z.atan2(w)).to_degrees();
        let heading = [0.0, 90.0, 180.0, 270.0, 45.0][seq as usize % 5];
        let want_yaw: f64 = if seq == 7 { 0.0 } else { 90.0 - heading };
        // North (0) is +y: yaw 90; east (90) is +x: yaw 0.
        let d = (yaw_deg - want_yaw).rem_euclid(360.0);
        assert!(
            d.min(360.0 - d) < 1e-9,
            "sample {seq}: yaw {yaw_deg}, want {want_yaw}"
        );
    }
    assert_eq!(scenes.len(), 2, "the start's scene and the declaration");
    let ids = |v: &serde_json::Value| -> Vec<String> {
        v["entities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["id"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(ids(&scenes[0].1), ["oparea", "cage_abort", "true_source"]);
    let start = &scenes[0].1["entities"];
    let corners = |e: &serde_json::Value| -> Vec<(f64, f64)> {
        e["lines"][0]["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap()))
            .collect()
    };
    assert_eq!(start[0]["lines"][0]["type"], 1, "a line loop");
    assert_eq!(
        corners(&start[0]),
        [
            (-150.0, -50.0),
            (150.0, -50.0),
            (150.0, 50.0),
            (-150.0, 50.0)
        ]
    );
    assert_eq!(
        corners(&start[1]),
        [
            (-180.0, -80.0),
            (180.0, -80.0),
            (180.0, 80.0),
            (-180.0, 80.0)
        ]
    );
    assert_eq!(start[2]["spheres"][0]["pose"]["position"]["x"], -90.0);
    assert_eq!(scenes[1].0, 2_000_000_000);
    assert_eq!(ids(&scenes[1].1), ["declared_source"]);
    assert_eq!(
        scenes[1].1["entities"][0]["spheres"][0]["pose"]["position"]["y"],
        26.0
    );
    assert_eq!(read(&path).unwrap().samples.len(), 10);
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// The shipped Foxglove layout (config/foxglove/cpt-mission.json) names
/// only channels the log has, and its message paths are fields of their
/// channels' schemas: a renamed field fails here, not in a viewer.
#[test]
fn the_foxglove_layout_names_only_channels_and_fields_the_log_has() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/foxglove/cpt-mission.json");
    let layout: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    fn strings(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
            serde_json::Value::Object(o) => o.iter().for_each(|(k, v)| {
                out.push(k.clone());
                strings(v, out)
            }),
            _ => {}
        }
    }
    let mut all = Vec::new();
    strings(&layout["configById"], &mut all);
    let refs: Vec<&String> = all.iter().filter(|s| s.starts_with("/cpt/")).collect();
    assert!(refs.len() >= 6, "{refs:?}");
    for r in refs {
        let (topic, fields) = r.split_once('.').map_or((r.as_str(), ""), |(t, f)| (t, f));
        let t = Topic::from_name(topic).unwrap_or_else(|| panic!("{r}: no channel {topic}"));
        let root = super::schema(t);
        // A field's schema, through the schema's local `$ref`s.
        let resolve = |s: serde_json::Value| match s["$ref"].as_str() {
            Some(r) => root
                .pointer(r.trim_start_matches('#'))
                .cloned()
                .unwrap_or(serde_json::Value::Null),
            None => s,
        };
        let mut s = root.clone();
        for f in fields.split('.').filter(|f| !f.is_empty()) {
            s = resolve(resolve(s)["properties"][f].clone());
            assert!(!s.is_null(), "{r}: {f} is not a field of {topic}");
        }
    }
}

/// The watchdog's abort message with its latch and its resets.
fn abort_msg(t_ns: u64, latched: bool, resets: u32, latch_record: u8) -> Entry {
    Entry::Abort(AbortMsg {
        header: Header {
            t_ns,
            ..Header::default()
        },
        latched,
        cause: if latched { 1 } else { 0 },
        verdict: if latched { 2 } else { 0 },
        latch_record,
        resets,
        ..AbortMsg::default()
    })
}

/// `source` says who: the watchdog for every message of its own (latched
/// or not), the operator's reset only for the first unlatched message
/// after a latched one. (Every unlatched message was an `operator reset`,
/// among them the executive's record of a latch file gone missing before
/// anything had latched.)
#[test]
fn an_abort_is_the_watchdogs_unless_it_follows_a_latched_one_and_clears_it() {
    let path = temp_path("abort-source");
    let w = LogWriter::create(&path, &meta(), Overflow::Wait).unwrap();
    // Unlatched with a missing record; latched; reset; the record again;
    // latched again; reset again.
    for (t, latched, resets, record) in [
        (1, false, 0, 2),
        (2, true, 0, 0),
        (3, false, 1, 0),
        (4, false, 1, 2),
        (5, true, 1, 0),
        (6, false, 2, 0),
    ] {
        w.push(abort_msg(t, latched, resets, record));
    }
    w.finish().unwrap();
    let log = read(&path).unwrap();
    let sources: Vec<(u64, &str)> = log
        .aborts
        .iter()
        .map(|a| (a.t_ns, a.source.as_str()))
        .collect();
    assert_eq!(
        sources,
        [
            (1, "watchdog"),
            (2, "watchdog"),
            (3, "operator reset"),
            (4, "watchdog"),
            (5, "watchdog"),
            (6, "operator reset"),
        ]
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// What the encoder wrote on `/cpt/abort`, as JSON.
#[derive(Default)]
struct Aborts(Vec<serde_json::Value>);

impl EncoderOutput for Aborts {
    fn message(&mut self, topic: Topic, _log_time: u64, _publish_time: u64, json: &[u8]) {
        if topic == Topic::Abort {
            self.0.push(serde_json::from_slice(json).unwrap());
        }
    }

    fn failed(&mut self, why: String) {
        panic!("{why}");
    }
}

/// The previous latch is the run's: a live view's encoder restarted for
/// a new run does not take the new run's first unlatched message for a
/// reset of the old run's latch.
#[test]
fn a_new_run_starts_unlatched_for_the_abort_source() {
    let mut enc = Encoder::new(&LogMeta::default(), Aborts::default());
    enc.entry(&abort_msg(1, true, 0, 0));
    enc.restart(&LogMeta::default());
    enc.entry(&abort_msg(1, false, 0, 0));
    enc.entry(&abort_msg(2, true, 0, 0));
    enc.entry(&abort_msg(3, false, 1, 0));
    let sources: Vec<&str> = enc
        .out
        .0
        .iter()
        .map(|v| v["source"].as_str().unwrap())
        .collect();
    assert_eq!(
        sources,
        ["watchdog", "watchdog", "watchdog", "operator reset"]
    );
    // Every field of the schema's required list is there.
    let schema = schema(Topic::Abort);
    let required = schema["required"].as_array().unwrap();
    for v in &enc.out.0 {
        for r in required {
            assert!(v.get(r.as_str().unwrap()).is_some(), "{r} missing in {v}");
        }
    }
}

/// A mission that declares three sources: the status carries all three
/// (positions, times, regions, confidences, flags), `/cpt/status` and
/// `/cpt/declaration` log them in order with their indices, the scene
/// draws three labelled spheres, and the reader gives them back.
#[test]
fn three_declarations_reach_the_status_the_log_and_the_scene() {
    use cpt_planner::scripted::{CorridorPlume, ScriptedMission};
    let cfg_path = cpt_testkit::config_dir().join("mission.toml");
    let mut cfg = cpt_protocol::MissionConfig::load(&cfg_path).unwrap();
    cfg.declaration.max_sources = 3;
    cfg.declaration.at_time_s = None;
    // Three corridors 60 m and more apart across the south-east flow.
    let mut plume = CorridorPlume::new(V2::new(-100.0, 25.0), 135.0, 11);
    plume.gaps[0] = (60.0, 72.0);
    let mut mission = ScriptedMission::new(&cfg, Some(plume), V2::zeros());
    mission.more_plumes = vec![
        CorridorPlume::new(V2::new(-20.0, 30.0), 135.0, 12),
        CorridorPlume::new(V2::new(60.0, 20.0), 135.0, 13),
    ];
    let path = temp_path("three-declarations");
    let w = LogWriter::create(&path, &meta(), Overflow::Wait).unwrap();
    let mut status = StatusMsg::default();
    let mut statuses = Vec::new();
    for _ in 0..40_000 {
        let tick = mission.step();
        let t_ns = tick.t.0;
        push_events(&w, t_ns, &tick.output, &mission.planner);
        update_status(&mut status, &mission.planner, &tick.output);
        status.header.t_ns = t_ns;
        if status.n_declared as usize > statuses.len() {
            statuses.push(status);
            w.push(Entry::Status(status));
        }
        mission.planner.post_step();
        if mission.planner.declarations().len() == 3 {
            break;
        }
    }
    w.finish().unwrap();
    let decl = mission.planner.declarations();
    assert_eq!(decl.len(), 3, "the scripted mission declares three times");
    let last = statuses.last().unwrap();
    assert_eq!(last.n_declared, 3);
    // The first declaration keeps the v2 fields.
    assert!(last.declared);
    assert_eq!(
        (last.declared_x_m, last.declared_y_m),
        (decl[0].at.x, decl[0].at.y)
    );
    for (i, d) in decl.iter().enumerate() {
        let s = last.declaration(i).unwrap();
        assert_eq!(s.index as usize, i);
        assert_eq!((s.x_m, s.y_m, s.t_ns), (d.at.x, d.at.y, d.t.0));
        assert_eq!((s.region_m2, s.confidence), (d.region_m2, d.confidence));
        assert_eq!(s.low_confidence, d.low_confidence);
    }
    assert!(decl[0].t < decl[1].t && decl[1].t < decl[2].t);

    let bytes = std::fs::read(&path).unwrap();
    let mut status_json = Vec::new();
    let mut declarations = Vec::new();
    let mut declared_ids = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/cpt/status" => status_json.push(v),
            "/cpt/declaration" => declarations.push(v),
            "/cpt/scene" => {
                for e in v["entities"].as_array().unwrap() {
                    if e["id"].as_str().unwrap().starts_with("declared_source") {
                        declared_ids.push((
                            e["id"].as_str().unwrap().to_string(),
                            e["metadata"][0]["value"].as_str().unwrap().to_string(),
                            e["texts"][0]["text"].as_str().unwrap().to_string(),
                        ));
                    }
                }
            }
            _ => {}
        }
    }
    let listed = status_json.last().unwrap()["declarations"]
        .as_array()
        .unwrap();
    assert_eq!(listed.len(), 3);
    for (i, (j, d)) in listed.iter().zip(decl).enumerate() {
        assert_eq!(j["index"], i);
        assert_eq!(j["x_m"].as_f64().unwrap(), d.at.x);
        assert_eq!(j["t_ns"].as_u64().unwrap(), d.t.0);
        assert_eq!(j["confidence"].as_f64().unwrap(), d.confidence);
    }
    // Each status lists the declarations made so far.
    let counts: Vec<usize> = status_json
        .iter()
        .map(|s| s["declarations"].as_array().unwrap().len())
        .collect();
    assert_eq!(counts, [1, 2, 3]);
    let indices: Vec<u64> = declarations
        .iter()
        .map(|d| d["index"].as_u64().unwrap())
        .collect();
    assert_eq!(indices, [0, 1, 2]);
    assert_eq!(
        declared_ids,
        [
            ("declared_source".into(), "0".into(), "declared 1".into()),
            ("declared_source_1".into(), "1".into(), "declared 2".into()),
            ("declared_source_2".into(), "2".into(), "declared 3".into()),
        ]
    );
    let log = read(&path).unwrap();
    assert_eq!(log.declarations.len(), 3);
    assert_eq!(log.declaration, Some(log.declarations[0]), "the first");
    for (r, d) in log.declarations.iter().zip(decl) {
        assert_eq!((r.x_m, r.y_m, r.t_ns), (d.at.x, d.at.y, d.t.0));
        assert_eq!(r.confidence, Some(d.confidence));
    }
    assert_eq!(
        log.declarations.iter().map(|d| d.index).collect::<Vec<_>>(),
        [Some(0), Some(1), Some(2)]
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}
