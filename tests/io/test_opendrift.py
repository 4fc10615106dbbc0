"""Targets and m0 from an OpenDrift/Leeway trajectory file."""

import numpy as np
import pytest
import shapely
import xarray as xr
from datafiles import SMALL_UNIJE, T0, opendrift_trajectories
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.rules import domain_from_settings
from ergosearch.cli import app
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.opendrift import ASHORE, IN_WATER, KERNEL_CUTOFF, OUTSIDE, kde_density, read_particles, silverman_bandwidth
from ergosearch.products import write_run_products

LAND = (14.3627, 44.6608)  # on Losinj, inside the unije box


def particles(n_main=250, n_second=40, seed=3):
    rng = np.random.default_rng(seed)
    lon = np.concatenate([rng.normal(14.318, 0.004, n_main), rng.normal(14.300, 0.002, n_second),
                          LAND[0] + rng.uniform(-3e-4, 3e-4, 5), np.full(5, 14.55)])  # 5 on land, 5 far east
    lat = np.concatenate([rng.normal(44.655, 0.003, n_main), rng.normal(44.625, 0.002, n_second),
                          LAND[1] + rng.uniform(-3e-4, 3e-4, 5), np.full(5, 44.62)])
    return lon, lat


@pytest.fixture(scope="module")
def track(tmp_path_factory):
    """A 6 h Leeway-like file (hourly), 300 particles drifting east-south-east; particles 0..9 strand at 2 h."""
    lon, lat = particles()
    path = tmp_path_factory.mktemp("od") / "leeway.nc"
    return opendrift_trajectories(path, lon, lat, deactivate={i: 2 for i in range(10)})


@pytest.fixture(scope="module")
def case(track, tmp_path_factory):
    return build_case("unije", tmp_path_factory.mktemp("odc") / "c",
                      [*SMALL_UNIJE, "targets.source=opendrift", f"targets.file={track}", "targets.count=200"])


def file_positions(track, k):
    with xr.open_dataset(track) as ds:
        return ds.lon.values[:, k].astype(float), ds.lat.values[:, k].astype(float), ds.status.values[:, k]


def test_particles_at_an_output_time_and_between_two(track):
    lon3, lat3, st3 = file_positions(track, 3)
    p = read_particles(track, T0 + np.timedelta64(3, "h"))
    active = np.isfinite(lon3) & (st3 == 0)
    assert p.n_total == 300 and p.n_inactive == 10 == (~active).sum()
    np.testing.assert_array_equal(p.lon, lon3[active])
    np.testing.assert_array_equal(p.lat, lat3[active])
    lon4, lat4, _ = file_positions(track, 4)
    q = read_particles(track, T0 + np.timedelta64(210, "m"))  # 3.5 h: halfway
    np.testing.assert_allclose(q.lon, 0.5 * (lon3 + lon4)[active], rtol=0, atol=1e-12)
    np.testing.assert_allclose(q.lat, 0.5 * (lat3 + lat4)[active], rtol=0, atol=1e-12)
    # at 1 h the stranded ones were still active
    assert read_particles(track, T0 + np.timedelta64(1, "h")).n_inactive == 0


