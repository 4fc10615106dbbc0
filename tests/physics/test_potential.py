"""Physics tests for ergosearch.potential (HEDAC potential, P1 with scikit-fem)."""

from __future__ import annotations

import numpy as np
import pytest

import ergosearch.physics.potential as potential_mod
from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.domain.geometry import rectangle_domain
from ergosearch.mesh import femmesh
from ergosearch.mesh.femmesh import triangulate
from ergosearch.mesh.fvmesh import structured_mesh
from ergosearch.physics import stokes
from ergosearch.physics.potential import PROJECTIONS, Potential

ALPHA = 0.05  # m^2, the cavity's
OBSTACLE = [(0.7, 0.2), (0.8, 0.2), (0.8, 0.6), (0.7, 0.6)]
SIZES = (0.1, 0.05, 0.025)  # FEM edge lengths of the convergence study, m
CELL = 0.0025  # FVM cell size of the convergence study, m (160k cells)


def exact_u(xy: np.ndarray) -> np.ndarray:
    """u* = 1 + cos(pi x) cos(pi y) / 2: du/dn = 0 on the unit square, u* > 0."""
    return 1.0 + 0.5 * np.cos(np.pi * xy[:, 0]) * np.cos(np.pi * xy[:, 1])


def exact_grad(xy: np.ndarray) -> np.ndarray:
    s, c = np.sin(np.pi * xy), np.cos(np.pi * xy)
    return -0.5 * np.pi * np.column_stack([s[:, 0] * c[:, 1], c[:, 0] * s[:, 1]])


def source(xy: np.ndarray) -> np.ndarray:
    """m = u* - alpha lap(u*) (1/m^2); positive for alpha < 1/(2 pi^2)."""
    return exact_u(xy) + ALPHA * np.pi ** 2 * np.cos(np.pi * xy[:, 0]) * np.cos(np.pi * xy[:, 1])


@pytest.fixture(scope="module")
def square():
    dom = rectangle_domain(1.0, 1.0)
    fv = structured_mesh(dom, CELL)
    meshes = [triangulate(dom, h) for h in SIZES]
    return meshes, fv.cell_centres[:, :2], fv.cell_areas


@pytest.fixture(scope="module")
def cavity():
    """The cavity geometry: FEM mesh (h = 0.04 m) and 0.01 m cells around the obstacle."""
    dom = rectangle_domain(1.0, 1.0, [OBSTACLE])
    fv = structured_mesh(dom, 0.01)
    return triangulate(dom, 0.04), fv.cell_centres[:, :2], fv.cell_areas


def _l2(p: Potential, e: np.ndarray) -> float:
    """Discrete L2 norm over the nodes (weights: integral of each shape function)."""
    return float(np.sqrt(p.node_weights @ e ** 2))


def _orders(errors: list[float], meshes) -> np.ndarray:
    h = np.array([1.0 / np.sqrt(len(m.points)) for m in meshes])  # effective mesh size
    return np.log(np.array(errors[:-1]) / errors[1:]) / np.log(h[:-1] / h[1:])


@pytest.fixture(scope="module")
def convergence(square):
    meshes, xy, area = square
    m = source(xy)
    inner = np.random.default_rng(0).uniform(0.2, 0.8, (400, 2))
    out = {}
    for proj in PROJECTIONS:
        eu, eg = [], []
        for fem in meshes:
            p = Potential(fem, ALPHA, xy, area, proj)
            u = p.solve(m)
            eu.append(_l2(p, u - exact_u(fem.points)))
            g = p.gradient(u, inner) - exact_grad(inner)
            eg.append(float(np.sqrt(np.mean(np.sum(g ** 2, axis=1)))))
        out[proj] = (eu, eg)
    return out, meshes


# --------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize("proj", ["linear", "conservative"])
def test_manufactured_solution_second_order(convergence, proj):
    out, meshes = convergence
    eu, _ = out[proj]
    orders = _orders(eu, meshes)
    assert np.all(orders > 1.8), (eu, orders)  # measured 2.1-2.3
    assert eu[-1] < 2e-4


