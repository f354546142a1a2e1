//! `cpt export geojson`: a real mission log (`cpt sim` on the default
//! scenario) exported and read back by an independent GeoJSON reader,
//! PyPI's `geojson` and `shapely` (scripts/geojson_check.py), as QGIS
//! would; and the errors of logs that cannot be exported.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cpt_protocol::geo::LatLon;
use cpt_protocol::MissionConfig;
use serde_json::Value;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn cpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cpt"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run cpt")
}

fn said(o: &Output) -> String {
    let s = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!s.contains("panicked"), "{s}");
    s
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpt-export-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A Python with PyPI's geojson and shapely (`CPT_GEO_PYTHON`, which
/// `.ci/run` sets, or as `python_with` finds or makes it).
fn geo_python() -> String {
    cpt_testkit::python_with(
        "geojson, shapely",
        "geojson>=3,<4 shapely>=2,<3",
        "CPT_GEO_PYTHON",
        "geo-venv",
    )
}

fn lat_lon(c: &Value) -> LatLon {
    let a = c.as_array().expect("a position");
    assert_eq!(a.len(), 2, "longitude, latitude only: {c}");
    LatLon {
        lon_deg: a[0].as_f64().unwrap(),
        lat_deg: a[1].as_f64().unwrap(),
    }
}

