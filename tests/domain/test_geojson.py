"""A base or a search area from GeoJSON files (RFC 7946 lon/lat)."""

import json

import numpy as np
import pytest
import shapely
import yaml
from datafiles import SMALL_UNIJE
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.rules import areas_in_metres, domain_from_settings
from ergosearch.case.settings import validate
from ergosearch.cli import app
from ergosearch.domain.areas import sample_targets
from ergosearch.domain.geojson import read_geojson_area, read_geojson_point
from ergosearch.domain.terms import SettingsError

# a search area in the channel with a hole (an area already searched), and a second part
OUTER = [[14.300, 44.630], [14.330, 44.630], [14.330, 44.660], [14.300, 44.660], [14.300, 44.630]]
HOLE = [[14.310, 44.640], [14.310, 44.650], [14.320, 44.650], [14.320, 44.640], [14.310, 44.640]]
SECOND = [[14.340, 44.600], [14.350, 44.600], [14.350, 44.610], [14.340, 44.610], [14.340, 44.600]]


def write(path, obj):
    path.write_text(json.dumps(obj))
    return path


def feature(geom, **props):
    return {"type": "Feature", "properties": props, "geometry": geom}


def test_read_a_point_and_an_area(tmp_path):
    p = write(tmp_path / "base.geojson", {"type": "FeatureCollection", "features": [
        feature({"type": "Point", "coordinates": [14.3012, 44.6402]}, name="base"),
        feature({"type": "Polygon", "coordinates": [OUTER]})]})
    assert read_geojson_point(p) == (14.3012, 44.6402)
    assert read_geojson_point(write(tmp_path / "bare.json", {"type": "Point", "coordinates": [1.5, 2.5, 10.0]})) == (1.5, 2.5)
    a = read_geojson_area(write(tmp_path / "area.geojson", {"type": "FeatureCollection", "features": [
        feature({"type": "Polygon", "coordinates": [OUTER, HOLE]}),
        feature({"type": "MultiPolygon", "coordinates": [[SECOND]]})]}))
    assert isinstance(a, shapely.MultiPolygon) and len(a.geoms) == 2
    assert a.area == pytest.approx(0.03 * 0.03 - 0.01 * 0.01 + 0.01 * 0.01)
    assert not a.contains(shapely.Point(14.315, 44.645)) and a.contains(shapely.Point(14.305, 44.635))


@pytest.mark.parametrize("content, message", [
    ({"type": "Polygon", "coordinates": [OUTER]}, r"expected GeoJSON with one Point \[lon, lat\], found 0 Point\(s\) "
                                                  r"\(geometries: Polygon\)"),
    ({"type": "MultiPoint", "coordinates": [[1, 2], [3, 4]]}, r"found 0 Point\(s\) \(geometries: MultiPoint\)"),
    ({"type": "FeatureCollection", "features": [feature({"type": "Point", "coordinates": [1, 2]}),
                                                feature({"type": "Point", "coordinates": [3, 4]})]}, r"found 2 Point"),
    ({"type": "Point", "coordinates": ["14.3", 44.6]}, r"the Point's coordinates must be \[lon, lat\] numbers"),
    ("{not json", r"not valid JSON .*expected GeoJSON with one Point"),
])
def test_bad_point_files(tmp_path, content, message):
    p = tmp_path / "b.geojson"
    p.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(ValueError, match=r"b\.geojson: .*" + message):
        read_geojson_point(p)


