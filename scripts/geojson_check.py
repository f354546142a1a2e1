#!/usr/bin/env python3
"""Read a `cpt export geojson` file with PyPI's `geojson` and `shapely`, as
a GIS tool would, and print as JSON what they see: whether `geojson` finds
it valid (and its errors), each feature's kind, geometry type and
properties, shapely's validity of each geometry, whether every polygon ring
is closed and outer rings run counter-clockwise (holes clockwise, RFC 7946
section 3.1.6), every coordinate, and for the declared region its area in
square metres (on a local equirectangular projection at its centroid) and
whether it contains the declared source. Used by the test suite."""
import json
import math
import sys

import geojson
import shapely
from shapely.geometry import Point, shape

EARTH_RADIUS_M = 6371008.8


def area_m2(geom) -> float:
    # Equirectangular at the centroid: ample for a region tens of metres
    # across (the test allows 2 %).
    c = geom.centroid
    kx = math.radians(1) * EARTH_RADIUS_M * math.cos(math.radians(c.y))
    ky = math.radians(1) * EARTH_RADIUS_M
    return shapely.transform(geom, lambda xy: (xy - [c.x, c.y]) * [kx, ky]).area


def rings(geom):
    polys = geom.geoms if geom.geom_type == "MultiPolygon" else [geom]
    for p in polys:
        yield "outer", p.exterior
        for h in p.interiors:
            yield "hole", h


def main(path: str) -> None:
    with open(path) as f:
        text = f.read()
    # geojson's objects round coordinates to 6 decimals (about 10 cm):
    # validity from them, geometry from the file's own numbers.
    checked = geojson.loads(text)
    fc = json.loads(text)
    out = {
        "type": fc.get("type"),
        "geojson_type": type(checked).__name__,
        "valid": checked.is_valid,
        "errors": checked.errors() if not checked.is_valid else None,
        "features": [],
    }
    # Each declared source by its index (older exports have none: 0).
    declared = {}
    for feat in fc["features"]:
        g = shape(feat["geometry"])
        f = {
            "kind": feat["properties"].get("kind"),
            "geometry": g.geom_type,
            "properties": feat["properties"],
            "shapely_valid": bool(g.is_valid),
            "why_invalid": None if g.is_valid else shapely.validation.explain_validity(g),
            "coordinates": feat["geometry"]["coordinates"],
        }
        if g.geom_type in ("Polygon", "MultiPolygon"):
            f["rings_closed"] = all(r.coords[0] == r.coords[-1] for _, r in rings(g))
            f["orientation_ok"] = all(r.is_ccw == (k == "outer") for k, r in rings(g))
            f["area_m2"] = area_m2(g)
        if f["kind"] == "declared_source":
            declared[feat["properties"].get("index", 0)] = g
        out["features"].append(f)
    for f in out["features"]:
        at = declared.get(f["properties"].get("index", 0))
        if f["kind"] == "declared_region" and at is not None:
            f["contains_declared"] = bool(shape({"type": f["geometry"], "coordinates": f["coordinates"]}).contains(Point(at)))
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
