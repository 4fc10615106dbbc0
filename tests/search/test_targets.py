"""Targets: RK4 drift in the sampled flow, boundaries, Brownian error, detection statistics."""

import math

import numpy as np
import pytest
import shapely

from ergosearch.case.folder import Case
from ergosearch.case.rules import areas_in_metres, domain_from_settings
from ergosearch.domain.geometry import Domain, rectangle_domain
from ergosearch.mesh.fvmesh import read_polymesh, structured_mesh, write_polymesh
from ergosearch.physics.flow import interpolate_to_faces, uniform_flux
from ergosearch.physics.sampler import FlowSampler
from ergosearch.search.targets import LEFT, WATER, Targets


def open_box(size: float) -> Domain:
    """A square of open sea [-size/2, size/2]^2 (m)."""
    box = shapely.box(-size / 2, -size / 2, size / 2, size / 2)
    return Domain(water=box, outer=box, outer_patch="openSea", outer_is_wall=False, solids=(), crs=None)


@pytest.fixture(scope="module")
def sea():
    dom = open_box(1000.0)
    return dom, structured_mesh(dom, 20.0)


@pytest.mark.parametrize("interpolation", ["grid", "delaunay"])
def test_rk4_in_uniform_flow_is_exact(sea, interpolation):
    dom, mesh = sea
    u = (0.3, -0.2)
    fs = FlowSampler(mesh, uniform_flux(mesh, u), [0.0], interpolation=interpolation)
    assert fs.kind == interpolation
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-300, 300, (200, 2))
    tg = Targets.at(x0, dom.water, dom.outer)
    for k in range(50):
        tg.advect(fs, 3.0 * k, 3.0, rng)
    np.testing.assert_allclose(tg.xy, x0 + 150.0 * np.array(u), rtol=0, atol=1e-9)
    assert np.all(tg.status == WATER)


@pytest.mark.parametrize("interpolation", ["grid", "delaunay"])
def test_targets_leave_through_the_open_sea(sea, interpolation):
    dom, mesh = sea
    fs = FlowSampler(mesh, uniform_flux(mesh, (2.0, 0.0)), [0.0], interpolation=interpolation)
    np.testing.assert_allclose(fs.velocity([[495.0, 0.0], [600.0, 499.0]], 0.0), [[2.0, 0.0]] * 2, atol=1e-12)
    tg = Targets.at([[0.0, 0.0], [-400.0, 100.0], [300.0, -50.0]], dom.water, dom.outer)
    left = [tg.advect(fs, 10.0 * k, 10.0, np.random.default_rng(k)) for k in range(50)]
    assert [len(a) for a in left].count(1) == 3 and tg.n_left == 3
    assert np.all(tg.status == LEFT) and np.all(tg.xy[:, 0] >= 500.0)


def test_grid_is_recovered_from_a_polymesh_read_back(sea, tmp_path):
    dom, mesh = sea
    write_polymesh(mesh, tmp_path / "polyMesh")
    back = read_polymesh(tmp_path / "polyMesh")
    assert back.grid is None
    assert FlowSampler(back, uniform_flux(back, (1.0, 0.0)), [0.0]).kind == "grid"


@pytest.fixture(scope="module")
def rotation():
    dom = rectangle_domain(2.0, 2.0, origin=(-1.0, -1.0))
    mesh = structured_mesh(dom, 0.01)
    c = mesh.cell_centres
    omega = 0.7
    u = np.column_stack([-omega * c[:, 1], omega * c[:, 0], np.zeros(len(c))])
    return dom, mesh, omega, interpolate_to_faces(mesh, u)


@pytest.mark.parametrize("interpolation", ["grid", "delaunay"])
def test_rk4_in_solid_body_rotation_keeps_the_radius(rotation, interpolation):
    dom, mesh, omega, flux = rotation
    fs = FlowSampler(mesh, flux, [0.0], interpolation=interpolation)
    rng = np.random.default_rng(1)
    r0 = rng.uniform(0.2, 0.7, 100)
    a0 = rng.uniform(0, 2 * math.pi, 100)
    x0 = np.column_stack([r0 * np.cos(a0), r0 * np.sin(a0)])
    np.testing.assert_allclose(fs.velocity(x0, 0.0), omega * np.column_stack([-x0[:, 1], x0[:, 0]]), atol=1e-12)
    tg = Targets.at(x0, dom.water)
    n = 100  # steps per turn
    dt = 2 * math.pi / omega / n
    for k in range(n):
        tg.advect(fs, k * dt, dt, rng)
    r = np.hypot(tg.xy[:, 0], tg.xy[:, 1])
    assert np.max(np.abs(r - r0)) < 1e-6
    np.testing.assert_allclose(tg.xy, x0, atol=1e-6)  # and back where it started after one turn


