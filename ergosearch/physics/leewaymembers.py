# SPDX-License-Identifier: GPL-3.0-or-later
"""The Leeway ensemble as a few weighted members, each with its own drift, so that m holds the
ensemble's spread as it grows (ballistic, anisotropic, bimodal) instead of one D fitted once.

The ensemble of `physics.leeway` draws per object: the side o (right / left, half each: its
crosswind slope a_o, offset b_o and crosswind error s_o), the downwind error eps_d (a normal
truncated where the downwind slope would turn negative: mean mu_d, variance v_d) and the
crosswind error eps_c ~ N(0, s_o^2); a jibe flips the sign of the slope at the rate k. An
object's leeway is linear in its errors, g(W) eps / 100 m/s along its axis with g = W / 20 + 1/2,
so over a time it has moved by the errors times A(t) = int g(W) e dt / 100 (e: the wind's unit
vector). The members:

- by side o and slope sign (+: the side's own slope, -: flipped), with the jibe exchange between
  the two signs of a side at the rate k (exact: the two-state master equation of the telegraph
  process). Members that drift alike are one (PIW-1: right and flipped left are the same);
- by classes of the errors: `classes` x `classes` classes of equal probability of the downwind
  error (the truncated normal) and of the crosswind error, each member with its class's centre,
  the centres spread so that the members hold each axis's variance less an isotropic residual r
  (the mean variance within a class);
- what is left, r (cm/s)^2 on both axes, is a Gaussian displacement of variance
  V(t) = r |A(t)|^2 per axis (A in m per cm/s): the diffusion with D(t) = V'(t) / 2 gives m exactly that,
  at every time (not only at the run's end). A D holds the spread within a class only: a
  diffusion refills an area the aircraft have swept from the unswept around it, where objects
  on their own straight courses do not come back, so the less of the spread is in D, the more
  honest POS is (bench/wind.py).

With one class (`classes` = 1) the members hold only the slopes and D holds the mean of both axes.
In a steady, uniform wind over open water the members' mean and covariance equal the ensemble's
at every time; a varying wind is followed through A(t) (the area-mean wind); a current varying in
space is followed by each member's own flow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm, truncnorm

from ergosearch.physics.leeway import LeewayClass, LeewayEnsemble

__all__ = ["LeewayMembers", "leeway_members", "error_velocity", "displacement_factor"]


@dataclass(frozen=True)
class LeewayMembers:
    """The members of a Leeway class: weights (K,) at the start, their coefficients as a
    `LeewayEnsemble` of K objects (velocity(k, wind) is member k's leeway), the residual error
    variance r (K,) (cm/s)^2 that D holds, the jibe exchange pairs (i, j) at `rate` 1/s, and the
    classes per axis (`nodes`)."""

    weights: np.ndarray
    coefficients: LeewayEnsemble
    residual: np.ndarray
    pairs: tuple[tuple[int, int], ...]
    rate: float
    nodes: int
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.weights)

    def velocity(self, k: int, wind: np.ndarray) -> np.ndarray:
        """Member k's leeway (..., 2) m/s in the wind (..., 2) m/s (same frame)."""
        flat = wind.reshape(-1, 2)
        v = self.coefficients.velocity(np.full(len(flat), k), flat)
        return v.reshape(wind.shape)

    def describe(self) -> str:
        slopes = len(set(np.round(self.coefficients.cw_slope, 9)))
        return (f"{len(self)} member{'s' if len(self) != 1 else ''} ({slopes} crosswind slope{'s' if slopes != 1 else ''}"
                f" x up to {self.nodes} x {self.nodes} classes of the downwind and crosswind errors)")

    def variance(self, k: int, A: np.ndarray) -> np.ndarray:
        """The residual variance per axis (m^2) of member k where the errors have moved by A (..., 2)
        m per cm/s (`displacement_factor`)."""
        return self.residual[k] * np.einsum("...i,...i->...", A, A)


def _classes(dist, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n classes of equal probability of a scipy distribution: their conditional means, their
    probabilities and their conditional variances."""
    edges = dist.ppf(np.linspace(0.0, 1.0, n + 1))
    means, varis = np.empty(n), np.empty(n)
    for i in range(n):
        lo, hi = edges[i], edges[i + 1]
        means[i] = dist.expect(lambda x: x, lb=lo, ub=hi, conditional=True)
        varis[i] = dist.expect(lambda x, c=means[i]: (x - c) ** 2, lb=lo, ub=hi, conditional=True)
    return means, np.full(n, 1.0 / n), varis


def _axis_classes(dist, classes: tuple[np.ndarray, np.ndarray, np.ndarray], resid: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Class centres (n,) of an axis's error (cm/s) spread so that they hold its variance less the
    isotropic residual `resid`, and their probabilities (`classes`: `_classes(dist, n)`)."""
    if dist is None:
        return np.zeros(1), np.ones(1)
    c, w, _ = classes
    mean = float(dist.mean())
    spread = float(np.dot(w, (c - mean) ** 2))
    hold = max(0.0, float(dist.var()) - resid)
    scale = math.sqrt(hold / spread) if spread > 0 else 0.0
    return mean + scale * (c - mean), w


def _axis(dist, n: int) -> tuple[tuple | None, float]:
    """An axis's n classes (`_classes`; None without spread) and their mean within-class variance."""
    if dist is None:
        return None, 0.0
    c = _classes(dist, n)
    return c, float(np.dot(c[1], c[2]))


def leeway_members(obj: LeewayClass, jibe_rate: float, classes: int = 3, flipped: float = 0.0) -> LeewayMembers:
    """The members of class `obj` (see the module doc): per side and slope sign, `classes` x `classes`
    classes of the downwind and crosswind errors; `flipped`: the share of each side's objects whose
    slope has flipped at the start (0 when the coefficients are drawn at the start)."""
    if classes < 1:
        raise ValueError(f"the Leeway members need at least one class per axis, got {classes}")
    n = int(classes)
    down = _downwind(obj)
    down_classes, down_within = _axis(down, n)  # the same for both sides
    rows: dict[tuple, list] = {}  # (slope, offset, eps_d, eps_c, residual) -> [weight, label]
    pairs_raw = []
    for o in (0, 1):
        cross = norm(0.0, obj.cw_std[o]) if obj.cw_std[o] > 0 else None
        cross_classes, cross_within = _axis(cross, n)
        resid = 0.5 * (down_within + cross_within)  # the isotropic residual: the mean within-class variance
        cd, wd = _axis_classes(down, down_classes, resid)
        cc, wc = _axis_classes(cross, cross_classes, resid)
        side_keys = []
        for sign, share in ((1.0, 1.0 - flipped), (-1.0, flipped)):
            keys = []
            for ed, pd in zip(cd, wd):
                for ec, pc in zip(cc, wc):
                    key = (round(sign * obj.cw_slope[o], 12), round(obj.cw_offset[o], 12), round(float(ed), 9),
                           round(float(ec), 9), round(resid, 9))
                    entry = rows.setdefault(key, [0.0, f"{'+' if key[0] >= 0 else '-'}slope d{ed:+.1f} c{ec:+.1f}"])
                    entry[0] += 0.5 * share * pd * pc
                    keys.append(key)
            side_keys.append(keys)
        pairs_raw += list(zip(side_keys[0], side_keys[1]))
    keys = list(rows)
    index = {k: i for i, k in enumerate(keys)}
    pairs = sorted({tuple(sorted((index[a], index[b]))) for a, b in pairs_raw if index[a] != index[b]})
    arr = np.array(keys, dtype=float)
    coef = LeewayEnsemble(obj, (arr[:, 0] < 0).astype(np.int8), arr[:, 2], arr[:, 3], arr[:, 0].copy(), arr[:, 1].copy(),
                          jibe_rate)
    return LeewayMembers(np.array([rows[k][0] for k in keys]), coef, arr[:, 4].copy(), tuple(pairs), float(jibe_rate),
                         n, tuple(rows[k][1] for k in keys))


def _downwind(obj: LeewayClass):
    """The downwind error's distribution (cm/s): a normal truncated where the slope would turn
    negative (eps_d >= -20 a_d), None without spread."""
    if obj.dw_std <= 0:
        return None
    return truncnorm(-20.0 * obj.dw_slope / obj.dw_std, np.inf, loc=0.0, scale=obj.dw_std)


def error_velocity(wind: np.ndarray) -> np.ndarray:
    """g(W) e / 100 (..., 2): the leeway (m/s) of an error of 1 cm/s along the wind (..., 2) m/s."""
    W = np.hypot(wind[..., 0], wind[..., 1])
    g = (W / 20.0 + 0.5) / 100.0
    safe = np.where(W > 0, W, 1.0)
    return np.where((W > 0)[..., None], wind * (g / safe)[..., None], 0.0)


def displacement_factor(times: np.ndarray, f: np.ndarray, born: float, at: np.ndarray) -> np.ndarray:
    """A(t) (U, 2), m per cm/s, at times `at` (U,) s: the integral from `born` of f (S, 2) (the
    `error_velocity` of the wind, m/s per cm/s) at `times` (S,) s (linear between them, held
    beyond the ends), by the trapezoid rule on a grid of at most 30 s that holds the wind's times."""
    t_end = float(max(np.max(at), born))
    n = max(2, int(math.ceil((t_end - born) / 30.0)) + 1)
    grid = np.linspace(born, t_end, n)
    grid = np.union1d(grid, times[(times > born) & (times < t_end)])  # the wind's own kinks
    n = len(grid)
    if len(times) > 1:
        fx, fy = np.interp(grid, times, f[:, 0]), np.interp(grid, times, f[:, 1])
    else:
        fx, fy = np.full(n, f[0, 0]), np.full(n, f[0, 1])
    dt = np.diff(grid)
    Ax = np.concatenate([[0.0], np.cumsum(0.5 * (fx[1:] + fx[:-1]) * dt)])
    Ay = np.concatenate([[0.0], np.cumsum(0.5 * (fy[1:] + fy[:-1]) * dt)])
    at = np.clip(np.asarray(at, dtype=float), born, t_end)
    return np.column_stack([np.interp(at, grid, Ax), np.interp(at, grid, Ay)])
