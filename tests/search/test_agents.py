# SPDX-License-Identifier: GPL-3.0-or-later
"""Physics tests of ergosearch.agents: exact Dubins arcs, turn-rate limit, HEDAC heading."""

import numpy as np
import pytest

from ergosearch.search.agents import advance, arc_points, heading_rate, wrap

V, R_MIN, DT = 10.0, 100.0, 3.0  # the Unije UAV
OMEGA_MAX = V / R_MIN


def rk4_dubins(x, y, theta, omega, v, t, steps=4000):
    """Fine RK4 of x' = v cos(theta), y' = v sin(theta), theta' = omega (arrays (k,)).

    The displacement is integrated from 0 and added at the end, and the steps are summed
    with Kahan compensation, so that the reference is not limited by its own rounding.
    """
    s = np.stack([np.zeros_like(x), np.zeros_like(y), theta]).astype(float)
    h = t / steps

    def f(s):
        return np.stack([v * np.cos(s[2]), v * np.sin(s[2]), np.broadcast_to(omega, s[2].shape)])

    comp = np.zeros_like(s)
    for _ in range(steps):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        inc = h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4) - comp
        new = s + inc
        comp = (new - s) - inc
        s = new
    return s + np.stack([x, y, np.zeros_like(x)])


def test_wrap_range_and_equivalence():
    a = np.concatenate([
        np.linspace(-50, 50, 10001),
        [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, -1e-20, 1e-20, 2 * np.pi, -2 * np.pi],
    ])
    w = wrap(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    k = (a - w) / (2 * np.pi)
    assert np.allclose(k, np.round(k), atol=1e-12)
    assert wrap(np.pi) == np.pi and wrap(-np.pi) == np.pi
    assert wrap(-1e-20) == -1e-20


def test_advance_matches_rk4_of_the_dubins_ode():
    rng = np.random.default_rng(1)
    k = 40
    x, y = rng.uniform(-500, 500, (2, k))
    theta = rng.uniform(-np.pi, np.pi, k)
    omega = rng.uniform(-OMEGA_MAX, OMEGA_MAX, k)
    omega[:4] = [0.0, 1e-12, -1e-9, OMEGA_MAX]
    xe, ye, te = advance(x, y, theta, omega, V, DT)
    ref = rk4_dubins(x, y, theta, omega, V, DT)
    assert np.max(np.abs(xe - ref[0])) < 1e-9
    assert np.max(np.abs(ye - ref[1])) < 1e-9
    assert np.max(np.abs(wrap(te - ref[2]))) < 1e-12
    # a long arc too: several full turns in one call
    xe, ye, te = advance(x, y, theta, omega, V, 20 * DT)
    ref = rk4_dubins(x, y, theta, omega, V, 20 * DT, steps=20000)
    assert np.max(np.hypot(xe - ref[0], ye - ref[1])) < 1e-9


def test_advance_straight_line_limit():
    x, y, theta = 3.0, -2.0, 0.7
    for omega in (0.0, 1e-300, 1e-16, -1e-12):
        xe, ye, te = advance(x, y, theta, omega, V, DT)
        assert xe == pytest.approx(x + V * DT * np.cos(theta), abs=1e-10)
        assert ye == pytest.approx(y + V * DT * np.sin(theta), abs=1e-10)
        assert np.isfinite(xe) and np.isfinite(ye)
    # continuity in omega: the tiny-omega arc differs from the line by the sagitta ~ v dt^2 omega / 8
    omega = 1e-6
    xe, ye, _ = advance(x, y, theta, omega, V, DT)
    offset = -(xe - x) * np.sin(theta) + (ye - y) * np.cos(theta)
    assert offset == pytest.approx(V * DT**2 * omega / 2, rel=1e-6)  # lateral end offset of an arc: L^2/(2 r)


def test_arc_points_are_exact_circle_points():
    rng = np.random.default_rng(2)
    k, n = 7, 25
    x, y = rng.uniform(-5, 5, (2, k))
    theta = rng.uniform(-np.pi, np.pi, k)
    omega = rng.uniform(-OMEGA_MAX, OMEGA_MAX, k)
    omega[0] = 0.0
    p = arc_points(x, y, theta, omega, V, DT, n)
    assert p.shape == (n + 1, k, 2)
    assert np.array_equal(p[0], np.column_stack([x, y]))
    xe, ye, _ = advance(x, y, theta, omega, V, DT)
    assert np.array_equal(p[-1], np.column_stack([xe, ye]))  # bit-identical end: the end is advance(dt)
    for i in range(n + 1):
        xi, yi, _ = advance(x, y, theta, omega, V, DT * i / n)
        assert np.allclose(p[i], np.column_stack([xi, yi]), atol=1e-12, rtol=0)
    r = V / omega[1:]
    cx, cy = x[1:] - r * np.sin(theta[1:]), y[1:] + r * np.cos(theta[1:])
    assert np.allclose(np.hypot(p[:, 1:, 0] - cx, p[:, 1:, 1] - cy), np.abs(r), rtol=1e-12)
    # the straight one: points evenly spaced at v*dt/n on a line
    assert np.allclose(np.hypot(*np.diff(p[:, 0], axis=0).T), V * DT / n, rtol=1e-12)


def test_heading_rate_limit_and_exact_reach():
    rng = np.random.default_rng(3)
    theta = rng.uniform(-10, 10, 5000)
    gx, gy = rng.normal(size=(2, 5000))
    w = heading_rate(theta, gx, gy, OMEGA_MAX, DT)
    assert np.all(np.abs(w) <= OMEGA_MAX)
    err = wrap(np.arctan2(gy, gx) - theta)
    small = np.abs(err) <= OMEGA_MAX * DT
    assert np.allclose(w[small] * DT, err[small], atol=1e-12)  # reaches the gradient direction in one step
    assert np.all(np.abs(w[~small]) == OMEGA_MAX)
    assert np.all(np.sign(w[~small]) == np.sign(err[~small]))  # the short way round
    assert np.all(heading_rate(theta[:10], 0.0, 0.0, OMEGA_MAX, DT) == 0.0)


def test_heading_converges_to_a_fixed_direction():
    g = np.array([np.cos(2.0), np.sin(2.0)])
    theta = np.array([-1.0, 2.0 + np.pi - 0.01, 2.0, -2.5])
    x = y = np.zeros(4)
    steps_needed = int(np.ceil(np.pi / (OMEGA_MAX * DT))) + 1
    for step in range(steps_needed + 20):
        w = heading_rate(theta, g[0], g[1], OMEGA_MAX, DT)
        assert np.all(np.abs(w) <= OMEGA_MAX)
        x, y, theta = advance(x, y, theta, w, V, DT)
        if step >= steps_needed:
            assert np.all(np.abs(wrap(theta - 2.0)) < 1e-12)
    # afterwards the agents fly straight along g
    x1, y1, _ = advance(x, y, theta, heading_rate(theta, *g, OMEGA_MAX, DT), V, DT)
    assert np.allclose(np.column_stack([x1 - x, y1 - y]) / (V * DT), g, atol=1e-12)
