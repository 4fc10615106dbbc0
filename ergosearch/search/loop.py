# SPDX-License-Identifier: GPL-3.0-or-later
"""The search: Algorithm 1 of the paper, one control period at a time, on a case folder.

The loop joins four roles and knows none of them by name:
  observe  the airborne agents' states from the world, m from the estimator;
  plan     the planner's turn rates (HEDAC by default), approved or bent by the collision avoidance;
  fly      the world flies them and reports the tracks flown (the simulated world also draws the
           targets' detections);
  sense    the estimator applies the sink on m along the tracks flown;
  advance  the estimator moves m over dt, the world moves its targets; landings and take-offs;
  log      metrics, agents and timing rows, and every write interval the whole state.
The mission (`search.mission.Mission`) says who is in the air. The run set-up is built once
(`search.runsetup.RunSetup`). The state is written into the case as it goes (see `case.output`),
and a run resumes from the latest complete time directory with the same result as an
uninterrupted run (`search.state`).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ergosearch.case import settings as settings_mod
from ergosearch.case.foamfiles import check_control_dict
from ergosearch.case.folder import Case
from ergosearch.case.lock import CaseLock
from ergosearch.case.output import CsvLog, TimeState, clear_after, write_start, write_targets, write_time
from ergosearch.domain.terms import AGENTS, METRICS, TIMING, AgentRow, MetricsRow, TimingRow
from ergosearch.physics.members import MemberField
from ergosearch.physics.probability import GridField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.search.assembly import make_field, start_budget
from ergosearch.search.avoidance import Avoidance
from ergosearch.search.estimator import Estimator
from ergosearch.search.mission import Mission
from ergosearch.search.planner import Planner, Situation
from ergosearch.search.roles import make_planner, make_world
from ergosearch.search.runsetup import RunSetup, effective_settings
from ergosearch.search.state import resume_point
from ergosearch.search.world import World

__all__ = ["Search", "RunSummary", "Products", "effective_settings"]

Products = Callable[[Path], None]  # what a finished run writes beside its tables, given the case folder


@dataclass
class RunSummary:
    """The end of a run: final metrics and where they are."""

    time: float
    steps: int
    eta: float
    kappa: float
    detected: float
    outflow: float
    resumed_from: float | None
    seconds: float
    max_step_seconds: float
    metrics: Path
    flights: int = 0
    landed_late: int = 0
    notes: tuple[str, ...] = ()  # how the resume went where it did not simply take the latest time


class Search:
    """A search on a case: its set-up built once (meshes, factorisations, stencils, indices), then
    stepped. `planner` and `world` default to those the run set-up names (HEDAC, simulated)."""

    def __init__(self, case: Case, s: dict, planner: Planner | None = None, world: World | None = None):
        check_control_dict(case.path, case.settings, case.layout.setup)  # one source of truth for the times
        self.case, self.layout, self.s = case, case.layout, s
        su = self.setup = RunSetup.build(case, s)
        sampler = FlowSampler(case.mesh, su.forcing.flux, su.forcing.times)
        field = make_field(case, su, sampler)
        if isinstance(field, MemberField):
            field.check_period(su.steps.dt, su.steps.end)  # a hopeless D or flow: refused before anything is written
        elif isinstance(field, GridField) and field.transport is not None:
            field.transport.check_period(su.steps.dt)
        self.estimator = Estimator(field, su.seed)
        self.planner = planner or make_planner(case, su)
        self.avoid = Avoidance(su.domain.water, su.turn_radius, su.clearance, su.speed, su.steps.dt)
        self.mission = Mission(su, self.avoid)
        self.world = world or make_world(case, su, sampler)

    @property
    def n_steps(self) -> int:
        return self.setup.steps.n_steps

    @property
    def D(self) -> float:
        """The run's D, m^2/s."""
        return self.setup.D

    @property
    def m(self) -> np.ndarray:
        """m on the cells now (C,) 1/m^2."""
        return self.estimator.m

    # -- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """The state at the start (the targets' time: the loss, or an OpenDrift file's time): m0, the
        world (targets drawn), the agents of a flight starting then launched."""
        self.k = self.setup.k0
        self.t = self.k * self.setup.steps.dt
        self.estimator.reset(self.case.m0, start_budget(self.case, self.setup))
        self.world.reset()
        self.avoid.start(np.zeros(0), np.zeros(0), np.zeros(0))
        self.mission.reset()
        self.mission.update(self.k, self.t, self.world.swarm)

    def state(self) -> TimeState:
        """The whole state now: the parts' states side by side, with the pinned set-up."""
        wm, wa = self.world.state()
        em, ea = self.estimator.state()
        meta = {**wm, "circles": {"centres": self.avoid.centres.tolist(), "sides": self.avoid.sides.tolist()},
                "mission": self.mission.state(), **em, "method": self.setup.method, "setup": self.setup.pinned}
        return TimeState(time=self.t, step=self.k, m=self.m, meta=meta, arrays={**wa, **ea})

    def restore(self, st: TimeState) -> None:
        """Take back a state that `state` gave."""
        self.t, self.k = st.time, st.step
        self.world.restore(st.meta, st.arrays)
        try:
            self.estimator.restore(st.m, st.meta, st.arrays)
        except ValueError as exc:
            raise ValueError(f"time {st.time:g}: {exc}") from None
        self.mission.restore(st.meta["mission"])
        c = st.meta["circles"]
        self.avoid.restore(np.array(c["centres"], dtype=float).reshape(-1, 2), np.array(c["sides"], dtype=float))

    # -- one control step -----------------------------------------------------------------------
    def step(self) -> TimingRow:
        """Advance the search by one control period; returns the seconds per part."""
        dt, t, ms, world = self.setup.steps.dt, self.t, self.mission, self.world
        c0 = _time.perf_counter()
        air, sw, detected = ms.air, world.swarm, 0.0
        if len(air):  # observe, plan
            now = Situation(t, self.k, air, sw.x[air], sw.y[air], sw.theta[air], sw.omega[air], self.m, ms)
            want = self.planner.plan(now)
        c1 = _time.perf_counter()
        if len(air):
            omega = self.avoid.choose(now.x, now.y, now.theta, want)
        c2 = _time.perf_counter()
        if len(air):  # fly, sense
            detected = self.estimator.sense(world.fly(air, omega, t, dt))
        c3 = _time.perf_counter()
        outflow = self.estimator.advance(t, dt)  # advance
        c4 = _time.perf_counter()
        world.advance(t, dt)
        c5 = _time.perf_counter()
        self.estimator.book(detected, outflow)
        self.k += 1
        self.t = self.k * dt
        if self.k < self.n_steps:
            ms.update(self.k, self.t, world.swarm)  # landings and take-offs at the new time: its rows show them
        return TimingRow(self.t, c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4, c5 - c0)

    def metrics_row(self) -> MetricsRow:
        b, w = self.estimator.budget, self.world
        return MetricsRow(self.t, b.eta, w.n_detected / max(1, w.n_targets), b.success, b.outflow / b.initial,
                          b.stranded / b.initial, b.remaining / b.initial, w.n_left,
                          int(np.count_nonzero(self.mission.flight)))

    def agent_rows(self) -> list[AgentRow]:
        sw, fl = self.world.swarm, self.mission.flight
        return [AgentRow(self.t, i, sw.x[i], sw.y[i], sw.theta[i], sw.omega[i], fl[i]) for i in self.mission.air]

    # -- the whole run --------------------------------------------------------------------------
    def run(self, restart: bool = False, on_step: Callable[[int, int, MetricsRow], None] | None = None,
            stop_after: int | None = None, products: Products | None = None) -> RunSummary:
        """Run (or resume) to the end; `on_step(k, n, metrics_row)` is called after every step.
        `stop_after` ends the run after that many steps (tests of resuming); `products(case folder)`
        writes what a finished run gives beside its tables (`products.write_run_products`). Holds
        the case's lock (`case.lock.CaseLock`): a second writer of the case is refused (CaseBusy)."""
        with CaseLock(self.layout.root, "run"):
            return self._run(restart, on_step, stop_after, products)

    def _run(self, restart: bool, on_step, stop_after: int | None, products: Products | None) -> RunSummary:
        lay, t_start = self.layout, _time.perf_counter()
        resumed, notes = (None, []) if restart else resume_point(
            lay, self.case.mesh, self.setup.pinned, self.setup.k0 * self.setup.steps.dt, self.setup.steps.dt,
            self.restore)
        if resumed is not None and self.k >= self.n_steps:  # finished: nothing to compute, nothing written
            if not lay.targets.is_file():  # ... but for the end products, if a kill came before them
                self._write_end_products(products)
            return self._summary(resumed, t_start, 0.0, notes)
        self._start_logs(resumed)
        logs = CsvLog(lay.metrics, METRICS), CsvLog(lay.agents, AGENTS), CsvLog(lay.timing, TIMING)
        metrics, agents, timing = logs
        if resumed is None:
            metrics.write([self.metrics_row()])
            agents.write(self.agent_rows())
        worst, done = 0.0, 0
        try:
            while self.k < self.n_steps:
                secs = self.step()
                worst = max(worst, secs.total)
                row = self.metrics_row()
                metrics.write([row])
                agents.write(self.agent_rows())
                timing.write([secs])
                if self.k % self.setup.steps.write_every == 0 or self.k == self.n_steps:
                    write_time(lay.root, self.case.mesh, self.state())
                if on_step:
                    on_step(self.k, self.n_steps, row)
                done += 1
                if stop_after is not None and done >= stop_after:
                    break
        finally:
            for log in logs:
                log.close()
        self._write_end_products(products)
        return self._summary(resumed, t_start, worst, notes)

    def _start_logs(self, resumed: float | None) -> None:
        """Cut what a resume at `resumed` s goes past, or clear the last run and write the start."""
        lay = self.layout
        if resumed is not None:
            clear_after(lay.root, resumed)
            for log in lay.run_logs:
                CsvLog.truncate_after(log, resumed)
        else:
            clear_after(lay.root, 0.0)
            for log in lay.run_logs + [lay.targets]:
                log.unlink(missing_ok=True)
            self.reset()
            write_start(lay.root, self.case.mesh, self.state())  # what the run starts from (the report draws it)
        lay.post.mkdir(parents=True, exist_ok=True)
        lay.used_setup.write_text(settings_mod.dump(self.s, "# the set-up this run used\n"))

    def _write_end_products(self, products: Products | None) -> None:
        """targets.csv, and at the end of a run the products (GeoJSON tracks, m.nc, flight plans).
        The products come first: targets.csv is the mark that they are all there."""
        if self.k >= self.n_steps and products is not None:
            products(self.layout.root)
        end = self.world.end()
        if end:
            write_targets(self.layout.targets, end["xy"], end["status"], end["t_detect"], end["agent"])

    def _summary(self, resumed: float | None, t_start: float, worst: float, notes: list[str]) -> RunSummary:
        row = self.metrics_row()
        return RunSummary(time=self.t, steps=self.k, eta=row.eta, kappa=row.kappa, detected=row.detected,
                          outflow=row.outflow, resumed_from=resumed, seconds=_time.perf_counter() - t_start,
                          max_step_seconds=worst, metrics=self.layout.metrics, flights=len(self.mission.flights),
                          landed_late=self.mission.late, notes=tuple(notes))
