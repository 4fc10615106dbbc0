# SPDX-License-Identifier: GPL-3.0-or-later
"""The planner and the world of a run, looked up by name among those registered (every module of
`search/planners/` and `search/worlds/`), so that the loop names none of them."""

from __future__ import annotations

from importlib import import_module

from ergosearch.case.folder import Case
from ergosearch.domain.terms import SettingsError
from ergosearch.physics.sampler import FlowSampler
from ergosearch.search.planner import PLANNERS, Planner
from ergosearch.search.runsetup import RunSetup
from ergosearch.search.world import WORLDS, World

__all__ = ["make_planner", "make_world", "planner_names"]


def planner_names() -> list[str]:
    """The registered planners' names."""
    import_module("ergosearch.search.planners")
    return sorted(PLANNERS)


def make_planner(case: Case, setup: RunSetup) -> Planner:
    """The planner the run set-up names, built for the case."""
    names = planner_names()
    if setup.planner not in PLANNERS:
        raise SettingsError(f"planner {setup.planner!r}: not one of {', '.join(names)}")
    return PLANNERS[setup.planner](case, setup)


def make_world(case: Case, setup: RunSetup, sampler: FlowSampler, name: str = "simulated") -> World:
    """The world `name` (default the simulated one) for the case, its targets drifting with `sampler`."""
    import_module("ergosearch.search.worlds")
    return WORLDS[name](case, setup, sampler)
