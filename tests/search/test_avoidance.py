# SPDX-License-Identifier: GPL-3.0-or-later
"""Tests of ergosearch.avoidance: the clearance delta holds along every simulated trajectory.

Each simulation flies the approved turn rates with agents.advance and measures, with
shapely and dense sampling (50 points per step) independently of the module's own
geometry, the smallest distance to the water boundary and between agents at equal times.
"""

from pathlib import Path

import numpy as np
import pytest
import shapely

from ergosearch.domain.geometry import geojson_domain, rectangle_domain
from ergosearch.search.agents import advance, arc_points, heading_rate
from ergosearch.search.avoidance import Avoidance
from ergosearch.search.clearance import point_segment_distance, segment_distance

SAMPLES = 50
REL = 1e-9
CAVITY = dict(r_min=0.01, clearance=0.01, v=0.015, dt=0.2)
UNIJE = dict(r_min=100.0, clearance=50.0, v=10.0, dt=3.0)
OBSTACLE = [(0.7, 0.2), (0.8, 0.2), (0.8, 0.6), (0.7, 0.6)]
# two blocks leave a channel 0.06 = 2 (2 R + delta) wide, 0.12 <= y <= 0.18, for 0.2 <= x <= 0.4
CHANNEL_BLOCKS = [
    [(0.2, 0.0), (0.4, 0.0), (0.4, 0.12), (0.2, 0.12)],
    [(0.2, 0.18), (0.4, 0.18), (0.4, 0.3), (0.2, 0.3)],
]


def coastline_path() -> Path:
    local = Path(__file__).resolve().parents[2] / "templates/unije/coastline.geojson"
    return local if local.exists() else Path("/work/shared/data/unije_islands.geojson")


@pytest.fixture(scope="module")
def cavity():
    return rectangle_domain(1.0, 1.0, [OBSTACLE]).water


@pytest.fixture(scope="module")
def channel():
    return rectangle_domain(0.6, 0.3, CHANNEL_BLOCKS).water


@pytest.fixture(scope="module")
def unije():
    return geojson_domain(coastline_path(), (14.27, 44.57, 14.38, 44.70)).water


def boundary_distance(boundary, points, near: float) -> float:
    """Smallest GEOS distance (m) from points (K, 2) to the prepared boundary; inf beyond `near`."""
    pts = shapely.points(points)
    close = shapely.dwithin(boundary, pts, near)  # prepared: fast on the coastline
    return float(np.min(shapely.distance(boundary, pts[close]))) if close.any() else np.inf


class Record:
    """Smallest clearances (m) met in a simulation."""

    def __init__(self):
        self.boundary = np.inf
        self.agents = np.inf
        self.omega = 0.0
        self.modified = 0
        self.steps = 0


def check_invariant(av: Avoidance, water, x, y, theta) -> None:
    """Every agent is on its committed circle, and the circles are clear (shapely distances)."""
    R, d = av.r_min, av.clearance
    c, s = av.centres, av.sides
    assert set(np.unique(s)) <= {-1, 1}
    on = np.column_stack([x - s * R * np.sin(theta), y + s * R * np.cos(theta)])
    assert np.max(np.hypot(*(on - c).T)) <= 1e-9 * R
    pts = shapely.points(c)
    assert np.all(shapely.contains(water, pts))
    assert np.min(shapely.distance(pts, water.boundary)) >= (R + d) * (1 - REL)
    if len(c) > 1:
        sep = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
        sep[np.diag_indices(len(c))] = np.inf
        assert sep.min() >= (2 * R + d) * (1 - REL)


