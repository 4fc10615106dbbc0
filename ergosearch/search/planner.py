# SPDX-License-Identifier: GPL-3.0-or-later
"""What decides: a planner turns what is known now into the turn rates the airborne agents want.

A planner sees a `Situation` (the time, the airborne agents' states, m on the cells, the mission's
timeline) and returns one turn rate per airborne agent (rad/s, within +-omega_max); the collision
avoidance then approves or bends them, the world flies them. A new planner is one new module in
`search/planners/` with one subclass of `Planner` naming itself (`name = "..."`): it registers
itself, and the loop never names it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ergosearch.search.mission import Mission

if TYPE_CHECKING:  # the planners are built from a case and its run set-up (assembly.make_planner)
    from ergosearch.case.folder import Case
    from ergosearch.search.runsetup import RunSetup

__all__ = ["Situation", "Planner", "PLANNERS"]

PLANNERS: dict[str, type[Planner]] = {}


@dataclass(frozen=True)
class Situation:
    """What a planner knows at time t (s), step k: the airborne agents `air` (A,) with their
    positions x, y (A,) m, headings theta (A,) rad and last turn rates omega (A,) rad/s; m (C,)
    1/m^2 on the cells; the mission (who flies, when, the base, the return-to-base rule)."""

    t: float
    k: int
    air: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    m: np.ndarray
    mission: Mission


class Planner(ABC):
    """The base of every planner: built once per run from the case and its `RunSetup`."""

    name: ClassVar[str]

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            PLANNERS[cls.name] = cls

    def __init__(self, case: Case, setup: RunSetup):
        self.case = case
        self.setup = setup

    @abstractmethod
    def plan(self, now: Situation) -> np.ndarray:
        """The turn rates (A,) rad/s the airborne agents of `now` want over the next control period."""
