"""Currents from CF-netCDF files (Copernicus Marine uo/vo, CF standard names) on the case's mesh."""

import numpy as np
import pyproj
import pytest
from datafiles import SMALL_UNIJE, T0, cf_currents, cmems_currents
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.cli import app
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.cfcurrents import read_currents
from ergosearch.physics.flow import imbalance, interpolate_to_faces, uniform_flux

SMALL_CAVITY = ["mesh.fvm_cell_size=0.05", "mesh.fem_size=0.1"]


def unije(tmp_path, nc, *extra, name="u"):
    return build_case("unije", tmp_path / name, [*SMALL_UNIJE, "flow.kind=netcdf", f"flow.file={nc}", *extra])


def expected_xy(c, east, north):
    """The case-frame velocity of an (east, north) current at the cell centres, from pyproj's own
    grid convergence and scale factor (independent of ergosearch's Jacobian)."""
    xy = c.mesh.cell_centres[:, :2]
    lon, lat = pyproj.Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(xy[:, 0], xy[:, 1])
    f = pyproj.Proj("EPSG:32633").get_factors(lon, lat)
    g, k = np.radians(f.meridian_convergence), f.parallel_scale  # conformal: parallel = meridional scale
    return k * (east * np.cos(g) - north * np.sin(g)), k * (east * np.sin(g) + north * np.cos(g))


def test_a_uniform_current_gives_the_uniform_flux_on_a_metric_mesh(tmp_path):
    # a rectangle domain has no projection: the file's lon/lat are the case's metres
    nc = cmems_currents(tmp_path / "u.nc", 0.02, -0.01, hours=[0, 1], lon=np.linspace(-0.1, 1.1, 7),
                        lat=np.linspace(-0.1, 1.1, 5), land=False)
    rep = build_case("cavity", tmp_path / "c", [*SMALL_CAVITY, "flow.kind=netcdf", f"flow.file={nc}",
                                               "flow.project=false", "control.duration=3600"])
    c = Case(rep.path)
    u = c.velocity().velocity
    assert u.shape == (2, c.mesh.n_cells, 3)
    np.testing.assert_allclose(u[..., :2], np.broadcast_to([0.02, -0.01], u[..., :2].shape), rtol=0, atol=1e-17)
    flux, frep = c.fluxes()
    ref = uniform_flux(c.mesh, (0.02, -0.01))
    assert np.abs(flux - ref).max() <= 1e-15 * np.abs(ref).max()
    assert frep.before == frep.after > 0.1, "unprojected: a uniform flow into walls is reported as it is"
    assert (c.path / "constant/u.nc").is_file() and c.settings["flow"]["file"] == "u.nc"


def test_copernicus_file_on_unije_turns_with_the_grid_and_fills_the_coast(tmp_path):
    nc = cmems_currents(tmp_path / "cmems.nc", 0.2, -0.1)
    rep = unije(tmp_path, nc)
    c = Case(rep.path)
    snaps = c.velocity()
    np.testing.assert_array_equal(snaps.times, np.arange(0, 21601, 3600.0))  # 0..6 h: the 7 h file time is not needed
    ex, ey = expected_xy(c, 0.2, -0.1)
    for u in snaps.velocity:
        assert np.isfinite(u).all()
        assert np.abs(u[:, 0] - ex).max() <= 1e-10 and np.abs(u[:, 1] - ey).max() <= 1e-10
    # the face fluxes before projection are the interpolation of that field; after it, divergence-free
    f0 = interpolate_to_faces(c.mesh, snaps.velocity[0])
    flux, frep = c.fluxes()
    assert imbalance(c.mesh, f0) == pytest.approx(frep.before)
    assert frep.before > 0.1 and frep.after <= 1e-12
    assert imbalance(c.mesh, flux[0]) <= 1e-12
    notes = dict(rep.notes)
    assert "uo/vo" in notes["currents"] and "cells next to land" in notes["currents"]
    assert c.settings["mission"]["loss_time"] == "2026-07-14T00:00:00Z", "the file's first time is the loss"
    # the file's grid (1/24 deg) is coarser than the channel: many cells have land nodes around
    assert rep.max_speed == pytest.approx(np.hypot(0.2, 0.1) * 0.99964, rel=2e-4)


