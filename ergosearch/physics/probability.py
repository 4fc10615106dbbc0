# SPDX-License-Identifier: GPL-3.0-or-later
"""How a search holds m, the probability of undetected target presence (1/m^2): one face.

A `ProbabilityField` is started from m0, sensed by the agents, advanced by the flow over a
control period, and read back as a cell field; it can give and take its state. Two kinds:

- `GridField`: m as cell values, sensed by the exact sink on the cells, advanced by the
  finite-volume `Transport` (weno5 or linear), or not moved at all (`transport=None`: the
  paper's static baseline);
- `physics.particles.ParticleField`: m as weighted particles along the flow (the particles scheme).

The search loop only calls this face, whatever the scheme. Units: m, s, rad; m in 1/m^2,
probabilities (detected, outflow, mass) dimensionless.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ergosearch.physics.sensing import Sensing, apply_sink
from ergosearch.physics.transport import Transport

__all__ = ["ProbabilityField", "GridField"]


class ProbabilityField(Protocol):
    """What the search loop asks of m."""

    def start(self, m0: np.ndarray) -> None:
        """Take m0 (C,) 1/m^2 as the state."""

    def field(self) -> np.ndarray:
        """m on the cells (C,) 1/m^2."""

    def mass(self) -> float:
        """The probability still in the domain (integral of m)."""

    def sense(self, x, y, theta, omega, v, dt: float) -> float:
        """Apply the agents' sensing along their arcs over dt s (agent states (A,): m, m, rad,
        rad/s, m/s); return the probability detected."""

    def advance(self, t: float, dt: float, rng: np.random.Generator | None) -> float:
        """Move m from t to t + dt s; return the probability that left through the open sea."""

    def state(self) -> dict[str, np.ndarray]:
        """The arrays beyond the cell field that a resume needs."""

    def restore(self, m: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
        """Take back a state: the cell field m (C,) and the arrays `state` gave."""


class GridField:
    """m as cell values (C,) 1/m^2 on the mesh, moved by `transport` (None: not moved)."""

    def __init__(self, cell_xy: np.ndarray, cell_areas: np.ndarray, sensor: dict, transport: Transport | None = None):
        self.areas = cell_areas
        self.sensing = Sensing(cell_xy, sensor)
        self.transport = transport
        self.m = np.zeros(len(cell_areas))

    def start(self, m0: np.ndarray) -> None:
        self.m = np.array(m0, dtype=float)

    def field(self) -> np.ndarray:
        return self.m

    def mass(self) -> float:
        return float(np.dot(self.m, self.areas))

    def sense(self, x, y, theta, omega, v, dt: float) -> float:
        idx, val = self.sensing.exposure(x, y, theta, omega, v, dt)
        removed = apply_sink(self.m, idx, val)
        return float(np.dot(removed, self.areas[idx]))

    def advance(self, t: float, dt: float, rng: np.random.Generator | None = None) -> float:
        if self.transport is None:
            return 0.0
        self.m, outflow = self.transport.step(self.m, t, dt)
        return outflow

    def state(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, m: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
        self.m = np.array(m, dtype=float)
