"""m as weighted members: the Leeway members against the ensemble they stand for (drawn here by
the ensemble's own sampler, a path the members do not share), the jibe exchange against its exact
solution, the sink acting on every member at the same rate, the growing D against the ballistic
spread of a Gaussian, conservation, and a state of another run refused."""

import math

import numpy as np
import pytest
import shapely

from ergosearch.domain.geometry import Domain
from ergosearch.mesh.fvmesh import structured_mesh
from ergosearch.physics.flow import uniform_flux
from ergosearch.physics.leeway import LeewayEnsemble, jibe_rate, leeway_class
from ergosearch.physics.leewaymembers import displacement_factor, error_velocity, leeway_members
from ergosearch.physics.members import MemberField
from ergosearch.physics.probability import GridField
from ergosearch.physics.transport import Transport

SENSOR = {"kind": "gaussian", "mu": 0.8, "sigma": 30.0, "radius": 60.0, "speed": 10.0}


def _members_moments(M, wind):
    """Mean (2,) and covariance (2, 2) of the leeway velocity (m/s) over the members plus their
    isotropic residual (error r (cm/s)^2 times |g e / 100|^2 on each axis)."""
    v = np.array([M.velocity(k, wind) for k in range(len(M))])
    w = M.weights
    mean = w @ v
    d = v - mean
    f = error_velocity(wind)
    cov = (w[:, None, None] * np.einsum("ki,kj->kij", d, d)).sum(0) + (w @ M.residual) * float(f @ f) * np.eye(2)
    return mean, cov


@pytest.mark.parametrize("key", ["PIW-1", "LIFE-RAFT-DB-10", "PIW-4"])
@pytest.mark.parametrize("wind", [(0.0, 10.0), (6.0, -4.0)])
def test_the_members_mean_and_covariance_are_the_ensembles(key, wind):
    """Without jibes, each object keeps its velocity: the members (3 x 3 classes per slope) and their
    residual must give the velocity mean and covariance of 400 000 objects drawn as the targets draw them."""
    obj = leeway_class(key)
    w = np.array(wind)
    ens = LeewayEnsemble.draw(obj, 400_000, np.random.default_rng(3), 0.0)
    v = ens.velocity(np.arange(400_000), np.tile(w, (400_000, 1)))
    M = leeway_members(obj, 0.0, classes=3)
    mean, cov = _members_moments(M, w)
    assert M.weights.sum() == pytest.approx(1.0, abs=1e-12)
    scale = math.sqrt(np.trace(np.cov(v.T)))
    np.testing.assert_allclose(mean, v.mean(axis=0), atol=4 * scale / math.sqrt(400_000))
    np.testing.assert_allclose(cov, np.cov(v.T), atol=0.01 * scale ** 2)
    # one class cannot hold the anisotropy: the covariance is isotropic in its error part
    M1 = leeway_members(obj, 0.0, classes=1)
    assert len(M1) == len(M) // 9
    _, cov1 = _members_moments(M1, w)
    assert np.trace(cov1) == pytest.approx(np.trace(np.cov(v.T)), rel=0.01)


def test_person_in_water_members_merge_the_two_sides():
    """PIW-1's sides differ only by the slope's sign: right with a flipped slope is left. Two slope
    classes x 2 x 2 error classes, each paired with its twin of the other slope by the jibes; the
    classes hold all but the mean within-class variance, which D holds."""
    M = leeway_members(leeway_class("PIW-1"), jibe_rate(0.04), classes=2)
    assert len(M) == 8 and M.pairs == ((0, 4), (1, 5), (2, 6), (3, 7))
    np.testing.assert_allclose(M.weights, 0.125)
    assert "8 members (2 crosswind slopes" in M.describe()
    raft = leeway_members(leeway_class("LIFE-RAFT-DB-10"), jibe_rate(0.04), classes=3)
    slopes = len(set(np.round(raft.coefficients.cw_slope, 9)))
    assert f"{len(raft)} members ({slopes} crosswind slopes" in raft.describe() and slopes == 4  # +-0.45, +-0.62
    assert 0 < M.residual[0] < 0.5 * 9.4 ** 2  # the mean within-half variance of a normal is 1 - 2/pi of it


