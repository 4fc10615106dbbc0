# SPDX-License-Identifier: GPL-3.0-or-later
"""Leeway: how a drifting object moves relative to the current under the wind, by the Leeway model
(Allen & Plourde 1999, Allen 2005) with the equations OpenDrift's Leeway model applies.

Per object class (the table in leeway_objects.csv, see its SOURCE note): downwind slope a_d (% of
the 10 m wind speed), offset b_d (cm/s) and standard error s_d (cm/s); crosswind slope, offset
and standard error for objects drifting right (a_r, b_r, s_r) and left (a_l, b_l, s_l) of the wind.
Each object draws once: its side (alternately right and left, as OpenDrift seeds them),
eps_d = s_d N(0,1) (drawn again while a_d + eps_d/20 < 0: no object drifts upwind) and
eps_c = s_side N(0,1). With the wind W m/s blowing towards the azimuth theta = atan2(w_x, w_y):

    L_d = ((a_d + eps_d/20) W + b_d + eps_d/2) / 100          m/s along the wind
    L_c = ((a_c + eps_c/20) W + b_c + eps_c/2) / 100          m/s across it
    (v_x, v_y) = (L_d sin theta - L_c cos theta, L_d cos theta + L_c sin theta)

(the crosswind sign as OpenDrift and the original Leeway code apply it). A jibe flips the sign of
the crosswind slope a_c (not of the offset), with the hourly probability p (default 0.04) turned
into the rate -ln(1 - p) / 3600 per second (as OpenDrift's Leeway does now; its earlier versions
flipped with p dt / 3600 per step, 2 % less often at p = 0.04). The formula is the same in any frame turned against
east/north, so it is applied to the wind in the case frame.

For the probability density m, which is the ensemble of all such objects, `LeewayClass` gives the
ensemble's mean leeway (it moves m, added to the current) and the variance of its displacement,
which grows with time: from the spread of eps_d, eps_c, and the two sides, whose slope part is a
telegraph process under jibing. `leeway_diffusion` turns the variance growth over the run into
the D that adds to transport.D (exact at the run's end for a steady wind; see its doc) where m is
one field (particles, static m); on cells m is the ensemble's members (`physics.leewaymembers`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.stats import norm

__all__ = ["LeewayClass", "LeewayEnsemble", "leeway_classes", "leeway_class", "leeway_diffusion", "mean_leeway",
           "jibe_rate", "TABLE"]

TABLE = Path(__file__).with_name("leeway_objects.csv")


@dataclass(frozen=True)
class LeewayClass:
    """One object class of the Leeway table: slopes in % of the wind speed, offsets and standard
    errors in cm/s; sides (right, left)."""

    key: str
    description: str
    dw_slope: float
    dw_offset: float
    dw_std: float
    cw_slope: tuple[float, float]
    cw_offset: tuple[float, float]
    cw_std: tuple[float, float]

    # -- the downwind error, a normal truncated where the downwind slope would turn negative ------
    @property
    def _alpha(self) -> float:
        return -20.0 * self.dw_slope / self.dw_std

    def dw_eps_mean(self) -> float:
        """E[eps_d] cm/s of the truncated normal (eps_d >= -20 a_d)."""
        if self.dw_std == 0:
            return 0.0
        a = self._alpha
        return self.dw_std * float(norm.pdf(a) / norm.sf(a))

    def dw_eps_var(self) -> float:
        """Var[eps_d] (cm/s)^2 of the truncated normal."""
        if self.dw_std == 0:
            return 0.0
        a = self._alpha
        lam = float(norm.pdf(a) / norm.sf(a))
        return self.dw_std ** 2 * (1.0 + a * lam - lam ** 2)

    # -- the ensemble: mean velocity, variance of the displacement ---------------------------------
    def mean_components(self, speed: np.ndarray, crosswind_factor: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Ensemble-mean leeway (downwind, crosswind) m/s at wind speeds `speed` m/s. crosswind_factor:
        the mean sign of the crosswind slopes (1 at the start, e^{-2 k t} after jibing at rate k)."""
        W = np.asarray(speed, dtype=float)
        mu = self.dw_eps_mean()
        down = ((self.dw_slope + mu / 20.0) * W + self.dw_offset + mu / 2.0) / 100.0
        a_c = 0.5 * (self.cw_slope[0] + self.cw_slope[1])
        b_c = 0.5 * (self.cw_offset[0] + self.cw_offset[1])
        cross = (a_c * crosswind_factor * W + b_c) / 100.0
        return down, cross

    def displacement_moments(self, speed: float, t: float, jibe_rate: float) -> tuple[float, float, float, float]:
        """(mean downwind, mean crosswind, var downwind, var crosswind) of the leeway displacement (m,
        m^2) after t s in a steady wind of `speed` m/s, over the ensemble (sides 1/2 each, jibes at
        `jibe_rate` 1/s flipping the crosswind slope)."""
        W, t = float(speed), float(t)
        k = 2.0 * jibe_rate
        # the slope sign s(t), +1 at t = 0, flips at rate jibe_rate: E[int s] = m1, E[(int s)^2] = m2
        if k > 0:
            m1 = (1.0 - math.exp(-k * t)) / k
            m2 = 2.0 * (t / k - (1.0 - math.exp(-k * t)) / k ** 2)
        else:
            m1, m2 = t, t * t
        g = W / 20.0 + 0.5  # how an error eps (cm/s) enters the speed: eps/20 W + eps/2
        mean_d = self.mean_components(W)[0] * t
        var_d = self.dw_eps_var() * (g / 100.0) ** 2 * t * t
        mean_c, sq_c = 0.0, 0.0
        for a, b, s in zip(self.cw_slope, self.cw_offset, self.cw_std):
            A, B = a * W / 100.0, b / 100.0
            mean_c += 0.5 * (A * m1 + B * t)
            sq_c += 0.5 * (A * A * m2 + 2.0 * A * B * t * m1 + B * B * t * t + (s * g / 100.0) ** 2 * t * t)
        return mean_d, mean_c, var_d, sq_c - mean_c ** 2


