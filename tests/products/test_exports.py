"""Exports that GIS and SAR tools open: agent tracks as GeoJSON, m as CF-netCDF on a lon/lat grid."""

import csv
import json

import numpy as np
import pytest
import xarray as xr
from datafiles import SMALL_UNIJE

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import TimeState, write_time
from ergosearch.domain.geometry import Projection
from ergosearch.io.foamio import read_field
from ergosearch.mesh.fvmesh import infer_grid
from ergosearch.products.exports import write_m_netcdf, write_trajectories_geojson

LOSS = "2026-07-14T00:00:00Z"


@pytest.fixture(scope="module")
def run_case(tmp_path_factory):
    """A small unije case with what a run writes: agents.csv with flights, and time directories of m."""
    path = build_case("unije", tmp_path_factory.mktemp("ex") / "c",
                      [*SMALL_UNIJE, f"mission.loss_time={LOSS}"]).path
    c = Case(path)
    proj = Projection("EPSG:32633")
    x0, y0 = proj.to_xy(np.array([14.318]), np.array([44.655]))
    rows = []
    for t in np.arange(10800.0, 11700.0 + 1, 60.0):
        flight = 1 if t <= 11100 else (0 if t < 11400 else 2)  # a break between two flights
        for agent in range(2):
            ang = 0.002 * t + agent
            rows.append([t, agent, x0[0] + 600 * np.cos(ang), y0[0] + 400 * np.sin(ang), ang, 0.002, flight])
    post = path / "postProcessing"
    post.mkdir()
    with (post / "agents.csv").open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["time", "agent", "x", "y", "theta", "omega", "flight"])
        w.writerows([[repr(float(v)) if isinstance(v, float) else v for v in r] for r in rows])
    rng = np.random.default_rng(0)
    for t in (300, 600):
        m = c.m0 * rng.uniform(0.5, 1.0, c.mesh.n_cells)
        write_time(path, c.mesh, TimeState(time=float(t), step=t // 60, m=m, meta={"setup": {}}, arrays={}))
    return path, np.array(rows, dtype=float)


def test_trajectories_as_geojson_per_agent_and_flight(run_case, tmp_path):
    path, rows = run_case
    out = write_trajectories_geojson(path, tmp_path / "tracks.geojson")
    doc = json.loads(out.read_text())
    assert doc["type"] == "FeatureCollection"
    feats = {(f["properties"]["agent"], f["properties"]["flight"]): f for f in doc["features"]}
    assert sorted(feats) == [(0, 1), (0, 2), (1, 1), (1, 2)], "no track on the ground (flight 0)"
    proj = Projection("EPSG:32633")
    for (agent, flight), f in feats.items():
        sel = rows[(rows[:, 1] == agent) & (rows[:, 6] == flight)]
        g = f["geometry"]
        assert g["type"] == "LineString"
        lonlat = np.array(g["coordinates"])
        lon, lat = proj.to_lonlat(sel[:, 2], sel[:, 3])
        assert np.abs(lonlat - np.column_stack([lon, lat])).max() <= 1e-6
        x, y = proj.to_xy(lonlat[:, 0], lonlat[:, 1])  # and back to the case frame: within 1 cm
        assert np.hypot(x - sel[:, 2], y - sel[:, 3]).max() < 0.01
        p = f["properties"]
        assert p["times"] == sel[:, 0].tolist() and p["start"] == sel[0, 0] and p["end"] == sel[-1, 0]
        assert p["start_time"] == ("2026-07-14T03:00:00Z" if flight == 1 else "2026-07-14T03:10:00Z")
        assert p["loss_time"] == LOSS
    # without the flight column everything is flight 1
    plain = tmp_path / "plain"
    plain.mkdir()
    text = (path / "postProcessing/agents.csv").read_text().splitlines()
    agents = "\n".join(",".join(line.split(",")[:6]) for line in text) + "\n"
    (path / "postProcessing/agents.csv").rename(plain / "agents.csv")
    try:
        (path / "postProcessing/agents.csv").write_text(agents)
        doc = json.loads(write_trajectories_geojson(path, tmp_path / "t1.geojson").read_text())
        assert [(f["properties"]["agent"], f["properties"]["flight"]) for f in doc["features"]] == [(0, 1), (1, 1)]
        assert len(doc["features"][0]["geometry"]["coordinates"]) == (rows[:, 1] == 0).sum()
    finally:
        (plain / "agents.csv").replace(path / "postProcessing/agents.csv")


def test_m_as_cf_netcdf_on_a_lonlat_grid(run_case, tmp_path):
    path, _ = run_case
    c = Case(path)
    out = write_m_netcdf(path, tmp_path / "m.nc")
    with xr.open_dataset(out) as ds:
        assert ds.attrs["Conventions"] == "CF-1.8" and {"title", "history", "source"} <= set(ds.attrs)
        for v, sn, units, axis in (("lon", "longitude", "degrees_east", "X"), ("lat", "latitude", "degrees_north", "Y")):
            assert (ds[v].attrs["standard_name"], ds[v].attrs["units"], ds[v].attrs["axis"]) == (sn, units, axis)
        assert ds.time.attrs["standard_name"] == "time" and ds.time.attrs["axis"] == "T"
        assert ds.m.attrs["units"] == "m-2" and ds.m.attrs["grid_mapping"] == "crs" and "long_name" in ds.m.attrs
        assert ds.crs.attrs["grid_mapping_name"] == "latitude_longitude"
        t0 = np.datetime64("2026-07-14T00:00:00", "ns")
        np.testing.assert_array_equal(ds.time.values, t0 + np.array([0, 300, 600]) * np.timedelta64(1, "s"))
        lon, lat, m, area = ds.lon.values, ds.lat.values, ds.m.values, ds.cell_area.values
        remaining = ds.remaining.values
        assert ds.time.encoding["units"] == "seconds since 2026-07-14 00:00:00"
    bbox = c.settings["domain"]["bbox"]
    assert bbox[0] < lon[0] < lon[-1] < bbox[2] and bbox[1] < lat[0] < lat[-1] < bbox[3]
    # every grid point holds the value of the FVM cell that contains it (NaN off the mesh)
    g = infer_grid(c.mesh)
    lut = np.full((g["ny"], g["nx"]), -1)
    lut[g["j"], g["i"]] = np.arange(c.mesh.n_cells)
    glon, glat = np.meshgrid(lon, lat)
    x, y = Projection("EPSG:32633").to_xy(glon.ravel(), glat.ravel())
    i, j = np.floor((x - g["x0"]) / g["h"]).astype(int), np.floor((y - g["y0"]) / g["h"]).astype(int)
    ok = (i >= 0) & (i < g["nx"]) & (j >= 0) & (j < g["ny"])
    cell = np.full(len(x), -1)
    cell[ok] = lut[j[ok], i[ok]]
    for k, t in enumerate((0, 300, 600)):
        mk = c.m0 if t == 0 else read_field(path / str(t) / "m", c.mesh.n_cells)[0]
        got = m[k].ravel()
        assert np.all(np.isnan(got[cell < 0]))
        np.testing.assert_array_equal(got[cell >= 0], mk[cell[cell >= 0]])
        exact = float(mk @ c.mesh.cell_areas)
        assert remaining[k] == pytest.approx(exact, rel=1e-12)
        assert np.nansum(m[k] * area) == pytest.approx(exact, rel=0.15)  # one point per cell: aliasing
    # on a finer grid the integral over the grid cells converges to the mesh's
    fine = write_m_netcdf(path, tmp_path / "fine.nc", spacing=25.0)
    with xr.open_dataset(fine) as ds:
        err = [abs(float(np.nansum(ds.m.values[k] * ds.cell_area.values)) / remaining[k] - 1) for k in range(3)]
    assert max(err) < 0.01, err


def test_a_metric_domain_has_no_geographic_export(small_cavity):
    with pytest.raises(ValueError, match=r"a rectangle domain has no geographic position"):
        write_m_netcdf(small_cavity)
