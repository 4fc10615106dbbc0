"""Sensing physics: exposure integrated along Dubins arcs, both sensor models, the exact sink."""

import math

import numpy as np
import pytest

from ergosearch.physics.sensing import Sensing, apply_sink, pair_exposure, point_exposure, sensing_rate, sensor_reach

CAMERA = {"kind": "camera", "mu": 0.75, "width": 160.0, "length": 90.0, "speed": 10.0}
GAUSS = {"kind": "gaussian", "mu": 0.8, "sigma": 0.015, "radius": 0.015, "speed": 0.015}
GAMMA_B = -math.log(1 - 0.75) / 9 * 0.75
GAMMA_A = -math.log(1 - 0.8) / 2 * 0.8


def arc(x, y, theta, omega, v, s):
    """The Dubins arc as the set-up states it (written independently of the module)."""
    th = theta + omega * s
    if omega == 0:
        return x + v * s * np.cos(theta), y + v * s * np.sin(theta), th
    return x + v / omega * (np.sin(th) - np.sin(theta)), y - v / omega * (np.cos(th) - np.cos(theta)), th


def brute(sensor, p, state, dt, n=100_000):
    """Composite midpoint rule of gamma(R(-theta(s)) (p - z(s))) over [0, dt], n sub-steps."""
    s = (np.arange(n) + 0.5) * dt / n
    x, y, th = arc(*state, s)
    dx, dy = p[0] - x, p[1] - y
    local = np.column_stack([np.cos(th) * dx + np.sin(th) * dy, -np.sin(th) * dx + np.cos(th) * dy])
    return sensing_rate(sensor, local).sum() * dt / n


def test_rates_and_footprints():
    assert sensing_rate(GAUSS, [[0.0, 0.0]])[0] == pytest.approx(GAMMA_A)
    assert sensing_rate(GAUSS, [[0.015, 0.0]])[0] == pytest.approx(GAMMA_A * math.exp(-0.5))
    assert sensing_rate(GAUSS, [[0.0151, 0.0]])[0] == 0.0
    r = sensing_rate(CAMERA, [[44.9, 79.9], [45.1, 0.0], [0.0, 80.1], [-44.9, -79.9]])
    assert list(r) == [GAMMA_B, 0.0, 0.0, GAMMA_B]  # 90 m along the heading, 160 m across
    assert sensor_reach(CAMERA) == pytest.approx(math.hypot(45, 80))


def test_straight_pass_under_camera_is_crossing_time_times_gamma():
    # one long control period and, as a run flies it, fourteen periods of 3 s
    e = pair_exposure(CAMERA, 0.0, 0.0, -200.0, 0.0, 0.0, 0.0, 10.0, 40.0)
    assert e == pytest.approx(9.0 * GAMMA_B, rel=1e-9)
    pts = np.array([[0.0, 0.0], [0.0, 79.0], [3.7, -60.0]])
    sens = Sensing(pts, CAMERA)
    total = np.zeros(len(pts))
    x = -200.0
    for _ in range(14):
        idx, val = sens.exposure([x], [0.0], [0.0], [0.0], [10.0], 3.0)
        total[idx] += val
        x += 30.0
    assert total == pytest.approx(9.0 * GAMMA_B, rel=1e-9)
    # the same along any heading
    th = 2.2
    p = (-200 * math.cos(th) + 100 * math.cos(th), -200 * math.sin(th) + 100 * math.sin(th))
    assert pair_exposure(CAMERA, *p, -200 * math.cos(th), -200 * math.sin(th), th, 0.0, 10.0, 40.0) == \
        pytest.approx(9.0 * GAMMA_B, rel=1e-9)


def test_point_beside_the_track_gets_nothing():
    for off in (80.01, -80.5, 120.0, 1000.0):
        assert pair_exposure(CAMERA, 0.0, off, -200.0, 0.0, 0.0, 0.0, 10.0, 40.0) == 0.0
    assert pair_exposure(CAMERA, 0.0, 79.99, -200.0, 0.0, 0.0, 0.0, 10.0, 40.0) > 0
    sens = Sensing(np.array([[0.0, 81.0], [0.0, -81.0], [10.0, 200.0]]), CAMERA)
    idx, val = sens.exposure([-200.0], [0.0], [0.0], [0.0], [10.0], 40.0)
    assert len(idx) == 0 and len(val) == 0