def leeway_diffusion(obj: LeewayClass, speed: float, t0: float, t1: float, jibe_rate: float) -> float:
    """D (m^2/s) that, added to the transport's, gives m the growth of the leeway's spread from t0 to
    t1 s (from the loss of the targets) in a steady wind of `speed` m/s: the mean of the two axes'
    variance growth, (V(t1) - V(t0)) / (2 (t1 - t0)), V = (var_down + var_cross) / 2. An isotropic
    D cannot follow a ballistic, anisotropic spread at every time: it matches the mean variance at
    t1 (the run's end) and overstates it before."""
    if t1 <= t0:
        return 0.0

    def v(t):
        _, _, vd, vc = obj.displacement_moments(speed, t, jibe_rate)
        return 0.5 * (vd + vc)

    return max(0.0, (v(t1) - v(t0)) / (2.0 * (t1 - t0)))


@lru_cache(maxsize=1)
def leeway_classes() -> dict[str, LeewayClass]:
    """The Leeway table, by key (PIW-1, LIFE-RAFT-DB-10, ...)."""
    out = {}
    with TABLE.open(newline="") as f:
        for r in csv.DictReader(f):
            v = {k: float(r[k]) for k in r if k not in ("key", "description")}
            out[r["key"]] = LeewayClass(r["key"], r["description"], v["dw_slope"], v["dw_offset"], v["dw_std"],
                                        (v["cwr_slope"], v["cwl_slope"]), (v["cwr_offset"], v["cwl_offset"]),
                                        (v["cwr_std"], v["cwl_std"]))
    return out


def leeway_class(key: str) -> LeewayClass:
    """One class of the table; ValueError naming the choices otherwise."""
    table = leeway_classes()
    if key not in table:
        raise ValueError(f"unknown Leeway object class {key!r}; the table has: {', '.join(table)}")
    return table[key]


def jibe_rate(probability_per_hour: float) -> float:
    """The jibing rate 1/s of an hourly jibe probability."""
    return -math.log1p(-float(probability_per_hour)) / 3600.0


