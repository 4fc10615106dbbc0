"""The analyst's three commands of the README, on files made the way the real tools make them: a
Copernicus Marine current (uo/vo), an OpenDrift Leeway trajectory file, an ERA5 wind (u10/v10) and
the coastline; init -> run -> report --html, with units where people type them. The run writes the
flight plans an autopilot loads (checked with pymavlink) and the page (checked in tests/report)."""

import json
from pathlib import Path

import numpy as np
from datafiles import cmems_currents, era5_wind, opendrift_trajectories
from typer.testing import CliRunner

from ergosearch.cli import app


def test_currents_drift_file_and_coastline_to_plans_and_a_map(tmp_path):
    from pymavlink import mavwp

    rng = np.random.default_rng(7)
    cur = cmems_currents(tmp_path / "cmems_uo_vo.nc", 0.08, -0.03)
    drift = opendrift_trajectories(tmp_path / "leeway.nc", rng.normal(14.318, 0.004, 400),
                                   rng.normal(44.655, 0.003, 400))
    wind = era5_wind(tmp_path / "era5.nc", 6.0, 2.0)
    import shutil
    land = shutil.copyfile(Path(__file__).parents[1] / "templates/unije/coastline.geojson", tmp_path / "land.geojson")
    base = tmp_path / "base.geojson"
    base.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
                                "geometry": {"type": "Point", "coordinates": [14.3585, 44.640]}}]}))
    case = tmp_path / "sar"
    sets = ["mesh.fvm_cell_size=200", "mesh.fem_size=400",  # a small mesh for the test; the README's is the template's
            f"domain.coastline={land}", "domain.bbox=[14.27, 44.57, 14.38, 44.70]", f"mission.base={base}",
            "flow.kind=netcdf", f"flow.file={cur}", "targets.source=opendrift", f"targets.file={drift}",
            "leeway.object=PIW-1", f"leeway.wind_file={wind}", "agents.speed=19.4kn", "mission.delay=PT1H",
            "mission.endurance=4min", "control.duration=3840", "targets.count=200"]
    r = CliRunner().invoke(app, ["init", "unije", str(case), *[x for s in sets for x in ("--set", s)]])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["run", str(case)])
    assert r.exit_code == 0, r.output
    said = " ".join(r.output.split())  # the console wraps long lines
    assert "leeway PIW-1" in said and "the leeway's spread held by 18 members" in said
    r = CliRunner().invoke(app, ["report", str(case), "--html"])
    assert r.exit_code == 0, r.output
    post = case / "postProcessing"
    plans = sorted((post / "plans").glob("*.waypoints"))
    assert len(plans) == 5, "one MAVLink mission per UAV and flight"
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(plans[0])) >= 3
    assert (post / "plans/flights.kml").is_file() and (post / "plans/flights.gpx").is_file()
    assert json.loads((post / "trajectories.geojson").read_text())["features"]
    assert (case / "report/map.html").stat().st_size > 50_000