def test_the_displacement_factor_of_a_steady_and_a_turning_wind():
    f = error_velocity(np.array([[0.0, 10.0]]))  # g = 1: 1 cm/s of error moves 0.01 m/s north
    np.testing.assert_allclose(f, [[0.0, 0.01]])
    A = displacement_factor(np.array([0.0]), f, 100.0, np.array([100.0, 1100.0]))
    np.testing.assert_allclose(A, [[0.0, 0.0], [0.0, 10.0]], atol=1e-12)
    # a wind that turns back: the errors' displacement comes back to 0 (variance shrinks, D clipped at 0)
    times = np.array([0.0, 1000.0, 1001.0, 2001.0])
    fw = error_velocity(np.array([[0.0, 10.0], [0.0, 10.0], [0.0, -10.0], [0.0, -10.0]]))
    A = displacement_factor(times, fw, 0.0, np.array([1000.0, 2001.0]))
    assert A[0, 1] == pytest.approx(10.0, abs=0.01) and abs(A[1, 1]) < 0.02


def _box(size=2000.0, h=50.0):
    box = shapely.box(0, 0, size, size)
    dom = Domain(water=box, outer=box, outer_patch="walls", outer_is_wall=True, solids=(), crs=None)
    return structured_mesh(dom, h)


def _field(mesh, velocities, weights, variance=lambda k, t: 0.0, pairs=(), rate=0.0, D=0.0):
    trs = [Transport(mesh, uniform_flux(mesh, u), None, D, scheme="weno5", divergent=True) for u in velocities]
    return MemberField(mesh.cell_centres[:, :2], mesh.cell_areas, SENSOR, trs, np.array(weights), variance, pairs, rate)


