"""Faults of the input files and the process environment (issue 21), tried through the CLI as a
new user would: netCDF currents and winds laid out as Copernicus Marine and ERA5 write them, OpenDrift
trajectory files, GeoJSON files (coastline, base, target area), flow snapshot folders of a case, and
the thread settings of the environment. Each refused fault: exit 2, the file (and variable, or
variable of the environment) named, no traceback, within 5 s after start-up, every file unchanged
and no case folder left by a refused init. Each handled fault: the right result."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import test_bad_input
import xarray as xr
from datafiles import cmems_currents, era5_wind, opendrift_trajectories
from test_bad_input import SMALL, UNIJE_SMALL, _resumable, check_refused, es, files_of

from ergosearch.case.folder import Case
from ergosearch.domain import geojson
from ergosearch.io.cfcurrents import read_currents, speed_factor

startup = test_bad_input.startup  # the suite's fixtures (a session's start-up time, a small cavity case that has run)
cavity = test_bad_input.cavity
UNIJE = [a for kv in UNIJE_SMALL for a in ("--set", kv)]


def _raw(path: Path) -> xr.Dataset:
    """A file's variables as stored (no CF decoding: fill values, packed times), to damage and write back."""
    with xr.open_dataset(path, decode_cf=False) as ds:
        return ds.load()


def _rewrite(src: Path, dest: Path, damage) -> Path:
    ds = _raw(src)
    ds = damage(ds) or ds
    ds.to_netcdf(dest, unlimited_dims=[d for d, n in ds.sizes.items() if n == 0])  # a 0-length axis: unlimited
    return dest


def _init_refused(tmp_path: Path, startup: float, sets: list[str], named: list[str], template: str = "unije"):
    """`init` with the --set list is refused; the inputs in tmp_path are unchanged and no case is left."""
    before = files_of(tmp_path)
    args = UNIJE if template == "unije" else [a for kv in SMALL for a in ("--set", kv)]
    out = es("init", template, tmp_path / "n", *args, *[a for kv in sets for a in ("--set", kv)])
    check_refused(out, None, {}, named, startup)
    assert files_of(tmp_path) == before, "an input file changed"
    assert not (tmp_path / "n").exists() and not list(tmp_path.glob(".n*")), "a refused init left a folder"


# -- currents and winds (netCDF) ------------------------------------------------------------------

def _set(var: str, **attrs):
    def damage(ds):
        for k, v in attrs.items():
            if v is None:
                ds[var].attrs.pop(k, None)
            else:
                ds[var].attrs[k] = v
    return damage


def _both(*damages):
    def damage(ds):
        for d in damages:
            d(ds)
    return damage


def _strings(ds):
    for v in ("uo", "vo"):
        attrs = {k: a for k, a in ds[v].attrs.items() if k != "_FillValue"}
        ds[v] = (ds[v].dims, np.full(ds[v].shape, "0.2", dtype=object), attrs)


def _time_value(k: int, value: float):
    def damage(ds):
        t = ds["time"].values.copy()
        t[k] = t[k - 1] if value == "same" else value
        ds["time"] = ("time", t, ds["time"].attrs)
    return damage


def _shuffled(ds):
    t = ds["time"].values.copy()
    t[[2, 3]] = t[[3, 2]]
    ds["time"] = ("time", t, ds["time"].attrs)


def _all_fill(ds):
    for v in ("uo", "vo"):
        ds[v].values[:] = ds[v].attrs["_FillValue"]


def _no_times(ds):
    return ds.isel(time=slice(0, 0))


def _no_lonlat(ds):
    return ds.drop_vars(["longitude", "latitude"])


def _one_dimensional(ds):
    for v in ("uo", "vo"):
        attrs = {k: a for k, a in ds[v].attrs.items() if k != "_FillValue"}
        ds[v] = (("time",), np.full(ds.sizes["time"], 0.2), attrs)


