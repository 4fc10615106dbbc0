"""The built-in transport kernel: exact solutions, bounds, the mass budget, agreement with real
scalarTransportFoam, and bad input."""

import math

import numba
import numpy as np
import pytest
import shapely
from scipy.special import erf

from ergosearch.case.foamfiles import write_transport
from ergosearch.case.folder import Case
from ergosearch.case.openfoam import copy_case, prepare_scalar_transport, read_T, run
from ergosearch.domain.geometry import Domain, rectangle_domain
from ergosearch.io.foamio import write_dict
from ergosearch.mesh.fvmesh import FvMesh, structured_mesh
from ergosearch.physics import transport as tmod
from ergosearch.physics.budget import MassBudget, sense
from ergosearch.physics.flow import divergence, uniform_flux
from ergosearch.physics.threads import ThreadChoice
from ergosearch.physics.transport import Transport


def open_square(size: float, h: float) -> FvMesh:
    """A size x size box of open sea (no walls), cells of edge h."""
    box = shapely.box(0, 0, size, size)
    dom = Domain(water=box, outer=box, outer_patch="openSea", outer_is_wall=False, solids=(), crs=None)
    return structured_mesh(dom, h)


def gaussian_averages(mesh: FvMesh, centre, var: float) -> np.ndarray:
    """Exact cell averages (1/m^2) of a unit-mass isotropic Gaussian on square axis-aligned cells."""
    h = math.sqrt(mesh.cell_areas[0])
    x, y = mesh.cell_centres[:, 0], mesh.cell_centres[:, 1]
    s = math.sqrt(2 * var)

    def frac(c, c0):
        return 0.5 * (erf((c + h / 2 - c0) / s) - erf((c - h / 2 - c0) / s))

    return frac(x, centre[0]) * frac(y, centre[1]) / h**2


def stream_flux(mesh: FvMesh, psi) -> np.ndarray:
    """Face fluxes (m^3/s) of the 2-D flow u = (dpsi/dy, -dpsi/dx): thickness times the difference
    of psi between a face's two end points; divergence-free on every cell by construction."""
    z0 = mesh.points[:, 2].min()
    flux = np.zeros(mesh.n_faces)
    empty = mesh.empty_mask()
    for f in np.flatnonzero(~empty):
        pts = mesh.points[mesh.face_points[mesh.face_offsets[f]:mesh.face_offsets[f + 1]]]
        a, b = pts[np.abs(pts[:, 2] - z0) < 1e-12][:2, :2]
        t = b - a
        if np.dot([t[1], -t[0]], mesh.face_areas[f, :2]) < 0:
            a, b = b, a
        flux[f] = mesh.thickness * (psi(*b) - psi(*a))
    return flux


def rel_l1(a: np.ndarray, b: np.ndarray, areas: np.ndarray) -> float:
    return float(np.abs(a - b) @ areas / (np.abs(b) @ areas))


# -- a. a Gaussian in a uniform flow with diffusion, against the exact solution ------------------

def gaussian_run(size: float, h: float, u, D: float, sigma0: float, start, t_end: float, dt: float, substeps: int):
    """Advect and diffuse the exact cell averages of a unit Gaussian on an open size x size box;
    return the mesh, the kernel, m at t_end, the exact cell averages there and m0."""
    mesh = open_square(size, h)
    tr = Transport(mesh, uniform_flux(mesh, u), None, D, substeps=substeps)
    m0 = gaussian_averages(mesh, start, sigma0**2)
    m = m0
    n = round(t_end / dt)
    for k in range(n):
        m, _ = tr.step(m, k * dt, dt)
    end = (start[0] + u[0] * t_end, start[1] + u[1] * t_end)
    return mesh, tr, m, gaussian_averages(mesh, end, sigma0**2 + 2 * D * t_end), m0


# cavity: its resolution (250 x 250 cells), Gaussian target area (sigma 0.05 m) and control period,
# moved 0.34 m while its variance doubles; unije: its resolution (40 m), Gaussian area (sigma 150 m),
# drift diffusion (5.04 m^2/s), a 0.15 m/s current and 3 s control period, for an hour
DEFAULT_RESOLUTION = {
    "cavity": dict(size=1.0, h=0.004, u=(0.02, 0.01), D=0.05**2 / 30, sigma0=0.05, start=(0.3, 0.35), t_end=15.0,
                   dt=0.2, substeps=10),
    "unije": dict(size=12000.0, h=40.0, u=(0.12, 0.09), D=5.04, sigma0=150.0, start=(4000.0, 4000.0),
                  t_end=3600.0, dt=3.0, substeps=10),
}