def simulate(av: Avoidance, water, x, y, theta, desired, steps: int) -> Record:
    """Fly `steps` control periods; desired(k, x, y, theta) gives the wished turn rates."""
    rec = Record()
    boundary = water.boundary
    shapely.prepare(water)
    shapely.prepare(boundary)
    av.start(x, y, theta)
    check_invariant(av, water, x, y, theta)
    n = len(x)
    for k in range(steps):
        wd = desired(k, x, y, theta)
        w = av.choose(x, y, theta, wd)
        assert w.shape == (n,)
        rec.omega = max(rec.omega, np.max(np.abs(w)) / av.omega_max)
        rec.modified += int(np.sum(w != np.clip(wd, -av.omega_max, av.omega_max)))
        p = arc_points(x, y, theta, w, av.v, av.dt, SAMPLES)  # (S+1, n, 2)
        flat = p.reshape(-1, 2)
        assert np.all(shapely.contains_xy(water, flat[:, 0], flat[:, 1]))
        rec.boundary = min(rec.boundary, boundary_distance(boundary, flat, 3 * av.clearance))
        if n > 1:
            dd = np.hypot(p[:, :, None, 0] - p[:, None, :, 0], p[:, :, None, 1] - p[:, None, :, 1])
            dd[:, np.arange(n), np.arange(n)] = np.inf
            rec.agents = min(rec.agents, dd.min())
        x, y, theta = advance(x, y, theta, w, av.v, av.dt)
        check_invariant(av, water, x, y, theta)
        rec.steps += 1
    return rec


def assert_clear(av: Avoidance, rec: Record) -> None:
    d = av.clearance
    print(f"min clearance / delta: boundary {rec.boundary / d:.9f}, agents {rec.agents / d:.9f}; "
          f"modified {rec.modified}, max |omega|/omega_max {rec.omega}")
    assert rec.boundary >= d * (1 - REL)
    assert rec.agents >= d * (1 - REL)
    assert rec.omega <= 1.0


def steer(av: Avoidance, points):
    """Desired rates: each agent steers toward points(k, x, y) (n, 2), within the turn-rate limit."""

    def desired(k, x, y, theta):
        p = points(k, x, y)
        return heading_rate(theta, p[:, 0] - x, p[:, 1] - y, av.omega_max, av.dt)

    return desired


# ---- geometry helpers: exact, checked against shapely ----------------------------------------

def test_segment_distances_match_shapely():
    rng = np.random.default_rng(0)
    p0, p1, q0, q1 = rng.uniform(-1, 1, (4, 3000, 2))
    q1[:100] = q0[:100]  # degenerate segments
    p1[100:200] = p0[100:200] + 1e-9 * (p1[100:200] - p0[100:200])
    mine = np.array([point_segment_distance(*q, *a, *b) for q, a, b in zip(q0, p0, p1)])
    ref = shapely.distance(shapely.points(q0), shapely.linestrings(np.stack([p0, p1], axis=1)))
    assert np.allclose(mine, ref, atol=1e-14, rtol=0)
    mine = np.array([segment_distance(*a, *b, *c, *e) for a, b, c, e in zip(p0, p1, q0, q1)])
    ref = np.array([shapely.distance(shapely.LineString([a, b]),
                                     shapely.LineString([c, e]) if np.any(c != e) else shapely.Point(c))
                    for a, b, c, e in zip(p0, p1, q0, q1)])
    assert np.allclose(mine, ref, atol=1e-14, rtol=0)
    assert np.sum(ref == 0.0) > 100 and np.any(ref > 0.1)  # both crossings and separated pairs occurred


def test_sampling_bound_holds_for_arcs():
    """|p(t) - chord(t)| <= (dt/n)^2 v |omega| / 8 at equal times: what the module relies on."""
    rng = np.random.default_rng(1)
    v, dt, n = 10.0, 3.0, 3
    omega = rng.uniform(-0.1, 0.1, 200)
    theta = rng.uniform(-np.pi, np.pi, 200)
    fine = arc_points(0.0, 0.0, theta, omega, v, dt, n * 400)  # (n*400+1, k, 2)
    coarse = fine[::400]
    tau = (np.arange(401) / 400)[:, None, None]
    worst = 0.0
    for i in range(n):
        chord = coarse[i] + tau * (coarse[i + 1] - coarse[i])
        dev = np.hypot(*(fine[400 * i : 400 * i + 401] - chord).transpose(2, 0, 1)).max(axis=0)
        bound = (dt / n) ** 2 * v * np.abs(omega) / 8
        assert np.all(dev <= bound * (1 + 1e-9) + 1e-12)
        worst = max(worst, np.max(dev / np.maximum(bound, 1e-300)))
    assert worst > 0.99  # the bound is tight, not loose


