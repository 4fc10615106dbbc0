"""Leeway drift in a run, against the Leeway equations (as OpenDrift applies them) with numbers
derived here from the published coefficients of a person in the water (PIW-1, Allen & Plourde 1999):
still water and a steady wind, then a constant current and wind; and m beside the targets."""

import math

import numpy as np
import pytest
from scipy.stats import norm

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import read_time
from ergosearch.search.loop import Search, effective_settings

T = 21600.0  # 6 h
WIND = 10.0  # m/s toward the north (+y)

# PIW-1: downwind slope 0.96 %, offset 0, std 12 cm/s; crosswind +-0.54 %, offset 0, std 9.4 cm/s;
# jibe probability 0.04 per hour.
A_D, S_D, A_C, S_C, P_JIBE = 0.96, 12.0, 0.54, 9.4, 0.04
D_SET = 0.5  # m^2/s: the set-up's D (0 would turn all compensation off), the targets' Brownian error alike


def expected_moments(t: float):
    """Mean downwind displacement and the variances (downwind, crosswind) after t s, m and m^2."""
    alpha = -20 * A_D / S_D  # eps_d is redrawn below this (no upwind slope): a truncated normal
    lam = norm.pdf(alpha) / norm.sf(alpha)
    mu, var = S_D * lam, S_D ** 2 * (1 + alpha * lam - lam ** 2)
    g = WIND / 20 + 0.5  # eps enters as eps/20 W + eps/2 cm/s
    mean_down = ((A_D + mu / 20) * WIND + mu / 2) / 100 * t
    var_down = var * (g / 100) ** 2 * t * t
    # crosswind: +-A_C W (a telegraph process under jibes at rate r: E[(int s)^2] = 2 (t/k - (1 - e^-kt)/k^2),
    # k = 2 r) plus the fixed error eps_c
    r = -math.log(1 - P_JIBE) / 3600
    k = 2 * r
    m2 = 2 * (t / k - (1 - math.exp(-k * t)) / k ** 2)
    var_cross = (A_C * WIND / 100) ** 2 * m2 + (S_C * g / 100) ** 2 * t * t
    return mean_down, var_down, var_cross


def test_the_expected_numbers():
    """The derivation above, in numbers: 11.0 cm/s downwind, spreads of about 2.3 km after 6 h."""
    mean_down, var_down, var_cross = expected_moments(T)
    assert mean_down == pytest.approx(2377.7, abs=0.5)
    assert math.sqrt(var_down) == pytest.approx(2316.2, abs=1.0)
    assert math.sqrt(var_cross) == pytest.approx(2299.2, abs=1.0)


