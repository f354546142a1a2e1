//! `cpt export geojson`: a mission log as an RFC 7946 GeoJSON
//! FeatureCollection, for QGIS and other GIS tools.
//!
//! Contract:
//! - Coordinates are WGS-84 longitude, latitude (in that order), degrees
//!   rounded to 1e-7 (about 1 cm), converted from the local frame by
//!   [`cpt_protocol::geo::LocalFrame`] at the log's own mission origin.
//!   No altitude is written.
//! - Features, each with `properties.kind`, `properties.mission` (the
//!   mission's name) and the units of its numbers in `properties.units`:
//!   `oparea` (Polygon, the closed rectangle, counter-clockwise), `start`
//!   and `home` (Points), `track` (LineString of the navigated positions,
//!   thinned to one vertex per [`TRACK_SPACING_M`] or more, at most
//!   [`MAX_TRACK_POINTS`]; absent with fewer than two valid positions),
//!   `detection` (a Point each, with mission time and concentration),
//!   `declared_source` (a Point per declaration, with its `index`, 0 the
//!   first, its mission time, `confidence` and `region_m2` as logged) and
//!   `declared_region` (MultiPolygon, that declaration's 95 % region when
//!   the mission has a map, with the same `index`), `true_source`
//!   (simulated missions: the scenario's source, for comparison).
//! - The 95 % region is not logged cell by cell: it is the planner's own
//!   region at each declaration, rebuilt by feeding the logged samples to
//!   a planner built from the embedded mission (replay is bit-identical,
//!   see `cpt replay`), the map as it stood on the step of that
//!   declaration. The rebuilt planner must make each logged declaration
//!   bit for bit; from one it does not (a log that dropped samples,
//!   another planner version) on, the regions are left out and each
//!   `declared_source` says why in `properties.region`. Its polygons are the outline of the
//!   region's map cells: outer rings counter-clockwise, holes clockwise,
//!   rings that touch only at a corner kept apart (valid simple rings).
//! - Nothing here panics on a log's contents: non-finite positions are
//!   skipped (the track's properties say how many valid positions it was
//!   drawn from, of how many samples).

use std::collections::BTreeMap;

use cpt_missionlog::reader::LogReadError;
use cpt_missionlog::MissionLog;
use cpt_planner::map::{MapEstimate, MapSnapshot};
use cpt_planner::{Observation, Planner};
use cpt_protocol::geo::LocalFrame;
use cpt_protocol::{MissionConfig, Nanos};
use serde_json::{json, Value};

use crate::outcome::MapAtEstimate;

/// The track keeps a vertex no closer than this to the last one kept.
pub const TRACK_SPACING_M: f64 = 2.0;
/// Most vertices of the track (a longer mission gets a wider spacing).
pub const MAX_TRACK_POINTS: usize = 10_000;
/// Decimal places of the coordinates' degrees (1e-7 deg is about 1 cm).
const DEGREE_DECIMALS: i32 = 7;

/// Why a log could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Log(#[from] LogReadError),
    #[error("{path}: the embedded mission's {field} = {value} is not a finite position (expected metres in the local frame)")]
    Position {
        path: String,
        field: &'static str,
        value: String,
    },
}

fn round_deg(v: f64) -> f64 {
    let k = 10f64.powi(DEGREE_DECIMALS);
    (v * k).round() / k
}

/// [lon, lat] of a local point.
fn lon_lat(frame: &LocalFrame, x_m: f64, y_m: f64) -> Value {
    let g = frame.to_geodetic(x_m, y_m);
    json!([round_deg(g.lon_deg), round_deg(g.lat_deg)])
}

fn finite(x: f64, y: f64) -> bool {
    x.is_finite() && y.is_finite()
}

fn feature(geometry: Value, properties: Value) -> Value {
    json!({"type": "Feature", "geometry": geometry, "properties": properties})
}

/// Navigated positions thinned: the first, then each at least `spacing`
/// from the last kept, and the last.
fn thin(points: &[(f64, f64, u64)], spacing: f64) -> Vec<(f64, f64, u64)> {
    let mut out: Vec<(f64, f64, u64)> = Vec::new();
    for &p in points {
        match out.last() {
            Some(&(x, y, _)) if (p.0 - x).hypot(p.1 - y) < spacing => {}
            _ => out.push(p),
        }
    }
    if let (Some(&last), Some(&kept)) = (points.last(), out.last()) {
        if last != kept {
            out.push(last);
        }
    }
    out
}