# ---- start states ---------------------------------------------------------------------------

def test_bad_start_states_raise_naming_the_agent(cavity):
    av = Avoidance(cavity, **CAVITY)
    x, y, th = av.launch_states((0.3, 0.5), 3)
    av.start(x, y, th)  # the good one passes
    bad = x.copy()
    bad[1] = 0.75  # inside the obstacle
    with pytest.raises(ValueError, match=r"agent 1 .*not inside the water"):
        av.start(bad, y, th)
    bx, by, bth = x.copy(), y.copy(), th.copy()
    bx[2], by[2], bth[2] = 0.005, 0.5, np.pi / 2  # heading along the wall, 0.005 m from it
    with pytest.raises(ValueError, match=r"agent 2 .*neither escape circle is clear of the boundary"):
        av.start(bx, by, bth)
    bx, by, bth = x.copy(), y.copy(), th.copy()
    bx[2], by[2], bth[2] = x[0] + 0.012, y[0], th[0]  # too close to agent 0, both circles conflict
    with pytest.raises(ValueError, match=r"agent 2: .*agents \[0\]"):
        av.start(bx, by, bth)
    with pytest.raises(ValueError, match=r"agent 0 .*not inside"):
        av.start([2.0], [0.5], [0.0])


def test_start_finds_a_left_right_assignment():
    """Two agents side by side: only opposite outward circles keep the centres 2R + delta apart."""
    water = rectangle_domain(1.0, 1.0).water
    av = Avoidance(water, **CAVITY)
    gap = 0.012  # agents 0.012 apart: inward circles would overlap, outward ones are 0.032 apart
    av.start([0.5, 0.5 + gap], [0.5, 0.5], [np.pi / 2, np.pi / 2])
    assert list(av.sides) == [1, -1]  # left of a north-bound agent is west


def test_choose_rejects_a_state_off_the_committed_circle(cavity):
    av = Avoidance(cavity, **CAVITY)
    x, y, th = av.launch_states((0.3, 0.5), 2)
    av.start(x, y, th)
    w = av.choose(x, y, th, [0.0, 0.0])
    x1, y1, th1 = advance(x, y, th, w, av.v, av.dt)
    x1[1] += 1e-4
    with pytest.raises(ValueError, match="agent 1 .*off its committed escape circle"):
        av.choose(x1, y1, th1, [0.0, 0.0])


def test_restore_resumes_identically(cavity):
    """A run resumed from saved circles (as a case's time directory holds them) repeats the same rates."""
    av = Avoidance(cavity, **CAVITY)
    x, y, th = av.launch_states((0.6, 0.7), 6)
    av.start(x, y, th)
    goal = np.tile([0.75, 0.65], (6, 1))
    want = lambda x, y, th: heading_rate(th, goal[:, 0] - x, goal[:, 1] - y, av.omega_max, av.dt)  # noqa: E731
    for _ in range(150):
        x, y, th = advance(x, y, th, av.choose(x, y, th, want(x, y, th)), av.v, av.dt)
    saved = (av.centres.tolist(), av.sides.astype(float).tolist())
    other = Avoidance(cavity, **CAVITY)
    other.restore(*saved)
    for _ in range(150):
        w = av.choose(x, y, th, want(x, y, th))
        assert np.array_equal(other.choose(x, y, th, want(x, y, th)), w)
        x, y, th = advance(x, y, th, w, av.v, av.dt)
    centres, sides = saved
    with pytest.raises(ValueError, match="agents 0 and 1 overlap"):
        other.restore([centres[0], centres[0]], sides[:2])
    with pytest.raises(ValueError, match="agent 0 is not clear"):
        other.restore([[0.005, 0.5]], [1])