def test_the_search_starts_from_the_files_particles(case, track):
    c = Case(case.path)
    s = c.settings
    assert s["mission"]["loss_time"] == "2026-07-14T00:00:00Z", "the file's first time is the loss"
    assert s["targets"]["file"] == "leeway.nc" and (c.path / "constant/leeway.nc").is_file()
    assert c.targets_time == s["mission"]["delay"] == 10800.0
    # the file's positions at the search start (3 h), projected, those in the water kept
    lon3, lat3, st3 = file_positions(track, 3)
    ok = np.isfinite(lon3) & (st3 == 0)
    dom = domain_from_settings(s, c.path / "constant")
    x, y = dom.projection.to_xy(lon3[ok], lat3[ok])
    wet = shapely.contains_xy(dom.water, x, y)
    xy, place, _ = c.target_positions()
    np.testing.assert_allclose(xy[place == IN_WATER], np.column_stack([x[wet], y[wet]]), rtol=0, atol=1e-6)
    inside = shapely.contains_xy(dom.outer, x, y)
    assert (~inside).sum() == 5 and (inside & ~wet).sum() >= 5
    # all 300 are kept: the 10 the file stranded at 2 h at their last position, ashore
    assert len(xy) == 300
    assert np.count_nonzero(place == OUTSIDE) == 5
    assert np.count_nonzero(place == ASHORE) == (inside & ~wet).sum() + 10
    lon2, lat2, _ = file_positions(track, 2)
    gx, gy = dom.projection.to_xy(lon2[:10], lat2[:10])
    np.testing.assert_allclose(xy[-10:], np.column_stack([gx, gy]), rtol=0, atol=1e-6)
    note = dict(case.notes)["targets"]
    assert "leeway.nc at 2026-07-14T03:00:00Z (t = 10800 s): 300 of 300 particles seeded" in note
    assert f"{wet.sum()} in the water ({100 * wet.sum() / 300:.1f} %, m0)" in note
    assert f"5 outside the domain ({100 * 5 / 300:.1f} %, booked as outflow)" in note
    assert "the drift model stranded 10 and deactivated 0" in note
    # drawn for the search: targets.count of them, without replacement (or all, and the rest again)
    some, where, _ = c.target_positions(200, np.random.default_rng(1))
    from collections import Counter
    assert len(some) == 200 and len(where) == 200
    assert not Counter(map(tuple, some)) - Counter(map(tuple, xy)), "without replacement (5 share a position)"
    many, _, _ = c.target_positions(1000, np.random.default_rng(1))
    assert len(many) == 1000 and {tuple(p) for p in many} == {tuple(p) for p in xy}


def test_m0_is_the_particles_density(case):
    c = Case(case.path)
    m0, a = c.m0, c.mesh.cell_areas
    xy, place, _ = c.target_positions()
    xy = xy[place == IN_WATER]
    # each of the 300 particles carries 1/300: m0 holds the water's share, not a renormalised 1
    assert abs(np.dot(m0, a) - len(xy) / 300) <= 1e-12 and m0.min() >= 0
    cells = c.mesh.cell_centres[:, :2]
    main = xy[np.linalg.norm(xy - np.median(xy, axis=0), axis=1) < 1500]
    peak = cells[np.argmax(m0)]
    assert np.linalg.norm(peak - main.mean(axis=0)) < 400, "m0 peaks where the particles are"
    h = silverman_bandwidth(xy, 200.0)
    d = np.min(np.hypot((cells[:, None, 0] - xy[None, :, 0]) / h[0], (cells[:, None, 1] - xy[None, :, 1]) / h[1]), axis=1)
    assert np.all(m0[d > KERNEL_CUTOFF] == 0) and np.all(m0[d < 1] > 0)
    assert "bandwidth" in dict(case.notes)["m0"]


def test_kde_is_a_normalised_gaussian_with_the_documented_bandwidth():
    g = np.arange(-2000.0, 2001.0, 20.0)
    gx, gy = np.meshgrid(g, g)
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    area = np.full(len(cells), 400.0)
    m = kde_density(np.array([[10.0, -30.0]]), cells, area, (150.0, 100.0))
    assert abs(m @ area - 1) <= 1e-12 and m.min() >= 0
    r2 = ((cells[:, 0] - 10) / 150) ** 2 + ((cells[:, 1] + 30) / 100) ** 2
    exact = np.exp(-0.5 * r2) / (2 * np.pi * 150 * 100)
    inner = r2 < 9
    assert np.abs(m[inner] / exact[inner] - 1).max() < 2e-3  # the truncation at 4 h and the grid sum
    # Silverman: sigma n^(-1/6) per axis, at least the floor
    pts = np.random.default_rng(0).normal(0, [300.0, 50.0], size=(4096, 2))
    hx, hy = silverman_bandwidth(pts, 20.0)
    assert hx == pytest.approx(300 * 4096 ** (-1 / 6), rel=0.05) and hy == 20.0


