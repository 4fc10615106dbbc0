"""Physics tests for ergosearch.stokes (Taylor-Hood lid-driven Stokes cavity)."""

import numpy as np
import pytest
import skfem
from skfem.helpers import grad

from ergosearch.physics.stokes import PointLocator, lid_driven_stokes

# Stokes (Re = 0) unit lid-driven cavity, primary vortex (series solution,
# e.g. Shankar & Deshpande 2000): psi_min = -0.100076 at (0.5, 0.7626).
PSI_MIN_REF = -0.100076
PSI_MIN_XY = (0.5, 0.7626)


def _top_edges(p: np.ndarray, t: np.ndarray, y_top: float = 1.0) -> np.ndarray:
    """Boundary edges (K,2) with both nodes on y = y_top."""
    m = skfem.MeshTri(np.ascontiguousarray(p.T), np.ascontiguousarray(t.T))
    f = m.facets[:, m.boundary_facets()]
    return f[:, np.all(np.isclose(m.p[1, f], y_top), axis=0)].T


def _cavity_mesh(n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    m = skfem.MeshTri.init_sqsymmetric().refined(n)
    return m.p.T.copy(), m.t.T.copy()


def _obstacle_mesh(n: int = 50, box=(0.7, 0.2, 0.8, 0.6)) -> tuple[np.ndarray, np.ndarray]:
    """Structured mesh of [0,1]^2 with the triangles inside `box` removed.

    Nodes strictly inside the box are left in as orphans on purpose."""
    g = np.linspace(0.0, 1.0, n + 1)
    m = skfem.MeshTri.init_tensor(g, g)
    c = m.p[:, m.t].mean(axis=1)
    x0, y0, x1, y1 = box
    inside = (c[0] > x0) & (c[0] < x1) & (c[1] > y0) & (c[1] < y1)
    return m.p.T.copy(), m.t[:, ~inside].T.copy()


@pytest.fixture(scope="module")
def cavity():
    p, t = _cavity_mesh(4)
    return lid_driven_stokes(p, t, _top_edges(p, t))


@pytest.fixture(scope="module")
def obstacle():
    p, t = _obstacle_mesh()
    return lid_driven_stokes(p, t, _top_edges(p, t))


def test_psi_min_matches_literature(cavity):
    g = np.linspace(-0.05, 0.05, 101)
    xy = np.array(PSI_MIN_XY) + np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    psi = cavity.stream_function(xy)
    k = np.argmin(psi)
    assert psi[k] == pytest.approx(PSI_MIN_REF, rel=0.005)
    assert np.hypot(*(xy[k] - PSI_MIN_XY)) < 0.02
    # psi is constant (0) on the cavity walls
    s = np.linspace(0, 1, 41)
    walls = np.concatenate([np.c_[s * 0, s], np.c_[s, s * 0], np.c_[s * 0 + 1, s], np.c_[s, s * 0 + 1]])
    assert np.abs(cavity.stream_function(walls)).max() < 0.01 * abs(PSI_MIN_REF)


def test_centreline_velocity(cavity):
    y = np.linspace(0, 1, 1001)
    u = cavity.velocity(np.c_[np.full_like(y, 0.5), y])
    k = np.argmin(u[:, 0])
    # approximate reference: u_min ~ -0.21 near y ~ 0.53 (mesh-converged
    # value of this discretisation: -0.2078 at y = 0.536)
    assert u[k, 0] == pytest.approx(-0.21, rel=0.03)
    assert 0.51 < y[k] < 0.56
    assert np.abs(u[:, 1]).max() < 1e-3          # v = 0 on x = 0.5 by symmetry


def test_mirror_symmetry(cavity):
    rng = np.random.default_rng(1)
    xy = rng.uniform(0.0, 1.0, (500, 2))
    u = cavity.velocity(xy)
    um = cavity.velocity(np.c_[1.0 - xy[:, 0], xy[:, 1]])
    assert np.abs(u[:, 0] - um[:, 0]).max() < 1e-8
    assert np.abs(u[:, 1] + um[:, 1]).max() < 1e-8
    assert np.abs(u).max() > 0.1


def test_discrete_divergence_small(cavity):
    sb = cavity.basis_u
    uh = sb.interpolate(cavity.u)

    @skfem.Functional
    def abs_div(w):
        return np.abs(w["u"].grad[0, 0] + w["u"].grad[1, 1])

    @skfem.Functional
    def abs_grad(w):
        return np.sqrt(np.sum(w["u"].grad ** 2, axis=(0, 1)))

    ratio = abs_div.assemble(sb, u=uh) / abs_grad.assemble(sb, u=uh)
    assert ratio < 0.05
    # Taylor-Hood divergence is not pointwise zero but converges: O(h)
    p, t = _cavity_mesh(3)
    coarse = lid_driven_stokes(p, t, _top_edges(p, t))
    uc = coarse.basis_u.interpolate(coarse.u)
    ratio_coarse = (abs_div.assemble(coarse.basis_u, u=uc)
                    / abs_grad.assemble(coarse.basis_u, u=uc))
    assert ratio < 0.6 * ratio_coarse
    # weak divergence (tested against P1 pressures) vanishes to solver accuracy
    b = skfem.BilinearForm(lambda u, q, w: (grad(u)[0, 0] + grad(u)[1, 1]) * q)
    bu = skfem.asm(b, sb, cavity.basis_p) @ cavity.u
    assert np.abs(bu).max() < 1e-9


def test_boundary_conditions(cavity):
    s = np.linspace(0.0, 1.0, 201)
    walls = np.concatenate([np.c_[s * 0, s], np.c_[s, s * 0], np.c_[s * 0 + 1, s]])
    assert np.abs(cavity.velocity(walls)).max() < 1e-10
    lid = np.c_[np.linspace(0.1, 0.9, 81), np.ones(81)]
    assert np.abs(cavity.velocity(lid) - [1.0, 0.0]).max() < 1e-10
    assert np.all(cavity.velocity(np.array([[0.0, 1.0], [1.0, 1.0]])) == 0.0)  # corners: no slip


def test_lid_velocity_scaling_and_direction():
    p, t = _cavity_mesh(3)
    lid = _top_edges(p, t)
    ref = lid_driven_stokes(p, t, lid)
    fl = lid_driven_stokes(p, t, lid, lid_velocity=(-2.0, 0.0))
    xy = np.random.default_rng(2).uniform(0, 1, (200, 2))
    assert np.allclose(fl.velocity(xy), -2.0 * ref.velocity(xy), atol=1e-9)


def test_velocity_matches_skfem_probes(cavity):
    xy = np.random.default_rng(3).uniform(0.01, 0.99, (2, 100))
    ref = (cavity.basis_u.probes(xy) @ cavity.u).reshape(2, -1).T
    assert np.abs(cavity.velocity(xy.T) - ref).max() < 1e-12


def test_outside_points_and_orientation():
    p, t = _cavity_mesh(3)
    lid = _top_edges(p, t)
    a = lid_driven_stokes(p, t, lid)
    b = lid_driven_stokes(p, t[:, ::-1], lid)      # clockwise triangles
    xy = np.random.default_rng(4).uniform(0, 1, (200, 2))
    assert np.allclose(a.velocity(xy), b.velocity(xy), atol=1e-10)
    out = np.array([[-0.1, 0.5], [1.2, 0.5], [0.5, 1.0001], [0.5, -3.0]])
    assert np.all(a.velocity(out) == 0.0)


def test_bad_lid_raises():
    p, t = _cavity_mesh(2)
    centre = int(np.argmin(np.hypot(p[:, 0] - 0.5, p[:, 1] - 0.5)))
    with pytest.raises(ValueError):
        lid_driven_stokes(p, t, np.array([[0, centre]]))


def test_obstacle_no_flow_inside_and_on_walls(obstacle):
    g = np.linspace(0.0, 1.0, 41)
    inside = np.stack(np.meshgrid(0.7 + 0.1 * g[1:-1], 0.2 + 0.4 * g[1:-1]), -1).reshape(-1, 2)
    assert np.all(obstacle.velocity(inside) == 0.0)
    rim = np.concatenate([np.c_[0.7 + 0 * g, 0.2 + 0.4 * g], np.c_[0.8 + 0 * g, 0.2 + 0.4 * g],
                          np.c_[0.7 + 0.1 * g, 0.2 + 0 * g], np.c_[0.7 + 0.1 * g, 0.6 + 0 * g]])
    assert np.abs(obstacle.velocity(rim)).max() < 1e-10


def test_obstacle_flow_goes_around(obstacle):
    # horizontal cut y = 0.4 through the obstacle: downward flow in the gap
    # between obstacle and right wall, balanced by upward flow on the left.
    x = np.linspace(0.0, 1.0, 4001)
    v = obstacle.velocity(np.c_[x, np.full_like(x, 0.4)])[:, 1]
    gap = x > 0.8
    flux_gap = np.trapezoid(v[gap], x[gap])
    flux_left = np.trapezoid(v[x < 0.7], x[x < 0.7])
    assert flux_gap < -1e-3                        # flow passes the gap downwards
    assert flux_left > 1e-3
    assert abs(flux_gap + flux_left) < 0.01 * abs(flux_gap)   # mass conservation
    # psi is constant on the obstacle boundary (u = 0 there), and differs
    # from the outer wall value because fluid circulates around the obstacle
    g = np.linspace(0.0, 1.0, 41)
    rim = np.concatenate([np.c_[0.7 + 0 * g, 0.2 + 0.4 * g], np.c_[0.8 + 0 * g, 0.2 + 0.4 * g]])
    psi_rim = obstacle.stream_function(rim)
    assert np.ptp(psi_rim) < 0.02 * abs(flux_gap)
    assert psi_rim.mean() == pytest.approx(flux_gap, rel=0.02)


def test_point_locator_barycentric():
    p, t = _obstacle_mesh(10)
    loc = PointLocator(p, t)
    xy = np.random.default_rng(5).uniform(0, 1, (1000, 2))
    e, lam = loc.locate(xy)
    ok = e >= 0
    rebuilt = np.einsum("ni,nij->nj", lam[ok], p[t[e[ok]]])
    assert np.allclose(rebuilt, xy[ok])
    box = (xy[:, 0] > 0.7) & (xy[:, 0] < 0.8) & (xy[:, 1] > 0.2) & (xy[:, 1] < 0.6)
    assert np.array_equal(~ok, box)


def test_direct_fallback_agrees_with_cg(monkeypatch):
    import ergosearch.physics.stokes as stokes

    p, t = _obstacle_mesh(20)
    lid = _top_edges(p, t)
    iterative = lid_driven_stokes(p, t, lid)
    monkeypatch.setattr(stokes, "cg", lambda *a, **k: (None, 1))   # force CG "failure"
    direct = lid_driven_stokes(p, t, lid)
    xy = np.random.default_rng(6).uniform(0, 1, (500, 2))
    assert np.abs(iterative.velocity(xy) - direct.velocity(xy)).max() < 1e-8
    assert np.abs(iterative.p - direct.p).max() < 1e-6
