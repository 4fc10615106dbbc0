# SPDX-License-Identifier: GPL-3.0-or-later
"""Sensing: the agents' sensor models and their exposure integrated along the flown Dubins arcs.

An agent at z with heading theta senses a point p at the rate gamma(l) (1/s), where
l = R(-theta) (p - z) are the point's coordinates in the agent's frame (l[0] along the heading,
l[1] across it, to the left). Over a control period the agent flies an exact Dubins arc (speed v,
turn rate omega), and the point collects the exposure

    E(p) = integral over s in [0, dt] of gamma(R(-theta(s)) (p - z(s))) ds      (dimensionless)

so that it stays undetected with probability exp(-E) and m(p) takes the exact sink m *= exp(-E).
Exposures of several agents add.

The integral is not sampled at the ends of the arc; it is evaluated along the whole arc:

- camera (rectangle, constant rate): gamma * (the time the point spends inside the moving,
  turning rectangle), computed exactly: for a straight arc the entry and exit times are closed
  form; for a turning arc the point moves on a circle in the agent's frame, and the time inside
  is the measure of that circle's arcs inside the rectangle (from its 8 crossing angles),
  for any number of turns. Exact up to round-off (relative 1e-12 in the tests).
- gaussian (disc of radius r_d): for a straight arc the integral is closed form (erf) between
  the exact entry and exit times; for a turning arc the exact time window inside the disc is
  computed from the geometry, and the smooth integrand on it is integrated by Gauss-Legendre
  quadrature. The exponent changes by at most r_d^2 / (2 sigma^2) over a window, so the error
  falls off geometrically with the node count: with N_GL = 24 nodes per 5 sigma of radius it
  is below 1e-11 relative for r_d / sigma <= 5 (measured against 200 nodes on 3000 random
  arcs; the tests check it against a 4e6-point brute-force quadrature).

Units: metres, seconds, radians; rates gamma in 1/s, exposures dimensionless.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.special import erf

__all__ = ["sensing_rate", "sensor_reach", "check_sensor", "peak_rate", "crossing_time", "RATES", "Sensing", "point_exposure",
           "pair_exposure", "apply_sink"]

N_GL = 24  # Gauss-Legendre nodes per inside window of a turning gaussian, per 5 sigma of radius
STRAIGHT = 1e-9  # |omega| * dt (rad) below which an arc is flown as a straight line
_TWO_PI = 2.0 * math.pi


def _clip(a, lo, hi):
    """np.clip without its per-call overhead."""
    return np.minimum(np.maximum(a, lo), hi)


@lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(n)


# -- sensor models ----------------------------------------------------------------------------

RATES = ("paper", "per_pass")


def check_sensor(sensor: dict) -> dict:
    """The sensor dict with floats, or ValueError: {kind: gaussian, mu, sigma, radius} (m) or
    {kind: camera, mu, width, length} (m; length along the heading, width across), with `speed`
    (m/s, the agent's: the rate is set per crossing of the footprint) and `rate` ('paper', the
    default, or 'per_pass'; see `peak_rate`). The result carries the peak rate under "peak"."""
    kind = sensor.get("kind")
    mu = float(sensor.get("mu", float("nan")))
    if not 0.0 < mu < 1.0:
        raise ValueError(f"sensor.mu must lie in (0, 1), got {sensor.get('mu')!r}")
    speed = float(sensor.get("speed", float("nan")))
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"sensor.speed (the agents' speed, m/s) must be > 0, got {sensor.get('speed')!r}")
    rate = sensor.get("rate", "paper")
    if rate not in RATES:
        raise ValueError(f"sensor.rate must be one of {', '.join(RATES)}, got {rate!r}")
    if kind == "gaussian":
        out = {"kind": kind, "mu": mu, "sigma": float(sensor["sigma"]), "radius": float(sensor["radius"])}
        if not (out["sigma"] > 0 and out["radius"] > 0):
            raise ValueError("sensor: a gaussian needs sigma > 0 and radius > 0 (m)")
    elif kind == "camera":
        out = {"kind": kind, "mu": mu, "width": float(sensor["width"]), "length": float(sensor["length"])}
        if not (out["width"] > 0 and out["length"] > 0):
            raise ValueError("sensor: a camera needs width > 0 and length > 0 (m)")
    else:
        raise ValueError(f"sensor.kind must be 'gaussian' or 'camera', got {kind!r}")
    out.update(speed=speed, rate=rate)
    out["peak"] = peak_rate(out)
    return out


def crossing_time(sensor: dict) -> float:
    """Seconds an agent at `speed` (m/s) needs to cross its footprint: 2 radius / v (gaussian),
    length / v (camera)."""
    span = 2.0 * sensor["radius"] if sensor["kind"] == "gaussian" else sensor["length"]
    return span / sensor["speed"]


def peak_rate(sensor: dict) -> float:
    """The largest sensing rate (1/s).

    'paper': -ln(1 - mu) / t_c * mu, t_c the crossing time of the footprint (`crossing_time`): the
    paper's formula, whose divisors 2 s and 9 s are its two scenarios' crossing times. One straight
    pass through the centre then detects with 1 - (1 - mu)^mu (camera) or less (gaussian), not mu.
    'per_pass': the rate at which one straight pass through the centre detects with exactly mu, its
    exposure being -ln(1 - mu): peak * t_c (camera), peak * sigma sqrt(2 pi) / v *
    erf(radius / (sigma sqrt 2)) (gaussian)."""
    mu = sensor["mu"]
    if sensor["rate"] == "paper":
        return -math.log1p(-mu) / crossing_time(sensor) * mu
    if sensor["kind"] == "camera":
        return -math.log1p(-mu) / crossing_time(sensor)
    sig, rd, v = sensor["sigma"], sensor["radius"], sensor["speed"]
    return -math.log1p(-mu) / (sig * math.sqrt(2.0 * math.pi) / v * math.erf(rd / (sig * math.sqrt(2.0))))


def sensor_reach(sensor: dict) -> float:
    """Distance (m) from the agent beyond which the rate is zero in every direction."""
    s = check_sensor(sensor)
    if s["kind"] == "gaussian":
        return s["radius"]
    return math.hypot(0.5 * s["width"], 0.5 * s["length"])


def sensing_rate(sensor: dict, local_xy: np.ndarray) -> np.ndarray:
    """Sensing rate gamma (1/s) at points (N,2) given in the agent's frame (m; x along the heading,
    y to the left): gaussian peak * exp(-d^2 / (2 sigma^2)) for d <= radius, camera peak inside the
    length x width rectangle centred on the agent; 0 elsewhere (`peak_rate`)."""
    s = check_sensor(sensor)
    p = np.asarray(local_xy, dtype=float).reshape(-1, 2)
    if s["kind"] == "gaussian":
        d2 = p[:, 0] ** 2 + p[:, 1] ** 2
        return np.where(d2 <= s["radius"] ** 2, s["peak"] * np.exp(-0.5 * d2 / s["sigma"] ** 2), 0.0)
    inside = (np.abs(p[:, 0]) <= 0.5 * s["length"]) & (np.abs(p[:, 1]) <= 0.5 * s["width"])
    return np.where(inside, s["peak"], 0.0)


# -- Dubins arcs --------------------------------------------------------------------------------

def _arc_pose(x, y, theta, omega, v, s):
    """Pose (x, y, theta) at time s (s) on the arc from (x, y, theta) (m, rad) at speed v (m/s) and
    turn rate omega (rad/s); the straight line for omega = 0, without a branch (sinc form)."""
    t = omega * s
    sinc = np.sinc(t / math.pi)  # sin(t) / t
    cosc = 0.5 * t * np.sinc(t / _TWO_PI) ** 2  # (1 - cos t) / t
    c, sn = np.cos(theta), np.sin(theta)
    vs = v * s
    return x + vs * (c * sinc - sn * cosc), y + vs * (sn * sinc + c * cosc), theta + t


# -- exposure of (agent, point) pairs ------------------------------------------------------------

def pair_exposure(sensor: dict, px, py, x0, y0, theta0, omega, v, dt) -> np.ndarray:
    """Exposure (dimensionless) of points (px, py) (m) to agents flying the arcs (x0, y0, theta0,
    omega, v) for dt (s); all arguments broadcast to one shape (one value per pair)."""
    s = check_sensor(sensor)
    px, py, x0, y0, theta0, omega, v, dt = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (px, py, x0, y0, theta0, omega, v, dt)))
    shape = px.shape
    px, py, x0, y0, theta0, omega, v, dt = (a.ravel() for a in (px, py, x0, y0, theta0, omega, v, dt))
    out = np.zeros(px.shape)
    straight = np.abs(omega) * dt < STRAIGHT
    turn = ~straight
    fn = _gaussian_pairs if s["kind"] == "gaussian" else _camera_pairs
    if straight.any():
        k = straight
        out[k] = fn(s, px[k], py[k], x0[k], y0[k], theta0[k], None, v[k], dt[k])
    if turn.any():
        k = turn
        out[k] = fn(s, px[k], py[k], x0[k], y0[k], theta0[k], omega[k], v[k], dt[k])
    return out.reshape(shape)


def _local(px, py, x0, y0, theta0):
    """Along- and across-heading coordinates (m) of the points relative to the agents."""
    c, sn = np.cos(theta0), np.sin(theta0)
    dx, dy = px - x0, py - y0
    return c * dx + sn * dy, -sn * dx + c * dy


def _circle(px, py, x0, y0, theta0, omega, v):
    """Signed turn radius R = v / omega (m), the point's distance r from the turn centre and its
    polar angle phi there."""
    big_r = v / omega
    cx = x0 - big_r * np.sin(theta0)
    cy = y0 + big_r * np.cos(theta0)
    qx, qy = px - cx, py - cy
    return big_r, np.hypot(qx, qy), np.arctan2(qy, qx)


def _camera_pairs(s, px, py, x0, y0, theta0, omega, v, dt):
    half_l, half_w = 0.5 * s["length"], 0.5 * s["width"]
    if omega is None:  # straight: the point moves along the heading axis at -v
        a, b = _local(px, py, x0, y0, theta0)
        moving = v > 0
        vv = np.where(moving, v, 1.0)
        lo = np.where(moving, np.maximum(0.0, (a - half_l) / vv), np.where(np.abs(a) <= half_l, 0.0, dt))
        hi = np.where(moving, np.minimum(dt, (a + half_l) / vv), dt)
        t_in = np.where(np.abs(b) <= half_w, np.maximum(hi - lo, 0.0), 0.0)
        return s["peak"] * t_in
    # turning: in the agent's frame the point is at (r cos psi, R + r sin psi), psi = phi - theta(s)
    big_r, r, phi = _circle(px, py, x0, y0, theta0, omega, v)
    rs = np.maximum(r, 1e-300)
    alpha = np.arccos(_clip(half_l / rs, 0.0, 1.0))
    u1 = np.arcsin(_clip((half_w - big_r) / rs, -1.0, 1.0))
    u2 = np.arcsin(_clip((-half_w - big_r) / rs, -1.0, 1.0))
    nodes = np.column_stack([np.zeros_like(r), alpha, math.pi - alpha, math.pi + alpha, _TWO_PI - alpha,
                             u1, math.pi - u1, u2, math.pi - u2, np.full_like(r, _TWO_PI)])
    nodes[:, 5:9] %= _TWO_PI
    nodes.sort(axis=1)
    mid = 0.5 * (nodes[:, 1:] + nodes[:, :-1])
    inside = ((np.abs(r[:, None] * np.cos(mid)) <= half_l)
              & (np.abs(big_r[:, None] + r[:, None] * np.sin(mid)) <= half_w))
    cum = np.zeros_like(nodes)
    np.cumsum(np.diff(nodes, axis=1) * inside, axis=1, out=cum[:, 1:])
    psi0 = phi - theta0
    sweep = np.abs(omega) * dt
    lo = np.minimum(psi0, psi0 - omega * dt)
    meas = _periodic_measure(nodes, cum, inside, lo + sweep) - _periodic_measure(nodes, cum, inside, lo)
    return s["peak"] * meas / np.abs(omega)


def _periodic_measure(nodes, cum, inside, x):
    """Measure of the inside set within [0, x] (x unwrapped, rad), the set repeating every 2 pi."""
    k = np.floor(x / _TWO_PI)
    y = x - k * _TWO_PI
    j = (nodes[:, 1:-1] <= y[:, None]).sum(axis=1)  # the interval holding y
    rows = np.arange(len(x))
    return k * cum[:, -1] + cum[rows, j] + (y - nodes[rows, j]) * inside[rows, j]


def _gaussian_pairs(s, px, py, x0, y0, theta0, omega, v, dt):
    sig, rd, peak = s["sigma"], s["radius"], s["peak"]
    if omega is None:  # straight: d^2 = b^2 + (a - v t)^2, closed form between entry and exit
        a, b = _local(px, py, x0, y0, theta0)
        half = np.sqrt(np.maximum(rd * rd - b * b, 0.0))
        hit = b * b <= rd * rd
        moving = v > 0
        vv = np.where(moving, v, 1.0)
        lo = np.maximum(0.0, (a - half) / vv)
        hi = np.minimum(dt, (a + half) / vv)
        k = math.sqrt(0.5) / sig
        e_move = (peak * np.exp(-0.5 * (b / sig) ** 2) * sig / vv * math.sqrt(0.5 * math.pi)
                  * (erf(k * (vv * hi - a)) - erf(k * (vv * lo - a))))
        e_move = np.where(hit & (hi > lo), e_move, 0.0)
        d2 = a * a + b * b
        e_stay = np.where(d2 <= rd * rd, peak * np.exp(-0.5 * d2 / sig ** 2) * dt, 0.0)
        return np.where(moving, e_move, e_stay)
    # turning: agent at angle beta0 + omega t around the centre; d^2 = (r-rho)^2 + 4 r rho sin^2(u/2)
    big_r, r, phi = _circle(px, py, x0, y0, theta0, omega, v)
    rho = np.abs(big_r)
    beta0 = np.arctan2(-big_r * np.cos(theta0), big_r * np.sin(theta0))
    u0 = np.angle(np.exp(1j * (beta0 - phi)))
    u1 = u0 + omega * dt
    prod = np.maximum(r * rho, 1e-300)
    a0, b0 = _local(px, py, x0, y0, theta0)
    # (r - rho)^2 without cancellation: r^2 - rho^2 = |p - z0|^2 - 2 R b0
    base = ((a0 * a0 + b0 * b0 - 2.0 * big_r * b0) / np.maximum(r + rho, 1e-300)) ** 2
    # inside the disc while 4 r rho sin^2(u/2) <= r_d^2 - (r - rho)^2, i.e. |u| <= half (mod 2 pi)
    half = 2.0 * np.arcsin(np.sqrt(_clip((rd * rd - base) / (4.0 * prod), 0.0, 1.0)))

    def window(x):  # the integral of g over [0, min(|y|, half)] with sign, y = x wrapped to [-pi, pi]
        kk = np.round(x / _TWO_PI)
        y = x - kk * _TWO_PI
        return kk, np.sign(y), np.minimum(np.abs(y), half)

    k0, sg0, w0 = window(u0)
    k1, sg1, w1 = window(u1)
    ends = np.stack([half, w0, w1])  # (3, M)
    gl_t, gl_w = _gauss_legendre(N_GL * max(1, math.ceil(rd / (5.0 * sig))))
    uu = 0.5 * ends[..., None] * (gl_t + 1.0)  # (3, M, nodes)
    g = np.exp(-(base[:, None] + 4.0 * prod[:, None] * np.sin(0.5 * uu) ** 2) / (2.0 * sig * sig))
    ig = 0.5 * ends * (g @ gl_w)  # (3, M)
    full = 2.0 * ig[0]
    h0 = k0 * full + sg0 * ig[1]
    h1 = k1 * full + sg1 * ig[2]
    return peak * np.abs(h1 - h0) / np.abs(omega)


# -- many agents -------------------------------------------------------------------------------

def _agents(x0, y0, theta0, omega, v) -> tuple[np.ndarray, ...]:
    arrs = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in (x0, y0, theta0, omega, v)))
    return tuple(np.ascontiguousarray(a.ravel()) for a in arrs)


def _reach_disc(reach, x0, y0, theta0, omega, v, dt):
    """A disc (centre, radius, m) holding every point each agent can sense during dt: around the
    arc's midpoint, radius min(v dt / 2, 2 v / |omega|) + reach."""
    xm, ym, _ = _arc_pose(x0, y0, theta0, omega, v, 0.5 * dt)
    with np.errstate(divide="ignore"):
        loop = np.where(omega != 0, 2.0 * v / np.abs(omega), np.inf)
    return xm, ym, np.minimum(0.5 * v * dt, loop) + reach


