"""Flight plans out: what ergosearch writes is read back by the real client libraries — pymavlink's
own mission loader for the MAVLink waypoint files, fastkml for the KML (with its gx:Track times),
gpxpy for the GPX — and the waypoints keep the stated cross-track bound of the flown path
(checked with shapely on the arcs themselves, not with the thinning's own arithmetic)."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.rules import domain_from_settings
from ergosearch.products import write_run_products
from ergosearch.products.plans import flight_plans, thin
from ergosearch.search.agents import arc_points
from ergosearch.search.loop import Search

COARSE = ["mesh.fvm_cell_size=250", "mesh.fem_size=500", "control.duration=900", "control.write_interval=300",
          "mission.delay=0", "targets.count=100", "flow.duration=1800", "mission.altitude=80",
          "mission.loss_time=2024-07-17T05:00:00Z"]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A coarse Unije case run for 15 min (5 UAVs, one flight each): the plans are written at its end."""
    path = build_case("unije", tmp_path_factory.mktemp("plans") / "u", COARSE).path
    c = Case(path)
    Search(c, c.settings).run(restart=True, products=write_run_products)
    return path


def test_thinning_keeps_every_point_within_the_tolerance():
    rng = np.random.default_rng(4)
    t = np.linspace(0, 6 * np.pi, 400)
    xy = np.column_stack([100 * t, 300 * np.sin(t)]) + rng.normal(0, 2, (400, 2))
    for eps in (1.0, 10.0, 50.0):
        keep = thin(xy, eps)
        assert keep[0] == 0 and keep[-1] == len(xy) - 1 and np.all(np.diff(keep) > 0)
        line = shapely.LineString(xy[keep])
        assert shapely.distance(line, shapely.points(xy)).max() <= eps * (1 + 1e-9)
    assert len(thin(xy, 50.0)) < len(thin(xy, 1.0)) < len(xy)
    straight = np.column_stack([np.arange(50.0), 2 * np.arange(50.0)])
    assert thin(straight, 1e-6).tolist() == [0, 49]


def test_the_run_writes_plans_the_real_tools_load(run):
    from pymavlink import mavwp

    plans = flight_plans(run)
    folder = run / "postProcessing/plans"
    assert len(plans) == 5 and all(p.flight == 1 for p in plans)
    for p in plans:
        wp = mavwp.MAVWPLoader()
        n = wp.load(str(folder / f"{p.name}.waypoints"))
        assert n == len(p.keep) + 1                       # home + the mission
        items = [wp.wp(i) for i in range(n)]
        assert items[1].command == 22 and all(w.command == 16 for w in items[2:])  # take-off, then waypoints
        assert all(w.frame == 3 and w.z == 80 for w in items[1:])
        np.testing.assert_allclose([w.x for w in items[1:]], p.lat[p.keep], atol=1e-12)
        np.testing.assert_allclose([w.y for w in items[1:]], p.lon[p.keep], atol=1e-12)
        plan = json.loads((folder / f"{p.name}.plan").read_text())
        assert plan["fileType"] == "Plan" and plan["version"] == 1 and plan["mission"]["version"] == 2
        mi = plan["mission"]["items"]
        assert len(mi) == len(p.keep) and all(i["type"] == "SimpleItem" and i["Altitude"] == 80 for i in mi)
        assert [i["doJumpId"] for i in mi] == list(range(1, len(mi) + 1))
        np.testing.assert_allclose([i["params"][4] for i in mi], p.lat[p.keep])
        np.testing.assert_allclose([i["params"][5] for i in mi], p.lon[p.keep])
        assert plan["mission"]["plannedHomePosition"][:2] == [float(p.lat[0]), float(p.lon[0])]


def test_the_kml_and_gpx_are_read_back_with_their_times(run):
    import gpxpy
    from fastkml import kml

    plans = flight_plans(run)
    folder = run / "postProcessing/plans"
    doc = kml.KML.parse(folder / "flights.kml")
    marks = list(doc.features[0].features)
    assert len(marks) == 2 * len(plans)
    for p, flown, way in zip(plans, marks[0::2], marks[1::2]):
        track = flown.kml_geometry
        whens = [w.dt for w in track.whens]
        assert len(whens) == len(p.t) and len(track.coords) == len(p.t)
        loss = datetime.datetime(2024, 7, 17, 5, 0, 0, tzinfo=datetime.UTC)
        assert (whens[0] - loss).total_seconds() == pytest.approx(p.t[0], abs=1e-3)  # UTC clock = loss + t
        assert all(b > a for a, b in zip(whens, whens[1:]))
        assert np.allclose([(w - whens[0]).total_seconds() for w in whens], p.t - p.t[0], atol=1e-3)
        assert len(way.kml_geometry.geometry.coords) == len(p.keep)
    g = gpxpy.parse((folder / "flights.gpx").read_text())
    assert len(g.tracks) == len(plans) and len(g.routes) == len(plans)
    for p, trk, rte in zip(plans, g.tracks, g.routes):
        pts = trk.segments[0].points
        assert len(pts) == len(p.t) and all(q.time is not None for q in pts)
        np.testing.assert_allclose([q.latitude for q in pts], np.round(p.lat, 7), atol=1e-7)
        assert len(rte.points) == len(p.keep)
        assert abs((pts[-1].time - pts[0].time).total_seconds() - (p.t[-1] - p.t[0])) < 1e-3


def test_the_flown_arcs_stay_within_the_stated_bound_of_the_waypoints(run):
    c = Case(run)
    s = c.settings
    proj = domain_from_settings(s, c.layout.constant).projection
    a = np.genfromtxt(run / "postProcessing/agents.csv", delimiter=",", names=True)
    for p in flight_plans(run):
        x, y = proj.to_xy(p.lon, p.lat)
        wline = shapely.LineString(np.column_stack([x, y])[p.keep])
        rows = a[(a["agent"] == p.agent) & (a["flight"] == p.flight)]
        rows = rows[np.argsort(rows["time"], kind="stable")]
        # agents.csv's omega at a row is the rate flown in the step that ended there
        arcs = arc_points(rows["x"][:-1], rows["y"][:-1], rows["theta"][:-1], rows["omega"][1:],
                          float(s["agents"]["speed"]), float(s["control"]["dt"]), 20)
        ends = np.column_stack([rows["x"][1:], rows["y"][1:]])
        assert np.abs(arcs[-1] - ends).max() < 1e-6  # the arcs are the flown ones
        arcs = arcs.reshape(-1, 2)
        d = shapely.distance(wline, shapely.points(arcs))
        assert d.max() <= p.bound * (1 + 1e-6), (p.name, d.max(), p.bound)
        assert len(p.keep) < len(p.t)  # the thinning thins
        assert json.loads((run / "postProcessing/plans" / f"{p.name}.plan").read_text())[
            "ergosearch"]["cross_track_bound_m"] == pytest.approx(p.bound)


def test_export_writes_the_plans_too(run, tmp_path):
    from typer.testing import CliRunner

    from ergosearch.cli import app

    res = CliRunner().invoke(app, ["export", str(run), "--out", str(tmp_path / "x"), "--tolerance", "25"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "x/plans/flights.kml").is_file() and len(list((tmp_path / "x/plans").glob("*.plan"))) == 5
    res = CliRunner().invoke(app, ["export", str(run), "--out", str(tmp_path / "y"), "--tolerance", "-1"])
    assert res.exit_code == 2 and "tolerance" in res.output