@pytest.mark.parametrize("template", ["cavity", "unije"])
def test_gaussian_in_uniform_flow_with_diffusion_matches_the_exact_solution(template):
    mesh, tr, m, exact, m0 = gaussian_run(**DEFAULT_RESOLUTION[template])
    assert tr.kernel == "lattice" and tr.last_substeps == 10
    a = mesh.cell_areas
    err = rel_l1(m, exact, a)
    assert err < 0.01, err
    assert rel_l1(m0, exact, a) > 30 * err  # it did move and spread: the error is small against the change
    assert m.min() >= 0.0


def test_gaussian_converges_at_second_order_in_space_and_time():
    # h and the substep halve together (Courant number 0.12, fixed); L1 over the whole field
    p = dict(DEFAULT_RESOLUTION["cavity"], substeps=1)
    errs = []
    for n in (64, 128, 256):
        h = 1.0 / n
        mesh, tr, m, exact, _ = gaussian_run(**dict(p, h=h, dt=0.12 * h / sum(p["u"])))
        assert tr.last_substeps == 1
        errs.append(rel_l1(m, exact, mesh.cell_areas))
    order = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert min(order) >= 1.8, (errs, order)


# -- b. Zalesak: solid-body rotation of a slotted disc and a cone --------------------------------

def zalesak(mesh: FvMesh) -> np.ndarray:
    x, y = mesh.cell_centres[:, 0], mesh.cell_centres[:, 1]
    r_disc = np.hypot(x - 0.5, y - 0.75)
    disc = (r_disc <= 0.15) & ~((np.abs(x - 0.5) <= 0.025) & (y <= 0.85))
    r_cone = np.hypot(x - 0.5, y - 0.25)
    cone = np.clip(1.0 - r_cone / 0.15, 0.0, None)
    return np.where(disc, 1.0, cone)


@pytest.fixture(scope="module")
def rotation():
    mesh = open_square(1.0, 0.01)
    period = 100.0
    omega = 2 * np.pi / period
    flux = stream_flux(mesh, lambda x, y: -0.5 * omega * ((x - 0.5) ** 2 + (y - 0.5) ** 2))
    return mesh, flux, period


@pytest.mark.parametrize("kernel", ["lattice", "generic"])
def test_zalesak_rotation_stays_within_the_initial_bounds(rotation, kernel):
    mesh, flux, period = rotation
    assert np.abs(divergence(mesh, flux)).max() < 1e-14 * np.abs(flux).max()
    tr = Transport(mesh, flux, kernel=kernel)
    m0 = zalesak(mesh)
    hi0 = m0.max()
    m = m0.copy()
    dt = period / 200
    lows, highs = [], []
    for k in range(200):
        m, _ = tr.step(m, k * dt, dt)
        lows.append(m.min())
        highs.append(m.max())
        if k == 99:  # half a turn: the disc is down, the cone up
            y = mesh.cell_centres[:, 1]
            up = y > 0.5
            assert np.average(y[~up], weights=m[~up]) == pytest.approx(0.25, abs=0.01)
    assert min(lows) >= 0.0
    assert max(highs) <= hi0 * (1 + 1e-14)
    # after one turn it is back where it started, smeared by the limiter but recognisable
    err = rel_l1(m, m0, mesh.cell_areas)
    assert err < 0.4, err
    assert highs[-1] > 0.9


def test_both_kernels_give_the_same_numbers(rotation):
    mesh, flux, period = rotation
    m0 = zalesak(mesh)
    res = []
    for kernel in ("lattice", "generic"):
        tr = Transport(mesh, flux, None, 1e-5, kernel=kernel)
        m, out = m0.copy(), 0.0
        for k in range(20):
            m, o = tr.step(m, k, 1.0)
            out += o
        res.append((m, out))
    assert tr.kernel == "generic"
    np.testing.assert_allclose(res[0][0], res[1][0], rtol=0, atol=1e-12 * m0.max())
    assert res[0][1] == pytest.approx(res[1][1], rel=1e-10)


