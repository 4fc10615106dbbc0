# SPDX-License-Identifier: GPL-3.0-or-later
"""The tracks flown over one control period, as the world reports them and the estimator senses
along them: constant-rate arcs from each airborne agent's state at the period's start."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Arcs"]


@dataclass(frozen=True)
class Arcs:
    """Agents `agents` (K,) flew for dt s from (x, y) m at heading theta rad, turning at omega
    rad/s at speed v m/s (all (K,)): the exact circular arcs of `search.agents.advance`."""

    agents: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    v: np.ndarray
    dt: float

    def __len__(self) -> int:
        return len(self.agents)