def test_bad_trajectory_files(tmp_path, track):
    bad = tmp_path / "nolonlat.nc"
    xr.Dataset({"x": (("trajectory", "time"), np.zeros((2, 3)))},
               coords={"time": T0 + np.arange(3) * np.timedelta64(1, "h")}).to_netcdf(bad)
    args = [*SMALL_UNIJE, "targets.source=opendrift"]
    with pytest.raises(CaseFileError, match=r"nolonlat\.nc: no lon/lat variables \(looked for lon/longitude and "
                                             r"lat/latitude.*the file has: x"):
        build_case("unije", tmp_path / "a", [*args, f"targets.file={bad}"])
    with pytest.raises(CaseFileError, match=r"leeway\.nc: the trajectories cover 2026-07-14T00:00:00Z to "
                                             r"2026-07-14T06:00:00Z, but the targets are wanted at 2026-07-14T08:20:00Z"):
        build_case("unije", tmp_path / "a", [*args, f"targets.file={track}", "mission.delay=30000"])
    with pytest.raises(CaseFileError, match=r"leeway\.nc: the trajectories cover .* wanted at 2026-07-13T23:00:00Z"):
        build_case("unije", tmp_path / "a", [*args, f"targets.file={track}", "targets.time=2026-07-13T23:00:00Z"])
    dry = opendrift_trajectories(tmp_path / "dry.nc", np.full(4, LAND[0]), np.full(4, LAND[1]), (0.0, 0.0))
    with pytest.raises(CaseFileError, match=r"dry\.nc: no particle in the water at 2026-07-14T03:00:00Z: of 4, "
                                             r"0 inactive \(0 not seeded yet\), 4 ashore, 0 outside the domain"):
        build_case("unije", tmp_path / "a", [*args, f"targets.file={dry}"])
    runner = CliRunner()
    out = runner.invoke(app, ["init", "unije", str(tmp_path / "b"), *[v for a in args for v in ("--set", a)],
                              "--set", f"targets.file={dry}"])
    assert out.exit_code == 2 and "dry.nc: no particle in the water" in out.output and "Traceback" not in out.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dry.nc", "nolonlat.nc"], "no case folder is left"


def test_a_replaced_m0_cannot_match_the_files_particles(case, tmp_path):
    """0/m replaced in an OpenDrift case: targets taken from the particles would not be drawn from
    m0, so a run refuses (and says what to do); with targets.source m0 they come from 0/m."""
    import shutil

    from ergosearch.case.foamfiles import DIM_M, boundary_m
    from ergosearch.domain.terms import SettingsError
    from ergosearch.io.foamio import write_field
    from ergosearch.search.runsetup import target_origin

    own = tmp_path / "own"
    shutil.copytree(case.path, own)
    c = Case(own)
    s = c.settings
    dom = domain_from_settings(s, c.layout.constant)
    assert target_origin(c, s, dom)[0] == "opendrift"
    write_field(c.layout.m0, np.ones(c.mesh.n_cells), boundary_m(c.mesh), DIM_M, location="0")
    c = Case(own)
    with pytest.raises(SettingsError, match="not the density of the OpenDrift particles"):
        target_origin(c, s, dom)
    r = CliRunner().invoke(app, ["run", str(own), "--set", "control.duration=30"])
    assert r.exit_code == 2 and "targets.source" in r.output
    s2 = dict(s, targets=dict(s["targets"], source="m0"))
    assert target_origin(c, s2, dom)[0] == "m0"


def test_a_backtracking_file_is_read_in_time_order(tmp_path):
    """OpenDrift run backwards (negative time step) writes its times descending: the particles at a
    clock time are the same as in the forward file, and its earliest time is the estimated loss."""
    from datafiles import opendrift_trajectories

    rng = np.random.default_rng(2)
    lon0, lat0 = 14.33 + 0.002 * rng.standard_normal(50), 44.64 + 0.002 * rng.standard_normal(50)
    fwd = opendrift_trajectories(tmp_path / "fwd.nc", lon0, lat0)
    with xr.open_dataset(fwd) as ds:
        back = ds.isel(time=slice(None, None, -1)).load()
    back.to_netcdf(tmp_path / "back.nc", encoding={"time": {"units": "seconds since 1970-01-01 00:00:00",
                                                            "dtype": "float64"}})
    when = T0 + np.timedelta64(150, "m")
    a, b = read_particles(fwd, when), read_particles(tmp_path / "back.nc", when)
    np.testing.assert_array_equal(a.lon, b.lon)
    np.testing.assert_array_equal(a.lat, b.lat)
    from ergosearch.io.opendrift import first_time
    assert first_time(tmp_path / "back.nc") == T0
    shuffled = xr.open_dataset(fwd).isel(time=[0, 2, 1, 3]).load()
    shuffled.to_netcdf(tmp_path / "shuffled.nc")
    with pytest.raises(CaseFileError, match="shuffled.nc: the output times are neither increasing nor decreasing"):
        read_particles(tmp_path / "shuffled.nc", when)


