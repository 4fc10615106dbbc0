# SPDX-License-Identifier: GPL-3.0-or-later
"""Tests of ergosearch.geometry: the cavity and unije domains."""

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from ergosearch.domain.geometry import Projection, geojson_domain, rectangle_domain

UNIJE_BBOX = (14.27, 44.57, 14.38, 44.70)
OBSTACLE = [(0.7, 0.2), (0.8, 0.2), (0.8, 0.6), (0.7, 0.6)]


def coastline_path() -> Path:
    """The Unije/Losinj coastline GeoJSON (templates copy if present, else the shared data)."""
    local = Path(__file__).resolve().parents[2] / "templates/unije/coastline.geojson"
    return local if local.exists() else Path("/work/shared/data/unije_islands.geojson")


@pytest.fixture(scope="module")
def cavity():
    return rectangle_domain(1.0, 1.0, [OBSTACLE])


@pytest.fixture(scope="module")
def unije():
    return geojson_domain(coastline_path(), UNIJE_BBOX)


def _check_rings(domain):
    """Pieces of each ring join end to end and close; total length = water perimeter."""
    total = 0.0
    for ring in domain.boundary_rings():
        for (_, a), (_, b) in zip(ring, ring[1:] + ring[:1]):
            assert np.array_equal(a[-1], b[0])
        total += sum(np.hypot(*np.diff(p, axis=0).T).sum() for _, p in ring)
    assert total == pytest.approx(domain.water.length, rel=1e-12)


# ---------------------------------------------------------------- cavity


def test_cavity_area_and_patches(cavity):
    assert cavity.water.area == pytest.approx(1.0 - 0.04, abs=1e-12)
    assert cavity.outer_patch == "walls" and cavity.outer_is_wall and cavity.crs is None
    assert [n for n, _ in cavity.solids] == ["obstacle"]
    assert cavity.water.is_valid and len(cavity.water.interiors) == 1


def test_cavity_classify_outside(cavity):
    names = cavity.classify_outside(np.array([[0.75, 0.4], [1.05, 0.5], [0.5, -0.01], [0.7, 0.3]]))
    assert list(names) == ["obstacle", "walls", "walls", "obstacle"]


def test_cavity_boundary_segments(cavity):
    segs = cavity.boundary_segments()
    assert sorted(n for n, _ in segs) == ["obstacle", "walls"]
    walls = dict(segs)["walls"]
    assert np.array_equal(walls[0], walls[-1])
    assert shapely.LineString(walls).length == pytest.approx(4.0)
    assert shapely.LineString(dict(segs)["obstacle"]).length == pytest.approx(1.0)
    _check_rings(cavity)


def test_obstacle_touching_wall_splits_ring():
    dom = rectangle_domain(1.0, 1.0, [[(0.4, 0.0), (0.6, 0.0), (0.6, 0.5), (0.4, 0.5)]])
    segs = dom.boundary_segments()
    assert len(dom.water.interiors) == 0
    length = {n: sum(shapely.LineString(p).length for m, p in segs if m == n) for n in ("walls", "obstacle")}
    assert length["walls"] == pytest.approx(3.8)
    assert length["obstacle"] == pytest.approx(1.2)
    _check_rings(dom)


@pytest.mark.parametrize(
    "obstacles, message",
    [
        ([[(0.9, 0.2), (1.2, 0.2), (1.2, 0.6), (0.9, 0.6)]], "outside"),
        ([[(0.4, 0.0), (0.6, 0.0), (0.6, 1.0), (0.4, 1.0)]], "disconnected"),
        ([[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]], "whole"),
        ([[(0.1, 0.1), (0.3, 0.3), (0.3, 0.1), (0.1, 0.3)]], "valid"),
        ([[(0.1, 0.1), (0.3, 0.3)]], "3"),
    ],
)
def test_rectangle_bad_obstacles(obstacles, message):
    with pytest.raises(ValueError, match=message):
        rectangle_domain(1.0, 1.0, obstacles)


# ---------------------------------------------------------------- unije


def test_unije_area_and_crs(unije):
    assert unije.water.area / 1e6 == pytest.approx(96.8, abs=0.3)
    assert unije.crs == "EPSG:32633"
    assert unije.outer_patch == "openSea" and not unije.outer_is_wall
    assert [n for n, _ in unije.solids] == ["coast"]
    assert unije.water.is_valid and unije.water.difference(unije.outer).area < 1e-3