/// `cpt sim` of `scenario` into a fresh directory named `name`, its log
/// exported (`mission.geojson`) and read by scripts/geojson_check.py:
/// the directory and what geojson and shapely saw.
fn sim_and_export(name: &str, scenario: &str) -> (PathBuf, Value) {
    let python = geo_python();
    let out = out_dir(name);
    let o = cpt(&[
        "sim",
        "--scenario",
        scenario,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", said(&o));
    let log = out.join("mission.mcap");
    let file = out.join("mission.geojson");
    let o = cpt(&[
        "export",
        "geojson",
        log.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", said(&o));
    let o = Command::new(&python)
        .arg(root().join("scripts/geojson_check.py"))
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", said(&o));
    (out, serde_json::from_slice(&o.stdout).unwrap())
}

/// The default mission's log, exported and read by geojson and shapely:
/// valid, every polygon valid, closed and counter-clockwise; the OpArea's
/// corners those of the mission file; the declared source near the
/// scenario's true source and inside its 95 % region, whose area is the
/// map's; the track and the detections where the log has them.
#[test]
fn a_sim_logs_geojson_reads_back_in_geojson_and_shapely_with_the_missions_geometry() {
    let (out, r) = sim_and_export("sim", "config/scenarios/default.toml");
    let log = out.join("mission.mcap");
    assert_eq!(r["type"], "FeatureCollection");
    assert_eq!(r["geojson_type"], "FeatureCollection");
    assert_eq!(r["valid"], true, "{}", r["errors"]);
    let features = r["features"].as_array().unwrap();
    for f in features {
        assert_eq!(
            f["shapely_valid"], true,
            "{}: {}",
            f["kind"], f["why_invalid"]
        );
        if f.get("rings_closed").is_some() {
            assert_eq!(f["rings_closed"], true, "{}", f["kind"]);
            assert_eq!(f["orientation_ok"], true, "{}", f["kind"]);
        }
        assert_eq!(
            f["properties"]["mission"], "san-clemente-paper-like",
            "{}",
            f["kind"]
        );
    }
    let of =
        |kind: &str| -> Vec<&Value> { features.iter().filter(|f| f["kind"] == kind).collect() };

    // Back to the local frame of the mission file itself (not the log's).
    let mission = MissionConfig::load(&root().join("config/mission.toml")).unwrap();
    let frame = mission.frame();
    let local = |c: &Value| frame.to_local(lat_lon(c));

    let oparea = of("oparea");
    assert_eq!(oparea.len(), 1);
    assert_eq!(oparea[0]["geometry"], "Polygon");
    let ring = oparea[0]["coordinates"][0].as_array().unwrap();
    assert_eq!(ring.len(), 5, "four corners and the first again");
    assert_eq!(ring[0], ring[4]);
    let a = &mission.oparea;
    let corners = [
        (a.x_min_m, a.y_min_m),
        (a.x_max_m, a.y_min_m),
        (a.x_max_m, a.y_max_m),
        (a.x_min_m, a.y_max_m),
    ];
    for (c, (x, y)) in ring.iter().zip(corners) {
        let (lx, ly) = local(c);
        // 1e-7 degrees of rounding: about a centimetre.
        assert!(
            (lx - x).abs() < 0.05 && (ly - y).abs() < 0.05,
            "corner {c}: ({lx}, {ly}) m, mission ({x}, {y}) m"
        );
    }
    let area = oparea[0]["area_m2"].as_f64().unwrap();
    let want = (a.x_max_m - a.x_min_m) * (a.y_max_m - a.y_min_m);
    assert!(
        (area / want - 1.0).abs() < 0.01,
        "OpArea {area} m2, mission {want} m2"
    );

    for (kind, p) in [("start", mission.start), ("home", mission.home)] {
        let f = of(kind);
        assert_eq!(f.len(), 1, "{kind}");
        let (x, y) = local(&f[0]["coordinates"]);
        assert!(
            (x - p.x_m).abs() < 0.05 && (y - p.y_m).abs() < 0.05,
            "{kind}: ({x}, {y})"
        );
    }

    // The track: a thinned LineString over the samples, inside the cage.
    let read = cpt_missionlog::read(&log).unwrap();
    let track = of("track");
    assert_eq!(track.len(), 1);
    assert_eq!(track[0]["geometry"], "LineString");
    let vertices = track[0]["coordinates"].as_array().unwrap();
    assert!(
        vertices.len() >= 100 && vertices.len() * 3 < read.samples.len(),
        "{} vertices of {} samples",
        vertices.len(),
        read.samples.len()
    );
    for c in vertices {
        let (x, y) = local(c);
        assert!(
            a.distance_outside_m(x, y) <= mission.cage.abort_outside_m,
            "({x}, {y})"
        );
    }

    // Every detection, with its time and concentration.
    let detections = of("detection");
    assert_eq!(detections.len(), read.detections.len());
    assert!(!detections.is_empty());
    for (f, d) in detections.iter().zip(&read.detections) {
        let p = &f["properties"];
        assert_eq!(p["concentration"].as_f64(), Some(d.concentration));
        assert!((p["t_s"].as_f64().unwrap() - d.t_ns as f64 * 1e-9).abs() < 1e-9);
        assert!(d.concentration >= mission.detection.threshold);
        assert_eq!(p["units"]["t_s"], "s (mission time)");
    }

    // The declared source near the true one, inside its 95 % region.
    let scenario =
        cpt_simulator::Scenario::load(&root().join("config/scenarios/default.toml")).unwrap();
    let declared = of("declared_source");
    assert_eq!(declared.len(), 1);
    let (dx, dy) = local(&declared[0]["coordinates"]);
    let miss = (dx - scenario.plume.source_x_m).hypot(dy - scenario.plume.source_y_m);
    assert!(miss < 10.0, "declared {miss:.1} m from the source");
    assert_eq!(declared[0]["properties"]["region"], "declared_region");
    let truth = of("true_source");
    assert_eq!(truth.len(), 1);
    let (tx, ty) = local(&truth[0]["coordinates"]);
    assert!(
        (tx - scenario.plume.source_x_m).abs() < 0.05
            && (ty - scenario.plume.source_y_m).abs() < 0.05
    );
    let region = of("declared_region");
    assert_eq!(region.len(), 1);
    assert_eq!(region[0]["geometry"], "MultiPolygon");
    assert_eq!(region[0]["contains_declared"], true);
    let p = &region[0]["properties"];
    let cells_m2 = p["area_m2"].as_f64().unwrap();
    assert_eq!(
        Some(cells_m2),
        p["map_region_m2"].as_f64(),
        "the region is the map's: {p}"
    );
    let shapely_m2 = region[0]["area_m2"].as_f64().unwrap();
    assert!(
        (shapely_m2 / cells_m2 - 1.0).abs() < 0.02,
        "shapely {shapely_m2} m2, cells {cells_m2} m2"
    );
    // A declaration by the rule: at most the wide region it allows.
    let m = mission.map.unwrap();
    let most = m.wide_region_m2.unwrap_or(m.declare_region_m2);
    assert!(cells_m2 <= most, "{cells_m2} m2 > {most} m2");

    // A log whose samples do not replay to its declaration (one position
    // moved by a metre before the declaration): the declared point is
    // still exported, its region left out with the reason, not guessed.
    let mut tampered = read.clone();
    let d = tampered.declaration.unwrap();
    let k = tampered
        .samples
        .iter()
        .rposition(|s| s.sample.t_ns < d.t_ns / 2 && s.sample.position_m.valid)
        .unwrap();
    tampered.samples[k].sample.position_m.x += 1.0;
    tampered.samples[k + 1..]
        .iter_mut()
        .for_each(|s| s.sample.position_m.x += 1.0);
    let v = cpt_mission::geojson::feature_collection(&tampered).unwrap();
    let kinds: Vec<&str> = v["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["properties"]["kind"].as_str().unwrap())
        .collect();
    assert!(
        kinds.contains(&"declared_source") && !kinds.contains(&"declared_region"),
        "{kinds:?}"
    );
    let f = v["features"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["properties"]["kind"] == "declared_source")
        .unwrap();
    let why = f["properties"]["region"].as_str().unwrap();
    assert!(
        why.starts_with("none: ") && why.contains("does not replay"),
        "{why}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Logs that cannot be exported: an error naming the file and what is
/// wrong, exit 2, nothing written.
#[test]
fn an_unreadable_or_foreign_log_is_refused_naming_the_file() {
    let out = out_dir("bad");
    std::fs::create_dir_all(&out).unwrap();
    let missing = out.join("nope.mcap");
    let text = out.join("notes.mcap");
    std::fs::write(&text, "not a log\n").unwrap();
    let written = out.join("x.geojson");
    for (log, why) in [(&missing, "cannot read"), (&text, "not a cpt mission log")] {
        let o = cpt(&[
            "export",
            "geojson",
            log.to_str().unwrap(),
            "--out",
            written.to_str().unwrap(),
        ]);
        let s = said(&o);
        assert_eq!(o.status.code(), Some(2), "{s}");
        assert!(
            s.contains(&log.display().to_string()) && s.contains(why),
            "{s}"
        );
        assert!(!written.exists());
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// A mission in two sources' water (config/scenarios/two_sources.toml,
/// the shipped mission looking for up to three): it declares both, each
/// near a true source of its own; summary.json lists both, a likelihood
/// figure per declaration is written, and the export carries each
/// declaration with its index, confidence and its own 95 % region (the
/// map as it stood at that declaration, containing it), and both true
/// sources.
#[test]
fn a_two_source_mission_declares_both_and_exports_each_with_its_own_region() {
    let (out, r) = sim_and_export("two", "config/scenarios/two_sources.toml");
    let scenario =
        cpt_simulator::Scenario::load(&root().join("config/scenarios/two_sources.toml")).unwrap();
    let truth: Vec<(f64, f64)> = scenario.plume.sources().map(|s| (s.x_m, s.y_m)).collect();
    assert_eq!(truth.len(), 2);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let declared = summary["declarations"].as_array().unwrap();
    assert_eq!(declared.len(), 2, "{}", summary["declarations"]);
    let mut matched: Vec<u64> = declared
        .iter()
        .map(|d| {
            assert!(d["error_m"].as_f64().unwrap() < 10.0, "{d}");
            d["nearest_source"].as_u64().unwrap()
        })
        .collect();
    matched.sort_unstable();
    assert_eq!(
        matched,
        vec![1, 2],
        "each declaration near a source of its own"
    );
    for f in ["trajectory.png", "likelihood.png", "likelihood-2.png"] {
        assert!(out.join(f).is_file(), "{f} not written");
    }

    assert_eq!(r["valid"], true, "{}", r["errors"]);
    let features = r["features"].as_array().unwrap();
    let of =
        |kind: &str| -> Vec<&Value> { features.iter().filter(|f| f["kind"] == kind).collect() };
    let sources = of("declared_source");
    let regions = of("declared_region");
    assert_eq!((sources.len(), regions.len()), (2, 2));
    for (k, (s, g)) in sources.iter().zip(&regions).enumerate() {
        let (p, q) = (&s["properties"], &g["properties"]);
        assert_eq!(p["index"].as_u64(), Some(k as u64));
        assert_eq!(q["index"].as_u64(), Some(k as u64));
        assert_eq!(p["region"], "declared_region", "{p}");
        let c = p["confidence"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c), "{p}");
        assert_eq!(g["contains_declared"], true, "declaration {k}");
        assert_eq!(
            q["area_m2"].as_f64(),
            q["map_region_m2"].as_f64(),
            "the region is the map's: {q}"
        );
        assert_eq!(p["t_s"], declared[k]["time_s"]);
    }
    assert_ne!(regions[0]["coordinates"], regions[1]["coordinates"]);
    assert_eq!(of("true_source").len(), 2);
    let _ = std::fs::remove_dir_all(&out);
}
