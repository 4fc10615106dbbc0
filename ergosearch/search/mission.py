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

from ergosearch.search.agents import Swarm
from ergosearch.search.avoidance import Avoidance
from ergosearch.search.runsetup import RunSetup

__all__ = ["Flight", "Mission", "flights", "return_time", "HOME_RESERVE"]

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


def return_time(x: np.ndarray, y: np.ndarray, base: tuple[float, float], land_radius: float, v: float,
                r_min: float) -> np.ndarray:
    """Seconds an agent at (x, y) m needs to reach the landing zone (radius land_radius m around
    the base) at speed v m/s: the straight way plus a half turn and HOME_RESERVE loiter laps of
    radius r_min m (to turn round and to make way for the others at the base)."""
    d = np.maximum(np.hypot(np.asarray(x) - base[0], np.asarray(y) - base[1]) - land_radius, 0.0)
    return (d + np.pi * r_min * (1.0 + 2.0 * HOME_RESERVE)) / v


class Mission:
    """The timeline of a search and who is in the air: flights, base, landing zone, take-offs one
    per control step onto free launch places, landings, turning for home (see the module doc).

    State: `flight` (A,) the flight number while airborne, 0 on the ground; `launched` (A,) the
    last flight each agent took off for; `homing` (A,) bool; `late` landings overdue."""

    def __init__(self, setup: RunSetup, avoid: Avoidance):
        s = setup.settings
        self.n_agents = setup.n_agents
        self.dt = setup.steps.dt
        self.n_steps = setup.steps.n_steps
        self.flights = flights(s["mission"], setup.steps.duration)
        self._landing = {f.number: f.landing for f in self.flights}  # flight number -> landing time (s)
        self.return_to_base = bool(s["mission"]["return_to_base"])
        self.v = setup.speed
        self.r_min = setup.turn_radius
        self.avoid = avoid
        self.base = setup.base
        ag = s["agents"]
        self.start_states = None if ag["start"] is None else np.asarray(ag["start"], dtype=float)
        if self.start_states is None:
            try:
                px, py, _ = avoid.launch_states(self.base, 1)
            except ValueError as exc:
                raise ValueError(f"mission.base: {exc}") from None
            # landing zone: where the nearest launch place is, plus a turn
            self.land_radius = float(np.hypot(px[0] - self.base[0], py[0] - self.base[1])) + 2 * self.r_min
        else:
            self.land_radius = 2 * self.r_min
        self.reset()

    def reset(self) -> None:
        """Everybody on the ground, nothing flown yet."""
        n = self.n_agents
        self.flight = np.zeros(n, dtype=int)
        self.launched = np.zeros(n, dtype=int)
        self.homing = np.zeros(n, dtype=bool)
        self.late = 0
        self._done_step: int | None = None  # the step whose landings and take-offs are done

    @property
    def air(self) -> np.ndarray:
        """Indices of the agents in the air (ascending: the avoidance's order)."""
        return np.flatnonzero(self.flight > 0)

    def flight_at(self, t: float) -> Flight | None:
        """The flight on at time t (s), or None."""
        for f in self.flights:
            if f.takeoff - 1e-9 <= t < f.landing - 1e-9:
                return f
        return None

    def update(self, k: int, t: float, swarm: Swarm) -> None:
        """Landings and take-offs at step k, time t (s); once per step."""
        if self._done_step == k:
            return
        self._done_step = k
        air = self.air
        if len(air):
            due = np.array([t >= self._landing[self.flight[i]] - 1e-9 for i in air])
            home = np.hypot(swarm.x[air] - self.base[0], swarm.y[air] - self.base[1]) <= self.land_radius
            landed = (self.homing[air] & home) | due
            self.late += int(np.sum(due & self.return_to_base & ~home))
            if landed.any():
                self.avoid.keep(~landed)
                self.flight[air[landed]] = 0
                self.homing[air[landed]] = False
        fl = self.flight_at(t)
        if fl is None:
            return
        wait = np.flatnonzero((self.launched < fl.number) & (self.flight == 0))
        if len(wait) == 0:
            return
        if self.start_states is not None:
            st = self.start_states
            if len(self.air) == 0 and len(wait) == self.n_agents:
                swarm.x, swarm.y, swarm.theta = st[:, 0].copy(), st[:, 1].copy(), np.radians(st[:, 2])
                self.avoid.start(swarm.x, swarm.y, swarm.theta)
                self.flight[:] = fl.number
                self.launched[:] = fl.number
            return
        px, py, pth = self.avoid.free_places(self.base, 1)
        if len(px) == 0:
            return  # the launch places are taken: the next agent waits a step
        i = int(wait[0])
        swarm.x[i], swarm.y[i], swarm.theta[i], swarm.omega[i] = px[0], py[0], pth[0], 0.0
        self.avoid.add(px[0], py[0], pth[0])
        self.flight[i] = self.launched[i] = fl.number

    def turn_for_home(self, air: np.ndarray, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """return_to_base: the agents `air` (at x, y (A,) m) whose time left at t (s) is what the way
        home needs turn for home (and stay homing); returns their homing flags."""
        if self.return_to_base:
            left = np.array([self._landing[self.flight[i]] for i in air]) - t - self.dt
            need = return_time(x, y, self.base, self.land_radius, self.v, self.r_min)
            self.homing[air] |= left <= need
        return self.homing[air]

    def state(self) -> dict:
        return {"flight": self.flight.tolist(), "launched": self.launched.tolist(), "homing": self.homing.tolist(),
                "late": self.late}

    def restore(self, d: dict) -> None:
        self.flight = np.array(d["flight"], dtype=int)
        self.launched = np.array(d["launched"], dtype=int)
        self.homing = np.array(d["homing"], dtype=bool)
        self.late = int(d["late"])
        self._done_step = None