def _members(ds):
    for v in ("uo", "vo"):
        ds[v] = ds[v].expand_dims(member=3).copy()
    ds["member"] = ("member", np.arange(3), {"long_name": "ensemble member"})


CURRENTS = [
    ("no units", _both(_set("uo", units=None), _set("vo", units=None)), ["bad.nc", "uo", "no units"]),
    ("units K", _both(_set("uo", units="K"), _set("vo", units="K")), ["bad.nc", "uo", "'K'", "not a speed"]),
    ("units a length", _both(_set("uo", units="m"), _set("vo", units="m")), ["bad.nc", "uo", "'m'", "not a speed"]),
    ("units on one component only", _set("vo", units=None), ["bad.nc", "vo", "no units"]),
    ("velocities as text", _strings, ["bad.nc", "uo", "not numbers"]),
    ("a time NaT", _time_value(2, np.nan), ["bad.nc", "time", "NaT", "index 2"]),
    ("times out of order", _shuffled, ["bad.nc", "time", "not in increasing order", "index 3"]),
    ("a time repeated", _time_value(2, "same"), ["bad.nc", "time", "repeated"]),
    ("time without units", _set("time", units=None), ["bad.nc", "time", "no units"]),
    ("times beyond 2262", _set("time", units="hours since 2300-01-01"), ["bad.nc", "time", "1678..2261"]),
    ("every velocity fill", _all_fill, ["bad.nc", "uo/vo", "no valid value"]),
    ("a time axis of 0 times", _no_times, ["bad.nc", "uo", "'time'", "length 0"]),
    ("lon/lat coordinates missing", _no_lonlat, ["bad.nc", "uo", "'latitude'", "no coordinate variable"]),
    ("standard_name right, shape (time,)", _one_dimensional, ["bad.nc", "uo", "no 1-D longitude axis"]),
    ("an ensemble axis of 3", _members, ["bad.nc", "uo", "'member'"]),
]


@pytest.mark.parametrize("name, damage, named", CURRENTS, ids=[c[0] for c in CURRENTS])
def test_a_bad_current_file_is_refused(tmp_path, startup, name, damage, named):
    good = cmems_currents(tmp_path / "good.nc", 0.2, -0.1)
    bad = _rewrite(good, tmp_path / "bad.nc", damage)
    _init_refused(tmp_path, startup, ["flow.kind=netcdf", f"flow.file={bad}"], named)


def test_a_current_file_in_cm_per_s_is_converted(tmp_path):
    """uo/vo of 20 / -10 cm/s, units cm/s: the case's flow has 0.2236 m/s (times the UTM scale)."""
    good = cmems_currents(tmp_path / "good.nc", 0.2, -0.1)

    def cm(ds):
        for v in ("uo", "vo"):
            x = ds[v].values
            ds[v].values[:] = np.where(x == ds[v].attrs["_FillValue"], x, 100 * x)
            ds[v].attrs["units"] = "cm/s"
    nc = _rewrite(good, tmp_path / "cms.nc", cm)
    out = es("init", "unije", tmp_path / "c", *UNIJE, "--set", "flow.kind=netcdf", "--set", f"flow.file={nc}")
    assert out.returncode == 0, out.stdout + out.stderr
    u = Case(tmp_path / "c").velocity().velocity
    speed = np.hypot(u[..., 0], u[..., 1])
    assert np.isfinite(speed).all()
    np.testing.assert_allclose(speed, np.hypot(0.2, 0.1) * 0.99965, rtol=2e-4)


UNIT_FORMS = [("m s**-1", 1.0), ("cm s-1", 0.01), ("knots", 1852 / 3600), ("km h-1", 1 / 3.6), ("m/s", 1.0)]