def test_manufactured_solution_nearest_is_close(square, convergence):
    out, meshes = convergence
    near, lin = out["nearest"][0], out["linear"][0]
    # nearest adds an O(cell size) error in m (each node is within CELL/sqrt 2 of its cell centre)
    # and the solution map is an L2 contraction, so u is off by at most that much more
    grad_m = 0.5 * np.pi * (1.0 + 2.0 * np.pi ** 2 * ALPHA)  # max |grad m|, 1/m^3
    bound = grad_m * CELL / np.sqrt(2.0)
    fem, xy, area = meshes[-1], square[1], square[2]
    p = Potential(fem, ALPHA, xy, area, "nearest")
    assert np.abs(p.nodal_m(source(xy)) - source(fem.points)).max() <= bound
    assert np.all(np.array(near) <= np.array(lin) + bound)
    assert near[-1] < 1e-3  # measured 7.7e-4 (FEM part 1.0e-4)


@pytest.mark.parametrize("proj", PROJECTIONS)
def test_gradient_first_order(convergence, proj):
    out, meshes = convergence
    eg = out[proj][1]
    orders = _orders(eg, meshes)
    assert np.all((orders > 0.85) & (orders < 1.4)), (eg, orders)  # measured 1.05-1.07
    assert eg[-1] < 0.05  # |grad u*| is up to 1.57 1/m^3


def test_linear_projection_exact_for_linear_m(cavity):
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area, "linear")
    f = lambda q: 1.0 + q[:, 0] + 2.0 * q[:, 1]  # noqa: E731
    # every node: inside triangles of cell centres, and the extrapolated band at the walls
    assert np.allclose(p.nodal_m(f(xy)), f(fem.points), rtol=0, atol=1e-12)


def test_nearest_projection_takes_the_nearest_cell(cavity):
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area, "nearest")
    m = np.random.default_rng(3).random(len(xy))
    d = np.linalg.norm(fem.points[:, None, :] - xy[None, :, :], axis=2)
    assert np.array_equal(p.nodal_m(m), m[np.argmin(d, axis=1)])


# --------------------------------------------------------------------------- conservation


def _with_outside_cells(fem, xy, area):
    """Add cells whose centres lie outside the FEM mesh (in the obstacle and beyond the walls)."""
    extra = np.array([[0.75, 0.4], [0.701, 0.21], [1.003, 0.5], [-0.004, -0.004], [0.5, 1.01]])
    return fem, np.vstack([xy, extra]), np.concatenate([area, np.full(len(extra), 1e-4)])


@pytest.mark.parametrize("lumped", [False, True])
def test_conservative_load_and_potential_keep_the_integral(cavity, lumped):
    fem, xy, area = _with_outside_cells(*cavity)
    p = Potential(fem, ALPHA, xy, area, "conservative", lumped=lumped)
    m = np.random.default_rng(1).random(len(xy)) ** 4
    total = float(m @ area)
    assert p.load(m).sum() == pytest.approx(total, rel=1e-12, abs=0)
    u = p.solve(m)
    # test function v = 1 in the weak form: (u, 1) = (m, 1)
    assert p.integral(u) == pytest.approx(total, rel=1e-10, abs=0)
    assert np.all(p.load(m) >= 0)


@pytest.mark.parametrize("proj", ["nearest", "linear"])
def test_nodal_projections_keep_the_integral_of_nodal_m(cavity, proj):
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area, proj)
    m = np.random.default_rng(2).random(len(xy))
    assert p.integral(p.solve(m)) == pytest.approx(p.integral(p.nodal_m(m)), rel=1e-10, abs=0)


