"""A file written by the real OpenDrift Leeway model (1.14, tests/data/opendrift/leeway_piw1.nc, its
provenance beside it): 2000 persons in the water (PIW-1), a constant current of 0.1 m/s toward the
east and a 10 m/s wind toward the north, 6 h. ergosearch reads its particles and their own Leeway
coefficients, and its equations move each object as OpenDrift moved it."""

from pathlib import Path

import numpy as np
import pyproj
import pytest
import xarray as xr

from ergosearch.io.opendrift import read_particles
from ergosearch.physics.leeway import LeewayEnsemble, leeway_class

FILE = Path(__file__).parents[1] / "data/opendrift/leeway_piw1.nc"
T0 = np.datetime64("2026-07-14T00:00:00", "ns")
LON0, LAT0 = 14.33, 44.64
GEOD = pyproj.Geod(ellps="WGS84")


def test_the_files_particles_and_their_coefficients_are_read():
    p = read_particles(FILE, T0 + np.timedelta64(3, "h"))
    assert p.n_total == 2000 and p.n_inactive == 0 and len(p.lon) == 2000
    assert p.leeway is not None
    with xr.open_dataset(FILE) as ds:
        np.testing.assert_array_equal(p.leeway["eps_d"], ds.downwind_eps.values[:, 3].astype(float))
        np.testing.assert_array_equal(p.leeway["cw_slope"], ds.crosswind_slope.values[:, 3].astype(float))
        np.testing.assert_array_equal(p.leeway["side"], ds.orientation.values[:, 3].astype(float))
    assert np.allclose(p.leeway["dw_slope"], 0.96) and set(np.round(np.abs(p.leeway["cw_slope"]), 6)) == {0.54}


def test_each_object_moves_by_ergosearchs_equations_as_opendrift_moved_it():
    """The objects that kept their side for the 6 h: their position after 6 h is the start moved by
    6 h x (current + ergosearch's leeway of their own coefficients), along the WGS84 ellipsoid."""
    with xr.open_dataset(FILE) as ds:
        lon, lat = ds.lon.values.astype(float), ds.lat.values.astype(float)
        slope = ds.crosswind_slope.values.astype(float)
        coef = {k: ds[v].values[:, 0].astype(float) for k, v in (
            ("eps_d", "downwind_eps"), ("eps_c", "crosswind_eps"), ("cw_slope", "crosswind_slope"),
            ("cw_offset", "crosswind_offset"), ("side", "orientation"))}
    steady = np.all(slope == slope[:, :1], axis=1)
    assert steady.sum() > 1200  # about 1 - (1 - e^{-2 r 6h}) / 2 of them... most
    ens = LeewayEnsemble.from_particles(leeway_class("PIW-1"), coef, np.arange(2000), 0.04)
    v = ens.velocity(np.arange(2000), np.tile([0.0, 10.0], (2000, 1))) + np.array([0.1, 0.0])
    de, dn = 21600.0 * v[:, 0], 21600.0 * v[:, 1]
    az = np.degrees(np.arctan2(de, dn))
    elon, elat, _ = GEOD.fwd(np.full(2000, LON0), np.full(2000, LAT0), az, np.hypot(de, dn))
    _, _, miss = GEOD.inv(elon, elat, lon[:, -1], lat[:, -1])
    miss = miss[steady]
    assert np.median(miss) < 1.0 and np.percentile(miss, 95) < 10.0, (np.median(miss), np.percentile(miss, 95))
    # the crosswind goes where OpenDrift puts it: orientation 0 (slope +0.54) to the west of a northward wind
    e_off = np.array([GEOD.inv(LON0, LAT0, lon[i, -1], LAT0)[2] * np.sign(lon[i, -1] - LON0) for i in range(2000)])
    west = e_off[steady & (coef["side"] == 0)].mean() - 2160.0
    assert west < -800


