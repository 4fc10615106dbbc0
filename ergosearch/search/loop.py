"""The search: Algorithm 1 of the paper, one control period at a time, on a case folder.

Each control step of dt seconds, from the state at t:
  1. the HEDAC potential u of the current m (FEM, factorised once) and its gradient at the agents;
  2. the turn rates toward grad u, approved or changed by the collision avoidance;
  3. sensing along the arcs flown during [t, t + dt]: the exact sink on m, detection draws of the targets;
  4. transport of m over dt (method 'dynamic'; 'static' keeps m where it is): m is a
     `physics.probability.ProbabilityField`, cell values moved by the finite-volume kernel
     (transport.scheme weno5 or linear) or weighted particles (transport.scheme particles) that are
     sensed at their own positions in step 3 and moved along the flow here;
  5. the targets drift in the (true) flow, with their Brownian error; the agents fly their arcs.
The mission (`search.mission.Mission`) says who is in the air. The state is written into the
case as it goes (see `case.output`) and a run resumes from the latest
complete time directory with the same result as an uninterrupted run.
"""

from __future__ import annotations

import time as _time
import zipfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

from ergosearch.case import settings as settings_mod
from ergosearch.case.drift import ASHORE, OUTSIDE
from ergosearch.case.exports import write_m_netcdf, write_trajectories_geojson
from ergosearch.case.foamfiles import check_control_dict
from ergosearch.case.folder import Case
from ergosearch.case.lock import CaseLock
from ergosearch.case.plans import write_flight_plans
from ergosearch.case.layout import time_name
from ergosearch.case.output import (AGENTS, METRICS, TIMING, CsvLog, TimeState, clear_after, covered_until, read_time,
                                    write_start, write_targets, write_time, written_times)
from ergosearch.case.settings import SettingsError
from ergosearch.io.foamio import CaseFileError
from ergosearch.case.rules import domain_from_settings, run_diffusion
from ergosearch.physics.budget import MassBudget
from ergosearch.physics.probability import GridField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.sensing import point_exposure
from ergosearch.search.agents import Swarm, advance, heading_rate, wrap
from ergosearch.search.avoidance import Avoidance
from ergosearch.search.mission import Mission
from ergosearch.physics.leeway import LeewayEnsemble
from ergosearch.search.drift import coefficients_born, drift_of_run, file_coefficients
from ergosearch.search.setup import (effective_settings, initial_targets, make_field, make_potential, pin_changes,
                                     pinned_setup, sensor_of, target_origin)
from ergosearch.search.targets import Targets