@pytest.mark.parametrize("units, factor", UNIT_FORMS, ids=[u for u, _ in UNIT_FORMS])
def test_velocity_units_forms_are_converted_to_m_per_s(tmp_path, units, factor):
    good = cmems_currents(tmp_path / "good.nc", 0.5, -0.25, land=False)
    nc = _rewrite(good, tmp_path / "u.nc", _both(_set("uo", units=units), _set("vo", units=units)))
    g = read_currents(nc)
    assert speed_factor(units) == pytest.approx(factor)
    np.testing.assert_allclose(g.east, 0.5 * factor, rtol=1e-12)
    np.testing.assert_allclose(g.north, -0.25 * factor, rtol=1e-12)


WINDS = [
    ("wind without units", _both(_set("u10", units=None), _set("v10", units=None)), ["era5.nc", "u10", "no units"]),
    ("wind in hPa", _both(_set("u10", units="hPa"), _set("v10", units="hPa")), ["era5.nc", "u10", "'hPa'"]),
]


@pytest.mark.parametrize("name, damage, named", WINDS, ids=[w[0] for w in WINDS])
def test_a_bad_wind_file_is_refused(tmp_path, startup, name, damage, named):
    good = era5_wind(tmp_path / "good.nc", 6.0, 2.0)
    bad = _rewrite(good, tmp_path / "era5.nc", damage)
    _init_refused(tmp_path, startup, ["flow.kind=none", "leeway.object=LIFE-RAFT-DB-10", f"leeway.wind_file={bad}",
                                      "mission.loss_time=2026-07-14T00:00:00Z"], named)


def test_flow_file_naming_a_folder_says_it_is_a_folder(tmp_path, startup):
    (tmp_path / "currents").mkdir()
    _init_refused(tmp_path, startup, ["flow.kind=netcdf", f"flow.file={tmp_path / 'currents'}"],
                  ["currents", "is a folder, not a file"])


# -- GeoJSON ------------------------------------------------------------------------------------

DEEP = 5000


def _deep(path: Path, depth: int = DEEP) -> Path:
    path.write_text('{"type": "FeatureCollection", "features": ' + "[" * depth + "]" * depth + "}")
    return path


def _many_digits(path: Path) -> Path:
    path.write_text('{"type": "Point", "coordinates": [' + "1" * 5000 + ", 44.64]}")
    return path


GEOJSON = [
    ("coastline nested 5000 deep", lambda t: [f"domain.coastline={_deep(t / 'land.geojson')}"],
     ["land.geojson", "brackets nested 5001 deep"]),
    ("base nested 5000 deep", lambda t: [f"mission.base={_deep(t / 'base.geojson')}"],
     ["mission.base", "base.geojson", "brackets nested 5001 deep"]),
    ("target area nested 5000 deep", lambda t: [f"targets.areas=[{{kind: uniform, geojson: {_deep(t / 'area.geojson')}}}]"],
     ["targets.areas.0", "area.geojson", "brackets nested 5001 deep"]),
    ("base with a 5000-digit number", lambda t: [f"mission.base={_many_digits(t / 'base.geojson')}"],
     ["base.geojson", "not valid JSON"]),
]


@pytest.mark.parametrize("name, sets, named", GEOJSON, ids=[g[0] for g in GEOJSON])
def test_a_bad_geojson_file_is_refused(tmp_path, startup, name, sets, named):
    _init_refused(tmp_path, startup, sets(tmp_path), named)


def test_brackets_inside_strings_do_not_count_as_nesting(tmp_path):
    p = tmp_path / "base.geojson"
    p.write_text(json.dumps({"type": "Feature", "properties": {"name": "[" * DEEP + '\\"{' * 100},
                             "geometry": {"type": "Point", "coordinates": [14.3585, 44.64]}}))
    assert geojson.read_geojson_point(p) == (14.3585, 44.64)


def test_a_geojson_file_beyond_the_size_bound_is_refused_unread(tmp_path, monkeypatch):
    p = shutil.copyfile(Path(__file__).parents[1] / "templates/unije/coastline.geojson", tmp_path / "big.geojson")
    monkeypatch.setattr(geojson, "MAX_BYTES", p.stat().st_size - 1)
    with pytest.raises(ValueError, match="big.geojson: [0-9,]+ bytes, more than"):
        geojson.read_land(p)