ARGS = ["domain.size=[40000, 40000]", "domain.obstacles=[]", "mesh.fvm_cell_size=400", "mesh.fem_size=1500",
        "flow.kind=none", "targets.areas=[{kind: gaussian, weight: 1, centre: [20000, 14000], sigma: [1000, 1000], "
        "radius: 0}]", "targets.count=20000", "agents.count=1", "agents.speed=20", "agents.min_turn_radius=200",
        "agents.clearance=50", "agents.start=[[20000, 1000, 90]]",
        "agents.sensor={kind: gaussian, mu: 0.8, sigma: 30, radius: 30}", "control.dt=60", f"control.duration={T}",
        f"control.write_interval={T / 4}", f"mission.delay={T}", f"transport.D={D_SET}",
        f"targets.sigma={math.sqrt(2 * D_SET * 60)}", "leeway.object=PIW-1", f"leeway.wind=[0, {WIND}]"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Still water, a steady 10 m/s wind toward the north, 20 000 PIW-1 targets around (20, 14) km of a
    40 km square; nobody flies (the flight starts at the end)."""
    c = build_case("cavity", tmp_path_factory.mktemp("lw") / "c", ARGS)
    case = Case(c.path)
    Search(case, effective_settings(case, None, [])).run(restart=True)
    return case


def test_targets_drift_and_spread_as_the_leeway_equations_say(run):
    a, b = read_time(run.path, run.mesh, 0.0), read_time(run.path, run.mesh, T)
    d = b.arrays["xy"].mean(axis=0) - a.arrays["xy"].mean(axis=0)
    grow = b.arrays["xy"].var(axis=0) - a.arrays["xy"].var(axis=0)
    mean_down, var_down, var_cross = expected_moments(T)
    se = math.sqrt(var_down / 20000)  # standard error of the mean, about 16 m
    assert abs(d[1] - mean_down) < 4 * se and abs(d[0]) < 4 * se
    assert grow[1] - 2 * D_SET * T == pytest.approx(var_down, rel=0.05)   # downwind (y)
    assert grow[0] - 2 * D_SET * T == pytest.approx(var_cross, rel=0.05)  # crosswind (x)


@pytest.mark.parametrize("t", [T / 4, T / 2, 3 * T / 4, T])
def test_m_drifts_and_spreads_on_each_axis_as_the_ensemble_at_every_time(run, t):
    """m (the Leeway members: two crosswind slopes with jibes x 3 x 3 classes of the errors, a
    residual D growing with time) moves with the ensemble's mean leeway and spreads downwind and
    crosswind as the equations say at every written time, not only at the end (an isotropic D fitted
    at T would be 2x too wide at T/4 in variance and wrong on each axis); its mass stays 1."""
    areas, xy = run.mesh.cell_areas, run.mesh.cell_centres[:, :2]

    def moments(m):
        w = m * areas / np.dot(m, areas)
        c = w @ xy
        return c, w @ (xy - c) ** 2, float(np.dot(m, areas))

    (c0, v0, _), (c1, v1, mass) = moments(read_time(run.path, run.mesh, 0.0).m), moments(read_time(run.path, run.mesh, t).m)
    mean_down, var_down, var_cross = expected_moments(t)
    assert c1[1] - c0[1] == pytest.approx(mean_down, abs=20.0) and abs(c1[0] - c0[0]) < 1.0
    assert v1[1] - v0[1] - 2 * D_SET * t == pytest.approx(var_down, rel=0.03)
    assert v1[0] - v0[0] - 2 * D_SET * t == pytest.approx(var_cross, rel=0.03)
    assert mass == pytest.approx(1.0, abs=1e-12)


def test_the_run_says_where_its_spread_comes_from(run):
    search = Search(run, effective_settings(run, None, []))
    assert "18 members" in search.setup.diffusion.describe() and search.setup.D == pytest.approx(D_SET)
    off = Search(run, effective_settings(run, None, ["transport.D=0"]))
    assert off.setup.forcing.members is None and off.setup.forcing.D == 0 and off.setup.D == 0
    assert "no compensation, the leeway's spread included" in off.setup.diffusion.describe()
    from ergosearch.search.runsetup import Diffusion
    assert "leeway" not in Diffusion(0.0, "DT").describe()  # a run without a leeway is not told of one


def test_a_constant_current_adds_to_the_leeway(tmp_path):
    """The same objects in a constant 0.1 m/s current toward the east: the mean moves by the current
    on top (the targets' step: RK4 in the current, Euler for the leeway, exact for steady fields)."""
    import shapely

    from ergosearch.physics.leeway import LeewayEnsemble, jibe_rate, leeway_class, mean_leeway
    from ergosearch.physics.sampler import FlowSampler
    from ergosearch.search.forcing import Forcing
    from ergosearch.search.targets import Targets

    c = build_case("cavity", tmp_path / "c", ARGS)
    mesh = Case(c.path).mesh
    n = 20000
    rng = np.random.default_rng(4)
    xy0 = np.column_stack([20000 + 1000 * rng.standard_normal(n), 14000 + 1000 * rng.standard_normal(n)])
    water = shapely.box(0, 0, 40000, 40000)
    tg = Targets.at(xy0, water)
    obj = leeway_class("PIW-1")
    current = FlowSampler.from_cells(mesh, np.tile([0.1, 0.0], (mesh.n_cells, 1)), [0.0])
    wind = FlowSampler.from_cells(mesh, np.tile([0.0, WIND], (mesh.n_cells, 1)), [0.0])
    drift = Forcing(flux=np.zeros((1, mesh.n_faces)), times=np.array([0.0]), obj=obj, wind=wind)
    ens = LeewayEnsemble.draw(obj, n, np.random.default_rng(5), P_JIBE)
    lrng = np.random.default_rng(6)
    # the sampler here is the current alone, so the targets take their whole leeway: deviation + mean

    def whole(idx, p, t):
        return drift.deviation(ens, idx, p, t) + mean_leeway(obj, np.tile([0.0, WIND], (len(idx), 1)))

    for k in range(int(T / 60)):
        tg.advect(current, k * 60.0, 60.0, rng, 0.0, drift=whole)
        ens.jibe(60.0, lrng)
    d = tg.xy.mean(axis=0) - xy0.mean(axis=0)
    mean_down, var_down, var_cross = expected_moments(T)
    se = math.sqrt(var_down / n)
    assert abs(d[0] - 0.1 * T) < 4 * se and abs(d[1] - mean_down) < 4 * se
    grow = tg.xy.var(axis=0) - xy0.var(axis=0)
    assert grow[1] == pytest.approx(var_down, rel=0.05) and grow[0] == pytest.approx(var_cross, rel=0.05)
    assert jibe_rate(P_JIBE) == pytest.approx(-math.log(0.96) / 3600)


def test_a_wind_file_as_era5_writes_it(tmp_path):
    """u10/v10 of an ERA5 file (3-hourly, turning from east to north): init copies it, the run's drift
    takes its times and turns the wind into the case frame (checked with pyproj's meridian convergence)."""
    import pyproj
    from datafiles import SMALL_UNIJE, era5_wind
    from typer.testing import CliRunner

    from ergosearch.cli import app
    from ergosearch.search.forcing import forcing_of_run

    f = era5_wind(tmp_path / "era5.nc", lambda h, X, Y: 8.0 * (1 - h / 12), lambda h, X, Y: 8.0 * h / 12)
    c = build_case("unije", tmp_path / "c", [*SMALL_UNIJE, "flow.kind=none", "leeway.object=LIFE-RAFT-DB-10",
                                             f"leeway.wind_file={f}", "mission.loss_time=2026-07-14T00:00:00Z",
                                             "control.duration=7200"])
    case = Case(c.path)
    assert (case.path / "constant/era5.nc").is_file() and case.settings["leeway"]["wind_file"] == "era5.nc"
    assert "u10/v10" in dict(c.notes)["wind"]
    d = forcing_of_run(case, case.settings, 0.0)
    np.testing.assert_allclose(d.times, [0.0, 10800.0])  # the wind's times that span 0..2 h (still water)
    x, y = case.mesh.cell_centres[0, :2]
    w = d.wind.velocity_c(np.array([x + 1j * y]), 5400.0)[0]  # 1.5 h: 7 m/s east, 1 m/s north
    crs = pyproj.CRS(case.settings["domain"]["crs"])
    lon, lat = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform(x, y)
    fac = pyproj.Proj(crs).get_factors(lon, lat)
    g = math.radians(fac.meridian_convergence)  # grid north is east of true north by g: turn by +g
    east, north = 7.0, 1.0
    expect = fac.meridional_scale * np.array([east * math.cos(g) - north * math.sin(g),
                                              east * math.sin(g) + north * math.cos(g)])
    assert abs(w.real - expect[0]) < 2e-3 * 7 and abs(w.imag - expect[1]) < 2e-3 * 7
    assert d.members is not None and d.members.residual_D(3600.0, 60.0) > 0 and 0 < d.mean_wind < 8.0
    # a wind file without wind variables, and a leeway object without wind, are refused with their key
    bad = era5_wind(tmp_path / "bad.nc", 1.0, 1.0)
    import xarray as xr
    with xr.open_dataset(bad) as ds:
        ds.rename({"u10": "a", "v10": "b"}).load().to_netcdf(tmp_path / "nowind.nc")
    r = CliRunner().invoke(app, ["init", "unije", str(tmp_path / "d"), "--set", "mesh.fvm_cell_size=400",
                                 "--set", "leeway.object=PIW-1", "--set", f"leeway.wind_file={tmp_path / 'nowind.nc'}"])
    assert r.exit_code == 2 and "nowind.nc: no recognisable wind variables" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["init", "unije", str(tmp_path / "e"), "--set", "leeway.object=PIW-1"])
    assert r.exit_code == 2 and "leeway.wind [east, north] m/s or leeway.wind_file" in r.output
    assert not (tmp_path / "d").exists() and not (tmp_path / "e").exists()


def test_the_wind_piles_m_and_the_targets_up_at_a_coast_and_a_cut_run_resumes_exactly(tmp_path):
    """Start 4 km south of the north wall: m gathers against it (the leeway's fluxes are not projected
    away), stays >= 0 with its mass 1 to round-off, the targets stay in the water; a run cut half-way
    and resumed ends with the uninterrupted run's metrics and targets, byte for byte (the leeway
    coefficients, their jibes and the leeway's random stream are in the state)."""
    import shutil

    args = [a if not a.startswith("targets.areas") else
            "targets.areas=[{kind: gaussian, weight: 1, centre: [20000, 36000], sigma: [1000, 1000], radius: 0}]"
            for a in ARGS] + ["targets.count=2000", f"control.write_interval={T / 4}"]
    c = build_case("cavity", tmp_path / "a", args)
    shutil.copytree(c.path, tmp_path / "b")
    whole, cut = Case(tmp_path / "a"), Case(tmp_path / "b")
    Search(whole, effective_settings(whole, None, [])).run(restart=True)
    Search(cut, effective_settings(cut, None, [])).run(restart=True, stop_after=int(T / 60 / 2) + 7)
    Search(Case(tmp_path / "b"), effective_settings(Case(tmp_path / "b"), None, [])).run()
    for f in ("metrics.csv", "targets.csv"):
        assert (tmp_path / "a/postProcessing" / f).read_bytes() == (tmp_path / "b/postProcessing" / f).read_bytes()
    st = read_time(whole.path, whole.mesh, T)
    m, a, xy = st.m, whole.mesh.cell_areas, whole.mesh.cell_centres[:, :2]
    assert m.min() >= 0 and abs(np.dot(m, a) - 1) < 1e-12
    assert np.dot(m[xy[:, 1] > 39000], a[xy[:, 1] > 39000]) > 0.3, "m gathers in the cells along the north wall"
    t = st.arrays["xy"]
    assert t[:, 1].max() < 40000 and np.mean(t[:, 1] > 38000) > 0.3


def test_bad_leeway_input_is_refused_with_its_key(run):
    from typer.testing import CliRunner

    from ergosearch.cli import app

    before = (run.path / "postProcessing/metrics.csv").read_bytes()
    for sets, says in ((["leeway.object=RAFT-9"], "leeway.object: unknown Leeway object class 'RAFT-9'"),
                       (["leeway.wind=null"], "leeway: a leeway object needs a wind"),
                       (["leeway.wind_file=w.nc"], "leeway: a leeway object needs a wind"),
                       (["leeway.jibe_probability=1.5"], "leeway.jibe_probability"),
                       (["leeway.wind=[3]"], "leeway.wind")):
        r = CliRunner().invoke(app, ["run", str(run.path), *[x for s in sets for x in ("--set", s)]])
        assert r.exit_code == 2 and says in r.output and "Traceback" not in r.output, (sets, r.output)
    assert (run.path / "postProcessing/metrics.csv").read_bytes() == before


def test_targets_take_an_opendrift_leeway_files_own_coefficients(tmp_path):
    """A Leeway run's file carries each element's coefficients: the targets drawn from its particles
    carry the same (the spread keeps its memory from the loss); a file of another class is refused."""
    from datafiles import SMALL_UNIJE, opendrift_trajectories

    from ergosearch.domain.terms import SettingsError

    rng = np.random.default_rng(8)
    n = 300
    eps_d, eps_c = 12.0 * np.abs(rng.standard_normal(n)), 9.4 * rng.standard_normal(n)
    slope = np.where(np.arange(n) % 2 == 0, 0.54, -0.54)
    f = opendrift_trajectories(tmp_path / "lw.nc", rng.normal(14.318, 0.004, n), rng.normal(44.655, 0.003, n),
                               leeway=(0.96, 0.0, eps_d, eps_c, slope, np.zeros(n)))
    args = [*SMALL_UNIJE, "targets.source=opendrift", f"targets.file={f}", "targets.count=100",
            "leeway.object=PIW-1", "leeway.wind=[4, 3]", "control.duration=10980"]
    c = build_case("unije", tmp_path / "c", args)
    case = Case(c.path)
    search = Search(case, effective_settings(case, None, []))
    assert search.setup.file_leeway is not None
    search.reset()
    _, _, pick = case.target_positions()
    # which particle each target is: its position among the file's particles at 3 h
    from ergosearch.io.opendrift import read_particles
    p = read_particles(case.path / "constant/lw.nc", case.epoch + np.timedelta64(3, "h"))
    x, y = search.setup.domain.projection.to_xy(p.lon, p.lat)
    d = np.hypot(search.world.targets.xy[:, None, 0] - x[None], search.world.targets.xy[:, None, 1] - y[None])
    who = d.argmin(axis=1)
    assert d.min(axis=1).max() < 1e-6
    np.testing.assert_allclose(search.world.leeway.eps_d, eps_d[who], rtol=1e-6)
    np.testing.assert_allclose(search.world.leeway.cw_slope, slope[who], rtol=1e-6)
    # the file's particles were seeded at the loss: the members' residual spread grows from then, as
    # r |A(t)|^2 with A = g(W) t / 100 (wind 5 m/s: g = 0.75), r the error variance within a class
    T, t0 = 10980.0, 10800.0
    mem = search.setup.forcing.members
    grow = mem.variance(0, T) - mem.variance(0, t0)
    assert grow == pytest.approx(mem.members.residual[0] * (0.0075 ** 2) * (T ** 2 - t0 ** 2), rel=1e-3)
    assert search.setup.forcing.D == 0  # no isotropic D fitted once beside the members
    with pytest.raises(SettingsError, match=r"downwind slope of 0.96 % \(median\), not all those of leeway.object "
                                            "LIFE-RAFT-DB-10"):
        Search(case, effective_settings(case, None, ["leeway.object=LIFE-RAFT-DB-10"]))
    # a file whose particles are of two classes (800 of them rafts) is not taken for one
    import xarray as xr
    with xr.open_dataset(case.path / "constant/lw.nc") as ds:
        mixed = ds.load()
    v = mixed["downwind_slope"].values
    v[:800] = np.where(np.isfinite(v[:800]), 3.39, v[:800])
    mixed.to_netcdf(tmp_path / "mixed.nc")
    m = build_case("unije", tmp_path / "m", [*args[:-4], f"targets.file={tmp_path / 'mixed.nc'}", *args[-3:]])
    with pytest.raises(SettingsError, match="not all those of leeway.object PIW-1"):
        Search(Case(m.path), Case(m.path).settings)


def test_fresh_coefficients_at_a_later_start_spread_as_the_D_of_the_run_says():
    """Objects whose coefficients are drawn at the targets' time t0 = 6 h (no drift model's memory):
    their variance grows over [t0, T] as from a new start, and that is the D the run gives m."""
    from ergosearch.physics.leeway import LeewayEnsemble, jibe_rate, leeway_class, leeway_diffusion

    obj = leeway_class("PIW-4")  # asymmetric sides: the mean crosswind matters too
    n, t0, T, dt = 40000, 21600.0, 43200.0, 300.0
    ens = LeewayEnsemble.draw(obj, n, np.random.default_rng(1), P_JIBE)
    rng = np.random.default_rng(2)
    wind = np.tile([0.0, 8.0], (n, 1))
    xy = np.zeros((n, 2))
    for _ in range(int((T - t0) / dt)):
        xy += dt * ens.velocity(np.arange(n), wind)
        ens.jibe(dt, rng)
    grow = 0.5 * xy.var(axis=0).sum()
    D = leeway_diffusion(obj, 8.0, 0.0, T - t0, jibe_rate(P_JIBE))  # as forcing_of_run takes it without memory
    assert grow == pytest.approx(2 * D * (T - t0), rel=0.03)
    wrong = leeway_diffusion(obj, 8.0, t0, T, jibe_rate(P_JIBE))  # from the loss: what the targets do not do
    assert abs(wrong / D - 1) > 0.3


def test_a_current_file_and_the_leeway_add_up_in_a_run(tmp_path):
    """A Copernicus-Marine-layout current (0.1 m/s east, 8 hourly times) and a steady 8 m/s wind toward
    the north on the Unije case, 2000 PIW-1 targets 3.4 km from any coast, 30 min: the targets' and m's
    mean drift is the case's current there plus the mean leeway north (derived here from the
    coefficients), through the run's own drift (the union of the current's times and the wind's, current
    + leeway fluxes). The current is the case's projected one: an eastward current cannot cross Losinj,
    and the projection turns it (0.1 m/s east in the file, (0.037, -0.014) m/s at this point)."""
    from datafiles import SMALL_UNIJE, cmems_currents

    t = 1800.0
    alpha = -20 * A_D / S_D
    mu = S_D * norm.pdf(alpha) / norm.sf(alpha)
    north = ((A_D + mu / 20) * 8.0 + mu / 2) / 100 * t  # 161 m
    cur = cmems_currents(tmp_path / "cmems.nc", 0.1, 0.0)
    c = build_case("unije", tmp_path / "c", [
        *SMALL_UNIJE, "flow.kind=netcdf", f"flow.file={cur}", "mission.loss_time=2026-07-14T00:00:00Z",
        "targets.coordinates=lonlat", "targets.areas=[{kind: gaussian, weight: 1, centre: [14.33, 44.615], "
        "sigma: [150, 150], radius: 0}]", "targets.count=2000", "transport.D=0", "transport.drift_error=null",
        "leeway.object=PIW-1", "leeway.wind=[0, 8]", f"control.duration={t}", f"control.write_interval={t}",
        "mission.delay=3600"])
    case = Case(c.path)
    search = Search(case, effective_settings(case, None, []))
    assert len(search.setup.forcing.times) == 2 and search.setup.forcing.times[-1] >= t  # the current's hourly times that span it
    search.run(restart=True)
    a, b = read_time(case.path, case.mesh, 0.0), read_time(case.path, case.mesh, t)
    # east/north in the case frame: the UTM grid is turned by the meridian convergence (< 0.5 deg here)
    d = b.arrays["xy"].mean(axis=0) - a.arrays["xy"].mean(axis=0)
    from ergosearch.physics.sampler import FlowSampler
    flux, _ = case.fluxes()
    start = a.arrays["xy"].mean(axis=0)
    u = FlowSampler(case.mesh, flux, case.flow_times()).velocity_c(np.array([start[0] + 1j * start[1]]), 0.0)[0]
    assert abs(u - (0.037 - 0.014j)) < 0.01
    expect = np.array([u.real * t, u.imag * t + north])
    assert np.all(np.abs(d - expect) < 0.08 * np.linalg.norm(expect)), (d, expect)
    areas, xy = case.mesh.cell_areas, case.mesh.cell_centres[:, :2]
    c0 = (a.m * areas) @ xy / np.dot(a.m, areas)
    c1 = (b.m * areas) @ xy / np.dot(b.m, areas)
    assert np.all(np.abs(c1 - c0 - expect) < 0.08 * np.linalg.norm(expect)), (c1 - c0, expect)
