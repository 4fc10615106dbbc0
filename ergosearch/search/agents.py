# SPDX-License-Identifier: GPL-3.0-or-later
"""Dubins agents: constant speed v (m/s), heading theta (rad), turn rate |omega| <= omega_max (rad/s).

All functions are vectorised over agents (arrays of shape (k,), scalars broadcast).
The motion over a control period is the exact circular arc (a straight line for omega = 0).
"""

from __future__ import annotations

import numpy as np

ArrayLike = np.ndarray | float


def wrap(angle: ArrayLike) -> np.ndarray:
    """Angle (rad) wrapped into (-pi, pi]; angles already in it are returned unchanged."""
    angle = np.asarray(angle, dtype=float)
    a = np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
    a = np.where(a <= -np.pi, a + 2.0 * np.pi, a)  # np.mod can round up to exactly 2*pi
    return np.where((angle > -np.pi) & (angle <= np.pi), angle, a)


def heading_rate(theta: ArrayLike, gx: ArrayLike, gy: ArrayLike, omega_max: float, dt: float) -> np.ndarray:
    """HEDAC turn rate (rad/s): turn toward the direction of grad u = (gx, gy) within +-omega_max.

    omega = clip(wrap(atan2(gy, gx) - theta) / dt, -omega_max, omega_max), so that the heading
    reaches the gradient direction within one control period dt (s) when the limit allows;
    a zero gradient gives omega = 0.
    """
    theta, gx, gy = (np.asarray(a, dtype=float) for a in (theta, gx, gy))
    omega = np.clip(wrap(np.arctan2(gy, gx) - theta) / dt, -omega_max, omega_max)
    return np.where((gx == 0.0) & (gy == 0.0), 0.0, omega)


def _sinc(h: np.ndarray) -> np.ndarray:
    """sin(h)/h, 1 at h = 0 (no cancellation: sin(h) is accurate to full precision near 0)."""
    zero = h == 0.0
    return np.where(zero, 1.0, np.sin(h) / np.where(zero, 1.0, h))


def advance(
    x: ArrayLike, y: ArrayLike, theta: ArrayLike, omega: ArrayLike, v: ArrayLike, dt: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State (m, m, rad) after flying time dt (s) at speed v (m/s) and constant turn rate omega (rad/s).

    Exact arc: with h = omega*dt/2 and the mid heading theta + h, the chord is
    v*dt*sin(h)/h along the mid heading. This form needs no division by omega, so it is
    exact and stable for tiny omega and gives the straight line at omega = 0.
    """
    x, y, theta, omega, v, dt = (np.asarray(a, dtype=float) for a in (x, y, theta, omega, v, dt))
    half = 0.5 * omega * dt
    mid = theta + half
    chord = v * dt * _sinc(half)
    return x + chord * np.cos(mid), y + chord * np.sin(mid), wrap(theta + 2.0 * half)


def arc_points(
    x: ArrayLike, y: ArrayLike, theta: ArrayLike, omega: ArrayLike, v: ArrayLike, dt: float, n: int
) -> np.ndarray:
    """Exact positions (n+1, k, 2) (m) at times t = dt*i/n, i = 0..n, along each agent's arc."""
    t = dt * (np.arange(n + 1) / n)  # i/n is exactly 1 at i = n: the end is advance(dt)
    x, y, theta, omega, v = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, theta, omega, v))
    half = 0.5 * omega[None, :] * t[:, None]
    mid = theta[None, :] + half
    chord = v[None, :] * t[:, None] * _sinc(half)
    k = max(len(x), len(y), len(theta), len(omega), len(v))
    out = np.empty((n + 1, k, 2))
    out[..., 0] = x + chord * np.cos(mid)
    out[..., 1] = y + chord * np.sin(mid)
    return out


class Swarm:
    """The agents' states: positions x, y (A,) m, headings theta (A,) rad, turn rates omega (A,) rad/s."""

    def __init__(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, omega: np.ndarray):
        self.x, self.y, self.theta, self.omega = (np.array(a, dtype=float) for a in (x, y, theta, omega))

    @classmethod
    def at(cls, n: int, xy: tuple[float, float]) -> Swarm:
        """n agents at rest at xy (m), heading +x."""
        return cls(np.full(n, xy[0]), np.full(n, xy[1]), np.zeros(n), np.zeros(n))

    def __len__(self) -> int:
        return len(self.x)

    def state(self) -> dict[str, list[float]]:
        return {"x": self.x.tolist(), "y": self.y.tolist(), "theta": self.theta.tolist(), "omega": self.omega.tolist()}

    @classmethod
    def from_state(cls, d: dict) -> Swarm:
        return cls(*(np.array(d[k], dtype=float) for k in ("x", "y", "theta", "omega")))
