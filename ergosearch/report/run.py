# SPDX-License-Identifier: GPL-3.0-or-later
"""A case folder and the run written into it, read for the report (`Run`), and what the domain
figure draws at one written time (`Frame`). Nothing here decides what the run decided: the base,
the potential and the targets at the start come from the same rules (or files) the run used.
Times are in s, lengths in m, m and u in 1/m^2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ergosearch.case import settings as settings_mod
from ergosearch.case.folder import Case
from ergosearch.case.layout import CaseLayout
from ergosearch.case.output import read_csv, read_start, read_time, written_times
from ergosearch.case.rules import domain_from_settings, mission_base, takes_off_from_base
from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import COMPONENTS, CaseFileError
from ergosearch.physics.flow import cell_velocity
from ergosearch.physics.potential import Potential
from ergosearch.search.assembly import make_potential
from ergosearch.search.boxloss import honest_line, measured_line, measured_loss, shows_pos
from ergosearch.search.runsetup import D_KEY, RunSetup, Steps

__all__ = ["Run", "Frame", "Progress"]
ARROWS = 22  # flow arrows along the longer side of the domain

Progress = Callable[[str, int, "int | None"], None]  # (what, done, total)


@dataclass
class Frame:
    """Everything the domain figure draws at one written time."""

    time: float                      # s
    m: np.ndarray                    # (C,) 1/m^2 on the cells
    u: np.ndarray                    # (N,) 1/m^2 at the FEM nodes
    eta: float
    kappa: float
    agent_xy: np.ndarray             # (A,2) m, positions at `time`
    agent_theta: np.ndarray          # (A,) rad, headings (counter-clockwise from +x)
    airborne: np.ndarray             # (A,) bool
    tracks: list[np.ndarray]         # per agent (K,2) m: the current (or last) flight up to `time`
    flight: int | None               # the flight on at `time` (None: no flight column; 0: on the ground)
    targets_xy: np.ndarray | None    # (N,2) m
    targets_status: np.ndarray | None  # (N,) 0 in the water, 1 detected, 2 left the domain, 3 stranded
    arrow_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K,2) m
    arrow_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K,2) m/s
    pos: float = float("nan")        # the probability detected (POS) at `time`
    outflow: float = 0.0             # the share of the probability out through the open sea by `time`


class Run:
    """A case folder and the run written into it (read only)."""

    def __init__(self, path: str | Path):
        path = Path(path)
        if not path.is_dir():
            raise CaseFileError(f"{path}: no such case folder")
        lay = self.layout = CaseLayout(path)
        if not lay.setup.is_file():
            raise CaseFileError(f"{path}: not an ergosearch case (no {lay.setup.relative_to(path)}; make one with "
                                "`ergosearch init`)")
        metrics = lay.metrics
        if not metrics.is_file():
            raise CaseFileError(f"{path}: no run yet (no {metrics.relative_to(path)}; start one with "
                                f"`ergosearch run {path}`)")
        self.path = path
        self.case = Case(path)
        used = lay.used_setup  # the set-up the run used (with its --set and --method)
        self.settings: dict = settings_mod.load(used if used.is_file() else lay.setup)
        self.metrics = read_csv(metrics)
        if len(self.metrics.get("time", ())) == 0:
            raise CaseFileError(f"{metrics}: no rows yet (the run has not started)")
        for col in ("eta", "kappa", "detected", "outflow"):
            if col not in self.metrics:
                raise CaseFileError(f"{metrics}: no column {col!r}")
        self.timing = read_csv(lay.timing) if lay.timing.is_file() else None

    # -- what the run is -----------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.path.resolve().name

    @property
    def method(self) -> str:
        return str(self.settings["control"]["method"])

    @cached_property
    def steps(self) -> Steps:
        """The run's control steps."""
        return Steps.of(self.settings)

    @property
    def dt(self) -> float:
        """The control period, s."""
        return self.steps.dt

    @cached_property
    def D(self) -> float:
        """The D the run transported m with (m^2/s; the set-up's and the leeway's), as its state
        pinned it; for a run that wrote no start state, the run set-up's."""
        try:
            st = read_start(self.path, self.case.mesh, self.case.targets_time)
        except (CaseFileError, ValueError, KeyError, OSError):
            st = None
        pinned = st.meta.get("setup") if st is not None else None
        if isinstance(pinned, dict) and D_KEY in pinned:
            return float(pinned[D_KEY])
        return RunSetup.build(self.case, self.settings).D

    @cached_property
    def times(self) -> list[float]:
        """The written times (s), increasing: 0 (m0) and every complete time directory."""
        return [t for t, _ in written_times(self.path)]

    def select_time(self, t: float | None) -> float:
        """The written time to draw: `t` (s) if a time directory has it, else the latest one."""
        times = self.times
        if not times:
            raise CaseFileError(f"{self.path}: no time directory (not even 0/m)")
        if t is None:
            return times[-1]
        for tw in times:
            if abs(tw - t) <= 1e-9 * max(1.0, abs(t)):
                return tw
        shown = ", ".join(f"{x:g}" for x in times[:8]) + (f", ... {times[-1]:g}" if len(times) > 8 else "")
        raise CaseFileError(f"{self.path}: no time directory for --time {t:g} s (written times: {shown})")

    # -- geometry and fields -------------------------------------------------------------------
    @cached_property
    def domain(self) -> Domain:
        return domain_from_settings(self.settings, self.layout.constant)

    @cached_property
    def potential(self) -> Potential:
        """The run's HEDAC potential (the search's own rule, `search.assembly.make_potential`)."""
        return make_potential(self.case, self.settings)

    @cached_property
    def base(self) -> tuple[float, float] | None:
        """The run's base in the case frame (m): the mission's rule (mission.base or its default), or
        None where the agents start from agents.start and no base is set."""
        if not takes_off_from_base(self.settings):
            return None
        return mission_base(self.settings, self.domain)

    @cached_property
    def agents(self) -> dict[str, np.ndarray] | None:
        p = self.layout.agents
        return read_csv(p) if p.is_file() else None

    @cached_property
    def _arrow_setup(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Arrow positions (K,2), their cells (K,), flow times (S,) and cell velocities (S,C,2)."""
        mesh = self.case.mesh
        cell_xy = mesh.cell_centres[:, :2]
        x0, y0, x1, y1 = self.domain.outer.bounds
        step = max(x1 - x0, y1 - y0) / ARROWS
        gx = np.arange(x0 + step / 2, x1, step)
        gy = np.arange(y0 + step / 2, y1, step)
        xy = np.column_stack([a.ravel() for a in np.meshgrid(gx, gy)])
        xy = xy[shapely.contains_xy(self.domain.water, xy[:, 0], xy[:, 1])]
        h = float(np.sqrt(np.median(mesh.cell_areas)))
        dist, cells = cKDTree(cell_xy).query(xy)
        keep = dist <= h
        flux, _ = self.case.fluxes()
        times = self.case.flow_times()
        vel = np.stack([cell_velocity(mesh, f)[:, :2] for f in flux]) * float(self.settings["flow"]["scale"])
        return xy[keep], cells[keep], times, vel

    def flow_arrows(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Arrow positions (K,2) m and the flow velocity (K,2) m/s there at time t (s), linear in time
        between snapshots, times flow.scale (the flow the targets drift in)."""
        xy, cells, times, vel = self._arrow_setup
        if len(times) == 1 or t <= times[0]:
            u = vel[0]
        elif t >= times[-1]:
            u = vel[-1]
        else:
            k = int(np.searchsorted(times, t, side="right")) - 1
            w = (t - times[k]) / (times[k + 1] - times[k])
            u = (1 - w) * vel[k] + w * vel[k + 1]
        return xy, u[cells]

    def metric_at(self, name: str, t: float) -> float:
        """A metrics column at the row nearest time t (s)."""
        m = self.metrics
        return float(m[name][int(np.argmin(np.abs(m["time"] - t)))])

    def _agents_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray], int | None]:
        a = self.agents
        if a is None or len(a["time"]) == 0:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0, bool), [], None
        eps = 1e-9 * max(1.0, abs(t))
        flights = a.get("flight")
        xy, theta, airborne, tracks, on = [], [], [], [], []
        for i in np.unique(a["agent"]).astype(int):
            rows = np.flatnonzero((a["agent"] == i) & (a["time"] <= t + eps))
            if len(rows) == 0:
                continue
            last = rows[np.argmax(a["time"][rows])]
            xy.append((a["x"][last], a["y"][last]))
            theta.append(a["theta"][last])
            if flights is None:
                airborne.append(True)
                sel = rows
            else:
                f = int(flights[last])
                airborne.append(f > 0)
                on.append(f)
                shown = f if f > 0 else int(flights[rows].max())  # on the ground: the flight just flown
                sel = rows[flights[rows] == shown] if shown > 0 else rows[:0]
            sel = sel[np.argsort(a["time"][sel], kind="stable")]
            tracks.append(np.column_stack([a["x"][sel], a["y"][sel]]))
        flight = None if flights is None else (max(on) if on else 0)
        return (np.array(xy, dtype=float).reshape(-1, 2), np.array(theta, dtype=float), np.array(airborne, bool),
                tracks, flight)

    def _targets_at(self, t: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The targets (positions, status) at a written time; at the start, as the run wrote them
        (None for a run that wrote no start state)."""
        st = read_time(self.path, self.case.mesh, t) if t > 0 else read_start(self.path, self.case.mesh)
        if st is None:
            return None, None
        return st.arrays["xy"], st.arrays["status"]

    def frame(self, t: float) -> Frame:
        """The state at a written time t (s) (see `times`), with u solved from that time's m."""
        m = self.case.m0 if t == 0 else read_time(self.path, self.case.mesh, t).m
        u = self.potential.solve(m)
        axy, ath, air, tracks, flight = self._agents_at(t)
        txy, tst = self._targets_at(t)
        fxy, fuv = self.flow_arrows(t)
        return Frame(time=t, m=m, u=u, eta=self.metric_at("eta", t), kappa=self.metric_at("kappa", t),
                     agent_xy=axy, agent_theta=ath, airborne=air, tracks=tracks, flight=flight,
                     targets_xy=txy, targets_status=tst, arrow_xy=fxy, arrow_uv=fuv,
                     pos=self.metric_at("detected", t), outflow=self.metric_at("outflow", t))

    # -- numbers -------------------------------------------------------------------------------
    def _crew_figure(self, last: dict) -> dict:
        """POS beside eta (`search.boxloss`): the figure the crew should read ('POS' once more than
        OUTFLOW_SHOWN has left the box, else 'eta'), the share eta counts that left, the line that
        says so, and the share out through the open sea at the first take-off (None before it)."""
        m = self.metrics
        first = measured_loss(m) if "flying" in m else None
        return {"pos": last["detected"], "left_the_box": max(last["eta"] - last["detected"], 0.0),
                "crew_figure": "POS" if shows_pos(last["outflow"]) else "eta",
                "crew_line": honest_line(last["eta"], last["detected"], last["outflow"]),
                "outflow_at_first_takeoff": None if first is None else first[0],
                "first_takeoff_time": None if first is None else first[1],
                "box_loss_line": measured_line(m) if first is not None else None}

    def summary(self) -> dict:
        """The numbers of the run: the last metrics row, target counts, step times (s)."""
        m = self.metrics
        last = {k: float(v[-1]) for k, v in m.items()}
        for k in ("targets_out", "flying"):
            if k in last:
                last[k] = int(last[k])
        n = int(self.settings["targets"]["count"])
        steps = self.steps
        out = {
            "case": str(self.path), "name": self.settings["name"], "method": self.method,
            **last,
            "targets": n, "targets_detected": int(round(last["kappa"] * n)),
            "eta_minus_kappa": last["eta"] - last["kappa"],
            "duration": steps.duration, "finished": steps.finished(last["time"]),
            "dt": self.dt, "steps": int(round(last["time"] / self.dt)),
            "written_times": self.times,
            "fvm_cells": int(self.case.mesh.n_cells),
            **self._crew_figure(last),
        }
        tm = self.timing
        if tm is not None and len(tm.get("total", ())) > 0:
            total = tm["total"]
            out.update({
                "max_step_seconds": float(total.max()), "median_step_seconds": float(np.median(total)),
                "mean_step_seconds": float(total.mean()), "p95_step_seconds": float(np.percentile(total, 95)),
                "max_step_over_dt": float(total.max() / self.dt),
                "component_mean_seconds": {c: float(tm[c].mean()) for c in COMPONENTS if c in tm},
                "compute_seconds": float(total.sum()),
            })
        return out