def test_linear_in_time_file_gives_the_right_snapshots(tmp_path):
    # u = 0.1 + 0.02 h, v = -0.05 h (h: hours from the file's start); loss at 00:30: t = 0 is
    # interpolated between the first two file times, the others are the file's times
    nc = cmems_currents(tmp_path / "lin.nc", lambda h, lo, la: 0.1 + 0.02 * h + 0 * lo,
                        lambda h, lo, la: -0.05 * h + 0 * lo, hours=range(6))
    rep = unije(tmp_path, nc, "mission.loss_time=2026-07-14T00:30:00Z", "control.duration=9000")
    c = Case(rep.path)
    snaps = c.velocity()
    np.testing.assert_array_equal(snaps.times, [0.0, 1800.0, 5400.0, 9000.0])  # 00:30, 01:00, 02:00, 03:00
    for t, u in zip(snaps.times, snaps.velocity):
        h = 0.5 + t / 3600.0
        ex, ey = expected_xy(c, 0.1 + 0.02 * h, -0.05 * h)
        assert np.abs(u[:, 0] - ex).max() <= 1e-10 and np.abs(u[:, 1] - ey).max() <= 1e-10, t
    assert c.settings["mission"]["loss_time"] == "2026-07-14T00:30:00Z"


def test_cf_standard_names_lon_lat_descending_and_bilinear(tmp_path):
    # linear in lon and lat: bilinear interpolation reproduces it exactly
    east = lambda t, lo, la: 0.1 + 2.0 * (lo - 14.3) + 0 * t
    north = lambda t, lo, la: -0.05 + 3.0 * (la - 44.6) + 0 * t
    nc = cf_currents(tmp_path / "hfr.nc", east, north)
    g = read_currents(nc)
    assert g.names == ("u", "v") and g.lat[0] < g.lat[-1] and g.times[0] == T0
    c = Case(unije(tmp_path, nc).path)
    u = c.velocity().velocity
    xy = c.mesh.cell_centres[:, :2]
    lon, lat = pyproj.Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(xy[:, 0], xy[:, 1])
    ex, ey = expected_xy(c, east(0, lon, lat), north(0, lon, lat))
    assert np.abs(u[0, :, 0] - ex).max() <= 1e-10 and np.abs(u[0, :, 1] - ey).max() <= 1e-10
    # packed shorts (scale_factor) are decoded by xarray
    packed = read_currents(cf_currents(tmp_path / "packed.nc", east, north, dtype="int16"))
    assert np.abs(packed.east - g.east).max() <= 0.0005 + 1e-12


def test_projection_can_be_switched_off(tmp_path):
    nc = cmems_currents(tmp_path / "cmems.nc", 0.2, -0.1)
    c = Case(unije(tmp_path, nc, "flow.project=false").path)
    flux, rep = c.fluxes()
    np.testing.assert_array_equal(flux[0], interpolate_to_faces(c.mesh, c.velocity().velocity[0]))
    assert rep.before == rep.after > 0.1


def test_bad_current_files_name_the_file_and_what_is_wrong(tmp_path):
    import xarray as xr

    no_vars = tmp_path / "wind.nc"
    xr.Dataset({"eastward_wind": (("lat", "lon"), np.zeros((2, 2)), {"standard_name": "eastward_wind"})},
               coords={"lat": [44.5, 44.8], "lon": [14.2, 14.5]}).to_netcdf(no_vars)
    with pytest.raises(CaseFileError, match=r"wind\.nc: no recognisable current variables: looked for standard_name "
                                             r"eastward_sea_water_velocity \+ northward_sea_water_velocity.*uo \+ vo; "
                                             r"the file has: eastward_wind"):
        read_currents(no_vars)
    small = cmems_currents(tmp_path / "small.nc", 0.1, 0.0, lon=[14.30, 14.34], lat=[44.60, 44.65], land=False)
    with pytest.raises(CaseFileError, match=r"small\.nc: the current grid does not cover the domain: the file covers "
                                             r"lon \[14\.3000, 14\.3400\] lat \[44\.6000, 44\.6500\], the domain's cells "
                                             r"lie in lon \[14\.27\d\d, 14\.37\d\d\] lat \[44\.57\d\d, 44\.[67]\d+\]"):
        unije(tmp_path, small)
    short = cmems_currents(tmp_path / "short.nc", 0.1, 0.0, hours=range(3))
    with pytest.raises(CaseFileError, match=r"short\.nc: the current covers 2026-07-14T00:00:00Z to "
                                             r"2026-07-14T02:00:00Z, but the mission needs 2026-07-14T00:00:00Z .* to "
                                             r"2026-07-14T05:55:00Z \(\+ control.duration = 21300 s\)"):
        unije(tmp_path, short)
    with pytest.raises(CaseFileError, match=r"short\.nc: the current covers .* the mission needs 2026-07-13T23:00:00Z"):
        unije(tmp_path, short, "mission.loss_time=2026-07-13T23:00:00Z", "control.duration=600")
    junk = tmp_path / "junk.nc"
    junk.write_bytes(b"this is not netCDF\n" * 10)
    with pytest.raises(CaseFileError, match=r"junk\.nc: cannot be read as netCDF"):
        unije(tmp_path, junk)
    with pytest.raises(CaseFileError, match=r"nothere\.nc: file is missing \(flow\.file\)"):
        unije(tmp_path, tmp_path / "nothere.nc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.nc", "short.nc", "small.nc", "wind.nc"]