def test_conservative_on_a_built_case(tmp_path):
    c = Case(build_case("cavity", tmp_path / "small", ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05"]).path)
    p = Potential(c.fem, c.settings["control"]["alpha"], c.mesh.cell_centres, c.mesh.cell_areas,
                  "conservative")
    u = p.solve(c.m0)
    assert p.integral(u) == pytest.approx(float(c.m0 @ c.mesh.cell_areas), rel=1e-10, abs=0)
    assert u.min() >= -1e-12 * u.max()


# --------------------------------------------------------------------------- structure


@pytest.mark.parametrize("proj", ["nearest", "linear"])
def test_uniform_m_gives_uniform_u(cavity, proj):
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area, proj)
    u = p.solve(np.full(len(xy), 3.7))
    assert np.allclose(u, 3.7, rtol=1e-12, atol=0)
    g = p.gradient(u, np.random.default_rng(4).uniform(0, 1, (50, 2)))
    assert np.abs(g).max() < 1e-9


def test_uniform_m_conservative_nearly_uniform(square):
    meshes, xy, area = square
    p = Potential(meshes[0], ALPHA, xy, area, "conservative")
    u = p.solve(np.full(len(xy), 2.0))
    # the cells tile the square exactly, so int u = 2; only the midpoint quadrature of the load
    # departs from uniform, at (cell / element)^2
    assert p.integral(u) == pytest.approx(2.0, rel=1e-12)
    assert np.abs(u - 2.0).max() < 1e-3


@pytest.mark.parametrize("proj", PROJECTIONS)
def test_positive_m_gives_positive_u(cavity, proj):
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area, proj)  # h^2 / alpha = 0.03: an M-matrix
    rng = np.random.default_rng(5)
    for _ in range(10):
        m = np.zeros(len(xy))
        m[rng.integers(0, len(xy), 3)] = 1.0  # isolated spikes: the hardest nonnegative m
        u = p.solve(m)
        assert u.min() >= -1e-12 * u.max()


def test_lumped_mass_keeps_positivity_where_consistent_undershoots(cavity):
    fem, xy, area = cavity
    alpha = 1e-4  # m^2: h^2 / alpha = 16, far below the mesh resolution
    cons = Potential(fem, alpha, xy, area, "conservative")
    lump = Potential(fem, alpha, xy, area, "conservative", lumped=True)
    a = lump.matrix.tocoo()
    assert a.data[a.row != a.col].max() <= 0  # an M-matrix: A^-1 >= 0
    rng = np.random.default_rng(6)
    worst_cons = worst_lump = 0.0
    for _ in range(20):
        m = np.zeros(len(xy))
        m[rng.integers(0, len(xy), 3)] = 1.0
        uc, ul = cons.solve(m), lump.solve(m)
        worst_cons, worst_lump = min(worst_cons, uc.min() / uc.max()), min(worst_lump, ul.min() / ul.max())
        assert lump.integral(ul) == pytest.approx(float(m @ area), rel=1e-10)
    assert worst_cons < -1e-3  # why the lumped option exists
    assert worst_lump >= -1e-12


def test_factorised_once(cavity, monkeypatch):
    calls = []
    real = potential_mod.splu
    monkeypatch.setattr(potential_mod, "splu", lambda *a, **k: calls.append(1) or real(*a, **k))
    monkeypatch.setattr(potential_mod, "_cholmod", None)
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area)
    assert p.factorizations == 1 and len(calls) == 1 and p.backend == "splu"
    m = np.random.default_rng(7).random(len(xy))
    u1 = p.solve(m)
    u2 = p.solve(2.0 * m)
    assert p.factorizations == 1 and len(calls) == 1
    assert np.allclose(u2, 2.0 * u1, rtol=1e-12)
    residual = p.matrix @ u1 - p.load(m)
    assert np.abs(residual).max() < 1e-12 * np.abs(p.load(m)).max()


def test_gradient_points_to_a_gaussian_bump(cavity):
    fem, xy, area = cavity
    x0, s = np.array([0.3, 0.7]), 0.05
    m = np.exp(-0.5 * np.sum((xy - x0) ** 2, axis=1) / s ** 2)
    for proj in PROJECTIONS:
        p = Potential(fem, ALPHA, xy, area, proj)
        u = p.solve(m)
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        pts = x0 + 0.15 * np.column_stack([np.cos(ang), np.sin(ang)])
        g = p.gradient(u, pts)
        to_bump = (x0 - pts) / np.linalg.norm(x0 - pts, axis=1, keepdims=True)
        cos = np.sum(g * to_bump, axis=1) / np.linalg.norm(g, axis=1)
        assert cos.min() > 0.97, proj


def test_gradient_outside_the_mesh_uses_the_nearest_element(cavity):
    fem, xy, area = cavity
    p = Potential(fem, ALPHA, xy, area)
    u = p.solve(np.exp(-np.sum((xy - 0.5) ** 2, axis=1) / 0.02))
    inside = np.array([[0.5, 0.999], [0.6999, 0.4], [0.25, 0.0005]])
    outside = np.array([[0.5, 1.0 + 1e-4], [0.7 + 1e-4, 0.4], [0.25, -1e-4]])
    e_in, _ = p.locator.locate(inside)
    e_out, _ = p.locator.locate(outside)
    assert np.all(e_in >= 0) and np.all(e_out < 0)
    g_in, g_out = p.gradient(u, inside), p.gradient(u, outside)
    assert np.all(np.isfinite(g_out))
    assert np.allclose(g_out, g_in, rtol=0.2, atol=1e-3 * np.abs(g_in).max())