/// The track's points and the spacing used: [`TRACK_SPACING_M`], wider
/// when that would keep more than [`MAX_TRACK_POINTS`].
pub fn thin_track(points: &[(f64, f64, u64)]) -> (Vec<(f64, f64, u64)>, f64) {
    let mut spacing = TRACK_SPACING_M;
    loop {
        let t = thin(points, spacing);
        if t.len() <= MAX_TRACK_POINTS {
            return (t, spacing);
        }
        spacing *= 1.5;
    }
}

/// A grid's cells as polygon rings, in cell-corner coordinates (i, j):
/// outer rings counter-clockwise, holes clockwise, each closed (first
/// vertex repeated), collinear vertices dropped. The boundary is walked
/// with the region on the left, turning left at a corner where two cells
/// touch diagonally (so cells meeting only at a corner are apart), and a
/// walk that passes a corner twice is split there, so no ring touches
/// itself (a hole may touch its shell at a corner, as OGC allows).
pub fn cell_rings(
    nx: usize,
    ny: usize,
    inside: &dyn Fn(usize, usize) -> bool,
) -> Vec<Vec<(i64, i64)>> {
    // Directions, counter-clockwise: +x, +y, -x, -y.
    const STEP: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];
    let cell = |i: i64, j: i64| {
        i >= 0 && j >= 0 && (i as usize) < nx && (j as usize) < ny && inside(i as usize, j as usize)
    };
    // Boundary edges by their start corner: (direction) for each edge
    // with the region on its left.
    let mut edges: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for j in 0..ny as i64 {
        for i in 0..nx as i64 {
            if !cell(i, j) {
                continue;
            }
            // Bottom, right, top, left sides, walked counter-clockwise.
            let sides = [
                ((i, j), 0, (i, j - 1)),
                ((i + 1, j), 1, (i + 1, j)),
                ((i + 1, j + 1), 2, (i, j + 1)),
                ((i, j + 1), 3, (i - 1, j)),
            ];
            for (start, dir, across) in sides {
                if !cell(across.0, across.1) {
                    edges.entry(start).or_default().push(dir);
                }
            }
        }
    }
    let mut rings = Vec::new();
    while let Some((&start, dirs)) = edges.iter().next() {
        let first = dirs[0];
        let mut ring = vec![start];
        let (mut at, mut dir) = (start, first);
        take(&mut edges, at, dir);
        loop {
            at = (at.0 + STEP[dir].0, at.1 + STEP[dir].1);
            // Left, straight, right: the first that exists (back to the
            // start, none is left).
            let Some(next) = [(dir + 1) % 4, dir, (dir + 3) % 4]
                .into_iter()
                .find(|d| edges.get(&at).is_some_and(|v| v.contains(d)))
            else {
                break;
            };
            if next != dir {
                ring.push(at);
            }
            take(&mut edges, at, next);
            dir = next;
        }
        // Drop the start if it lies inside a straight run.
        if ring.len() > 2 {
            let (a, b, c) = (ring[ring.len() - 1], ring[0], ring[1]);
            if (b.0 - a.0) * (c.1 - b.1) == (b.1 - a.1) * (c.0 - b.0) {
                ring.remove(0);
            }
        }
        split_at_repeats(ring, &mut rings);
    }
    rings
}

/// A walk that passes a corner twice (an empty cell's corner meeting the
/// region diagonally: a hole, or a bay, touching the outline there) as
/// rings that each pass it once, closed.
fn split_at_repeats(walk: Vec<(i64, i64)>, out: &mut Vec<Vec<(i64, i64)>>) {
    let mut stack: Vec<(i64, i64)> = Vec::with_capacity(walk.len());
    for v in walk {
        if let Some(k) = stack.iter().position(|&u| u == v) {
            let mut r = stack.split_off(k);
            r.push(v);
            out.push(r);
        }
        stack.push(v);
    }
    if stack.len() >= 3 {
        stack.push(stack[0]);
        out.push(stack);
    }
}

fn take(edges: &mut BTreeMap<(i64, i64), Vec<usize>>, at: (i64, i64), dir: usize) {
    if let Some(v) = edges.get_mut(&at) {
        v.retain(|d| *d != dir);
        if v.is_empty() {
            edges.remove(&at);
        }
    }
}