def test_circling_agents():
    # gaussian on a circle of radius R around a point: gamma(R) during every turn
    v, R = 0.015, 0.01
    omega = v / R
    turn = 2 * math.pi / omega
    state = (0.3 + R, 0.5, math.pi / 2, omega, v)  # circling counter-clockwise around (0.3, 0.5)
    g = GAMMA_A * math.exp(-0.5 * (R / 0.015) ** 2)
    for k in (1.0, 2.5, 7.25):
        assert pair_exposure(GAUSS, 0.3, 0.5, *state, k * turn) == pytest.approx(k * turn * g, rel=1e-10)
    state_cw = (0.3 - R, 0.5, math.pi / 2, -omega, v)  # clockwise around the same centre
    assert pair_exposure(GAUSS, 0.3, 0.5, *state_cw, turn) == pytest.approx(turn * g, rel=1e-10)
    # camera circling at R = 100 m: the centre is 100 m abeam, outside the 160 m wide footprint
    assert pair_exposure(CAMERA, 0.0, 0.0, 100.0, 0.0, math.pi / 2, 0.1, 10.0, 200.0) == 0.0
    wide = dict(CAMERA, width=240.0)
    assert pair_exposure(wide, 0.0, 0.0, 100.0, 0.0, math.pi / 2, 0.1, 10.0, 200.0) == \
        pytest.approx(200.0 * GAMMA_B, rel=1e-12)
    # camera spinning in place (v = 0): a point 60 m away is inside while |cos(bearing)| <= 45/60
    spin = 0.2
    frac = 2 * (math.pi - 2 * math.acos(0.75)) / (2 * math.pi)
    e = pair_exposure(CAMERA, 60.0, 0.0, 0.0, 0.0, 0.3, spin, 0.0, 3 * 2 * math.pi / spin)
    assert e == pytest.approx(3 * 2 * math.pi / spin * frac * GAMMA_B, rel=1e-12)
    assert pair_exposure(CAMERA, 30.0, 0.0, 0.0, 0.0, 0.3, spin, 0.0, 7.0) == pytest.approx(7.0 * GAMMA_B)


@pytest.mark.parametrize("sensor,scale,v,dt,wmax", [
    (CAMERA, 110.0, 10.0, 3.0, 0.1),        # unije: 30 m of a 90 m footprint per period
    (CAMERA, 200.0, 10.0, 40.0, 0.1),       # arcs of up to 4 rad
    (GAUSS, 0.02, 0.015, 0.2, 1.5),         # cavity
    (GAUSS, 0.03, 0.015, 8.0, 1.5),         # arcs of up to 12 rad (almost two turns)
    ({"kind": "gaussian", "mu": 0.5, "sigma": 1.0, "radius": 3.0, "speed": 1.0}, 4.0, 1.0, 3.0, 1.0),  # wide truncation
])
def test_exposure_along_arcs_matches_brute_force(sensor, scale, v, dt, wmax):
    rng = np.random.default_rng(7)
    peak = sensing_rate(sensor, [[0.0, 0.0]])[0]
    worst_rel, n_big = 0.0, 0
    for _ in range(60):
        omega = rng.uniform(-wmax, wmax)
        state = (0.0, 0.0, rng.uniform(-math.pi, math.pi), omega, v)
        p = rng.uniform(-scale, scale, 2)
        e = pair_exposure(sensor, p[0], p[1], *state, dt)
        b = brute(sensor, p, state, dt)
        assert abs(e - b) <= 1e-4 * peak * dt  # the brute force's own resolution
        if b > 0.05 * peak * dt:
            n_big += 1
            worst_rel = max(worst_rel, abs(e - b) / b)
    assert n_big >= 10
    assert worst_rel < 1e-2


@pytest.mark.parametrize("sensor,scale,origin,v,dt", [(CAMERA, 120.0, (4.4e5, 4.94e6), 10.0, 3.0),
                                                      (GAUSS, 0.03, (0.5, 0.5), 0.015, 0.2)])
def test_nearly_straight_arcs_are_continuous(sensor, scale, origin, v, dt):
    # tiny turn rates (huge radii, UTM-size coordinates) must not lose the exposure to round-off
    rng = np.random.default_rng(4)
    px, py = rng.uniform(-scale, scale, (2, 5000)) + np.array(origin)[:, None]
    e0 = pair_exposure(sensor, px, py, *origin, 0.7, 0.0, v, dt)
    for omega in (1e-8, -1e-7, 1e-6):
        e = pair_exposure(sensor, px, py, *origin, 0.7, omega, v, dt)
        assert np.abs(e - e0).max() < 1e-5 * e0.max()


