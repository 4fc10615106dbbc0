# SPDX-License-Identifier: GPL-3.0-or-later
"""An audit of the flown trajectories: the clearance delta to the coast and between the UAVs,
checked on the arcs every airborne agent flew in each control step, with shapely's distances
and a k-d tree (not the avoidance's own geometry, which it checks).

Used by the benchmarks and tests of large swarms:

    audit = ClearanceAudit(search)
    before = audit.before(); search.step(); audit.after(before)
    audit.summary()  # closest approaches (m), arcs checked, violations
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ergosearch.search.agents import arc_points

__all__ = ["ClearanceAudit"]

REL = 1e-9  # relative tolerance of the clearance (round-off of the arcs' sampled points)


class ClearanceAudit:
    """Closest approaches met by a `Search`'s airborne agents, sampled `samples` + 1 times per arc."""

    def __init__(self, search, samples: int = 50):
        self.search = search
        self.samples = int(samples)
        self.clearance = float(search.avoid.clearance)
        self.water = search.setup.domain.water
        self.boundary = self.water.boundary
        shapely.prepare(self.water)
        shapely.prepare(self.boundary)
        self.min_agents = np.inf
        self.min_coast = np.inf
        self.arcs = 0
        self.violations = 0
        self.outside = 0

    def before(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The airborne agents and their states (m, m, rad) at the start of a step."""
        sw, air = self.search.world.swarm, self.search.mission.air.copy()
        return air, sw.x[air].copy(), sw.y[air].copy(), sw.theta[air].copy()

    def after(self, before) -> None:
        """Check the arcs flown in the step that started from `before`, with the rates the step approved."""
        air, x, y, th = before
        if len(air) == 0:
            return
        s = self.search
        w = s.world.swarm.omega[air]
        p = arc_points(x, y, th, w, s.setup.speed, s.setup.steps.dt, self.samples)  # (S+1, n, 2)
        flat = p.reshape(-1, 2)
        self.arcs += len(air)
        d = self.clearance * (1 - REL)
        inside = shapely.contains_xy(self.water, flat[:, 0], flat[:, 1])
        self.outside += int(np.count_nonzero(~inside))
        pts = shapely.points(flat)
        near = shapely.dwithin(self.boundary, pts, 3 * self.clearance)
        if near.any():
            dist = shapely.distance(self.boundary, pts[near])
            self.min_coast = min(self.min_coast, float(dist.min()))
            self.violations += int(np.count_nonzero(dist < d))
        if len(air) > 1:
            for q in p:  # each sampled time: the pairs closer than 3 delta, by a k-d tree
                pairs = cKDTree(q).query_pairs(3 * self.clearance, output_type="ndarray")
                if len(pairs):
                    sep = np.hypot(*(q[pairs[:, 0]] - q[pairs[:, 1]]).T)
                    self.min_agents = min(self.min_agents, float(sep.min()))
                    self.violations += int(np.count_nonzero(sep < d))
        self.violations += int(np.count_nonzero(~inside))

    def summary(self) -> dict:
        """Closest approach between agents and to the coast (m; inf: never within 3 delta), the
        clearance (m), arcs checked, violations (sampled points closer than delta or off the water)."""
        return {"min_agents_m": self.min_agents, "min_coast_m": self.min_coast, "clearance_m": self.clearance,
                "arcs_checked": self.arcs, "violations": self.violations, "points_off_water": self.outside}