# -- the process environment --------------------------------------------------------------------

def es_env(*args, **env_extra):
    """`es` with variables added to its environment."""
    env = {"COLUMNS": "200", "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root"),
           **env_extra}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "ergosearch.cli", *map(str, args)], capture_output=True, text=True,
                         env=env, timeout=120)
    out.seconds = time.perf_counter() - t0
    return out


ENVIRONMENT = [
    ("OPENBLAS_NUM_THREADS", "abc"),
    ("NUMBA_NUM_THREADS", "0"),
    ("OMP_NUM_THREADS", "-1"),
    ("OMP_NUM_THREADS", "4,x"),
    ("MKL_NUM_THREADS", "1.5"),
    ("NUMBA_NUM_THREADS", "99999999"),
    ("ERGOSEARCH_THREADS", "many"),
    ("NUMBA_THREADING_LAYER", "fast"),
]


@pytest.mark.parametrize("name, value", ENVIRONMENT, ids=[f"{n}={v}" for n, v in ENVIRONMENT])
def test_a_bad_thread_setting_is_refused_before_any_work(tmp_path, startup, name, value):
    out = es_env("init", "cavity", tmp_path / "n", *[a for kv in SMALL for a in ("--set", kv)], **{name: value})
    check_refused(out, None, {}, [f"{name}={value!r}", "expected"], startup)
    assert not (tmp_path / "n").exists() and list(tmp_path.iterdir()) == []


GOOD_ENVIRONMENT = [("NUMBA_NUM_THREADS", ""), ("OMP_NUM_THREADS", "2,1"), ("OPENBLAS_NUM_THREADS", " 2 ")]


@pytest.mark.parametrize("name, value", GOOD_ENVIRONMENT, ids=[f"{n}={v!r}" for n, v in GOOD_ENVIRONMENT])
def test_a_good_or_empty_thread_setting_is_taken(tmp_path, name, value):
    """An empty value counts as unset (numba would print a parse failure with a traceback); a list
    for OMP_NUM_THREADS and blanks around a number are fine: the command goes on to its own message."""
    out = es_env("run", tmp_path / "none", **{name: value})
    assert out.returncode == 2 and "no such case folder" in out.stderr + out.stdout, out.stderr
    assert "Traceback" not in out.stderr + out.stdout and name not in out.stderr + out.stdout


# -- flow snapshot folders of a case -------------------------------------------------------------

def _snapshots(*names: str, u_as_folder: str | None = None, empty: str | None = None):
    def damage(case: Path) -> None:
        for n in names:
            (case / "constant/flow" / n).mkdir(parents=True)
            shutil.copyfile(case / "0/U", case / "constant/flow" / n / "U")
        if u_as_folder:
            (case / "constant/flow" / u_as_folder / "U").mkdir(parents=True)
        if empty:
            (case / "constant/flow" / empty).mkdir(parents=True)
    return damage


SNAPSHOTS = [
    ("folder nan", _snapshots("0", "nan"), ["constant/flow/nan", "finite number"]),
    ("folder inf", _snapshots("0", "inf"), ["constant/flow/inf", "finite number"]),
    ("folder 1_000", _snapshots("0", "1_000"), ["constant/flow/1_000", "finite number"]),
    ("folder 1e400", _snapshots("0", "1e400"), ["constant/flow/1e400", "finite number"]),
    ("a snapshot without U", _snapshots("0", empty="1"), ["constant/flow/1/U", "missing"]),
    ("U a folder", _snapshots("0", u_as_folder="1"), ["constant/flow/1/U", "a folder"]),
    ("1800 and 1800.0", _snapshots("0", "1800", "1800.0"), ["constant/flow", "1800 and 1800.0", "same time"]),
]