/// Twice the signed area of a closed ring (positive: counter-clockwise).
fn area2(r: &[(i64, i64)]) -> i64 {
    r.windows(2)
        .map(|w| w[0].0 * w[1].1 - w[1].0 * w[0].1)
        .sum()
}

/// Whether `p` (doubled coordinates) lies inside ring `r` (corner
/// coordinates): even-odd rule; `p` is never on an edge (it is a cell's
/// centre).
fn contains(r: &[(i64, i64)], p: (i64, i64)) -> bool {
    let mut inside = false;
    for w in r.windows(2) {
        let (a, b) = ((w[0].0 * 2, w[0].1 * 2), (w[1].0 * 2, w[1].1 * 2));
        if (a.1 > p.1) != (b.1 > p.1) {
            // x of the edge at p.1, compared without division.
            let lhs = (p.0 - a.0) * (b.1 - a.1);
            let rhs = (b.0 - a.0) * (p.1 - a.1);
            if (b.1 > a.1 && lhs < rhs) || (b.1 < a.1 && lhs > rhs) {
                inside = !inside;
            }
        }
    }
    inside
}

/// Outer rings with their holes: each hole goes to the smallest outer
/// ring that holds the centre of the cell on its inner side.
pub fn polygons(rings: Vec<Vec<(i64, i64)>>) -> Vec<Vec<Vec<(i64, i64)>>> {
    let (mut outer, holes): (Vec<_>, Vec<_>) = rings.into_iter().partition(|r| area2(r) > 0);
    outer.sort_by_key(|r| area2(r));
    let mut polys: Vec<Vec<Vec<(i64, i64)>>> = outer.into_iter().map(|r| vec![r]).collect();
    for h in holes {
        // The first edge, walked with the region on its left: the cell on
        // its right is inside the hole, so inside its shell, and its centre
        // is on no edge.
        let (a, b) = (h[0], h[1]);
        let (dx, dy) = ((b.0 - a.0).signum(), (b.1 - a.1).signum());
        // Centre of the cell right of the edge's first unit step, doubled.
        let p = (2 * a.0 + dx + dy, 2 * a.1 + dy - dx);
        if let Some(poly) = polys.iter_mut().find(|poly| contains(&poly[0], p)) {
            poly.push(h);
        }
    }
    polys
}

/// The region of the map at each logged declaration, in order, rebuilt
/// by replaying the logged samples once; each `Err` says why that
/// declaration has none (a replay that declares elsewhere, or not at all,
/// has none from there on).
fn regions_at_declarations(
    log: &MissionLog,
    mission: &MissionConfig,
) -> Vec<Result<(MapSnapshot, MapEstimate), String>> {
    let logged = &log.declarations;
    let mut out: Vec<Result<(MapSnapshot, MapEstimate), String>> = Vec::with_capacity(logged.len());
    let fail_rest = |out: &mut Vec<_>, why: String| {
        while out.len() < logged.len() {
            out.push(Err(why.clone()));
        }
    };
    if logged.is_empty() {
        return out;
    }
    if mission.map.is_none() {
        fail_rest(&mut out, "the mission has no [map]".into());
        return out;
    }
    let mut planner = match Planner::new(mission) {
        Ok(p) => p,
        Err(v) => {
            let why = format!(
                "the embedded mission builds no planner: {}",
                v.iter()
                    .map(|v| v.to_string())
                    .collect::<Vec<_>>()
                    .join("; ")
            );
            fail_rest(&mut out, why);
            return out;
        }
    };
    // The declaring step clears the map for the next source: each
    // declaration's region is the map as of the estimate it was made from.
    let mut map_at_estimate = MapAtEstimate::default();
    for s in &log.samples {
        planner.step(&Observation::from(&s.sample));
        // The declarations this step made (one at most, in practice).
        while out.len() < planner.declarations().len().min(logged.len()) {
            let k = out.len();
            let (at, d) = (planner.declarations()[k].at, &logged[k]);
            if at.x.to_bits() != d.x_m.to_bits() || at.y.to_bits() != d.y_m.to_bits() {
                let why = format!(
                    "the replayed planner declared ({}, {}) m, the log ({}, {}) m: the log does not replay",
                    at.x, at.y, d.x_m, d.y_m
                );
                fail_rest(&mut out, why);
                return out;
            }
            let region = map_at_estimate
                .take()
                .ok_or_else(|| "the map made no estimate before the declaration".to_string())
                .and_then(|m| {
                    m.estimate
                        .ok_or_else(|| "the map has no estimate at the declaration".to_string())
                        .map(|e| (m, e))
                });
            out.push(region);
        }
        if out.len() == logged.len() {
            return out;
        }
        planner.post_step();
        map_at_estimate.update(&planner);
    }
    fail_rest(
        &mut out,
        "the replayed planner did not declare: the log does not replay".into(),
    );
    out
}