def test_opendrift_s_spread_after_6_h_is_the_published_coefficients_spread():
    """The ensemble's statistics after 6 h, in metres on the ellipsoid, against the moments of the Leeway
    equations with PIW-1's published coefficients (physics.leeway; derived independently in
    tests/search/test_leeway_drift.py): within the sampling error of 2000 objects."""
    from ergosearch.physics.leeway import jibe_rate

    with xr.open_dataset(FILE) as ds:
        lon, lat = ds.lon.values[:, -1].astype(float), ds.lat.values[:, -1].astype(float)
    _, _, dy = GEOD.inv(np.full(2000, LON0), np.full(2000, LAT0), np.full(2000, LON0), lat)
    dy *= np.sign(lat - LAT0)
    _, _, dx = GEOD.inv(np.full(2000, LON0), lat, lon, lat)
    dx *= np.sign(lon - LON0)
    mean_d, mean_c, var_d, var_c = leeway_class("PIW-1").displacement_moments(10.0, 21600.0, jibe_rate(0.04))
    se_d, se_c = np.sqrt(var_d / 2000), np.sqrt(var_c / 2000)
    assert abs(dy.mean() - mean_d) < 4 * se_d
    assert abs(dx.mean() - 2160.0 + mean_c) < 4 * se_c  # the current: 0.1 m/s x 6 h east
    assert dy.std() == pytest.approx(np.sqrt(var_d), rel=0.05)  # about 3 sampling errors of a std
    assert dx.std() == pytest.approx(np.sqrt(var_c), rel=0.05)


def test_a_case_from_the_real_file_takes_its_objects_coefficients(tmp_path):
    from datafiles import SMALL_UNIJE

    from ergosearch.case.builder import build_case
    from ergosearch.case.folder import Case
    from ergosearch.search.loop import Search, effective_settings

    c = build_case("unije", tmp_path / "c", [*SMALL_UNIJE, "targets.source=opendrift", f"targets.file={FILE}",
                                              "targets.count=300", "leeway.object=PIW-1", "leeway.wind=[0, 10]",
                                              "control.duration=11400"])
    case = Case(c.path)
    assert case.settings["mission"]["loss_time"] == "2026-07-14T00:00:00Z" and case.targets_time == 10800.0
    search = Search(case, effective_settings(case, None, []))
    assert search.setup.file_leeway is not None
    search.reset()
    with xr.open_dataset(FILE) as ds:
        eps = ds.downwind_eps.values[:, 3].astype(float)
    # each target is the particle at its position, with that particle's coefficients
    p = read_particles(FILE, T0 + np.timedelta64(3, "h"))
    x, y = search.setup.domain.projection.to_xy(p.lon, p.lat)
    water = np.flatnonzero(search.world.targets.status == 0)
    d = np.hypot(search.world.targets.xy[water, None, 0] - x[None], search.world.targets.xy[water, None, 1] - y[None])
    assert d.min(axis=1).max() < 1e-6
    # (several particles can share a position only by chance; their coefficients then all fit)
    for i, j in zip(water, d.argmin(axis=1)):
        same = np.flatnonzero(d[list(water).index(i)] < 1e-6)
        assert np.any(np.isclose(search.world.leeway.eps_d[i], eps[same], atol=1e-5))
    assert search.setup.forcing.members is not None and search.setup.forcing.members.residual_D(11000.0, 60.0) > 0
    summary = search.run(restart=True)
    assert summary.time == 11400.0
    # the same case told the objects are rafts is refused, naming the file's class
    from ergosearch.domain.terms import SettingsError
    with pytest.raises(SettingsError, match="Leeway objects of class PIW-1, not LIFE-RAFT-DB-10"):
        Search(case, effective_settings(case, None, ["leeway.object=LIFE-RAFT-DB-10"]))


def test_between_two_output_times_the_coefficients_are_the_earlier_times():
    """At 3.5 h the positions are interpolated; the coefficients (a jibe flips the slope) are those of
    3 h, the last output time at or before (a jibe between output times is not known)."""
    p = read_particles(FILE, T0 + np.timedelta64(210, "m"))
    with xr.open_dataset(FILE) as ds:
        s3, s4 = ds.crosswind_slope.values[:, 3].astype(float), ds.crosswind_slope.values[:, 4].astype(float)
        lon3, lon4 = ds.lon.values[:, 3].astype(float), ds.lon.values[:, 4].astype(float)
    assert np.any(s3 != s4), "some jibed between 3 h and 4 h"
    np.testing.assert_array_equal(p.leeway["cw_slope"], s3)
    np.testing.assert_allclose(p.lon, 0.5 * (lon3 + lon4), rtol=0, atol=1e-9)
