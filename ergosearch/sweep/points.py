# SPDX-License-Identifier: GPL-3.0-or-later
"""The points of a lambda sweep and their case folders.

One base case is written from the template (`ROOT/base`, meshes and fluxes made once). Each point of
the sweep (lambda, method, seed) is a case folder `ROOT/lam0050-dynamic` (`-s2` appended when there
are several seeds): a copy of the base's 0/, constant/ (the flux cache too, whose key still matches)
and system/, with its own `constant/search.yaml` (flow.scale = v / (lambda mean|w|), control.method,
targets.seed, control.duration).

A point is finished when its final time directory exists, its metrics.csv reaches T and its marker
`sweep-done.json` (the final numbers) matches the point.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ergosearch.case import settings as settings_mod
from ergosearch.case.builder import SETUP_HEADER, build_case, check_replaceable, is_our_case, not_ours
from ergosearch.case.foamfiles import write_system
from ergosearch.case.folder import Case
from ergosearch.case.layout import CaseLayout, time_name
from ergosearch.case.lock import CaseLock
from ergosearch.case.output import clear_after, last_time, latest_time, remove_start
from ergosearch.physics.flow import cell_velocity, mean_speed
from ergosearch.search.runsetup import Steps

__all__ = ["LAMBDAS", "METHODS", "BASE", "MARKER", "ERROR_FILE", "SweepError", "lambda_name", "point_name", "Point",
           "nominal_flow", "make_points", "write_json", "read_json", "ensure_base", "prepare_point", "is_finished",
           "check_point_folder"]


LAMBDAS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0)


METHODS = ("dynamic", "static")


BASE = "base"


BASE_MARKER = "sweep-base.json"


MARKER = "sweep-done.json"


ERROR_FILE = "sweep-error.txt"


class SweepError(ValueError):
    """A sweep that cannot start (bad options, a root holding another base)."""


def lambda_name(lam: float) -> str:
    """`0050` for 50, `0000.25` for 0.25: sorts by lambda, integer part padded to 4 digits."""
    whole = math.floor(lam)
    frac = f"{lam - whole:.6g}"[1:] if lam != whole else ""
    return f"{whole:04d}{frac}"


def point_name(lam: float, method: str, seed: int, seeded: bool = False) -> str:
    """The case folder name of a point: `lam0050-dynamic`, with `-s<seed>` for seed ensembles."""
    return f"lam{lambda_name(lam)}-{method}" + (f"-s{seed}" if seeded else "")


@dataclass(frozen=True)
class Point:
    """One case of the sweep."""

    lam: float
    method: str
    seed: int
    scale: float          # flow.scale = v / (lambda mean|w|)
    duration: float       # T, s
    dt: float             # control period, s
    name: str

    @property
    def timeline(self) -> Steps:
        """The point's control steps (`search.runsetup.Steps`, as its run has them)."""
        return Steps.of({"control": {"dt": self.dt, "duration": self.duration, "write_interval": self.duration}})

    @property
    def steps(self) -> int:
        return self.timeline.n_steps

    @property
    def t_end(self) -> float:
        return self.timeline.end

    def params(self) -> dict:
        return {"lambda": self.lam, "method": self.method, "seed": self.seed, "scale": self.scale, "T": self.duration}

    def cost(self) -> float:
        """Relative cost, for running the long points first: the transport takes more substeps (in
        proportion to the flow beyond the stability bound) at small lambda; static has no transport."""
        return self.steps * (1.0 + (2.0 * max(1.0, self.scale / 50.0) if self.method == "dynamic" else 0.0))


def _round(x: float) -> float:
    return float(f"{x:.12g}")


def nominal_flow(case_path: Path) -> dict:
    """The case's agent speed v, the mean flow speed mean|w| at flow.scale = 1 (area mean of the
    velocity reconstructed from the divergence-free face fluxes, averaged over the snapshots: the
    speed `init` scales the cavity flow to) and lambda = v / mean|w| (50 for the cavity template)."""
    c = Case(case_path)
    flux, _ = c.fluxes()
    w = float(np.mean([mean_speed(c.mesh, cell_velocity(c.mesh, f)) for f in flux]))
    v = float(c.settings["agents"]["speed"])
    return {"agent_speed": v, "mean_speed": w, "lambda": v / w if w > 0 else math.inf}


def make_points(lambdas: Sequence[float], methods: Sequence[str], seeds: Sequence[int], duration: float, dt: float,
            v: float, w: float) -> list[Point]:
    if w <= 0:
        raise SweepError("the base case has no flow (mean speed 0): lambda = v / mean|w| cannot be set by a scale")
    seeded = len(seeds) > 1
    return [Point(float(lam), m, int(sd), _round(v / (lam * w)), float(duration), float(dt),
                  point_name(lam, m, sd, seeded))
            for lam in lambdas for m in methods for sd in seeds]