def point_exposure(sensor: dict, points_xy: np.ndarray, x0, y0, theta0, omega, v, dt: float) -> np.ndarray:
    """Exposure (A, N) of arbitrary points (N,2) m (e.g. targets) to each of A agents flying their
    arcs for dt s; agent states (A,) (m, m, rad, rad/s, m/s)."""
    s = check_sensor(sensor)
    x0, y0, theta0, omega, v = _agents(x0, y0, theta0, omega, v)
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    out = np.zeros((len(x0), len(pts)))
    if len(pts) == 0 or len(x0) == 0:
        return out
    xm, ym, rad = _reach_disc(sensor_reach(s), x0, y0, theta0, omega, v, dt)
    near = (pts[None, :, 0] - xm[:, None]) ** 2 + (pts[None, :, 1] - ym[:, None]) ** 2 <= (rad ** 2)[:, None]
    ag, ip = np.nonzero(near)
    if len(ag):
        out[ag, ip] = pair_exposure(s, pts[ip, 0], pts[ip, 1], x0[ag], y0[ag], theta0[ag], omega[ag], v[ag], dt)
    return out


class Sensing:
    """Exposure of a fixed point set (typically the cell centres, m) to the agents' sensors.

    A uniform bucket grid of the points (bucket edge about the sensor's reach) is built once; a
    call gathers the points of the buckets around each agent's reach disc and integrates the
    exposure exactly along the arcs (see the module docstring)."""

    def __init__(self, points_xy: np.ndarray, sensor: dict, bucket: float | None = None):
        self.sensor = check_sensor(sensor)
        self.reach = sensor_reach(self.sensor)
        pts = np.ascontiguousarray(np.asarray(points_xy, dtype=float)[:, :2])
        self.points = pts
        n = len(pts)
        lo = pts.min(axis=0) if n else np.zeros(2)
        span = (pts.max(axis=0) - lo) if n else np.zeros(2)
        hb = float(bucket) if bucket else self.reach
        while (span[0] / hb + 1) * (span[1] / hb + 1) > 4 * n + 1024:  # keep the bucket count ~ n
            hb *= 2.0
        self._lo, self._hb = lo, hb
        self._nb = (int(span[0] // hb) + 1, int(span[1] // hb) + 1)
        ix = np.minimum(((pts[:, 0] - lo[0]) // hb).astype(np.int64), self._nb[0] - 1)
        iy = np.minimum(((pts[:, 1] - lo[1]) // hb).astype(np.int64), self._nb[1] - 1)
        key = iy * self._nb[0] + ix
        self._order = np.argsort(key, kind="stable")
        self._start = np.searchsorted(key[self._order], np.arange(self._nb[0] * self._nb[1] + 1))

    def _candidates(self, x0, y0, theta0, omega, v, dt) -> tuple[np.ndarray, np.ndarray]:
        """(agent, point) pairs with the point inside the agent's reach disc."""
        xm, ym, rad = _reach_disc(self.reach, x0, y0, theta0, omega, v, dt)
        hb, (nbx, nby) = self._hb, self._nb
        bx0 = _clip(((xm - rad - self._lo[0]) // hb).astype(np.int64), 0, nbx - 1)
        bx1 = _clip(((xm + rad - self._lo[0]) // hb).astype(np.int64), 0, nbx - 1)
        by0 = _clip(((ym - rad - self._lo[1]) // hb).astype(np.int64), 0, nby - 1)
        by1 = _clip(((ym + rad - self._lo[1]) // hb).astype(np.int64), 0, nby - 1)
        kx, ky = int((bx1 - bx0).max()) + 1, int((by1 - by0).max()) + 1
        bx = bx0[:, None, None] + np.arange(kx)[None, None, :]
        by = by0[:, None, None] + np.arange(ky)[None, :, None]
        ok = (bx <= bx1[:, None, None]) & (by <= by1[:, None, None])
        bucket = (by * nbx + bx)[ok]
        owner = np.broadcast_to(np.arange(len(xm))[:, None, None], ok.shape)[ok]
        start, stop = self._start[bucket], self._start[bucket + 1]
        cnt = stop - start
        total = int(cnt.sum())
        ends = np.cumsum(cnt)
        pos = np.arange(total) + np.repeat(start - (ends - cnt), cnt)
        pid = self._order[pos]
        ag = np.repeat(owner, cnt)
        p = self.points[pid]
        near = (p[:, 0] - xm[ag]) ** 2 + (p[:, 1] - ym[ag]) ** 2 <= rad[ag] ** 2
        return ag[near], pid[near]

    def exposure_pairs(self, x0, y0, theta0, omega, v, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-agent exposures as sparse triplets (agent, point index, value > 0)."""
        x0, y0, theta0, omega, v = _agents(x0, y0, theta0, omega, v)
        if len(self.points) == 0 or len(x0) == 0:
            e = np.zeros(0, dtype=np.int64)
            return e, e, np.zeros(0)
        ag, pid = self._candidates(x0, y0, theta0, omega, v, dt)
        p = self.points[pid]
        val = pair_exposure(self.sensor, p[:, 0], p[:, 1], x0[ag], y0[ag], theta0[ag], omega[ag], v[ag], dt)
        keep = val > 0
        return ag[keep], pid[keep], val[keep]

    def exposure(self, x0, y0, theta0, omega, v, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exposure summed over the agents during one control period of dt s, as sparse
        (sorted unique point indices, values); agent states (A,) in m, m, rad, rad/s, m/s."""
        _, pid, val = self.exposure_pairs(x0, y0, theta0, omega, v, dt)
        idx, inv = np.unique(pid, return_inverse=True)
        return idx, np.bincount(inv, weights=val, minlength=len(idx))


def apply_sink(m: np.ndarray, idx: np.ndarray, value: np.ndarray) -> np.ndarray:
    """The exact sink of a control period: m[idx] *= exp(-value) in place (idx unique); returns
    the removed density m_old * (1 - exp(-value)) per listed cell (1/m^2; times the cell areas
    it is the detected probability mass)."""
    removed = m[idx] * -np.expm1(-np.asarray(value, dtype=float))
    m[idx] -= removed
    return removed
