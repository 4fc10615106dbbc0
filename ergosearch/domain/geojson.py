# SPDX-License-Identifier: GPL-3.0-or-later
"""A base or a search area from a GeoJSON file (RFC 7946: WGS84 [lon, lat] in degrees).

- `read_geojson_point(path)`: the one Point of a file (a bare geometry, a Feature, or a
  FeatureCollection / GeometryCollection holding exactly one Point) as (lon, lat).
- `read_geojson_area(path)`: the union of every Polygon and MultiPolygon in a file, holes kept,
  as a shapely geometry in lon/lat.
- `geometry_mapping(geom)` / `area_from_mapping(mapping, where)`: the plain (YAML-safe) GeoJSON
  geometry mapping of an area and back; `ergosearch init` stores a search area read from a file
  in the set-up this way, so the case needs no path.

The coordinates are returned as given: for a `rectangle` domain (no projection) they are taken
as metres of the case frame. Errors are ValueError naming the file and what was expected.

A file is bounded before it is parsed: at most MAX_BYTES, and brackets nested at most MAX_DEPTH
deep (GeoJSON needs about 8: a MultiPolygon in a Feature in a collection); a deeper file would make
the parser recurse until Python gives up, a larger one hold more than a coastline needs.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.geometry

__all__ = ["read_geojson_point", "read_geojson_area", "geometry_mapping", "area_from_mapping", "read_land",
           "polygons_of"]


MAX_BYTES = 256 * 1024 * 1024  # a GeoJSON file larger than this is refused unread
MAX_DEPTH = 64                  # brackets ([ and {) nested deeper than this are refused before parsing
_ESCAPE = re.compile(rb"\\.", re.DOTALL)  # an escape in a JSON string (\" is no quote, \\ no backslash)
_STEP = np.zeros(256, dtype=np.int8)
_STEP[[ord("["), ord("{")]] = 1
_STEP[[ord("]"), ord("}")]] = -1
_CHUNK = 1 << 22


def _depth(data: bytes) -> int:
    """The deepest nesting of [ and { outside the string literals of a JSON text: escapes dropped, then
    quotes counted; linear in the size, in chunks of bounded memory."""
    code = np.frombuffer(_ESCAPE.sub(b"", data), dtype=np.uint8)
    level = top = quotes = 0
    for a in range(0, len(code), _CHUNK):
        c = code[a:a + _CHUNK]
        seen = np.cumsum(c == ord('"'), dtype=np.int64) + quotes  # quotes so far: odd inside a string
        run = np.cumsum(np.where(seen % 2 == 0, _STEP[c], 0), dtype=np.int64) + level
        top, level, quotes = max(top, int(run.max())), int(run[-1]), int(seen[-1])
    return top


def _load(path: Path, what: str) -> Any:
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a GeoJSON file (expected {what})")
    if not path.is_file():
        raise ValueError(f"{path}: GeoJSON file is missing (expected {what})")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{path}: {size:,} bytes, more than the {MAX_BYTES:,} a GeoJSON file may have here (expected "
                         f"{what}); cut it to the area of the case")
    data = path.read_bytes()
    depth = _depth(data)
    if depth > MAX_DEPTH:
        raise ValueError(f"{path}: brackets nested {depth} deep, more than the {MAX_DEPTH} GeoJSON ever needs "
                         f"(expected {what})")
    try:
        return json.loads(data.decode("utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno}); expected GeoJSON with {what}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not valid JSON (not UTF-8 text); expected GeoJSON with {what}") from None
    except (ValueError, RecursionError) as exc:  # e.g. a number of more digits than Python converts
        raise ValueError(f"{path}: not valid JSON ({exc}); expected GeoJSON with {what}") from None


def _geometries(data: Any) -> list[dict]:
    """Every geometry mapping in a GeoJSON object (Features, collections walked)."""
    if not isinstance(data, dict):
        return []
    kind = data.get("type")
    if kind == "FeatureCollection":
        return [g for f in data.get("features") or [] for g in _geometries(f)]
    if kind == "Feature":
        return _geometries(data.get("geometry"))
    if kind == "GeometryCollection":
        return [g for sub in data.get("geometries") or [] for g in _geometries(sub)]
    return [data] if isinstance(kind, str) else []


def _kinds(geoms: list[dict]) -> str:
    kinds = sorted({str(g.get("type")) for g in geoms})
    return ", ".join(kinds) if kinds else "no geometry"


def read_geojson_point(path: str | Path) -> tuple[float, float]:
    """(lon, lat) in degrees of the single Point in a GeoJSON file."""
    path = Path(path).expanduser()
    what = "one Point [lon, lat]"
    geoms = _geometries(_load(path, what))
    points = [g for g in geoms if g.get("type") == "Point"]
    if len(points) != 1:
        raise ValueError(f"{path}: expected GeoJSON with {what}, found {len(points)} Point(s) (geometries: {_kinds(geoms)})")
    c = points[0].get("coordinates")
    if not (isinstance(c, list) and len(c) >= 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                         for v in c[:2])):
        raise ValueError(f"{path}: the Point's coordinates must be [lon, lat] numbers, got {c!r}")
    lon, lat = float(c[0]), float(c[1])
    if not (abs(lon) < float("inf") and abs(lat) < float("inf")):
        raise ValueError(f"{path}: the Point's coordinates must be finite, got {c!r}")
    return lon, lat


def area_from_mapping(mapping: Any, where: str) -> shapely.Geometry:
    """A valid (Multi)Polygon with positive area from a GeoJSON geometry mapping; `where` names it in errors."""
    if not (isinstance(mapping, dict) and mapping.get("type") in ("Polygon", "MultiPolygon")):
        got = mapping.get("type") if isinstance(mapping, dict) else type(mapping).__name__
        raise ValueError(f"{where}: expected a GeoJSON Polygon or MultiPolygon, got {got!r}")
    try:
        geom = shapely.geometry.shape(mapping)
    except Exception as exc:  # shapely raises several types on bad coordinates
        raise ValueError(f"{where}: malformed {mapping.get('type')} ({exc})") from None
    if not geom.is_valid:
        raise ValueError(f"{where}: the {mapping.get('type')} is not valid ({shapely.is_valid_reason(geom)})")
    if geom.area <= 0:
        raise ValueError(f"{where}: the {mapping.get('type')} has no area")
    return geom


def read_geojson_area(path: str | Path) -> shapely.Geometry:
    """The union of the Polygons and MultiPolygons of a GeoJSON file (lon/lat degrees, holes kept)."""
    path = Path(path).expanduser()
    what = "a Polygon or MultiPolygon search area"
    geoms = _geometries(_load(path, what))
    polys = [g for g in geoms if g.get("type") in ("Polygon", "MultiPolygon")]
    if not polys:
        raise ValueError(f"{path}: expected GeoJSON with {what}, found {_kinds(geoms)}")
    parts = [area_from_mapping(g, f"{path}: geometry {i}") for i, g in enumerate(polys)]
    return shapely.union_all(parts) if len(parts) > 1 else parts[0]


def _lists(obj: Any) -> Any:
    if isinstance(obj, (list, tuple)):
        return [_lists(v) for v in obj]
    return float(obj) if isinstance(obj, (int, float)) else obj


def geometry_mapping(geom: shapely.Geometry) -> dict:
    """The GeoJSON geometry mapping of a (Multi)Polygon with plain lists (safe to dump as YAML/JSON)."""
    m = shapely.geometry.mapping(geom)
    return {"type": m["type"], "coordinates": _lists(m["coordinates"])}


def polygons_of(geom) -> list[shapely.Polygon]:
    """The non-empty polygons of any shapely geometry."""
    if geom.is_empty:
        return []
    if isinstance(geom, shapely.Polygon):
        return [geom]
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in polygons_of(g)]
    return []


def _land_geometries(data, where: str) -> list[dict]:
    """Geometry dicts of land features in a GeoJSON object (gshhs_level >= 2 skipped)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: top level is not a GeoJSON object")
    kind = data.get("type")
    if kind == "FeatureCollection":
        feats = data.get("features")
        if not isinstance(feats, list):
            raise ValueError(f"{where}: FeatureCollection without a 'features' list")
        return [g for f in feats for g in _land_geometries(f, where)]
    if kind == "Feature":
        props = data.get("properties") or {}
        level = props.get("gshhs_level") if isinstance(props, dict) else None
        if isinstance(level, (int, float)) and level >= 2:
            return []
        geom = data.get("geometry")
        return _land_geometries(geom, where) if geom else []
    if kind == "GeometryCollection":
        return [g for sub in data.get("geometries", []) for g in _land_geometries(sub, where)]
    return [data]


def read_land(path: Path) -> list[shapely.Polygon]:
    """Land polygons (lon/lat, lakes filled) from a GeoJSON file."""
    data = _load(path, "land polygons")
    land = []
    for i, gdict in enumerate(_land_geometries(data, str(path))):
        if not isinstance(gdict, dict) or gdict.get("type") not in ("Polygon", "MultiPolygon"):
            continue
        try:
            with np.errstate(invalid="ignore"):
                geom = shapely.geometry.shape(gdict)
        except Exception as exc:  # shapely raises several types on bad coordinates
            raise ValueError(f"{path}: geometry {i}: malformed {gdict.get('type')} ({exc})") from None
        xy = shapely.get_coordinates(geom)
        if not np.isfinite(xy).all():
            k = int(np.flatnonzero(~np.isfinite(xy).all(axis=1))[0])
            raise ValueError(f"{path}: geometry {i}: coordinate {k} is not a finite [lon, lat] ({xy[k].tolist()})")
        for poly in polygons_of(geom):
            filled = shapely.Polygon(poly.exterior)  # holes in land are lakes: fill them
            land.extend(polygons_of(filled if filled.is_valid else shapely.make_valid(filled)))
    if not land:
        raise ValueError(f"{path}: holds no Polygon or MultiPolygon land geometry")
    return land
