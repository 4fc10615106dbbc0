"""A swarm of 50 UAVs on the Unije template: the clearance delta to the coast and between every
pair holds on every flown arc (checked by `search.audit`, with shapely and a k-d tree, not by the
avoidance's own geometry), and the swarm does come close enough that the check means something."""

from __future__ import annotations

import pytest

from ergosearch.case.folder import Case
from ergosearch.search.audit import ClearanceAudit
from ergosearch.search.loop import Search, effective_settings


@pytest.mark.slow
def test_fifty_uavs_keep_their_clearance_on_the_unije_template(unije_case):
    c = Case(unije_case)
    search = Search(c, effective_settings(c, None, ["agents.count=50", "mission.delay=0"]))
    search.reset()
    audit = ClearanceAudit(search)
    airborne = []
    for _ in range(400):  # 20 min of flight: all 50 take off from the one base, then search
        before = audit.before()
        search.step()
        audit.after(before)
        airborne.append(len(search.mission.air))
    r = audit.summary()
    print(r, "airborne at the end:", airborne[-1])
    assert max(airborne) == 50
    assert r["violations"] == 0 and r["points_off_water"] == 0
    d = r["clearance_m"]
    assert r["min_agents_m"] >= d * (1 - 1e-9) and r["min_coast_m"] >= d * (1 - 1e-9)
    # not vacuous: the launch from one base packs the swarm to within a few clearances
    assert r["min_agents_m"] < 3 * d
    assert r["arcs_checked"] > 10000
