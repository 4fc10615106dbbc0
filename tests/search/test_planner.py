"""The planner seam: a planner defined anywhere registers by its name, a run flies it through the
same loop, avoidance and world, and the loop's tables are those of the planner it was given."""

from __future__ import annotations

import numpy as np
from conftest import SMALL_CAVITY

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import read_csv
from ergosearch.search.loop import Search
from ergosearch.search.planner import PLANNERS, Planner, Situation
from ergosearch.search.roles import planner_names
from ergosearch.search.runsetup import RunSetup, effective_settings


class Straight(Planner):
    """The README's example: no turn at all."""

    name = "test-straight"

    def plan(self, now: Situation) -> np.ndarray:
        return 0.0 * now.theta


def test_a_planner_registers_by_its_name_and_hedac_is_there():
    assert PLANNERS["test-straight"] is Straight
    assert "hedac" in planner_names()


def test_a_run_flies_the_planner_it_is_given(tmp_path):
    c = Case(build_case("cavity", tmp_path / "c", [*SMALL_CAVITY, "control.duration=6", "targets.count=50"]).path)
    s = effective_settings(c, None, [])
    search = Search(c, s, planner=Straight(c, RunSetup.build(c, s)))
    search.run(restart=True)
    a = read_csv(c.layout.agents)
    # the avoidance may bend a straight course near a wall or another agent; away from them it holds
    assert np.mean(a["omega"] == 0.0) > 0.5
    hedac = tmp_path / "h"
    h = Case(build_case("cavity", hedac, [*SMALL_CAVITY, "control.duration=6", "targets.count=50"]).path)
    Search(h, effective_settings(h, None, [])).run(restart=True)
    b = read_csv(h.layout.agents)
    assert np.mean(b["omega"] == 0.0) < np.mean(a["omega"] == 0.0)  # HEDAC turns; the straight planner does not