def test_launch_states_satisfy_the_invariant(cavity, unije):
    for water, par, base, n in ((cavity, CAVITY, (0.0, 0.0), 12), (unije, UNIJE, None, 5)):
        av = Avoidance(water, **par)
        if base is None:  # a coastal base: a point on the coast
            base = tuple(np.asarray(water.exterior.interpolate(0.3, normalized=True).coords[0]))
        x, y, th = av.launch_states(base, n)
        av.start(x, y, th)
        check_invariant(av, water, x, y, th)
        inward = np.asarray(water.representative_point().coords[0]) - base
        x, y, th = av.launch_states(base, n, direction=np.arctan2(inward[1], inward[0]))
        av.start(x, y, th)
        check_invariant(av, water, x, y, th)
    with pytest.raises(ValueError, match="launch places"):
        Avoidance(cavity, **CAVITY).launch_states((0.5, 0.5), 2000)


# ---- no interference when not needed ----------------------------------------------------------

def test_desired_rate_is_kept_far_from_everything():
    water = rectangle_domain(1000.0, 1000.0).water
    par = dict(r_min=1.0, clearance=1.0, v=1.0, dt=0.5)
    av = Avoidance(water, **par)
    rng = np.random.default_rng(4)
    x = np.array([300.0, 700.0, 500.0])
    y = np.array([500.0, 500.0, 200.0])
    th = np.array([0.0, 1.0, 2.0])
    av.start(x, y, th)
    for _ in range(300):
        wd = rng.uniform(-1.0, 1.0, 3) * av.omega_max
        wd[0] = 0.0
        w = av.choose(x, y, th, wd)
        assert np.array_equal(w, wd)
        assert not av.modified.any() and not av.fallback.any()
        x, y, th = advance(x, y, th, w, av.v, av.dt)
    w = av.choose(x, y, th, [5.0, -5.0, 0.0])  # beyond the limit: clipped, not modified
    assert np.array_equal(w, [av.omega_max, -av.omega_max, 0.0])


def test_avoidance_does_interfere_near_a_wall(cavity):
    """Flying straight at a wall is overridden before the wall: the test above can fail."""
    av = Avoidance(cavity, **CAVITY)
    rec = simulate(av, cavity, np.array([0.5]), np.array([0.9]), np.array([np.pi / 2]),
                   lambda k, x, y, th: np.zeros(1), 200)
    assert rec.modified > 0
    assert_clear(av, rec)


# ---- crowded cavity ---------------------------------------------------------------------------

def cavity_swarm(cavity, n):
    av = Avoidance(cavity, **CAVITY)
    x, y, th = av.launch_states((0.4, 0.5), n)
    return av, x, y, th


def test_cavity_random_rates(cavity):
    av, x, y, th = cavity_swarm(cavity, 12)
    rng = np.random.default_rng(5)
    rec = simulate(av, cavity, x, y, th, lambda k, *_: rng.uniform(-1.5, 1.5, 12) * av.omega_max, 600)
    assert_clear(av, rec)


def test_cavity_all_toward_one_point(cavity):
    av, x, y, th = cavity_swarm(cavity, 10)
    rec = simulate(av, cavity, x, y, th, steer(av, lambda k, x, y: np.tile([0.62, 0.4], (len(x), 1))), 700)
    assert rec.modified > 100  # they would collide at the point without the avoidance
    assert_clear(av, rec)