@dataclass
class LeewayEnsemble:
    """The leeway coefficients of N simulated objects: side (N,) 0 right / 1 left (as drawn, then
    flipped by jibes), eps_d, eps_c (N,) cm/s, the crosswind slope (N,) %, whose sign a jibe flips,
    and the crosswind offset (N,) cm/s of the side drawn (a jibe leaves it, as in OpenDrift)."""

    obj: LeewayClass
    side: np.ndarray
    eps_d: np.ndarray
    eps_c: np.ndarray
    cw_slope: np.ndarray
    cw_offset: np.ndarray
    rate: float

    @classmethod
    def draw(cls, obj: LeewayClass, n: int, rng: np.random.Generator, jibe_probability: float) -> LeewayEnsemble:
        side = np.arange(n) % 2
        eps_d = obj.dw_std * rng.standard_normal(n)
        bad = obj.dw_slope + eps_d / 20.0 < 0
        while bad.any():  # no upwind drift: drawn again, as OpenDrift does
            eps_d[bad] = obj.dw_std * rng.standard_normal(int(bad.sum()))
            bad = obj.dw_slope + eps_d / 20.0 < 0
        std_c = np.where(side == 0, obj.cw_std[0], obj.cw_std[1])
        eps_c = std_c * rng.standard_normal(n)
        slope = np.where(side == 0, obj.cw_slope[0], obj.cw_slope[1]).astype(float)
        offset = np.where(side == 0, obj.cw_offset[0], obj.cw_offset[1]).astype(float)
        return cls(obj, side.astype(np.int8), eps_d, eps_c, slope, offset, jibe_rate(jibe_probability))

    @classmethod
    def from_particles(cls, obj: LeewayClass, coef: dict[str, np.ndarray], pick: np.ndarray,
                       jibe_probability: float) -> LeewayEnsemble:
        """The coefficients a drift model's own objects carry (an OpenDrift Leeway file's element
        properties: coef[name] (P,) for its P active particles); pick (n,) the particle of each
        object, >= P for particles no longer active (never moved: zeros)."""
        n, P = len(pick), len(coef["eps_d"])
        act = pick < P

        def take(name, fill=0.0):
            out = np.full(n, fill, dtype=float)
            out[act] = coef[name][pick[act]]
            return out

        return cls(obj, take("side").astype(np.int8), take("eps_d"), take("eps_c"), take("cw_slope"), take("cw_offset"),
                   jibe_rate(jibe_probability))

    def velocity(self, idx: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """Leeway velocities (K,2) m/s of the objects `idx` in the wind (K,2) m/s (same frame)."""
        W, th = _speed_azimuth(wind)
        o = self.obj
        ed, ec = self.eps_d[idx], self.eps_c[idx]
        off_c = self.cw_offset[idx]
        down = ((o.dw_slope + ed / 20.0) * W + o.dw_offset + ed / 2.0) / 100.0
        cross = ((self.cw_slope[idx] + ec / 20.0) * W + off_c + ec / 2.0) / 100.0
        return _along_wind(down, cross, th)

    def jibe(self, dt: float, rng: np.random.Generator) -> None:
        """Jibes over dt s: each object flips its crosswind slope with probability 1 - exp(-rate dt)."""
        flip = rng.random(len(self.side)) < -math.expm1(-self.rate * dt)
        self.cw_slope[flip] *= -1.0
        self.side[flip] = 1 - self.side[flip]

    def state(self) -> dict[str, np.ndarray]:
        return {"lw_side": self.side, "lw_eps_d": self.eps_d, "lw_eps_c": self.eps_c, "lw_slope": self.cw_slope,
                "lw_offset": self.cw_offset}

    @classmethod
    def from_state(cls, obj: LeewayClass, z, jibe_probability: float) -> LeewayEnsemble:
        return cls(obj, np.array(z["lw_side"], dtype=np.int8), np.array(z["lw_eps_d"], dtype=float),
                   np.array(z["lw_eps_c"], dtype=float), np.array(z["lw_slope"], dtype=float),
                   np.array(z["lw_offset"], dtype=float), jibe_rate(jibe_probability))


def mean_leeway(obj: LeewayClass, wind: np.ndarray, crosswind_factor: float = 1.0) -> np.ndarray:
    """The ensemble-mean leeway velocity (..., 2) m/s in the wind (..., 2) m/s (same frame)."""
    W, th = _speed_azimuth(wind)
    down, cross = obj.mean_components(W, crosswind_factor)
    return _along_wind(down, cross, th)


def _speed_azimuth(wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) and azimuth (rad, clockwise from +y) the wind (..., 2) blows toward."""
    return np.hypot(wind[..., 0], wind[..., 1]), np.arctan2(wind[..., 0], wind[..., 1])


def _along_wind(down: np.ndarray, cross: np.ndarray, th: np.ndarray) -> np.ndarray:
    """(..., 2) velocity of downwind and crosswind speeds (m/s) for the wind's azimuth th (OpenDrift's
    crosswind sign: + to the left of downwind)."""
    s, c = np.sin(th), np.cos(th)
    return np.stack([down * s - cross * c, down * c + cross * s], axis=-1)
