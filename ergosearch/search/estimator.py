# SPDX-License-Identifier: GPL-3.0-or-later
"""What we believe: m, the probability of undetected target presence (1/m^2), sensed along the
tracks actually flown and then moved by the flow, and its budget (detected + outflow + stranded +
remaining = initial). m is a `physics.probability.ProbabilityField` (cell values or particles);
the particles' Brownian steps draw from their own stream (targets.seed, stream 1)."""

from __future__ import annotations

import numpy as np

from ergosearch.physics.budget import MassBudget
from ergosearch.physics.probability import ProbabilityField
from ergosearch.search.tracks import Arcs

__all__ = ["Estimator"]


class Estimator:
    """m held by `field`, started from m0 (C,) 1/m^2 with the budget `start` (`assembly.start_budget`)."""

    def __init__(self, field: ProbabilityField, seed: int):
        self.field = field
        self.seed = seed

    def reset(self, m0: np.ndarray, start: MassBudget) -> None:
        self.field.start(m0)
        self.budget = start
        self.rng = np.random.default_rng([self.seed, 1])

    @property
    def m(self) -> np.ndarray:
        """m on the cells now (C,) 1/m^2."""
        return self.field.field()

    def sense(self, arcs: Arcs) -> float:
        """The sink along the arcs flown; returns the probability detected."""
        return self.field.sense(arcs.x, arcs.y, arcs.theta, arcs.omega, arcs.v, arcs.dt)

    def advance(self, t: float, dt: float) -> float:
        """m moved from t to t + dt s; returns the probability that left through the open sea."""
        return self.field.advance(t, dt, self.rng)

    def book(self, detected: float, outflow: float) -> None:
        """One period in the budget: what sensing detected, what flowed out, what is left."""
        self.budget.add(detected=detected, outflow=outflow, remaining=self.field.mass())

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        return {"budget": self.budget.state(), "prng": self.rng.bit_generator.state}, self.field.state()

    def restore(self, m: np.ndarray, meta: dict, arrays: dict[str, np.ndarray]) -> None:
        self.budget = MassBudget.from_state(meta["budget"])
        self.rng = np.random.default_rng()
        if "prng" in meta:
            self.rng.bit_generator.state = meta["prng"]
        self.field.restore(m, arrays)