def test_large_control_period_is_subcycled_and_stays_bounded(rotation):
    mesh, flux, period = rotation
    tr = Transport(mesh, flux, substeps=1)
    m0 = zalesak(mesh)
    dt = period / 4
    assert tr.n_substeps(0.0, dt) > 10
    m = m0.copy()
    for k in range(4):
        m, _ = tr.step(m, k * dt, dt)
        assert tr.last_substeps > 10
        assert m.min() >= 0.0 and m.max() <= m0.max() * (1 + 1e-14)
    # substeps = ceil(dt / (CFL_LIMIT * the longest stable substep))
    hmax = tr.max_stable_dt(0.0, dt)
    assert tr.n_substeps(0.0, 2.5 * hmax) == 3


# -- diffusion on a non-orthogonal (sheared) mesh -------------------------------------------------

def sheared_box(h: float) -> FvMesh:
    base = structured_mesh(rectangle_domain(2.0, 1.0), h)
    pts = base.points.copy()
    pts[:, 0] += 0.6 * (pts[:, 1] - 0.5)  # parallelogram cells: no face is orthogonal to d
    return FvMesh(pts, base.face_offsets, base.face_points, base.owner, base.neighbour, base.patches)


def diffuse_on_sheared(h: float, correct: bool, monkeypatch) -> float:
    if not correct:
        monkeypatch.setattr(tmod, "NONORTH_TOLERANCE", math.inf)
    mesh = sheared_box(h)
    D, t_end, var0 = 1e-3, 5.0, 0.01
    tr = Transport(mesh, np.zeros(mesh.n_faces), None, D)
    assert tr.nonorthogonal == correct and tr.kernel == "generic"
    xy = mesh.cell_centres[:, :2] - [1.0, 0.5]

    def g(var):
        return np.exp(-(xy**2).sum(axis=1) / (2 * var)) / (2 * np.pi * var)

    m = g(var0)
    for k in range(10):
        m, out = tr.step(m, k * t_end / 10, t_end / 10)
        assert m.min() >= 0.0 and out == 0.0
    return rel_l1(m, g(var0 + 2 * D * t_end), mesh.cell_areas)


def test_non_orthogonal_correction_makes_diffusion_consistent(monkeypatch):
    e1, e2 = diffuse_on_sheared(0.04, True, monkeypatch), diffuse_on_sheared(0.02, True, monkeypatch)
    assert e2 < 0.01 and e1 / e2 > 3.0, (e1, e2)  # second order
    assert diffuse_on_sheared(0.02, False, monkeypatch) > 3 * e2  # the two-point flux alone is not


# -- d. the mass budget ---------------------------------------------------------------------------

def moving_sensor(mesh: FvMesh, t: float, centre0, velocity, radius: float, rate: float) -> np.ndarray:
    c = np.asarray(centre0) + t * np.asarray(velocity)
    d = np.hypot(*(mesh.cell_centres[:, :2] - c).T)
    return np.where(d <= radius, rate * np.exp(-0.5 * (d / (radius / 2)) ** 2), 0.0)


def test_mass_budget_closes_on_the_cavity(cavity_case):
    c = Case(cavity_case)
    flux = c.fluxes()[0]
    tr = Transport(c.mesh, flux * 50, c.velocity().times, 1e-6)  # lambda = 1: visible motion per step
    m = c.m0.copy()
    budget = MassBudget(tr.mass(m))
    assert budget.initial == pytest.approx(1.0, abs=1e-12)
    dt = c.settings["control"]["dt"]
    for k in range(100):
        gamma = moving_sensor(c.mesh, k * dt, (0.2, 0.8), (0.003, -0.001), 0.015, 0.8)
        m, det = tr.sense(m, gamma, dt)
        m, out = tr.step(m, k * dt, dt)
        budget.add(det, out, tr.mass(m))
        assert budget.error < 1e-12
    assert budget.outflow == 0.0  # closed box
    assert budget.detected > 1e-3 and budget.success == budget.detected
    assert budget.eta == pytest.approx(budget.detected, abs=1e-12)


