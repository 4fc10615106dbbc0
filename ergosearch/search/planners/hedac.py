# SPDX-License-Identifier: GPL-3.0-or-later
"""HEDAC (the paper): each airborne agent turns toward the gradient of the potential u of m,
within its turn-rate limit; with the mission's return to base, an agent whose time is up turns
for home instead (and keeps turning the way it already turns until it faces home)."""

from __future__ import annotations

import numpy as np

from ergosearch.search.agents import heading_rate, wrap
from ergosearch.search.assembly import make_potential
from ergosearch.search.planner import Planner, Situation

__all__ = ["Hedac"]


class Hedac(Planner):
    """The HEDAC potential (`physics.potential.Potential`: FEM, factorised once) and its gradient."""

    name = "hedac"

    def __init__(self, case, setup):
        super().__init__(case, setup)
        self.potential = make_potential(case, setup.settings)

    def plan(self, now: Situation) -> np.ndarray:
        ms, x, y, th = now.mission, now.x, now.y, now.theta
        u = self.potential.solve(now.m)
        g = self.potential.gradient(u, np.column_stack([x, y]))
        if ms.return_to_base:
            h = ms.turn_for_home(now.air, x, y, now.t)
            g[h, 0], g[h, 1] = ms.base[0] - x[h], ms.base[1] - y[h]
        w_max = self.setup.omega_max
        want = heading_rate(th, g[:, 0], g[:, 1], w_max, self.setup.steps.dt)
        if ms.return_to_base:
            # homing: keep turning the way the agent already turns until it faces home (no dithering
            # between left and right when the avoidance bends the shorter turn away)
            err = np.abs(wrap(np.arctan2(g[:, 1], g[:, 0]) - th))
            keep = ms.homing[now.air] & (err > 0.5 * np.pi) & (now.omega != 0)
            want[keep] = np.sign(now.omega[keep]) * w_max
        return want