def test_bad_input():
    dom = rectangle_domain(1.0, 1.0)
    fem = triangulate(dom, 0.25)
    xy, area = np.array([[0.5, 0.5]]), np.array([1.0])
    with pytest.raises(ValueError, match="alpha"):
        Potential(fem, 0.0, xy, area)
    with pytest.raises(ValueError, match="projection"):
        Potential(fem, 1.0, xy, area, "cubic")
    with pytest.raises(ValueError, match="cell"):
        Potential(fem, 1.0, xy, np.ones(2))
    p = Potential(fem, 1.0, xy, area)
    with pytest.raises(ValueError, match="shape"):
        p.solve(np.ones(3))


def test_point_locator_lives_in_femmesh():
    assert stokes.PointLocator is femmesh.PointLocator
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    t = np.array([[0, 1, 2], [1, 3, 2]])
    e, lam = femmesh.PointLocator(p, t).locate(np.array([[0.2, 0.2], [0.9, 0.8], [2.0, 2.0], [np.nan, 0.0]]))
    assert e.tolist() == [0, 1, -1, -1]
    assert np.allclose(lam[0], [0.6, 0.2, 0.2])


@pytest.fixture(scope="module")
def wide_sea():
    """A 30 km square of water (no obstacle), FEM 500 m, FVM 250 m."""
    dom = rectangle_domain(30000.0, 30000.0, [], origin=(-15000.0, -15000.0))
    return triangulate(dom, 500.0), structured_mesh(dom, 250.0)


def test_the_far_scale_keeps_distant_probability_pulling(wide_sea):
    """Two scales: a mass at R pulls the agents like K1(R / sqrt(A)) / (alpha + A) (about 1 / R within
    sqrt(A)); the paper's single alpha like K1(R / sqrt(alpha)), which is nothing beyond a few sqrt(alpha)."""
    from scipy.special import k1

    fem, fvm = wide_sea
    xy, a = fvm.cell_centres[:, :2], fvm.cell_areas
    m = np.exp(-0.5 * (xy[:, 0] ** 2 + xy[:, 1] ** 2) / 200.0 ** 2)
    m /= m @ a
    alpha, far = 1e5, 5000.0 ** 2
    single = Potential(fem, alpha, xy, a)
    two = Potential(fem, alpha, xy, a, far_alpha=far)
    radii = np.array([2000.0, 4000.0, 6000.0])  # well inside the 15 km to the Neumann edges
    pts = np.column_stack([radii, np.zeros(3)])
    g2 = two.gradient(two.solve(m), pts)
    g1 = single.gradient(single.solve(m), pts)
    assert np.all(g2[:, 0] < 0)  # toward the mass
    mag2 = np.hypot(*g2.T)
    expected = far / (alpha + far) * k1(radii / np.sqrt(far)) / (2 * np.pi * far ** 1.5)  # a point mass, free space
    np.testing.assert_allclose(mag2, expected, rtol=0.1)
    # how the pull falls from 2 to 6 km: K1 of sqrt(A) (a fifth) against K1 of sqrt(alpha) (some 1e-6)
    mag1 = np.hypot(*g1.T)
    assert mag2[2] / mag2[0] > 0.15 and mag1[2] / mag1[0] < 1e-4
    # both parts keep the integral of the load (m as the FEM sees it), so their weighted sum does
    assert two.integral(two.solve(m)) == pytest.approx(single.integral(single.solve(m)), rel=1e-9)
    # near the mass both scales pull alike: the paper's behaviour there, to within the weights
    near = np.array([[300.0, 0.0]])
    ratio = np.hypot(*two.gradient(two.solve(m), near).T) / np.hypot(*single.gradient(single.solve(m), near).T)
    # (alpha grad u_alpha + A grad u_A) / (alpha + A) against grad u_alpha: both parts ~ M / (2 pi r) near the mass
    assert 0.9 < ratio[0] * (alpha + far) / (2 * alpha) < 2.2