def test_unije_outer_is_projected_box(unije):
    lon, lat = unije.projection.to_lonlat(*np.asarray(unije.outer.exterior.coords).T)
    assert lon.min() == pytest.approx(14.27, abs=1e-9) and lon.max() == pytest.approx(14.38, abs=1e-9)
    assert lat.min() == pytest.approx(44.57, abs=1e-9) and lat.max() == pytest.approx(44.70, abs=1e-9)


def test_unije_classify_outside(unije):
    proj = unije.projection
    losinj = np.column_stack(proj.to_xy([14.37, 14.36], [44.65, 44.66]))
    outside_sea = np.column_stack(proj.to_xy([14.268, 14.30], [44.58, 44.702]))
    assert list(unije.classify_outside(losinj)) == ["coast", "coast"]
    assert list(unije.classify_outside(outside_sea)) == ["openSea", "openSea"]
    assert not shapely.contains_xy(unije.water, *losinj.T).any()


def test_unije_boundary_segments(unije):
    segs = unije.boundary_segments()
    assert {n for n, _ in segs} == {"coast", "openSea"}
    box = unije.outer.boundary
    land = dict(unije.solids)["coast"]
    for name, line in segs:
        mid = shapely.points(0.5 * (line[1:] + line[:-1]))
        if name == "openSea":
            assert shapely.distance(mid, box).max() < 1e-3
        else:
            assert shapely.distance(mid, land.boundary).max() < 1e-3
    _check_rings(unije)


def test_projection_round_trip():
    proj = Projection("EPSG:32633")
    lon = np.array([14.27, 14.3, 14.38, 14.333333])
    lat = np.array([44.57, 44.6, 44.70, 44.65])
    x, y = proj.to_xy(lon, lat)
    assert np.all((x > 4e5) & (x < 5e5)) and np.all((y > 4.9e6) & (y < 5.0e6))
    lon2, lat2 = proj.to_lonlat(x, y)
    assert np.abs(lon2 - lon).max() < 1e-9 and np.abs(lat2 - lat).max() < 1e-9


def test_projection_identity():
    x, y = Projection(None).to_xy([1.5, 2.0], [3.0, 4.0])
    assert np.array_equal(x, [1.5, 2.0]) and np.array_equal(y, [3.0, 4.0])


# ---------------------------------------------------------------- GeoJSON input


def _square(lon0, lat0, d):
    return [[[lon0, lat0], [lon0 + d, lat0], [lon0 + d, lat0 + d], [lon0, lat0 + d], [lon0, lat0]]]


def test_geojson_plain_polygon_and_lakes_ignored(tmp_path):
    box = (14.0, 44.0, 14.1, 44.1)
    island = {"type": "Polygon", "coordinates": _square(14.04, 44.04, 0.02)}
    path = tmp_path / "island.geojson"
    path.write_text(json.dumps(island))
    one = geojson_domain(path, box)
    lake_geom = {"type": "Polygon", "coordinates": _square(14.01, 44.01, 0.02)}
    lake = {"type": "Feature", "properties": {"gshhs_level": 2}, "geometry": lake_geom}
    land = {"type": "Feature", "properties": {"gshhs_level": 1}, "geometry": island}
    path2 = tmp_path / "with_lake.geojson"
    path2.write_text(json.dumps({"type": "FeatureCollection", "features": [land, lake]}))
    two = geojson_domain(path2, box)
    assert len(one.water.interiors) == 1
    assert two.water.area == pytest.approx(one.water.area, rel=1e-12)
    assert one.water.area == pytest.approx(one.outer.area - dict(one.solids)["coast"].area, rel=1e-9)


def test_geojson_not_json(tmp_path):
    path = tmp_path / "broken.geojson"
    path.write_text("{ this is not json")
    with pytest.raises(ValueError, match="broken.geojson"):
        geojson_domain(path, UNIJE_BBOX)


def test_geojson_only_points(tmp_path):
    path = tmp_path / "points.geojson"
    pts = [{"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [14.3, 44.6]}}]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": pts}))
    with pytest.raises(ValueError, match="points.geojson.*no Polygon"):
        geojson_domain(path, UNIJE_BBOX)


def test_geojson_box_without_water():
    path = coastline_path()
    with pytest.raises(ValueError, match=f"{path.name}.*no water"):
        geojson_domain(path, (14.368, 44.648, 14.372, 44.652))  # inside Losinj