def test_transient_flow_is_linear_in_time(sea):
    dom, mesh = sea
    u1, u2, u3 = (1.0, 0.0), (0.0, 2.0), (-1.0, -1.0)
    flux = np.stack([uniform_flux(mesh, u) for u in (u1, u2, u3)])
    fs = FlowSampler(mesh, flux, [0.0, 10.0, 30.0], scale=0.5)
    p = np.array([[12.0, -40.0], [300.0, 111.0]])
    for t, want in ((-5.0, u1), (0.0, u1), (2.5, (0.75, 0.5)), (10.0, u2), (25.0, (-0.75, -0.25)),
                    (30.0, u3), (99.0, u3)):
        np.testing.assert_allclose(fs.velocity(p, t), 0.5 * np.tile(want, (2, 1)), atol=1e-12)
    # RK4 integrates a velocity linear in time exactly (across a snapshot, the two sub-steps)
    tg = Targets.at(p, dom.water, dom.outer)
    tg.advect(fs, 0.0, 10.0, np.random.default_rng(0))
    tg.advect(fs, 10.0, 10.0, np.random.default_rng(0))
    a, b, c = np.array(u1), np.array(u2), np.array(u3)
    disp = 0.5 * (10 * (a + b) / 2 + 10 * (b + (b + c) / 2) / 2)  # u(20) = (u2 + u3) / 2
    np.testing.assert_allclose(tg.xy, p + disp, atol=1e-9)


@pytest.mark.parametrize("interpolation", ["auto", "delaunay"])
def test_targets_stay_in_the_water(small_cavity, interpolation):
    case = Case(small_cavity)
    s = case.settings
    dom = domain_from_settings(s, case.path / "constant")
    flux, _ = case.fluxes()
    # scaled to a mean speed of 0.09 m/s: the targets go round the cavity and along its walls
    fs = FlowSampler(case.mesh, flux, [0.0], scale=300.0, interpolation=interpolation)
    rng = np.random.default_rng(11)
    tg = Targets.draw(areas_in_metres(s, dom.projection), 1000, dom.water, rng)
    x0 = tg.xy.copy()
    shapely.prepare(dom.water)
    for k in range(300):
        tg.advect(fs, 0.2 * k, 0.2, rng, sigma=0.004)
        assert shapely.contains_xy(dom.water, tg.xy[:, 0], tg.xy[:, 1]).all()
    assert np.all(tg.status == WATER)
    assert np.median(np.hypot(*(tg.xy - x0).T)) > 0.05


def _square(size: float = 1e6) -> shapely.Polygon:
    return shapely.box(-size, -size, size, size)


def test_detection_probability_and_attribution():
    n = 20000
    tg = Targets.at(np.zeros((n, 2)), _square())
    e = np.zeros((3, n))
    e[0], e[2] = 0.3, 0.9  # agent 1 sees nothing
    rng = np.random.default_rng(2)
    hit = tg.detect(e, rng, 42.0)
    p = 1 - math.exp(-1.2)
    assert abs(len(hit) / n - p) < 3 * math.sqrt(p * (1 - p) / n)
    assert tg.n_detected == len(hit)
    assert np.all(tg.t_detect[hit] == 42.0) and np.all(np.isnan(tg.t_detect[tg.status == WATER]))
    share = np.mean(tg.agent[hit] == 0)
    assert abs(share - 0.25) < 3 * math.sqrt(0.25 * 0.75 / len(hit))
    assert not np.any(tg.agent[hit] == 1) and np.all(tg.agent[tg.status == WATER] == -1)
    # a second period: the found stay found (time and agent kept); the rest again with 1 - exp(-E)
    before = (tg.t_detect.copy(), tg.agent.copy())
    hit2 = tg.detect(e, rng, 45.0)
    assert not np.intersect1d(hit, hit2).size
    assert np.array_equal(before[0][hit], tg.t_detect[hit]) and np.array_equal(before[1][hit], tg.agent[hit])
    m = n - len(hit)
    assert abs(len(hit2) / m - p) < 3 * math.sqrt(p * (1 - p) / m)
    # no exposure, no detection
    assert len(Targets.at(np.zeros((100, 2)), _square()).detect(np.zeros((2, 100)), rng, 0.0)) == 0


