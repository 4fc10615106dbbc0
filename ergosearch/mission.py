# SPDX-License-Identifier: GPL-3.0-or-later
"""The mission timeline: when the UAVs fly, where they take off, when they come home.

t = 0 is the loss of the targets (m0 and the targets start there). The search starts after
`mission.delay`; the UAVs fly `mission.flights` flights of `mission.endurance` seconds with
`mission.break` between them (or the explicit `mission.schedule` of [take-off, landing]
times). While nobody flies, m and the targets keep drifting and nothing is sensed.

Each flight the agents take off from the base one per control step, in index order, each on
the free launch place nearest the base whose escape circle is clear of the boundary and of the
circles of the agents already up, so the collision-avoidance invariant holds from the first
step. By default (the paper) an agent searches until the flight's landing time and the break
covers its way back. With `return_to_base` it turns for home when the time left is what the
way back needs, still searching, and lands when it reaches the landing zone around the base.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from .geometry import Domain

__all__ = ["Flight", "flights", "resolve_base", "return_time", "HOME_RESERVE"]

HOME_RESERVE = 2.0  # loiter laps (2 pi r_min / v each) kept in hand when turning for home


@dataclass(frozen=True)
class Flight:
    """One flight: its number (1-based), take-off and landing times (s from the loss)."""

    number: int
    takeoff: float
    landing: float


def flights(mission: dict, duration: float) -> list[Flight]:
    """The flights of the set-up's `mission` section within [0, duration] s.

    endurance 0 (and no schedule) means one flight from the delay to the end of the search.
    Flights are cut at `duration`; those that would start at or after it are left out.
    """
    if mission.get("schedule"):
        spans = [(float(a), float(b)) for a, b in mission["schedule"]]
    elif float(mission["endurance"]) <= 0:
        spans = [(float(mission["delay"]), float(duration))]
    else:
        e, b, d0 = float(mission["endurance"]), float(mission["break"]), float(mission["delay"])
        spans = [(d0 + i * (e + b), d0 + i * (e + b) + e) for i in range(int(mission["flights"]))]
    out = []
    for a, b in spans:
        if a >= duration - 1e-9:
            break
        out.append(Flight(len(out) + 1, a, min(b, float(duration))))
    return out


def resolve_base(base: list[float] | None, domain: Domain, lonlat: bool, coast_tolerance: float,
                 where: str = "mission.base") -> tuple[float, float] | None:
    """The base in metres (case frame), checked: inside the domain box, and in the water or on the
    coast (on land within `coast_tolerance` m of the water). `lonlat`: the base is given in degrees.
    Raises ValueError naming `where` otherwise."""
    if base is None:
        return None
    bx, by = float(base[0]), float(base[1])
    if lonlat:
        x, y = domain.projection.to_xy(np.array([bx]), np.array([by]))
        xy = (float(x[0]), float(y[0]))
        shown = f"[{bx:g}, {by:g}] (lon, lat)"
    else:
        xy = (bx, by)
        shown = f"[{bx:g}, {by:g}] m"
    p = shapely.Point(xy)
    if not domain.outer.buffer(domain.tolerance).contains(p):
        x0, y0, x1, y1 = domain.outer.bounds
        raise ValueError(f"{where}: {shown} is outside the domain (x {x0:.0f}..{x1:.0f} m, y {y0:.0f}..{y1:.0f} m "
                         "in the case frame)")
    gap = float(domain.water.distance(p))
    if gap > coast_tolerance:
        raise ValueError(f"{where}: {shown} is on land, {gap:.0f} m from the water; a base must be in the water "
                         f"or on the coast (within {coast_tolerance:.0f} m of it)")
    return xy


def return_time(x: np.ndarray, y: np.ndarray, base: tuple[float, float], land_radius: float, v: float,
                r_min: float) -> np.ndarray:
    """Seconds an agent at (x, y) m needs to reach the landing zone (radius land_radius m around
    the base) at speed v m/s: the straight way plus a half turn and HOME_RESERVE loiter laps of
    radius r_min m (to turn round and to make way for the others at the base)."""
    d = np.maximum(np.hypot(np.asarray(x) - base[0], np.asarray(y) - base[1]) - land_radius, 0.0)
    return (d + np.pi * r_min * (1.0 + 2.0 * HOME_RESERVE)) / v