@pytest.mark.parametrize("content, message", [
    ({"type": "Point", "coordinates": [1, 2]}, r"expected GeoJSON with a Polygon or MultiPolygon search area, found Point"),
    ({"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]]}, r"geometry 0: the Polygon is not "
                                                                                      r"valid \(Self-intersection"),
    ({"type": "FeatureCollection", "features": []}, r"found no geometry"),
])
def test_bad_area_files(tmp_path, content, message):
    p = write(tmp_path / "a.geojson", content)
    with pytest.raises(ValueError, match=r"a\.geojson: .*" + message):
        read_geojson_area(p)
    with pytest.raises(ValueError, match=r"missing\.geojson: GeoJSON file is missing"):
        read_geojson_area(tmp_path / "missing.geojson")


def test_settings_read_the_file_forms(tmp_path):
    base = write(tmp_path / "base.geojson", feature({"type": "Point", "coordinates": [14.3012, 44.6402]}))
    area = write(tmp_path / "area.geojson", {"type": "Polygon", "coordinates": [OUTER, HOLE]})
    s = validate({"mission": {"base": str(base)}, "targets": {"areas": [{"kind": "uniform", "geojson": str(area)}]}})
    assert s["mission"]["base"] == [14.3012, 44.6402]
    g = s["targets"]["areas"][0]["geojson"]
    assert g["type"] == "Polygon" and g["coordinates"] == [OUTER, HOLE]
    assert validate(yaml.safe_load(yaml.safe_dump(s)))["targets"]["areas"][0]["geojson"] == g, "round trip"
    for data, message in [
        ({"mission": {"base": str(area)}}, r"f\.yaml: mission\.base: .*area\.geojson: expected GeoJSON with one Point"),
        ({"mission": {"base": "nowhere.geojson"}}, r"f\.yaml: mission\.base: nowhere\.geojson: file is missing"),
        ({"targets": {"areas": [{"kind": "uniform", "geojson": str(base)}]}},
         r"f\.yaml: targets\.areas\.0\.geojson: .*base\.geojson: expected GeoJSON with a Polygon or MultiPolygon"),
        ({"targets": {"areas": [{"kind": "gaussian", "centre": [0, 0], "sigma": [1, 1], "geojson": str(area)}]}},
         r"targets\.areas\.0\.geojson: only a uniform area takes a GeoJSON polygon"),
        ({"targets": {"areas": [{"kind": "uniform", "polygon": OUTER[:4], "geojson": str(area)}]}},
         r"targets\.areas\.0: give polygon or geojson, not both"),
        ({"targets": {"areas": [{"kind": "uniform", "geojson": {"type": "Point", "coordinates": [0, 0]}}]}},
         r"targets\.areas\.0\.geojson: expected a GeoJSON Polygon or MultiPolygon, got 'Point'"),
    ]:
        with pytest.raises(SettingsError, match=message):
            validate(data, "f.yaml")


def test_a_case_with_a_geojson_area_and_base(tmp_path):
    base = write(tmp_path / "base.geojson", feature({"type": "Point", "coordinates": [14.3012, 44.6402]}))
    area = write(tmp_path / "area.geojson", {"type": "FeatureCollection", "features": [
        feature({"type": "Polygon", "coordinates": [OUTER, HOLE]})]})
    rep = build_case("unije", tmp_path / "c", [*SMALL_UNIJE, f"mission.base={base}",
                                               f"targets.areas=[{{kind: uniform, geojson: {area}}}]"])
    c = Case(rep.path)
    s = c.settings
    assert s["mission"]["base"] == [14.3012, 44.6402], "the lead's mission code sees a point"
    dom = domain_from_settings(s, c.path / "constant")
    proj = dom.projection
    ring = lambda r: np.column_stack(proj.to_xy(*np.asarray(r).T))
    shape = shapely.Polygon(ring(OUTER), [ring(HOLE)])
    xy = c.mesh.cell_centres[:, :2]
    inside = shapely.contains_xy(shape, xy[:, 0], xy[:, 1])
    assert abs(c.m0 @ c.mesh.cell_areas - 1) <= 1e-12
    assert np.all(c.m0[~inside] == 0) and np.all(c.m0[inside] > 0)
    assert np.ptp(c.m0[inside]) <= 1e-12 * c.m0.max(), "uniform over the area"
    pts = sample_targets(areas_in_metres(s, proj), 300, dom.water, np.random.default_rng(0))
    assert shapely.contains_xy(shape, pts[:, 0], pts[:, 1]).all()


def test_cli_init_with_a_bad_base_file(tmp_path):
    area = write(tmp_path / "area.geojson", {"type": "Polygon", "coordinates": [OUTER]})
    out = CliRunner().invoke(app, ["init", "unije", str(tmp_path / "c"), *[v for a in SMALL_UNIJE for v in ("--set", a)],
                                   "--set", f"mission.base={area}"])
    assert out.exit_code == 2 and "Traceback" not in out.output
    assert "mission.base" in out.output and "area.geojson: expected GeoJSON with one Point" in out.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["area.geojson"]