@pytest.mark.parametrize("sensor,state,dt,points,rel", [
    (GAUSS, (0.0, 0.0, 0.4, 0.9, 0.015), 3.0, [[0.004, 0.003], [-0.008, 0.012], [0.011, -0.002]], 3e-6),
    ({"kind": "gaussian", "mu": 0.5, "sigma": 1.0, "radius": 3.0, "speed": 1.0}, (0.0, 0.0, 0.4, 0.3, 1.0), 6.0,
     [[1.0, 0.5], [2.0, 2.5], [0.0, 0.0]], 1e-7),
    ({"kind": "gaussian", "mu": 0.5, "sigma": 1.0, "radius": 5.0, "speed": 1.0}, (0.0, 0.0, -1.0, -0.2, 1.0), 9.0,
     [[1.0, -0.5], [-2.0, -4.5], [3.0, 1.0]], 1e-7),
])
def test_gaussian_arc_quadrature_is_converged(sensor, state, dt, points, rel):
    # the turning gaussian uses Gauss-Legendre on the exact window: compare with a 4e6-point rule,
    # whose own error is set by the jump of the truncated rate at the disc's edge (rel)
    for p in points:
        e = pair_exposure(sensor, p[0], p[1], *state, dt)
        b = brute(sensor, np.array(p), state, dt, n=4_000_000)
        assert b > 0 and e == pytest.approx(b, rel=rel)


def test_gaussian_plane_integral_is_analytic():
    # integral over the plane of E = dt * integral of gamma = dt * C 2 pi sigma^2 (1 - exp(-r^2 / 2 sigma^2))
    sig, rd = 0.015, 0.015
    analytic = GAMMA_A * 2 * math.pi * sig ** 2 * (1 - math.exp(-0.5 * (rd / sig) ** 2))
    h = 0.0004
    g = np.arange(-0.06, 0.06, h) + 0.5 * h
    pts = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    sens = Sensing(pts, GAUSS)
    for omega in (0.0, 0.7, -1.5):
        dt = 2.0
        idx, val = sens.exposure([-0.015], [0.0], [0.3], [omega], [0.015], dt)
        assert val.sum() * h * h == pytest.approx(dt * analytic, rel=2e-3)


def test_sensing_index_misses_no_point():
    # the bucket index and reach discs against all pairs, with several agents and overlapping footprints
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 1000, (20000, 2))
    sens = Sensing(pts, CAMERA)
    x0, y0 = rng.uniform(200, 800, 5), rng.uniform(200, 800, 5)
    x0[1], y0[1] = x0[0] + 20, y0[0] - 30
    th, om, v = rng.uniform(-3, 3, 5), rng.uniform(-0.1, 0.1, 5), np.full(5, 10.0)
    om[2] = 0.0
    for dt in (3.0, 60.0):
        idx, val = sens.exposure(x0, y0, th, om, v, dt)
        dense = sum(pair_exposure(CAMERA, pts[:, 0], pts[:, 1], x0[a], y0[a], th[a], om[a], v[a], dt)
                    for a in range(5))
        assert np.all(np.diff(idx) > 0)
        full = np.zeros(len(pts))
        full[idx] = val
        assert np.count_nonzero(dense) == len(idx) > 50
        np.testing.assert_allclose(full, dense, rtol=1e-12, atol=0)
        np.testing.assert_allclose(point_exposure(CAMERA, pts, x0, y0, th, om, v, dt).sum(axis=0), dense,
                                   rtol=1e-12, atol=0)


def test_sink_removes_exactly_the_detected_mass():
    rng = np.random.default_rng(5)
    g = np.arange(0, 400, 10.0) + 5
    pts = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    area = np.full(len(pts), 100.0)
    m = rng.uniform(0.5, 1.5, len(pts))
    m /= (m * area).sum()
    m_old = m.copy()
    idx, val = Sensing(pts, CAMERA).exposure([100.0, 250.0], [150.0, 300.0], [0.3, -2.0], [0.05, 0.0],
                                             [10.0, 10.0], 3.0)
    removed = apply_sink(m, idx, val)
    e = np.zeros(len(pts))
    e[idx] = val
    assert (removed * area[idx]).sum() == pytest.approx(((1 - np.exp(-e)) * m_old * area).sum(), rel=1e-12)
    np.testing.assert_allclose(m, m_old * np.exp(-e), rtol=1e-14)
    assert (m_old - m) @ area == pytest.approx((removed * area[idx]).sum(), rel=1e-12)


