"""The search: Algorithm 1 of the paper, one control period at a time, on a case folder.

Each control step of dt seconds, from the state at t:
  1. the HEDAC potential u of the current m (FEM, factorised once) and its gradient at the agents;
  2. the turn rates toward grad u, approved or changed by the collision avoidance;
  3. sensing along the arcs flown during [t, t + dt]: the exact sink on m, detection draws of the targets;
  4. transport of m over dt (method 'dynamic'; 'static' keeps m where it is): by the finite-volume
     kernel (transport.scheme weno5 or linear), or, with transport.scheme particles, m is held as
     weighted particles (particles.py) that are sensed at their own positions in step 3 and moved
     along the flow here, and the cell field is theirs;
  5. the targets drift in the (true) flow, with their Brownian error; the agents fly their arcs.
The state is written into the case as it goes (see output.py) and a run resumes from the latest
complete time directory with the same result as an uninterrupted run.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from . import settings as settings_mod
from .agents import advance, heading_rate, wrap
from .avoidance import Avoidance
from .case import Case, areas_in_metres, domain_from_settings, run_diffusion
from .exports import write_m_netcdf, write_trajectories_geojson
from .mission import flights, resolve_base, return_time
from .output import (AGENTS, METRICS, TIMING, CsvLog, TimeState, clear_after, latest_time, read_time, write_targets,
                     write_time)
from .potential import Potential
from .sensing import Sensing, apply_sink, point_exposure
from .targets import FlowSampler, Targets
from .particles import Particles
from .transport import MassBudget, Transport

__all__ = ["Search", "RunSummary", "effective_settings"]

POST = "postProcessing"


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


def effective_settings(case: Case, method: str | None, overrides: list[str]) -> dict:
    """The case's set-up with --method and --set applied, validated."""
    s = case.settings  # validates the file itself first (a clear message naming it)
    if not overrides and method is None:
        return s
    path = case.path / "constant" / "search.yaml"
    raw = settings_mod.apply_overrides(yaml.safe_load(path.read_text()) or {}, overrides, "--set")
    if method is not None:
        raw.setdefault("control", {})["method"] = method
    return settings_mod.validate(raw, f"{path} with --set/--method")