__all__ = ["Search", "RunSummary", "effective_settings"]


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
    """A search on a case, set up once (meshes, factorisations, stencils, indices), then stepped."""

    def __init__(self, case: Case, s: dict):
        self.case = case
        self.layout = case.layout
        self.s = s
        check_control_dict(case.path, case.settings, case.layout.setup)  # one source of truth for the times
        mesh = self.mesh = case.mesh
        self.areas = mesh.cell_areas
        ctl, ag = s["control"], s["agents"]
        self.dt = float(ctl["dt"])
        self.n_steps = int(round(float(ctl["duration"]) / self.dt))
        self.write_every = max(1, int(round(float(ctl["write_interval"]) / self.dt)))
        self.domain = domain_from_settings(s, case.layout.constant)
        # the current (x flow.scale), and with a Leeway object the mean leeway in the wind
        # an OpenDrift Leeway file's particles bring their own coefficients (checked against leeway.object)
        self.file_leeway = file_coefficients(case, s)
        self.drift = drift_of_run(case, s, case.targets_time, born=coefficients_born(case, s, self.file_leeway))
        # DT of the case (constant/transportProperties), unless this run's --set changes the set-up's D;
        # plus the spread of the leeway coefficients
        self.D_setup = run_diffusion(case.settings, case.D, s)
        self.D = self.D_setup + self.drift.D
        self.sampler = FlowSampler(case.mesh, self.drift.flux, self.drift.times)
        self.m_field = make_field(case, s, self.drift.flux, self.drift.times, self.sampler, self.D,
                                  open_sea=not self.domain.outer_is_wall, divergent=self.drift.obj is not None)
        if isinstance(self.m_field, GridField) and self.m_field.transport is not None:
            self.m_field.transport.check_period(self.dt)  # a hopeless D or flow: refused before anything is written
        self.potential = make_potential(case, s)
        self.sensor = sensor_of(s)
        self.v = float(ag["speed"])
        self.omega_max = self.v / float(ag["min_turn_radius"])
        self.avoid = Avoidance(self.domain.water, float(ag["min_turn_radius"]), float(ag["clearance"]), self.v, self.dt)
        self.sigma = float(s["targets"]["sigma"])
        self.n_agents = int(ag["count"])
        self.mission = Mission(s, self.domain, self.avoid)
        self.targets_from, self.targets_note = target_origin(case, s, self.domain)

    @property
    def m(self) -> np.ndarray:
        """m on the cells now (C,) 1/m^2."""
        return self.m_field.field()

    # -- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """The state at the start: m0, the targets drawn, the agents of a flight starting then launched."""
        s = self.s
        # m0 and the targets hold at the loss (t = 0), or, for OpenDrift particles, at the time they
        # are taken from the file (their drift before it is the file's): the run starts there
        self.k = int(round(self.case.targets_time / self.dt))
        self.t = self.k * self.dt
        self.m_field.start(self.case.m0)
        self.budget = self._start_budget()
        self.rng = np.random.default_rng(int(s["targets"]["seed"]))
        # the particles' Brownian steps draw from their own stream: the targets' draws stay those of
        # the grid schemes' runs
        self.prng = np.random.default_rng([int(s["targets"]["seed"]), 1])
        self.lrng = np.random.default_rng([int(s["targets"]["seed"]), 2])  # the leeway's: coefficients, jibes
        self.targets, picked = initial_targets(self.case, s, self.domain, self.rng, self.targets_from)
        self.leeway = self.drift.ensemble(len(self.targets), self.lrng, self.file_leeway, picked)
        self.swarm = Swarm.at(self.n_agents, self.mission.base)
        self.avoid.start(np.zeros(0), np.zeros(0), np.zeros(0))
        self.mission.reset()
        self.mission.update(self.k, self.t, self.swarm)

    def _start_budget(self) -> MassBudget:
        """The budget at the start: m0's integral in the domain; with OpenDrift particles also their
        share outside the domain (outflow) and ashore (stranded), lost before the search began."""
        mass = float(np.dot(self.case.m0, self.areas))
        if self.targets_from != "opendrift":
            return MassBudget(initial=mass)
        d = self.case.drift[0]
        out, ashore = d.share(OUTSIDE), d.share(ASHORE)
        # m0 is the density of the water's share (mass = share(IN_WATER) up to round-off)
        return MassBudget(initial=mass + out + ashore, outflow=out, stranded=ashore, remaining=mass,
                          before=out + ashore)

    def _state(self) -> TimeState:
        tg = self.targets
        meta = {"agents": self.swarm.state(),
                "circles": {"centres": self.avoid.centres.tolist(), "sides": self.avoid.sides.tolist()},
                "mission": self.mission.state(),
                "budget": self.budget.state(),
                "rng": self.rng.bit_generator.state, "prng": self.prng.bit_generator.state,
                "lrng": self.lrng.bit_generator.state,
                "method": self.s["control"]["method"], "setup": self.pinned, "n_targets": len(tg)}
        arrays = {"xy": tg.xy, "status": tg.status, "t_detect": tg.t_detect, "agent": tg.agent,
                  **(self.leeway.state() if self.leeway is not None else {}),
                  **self.m_field.state()}
        return TimeState(time=self.t, step=self.k, m=self.m, meta=meta, arrays=arrays)

    def _restore(self, st: TimeState) -> None:
        self.t, self.k = st.time, st.step
        self.swarm = Swarm.from_state(st.meta["agents"])
        self.budget = MassBudget.from_state(st.meta["budget"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = st.meta["rng"]
        self.prng = np.random.default_rng()
        if "prng" in st.meta:
            self.prng.bit_generator.state = st.meta["prng"]
        self.lrng = np.random.default_rng()
        if "lrng" in st.meta:
            self.lrng.bit_generator.state = st.meta["lrng"]
        z = st.arrays
        self.leeway = None
        if self.drift.obj is not None:
            if "lw_side" not in z:
                raise ValueError(f"time {st.time:g}: no leeway coefficients in the state (written without leeway.object)")
            self.leeway = LeewayEnsemble.from_state(self.drift.obj, z, self.drift.jibe_probability)
        sizes = {k: len(z[k]) for k in ("xy", "status", "t_detect", "agent")}
        n = st.meta.get("n_targets", sizes["xy"])
        if set(sizes.values()) != {n}:
            raise ValueError(f"the targets' arrays hold {sizes} entries, the run has {n} targets")
        try:
            self.m_field.restore(st.m, z)
        except ValueError as exc:
            raise ValueError(f"time {st.time:g}: {exc}") from None
        outer = None if self.domain.outer_is_wall else self.domain.outer
        self.targets = Targets(z["xy"].copy(), z["status"].copy(), z["t_detect"].copy(), z["agent"].copy(),
                               self.domain.water, outer)
        self.mission.restore(st.meta["mission"])
        c = st.meta["circles"]
        self.avoid.restore(np.array(c["centres"], dtype=float).reshape(-1, 2), np.array(c["sides"], dtype=float))

    @cached_property
    def pinned(self) -> dict:
        """The set-up this run's numbers depend on (`setup.pinned_setup`), kept in every state."""
        return pinned_setup(self.s, self.D, self.case.inputs_digest(self.s))

    def _resume_point(self) -> tuple[float | None, list[str]]:
        """Restore the latest written state that reads back whole, with every metrics row before it,
        and return its time (None: nothing to resume) and notes on the times passed over. A state
        of another set-up is refused (SettingsError); so is a case whose metrics cover no state."""
        path, notes = self.layout.root, []
        times = [t for t, _ in written_times(path) if t > 0]
        if not times:
            return None, notes
        k0 = int(round(self.case.targets_time / self.dt))
        cover = covered_until(self.layout.metrics, k0 * self.dt, self.dt)
        for t in reversed(times):
            where = f"{path / time_name(t)}"
            try:
                st = read_time(path, self.mesh, t)
                started = st.meta.get("setup")
            except (CaseFileError, ValueError, KeyError, TypeError, OSError, EOFError, zipfile.BadZipFile) as exc:
                notes.append(f"{where}: passed over, its state cannot be read ({exc})")
                continue
            if isinstance(started, dict):
                diff = pin_changes(started, self.pinned)
                if diff:
                    raise SettingsError(f"{path}: this run started with another set-up than the one it is resumed "
                                        f"with ({'; '.join(diff[:3])}{'; ...' if len(diff) > 3 else ''}). A resumed "
                                        "run keeps its set-up: use --restart to start again with the new one")
            if cover is None or t > cover + 1e-9:
                notes.append(f"{where}: passed over, {self.layout.metrics} has the run's rows only up to "
                             f"{'no time' if cover is None else f't = {cover:g} s'}")
                continue
            try:
                self._restore(st)
            except (ValueError, KeyError, TypeError, IndexError) as exc:
                notes.append(f"{where}: passed over, its state does not fit this case ({exc})")
                continue
            return t, notes
        raise CaseFileError(f"{path}: no written time can be resumed from ({'; '.join(notes[:3])}); use --restart")

    # -- one control step -----------------------------------------------------------------------
    def step(self) -> list[float]:
        """Advance the search by one control period; returns the seconds per component."""
        dt, t, sw, ms = self.dt, self.t, self.swarm, self.mission
        c0 = _time.perf_counter()
        air = ms.air
        x, y, th = sw.x[air], sw.y[air], sw.theta[air]
        detected = 0.0
        if len(air):
            u = self.potential.solve(self.m)
            g = self.potential.gradient(u, np.column_stack([x, y]))
            if ms.return_to_base:
                h = ms.turn_for_home(air, sw, t)
                g[h, 0], g[h, 1] = ms.base[0] - x[h], ms.base[1] - y[h]
        c1 = _time.perf_counter()
        if len(air):
            want = heading_rate(th, g[:, 0], g[:, 1], self.omega_max, dt)
            if ms.return_to_base:
                # homing: keep turning the way the agent already turns until it faces home (no dithering
                # between left and right when the avoidance bends the shorter turn away)
                err = np.abs(wrap(np.arctan2(g[:, 1], g[:, 0]) - th))
                prev = sw.omega[air]
                keep = ms.homing[air] & (err > 0.5 * np.pi) & (prev != 0)
                want[keep] = np.sign(prev[keep]) * self.omega_max
            sw.omega[air] = self.avoid.choose(x, y, th, want)
        c2 = _time.perf_counter()
        if len(air):
            w = sw.omega[air]
            v = np.full(len(air), self.v)
            detected = self.m_field.sense(x, y, th, w, v, dt)
            exposure = np.zeros((self.n_agents, len(self.targets)))
            exposure[air] = point_exposure(self.sensor, self.targets.xy, x, y, th, w, v, dt)
            self.targets.detect(exposure, self.rng, t + dt)
        c3 = _time.perf_counter()
        outflow = self.m_field.advance(t, dt, self.prng)
        c4 = _time.perf_counter()
        if self.leeway is None:
            self.targets.advect(self.sampler, t, dt, self.rng, self.sigma)
        else:
            self.targets.advect(self.sampler, t, dt, self.rng, self.sigma,
                                drift=lambda idx, xy, tt: self.drift.deviation(self.leeway, idx, xy, tt))
            self.leeway.jibe(dt, self.lrng)
        if len(air):
            sw.x[air], sw.y[air], sw.theta[air] = advance(x, y, th, sw.omega[air], self.v, dt)
        c5 = _time.perf_counter()
        self.budget.add(detected=detected, outflow=outflow, remaining=self.m_field.mass())
        self.k += 1
        self.t = self.k * dt
        if self.k < self.n_steps:
            ms.update(self.k, self.t, sw)  # landings and take-offs at the new time: its rows show them (none at the end)
        return [c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4, c5 - c0]

    def metrics_row(self) -> list:
        b, tg = self.budget, self.targets
        kappa = tg.n_detected / max(1, len(tg))
        return [self.t, b.eta, kappa, b.success, b.outflow / b.initial, b.stranded / b.initial, b.remaining / b.initial,
                tg.n_left, int(np.count_nonzero(self.mission.flight))]

    # -- the whole run --------------------------------------------------------------------------
    def run(self, restart: bool = False, on_step: Callable[[int, int, list], None] | None = None,
            stop_after: int | None = None) -> RunSummary:
        """Run (or resume) to the end; `on_step(k, n, metrics_row)` is called after every step.
        `stop_after` ends the run after that many steps (tests of resuming). Holds the case's lock
        (`case.lock.CaseLock`): a second writer of the case is refused (CaseBusy)."""
        with CaseLock(self.layout.root, "run"):
            return self._run(restart, on_step, stop_after)

    def _run(self, restart: bool, on_step: Callable[[int, int, list], None] | None,
             stop_after: int | None) -> RunSummary:
        lay = self.layout
        path = lay.root
        t_start = _time.perf_counter()
        resumed, notes = (None, []) if restart else self._resume_point()
        if resumed is not None and self.k >= self.n_steps:  # finished: nothing to compute, nothing written
            if not lay.targets.is_file():  # ... but for the end products, if a kill came before them
                self._write_end_products()
            return self._summary(resumed, t_start, 0.0, notes)
        if resumed is not None:
            clear_after(path, resumed)
            for log in lay.run_logs:
                CsvLog.truncate_after(log, resumed)
        else:
            clear_after(path, 0.0)
            for log in lay.run_logs + [lay.targets]:
                log.unlink(missing_ok=True)
            self.reset()
            write_start(path, self.mesh, self._state())  # what the run starts from (the report draws it)
        lay.post.mkdir(parents=True, exist_ok=True)
        lay.used_setup.write_text(settings_mod.dump(self.s, "# the set-up this run used\n"))
        metrics, agents, timing = CsvLog(lay.metrics, METRICS), CsvLog(lay.agents, AGENTS), CsvLog(lay.timing, TIMING)
        if resumed is None:
            metrics.write([self.metrics_row()])
            agents.write(self._agent_rows())
        worst = 0.0
        done = 0
        try:
            while self.k < self.n_steps:
                secs = self.step()
                worst = max(worst, secs[-1])
                row = self.metrics_row()
                metrics.write([row])
                agents.write(self._agent_rows())
                timing.write([[self.t, *secs]])
                if self.k % self.write_every == 0 or self.k == self.n_steps:
                    write_time(path, self.mesh, self._state())
                if on_step:
                    on_step(self.k, self.n_steps, row)
                done += 1
                if stop_after is not None and done >= stop_after:
                    break
        finally:
            metrics.close()
            agents.close()
            timing.close()
        self._write_end_products()
        return self._summary(resumed, t_start, worst, notes)

    def _write_end_products(self) -> None:
        """targets.csv, and at the end of a run on Earth the GeoJSON tracks, m.nc and the flight plans.
        The exports come first: targets.csv is the mark that they are all there."""
        lay, tg = self.layout, self.targets
        if self.k >= self.n_steps and self.s["domain"]["kind"] == "geojson":
            write_trajectories_geojson(lay.root)  # real data out: GIS and SAR tools open these
            write_m_netcdf(lay.root)
            write_flight_plans(lay.root)          # and what an autopilot or Google Earth loads
        write_targets(lay.targets, tg.xy, tg.status, tg.t_detect, tg.agent)

    def _summary(self, resumed: float | None, t_start: float, worst: float, notes: list[str]) -> RunSummary:
        row = self.metrics_row()
        return RunSummary(time=self.t, steps=self.k, eta=row[1], kappa=row[2], detected=row[3], outflow=row[4],
                          resumed_from=resumed, seconds=_time.perf_counter() - t_start, max_step_seconds=worst,
                          metrics=self.layout.metrics, flights=len(self.mission.flights),
                          landed_late=self.mission.late, notes=tuple(notes))

    def _agent_rows(self) -> list[list]:
        sw, fl = self.swarm, self.mission.flight
        return [[self.t, i, sw.x[i], sw.y[i], sw.theta[i], sw.omega[i], fl[i]] for i in self.mission.air]
