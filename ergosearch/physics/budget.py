# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the probability goes: the mass budget of m (detected + outflow + stranded + remaining =
initial) and the exact sensing sink on cell values."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["MassBudget", "sense", "checked_field"]


@dataclass
class MassBudget:
    """Where the probability went (integrals of m dA, dimensionless): `detected` by sensing,
    `outflow` through the open sea, `stranded` on land, `remaining` in the domain; their sum stays
    `initial`. `before`: the part of `outflow` + `stranded` already lost when the search starts (a
    drift model's particles outside the domain or ashore then): it is in the budget, so that
    shares are of all the probability, but it is not coverage."""

    initial: float
    detected: float = 0.0
    outflow: float = 0.0
    remaining: float = math.nan
    stranded: float = 0.0
    before: float = 0.0

    def __post_init__(self) -> None:
        if math.isnan(self.remaining):
            self.remaining = self.initial - self.outflow - self.stranded

    def add(self, detected: float = 0.0, outflow: float = 0.0, remaining: float | None = None) -> None:
        """Book a step: what sensing detected, what flowed out, and (if given) the new integral of m."""
        self.detected += detected
        self.outflow += outflow
        if remaining is not None:
            self.remaining = remaining

    @property
    def error(self) -> float:
        """|detected + outflow + stranded + remaining - initial|."""
        return abs(self.detected + self.outflow + self.stranded + self.remaining - self.initial)

    @property
    def eta(self) -> float:
        """Survey accomplishment as the paper defines it, 1 - integral of m (relative to `initial`),
        without what was lost before the search started: (detected + outflow since) / initial."""
        return 1.0 - (self.remaining + self.before) / self.initial

    @property
    def success(self) -> float:
        """The probability of success: the detected part alone (relative to `initial`)."""
        return self.detected / self.initial

    def state(self) -> dict:
        """The budget as plain numbers (a run's state)."""
        return {"initial": self.initial, "detected": self.detected, "outflow": self.outflow,
                "stranded": self.stranded, "remaining": self.remaining, "before": self.before}

    @classmethod
    def from_state(cls, d: dict) -> MassBudget:
        return cls(initial=d["initial"], detected=d["detected"], outflow=d["outflow"], remaining=d["remaining"],
                   stranded=d.get("stranded", 0.0), before=d.get("before", 0.0))


def sense(m: np.ndarray, gamma: np.ndarray, dt: float, areas: np.ndarray) -> tuple[np.ndarray, float]:
    """The sensing sink applied exactly: m exp(-gamma dt) (m 1/m^2, gamma 1/s per cell, dt s,
    areas m^2). Returns the new m and the detected probability sum((m - m_new) A)."""
    n = len(areas)
    m = checked_field(m, n, "m")
    g = checked_field(gamma, n, "Gamma")
    if not (np.isfinite(dt) and dt >= 0):
        raise ValueError(f"sensing time step must be finite and >= 0 s, got {dt}")
    new = m * np.exp(-g * dt)
    return new, float(np.dot(m - new, areas))


def checked_field(x: np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} has shape {a.shape}, but the mesh has {n} cells")
    lo = _min_or_nan(a)
    if math.isnan(lo):
        raise ValueError(f"{name} contains NaN or inf")
    if lo < 0:
        raise ValueError(f"{name} must be >= 0 (its minimum is {lo:.3e})")
    return a


@njit(cache=True)
def _min_or_nan(a):
    lo = np.inf
    for v in a:
        if not (abs(v) < np.inf):
            return np.nan
        if v < lo:
            lo = v
    return lo