class Search:
    """A search on a case, set up once (meshes, factorisations, stencils, indices), then stepped."""

    def __init__(self, case: Case, s: dict):
        self.case = case
        self.s = s
        mesh = self.mesh = case.mesh
        self.areas = mesh.cell_areas
        cell_xy = mesh.cell_centres[:, :2]
        ctl, ag = s["control"], s["agents"]
        self.dt = float(ctl["dt"])
        self.n_steps = int(round(float(ctl["duration"]) / self.dt))
        self.write_every = max(1, int(round(float(ctl["write_interval"]) / self.dt)))
        self.dynamic = ctl["method"] == "dynamic"
        self.domain = domain_from_settings(s, case.path / "constant")
        flux, _ = case.fluxes()
        times = case.flow_times()
        scale = float(s["flow"]["scale"])
        # DT of the case (constant/transportProperties), unless this run's --set changes the set-up's D
        self.D = run_diffusion(case.settings, case.D, s)
        run_flux = flux if scale == 1.0 else flux * scale  # no copy of the flux history unless scaled
        lagrangian = self.dynamic and s["transport"]["scheme"] == "particles"
        self.transport = Transport(mesh, run_flux, times, self.D, s["transport"]["substeps"],
                                   scheme=s["transport"]["scheme"]) if self.dynamic and not lagrangian else None
        del run_flux
        self.potential = Potential(case.fem, float(ctl["alpha"]), cell_xy, self.areas, ctl["projection"])
        self.sensor = dict(ag["sensor"])
        self.sensing = Sensing(cell_xy, self.sensor)
        self.sampler = FlowSampler(mesh, flux, times, scale=scale)
        self.particles = Particles(mesh, self.sampler, self.D, int(s["transport"]["particles_per_cell"]),
                                   open_sea=not self.domain.outer_is_wall) if lagrangian else None
        self.v = float(ag["speed"])
        self.omega_max = self.v / float(ag["min_turn_radius"])
        self.avoid = Avoidance(self.domain.water, float(ag["min_turn_radius"]), float(ag["clearance"]), self.v, self.dt)
        self.sigma = float(s["targets"]["sigma"])
        self.n_targets = int(s["targets"]["count"])
        # the mission: flights, base, landing zone
        self.n_agents = int(ag["count"])
        self.flights = flights(s["mission"], float(ctl["duration"]))
        self._landing = {f.number: f.landing for f in self.flights}  # flight number -> landing time (s)
        self._mission_step: int | None = None  # the step whose landings and take-offs are done
        self.return_to_base = bool(s["mission"]["return_to_base"])
        self.r_min = float(ag["min_turn_radius"])
        lonlat = s["domain"]["kind"] == "geojson"
        tol = 2 * self.r_min + float(ag["clearance"])
        base = resolve_base(s["mission"]["base"], self.domain, lonlat, tol)
        if base is None:
            x0, y0, x1, y1 = self.domain.water.bounds
            base = (0.5 * (x0 + x1), y0 + 0.1 * (y1 - y0))
        self.base = base
        self.fixed_start = ag["start"] is not None
        if not self.fixed_start:
            try:
                px, py, _ = self.avoid.launch_states(base, 1)
            except ValueError as exc:
                raise ValueError(f"mission.base: {exc}") from None
            # landing zone: where the nearest launch place is, plus a turn
            self.land_radius = float(np.hypot(px[0] - base[0], py[0] - base[1])) + 2 * self.r_min
        else:
            self.land_radius = 2 * self.r_min

    # -- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """The state at the start: m0, the targets drawn, the agents of a flight starting then launched."""
        s = self.s
        # m0 and the targets hold at the loss (t = 0), or, for OpenDrift particles, at the time they
        # are taken from the file (their drift before it is the file's): the run starts there
        self.k = int(round(self.case.targets_time / self.dt))
        self.t = self.k * self.dt
        self.m = self.case.m0.copy()
        self.budget = MassBudget(initial=float(np.dot(self.m, self.areas)))
        self.rng = np.random.default_rng(int(s["targets"]["seed"]))
        # the particles' Brownian steps draw from their own stream: the targets' draws stay those of
        # the grid schemes' runs
        self.prng = np.random.default_rng([int(s["targets"]["seed"]), 1])
        if self.particles is not None:
            self.particles.seed(self.m)
            self.m = self.particles.field()
        outer = None if self.domain.outer_is_wall else self.domain.outer
        if s["targets"]["source"] == "opendrift":
            xy = self.case.target_positions(self.n_targets, self.rng)
            self.targets = Targets.at(xy, self.domain.water, outer=outer)
        else:
            areas = areas_in_metres(s, self.domain.projection)
            self.targets = Targets.draw(areas, self.n_targets, self.domain.water, self.rng, outer=outer)
        n = self.n_agents
        self.x, self.y, self.theta = np.full(n, self.base[0]), np.full(n, self.base[1]), np.zeros(n)
        self.omega = np.zeros(n)
        self.flight = np.zeros(n, dtype=int)  # flight number while airborne, 0 on the ground
        self.launched = np.zeros(n, dtype=int)  # last flight each agent took off for
        self.homing = np.zeros(n, dtype=bool)
        self.late = 0
        self.avoid.start(np.zeros(0), np.zeros(0), np.zeros(0))
        self._mission_step = None
        self._mission()

    @property
    def air(self) -> np.ndarray:
        """Indices of the agents in the air (ascending: the avoidance's order)."""
        return np.flatnonzero(self.flight > 0)

    def _flight_at(self, t: float):
        for f in self.flights:
            if f.takeoff - 1e-9 <= t < f.landing - 1e-9:
                return f
        return None

    def _mission(self) -> None:
        """Landings and take-offs at self.t (once per time)."""
        if self._mission_step == self.k:
            return
        self._mission_step = self.k
        t, air = self.t, self.air
        if len(air):
            due = np.array([t >= self._landing[self.flight[i]] - 1e-9 for i in air])
            home = np.hypot(self.x[air] - self.base[0], self.y[air] - self.base[1]) <= self.land_radius
            landed = (self.homing[air] & home) | due
            self.late += int(np.sum(due & self.return_to_base & ~home))
            if landed.any():
                self.avoid.keep(~landed)
                self.flight[air[landed]] = 0
                self.homing[air[landed]] = False
        fl = self._flight_at(t)
        if fl is None:
            return
        wait = np.flatnonzero((self.launched < fl.number) & (self.flight == 0))
        if len(wait) == 0:
            return
        if self.fixed_start:
            st = np.asarray(self.s["agents"]["start"], dtype=float)
            if len(self.air) == 0 and len(wait) == self.n_agents:
                self.x, self.y, self.theta = st[:, 0].copy(), st[:, 1].copy(), np.radians(st[:, 2])
                self.avoid.start(self.x, self.y, self.theta)
                self.flight[:] = fl.number
                self.launched[:] = fl.number
            return
        px, py, pth = self.avoid.free_places(self.base, 1)
        if len(px) == 0:
            return  # the launch places are taken: the next agent waits a step
        i = int(wait[0])
        self.x[i], self.y[i], self.theta[i], self.omega[i] = px[0], py[0], pth[0], 0.0
        self.avoid.add(px[0], py[0], pth[0])
        self.flight[i] = self.launched[i] = fl.number

    def _state(self) -> TimeState:
        tg = self.targets
        meta = {"agents": {"x": self.x.tolist(), "y": self.y.tolist(), "theta": self.theta.tolist(),
                           "omega": self.omega.tolist()},
                "circles": {"centres": self.avoid.centres.tolist(), "sides": self.avoid.sides.tolist()},
                "mission": {"flight": self.flight.tolist(), "launched": self.launched.tolist(),
                            "homing": self.homing.tolist(), "late": self.late},
                "budget": {"initial": self.budget.initial, "detected": self.budget.detected,
                           "outflow": self.budget.outflow, "remaining": self.budget.remaining},
                "rng": self.rng.bit_generator.state, "prng": self.prng.bit_generator.state,
                "method": self.s["control"]["method"]}
        arrays = {"xy": tg.xy, "status": tg.status, "t_detect": tg.t_detect, "agent": tg.agent}
        if self.particles is not None:
            p = self.particles
            arrays.update({"particle_xy": p.xy, "particle_w": p.w, "particle_alive": p.alive})
        return TimeState(time=self.t, step=self.k, m=self.m, meta=meta, arrays=arrays)

    def _restore(self, st: TimeState) -> None:
        self.t, self.k, self.m = st.time, st.step, st.m.copy()
        a = st.meta["agents"]
        self.x, self.y, self.theta, self.omega = (np.array(a[k], dtype=float) for k in ("x", "y", "theta", "omega"))
        b = st.meta["budget"]
        self.budget = MassBudget(initial=b["initial"], detected=b["detected"], outflow=b["outflow"],
                                 remaining=b["remaining"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = st.meta["rng"]
        self.prng = np.random.default_rng()
        if "prng" in st.meta:
            self.prng.bit_generator.state = st.meta["prng"]
        z = st.arrays
        if self.particles is not None:
            if "particle_xy" not in z:
                raise ValueError(f"time {st.time:g}: the state has no particles (written by a grid scheme's run): "
                                 "run with --restart")
            self.particles.restore(z["particle_xy"], z["particle_w"], z["particle_alive"])
        outer = None if self.domain.outer_is_wall else self.domain.outer
        self.targets = Targets(z["xy"].copy(), z["status"].copy(), z["t_detect"].copy(), z["agent"].copy(),
                               self.domain.water, outer)
        ms = st.meta["mission"]
        self.flight = np.array(ms["flight"], dtype=int)
        self.launched = np.array(ms["launched"], dtype=int)
        self.homing = np.array(ms["homing"], dtype=bool)
        self.late = int(ms["late"])
        self._mission_step = None
        c = st.meta["circles"]
        self.avoid.restore(np.array(c["centres"], dtype=float).reshape(-1, 2), np.array(c["sides"], dtype=float))

    # -- one control step -----------------------------------------------------------------------
    def step(self) -> list[float]:
        """Advance the search by one control period; returns the seconds per component."""
        dt, t = self.dt, self.t
        c0 = _time.perf_counter()
        air = self.air
        x, y, th = self.x[air], self.y[air], self.theta[air]
        detected = 0.0
        if len(air):
            u = self.potential.solve(self.m)
            g = self.potential.gradient(u, np.column_stack([x, y]))
            if self.return_to_base:
                self._turn_for_home(air)
                h = self.homing[air]
                g[h, 0], g[h, 1] = self.base[0] - x[h], self.base[1] - y[h]
        c1 = _time.perf_counter()
        if len(air):
            want = heading_rate(th, g[:, 0], g[:, 1], self.omega_max, dt)
            if self.return_to_base:
                # homing: keep turning the way the agent already turns until it faces home (no dithering
                # between left and right when the avoidance bends the shorter turn away)
                err = np.abs(wrap(np.arctan2(g[:, 1], g[:, 0]) - th))
                prev = self.omega[air]
                keep = self.homing[air] & (err > 0.5 * np.pi) & (prev != 0)
                want[keep] = np.sign(prev[keep]) * self.omega_max
            self.omega[air] = self.avoid.choose(x, y, th, want)
        c2 = _time.perf_counter()
        if len(air):
            w = self.omega[air]
            v = np.full(len(air), self.v)
            if self.particles is not None:
                detected = self.particles.sense(self.sensor, x, y, th, w, v, dt)
            else:
                idx, val = self.sensing.exposure(x, y, th, w, v, dt)
                removed = apply_sink(self.m, idx, val)
                detected = float(np.dot(removed, self.areas[idx]))
            exposure = np.zeros((self.n_agents, len(self.targets)))
            exposure[air] = point_exposure(self.sensor, self.targets.xy, x, y, th, w, v, dt)
            self.targets.detect(exposure, self.rng, t + dt)
        c3 = _time.perf_counter()
        outflow = 0.0
        if self.transport is not None:
            self.m, outflow = self.transport.step(self.m, t, dt)
        elif self.particles is not None:
            outflow = self.particles.advect(t, dt, self.prng)
            self.m = self.particles.field()
        c4 = _time.perf_counter()
        self.targets.advect(self.sampler, t, dt, self.rng, self.sigma)
        if len(air):
            self.x[air], self.y[air], self.theta[air] = advance(x, y, th, self.omega[air], self.v, dt)
        c5 = _time.perf_counter()
        remaining = self.particles.mass() if self.particles is not None else float(np.dot(self.m, self.areas))
        self.budget.add(detected=detected, outflow=outflow, remaining=remaining)
        self.k += 1
        self.t = self.k * dt
        if self.k < self.n_steps:
            self._mission()  # landings and take-offs at the new time: its rows show them (none at the end)
        return [c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4, c5 - c0]

    def _turn_for_home(self, air: np.ndarray) -> None:
        """return_to_base: the agents whose time left is what the way home needs turn for home."""
        left = np.array([self._landing[self.flight[i]] for i in air]) - self.t - self.dt
        need = return_time(self.x[air], self.y[air], self.base, self.land_radius, self.v, self.r_min)
        self.homing[air] |= left <= need

    def metrics_row(self) -> list:
        b, tg = self.budget, self.targets
        kappa = tg.n_detected / max(1, len(tg))
        return [self.t, b.eta, kappa, b.success, b.outflow / b.initial, b.remaining / b.initial, tg.n_left,
                int(np.count_nonzero(self.flight))]

    # -- the whole run --------------------------------------------------------------------------
    def run(self, restart: bool = False, on_step: Callable[[int, int, list], None] | None = None,
            stop_after: int | None = None) -> RunSummary:
        """Run (or resume) to the end; `on_step(k, n, metrics_row)` is called after every step.
        `stop_after` ends the run after that many steps (tests of resuming)."""
        path = self.case.path
        post = path / POST
        t_start = _time.perf_counter()
        resumed = None if restart else latest_time(path)
        if resumed is not None:
            self._restore(read_time(path, self.mesh, resumed))
            clear_after(path, resumed)
            for name in ("metrics.csv", "agents.csv", "timing.csv"):
                CsvLog.truncate_after(post / name, resumed)
        else:
            clear_after(path, 0.0)
            for name in ("metrics.csv", "agents.csv", "timing.csv", "targets.csv"):
                (post / name).unlink(missing_ok=True)
            self.reset()
        post.mkdir(parents=True, exist_ok=True)
        (post / "search.yaml").write_text(settings_mod.dump(self.s, "# the set-up this run used\n"))
        metrics, agents, timing = CsvLog(post / "metrics.csv", METRICS), CsvLog(post / "agents.csv", AGENTS), \
            CsvLog(post / "timing.csv", TIMING)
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
        tg = self.targets
        write_targets(post / "targets.csv", tg.xy, tg.status, tg.t_detect, tg.agent)
        if self.k >= self.n_steps and self.s["domain"]["kind"] == "geojson":
            write_trajectories_geojson(path)  # real data out: GIS and SAR tools open these
            write_m_netcdf(path)
        row = self.metrics_row()
        return RunSummary(time=self.t, steps=self.k, eta=row[1], kappa=row[2], detected=row[3], outflow=row[4],
                          resumed_from=resumed, seconds=_time.perf_counter() - t_start, max_step_seconds=worst,
                          metrics=post / "metrics.csv", flights=len(self.flights), landed_late=self.late)

    def _agent_rows(self) -> list[list]:
        return [[self.t, i, self.x[i], self.y[i], self.theta[i], self.omega[i], self.flight[i]] for i in self.air]
