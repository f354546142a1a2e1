//! Outside tools on a running stack: `cpt ipc-config` writes the domain's
//! iceoryx2.toml, and the shipped Python client (scripts/cpt_status.py, on
//! PyPI's iceoryx2 0.10.0) reads cpt/status with ctypes definitions that
//! must match the Rust wire types field for field.

use std::mem::{align_of, offset_of, size_of};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use cpt_protocol::codes::Behavior;
use cpt_protocol::wire::StatusMsg;
use cpt_runtime::ipc::{default_ipc_root, Domain, DomainKind};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn script() -> String {
    root().join("scripts/cpt_status.py").display().to_string()
}

#[test]
fn the_python_status_definitions_match_the_rust_wire_type() {
    let o = Command::new("python3")
        .arg(script())
        .arg("--layout")
        .output()
        .expect("python3");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let l: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = &l["StatusMsg"];
    // SAFETY: type_name only returns the derive's string.
    let name = unsafe { <StatusMsg as iceoryx2::prelude::ZeroCopySend>::type_name() };
    assert_eq!(s["type_name"], name);
    assert_eq!(s["size"], size_of::<StatusMsg>());
    assert_eq!(s["align"], align_of::<StatusMsg>());
    let rust = [
        ("header", offset_of!(StatusMsg, header)),
        ("behavior", offset_of!(StatusMsg, behavior)),
        ("cage_active", offset_of!(StatusMsg, cage_active)),
        ("outside_m", offset_of!(StatusMsg, outside_m)),
        ("detections", offset_of!(StatusMsg, detections)),
        (
            "declaration_points",
            offset_of!(StatusMsg, declaration_points),
        ),
        ("list_len", offset_of!(StatusMsg, list_len)),
        ("list_head", offset_of!(StatusMsg, list_head)),
        ("declared", offset_of!(StatusMsg, declared)),
        ("declared_x_m", offset_of!(StatusMsg, declared_x_m)),
        ("declared_y_m", offset_of!(StatusMsg, declared_y_m)),
        ("faults", offset_of!(StatusMsg, faults)),
        ("track_outs", offset_of!(StatusMsg, track_outs)),
        ("reacquires", offset_of!(StatusMsg, reacquires)),
        ("find_entries", offset_of!(StatusMsg, find_entries)),
        ("cage_overrides", offset_of!(StatusMsg, cage_overrides)),
        (
            "declared_low_confidence",
            offset_of!(StatusMsg, declared_low_confidence),
        ),
        ("map_valid", offset_of!(StatusMsg, map_valid)),
        ("map_mean_x_m", offset_of!(StatusMsg, map_mean_x_m)),
        ("map_mean_y_m", offset_of!(StatusMsg, map_mean_y_m)),
        ("map_peak_x_m", offset_of!(StatusMsg, map_peak_x_m)),
        ("map_peak_y_m", offset_of!(StatusMsg, map_peak_y_m)),
        ("map_region_m2", offset_of!(StatusMsg, map_region_m2)),
        ("map_detections", offset_of!(StatusMsg, map_detections)),
    ];
    let fields = s["fields"].as_object().unwrap();
    assert_eq!(fields.len(), rust.len(), "{fields:?}");
    for (f, off) in rust {
        assert_eq!(fields[f], off, "StatusMsg.{f}");
    }
    let names: Vec<&str> = Behavior::ALL.iter().map(|b| b.name()).collect();
    assert_eq!(l["behaviors"], serde_json::json!(names));
}

/// A Python with PyPI's iceoryx2 0.10.0 (`CPT_IOX2_PYTHON`, which
/// `.ci/run` sets, or as `python_with` finds it).
fn iox2_python() -> String {
    cpt_testkit::python_with(
        "iceoryx2",
        "iceoryx2==0.10.0",
        "CPT_IOX2_PYTHON",
        "iox2-venv",
    )
}