@pytest.mark.parametrize("name, damage, named", SNAPSHOTS, ids=[s[0] for s in SNAPSHOTS])
def test_bad_flow_snapshot_folders_are_refused(cavity, tmp_path, startup, name, damage, named):
    case = tmp_path / "c"
    shutil.copytree(cavity, case)
    _resumable(case)
    damage(case)
    before = files_of(case)
    check_refused(es("run", case), case, before, named, startup)


# -- OpenDrift trajectory files ------------------------------------------------------------------

def _track(path: Path) -> Path:
    rng = np.random.default_rng(5)
    return opendrift_trajectories(path, rng.normal(14.318, 0.003, 60), rng.normal(44.655, 0.002, 60))


def _at_hour_1_no_position(ds):
    for v in ("lon", "lat"):
        ds[v].values[:, 1] = np.nan
    ds["status"].values[:, 1] = ds["status"].attrs["_FillValue"]


def _status_value(v, keep_flags=True):
    def damage(ds):
        ds["status"].values[3, 2] = v
        if not keep_flags:
            ds["status"].attrs.pop("flag_values")
            ds["status"].attrs.pop("flag_meanings")
    return damage


def _swap_values(ds):
    lon, lat = ds["lon"].values.copy(), ds["lat"].values.copy()
    ds["lon"].values[:], ds["lat"].values[:] = lat, lon


def _swap_attrs(ds):
    a, b = dict(ds["lon"].attrs), dict(ds["lat"].attrs)
    ds["lon"].attrs, ds["lat"].attrs = b, a


def _lat_beyond_90(ds):
    ds["lat"].values[7, 0] = 95.0


def _od_time_value(k: int, value: float):
    def damage(ds):
        t = ds["time"].values.copy()
        t[k] = value
        ds["time"] = ("time", t, ds["time"].attrs)
    return damage


def _lon_text(ds):
    attrs = {k: a for k, a in ds["lon"].attrs.items() if k != "_FillValue"}
    ds["lon"] = (ds["lon"].dims, np.full(ds["lon"].shape, "14.3", dtype=object), attrs)


OPENDRIFT = [
    ("no position at the targets' time", _at_hour_1_no_position, ["od.nc", "no particle has a position",
                                                                  "2026-07-14T01:00:00Z"]),
    ("time without units", _set("time", units=None), ["od.nc", "time", "no units"]),
    ("a time NaT", _od_time_value(2, np.nan), ["od.nc", "time", "NaT", "index 2"]),
    ("status out of its flag_values", _status_value(7), ["od.nc", "status holds 7", "flag_values"]),
    ("status negative, no flag_values", _status_value(-1, keep_flags=False), ["od.nc", "status holds -1"]),
    ("lon and lat values swapped", _swap_values, ["od.nc", "look swapped"]),
    ("lon and lat attributes swapped", _swap_attrs, ["od.nc", "look swapped"]),
    ("a latitude of 95", _lat_beyond_90, ["od.nc", "lat", "beyond +-90"]),
    ("lon as text", _lon_text, ["od.nc", "lon", "not degrees"]),
]


@pytest.mark.parametrize("name, damage, named", OPENDRIFT, ids=[o[0] for o in OPENDRIFT])
def test_a_bad_opendrift_file_is_refused(tmp_path, startup, name, damage, named):
    bad = _rewrite(_track(tmp_path / "good.nc"), tmp_path / "od.nc", damage)
    _init_refused(tmp_path, startup, ["targets.source=opendrift", f"targets.file={bad}", "mission.delay=3600"], named)


# counted once each: CURRENTS 15, cm/s through init 1, the conversions of UNIT_FORMS 3 (cm s-1, knots, km h-1;
# m/s and m s**-1 are the plain forms), WINDS 2, GEOJSON 4, brackets in strings and the size bound 2, ENVIRONMENT 8,
# GOOD_ENVIRONMENT 2 (the empty value, the OMP list; blanks around a number were taken before), SNAPSHOTS 7,
# OPENDRIFT 9; flow.file naming a folder 1
N_FAULTS = 54
