# SPDX-License-Identifier: GPL-3.0-or-later
"""`ergosearch report`: the figures, numbers and ParaView files of a finished (or running) case.

For one case it writes into ``CASE/report/``:

- ``domain_<t>.png``: the domain at time t (default: the latest written time): the HEDAC
  potential u of that time's m as a filled contour, coast and obstacles, flow arrows, the
  agents' trajectories of the current flight with their positions and headings, the targets
  (detected and not) and the base;
- ``eta_kappa.png``: eta and kappa over time, with the detected probability and the outflow;
- ``timing.png``: the computation time per control step, stacked by component, with dt;
- ``m_<t>.vtu`` (m as cell data on the finite-volume cells) and ``u_<t>.vtu`` (u and the nodal
  m as point data on the FEM triangles), for ParaView (meshio);
- ``report.json``: the numbers (final eta, kappa, detected, outflow, step times, ...);
- with ``animate``: ``search.gif`` (and ``search.mp4`` where ``ffmpeg`` is on PATH), the domain
  figure over every written time.

For several cases, `overlay` draws eta and kappa of all of them in one figure.
Times are in s, lengths in m, m and u in 1/m^2.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Callable

import meshio
import numpy as np
import shapely
from scipy.spatial import cKDTree

from . import settings as settings_mod
from .case import SETUP_FILE, Case, areas_in_metres, domain_from_settings, time_name
from .flow import cell_velocity
from .foamio import CaseFileError
from .geometry import Domain
from .output import read_csv, read_time, written_times
from .potential import Potential
from .targets import Targets

__all__ = ["Run", "Frame", "read_csv", "make_report", "overlay", "write_vtk", "COMPONENTS", "REPORT_DIR"]

POST = "postProcessing"
REPORT_DIR = "report"
COMPONENTS = ["potential", "avoidance", "sensing", "transport", "targets"]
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
    targets_status: np.ndarray | None  # (N,) 0 in the water, 1 detected, 2 left the domain
    arrow_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K,2) m
    arrow_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K,2) m/s


class Run:
    """A case folder and the run written into it (read only)."""

    def __init__(self, path: str | Path):
        path = Path(path)
        if not path.is_dir():
            raise CaseFileError(f"{path}: no such case folder")
        if not (path / SETUP_FILE).is_file():
            raise CaseFileError(f"{path}: not an ergosearch case (no {SETUP_FILE}; make one with `ergosearch init`)")
        metrics = path / POST / "metrics.csv"
        if not metrics.is_file():
            raise CaseFileError(f"{path}: no run yet (no {POST}/metrics.csv; start one with `ergosearch run {path}`)")
        self.path = path
        self.case = Case(path)
        used = path / POST / "search.yaml"  # the set-up the run used (with its --set and --method)
        self.settings: dict = settings_mod.load(used if used.is_file() else path / SETUP_FILE)
        self.metrics = read_csv(metrics)
        if len(self.metrics.get("time", ())) == 0:
            raise CaseFileError(f"{metrics}: no rows yet (the run has not started)")
        for col in ("eta", "kappa", "detected", "outflow"):
            if col not in self.metrics:
                raise CaseFileError(f"{metrics}: no column {col!r}")
        timing = path / POST / "timing.csv"
        self.timing = read_csv(timing) if timing.is_file() else None

    # -- what the run is -----------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.path.resolve().name

    @property
    def method(self) -> str:
        return str(self.settings["control"]["method"])

    @property
    def dt(self) -> float:
        """The control period, s."""
        return float(self.settings["control"]["dt"])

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
        return domain_from_settings(self.settings, self.path / "constant")

    @cached_property
    def potential(self) -> Potential:
        ctl = self.settings["control"]
        mesh = self.case.mesh
        return Potential(self.case.fem, float(ctl["alpha"]), mesh.cell_centres[:, :2], mesh.cell_areas,
                         ctl["projection"])

    @cached_property
    def base(self) -> tuple[float, float] | None:
        """mission.base in the case frame (m), or None."""
        b = self.settings["mission"]["base"]
        if b is None:
            return None
        x, y = self.domain.projection.to_xy(np.array([b[0]]), np.array([b[1]])) \
            if self.settings["domain"]["kind"] == "geojson" else (np.array([b[0]]), np.array([b[1]]))
        return float(x[0]), float(y[0])

    @cached_property
    def agents(self) -> dict[str, np.ndarray] | None:
        p = self.path / POST / "agents.csv"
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
        times = np.array([t for t, _ in self.case.flow_sources()], dtype=float)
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
        if t > 0:
            st = read_time(self.path, self.case.mesh, t)
            return st.arrays["xy"], st.arrays["status"]
        # t = 0: the targets as the run drew them (same seed, same draw as the search's start)
        s = self.settings
        n = int(s["targets"]["count"])
        if n == 0 or not s["targets"]["areas"]:
            return None, None
        d = self.domain
        rng = np.random.default_rng(int(s["targets"]["seed"]))
        tg = Targets.draw(areas_in_metres(s, d.projection), n, d.water, rng,
                          outer=None if d.outer_is_wall else d.outer)
        return tg.xy, tg.status

    def frame(self, t: float) -> Frame:
        """The state at a written time t (s) (see `times`), with u solved from that time's m."""
        m = self.case.m0 if t == 0 else read_time(self.path, self.case.mesh, t).m
        u = self.potential.solve(m)
        axy, ath, air, tracks, flight = self._agents_at(t)
        txy, tst = self._targets_at(t)
        fxy, fuv = self.flow_arrows(t)
        return Frame(time=t, m=m, u=u, eta=self.metric_at("eta", t), kappa=self.metric_at("kappa", t),
                     agent_xy=axy, agent_theta=ath, airborne=air, tracks=tracks, flight=flight,
                     targets_xy=txy, targets_status=tst, arrow_xy=fxy, arrow_uv=fuv)

    # -- numbers -------------------------------------------------------------------------------
    def summary(self) -> dict:
        """The numbers of the run: the last metrics row, target counts, step times (s)."""
        m = self.metrics
        last = {k: float(v[-1]) for k, v in m.items()}
        for k in ("targets_out", "flying"):
            if k in last:
                last[k] = int(last[k])
        n = int(self.settings["targets"]["count"])
        duration = float(self.settings["control"]["duration"])
        out = {
            "case": str(self.path), "name": self.settings["name"], "method": self.method,
            **last,
            "targets": n, "targets_detected": int(round(last["kappa"] * n)),
            "eta_minus_kappa": last["eta"] - last["kappa"],
            "duration": duration, "finished": bool(last["time"] >= duration - 0.5 * self.dt),
            "dt": self.dt, "steps": int(round(last["time"] / self.dt)),
            "written_times": self.times,
            "fvm_cells": int(self.case.mesh.n_cells),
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


# -- ParaView files ------------------------------------------------------------------------------

def _fvm_cells_2d(run: Run) -> tuple[np.ndarray, list[tuple[str, np.ndarray]], np.ndarray]:
    """The back face of every finite-volume cell as a polygon: points (P,3), cell blocks, and the
    cell index of each polygon in block order."""
    mesh = run.case.mesh
    off, fp = mesh.face_offsets, mesh.face_points
    sizes = np.diff(off)
    zc = np.add.reduceat(mesh.points[fp, 2], off[:-1]) / sizes
    empty = np.flatnonzero(mesh.empty_mask())
    back = empty[zc[empty] <= mesh.points[:, 2].min() + 0.5 * mesh.thickness]
    back = back[np.argsort(mesh.owner[back], kind="stable")]
    if len(back) != mesh.n_cells or np.any(mesh.owner[back] != np.arange(mesh.n_cells)):
        raise CaseFileError(f"{run.path}/constant/polyMesh: not one cell thick with an 'empty' back face per cell "
                            "(cannot write m for ParaView)")
    conns, order = [], []
    for k in np.unique(sizes[back]):
        faces = back[sizes[back] == k]
        conns.append(fp[off[faces][:, None] + np.arange(k)[::-1]])  # reversed: counter-clockwise from +z
        order.append(mesh.owner[faces])
    used, inverse = np.unique(np.concatenate([c.ravel() for c in conns]), return_inverse=True)
    parts = np.split(inverse, np.cumsum([c.size for c in conns])[:-1])
    blocks = [({3: "triangle", 4: "quad"}.get(c.shape[1], "polygon"), p.reshape(c.shape)) for c, p in zip(conns, parts)]
    return mesh.points[used], blocks, np.concatenate(order)


def write_vtk(run: Run, frame: Frame, folder: Path) -> list[Path]:
    """m_<t>.vtu (m, 1/m^2, cell data on the FVM cells) and u_<t>.vtu (u and the nodal m, 1/m^2,
    point data on the FEM triangles), both in the plane of the mesh's back faces (z = min z)."""
    folder.mkdir(parents=True, exist_ok=True)
    name = time_name(frame.time)
    points, blocks, cells = _fvm_cells_2d(run)
    p_m = folder / f"m_{name}.vtu"
    sizes = [len(c) for _, c in blocks]
    split = np.split(cells, np.cumsum(sizes)[:-1])
    meshio.write(p_m, meshio.Mesh(points, blocks, cell_data={"m": [frame.m[c] for c in split],
                                                            "cell": [c.astype(np.int64) for c in split]}))
    fem = run.case.fem
    z = np.full(len(fem.points), float(run.case.mesh.points[:, 2].min()))
    p_u = folder / f"u_{name}.vtu"
    meshio.write(p_u, meshio.Mesh(np.column_stack([fem.points[:, :2], z]), [("triangle", fem.triangles)],
                                  point_data={"u": frame.u, "m": run.potential.nodal_m(frame.m)}))
    return [p_m, p_u]


# -- the reports ---------------------------------------------------------------------------------

@dataclass
class Report:
    """What `make_report` wrote, and the numbers."""

    summary: dict
    time: float                      # the drawn time, s
    files: list[Path]


def make_report(case: str | Path | Run, time: float | None = None, animate: bool = False,
                progress: Progress | None = None) -> Report:
    """Figures, VTK files and report.json of one case (a folder, or its Run) into CASE/report/; see
    the module doc. `time` (s) must be a written time (default: the latest); `progress(what, done, total)`."""
    from . import figures

    say = progress or (lambda what, done, total: None)
    run = case if isinstance(case, Run) else Run(case)
    t = run.select_time(time)
    out = run.path / REPORT_DIR
    out.mkdir(exist_ok=True)
    files: list[Path] = []
    say("eta and kappa", 0, None)
    files.append(figures.save(figures.eta_kappa_figure(run), out / "eta_kappa.png"))
    if run.timing is not None and len(run.timing.get("total", ())) > 0:
        say("timing", 0, None)
        files.append(figures.save(figures.timing_figure(run), out / "timing.png"))
    say(f"domain at t = {t:g} s", 0, None)
    frame = run.frame(t)
    files.append(figures.save(figures.domain_figure(run, frame), out / f"domain_{time_name(t)}.png"))
    say("VTK files", 0, None)
    files += write_vtk(run, frame, out)
    if animate:
        files += figures.animate(run, out / "search", progress=say)
    summary = run.summary()
    summary["drawn_time"] = t
    summary["files"] = [str(f) for f in files + [out / "report.json"]]
    (out / "report.json").write_text(json.dumps(summary, indent=1) + "\n")
    files.append(out / "report.json")
    return Report(summary=summary, time=t, files=files)


def overlay(paths: list[str | Path], out: str | Path | None = None, time: float | None = None) -> Report:
    """eta and kappa of several cases in one figure (default CASE_A/report/overlay.png), and
    overlay.json beside it with each case's numbers; `time` (s) is marked if given."""
    from . import figures

    runs = [Run(p) for p in paths]
    out = Path(out) if out is not None else runs[0].path / REPORT_DIR / "overlay.png"
    if out.suffix.lower() != ".png":
        raise ValueError(f"{out}: the overlay figure must be a .png file")
    out.parent.mkdir(parents=True, exist_ok=True)
    png = figures.save(figures.overlay_figure(runs, time), out)
    summary = {"cases": [dict(r.summary(), label=lab) for r, lab in zip(runs, figures.labels(runs))]}
    js = out.with_suffix(".json")
    js.write_text(json.dumps(summary, indent=1) + "\n")
    return Report(summary=summary, time=float("nan") if time is None else time, files=[png, js])


def ffmpeg() -> str | None:
    """The ffmpeg executable on PATH, or None."""
    return shutil.which("ffmpeg")


def encode_mp4(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    """Encode RGB frames (H,W,3) uint8 to an H.264 MP4 with ffmpeg (must be on PATH)."""
    exe = ffmpeg()
    if exe is None:
        raise ValueError("ffmpeg is not on PATH")
    h, w = frames[0].shape[:2]
    cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
           "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
           "-pix_fmt", "yuv420p", str(path)]
    proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames),
                          capture_output=True)
    if proc.returncode != 0:
        raise ValueError(f"{path}: ffmpeg failed ({proc.stderr.decode(errors='replace').strip()[:300]})")
    return path