def write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def ensure_base(root: Path, template: str, overrides: list[str], force: bool, say=lambda msg: None,
                report_only: bool = False) -> dict:
    """The base case ROOT/base (built from the template once) and its nominal flow (its marker). A
    ROOT/base that is not a case ergosearch wrote, or holds files it did not write, is refused (never
    rebuilt over); with `report_only` nothing is built: a missing base is refused."""
    base = root / BASE
    marker = base / BASE_MARKER
    want = {"template": template, "set": list(overrides)}
    info = read_json(marker) if is_our_case(base) else None
    if (report_only or not force) and info is not None:
        if {"template": info.get("template"), "set": info.get("set")} != want:
            raise SweepError(f"{base}: the base case was made from {info.get('template')} with --set "
                             f"{info.get('set')}, not {template} with {list(overrides)}; use --force to rebuild "
                             f"it (every point then runs again) or another --root")
        return info
    if report_only:
        raise SweepError(f"{base}: no base case of a sweep ({'no ' + BASE_MARKER if is_our_case(base) else 'not a case'}"
                         "); --report-only runs and writes nothing there: run the sweep first")
    check_replaceable(base, force=True)  # a folder of anyone else's is refused, not rebuilt over
    say(f"init {template} {base}" + (" " + " ".join(f"--set {o}" for o in overrides) if overrides else ""))
    t0 = time.perf_counter()
    report = build_case(template, base, overrides, force=True)
    info = dict(want, **nominal_flow(base), cells=report.n_cells, fem_nodes=report.n_fem_nodes,
                seconds=time.perf_counter() - t0)
    write_json(marker, info)
    return info


def _point_settings(base_settings: dict, p: Point) -> dict:
    s = copy.deepcopy(base_settings)
    s["flow"]["scale"] = p.scale
    s["control"]["method"] = p.method
    s["control"]["duration"] = p.duration
    s["targets"]["seed"] = p.seed
    return s


def _without_duration(s: dict) -> dict:
    s = copy.deepcopy(s)
    s["control"].pop("duration", None)
    return s


def _header(p: Point) -> str:
    return (f"# lambda sweep point {p.name}: lambda = v / mean|w| = {p.lam:g} (flow.scale = {p.scale:.12g}), "
            f"method {p.method}, seed {p.seed}, T = {p.duration:g} s\n" + SETUP_HEADER)


def prepare_point(root: Path, base: Path, base_settings: dict, p: Point, force: bool) -> bool:
    """Make (or update) the case folder of a point so that its run only has to be resumed: a run of
    another set-up (or one past T) is cleared here, under the case's lock (CaseBusy if another
    process still writes it), so that a retried task resumes from the last written time instead
    of starting again. Returns whether the folder's run was cleared. A point folder that is already
    right is not touched (not even its mtimes)."""
    if _must_restart(root, base, base_settings, p, force):
        path = root / p.name
        with CaseLock(path, "sweep: clearing a point's run"):
            clear_after(path, 0.0)
            lay = CaseLayout(path)
            for f in [*lay.run_logs, lay.targets, lay.used_setup, path / MARKER, path / ERROR_FILE]:
                f.unlink(missing_ok=True)
            remove_start(path)
        return True
    return False


def check_point_folder(path: Path, force: bool) -> None:
    """Refuse (SweepError naming it) a point's folder the sweep may not write into: one that is not a
    case ergosearch wrote, or, to be replaced (`force`), one holding files it did not write."""
    if not os.path.lexists(path):
        return
    if not is_our_case(path):
        raise SweepError(f"{path}: not a case ergosearch wrote (a sweep point's name); the sweep writes its point "
                         "there: move it away or use another --root")
    foreign = not_ours(path) if force else []
    if foreign:
        raise SweepError(f"{path}: holds files ergosearch did not write ({', '.join(foreign[:5])}"
                         f"{', ...' if len(foreign) > 5 else ''}); --force replaces only what it wrote: move them out")


def _must_restart(root: Path, base: Path, base_settings: dict, p: Point, force: bool) -> bool:
    path = root / p.name
    s = _point_settings(base_settings, p)
    check_point_folder(path, force)
    if force and path.exists():
        old = root / f".{p.name}.old-{os.getpid()}"
        with CaseLock(path, "sweep --force: replacing a point"):  # CaseBusy while an earlier task still writes it
            check_point_folder(path, force)
            path.rename(old)
        shutil.rmtree(old, ignore_errors=True)
    if not path.is_dir():
        tmp = root / f".{p.name}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for sub in ("0", "constant", "system"):
            shutil.copytree(base / sub, tmp / sub)
        CaseLayout(tmp).setup.write_text(settings_mod.dump(s, _header(p)))
        write_system(tmp, s)
        (tmp / CaseLayout(root / p.name).foam_file.name).touch()
        tmp.rename(path)
        return False  # nothing to clear
    try:
        current = settings_mod.load(CaseLayout(path).setup)
    except Exception:  # a broken set-up file is rewritten
        current = None
    if current != s:
        CaseLayout(path).setup.write_text(settings_mod.dump(s, _header(p)))
        write_system(path, s)
    used = CaseLayout(path).used_setup
    if used.is_file():
        try:
            if _without_duration(settings_mod.load(used)) != _without_duration(s):
                return True
        except Exception:
            return True
    latest = latest_time(path)
    return latest is not None and latest > p.t_end + 1e-9


def is_finished(path: Path, p: Point) -> bool:
    """Final time directory written, metrics.csv reaching T and a marker of this very point."""
    marker = read_json(path / MARKER)
    if marker is None or any(marker.get(k) != v for k, v in p.params().items()):
        return False
    final = path / time_name(p.t_end)
    if not ((final / "m").is_file() and (final / "uniform" / "state.json").is_file()):
        return False
    return p.timeline.finished(last_time(CaseLayout(path).metrics))