def test_the_jibe_exchange_is_the_two_state_solution_and_keeps_the_mass():
    mesh = _box()
    f = _field(mesh, [(0.0, 0.0), (0.0, 0.0)], [0.9, 0.1], pairs=[(0, 1)], rate=1e-3)
    m0 = np.zeros(mesh.n_cells)
    m0[mesh.n_cells // 2] = 1.0 / mesh.cell_areas[0]
    f.start(m0)
    for k in range(50):
        f.advance(10.0 * k, 10.0)
    share = f.member_mass()
    diff = 0.8 * math.exp(-2 * 1e-3 * 500.0)  # (0.9 - 0.1) decays at 2 X
    assert share[0] - share[1] == pytest.approx(diff, rel=1e-9)
    assert share.sum() == pytest.approx(1.0, abs=1e-12) and f.members.min() >= 0


def test_the_sink_acts_on_every_member_as_on_their_sum():
    mesh = _box()
    rng = np.random.default_rng(2)
    m0 = rng.random(mesh.n_cells) / mesh.cell_areas.sum()
    f = _field(mesh, [(0.1, 0.0), (0.0, 0.1), (0.0, 0.0)], [0.5, 0.3, 0.2])
    g = GridField(mesh.cell_centres[:, :2], mesh.cell_areas, SENSOR)
    f.start(m0)
    g.start(m0)
    args = (np.array([900.0, 1100.0]), np.array([1000.0, 950.0]), np.array([0.3, 2.0]), np.array([0.0, 0.05]),
            np.array([10.0, 10.0]), 3.0)
    got, want = f.sense(*args), g.sense(*args)
    assert got == pytest.approx(want, rel=1e-12) and got > 0
    np.testing.assert_allclose(f.field(), g.field(), rtol=1e-12, atol=0)
    assert f.detected.sum() == pytest.approx(got, rel=1e-12)


def test_a_growing_D_gives_the_ballistic_spread_of_a_gaussian():
    """Variance V(t) = s^2 t^2 (a Gaussian velocity error s): the member's D = V'/2 = s^2 t gives m the
    variance s^2 t^2 on each axis at every time, where a constant D fitted at the end would not."""
    mesh = _box(8000.0, 80.0)
    s2 = 0.05 ** 2
    f = _field(mesh, [(0.0, 0.0)], [1.0], variance=lambda k, t: s2 * t * t)
    xy = mesh.cell_centres[:, :2]
    m0 = np.exp(-((xy - 4000.0) ** 2).sum(axis=1) / (2 * 200.0 ** 2))
    f.start(m0 / np.dot(m0, mesh.cell_areas))

    def var():
        w = f.field() * mesh.cell_areas
        c = w @ xy
        return (w @ (xy - c) ** 2) / w.sum()

    v0 = var()
    t = 0.0
    for checkpoint in (3000.0, 6000.0):
        while t < checkpoint:
            f.advance(t, 30.0)
            t += 30.0
        np.testing.assert_allclose(var() - v0, s2 * t * t, rtol=0.02)
    assert f.mass() == pytest.approx(1.0, abs=1e-12)


def test_a_state_of_another_member_count_is_refused():
    mesh = _box()
    f = _field(mesh, [(0.0, 0.0), (0.0, 0.0)], [0.5, 0.5])
    with pytest.raises(ValueError, match="holds m as 3 members, this run has 2"):
        f.restore(np.zeros(mesh.n_cells), {"members": np.zeros((3, mesh.n_cells))})
    with pytest.raises(ValueError, match="weights summing to 1"):
        _field(mesh, [(0.0, 0.0)], [0.5])


def test_members_moved_every_ten_periods_follow_those_moved_every_period_and_resume_mid_cycle():
    """Moved every 10 control periods (over the time since they were last moved), the members end
    where those moved every period end (a Gaussian carried 600 m and spread: L1 distance of the
    fields < 1 %), with the same mass; a state taken between two moves resumes bit for bit."""
    mesh = _box(4000.0, 50.0)
    xy = mesh.cell_centres[:, :2]
    m0 = np.exp(-((xy - 1500.0) ** 2).sum(axis=1) / (2 * 150.0 ** 2))
    m0 /= np.dot(m0, mesh.cell_areas)

    def field(every):
        f = _field(mesh, [(0.3, 0.1), (0.1, 0.3)], [0.6, 0.4], variance=lambda k, t: (0.02 * t) ** 2, pairs=[(0, 1)],
                   rate=1e-4)
        f.every, f.dt = every, 3.0
        f.start(m0)
        return f

    a, b = field(1), field(10)
    for k in range(700):
        a.advance(3.0 * k, 3.0)
        b.advance(3.0 * k, 3.0)
    assert b.since == pytest.approx(2100.0)
    assert np.dot(np.abs(a.field() - b.field()), mesh.cell_areas) < 0.01
    assert b.mass() == pytest.approx(a.mass(), rel=1e-9)
    c, d = field(10), field(10)
    for k in range(25):
        c.advance(3.0 * k, 3.0)
    d.restore(c.field(), {k: np.array(v, copy=True) for k, v in c.state().items()})
    for k in range(25, 60):
        c.advance(3.0 * k, 3.0)
        d.advance(3.0 * k, 3.0)
    np.testing.assert_array_equal(c.members, d.members)


def test_the_diffusion_alone_keeps_the_budget_and_m_positive_at_the_open_sea():
    """The split diffusion on an open box with a uniform current: what leaves is what diffused out
    where the flow enters (the mass before = after + outflow, to round-off), m stays >= 0, and an
    advection step with it matches the combined weno5 step with the same D (L1 < 2 %)."""
    box = shapely.box(0, 0, 2000, 2000)
    dom = Domain(water=box, outer=box, outer_patch="openSea", outer_is_wall=False, solids=(), crs=None)
    mesh = structured_mesh(dom, 50.0)
    xy = mesh.cell_centres[:, :2]
    m0 = np.exp(-((xy - [150.0, 1000.0]) ** 2).sum(axis=1) / (2 * 120.0 ** 2))
    m0 /= np.dot(m0, mesh.cell_areas)
    flux = uniform_flux(mesh, (0.05, 0.0))
    split = Transport(mesh, flux, None, 0.0, scheme="weno5")
    whole = Transport(mesh, flux, None, 20.0, scheme="weno5")
    a, b = m0.copy(), m0.copy()
    out_a = out_b = 0.0
    for k in range(40):
        a, o = split.step(a, 30.0 * k, 30.0)
        a, o2 = split.diffuse(a, 30.0 * k, 30.0, 20.0)
        out_a += o + o2
        b, o = whole.step(b, 30.0 * k, 30.0)
        out_b += o
    assert out_a > 0.01 and a.min() >= 0
    assert np.dot(a, mesh.cell_areas) + out_a == pytest.approx(1.0, abs=1e-12)
    assert np.dot(np.abs(a - b), mesh.cell_areas) < 0.02
    assert out_a == pytest.approx(out_b, rel=0.05)
