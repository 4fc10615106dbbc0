# SPDX-License-Identifier: GPL-3.0-or-later
"""m as weighted members: one probability field made of K members, each with its own weight and
its own drift (its own face fluxes and its own diffusion over time), sensed together and moved
apart.

    m = sum_k m_k,   dm_k/dt = -div(w_k m_k) + D_k(t) lap(m_k) - Gamma m_k + sum_j X_kj (m_j - m_k)

- sensing: the sink acts on every member at the same rate (Gamma is the agents', whatever the
  member): each m_k <- m_k exp(-Gamma dt), so that m takes the sink it would take alone;
- transport: each member by its own `Transport` (its fluxes: the current plus its own leeway)
  with its own D over the period, D_k = (V_k(t + dt) - V_k(t)) / (2 dt) + the set-up's D, V_k the
  variance that member's diffusion must give at each time. On a weno5 lattice the advection (at its
  Courant limit) and the diffusion (explicit Euler substeps of a two-point stencil, some ten times
  cheaper than a weno5 substep) are split over the period (Lie splitting: exact where the flow is
  uniform, as advection and diffusion then commute): a growing D then costs diffusion substeps,
  not weno5 substeps;
- exchange: pairs (i, j) at a rate X (1/s; the jibes of the Leeway model): over a period the two
  keep their sum and their difference decays by exp(-2 X dt), the exact solution of the
  exchange (applied after the transport: splitting error O(X dt), some 7e-4 over a 60 s period).
- the transport period: the members are moved every `every` control periods, over the time since
  they were last moved (sensed every period meanwhile). A member's transport costs one kernel
  substep at least, however short the period; at the Unije template's 3 s a substep moves m by
  some 3 % of a cell, so that 20 periods (60 s, three quarters of a cell at 0.5 m/s, within the
  weno5 Courant limit) take as many substeps as stability needs instead of twenty times more.
  Meanwhile m lags the flow by at most every x dt (some 10 m at the template's 0.15-0.2 m/s,
  30 m at 0.5 m/s, against a 160 m x 90 m camera footprint); a time written between two moves holds
  m as last moved, with that time in its state (`since`), so that a resume goes on exactly (on the
  templates the written times fall on moves). The run's last step moves them too.

The sum of the members is m for the potential, the report, eta and POS; the budget is kept per
member (detected, outflow) and in total (`Estimator`). Units: m, s; m in 1/m^2.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ergosearch.physics.sensing import Sensing, apply_sink
from ergosearch.physics.transport import Transport

__all__ = ["MemberField"]


class MemberField:
    """K members (C,) 1/m^2 of m on the mesh: weights (K,) summing to 1 (the shares of m0),
    transports (K,), `variance(k, t)` the variance (m^2 per axis) member k's own diffusion has given
    by time t (beyond the transport's own D), exchange pairs (i, j) at `rate` 1/s."""

    def __init__(self, cell_xy: np.ndarray, cell_areas: np.ndarray, sensor: dict, transports: Sequence[Transport],
                 weights: np.ndarray, variance: Callable[[int, float], float], pairs: Sequence[tuple[int, int]] = (),
                 rate: float = 0.0, every: int = 1, dt: float = 1.0, last: float = np.inf, D: float = 0.0):
        self.areas = cell_areas
        self.sensing = Sensing(cell_xy, sensor)
        self.transports = list(transports)
        for tr in self.transports[1:]:  # one set of geometry and scratch arrays for all (moved in turn)
            if tr.splits and self.transports[0].splits:
                tr._weno.share(self.transports[0]._weno)
        self.weights = np.asarray(weights, dtype=float)
        if len(self.weights) != len(self.transports) or not np.isclose(self.weights.sum(), 1.0, atol=1e-9):
            raise ValueError(f"{len(self.transports)} members need {len(self.transports)} weights summing to 1, got "
                             f"{self.weights}")
        self.variance = variance
        self.D = float(D)  # the set-up's D, m^2/s, on every member (the transports are built without it)
        self.pairs = [(int(i), int(j)) for i, j in pairs]
        self.rate = float(rate)
        self.members = np.zeros((len(self.weights), len(cell_areas)))
        self.detected = np.zeros(len(self.weights))
        self.outflow = np.zeros(len(self.weights))
        self._sum: np.ndarray | None = None
        self.every, self.dt, self.last = int(every), float(dt), float(last)  # moved every `every` periods of dt s,
        # and at the run's last step (`last`, s)
        self.since: float | None = None  # the time (s) the members were last moved to (None: not yet)

    @property
    def transport(self) -> Transport:
        """The first member's transport (its thread choice and substeps stand for all)."""
        return self.transports[0]

    def check_period(self, dt: float, end: float) -> None:
        """ValueError if a control period of dt s would need more than the transport's largest number
        of substeps anywhere up to `end` s (each member at its largest D, which it reaches last)."""
        span = dt * self.every
        for k, tr in enumerate(self.transports):
            tr.check_period(span)
            tr.n_substeps(max(0.0, end - span), span, self.D + self.diffusion(k, max(0.0, end - span), span))

    def start(self, m0: np.ndarray) -> None:
        self.since = None
        self.members = self.weights[:, None] * np.asarray(m0, dtype=float)[None, :]
        self.detected[:] = 0.0
        self.outflow[:] = 0.0
        self._sum = None

    def field(self) -> np.ndarray:
        if self._sum is None:
            self._sum = self.members.sum(axis=0)
        return self._sum

    def mass(self) -> float:
        return float(np.dot(self.field(), self.areas))

    def member_mass(self) -> np.ndarray:
        """The integral of each member (K,)."""
        return self.members @ self.areas

    def sense(self, x, y, theta, omega, v, dt: float) -> float:
        idx, val = self.sensing.exposure(x, y, theta, omega, v, dt)
        a = self.areas[idx]
        got = 0.0
        for k, mk in enumerate(self.members):
            d = float(np.dot(apply_sink(mk, idx, val), a))
            self.detected[k] += d
            got += d
        self._sum = None
        return got

    def diffusion(self, k: int, t: float, dt: float) -> float:
        """Member k's own D (m^2/s) over [t, t + dt], beyond its transport's: the growth of its variance."""
        if dt <= 0:
            return 0.0
        return max(0.0, (self.variance(k, t + dt) - self.variance(k, t)) / (2.0 * dt))

    def advance(self, t: float, dt: float, rng: np.random.Generator | None = None) -> float:
        if self.since is None:
            self.since = t
        end = t + dt
        if self.every > 1 and round(end / self.dt) % self.every and end < self.last - 0.5 * self.dt:
            return 0.0  # moved at the next period whose step number `every` divides
        t, dt = self.since, end - self.since
        self.since = end
        out = 0.0
        for k, tr in enumerate(self.transports):
            D = self.D + self.diffusion(k, t, dt)
            if tr.splits:  # advection at its own Courant limit, then the diffusion in its cheap substeps
                mk, o = tr.step(self.members[k], t, dt)
                mk, o2 = tr.diffuse(mk, t, dt, D)
                o += o2
            else:
                mk, o = tr.step(self.members[k], t, dt, D=D)
            self.members[k] = mk
            self.outflow[k] += o
            out += o
        if self.pairs and self.rate > 0:
            f = 0.5 * -np.expm1(-2.0 * self.rate * dt)  # share of the difference that moves
            for i, j in self.pairs:
                move = f * (self.members[j] - self.members[i])
                self.members[i] += move
                self.members[j] -= move
            np.maximum(self.members, 0.0, out=self.members)  # round-off of m_j - m_i when both are ~0
        self._sum = None
        return out

    def state(self) -> dict[str, np.ndarray]:
        since = np.array([np.nan if self.since is None else self.since])
        return {"members": self.members, "member_detected": self.detected, "member_outflow": self.outflow,
                "members_since": since}

    def restore(self, m: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
        K, C = self.members.shape
        got = np.asarray(arrays.get("members", np.zeros((0, 0))), dtype=float)
        if got.shape != (K, C):
            raise ValueError(f"the state holds m as {got.shape[0] if got.ndim == 2 else 0} members, this run has {K} "
                             "(leeway.object, leeway.classes or the compensation differ from the run's start)")
        self.members = got.copy()
        self.detected = np.array(arrays["member_detected"], dtype=float)
        self.outflow = np.array(arrays["member_outflow"], dtype=float)
        since = float(np.asarray(arrays.get("members_since", [np.nan]))[0])
        self.since = None if np.isnan(since) else since
        self._sum = None
