# SPDX-License-Identifier: GPL-3.0-or-later
"""The simulated world: Dubins agents flying their arcs exactly, and targets drawn from m0 that
drift in the true flow (RK4, their Brownian error, with a Leeway object their own leeway and
jibes) and are detected by the agents' sensors with the rate of the sink on m.

Random streams (from targets.seed): `rng` draws the targets, their detections and their Brownian
steps; `lrng` the Leeway coefficients and jibes. The order of the draws is that of the search
before the roles were parted, so a seed gives the same run.
"""

from __future__ import annotations

import numpy as np

from ergosearch.case.folder import Case
from ergosearch.physics.leeway import LeewayEnsemble
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.sensing import point_exposure
from ergosearch.search.agents import Swarm, advance
from ergosearch.search.assembly import initial_targets
from ergosearch.search.runsetup import RunSetup
from ergosearch.search.targets import Targets
from ergosearch.search.tracks import Arcs
from ergosearch.search.world import World

__all__ = ["Simulated"]


class Simulated(World):
    """Agents, targets and their random streams, simulated."""

    name = "simulated"

    def __init__(self, case: Case, setup: RunSetup, sampler: FlowSampler):
        self.case, self.setup, self.sampler = case, setup, sampler
        self.forcing = setup.forcing
        self.swarm = Swarm.at(setup.n_agents, setup.base)

    def reset(self) -> None:
        su = self.setup
        self.rng = np.random.default_rng(su.seed)
        self.lrng = np.random.default_rng([su.seed, 2])  # the leeway's: coefficients, jibes
        self.targets, picked = initial_targets(self.case, su, self.rng)
        self.leeway = self.forcing.ensemble(len(self.targets), self.lrng, su.file_leeway, picked)
        self.swarm = Swarm.at(su.n_agents, su.base)

    def fly(self, air: np.ndarray, omega: np.ndarray, t: float, dt: float) -> Arcs:
        sw = self.swarm
        arcs = Arcs(air, sw.x[air], sw.y[air], sw.theta[air], omega, np.full(len(air), self.setup.speed), dt)
        sw.omega[air] = omega
        exposure = np.zeros((self.setup.n_agents, len(self.targets)))
        exposure[air] = point_exposure(self.setup.sensor, self.targets.xy, arcs.x, arcs.y, arcs.theta, arcs.omega,
                                       arcs.v, dt)
        self.targets.detect(exposure, self.rng, t + dt)
        sw.x[air], sw.y[air], sw.theta[air] = advance(arcs.x, arcs.y, arcs.theta, omega, self.setup.speed, dt)
        return arcs

    def advance(self, t: float, dt: float) -> None:
        su = self.setup
        if self.leeway is None:
            self.targets.advect(self.sampler, t, dt, self.rng, su.sigma)
        else:
            self.targets.advect(self.sampler, t, dt, self.rng, su.sigma,
                                drift=lambda idx, xy, tt: self.forcing.deviation(self.leeway, idx, xy, tt))
            self.leeway.jibe(dt, self.lrng)

    @property
    def n_targets(self) -> int:
        return len(self.targets)

    @property
    def n_detected(self) -> int:
        return self.targets.n_detected

    @property
    def n_left(self) -> int:
        return self.targets.n_left

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        tg = self.targets
        meta = {"agents": self.swarm.state(), "rng": self.rng.bit_generator.state,
                "lrng": self.lrng.bit_generator.state, "n_targets": len(tg)}
        arrays = {"xy": tg.xy, "status": tg.status, "t_detect": tg.t_detect, "agent": tg.agent,
                  **(self.leeway.state() if self.leeway is not None else {})}
        return meta, arrays

    def restore(self, meta: dict, arrays: dict[str, np.ndarray]) -> None:
        self.swarm = Swarm.from_state(meta["agents"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = meta["rng"]
        self.lrng = np.random.default_rng()
        if "lrng" in meta:
            self.lrng.bit_generator.state = meta["lrng"]
        z, f = arrays, self.forcing
        self.leeway = None
        if f.obj is not None:
            if "lw_side" not in z:
                raise ValueError("no leeway coefficients in the state (written without leeway.object)")
            self.leeway = LeewayEnsemble.from_state(f.obj, z, f.jibe_probability)
        sizes = {k: len(z[k]) for k in ("xy", "status", "t_detect", "agent")}
        n = meta.get("n_targets", sizes["xy"])
        if set(sizes.values()) != {n}:
            raise ValueError(f"the targets' arrays hold {sizes} entries, the run has {n} targets")
        dom = self.setup.domain
        self.targets = Targets(z["xy"].copy(), z["status"].copy(), z["t_detect"].copy(), z["agent"].copy(),
                               dom.water, None if dom.outer_is_wall else dom.outer)

    def end(self) -> dict[str, np.ndarray]:
        tg = self.targets
        return {"xy": tg.xy, "status": tg.status, "t_detect": tg.t_detect, "agent": tg.agent}