#[test]
fn the_python_client_reads_a_running_stacks_status() {
    let python = iox2_python();
    let name = format!("py{}", std::process::id() % 100_000);
    let (domain, out, mut run) = start_stack(&name);
    let cfg = out.with_extension("iox2.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["ipc-config", "--domain", &name, "--out"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let client = Command::new(&python)
        .arg(script())
        .arg("--config")
        .arg(&cfg)
        .args(["--count", "30", "--timeout", "60"])
        .output()
        .unwrap();
    stop_stack(&mut run);
    let said = String::from_utf8_lossy(&client.stdout);
    assert!(
        client.status.success(),
        "{said}\n{}",
        String::from_utf8_lossy(&client.stderr)
    );
    let lines: Vec<&str> = said.lines().collect();
    assert_eq!(lines.len(), 30, "{said}");
    // Mission time moves forward and the behaviors are the planner's.
    let t = |l: &str| -> f64 { l.split_whitespace().nth(1).unwrap().parse().unwrap() };
    assert!(lines.windows(2).all(|w| t(w[0]) <= t(w[1])), "{said}");
    assert!(
        lines
            .iter()
            .all(|l| Behavior::ALL.iter().any(|b| l.contains(b.name()))),
        "{said}"
    );
    let _ = std::fs::remove_file(&cfg);
    let _ = std::fs::remove_dir_all(&out);
    domain.purge();
    assert!(domain.leftovers().is_empty(), "{:?}", domain.leftovers());
}

/// `cpt run --speed 30` in the background, once its domain exists.
fn start_stack(name: &str) -> (Domain, std::path::PathBuf, std::process::Child) {
    let domain = Domain::new(name, DomainKind::Sim, &default_ipc_root()).unwrap();
    domain.purge();
    let out = std::env::temp_dir().join(format!("cpt-{name}"));
    let run = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["run", "--speed", "30", "--domain", name, "--out"])
        .arg(&out)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The salt exists once the first daemon made the domain.
    let start = Instant::now();
    while !domain.salt_path().exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the stack made no domain"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    (domain, out, run)
}

/// Ctrl-C for cpt run: it stops the stack and cleans up.
fn stop_stack(run: &mut std::process::Child) {
    // SAFETY: kill(2) on our child.
    unsafe {
        libc::kill(run.id() as libc::pid_t, libc::SIGINT);
    }
    let _ = run.wait();
}

/// `cpt top` on a running stack prints a table a second for every
/// process it hears from, the executive's reaction among them, and ends
/// by itself after `--seconds` (10: the stack is still coming up when it
/// starts, once the first daemon made the domain). (It indexed its table by the four
/// processes of the simulated stack and panicked on the fifth,
/// cpt-frontseat, at its first table.)
#[test]
fn cpt_top_prints_every_process_of_a_running_stack() {
    let name = format!("top{}", std::process::id() % 100_000);
    let (domain, out, mut run) = start_stack(&name);
    let top = Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(["top", "--domain", &name, "--seconds", "10"])
        .output()
        .unwrap();
    stop_stack(&mut run);
    let said = String::from_utf8_lossy(&top.stdout);
    assert!(
        top.status.success(),
        "{said}\n{}",
        String::from_utf8_lossy(&top.stderr)
    );
    let tables = said.matches("\ndomain ").count();
    assert!(tables >= 2, "{tables} tables: {said}");
    for p in ["cpt-sim", "cpt-sensors", "cpt-executive", "cpt-watchdog"] {
        assert!(
            said.lines()
                .any(|l| l.starts_with(p) && !l.contains("not heard from")),
            "no statistics from {p}: {said}"
        );
    }
    assert!(said.contains("reaction p50"), "{said}");
    assert!(said.contains("cpt-frontseat"), "{said}");
    let _ = std::fs::remove_dir_all(&out);
    domain.purge();
    assert!(domain.leftovers().is_empty(), "{:?}", domain.leftovers());
}