@pytest.mark.parametrize("sensor,v,dt,omega", [(CAMERA, 10.0, 3.0, 0.0), (CAMERA, 10.0, 3.0, 0.07),
                                               (GAUSS, 0.015, 0.2, 0.0), (GAUSS, 0.015, 0.2, -1.2)])
def test_consecutive_periods_do_not_double_count(sensor, v, dt, omega):
    reach = sensor_reach(sensor)
    g = np.linspace(-2 * reach, 2 * reach + 2 * v * dt, 120)
    pts = np.stack(np.meshgrid(g, np.linspace(-2 * reach, 2 * reach, 60)), axis=-1).reshape(-1, 2)
    sens = Sensing(pts, sensor)
    s0 = (0.0, 0.0, 0.2, omega, v)
    x1, y1, th1 = arc(*s0, dt)

    def dense(*state, t):
        idx, val = sens.exposure(*([a] for a in state), t)
        out = np.zeros(len(pts))
        out[idx] = val
        return out

    two = dense(*s0, t=dt) + dense(x1, y1, th1, omega, v, t=dt)
    one = dense(*s0, t=2 * dt)
    assert one.max() > 0.5 * sensing_rate(sensor, [[0.0, 0.0]])[0] * dt
    np.testing.assert_allclose(two, one, rtol=1e-9, atol=1e-12 * one.max())


def test_rates_are_set_by_the_crossing_time_of_the_actual_footprint_and_speed():
    from ergosearch.physics.sensing import check_sensor, crossing_time, peak_rate

    # the templates' numbers: 2 r_d / v = 0.03 / 0.015 = 2 s and L / v = 90 / 10 = 9 s (the paper's divisors)
    assert crossing_time(check_sensor(GAUSS)) == pytest.approx(2.0)
    assert crossing_time(check_sensor(CAMERA)) == pytest.approx(9.0)
    assert peak_rate(check_sensor(CAMERA)) == pytest.approx(GAMMA_B, rel=1e-15)
    # another speed or footprint: the divisor follows (not 9 s)
    fast = dict(CAMERA, speed=20.0)
    assert peak_rate(check_sensor(fast)) == pytest.approx(-math.log(0.25) / 4.5 * 0.75, rel=1e-15)
    long = dict(CAMERA, length=180.0)
    assert peak_rate(check_sensor(long)) == pytest.approx(GAMMA_B / 2, rel=1e-15)
    # so a straight pass collects the same exposure whatever the speed
    for sensor in (CAMERA, fast):
        e = pair_exposure(sensor, 0.0, 0.0, -300.0, 0.0, 0.0, 0.0, sensor["speed"], 600.0 / sensor["speed"])
        assert e == pytest.approx(-math.log(0.25) * 0.75, rel=1e-9)
    with pytest.raises(ValueError, match="speed"):
        check_sensor({k: v for k, v in CAMERA.items() if k != "speed"})


@pytest.mark.parametrize("sensor", [CAMERA, GAUSS, dict(CAMERA, speed=3.0, width=40.0),
                                    {"kind": "gaussian", "mu": 0.6, "sigma": 2.0, "radius": 5.0, "speed": 4.0}])
def test_per_pass_rate_detects_with_exactly_mu_on_one_straight_pass(sensor):
    s = dict(sensor, rate="per_pass")
    v = s["speed"]
    reach = sensor_reach(s)
    # a straight pass through the point, from well before to well after the footprint
    e = pair_exposure(s, 0.0, 0.0, -3 * reach, 0.0, 0.0, 0.0, v, 6 * reach / v)
    assert 1.0 - math.exp(-e) == pytest.approx(s["mu"], rel=1e-9)
    # the paper's rate gives less than mu per pass: 0.646 (camera, mu 0.75) and 0.668 (gaussian r_d = sigma, 0.8)
    e_paper = pair_exposure(sensor, 0.0, 0.0, -3 * reach, 0.0, 0.0, 0.0, v, 6 * reach / v)
    assert 1.0 - math.exp(-e_paper) < s["mu"]
    if sensor is CAMERA:
        assert 1.0 - math.exp(-e_paper) == pytest.approx(1 - 0.25 ** 0.75, rel=1e-9)
    if sensor is GAUSS:
        assert 1.0 - math.exp(-e_paper) == pytest.approx(0.668, abs=5e-4)