def test_cli_init_with_a_current_file_and_its_errors(tmp_path):
    nc = cmems_currents(tmp_path / "currents.nc", 0.2, -0.1)
    runner = CliRunner()
    small = [a for kv in SMALL_UNIJE for a in ("--set", kv)]
    out = runner.invoke(app, ["init", "unije", str(tmp_path / "ok"), *small, "--set", "flow.kind=netcdf",
                              "--set", f"flow.file={nc}"])
    assert out.exit_code == 0, out.output
    assert "7 snapshot(s)" in out.output and (tmp_path / "ok/constant/flow/21600/U").is_file()
    bad = runner.invoke(app, ["init", "unije", str(tmp_path / "bad"), *small, "--set", "flow.kind=netcdf", "--set",
                              f"flow.file={nc}", "--set", "control.duration=36000"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert "currents.nc: the current covers" in bad.output
    assert not (tmp_path / "bad").exists() and not list(tmp_path.glob(".bad*"))


def test_a_file_subset_exactly_to_the_box_is_taken(tmp_path):
    """`copernicusmarine subset` returns the nodes inside the box, the outer ones on its edges: the
    cells within half a grid cell outside them take the edge's values."""
    lon = np.linspace(14.27, 14.38, 12)   # the template's box, edge to edge
    lat = np.linspace(44.57, 44.70, 14)
    nc = cmems_currents(tmp_path / "subset.nc", 0.1, 0.05, lon=lon, lat=lat)
    c = Case(unije(tmp_path, nc).path)
    assert np.isfinite(c.velocity().velocity).all()
    far = cmems_currents(tmp_path / "small.nc", 0.1, 0.05, lon=np.linspace(14.29, 14.38, 12), lat=lat)
    with pytest.raises(CaseFileError, match="small.nc: the current grid does not cover"):
        unije(tmp_path, far, name="v")  # 0.02 deg (1.6 km) short in the west: more than half a cell


def test_an_empty_hour_is_filled_from_its_neighbours_and_reported(tmp_path):
    """One HF-radar hour with no valid value: linear in time between the hours around it."""
    east = lambda h, LON, LAT: np.full_like(LON, np.nan) if h == 3 else 0.1 + 0.02 * h + 0 * LON  # noqa: E731
    nc = cmems_currents(tmp_path / "gap.nc", east, 0.0)
    rep = unije(tmp_path, nc)
    notes = dict(rep.notes)
    assert "1 empty file time(s) filled in time from their neighbours (2026-07-14T03:00:00Z)" in notes["currents"]
    grid = read_currents(nc)
    assert grid.filled == ("2026-07-14T03:00:00Z",)
    ok = np.isfinite(grid.east[2]) & np.isfinite(grid.east[4])
    np.testing.assert_allclose(grid.east[3][ok], 0.5 * (grid.east[2][ok] + grid.east[4][ok]))
    # an empty first hour has no neighbour before it: the mission that needs it is refused, naming it
    first = cmems_currents(tmp_path / "first.nc", lambda h, LON, LAT: np.full_like(LON, np.nan) if h == 0
                           else 0.1 + 0 * LON, 0.0)
    with pytest.raises(CaseFileError, match=r"first.nc: uo/vo at 2026-07-14T00:00:00Z has no valid \(water\) value"):
        unije(tmp_path, first, name="w")