/// The log as a GeoJSON FeatureCollection.
pub fn feature_collection(log: &MissionLog) -> Result<Value, ExportError> {
    let mission = log.mission()?;
    let path = log.path.display().to_string();
    let name = mission.mission.name.clone();
    let frame = mission.frame();
    let pt = |x: f64, y: f64| json!({"type": "Point", "coordinates": lon_lat(&frame, x, y)});
    let mut features = Vec::new();

    let a = &mission.oparea;
    let ring: Vec<Value> = [
        (a.x_min_m, a.y_min_m),
        (a.x_max_m, a.y_min_m),
        (a.x_max_m, a.y_max_m),
        (a.x_min_m, a.y_max_m),
        (a.x_min_m, a.y_min_m),
    ]
    .iter()
    .map(|&(x, y)| lon_lat(&frame, x, y))
    .collect();
    features.push(feature(
        json!({"type": "Polygon", "coordinates": [ring]}),
        json!({
            "kind": "oparea",
            "mission": name,
            "x_min_m": a.x_min_m, "x_max_m": a.x_max_m,
            "y_min_m": a.y_min_m, "y_max_m": a.y_max_m,
            "units": {"x_min_m": "m", "x_max_m": "m", "y_min_m": "m", "y_max_m": "m"},
        }),
    ));
    for (kind, p) in [("start", mission.start), ("home", mission.home)] {
        if !finite(p.x_m, p.y_m) {
            return Err(ExportError::Position {
                path,
                field: if kind == "start" { "start" } else { "home" },
                value: format!("({}, {})", p.x_m, p.y_m),
            });
        }
        features.push(feature(
            pt(p.x_m, p.y_m),
            json!({"kind": kind, "mission": name, "x_m": p.x_m, "y_m": p.y_m,
                   "units": {"x_m": "m", "y_m": "m"}}),
        ));
    }

    let valid: Vec<(f64, f64, u64)> = log
        .samples
        .iter()
        .map(|s| &s.sample)
        .filter(|s| s.position_m.valid && finite(s.position_m.x, s.position_m.y))
        .map(|s| (s.position_m.x, s.position_m.y, s.t_ns))
        .collect();
    let (track, spacing) = thin_track(&valid);
    if track.len() >= 2 {
        let coords: Vec<Value> = track
            .iter()
            .map(|&(x, y, _)| lon_lat(&frame, x, y))
            .collect();
        features.push(feature(
            json!({"type": "LineString", "coordinates": coords}),
            json!({
                "kind": "track",
                "mission": name,
                "samples": log.samples.len(),
                "valid_positions": valid.len(),
                "vertices": track.len(),
                "spacing_m": spacing,
                "start_s": Nanos(track[0].2).as_secs_f64(),
                "end_s": Nanos(track[track.len() - 1].2).as_secs_f64(),
                "units": {"spacing_m": "m", "start_s": "s (mission time)", "end_s": "s (mission time)"},
            }),
        ));
    }

    let threshold = mission.detection.threshold;
    for d in log.detections.iter().filter(|d| finite(d.x_m, d.y_m)) {
        features.push(feature(
            pt(d.x_m, d.y_m),
            json!({
                "kind": "detection",
                "mission": name,
                "t_s": Nanos(d.t_ns).as_secs_f64(),
                "concentration": if d.concentration.is_finite() { json!(d.concentration) } else { Value::Null },
                "threshold": threshold,
                "x_m": d.x_m, "y_m": d.y_m,
                "units": {"t_s": "s (mission time)", "concentration": "fluorometer units", "threshold": "fluorometer units", "x_m": "m", "y_m": "m"},
            }),
        ));
    }

    let regions = regions_at_declarations(log, &mission);
    for (k, (d, region)) in log.declarations.iter().zip(regions).enumerate() {
        if !finite(d.x_m, d.y_m) {
            continue;
        }
        // Older logs carry no index: their one declaration is the first.
        let index = d.index.map_or(k, usize::from);
        let mut props = json!({
            "kind": "declared_source",
            "mission": name,
            "index": index,
            "t_s": Nanos(d.t_ns).as_secs_f64(),
            "x_m": d.x_m, "y_m": d.y_m,
            "low_confidence": d.low_confidence,
            "units": {"t_s": "s (mission time)", "x_m": "m", "y_m": "m"},
        });
        if let Some(c) = d.confidence.filter(|c| c.is_finite()) {
            props["confidence"] = json!(c);
        }
        if let Some(r) = d.region_m2.filter(|r| r.is_finite()) {
            props["region_m2"] = json!(r);
            props["units"]["region_m2"] = json!("m^2");
        }
        let region = region.and_then(|(m, e)| {
            if m.in_region.contains(&true) {
                Ok((m, e))
            } else {
                Err("the map's region holds no cell".to_string())
            }
        });
        match &region {
            Ok(_) => props["region"] = json!("declared_region"),
            Err(why) => props["region"] = json!(format!("none: {why}")),
        }
        features.push(feature(pt(d.x_m, d.y_m), props));
        if let Ok((m, e)) = region {
            let rings = cell_rings(m.nx, m.ny, &|i, j| m.in_region[j * m.nx + i]);
            let cells = m.in_region.iter().filter(|c| **c).count();
            let corner = |(i, j): (i64, i64)| {
                lon_lat(
                    &frame,
                    m.origin.x + i as f64 * m.cell_m,
                    m.origin.y + j as f64 * m.cell_m,
                )
            };
            let coords: Vec<Value> = polygons(rings)
                .into_iter()
                .map(|poly| {
                    Value::Array(
                        poly.into_iter()
                            .map(|r| Value::Array(r.into_iter().map(corner).collect()))
                            .collect(),
                    )
                })
                .collect();
            features.push(feature(
                json!({"type": "MultiPolygon", "coordinates": coords}),
                json!({
                    "kind": "declared_region",
                    "mission": name,
                    "index": index,
                    "confidence": 0.95,
                    "t_s": Nanos(d.t_ns).as_secs_f64(),
                    "cells": cells,
                    "cell_m": m.cell_m,
                    "area_m2": cells as f64 * m.cell_m * m.cell_m,
                    "map_region_m2": e.region_m2,
                    "map_mean_x_m": e.mean.x, "map_mean_y_m": e.mean.y,
                    "units": {"cell_m": "m", "area_m2": "m^2", "map_region_m2": "m^2", "map_mean_x_m": "m", "map_mean_y_m": "m", "t_s": "s (mission time)"},
                }),
            ));
        }
    }

    if let Some(Ok(s)) = crate::logtools::scenario(log, &mission) {
        for (k, t) in s.plume.sources().enumerate() {
            let (x, y) = (t.x_m, t.y_m);
            if finite(x, y) {
                features.push(feature(
                    pt(x, y),
                    json!({"kind": "true_source", "mission": name, "index": k,
                           "x_m": x, "y_m": y, "release_ratio": t.release_ratio,
                           "units": {"x_m": "m", "y_m": "m"}}),
                ));
            }
        }
    }

    let o = mission.origin;
    Ok(json!({
        "type": "FeatureCollection",
        "name": name,
        "cpt": {
            "log": path,
            "mission": name,
            "origin": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg},
            "crs": "WGS-84 longitude, latitude (degrees), RFC 7946",
            "local_frame": "x east, y north, metres from the origin",
        },
        "features": features,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rings_of(cells: &[&str]) -> Vec<Vec<(i64, i64)>> {
        // Rows given north first.
        let ny = cells.len();
        let nx = cells[0].len();
        let grid: Vec<Vec<bool>> = cells
            .iter()
            .rev()
            .map(|r| r.chars().map(|c| c == '#').collect())
            .collect();
        cell_rings(nx, ny, &|i, j| grid[j][i])
    }

    #[test]
    fn one_cell_is_a_counter_clockwise_square() {
        let r = rings_of(&["#"]);
        assert_eq!(r, vec![vec![(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)]]);
        assert_eq!(area2(&r[0]), 2);
    }

    #[test]
    fn a_block_is_one_ring_without_collinear_vertices() {
        let r = rings_of(&["###", "###"]);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].len(), 5, "{r:?}");
        assert_eq!(area2(&r[0]), 12);
    }

    #[test]
    fn a_ring_of_cells_is_a_polygon_with_a_clockwise_hole() {
        let r = rings_of(&["###", "#.#", "###"]);
        let p = polygons(r);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].len(), 2, "{p:?}");
        assert!(area2(&p[0][0]) == 18 && area2(&p[0][1]) == -2, "{p:?}");
    }

    #[test]
    fn cells_touching_at_a_corner_are_two_polygons() {
        let r = rings_of(&[".#", "#."]);
        let p = polygons(r);
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(p.iter().all(|poly| poly.len() == 1 && area2(&poly[0]) == 2));
    }

    #[test]
    fn a_hole_touching_its_shell_at_a_corner_stays_a_separate_ring() {
        // The hole's north-east corner meets the notch's corner.
        // The hole's north-east corner meets the empty north-east cell's.
        let r = rings_of(&["##.", "#.#", "###"]);
        let p = polygons(r);
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].len(), 2, "a shell and its hole: {p:?}");
        assert_eq!((area2(&p[0][0]), area2(&p[0][1])), (16, -2), "{p:?}");
        for ring in p.iter().flatten() {
            let mut v = ring[..ring.len() - 1].to_vec();
            v.sort();
            v.dedup();
            assert_eq!(
                v.len(),
                ring.len() - 1,
                "a ring visits a corner twice: {ring:?}"
            );
        }
    }

    /// Random grids (a fixed LCG): every cell inside exactly one shell
    /// and no hole (areas add up), no ring passes a corner twice, every
    /// hole finds its shell.
    #[test]
    fn random_regions_outline_to_simple_rings_that_add_up_to_their_cells() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 33) as u32
        };
        for case in 0..500 {
            let (nx, ny) = (1 + next() as usize % 12, 1 + next() as usize % 9);
            let fill = 30 + next() % 50;
            let grid: Vec<bool> = (0..nx * ny).map(|_| next() % 100 < fill).collect();
            let cells = grid.iter().filter(|c| **c).count() as i64;
            let rings = cell_rings(nx, ny, &|i, j| grid[j * nx + i]);
            let ring_total: i64 = rings.iter().map(|r| area2(r)).sum();
            assert_eq!(ring_total, 2 * cells, "case {case}: {rings:?}");
            for r in &rings {
                assert_eq!(r.first(), r.last(), "closed");
                let mut v = r[..r.len() - 1].to_vec();
                v.sort_unstable();
                v.dedup();
                assert_eq!(
                    v.len(),
                    r.len() - 1,
                    "case {case}: a ring passes a corner twice: {r:?}"
                );
            }
            let n_rings = rings.len();
            let polys = polygons(rings);
            assert_eq!(
                polys.iter().map(Vec::len).sum::<usize>(),
                n_rings,
                "case {case}: a hole without a shell"
            );
            let total: i64 = polys.iter().flatten().map(|r| area2(r)).sum();
            assert_eq!(total, 2 * cells, "case {case}");
            for p in &polys {
                assert!(area2(&p[0]) > 0 && p[1..].iter().all(|h| area2(h) < 0));
            }
        }
    }

    #[test]
    fn thinning_keeps_the_ends_and_the_spacing() {
        let pts: Vec<(f64, f64, u64)> = (0..1000).map(|k| (k as f64 * 0.15, 0.0, k)).collect();
        let (t, spacing) = thin_track(&pts);
        assert_eq!(spacing, TRACK_SPACING_M);
        assert_eq!(t.first(), pts.first());
        assert_eq!(t.last(), pts.last());
        assert!(t
            .windows(2)
            .all(|w| w[1].0 - w[0].0 >= TRACK_SPACING_M - 1e-9 || w[1] == *pts.last().unwrap()));
        let long: Vec<(f64, f64, u64)> = (0..100_000).map(|k| (k as f64 * 1.0, 0.0, k)).collect();
        let (t, spacing) = thin_track(&long);
        assert!(
            t.len() <= MAX_TRACK_POINTS && spacing > TRACK_SPACING_M,
            "{} {spacing}",
            t.len()
        );
    }
}