/// `cpt view` on a running stack serves the mission log's live channels
/// over the Foxglove WebSocket protocol: a client that speaks it as the
/// Foxglove app does (subprotocol `foxglove.sdk.v1`, `advertise`,
/// `subscribe`, binary message frames) receives every one of them, with
/// the log's schemas, dated log times and the stack's data.
#[test]
fn cpt_view_serves_the_stacks_channels_over_the_foxglove_websocket() {
    use std::io::BufRead;
    use tungstenite::client::IntoClientRequest;
    use tungstenite::stream::MaybeTlsStream;
    use tungstenite::Message;

    let name = format!("vw{}", std::process::id() % 100_000);
    let (domain, out, mut run) = start_stack(&name);
    let mut view = Reaped(
        Command::new(env!("CARGO_BIN_EXE_cpt"))
            .args(["view", "--domain", &name, "--port", "0", "--seconds", "120"])
            .current_dir(root())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut lines = std::io::BufReader::new(view.0.stdout.take().unwrap()).lines();
    let first = lines.next().expect("a first line").unwrap();
    let url = first
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .unwrap_or_else(|| panic!("no ws:// address in {first:?}"))
        .to_string();

    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, resp) = tungstenite::connect(req).expect("connect to cpt view");
    assert_eq!(resp.headers()["Sec-WebSocket-Protocol"], "foxglove.sdk.v1");
    if let MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }

    let wanted = [
        "/cpt/sample",
        "/cpt/command",
        "/cpt/status",
        "/cpt/loop_stats",
        "/cpt/location",
        "/cpt/pose",
        "/cpt/map",
        "/cpt/scene",
    ];
    let mut topics: std::collections::HashMap<u64, String> = Default::default();
    let mut got: std::collections::HashMap<String, Vec<(u64, serde_json::Value)>> =
        Default::default();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(90)
        && !wanted
            .iter()
            .all(|t| got.get(*t).is_some_and(|v| v.len() >= 3))
    {
        let msg = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(e) => panic!("reading from cpt view: {e}"),
        };
        match msg {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    let mut subs = Vec::new();
                    for c in v["channels"].as_array().unwrap() {
                        let id = c["id"].as_u64().unwrap();
                        let topic = c["topic"].as_str().unwrap().to_string();
                        let t = cpt_missionlog::Topic::from_name(&topic)
                            .unwrap_or_else(|| panic!("unknown channel {topic}"));
                        // The log's schema, name and encoding.
                        assert_eq!(c["encoding"], "json", "{topic}");
                        assert_eq!(c["schemaName"], t.schema_name(), "{topic}");
                        assert_eq!(c["schemaEncoding"], "jsonschema", "{topic}");
                        let schema: serde_json::Value =
                            serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
                        assert_eq!(schema, cpt_missionlog::schema(t), "{topic}");
                        subs.push(serde_json::json!({"id": id, "channelId": id}));
                        topics.insert(id, topic);
                    }
                    let s = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                    ws.send(Message::Text(s.to_string().into())).unwrap();
                }
            }
            Message::Binary(b) => {
                // opcode 1, subscription id (u32 LE), log time (u64 LE),
                // payload.
                assert_eq!(b[0], 1, "a message data frame");
                let sub = u64::from(u32::from_le_bytes(b[1..5].try_into().unwrap()));
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                let v: serde_json::Value = serde_json::from_slice(&b[13..]).unwrap();
                let topic = topics[&sub].clone();
                got.entry(topic).or_default().push((t, v));
            }
            _ => {}
        }
    }
    let _ = ws.close(None);
    // SAFETY: kill(2) on our child.
    unsafe {
        libc::kill(view.0.id() as libc::pid_t, libc::SIGINT);
    }
    let status = view.0.wait().unwrap();
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    stop_stack(&mut run);
    let counts: Vec<(String, usize)> = got.iter().map(|(k, v)| (k.clone(), v.len())).collect();
    for t in wanted {
        assert!(
            got.get(t).is_some_and(|v| v.len() >= 3),
            "{t}: received {counts:?}"
        );
    }
    let mut advertised: Vec<&str> = topics.values().map(String::as_str).collect();
    advertised.sort();
    let mut live: Vec<&str> = cpt_view::LIVE_TOPICS.iter().map(|t| t.name()).collect();
    live.sort();
    assert_eq!(advertised, live);

    // Dated: log times within a day of now, not 1970.
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    for (topic, msgs) in &got {
        for (t, _) in msgs {
            assert!(
                now.abs_diff(*t) < 86_400_000_000_000,
                "{topic}: log time {t}"
            );
        }
    }
    // The stack's data: samples in mission-time order, positions on the
    // mission's map, the OpArea in the scene, a map grid of whole rows.
    let ts: Vec<u64> = got["/cpt/sample"]
        .iter()
        .map(|(_, v)| v["sample"]["t_ns"].as_u64().unwrap())
        .collect();
    assert!(ts.windows(2).all(|w| w[0] <= w[1]), "{ts:?}");
    let mission = cpt_protocol::MissionConfig::load(&root().join("config/mission.toml")).unwrap();
    for (_, v) in &got["/cpt/location"] {
        let lat = v["latitude"].as_f64().unwrap();
        assert!((lat - mission.origin.lat_deg).abs() < 0.05, "{v}");
    }
    assert!(
        got["/cpt/scene"].iter().any(|(_, v)| v["entities"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["id"] == "oparea")),
        "no OpArea in the scene"
    );
    for (_, v) in &got["/cpt/map"] {
        use base64::Engine;
        let data = base64::engine::general_purpose::STANDARD
            .decode(v["data"].as_str().unwrap())
            .unwrap();
        let stride = v["row_stride"].as_u64().unwrap() as usize;
        assert!(!data.is_empty() && data.len() % stride == 0, "{v}");
    }
    assert!(status.success(), "cpt view: {status:?}");
    assert!(
        rest.iter()
            .any(|l| l.contains("stopped") && l.contains("/cpt/pose")),
        "{rest:?}"
    );
    let _ = std::fs::remove_dir_all(&out);
    domain.purge();
    assert!(domain.leftovers().is_empty(), "{:?}", domain.leftovers());
}

/// A child killed and reaped when the test ends, also by a panic.
struct Reaped(std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