def test_same_seed_same_results(small_cavity):
    case = Case(small_cavity)
    s = case.settings
    dom = domain_from_settings(s, case.path / "constant")
    areas = areas_in_metres(s, dom.projection)
    fs = FlowSampler(case.mesh, case.fluxes()[0], [0.0], scale=100.0)

    def run(seed):
        rng = np.random.default_rng(seed)
        tg = Targets.draw(areas, 500, dom.water, rng)
        for k in range(20):
            tg.advect(fs, 0.2 * k, 0.2, rng, sigma=0.002)
            tg.detect(np.full((2, 500), 0.01), rng, 0.2 * (k + 1))
        return tg

    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a.xy, b.xy) and np.array_equal(a.status, b.status)
    assert np.array_equal(a.agent, b.agent) and np.array_equal(a.t_detect, b.t_detect, equal_nan=True)
    assert not np.array_equal(a.xy, c.xy)
    assert a.n_detected > 0


def test_brownian_spread(sea):
    dom, mesh = sea
    fs = FlowSampler(mesh, np.zeros(mesh.n_faces), [0.0])
    n, k, sigma = 5000, 25, 2.0
    tg = Targets.at(np.zeros((n, 2)), dom.water, dom.outer)
    rng = np.random.default_rng(9)
    for i in range(k):
        tg.advect(fs, 3.0 * i, 3.0, rng, sigma=sigma)
    var = tg.xy.var(axis=0, ddof=1)
    tol = 3 * k * sigma ** 2 * math.sqrt(2 / (n - 1))
    assert np.all(np.abs(var - k * sigma ** 2) < tol)
    assert np.all(np.abs(tg.xy.mean(axis=0)) < 3 * math.sqrt(k * sigma ** 2 / n))
    assert tg.n_water == n


def test_points_drawn_in_cells_are_uniform_inside_them(sea):
    from ergosearch.search.targets import sample_in_cells

    dom, mesh = sea
    rng = np.random.default_rng(4)
    cells = rng.integers(0, mesh.n_cells, 20000)
    xy = sample_in_cells(mesh, cells, rng)
    local = (xy - mesh.cell_centres[cells, :2]) / 20.0  # in units of the cell, centred
    assert np.abs(local).max() <= 0.5
    # uniform: each quarter of a cell holds a quarter of the points (3 sigma of a binomial)
    q = (local[:, 0] > 0) & (local[:, 1] > 0)
    assert abs(q.mean() - 0.25) < 3 * math.sqrt(0.25 * 0.75 / len(q))
    # the generic path (any polyMesh: fan triangles of the back face) gives points in the same cells
    from ergosearch.mesh.fvmesh import FvMesh

    generic = FvMesh(mesh.points, mesh.face_offsets, mesh.face_points, mesh.owner, mesh.neighbour, mesh.patches)
    generic.grid = None
    import ergosearch.search.targets as tmod

    orig = tmod.infer_grid
    tmod.infer_grid = lambda m: None
    try:
        g = sample_in_cells(generic, cells[:2000], rng)
    finally:
        tmod.infer_grid = orig
    gl = (g - mesh.cell_centres[cells[:2000], :2]) / 20.0
    assert np.abs(gl).max() <= 0.5 + 1e-12
    assert abs(((gl[:, 0] > 0) & (gl[:, 1] > 0)).mean() - 0.25) < 3 * math.sqrt(0.25 * 0.75 / 2000)


def test_targets_come_from_the_cases_own_m0(small_cavity):
    """A user's 0/m that is not the density of targets.areas: the run's targets are drawn from it."""
    from ergosearch.case.foamfiles import DIM_M, boundary_m
    from ergosearch.io.foamio import write_field
    from ergosearch.search.loop import Search
    from ergosearch.search.runsetup import target_origin

    c = Case(small_cavity)
    s = c.settings
    dom = domain_from_settings(s, c.layout.constant)
    assert target_origin(c, s, dom)[0] == "areas"  # init's own m0: the areas
    xy = c.mesh.cell_centres[:, :2]
    m = np.where((xy[:, 0] < 0.5) & (xy[:, 1] < 0.5), 1.0, 0.0) + np.where(xy[:, 0] > 0.85, 3.0, 0.0)
    write_field(c.layout.m0, m, boundary_m(c.mesh), DIM_M, location="0")
    c = Case(small_cavity)
    origin, note = target_origin(c, s, dom)
    assert origin == "m0" and "not the density of targets.areas" in note
    search = Search(c, s)
    search.reset()
    txy = search.world.targets.xy
    a = c.mesh.cell_areas
    share = float(np.dot(m * a, xy[:, 0] > 0.85) / np.dot(m, a))  # m0's mass in the right strip
    n = len(txy)
    assert abs(np.mean(txy[:, 0] > 0.85) - share) < 3 * math.sqrt(share * (1 - share) / n)
    inside = ((txy[:, 0] < 0.5) & (txy[:, 1] < 0.5)) | (txy[:, 0] > 0.85 - 0.02)
    assert inside.all()  # nothing where m0 is 0 (the cells of the strip reach half a cell beyond x = 0.85)