def test_mass_budget_closes_on_unije_with_transient_flow(unije_case):
    c = Case(unije_case)
    flux, times = c.fluxes()[0], c.velocity().times
    tr = Transport(c.mesh, flux, times, c.D)
    assert tr.kernel == "lattice"
    # probability everywhere, so that much of it leaves through the open sea
    m = np.full(c.mesh.n_cells, 1.0 / c.mesh.cell_areas.sum())
    budget = MassBudget(tr.mass(m))
    dt = 30.0
    t0 = times[1] - 50 * dt  # crosses the snapshot at 1800 s
    for k in range(100):
        t = t0 + k * dt
        gamma = moving_sensor(c.mesh, t, (tr.mesh.cell_centres[:, 0].mean(), tr.mesh.cell_centres[:, 1].mean()),
                              (10.0, 0.0), 300.0, 0.1)
        m, det = tr.sense(m, gamma, dt)
        m, out = tr.step(m, t, dt)
        budget.add(det, out, tr.mass(m))
        assert budget.error < 1e-12
    assert budget.outflow > 0.01 and budget.detected > 1e-3
    # the detected part alone is the probability of success; eta also counts what drifted away
    assert budget.eta == pytest.approx(budget.detected + budget.outflow, abs=1e-12)
    assert budget.success < budget.eta


def test_unije_lattice_and_generic_kernels_agree(unije_case):
    c = Case(unije_case)
    flux, times = c.fluxes()[0], c.velocity().times
    m0 = np.full(c.mesh.n_cells, 1.0 / c.mesh.cell_areas.sum()) * 0.5 + c.m0 * 0.5
    res = []
    for kernel in ("lattice", "generic"):
        tr = Transport(c.mesh, flux, times, c.D, kernel=kernel)
        m, out = m0.copy(), 0.0
        for k in range(5):
            m, o = tr.step(m, 1790.0 + 3 * k, 3.0)
            out += o
        res.append((m, out))
    assert np.abs(res[0][0] - res[1][0]).max() <= 1e-11 * m0.max()
    assert res[0][1] == pytest.approx(res[1][1], rel=1e-9, abs=1e-18)


# -- time interpolation, steady states, threads ---------------------------------------------------

def test_fluxes_are_interpolated_in_time_and_clamped():
    mesh = open_square(1.0, 0.01)
    f = uniform_flux(mesh, (0.01, 0.0))
    m0 = gaussian_averages(mesh, (0.3, 0.5), 0.05**2)
    x = mesh.cell_centres[:, 0]

    def run_(tr, t0, n, dt):
        m = m0.copy()
        for k in range(n):
            m, _ = tr.step(m, t0 + k * dt, dt)
        return np.average(x, weights=m) - 0.3

    # speed rising linearly from 0 to 0.02 m/s over 20 s moves it as 0.01 m/s steadily does
    ramp = Transport(mesh, np.stack([0 * f, 2 * f]), np.array([0.0, 20.0]))
    assert run_(ramp, 0.0, 20, 1.0) == pytest.approx(0.2, rel=1e-3)
    # clamped outside the snapshots: nothing moves before 0, full speed after 20 s
    assert abs(run_(ramp, -30.0, 10, 1.0)) < 1e-9
    assert run_(ramp, 25.0, 10, 1.0) == pytest.approx(0.2, rel=1e-3)


def test_a_uniform_field_stays_uniform_in_a_closed_domain(cavity_case):
    c = Case(cavity_case)
    tr = Transport(c.mesh, c.fluxes()[0] * 200, None, 1e-6)  # the strongest flow of the sweep
    m = np.full(c.mesh.n_cells, 1.0)
    for k in range(5):
        m, out = tr.step(m, 0.2 * k, 0.2)
    assert np.abs(m - 1.0).max() < 1e-12 and out == 0.0


@pytest.mark.parametrize("scheme, kernel", [("linear", "lattice"), ("linear", "generic"), ("weno5", "lattice")])
def test_results_do_not_depend_on_the_thread_count(rotation, scheme, kernel):
    """One thread and numba's threads (the two ways `ThreadChoice` picks from) give the same bits."""
    mesh, flux, _ = rotation
    m0 = zalesak(mesh)
    res = {}
    for way in ("serial", "parallel", "measured"):
        tr = Transport(mesh, flux, None, 1e-5, kernel=kernel, scheme=scheme)
        tr.choice = ThreadChoice(max(2, numba.config.NUMBA_NUM_THREADS), way=way)
        m = m0
        for k in range(12):  # "measured" tries both ways in its first calls
            m = tr.step(m, 5.0 * k, 5.0)[0]
        res[way] = m
        assert (tr.choice.parallel_calls > 0) == (way != "serial")
        assert (tr.choice.serial_calls > 0) == (way != "parallel")
    np.testing.assert_array_equal(res["parallel"], res["serial"])
    np.testing.assert_array_equal(res["measured"], res["serial"])


# -- bad input ------------------------------------------------------------------------------------

