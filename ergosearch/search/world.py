# SPDX-License-Identifier: GPL-3.0-or-later
"""What happens: the world the agents fly in. It flies the turn rates the loop commands and
reports the tracks actually flown; between periods it moves what moves in it. A simulated world
(`search/worlds/simulated.py`) also holds the simulated targets and their detection draws; a
world of real aircraft would report their measured tracks. A new world is one new module in
`search/worlds/` with one subclass of `World` naming itself; the loop never names it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ergosearch.search.agents import Swarm
from ergosearch.search.tracks import Arcs

__all__ = ["World", "WORLDS"]

WORLDS: dict[str, type[World]] = {}


class World(ABC):
    """The base of every world. `swarm` holds the agents' states as the world knows them."""

    name: ClassVar[str]
    swarm: Swarm

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            WORLDS[cls.name] = cls

    @abstractmethod
    def reset(self) -> None:
        """The world at the run's start."""

    @abstractmethod
    def fly(self, air: np.ndarray, omega: np.ndarray, t: float, dt: float) -> Arcs:
        """The agents `air` fly turn rates omega (rad/s) from t to t + dt s; returns what they flew."""

    @abstractmethod
    def advance(self, t: float, dt: float) -> None:
        """What else moves from t to t + dt s (the simulated targets' drift)."""

    @property
    def n_targets(self) -> int:
        """Targets the world holds (0 where it knows of none)."""
        return 0

    @property
    def n_detected(self) -> int:
        return 0

    @property
    def n_left(self) -> int:
        return 0

    @abstractmethod
    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """(JSON meta, arrays) a resume needs."""

    @abstractmethod
    def restore(self, meta: dict, arrays: dict[str, np.ndarray]) -> None:
        """Take back what `state` gave."""

    def end(self) -> dict[str, np.ndarray]:
        """What the world holds at the end of a run for targets.csv (empty: none)."""
        return {}