def test_cavity_toward_the_walls_and_obstacle(cavity):
    """Each agent steers at a point beyond the walls or inside the obstacle (changing every 100 steps)."""
    av, x, y, th = cavity_swarm(cavity, 10)
    targets = np.array([[-1.0, 0.5], [2.0, 0.5], [0.5, -1.0], [0.5, 2.0], [0.75, 0.4], [-1, -1], [2, 2]])
    rng = np.random.default_rng(6)
    pick = rng.integers(0, len(targets), (20, 10))
    rec = simulate(av, cavity, x, y, th, steer(av, lambda k, x, y: targets[pick[k // 100]]), 800)
    assert_clear(av, rec)


def test_cavity_head_on(cavity):
    """Pairs of agents facing each other on one line, flying straight."""
    av = Avoidance(cavity, **CAVITY)
    gap = 2 * (2 * av.r_min + av.clearance) * 1.05
    x = np.array([0.2, 0.2 + 4 * gap, 0.2, 0.2 + 4 * gap, 0.2, 0.2 + 4 * gap])
    y = np.array([0.3, 0.3, 0.5, 0.5 + 0.001, 0.8, 0.8])
    th = np.array([0.0, np.pi, 0.0, np.pi, 0.0, np.pi])
    rec = simulate(av, cavity, x, y, th, lambda k, *_: np.zeros(6), 500)
    assert rec.modified > 0
    assert_clear(av, rec)
    # and swapping places: each steers at the other's start
    goal = np.column_stack([x, y])[[1, 0, 3, 2, 5, 4]]
    rec = simulate(av, cavity, x, y, th, steer(av, lambda k, *_: goal), 500)
    assert_clear(av, rec)


# ---- narrow channel -------------------------------------------------------------------------

def test_narrow_channel_two_way_traffic(channel):
    """Three agents on each side shuttle through a channel 2 (2R + delta) wide, meeting head on."""
    av = Avoidance(channel, **CAVITY)
    xl, yl, tl = av.launch_states((0.05, 0.03), 3, direction=np.pi / 2)
    xr, yr, tr = av.launch_states((0.55, 0.03), 3, direction=np.pi / 2)
    x, y, th = np.r_[xl, xr], np.r_[yl, yr], np.r_[tl, tr]
    left, right = np.array([0.05, 0.15]), np.array([0.55, 0.15])
    goal = np.array([right] * 3 + [left] * 3)

    def points(k, x, y):
        reached = np.hypot(*(goal - np.column_stack([x, y])).T) < 0.03
        goal[reached] = np.where(goal[reached] == left, right, left)  # shuttle
        return goal

    rec = simulate(av, channel, x, y, th, steer(av, points), 1500)
    assert_clear(av, rec)


def test_one_agent_gets_through_the_channel(channel):
    """The avoidance is not so cautious that a single agent cannot pass."""
    av = Avoidance(channel, **CAVITY)
    x, y, th = np.array([0.05]), np.array([0.15]), np.array([0.0])
    passed = []

    def desired(k, x, y, theta):
        passed.append(x[0])
        return heading_rate(theta, 0.55 - x, 0.15 - y, av.omega_max, av.dt)

    rec = simulate(av, channel, x, y, th, desired, 400)
    assert_clear(av, rec)
    assert max(passed) > 0.45


# ---- Unije --------------------------------------------------------------------------------

def test_unije_five_agents(unije):
    """Five UAVs from a coastal base chase random points of the lon/lat box (land and sea)."""
    av = Avoidance(unije, **UNIJE)
    base = tuple(np.asarray(unije.exterior.interpolate(0.3, normalized=True).coords[0]))
    x, y, th = av.launch_states(base, 5)
    x0, y0, x1, y1 = unije.bounds
    rng = np.random.default_rng(7)
    goal = np.column_stack([rng.uniform(x0, x1, 5), rng.uniform(y0, y1, 5)])

    def points(k, x, y):
        new = (np.hypot(*(goal - np.column_stack([x, y])).T) < 300) | (rng.random(5) < 0.003)
        goal[new] = np.column_stack([rng.uniform(x0, x1, new.sum()), rng.uniform(y0, y1, new.sum())])
        return goal

    rec = simulate(av, unije, x, y, th, steer(av, points), 3000)
    assert rec.modified > 100
    assert_clear(av, rec)


def test_neighbours_by_tree_match_the_dense_distances(unije, monkeypatch):
    """The k-d tree of a large swarm finds exactly the neighbours the n x n distances find."""
    from ergosearch.search import avoidance as amod

    av = Avoidance(unije, **UNIJE)
    rng = np.random.default_rng(3)
    z = rng.uniform(0, 20 * av._near, (300, 2))
    tree = av._neighbours(z)
    monkeypatch.setattr(amod, "DENSE_NEIGHBOURS", 10**6)
    dense = av._neighbours(z)
    assert sum(len(a) for a in dense) > 300  # the swarm is dense enough to have neighbours
    for a, b in zip(tree, dense):
        np.testing.assert_array_equal(a, b)