def test_m_nc_starts_at_the_targets_time_not_at_the_loss(case, tmp_path):
    """0/m holds the density at the targets' time (3 h after the loss): m.nc's first slice is stamped
    then, not at the loss (t = 0)."""
    import shutil

    import netCDF4

    from ergosearch.products.exports import write_m_netcdf
    from ergosearch.search.loop import Search, effective_settings

    path = tmp_path / "c"
    shutil.copytree(case.path, path)
    c = Case(path)
    Search(c, effective_settings(c, None, ["control.duration=11400"])).run(
        restart=True, products=write_run_products)  # 10 min of search
    out = write_m_netcdf(path, tmp_path / "m.nc")
    with netCDF4.Dataset(out) as ds:
        t = netCDF4.num2date(ds["time"][:], ds["time"].units, only_use_cftime_datetimes=False)
        assert str(t[0])[:19] == "2026-07-14 03:00:00"
        assert np.all(np.diff(ds["time"][:]) > 0)


def test_the_probability_lost_before_the_search_stays_in_the_budget(case, tmp_path):
    """Of 300 particles, 5 are outside the box and some ashore at the search start: their shares
    start in outflow and stranded (not renormalised away), eta starts at 0, the budget sums to 1
    at every step, and the targets are drawn from all particles, so kappa cannot exceed the share
    in the water."""
    import shutil

    from ergosearch.case.output import read_csv
    from ergosearch.search.loop import Search, effective_settings

    path = tmp_path / "c"
    shutil.copytree(case.path, path)
    c = Case(path)
    _, place, _ = c.target_positions()
    out, ashore, water = (np.count_nonzero(place == k) / 300 for k in (OUTSIDE, ASHORE, IN_WATER))
    assert out == 5 / 300 and ashore >= 15 / 300
    Search(c, effective_settings(c, None, ["control.duration=11400"])).run(restart=True, products=write_run_products)
    m = read_csv(path / "postProcessing/metrics.csv")
    assert m["time"][0] == 10800.0
    assert m["eta"][0] == pytest.approx(0.0, abs=1e-12) and m["detected"][0] == 0.0
    assert m["outflow"][0] == pytest.approx(out, abs=1e-12) and m["stranded"][0] == pytest.approx(ashore, abs=1e-12)
    assert m["remaining"][0] == pytest.approx(water, abs=1e-12)
    np.testing.assert_allclose(m["detected"] + m["outflow"] + m["stranded"] + m["remaining"], 1.0, atol=1e-12)
    # eta is what the search took out of the water since it started (detected + outflow since then)
    np.testing.assert_allclose(m["eta"], m["detected"] + m["outflow"] - out, atol=1e-12)
    assert np.all(np.diff(m["stranded"]) == 0), "m cannot strand during the run (no flux through the coast)"
    import csv
    with (path / "postProcessing/targets.csv").open() as f:
        rows = list(csv.DictReader(f))
    st = np.array([int(r["status"]) for r in rows])
    det = np.array([int(r["detected"]) for r in rows])
    # 200 targets drawn from all 300 particles: some start out or stranded, and are never detected
    assert len(st) == 200 and np.count_nonzero(st == 3) > 0 and np.count_nonzero(st == 2) >= 0
    assert m["kappa"][-1] <= 1 - np.count_nonzero(st == 3) / 200
    assert np.all(det[st == 3] == 0)