def test_bad_input_is_refused_with_a_clear_message(rotation):
    mesh, flux, _ = rotation
    with pytest.raises(ValueError, match="NaN"):
        bad = flux.copy()
        bad[7] = np.nan
        Transport(mesh, bad)
    with pytest.raises(ValueError, match="divergence-free"):
        Transport(mesh, flux + 1e-3 * np.abs(flux).max() * (np.arange(mesh.n_faces) < 100))
    with pytest.raises(ValueError, match="D must be"):
        Transport(mesh, flux, None, -1.0)
    with pytest.raises(ValueError, match="shape"):
        Transport(mesh, flux[:-1])
    with pytest.raises(ValueError, match="increasing"):
        Transport(mesh, np.stack([flux, flux]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="substeps"):
        Transport(mesh, flux, substeps=0)
    tr = Transport(mesh, flux)
    m = zalesak(mesh)
    with pytest.raises(ValueError, match="cells"):
        tr.step(m[:-1], 0.0, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        tr.step(np.where(np.arange(len(m)) == 3, np.nan, m), 0.0, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        tr.step(m - 0.5, 0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        tr.step(m, 0.0, np.inf)
    with pytest.raises(ValueError, match="Gamma"):
        tr.sense(m, -np.ones_like(m), 1.0)
    with pytest.raises(ValueError, match="2-D"):
        Transport(FvMesh(mesh.points, mesh.face_offsets, mesh.face_points, mesh.owner, mesh.neighbour,
                         [p for p in mesh.patches if p.type != "empty"]
                         + [type(mesh.patches[0])("frontAndBack", "patch", mesh.patches[-1].start,
                                                  mesh.patches[-1].n)]), flux)


def test_sensing_is_exact_and_never_negative():
    areas = np.full(4, 0.25)
    m = np.array([1.0, 2.0, 0.0, 4.0])
    new, det = sense(m, np.array([0.0, 1.0, 5.0, 1e6]), 0.5, areas)
    np.testing.assert_array_equal(new, m * np.exp(-np.array([0.0, 0.5, 2.5, 5e5])))
    assert new.min() >= 0.0 and det == pytest.approx(0.25 * (2 * (1 - np.exp(-0.5)) + 4), rel=1e-15)


# -- c. against real scalarTransportFoam ------------------------------------------------------------

def foam_times(case, dt: float, end: float) -> None:
    write_dict(case / "system/controlDict", "controlDict", {
        "application": "scalarTransportFoam", "startFrom": "startTime", "startTime": 0, "stopAt": "endTime",
        "endTime": end, "deltaT": dt / 10, "writeControl": "runTime", "writeInterval": end,
        "writeFormat": "binary", "writePrecision": 17, "timeFormat": "general", "timePrecision": 8,
        "runTimeModifiable": False}, location="system")  # 8 digits: 1000 x 0.3 s is named 300, not 300.000000000006


@pytest.mark.openfoam
@pytest.mark.slow
@pytest.mark.parametrize("template, D", [("cavity", 1e-6), ("unije", None)])
def test_kernel_matches_scalartransportfoam(template, D, request, openfoam, tmp_path):
    """One and 100 control periods on the template's mesh, flow (the steady snapshot 0: OpenFOAM
    reads phi once) and D; OpenFOAM with linearUpwind (not limited), Euler implicit, deltaT = dt/10."""
    src = Case(request.getfixturevalue(f"{template}_case"))
    flux = src.fluxes()[0][0]
    case = copy_case(src.path, tmp_path / template)
    if D is not None:
        write_transport(case, D)
    c = Case(case)
    dt = c.settings["control"]["dt"]
    prepare_scalar_transport(case, c.m0, flux)
    tr = Transport(c.mesh, flux, None, c.D)
    a = c.mesh.cell_areas
    m = c.m0.copy()
    done = 0
    for periods in (1, 100):
        foam_times(case, dt, periods * dt)  # from 0 each time (a restart would move its write times)
        out = run(case, "scalarTransportFoam")
        assert out.returncode == 0, out.stdout[-3000:]
        for k in range(done, periods):
            m, _ = tr.step(m, k * dt, dt)
        done = periods
        ref = read_T(case, periods * dt)
        diff = rel_l1(m, ref, a)
        assert diff < 0.02, (periods, diff)
        # and small against how far m moved: the comparison can fail
        assert diff < 0.25 * rel_l1(c.m0, ref, a), (periods, diff, rel_l1(c.m0, ref, a))
        assert abs(tr.mass(m) - np.dot(ref, a)) < 1e-3
