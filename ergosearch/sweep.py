"""Lambda sweeps on Dask: the paper's study of lambda = v / mean|w| on the cavity (scenario 1).

    python -m ergosearch.sweep [--lambdas 0.25,0.5,...] [--methods dynamic,static] [--seeds 1,2,3]
                               [--duration T] [--scheduler ADDRESS] [--root cases/sweep] [--force]

One base case is written from the template (`ROOT/base`, meshes and fluxes made once). Each point of
the sweep (lambda, method, seed) is a case folder `ROOT/lam0050-dynamic` (`-s2` appended when there
are several seeds): a copy of the base's 0/, constant/ (the flux cache too, whose key still matches)
and system/, with its own `constant/search.yaml` (flow.scale = v / (lambda mean|w|), control.method,
targets.seed, control.duration). Each point runs `Search(Case(path), settings).run()` in a Dask task,
on a LocalCluster of one single-threaded worker process per core, or on the scheduler given by its
address (the root must then be on a file system the workers share, and ergosearch installed there).

A point is finished when its final time directory exists, its postProcessing/metrics.csv reaches T
and its marker `sweep-done.json` (the final numbers) matches the point; a rerun skips it. Any other
point runs again, resuming from its latest complete time directory as `ergosearch run` does (an
interrupted sweep goes on where it stopped), or from t = 0 with --force or when the set-up it ran with
differs. A failed point is reported with its error (also in `sweep-error.txt` in its folder) and can
be rerun alone with `--only NAME` (or `ergosearch run ROOT/NAME`).

At the end: `ROOT/sweep.csv` (lambda, method, seed, T, eta, kappa, detected, outflow, wall seconds at
several T, read from the points' metrics.csv), `ROOT/sweep.png` (kappa and eta against lambda, log x,
one line per T and method; mean and +- one standard deviation over seeds) and the acceptance checks
of issue 6 (`check_acceptance`).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import shutil
import socket
import sys
import time
import traceback
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any, Iterator, Optional, Sequence

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["LAMBDAS", "METHODS", "Point", "SweepResult", "Check", "run_sweep", "sweep", "check_acceptance",
           "print_acceptance", "read_csv", "point_name", "nominal_flow", "run_point", "app"]

LAMBDAS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0)
METHODS = ("dynamic", "static")
BASE = "base"
BASE_MARKER = "sweep-base.json"
MARKER = "sweep-done.json"
ERROR_FILE = "sweep-error.txt"
CSV_NAME = "sweep.csv"
PNG_NAME = "sweep.png"
CSV_COLUMNS = ["lambda", "method", "seed", "T", "eta", "kappa", "detected", "outflow", "wall_seconds",
               "step_seconds", "scale", "case"]
# Threads of the libraries a worker uses: one each, so that N workers on N cores do not fight.
THREAD_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
TOLERANCE = 0.05   # issue 6: |kappa_dynamic - kappa_static| at lambda = 1000, |eta - kappa| of the dynamic method


class SweepError(Exception):
    """A sweep that cannot start (bad options, a root holding another base)."""


# -- the points -----------------------------------------------------------------------------------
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
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def t_end(self) -> float:
        return self.steps * self.dt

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
    import numpy as np

    from .case import Case
    from .flow import cell_velocity, mean_speed

    c = Case(case_path)
    flux, _ = c.fluxes()
    w = float(np.mean([mean_speed(c.mesh, cell_velocity(c.mesh, f)) for f in flux]))
    v = float(c.settings["agents"]["speed"])
    return {"agent_speed": v, "mean_speed": w, "lambda": v / w if w > 0 else math.inf}


def _points(lambdas: Sequence[float], methods: Sequence[str], seeds: Sequence[int], duration: float, dt: float,
            v: float, w: float) -> list[Point]:
    if w <= 0:
        raise SweepError("the base case has no flow (mean speed 0): lambda = v / mean|w| cannot be set by a scale")
    seeded = len(seeds) > 1
    return [Point(float(lam), m, int(sd), _round(v / (lam * w)), float(duration), float(dt),
                  point_name(lam, m, sd, seeded))
            for lam in lambdas for m in methods for sd in seeds]


# -- the case folders -----------------------------------------------------------------------------
def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def ensure_base(root: Path, template: str, overrides: list[str], force: bool, say=lambda msg: None) -> dict:
    """The base case ROOT/base (built from the template once) and its nominal flow (its marker)."""
    from .case import build_case

    base = root / BASE
    marker = base / BASE_MARKER
    want = {"template": template, "set": list(overrides)}
    info = _read_json(marker)
    if not force and base.is_dir() and info is not None:
        if {"template": info.get("template"), "set": info.get("set")} != want:
            raise SweepError(f"{base}: the base case was made from {info.get('template')} with --set "
                             f"{info.get('set')}, not {template} with {list(overrides)}; use --force to rebuild "
                             f"it (every point then runs again) or another --root")
        return info
    say(f"init {template} {base}" + (" " + " ".join(f"--set {o}" for o in overrides) if overrides else ""))
    t0 = time.perf_counter()
    report = build_case(template, base, overrides, force=True)
    info = dict(want, **nominal_flow(base), cells=report.n_cells, fem_nodes=report.n_fem_nodes,
                seconds=time.perf_counter() - t0)
    _write_json(marker, info)
    return info


def _point_settings(base_settings: dict, p: Point) -> dict:
    import copy

    s = copy.deepcopy(base_settings)
    s["flow"]["scale"] = p.scale
    s["control"]["method"] = p.method
    s["control"]["duration"] = p.duration
    s["targets"]["seed"] = p.seed
    return s


def _without_duration(s: dict) -> dict:
    import copy

    s = copy.deepcopy(s)
    s["control"].pop("duration", None)
    return s


def _header(p: Point) -> str:
    from .case import SETUP_HEADER

    return (f"# lambda sweep point {p.name}: lambda = v / mean|w| = {p.lam:g} (flow.scale = {p.scale:.12g}), "
            f"method {p.method}, seed {p.seed}, T = {p.duration:g} s\n" + SETUP_HEADER)


def prepare_point(root: Path, base: Path, base_settings: dict, p: Point, force: bool) -> bool:
    """Make (or update) the case folder of a point; returns whether its run must start from t = 0.
    A point folder that is already right is not touched (not even its mtimes)."""
    from . import settings as settings_mod
    from .case import SETUP_FILE, write_system
    from .output import latest_time

    path = root / p.name
    s = _point_settings(base_settings, p)
    if force and path.exists():
        shutil.rmtree(path)
    if not path.is_dir():
        tmp = root / f".{p.name}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for sub in ("0", "constant", "system"):
            shutil.copytree(base / sub, tmp / sub)
        (tmp / SETUP_FILE).write_text(settings_mod.dump(s, _header(p)))
        write_system(tmp, s)
        (tmp / f"{p.name}.foam").touch()
        tmp.rename(path)
        return True
    try:
        current = settings_mod.load(path / SETUP_FILE)
    except Exception:  # a broken set-up file is rewritten
        current = None
    if current != s:
        (path / SETUP_FILE).write_text(settings_mod.dump(s, _header(p)))
        write_system(path, s)
    used = path / "postProcessing" / "search.yaml"
    if used.is_file():
        try:
            if _without_duration(settings_mod.load(used)) != _without_duration(s):
                return True
        except Exception:
            return True
    latest = latest_time(path)
    return latest is not None and latest > p.t_end + 1e-9


def _last_time(metrics: Path) -> float | None:
    """The time of the last row of a metrics.csv (read from its tail), or None."""
    try:
        with metrics.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 512))
            tail = f.read().decode(errors="replace").strip().splitlines()
        return float(tail[-1].split(",", 1)[0]) if tail else None
    except (OSError, ValueError, IndexError):
        return None


def is_finished(path: Path, p: Point) -> bool:
    """Final time directory written, metrics.csv reaching T and a marker of this very point."""
    from .case import time_name

    marker = _read_json(path / MARKER)
    if marker is None or any(marker.get(k) != v for k, v in p.params().items()):
        return False
    final = path / time_name(p.t_end)
    if not ((final / "m").is_file() and (final / "uniform" / "state.json").is_file()):
        return False
    last = _last_time(path / "postProcessing" / "metrics.csv")
    return last is not None and last >= p.t_end - 0.5 * p.dt


# -- the Dask task --------------------------------------------------------------------------------
def _single_threaded() -> None:
    """One thread for numba, OpenMP and BLAS in this worker (N single-threaded workers on N cores)."""
    if "numba" not in sys.modules:  # the variable is read when numba is imported
        os.environ["NUMBA_NUM_THREADS"] = "1"
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    import numba

    numba.set_num_threads(1)  # per thread: the Transport's default (`threads=None`) then uses 1


def run_point(path: str, params: dict, restart: bool) -> dict:
    """Run (or resume) the search of one point in its case folder and write its marker; the task each
    Dask worker runs. Returns the marker, or {'status': 'failed', 'error': ..., 'traceback': ...}."""
    t0 = time.perf_counter()
    case_path = Path(path)
    try:
        _single_threaded()
        import numpy as np

        from .case import Case
        from .search import Search

        case = Case(case_path)
        s = case.settings
        got = {"scale": s["flow"]["scale"], "method": s["control"]["method"], "seed": s["targets"]["seed"],
               "T": s["control"]["duration"]}
        want = {k: params[k] for k in got}
        if got != want:
            raise RuntimeError(f"{case_path}/constant/search.yaml has {got}, the sweep expects {want}")
        summary = Search(case, s).run(restart=restart)
        n_steps = int(round(float(s["control"]["duration"]) / float(s["control"]["dt"])))
        if summary.steps != n_steps:
            raise RuntimeError(f"the run stopped at step {summary.steps} of {n_steps}")
        timing = case_path / "postProcessing" / "timing.csv"
        total = np.genfromtxt(timing, delimiter=",", names=True, ndmin=1)["total"] if timing.is_file() else []
        marker = dict(params, status="done", name=case_path.name, eta=summary.eta, kappa=summary.kappa,
                      detected=summary.detected, outflow=summary.outflow, steps=summary.steps,
                      wall_seconds=time.perf_counter() - t0, step_seconds=float(np.sum(total)),
                      resumed_from=summary.resumed_from, max_step_seconds=summary.max_step_seconds,
                      finished=datetime.now(timezone.utc).isoformat(timespec="seconds"), host=socket.gethostname(),
                      numba_threads=__import__("numba").get_num_threads())
        _write_json(case_path / MARKER, marker)
        (case_path / ERROR_FILE).unlink(missing_ok=True)
        return marker
    except Exception as exc:  # reported by the client, with the folder to look in
        tb = traceback.format_exc()
        try:
            (case_path / ERROR_FILE).write_text(tb)
        except OSError:
            pass
        return {"status": "failed", "name": case_path.name, "error": f"{type(exc).__name__}: {exc}", "traceback": tb,
                "wall_seconds": time.perf_counter() - t0}


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A dask.distributed Client: to the scheduler at `scheduler` (an address, or a scheduler JSON
    file), or to a LocalCluster of `workers` (default: one per core) single-threaded worker processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        if Path(scheduler).is_file():
            with Client(scheduler_file=scheduler) as client:
                yield client
        else:
            with Client(scheduler) as client:
                yield client
        return
    with LocalCluster(n_workers=workers or _cores(), threads_per_worker=1, processes=True, env=dict(THREAD_ENV),
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


# -- the sweep ------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    root: Path
    points: list[Point]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)   # name -> error
    markers: dict[str, dict] = field(default_factory=dict)
    csv: Path | None = None
    png: Path | None = None
    rows: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    nominal: dict = field(default_factory=dict)


def _parse_list(text: str | Sequence | None, kind, what: str) -> list:
    if text is None:
        return []
    items = text.split(",") if isinstance(text, str) else list(text)
    try:
        return [kind(str(x).strip()) if isinstance(x, str) else kind(x) for x in items if str(x).strip()]
    except ValueError:
        raise SweepError(f"{what}: expected a comma-separated list, got {text!r}") from None


def run_sweep(lambdas: Sequence[float] = LAMBDAS, methods: Sequence[str] = METHODS, seeds: Sequence[int] = (1,),
              duration: float | None = None, root: str | Path = "cases/sweep", template: str = "cavity",
              overrides: Sequence[str] = (), scheduler: str | None = None, workers: int | None = None,
              force: bool = False, only: Sequence[str] = (), times: Sequence[float] | None = None,
              client: Any = None, console: Console | None = None, report_only: bool = False) -> SweepResult:
    """Build the base case (once), the point cases, run what is not finished on Dask (`client`, or one
    made from `scheduler`/`workers`), then write ROOT/sweep.csv and ROOT/sweep.png."""
    from .case import Case

    t_start = time.perf_counter()
    console = console or Console()
    say = lambda msg: console.print(msg, highlight=False)  # noqa: E731
    lambdas, methods, seeds = [float(x) for x in lambdas], list(methods), [int(x) for x in seeds]
    if not lambdas or any(not (math.isfinite(x) and x > 0) for x in lambdas):
        raise SweepError(f"--lambdas: every lambda must be a number > 0, got {lambdas}")
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise SweepError(f"--methods: allowed are {', '.join(METHODS)}, got {methods}")
    if not seeds or any(s < 0 for s in seeds):
        raise SweepError(f"--seeds: seeds must be integers >= 0, got {seeds}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise SweepError(f"--duration: must be a number of seconds > 0, got {duration}")
    root = Path(root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    info = ensure_base(root, template, list(overrides), force and not only, say)
    base = root / BASE
    base_settings = Case(base).settings
    T = float(duration if duration is not None else base_settings["control"]["duration"])
    points = _points(lambdas, methods, seeds, T, float(base_settings["control"]["dt"]), info["agent_speed"],
                     info["mean_speed"])
    names = {p.name for p in points}
    unknown = [n for n in only if n not in names]
    if unknown:
        raise SweepError(f"--only: {', '.join(unknown)} is not a point of this sweep (points: "
                         f"{', '.join(sorted(names))})")
    result = SweepResult(root=root, points=points, nominal=info)
    selected = [p for p in points if not only or p.name in only]
    todo: list[tuple[Point, bool]] = []
    if not report_only:
        for p in selected:
            if not force and is_finished(root / p.name, p):
                result.skipped.append(p.name)
                continue
            todo.append((p, prepare_point(root, base, base_settings, p, force)))
        say(f"sweep {root}: {len(points)} points (lambda x method x seed), T = {T:g} s, nominal lambda "
            f"{info['lambda']:.4g} (v = {info['agent_speed']:g} m/s, mean|w| = {info['mean_speed']:.4g} m/s); "
            f"{len(result.skipped)} finished, {len(todo)} to run")
    if todo:
        if client is not None:
            _run_on(client, todo, root, result, console)
        else:
            with dask_client(scheduler, workers) as c:
                _run_on(c, todo, root, result, console)
    for p in points:
        m = _read_json(root / p.name / MARKER)
        if m is not None and is_finished(root / p.name, p):
            result.markers[p.name] = m
    if times is None:
        times = [T / 3, 2 * T / 3, T]
    result.rows = collect(root, points, result.markers, [float(t) for t in times])
    result.csv = write_csv(root / CSV_NAME, result.rows)
    result.png = plot(root / PNG_NAME, result.rows, nominal=info["lambda"]) if result.rows else None
    result.seconds = time.perf_counter() - t_start
    return result


def _run_on(client: Any, todo: list[tuple[Point, bool]], root: Path, result: SweepResult, console: Console) -> None:
    from distributed import as_completed
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    token = uuid.uuid4().hex[:8]
    order = sorted(todo, key=lambda item: item[0].cost(), reverse=True)   # longest first: shorter makespan
    futures = {}
    for rank, (p, restart) in enumerate(order):
        f = client.submit(run_point, str(root / p.name), p.params(), restart, key=f"ergosearch-{p.name}-{token}",
                          pure=False, priority=len(order) - rank)
        futures[f] = p
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TimeRemainingColumn())
    pending = dict(futures)
    ac = as_completed(list(futures))
    with Progress(*columns, console=console, transient=False, refresh_per_second=2) as progress:
        cases = progress.add_task("cases", total=len(futures))
        steps = progress.add_task("control steps", total=sum(p.steps for p in futures.values()))
        last_poll = 0.0
        while not ac.is_empty():
            batch = ac.next_batch(block=False) if ac.has_ready() else []
            for f in batch:
                p = pending.pop(f)
                try:
                    res = f.result()
                except Exception as exc:  # the worker died, the task was lost, ...
                    res = {"status": "failed", "name": p.name, "error": f"{type(exc).__name__}: {exc}"}
                if res.get("status") == "done":
                    result.ran.append(p.name)
                    progress.console.print(f"[green]done[/green]   {p.name:<22} kappa {res['kappa']:.4f}  eta "
                                           f"{res['eta']:.4f}  {res['wall_seconds']:.1f} s", highlight=False)
                else:
                    result.failed[p.name] = res.get("error", "?")
                    progress.console.print(f"[bold red]failed[/bold red] {p.name:<22} {res.get('error')} "
                                           f"(see {root / p.name / ERROR_FILE})", highlight=False)
                progress.advance(cases)
            now = time.perf_counter()
            if now - last_poll > 2.0 or batch:
                last_poll = now
                done_steps = sum(p.steps for f, p in futures.items() if f not in pending)
                for p in pending.values():
                    t = _last_time(root / p.name / "postProcessing" / "metrics.csv")
                    done_steps += min(p.steps, int(round(t / p.dt))) if t is not None else 0
                progress.update(steps, completed=done_steps)
            if not batch:
                time.sleep(0.25)


# -- the numbers ----------------------------------------------------------------------------------
def collect(root: Path, points: list[Point], markers: dict[str, dict], times: list[float]) -> list[dict]:
    """The metrics of every finished point at the times `times` (s, those <= its T)."""
    import numpy as np

    rows = []
    for p in points:
        if p.name not in markers:
            continue
        m = np.genfromtxt(root / p.name / "postProcessing" / "metrics.csv", delimiter=",", names=True, ndmin=1)
        mk = markers[p.name]
        for t in sorted(times):
            if t > p.t_end + 1e-9:
                continue
            i = int(np.argmin(np.abs(m["time"] - t)))
            if abs(m["time"][i] - t) > 0.5 * p.dt + 1e-9:
                continue
            rows.append({"lambda": p.lam, "method": p.method, "seed": p.seed, "T": float(t), "eta": float(m["eta"][i]),
                         "kappa": float(m["kappa"][i]), "detected": float(m["detected"][i]),
                         "outflow": float(m["outflow"][i]), "wall_seconds": float(mk.get("wall_seconds", math.nan)),
                         "step_seconds": float(mk.get("step_seconds", math.nan)), "scale": p.scale, "case": p.name})
    return rows


def write_csv(path: Path, rows: list[dict]) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    tmp.replace(path)
    return path


def read_csv(path: str | Path) -> list[dict]:
    """The rows of a sweep.csv, numbers as numbers."""
    out = []
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = dict(r)
            for k in ("lambda", "T", "eta", "kappa", "detected", "outflow", "wall_seconds", "step_seconds", "scale"):
                if k in row:
                    row[k] = float(row[k])
            row["seed"] = int(row["seed"])
            out.append(row)
    return out


def _stats(rows: list[dict], method: str, T: float, key: str) -> tuple[list[float], list[float], list[float]]:
    """Per lambda: mean and sample standard deviation (0 for one seed) of `key`."""
    import numpy as np

    by: dict[float, list[float]] = {}
    for r in rows:
        if r["method"] == method and abs(r["T"] - T) < 1e-9:
            by.setdefault(r["lambda"], []).append(r[key])
    lams = sorted(by)
    mean = [float(np.mean(by[x])) for x in lams]
    sd = [float(np.std(by[x], ddof=1)) if len(by[x]) > 1 else 0.0 for x in lams]
    return lams, mean, sd


def plot(path: Path, rows: list[dict], nominal: float | None = None) -> Path:
    """kappa and eta against lambda (log x) at each T, both methods: the paper's lambda figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    times = sorted({r["T"] for r in rows})
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    n_seeds = len({r["seed"] for r in rows})
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, max(1, len(times))))
    style = {"dynamic": ("-", "o"), "static": ("--", "s")}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharex=True, constrained_layout=True)
    for ax, key, title in ((axes[0], "kappa", r"$\kappa$: targets detected / N"),
                           (axes[1], "eta", r"$\eta = 1 - \int_\Omega m\,dx$: survey accomplishment")):
        for colour, T in zip(colours, times):
            for m in methods:
                lams, mean, sd = _stats(rows, m, T, key)
                ls, mk = style[m]
                ax.plot(lams, mean, ls, marker=mk, ms=4, color=colour, label=f"{m}, T = {T:g} s")
                if n_seeds > 1:
                    ax.fill_between(lams, np.subtract(mean, sd), np.add(mean, sd), color=colour, alpha=0.15, lw=0)
        if nominal is not None and math.isfinite(nominal):
            ax.axvline(nominal, color="0.6", lw=0.8, ls=":")
            ax.text(nominal, 0.02, f" nominal $\\lambda$ = {nominal:.3g}", color="0.4", fontsize=8,
                    transform=ax.get_xaxis_transform())
        ax.set_xscale("log")
        ax.set_xlabel(r"$\lambda = v\,/\,\overline{|w|}$")
        ax.set_title(title, fontsize=11)
        ax.set_ylim(bottom=0)
        ax.grid(True, which="both", alpha=0.25)
    axes[0].set_ylabel("fraction")
    axes[1].legend(fontsize=8, ncol=max(1, len(methods)), loc="best")
    spread = f", mean $\\pm$ 1 s.d. over {n_seeds} seeds" if n_seeds > 1 else ""
    fig.suptitle(f"Lambda sweep: dynamic (solid) against static (dashed){spread}", fontsize=12)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path


# -- acceptance (issue 6) -------------------------------------------------------------------------
@dataclass
class Check:
    statement: str
    status: str        # "pass", "fail" or "n/a"
    detail: str


def _nearest(lams: list[float], target: float, factor: float) -> float | None:
    near = [x for x in lams if target / factor <= x <= target * factor]
    return min(near, key=lambda x: abs(math.log(x / target))) if near else None


def check_acceptance(rows: list[dict] | str | Path, tol: float = TOLERANCE) -> list[Check]:
    """Issue 6's statements on the sweep's numbers at the final T (means over seeds):
    1. the dynamic method's kappa above the static one's near lambda = 50;
    2. the two kappas within `tol` at lambda = 1000;
    3. eta within `tol` of kappa for the dynamic method at every lambda (and every T of the CSV)."""
    if not isinstance(rows, list):
        rows = read_csv(rows)
    if not rows:
        return [Check("the sweep has numbers", "fail", "no finished point")]
    T = max(r["T"] for r in rows)

    def mean_at(method: str, lam: float, key: str, t: float = T) -> float | None:
        v = [r[key] for r in rows if r["method"] == method and r["lambda"] == lam and abs(r["T"] - t) < 1e-9]
        return sum(v) / len(v) if v else None

    lams = sorted({r["lambda"] for r in rows})
    out = []
    s1 = "dynamic kappa > static kappa near lambda = 50"
    lam = _nearest(lams, 50.0, 2.5)
    kd, ks = (mean_at("dynamic", lam, "kappa"), mean_at("static", lam, "kappa")) if lam else (None, None)
    if kd is None or ks is None:
        out.append(Check(s1, "n/a", "no lambda in [20, 125] with both methods"))
    else:
        out.append(Check(s1, "pass" if kd > ks else "fail",
                         f"lambda {lam:g}, T {T:g} s: {kd:.4f} vs {ks:.4f} (ratio {kd / ks if ks else math.inf:.2f})"))
    s2 = f"|kappa dynamic - kappa static| <= {tol:g} at lambda = 1000"
    lam = _nearest(lams, 1000.0, 2.0)
    kd, ks = (mean_at("dynamic", lam, "kappa"), mean_at("static", lam, "kappa")) if lam else (None, None)
    if kd is None or ks is None:
        out.append(Check(s2, "n/a", "no lambda in [500, 2000] with both methods"))
    else:
        out.append(Check(s2, "pass" if abs(kd - ks) <= tol else "fail",
                         f"lambda {lam:g}, T {T:g} s: {kd:.4f} vs {ks:.4f} (difference {kd - ks:+.4f})"))
    s3 = f"|eta - kappa| <= {tol:g} for the dynamic method at every lambda"
    worst = None
    over: dict[float, list[float]] = {}
    for t in sorted({r["T"] for r in rows}):
        for x in lams:
            e, k = mean_at("dynamic", x, "eta", t), mean_at("dynamic", x, "kappa", t)
            if e is None or k is None:
                continue
            if worst is None or abs(e - k) > abs(worst[2] - worst[3]):
                worst = (x, t, e, k)
            if abs(e - k) > tol:
                over.setdefault(x, []).append(t)
    n_dyn = len({r["lambda"] for r in rows if r["method"] == "dynamic"})
    if worst is None:
        out.append(Check(s3, "n/a", "no dynamic point"))
    else:
        x, t, e, k = worst
        out.append(Check(s3, "pass" if abs(e - k) <= tol else "fail",
                         f"{n_dyn} lambdas, every T of the CSV; worst lambda {x:g} at T {t:g} s: eta {e:.4f}, "
                         f"kappa {k:.4f} (difference {e - k:+.4f})"
                         + ("; over the tolerance at lambda " + ", ".join(
                             f"{lam:g} (T {', '.join(f'{u:g}' for u in ts)} s)" for lam, ts in sorted(over.items()))
                            if over else "")))
    return out


def print_acceptance(checks: list[Check], console: Console | None = None) -> bool:
    """A table of the checks; True when none failed."""
    console = console or Console()
    table = Table(title="acceptance (issue 6)")
    table.add_column("statement")
    table.add_column("result")
    table.add_column("numbers")
    mark = {"pass": "[green]PASS[/green]", "fail": "[bold red]FAIL[/bold red]", "n/a": "[yellow]n/a[/yellow]"}
    for c in checks:
        table.add_row(c.statement, mark[c.status], c.detail)
    console.print(table)
    return all(c.status != "fail" for c in checks)


def print_table(result: SweepResult, console: Console) -> None:
    T = max((r["T"] for r in result.rows), default=None)
    table = Table(title=f"sweep {result.root} at T = {T:g} s" if T is not None else f"sweep {result.root}")
    for col in ("lambda", "method", "seed", "kappa", "eta", "eta - kappa", "outflow", "wall s"):
        table.add_column(col, justify="right")
    for r in result.rows:
        if r["T"] == T:
            table.add_row(f"{r['lambda']:g}", r["method"], str(r["seed"]), f"{r['kappa']:.4f}", f"{r['eta']:.4f}",
                          f"{r['eta'] - r['kappa']:+.4f}", f"{r['outflow']:.4f}", f"{r['wall_seconds']:.1f}")
    console.print(table)


# -- command line ---------------------------------------------------------------------------------
app = typer.Typer(add_completion=False, rich_markup_mode="rich",
                  help="Lambda sweeps of a template (default: the cavity) on Dask.")


@app.command("sweep")
def sweep(
    lambdas: Annotated[str, typer.Option("--lambdas", help="Comma-separated lambda = v / mean|w| values.")] =
        ",".join(f"{x:g}" for x in LAMBDAS),
    methods: Annotated[str, typer.Option("--methods", help="Comma-separated: dynamic, static.")] = ",".join(METHODS),
    duration: Annotated[Optional[float], typer.Option("--duration", help="T, s (default: the template's "
                                                      "control.duration, 900 s for the cavity).")] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated targets.seed values; several make "
                                       "ensembles (case names end in -s<seed>).")] = "1",
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Address (tcp://host:8786) or "
                         "scheduler JSON file of a Dask scheduler; default: a LocalCluster of one single-threaded "
                         "worker process per core.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes of the LocalCluster "
                                                   "(default: one per core).")] = None,
    root: Annotated[Path, typer.Option("--root", help="Folder of the base case, the point cases, sweep.csv and "
                                       "sweep.png.")] = Path("cases/sweep"),
    template: Annotated[str, typer.Option("--template", help="Template of the base case.")] = "cavity",
    set_: Annotated[Optional[list[str]], typer.Option("--set", "-s", help="Override a set-up key of the base case "
                    "at init (repeatable), e.g. --set mesh.fvm_cell_size=0.01.")] = None,
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Run only these points (case names, "
                    "repeatable or comma-separated), e.g. --only lam0050-dynamic.")] = None,
    times: Annotated[Optional[str], typer.Option("--times", help="Comma-separated T values of the CSV and the "
                     "figure, s (default: T/3, 2T/3, T).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Run the points again from t = 0 (and, without --only, "
                                        "rebuild the base case).")] = False,
    report_only: Annotated[bool, typer.Option("--report-only", help="Run nothing: the CSV, the figure and the "
                                              "checks of what is finished.")] = False,
    strict: Annotated[bool, typer.Option("--strict", help="Exit with 3 when an acceptance statement fails.")] = False,
) -> None:
    """Run the lambda sweep: a case per (lambda, method, seed) under ROOT, on Dask; a rerun skips the
    finished points. Writes ROOT/sweep.csv and ROOT/sweep.png and checks issue 6's acceptance."""
    from .foamio import CaseFileError
    from .settings import SettingsError

    console = Console()
    err = Console(stderr=True)
    try:
        only_list = [n.strip() for item in (only or []) for n in item.split(",") if n.strip()]
        result = run_sweep(lambdas=_parse_list(lambdas, float, "--lambdas"),
                           methods=_parse_list(methods, str, "--methods"), seeds=_parse_list(seeds, int, "--seeds"),
                           duration=duration, root=root, template=template, overrides=set_ or [],
                           scheduler=scheduler, workers=workers, force=force, only=only_list,
                           times=_parse_list(times, float, "--times") if times else None, console=console,
                           report_only=report_only)
    except (SweepError, SettingsError, CaseFileError, ValueError, OSError) as exc:
        err.print(f"[bold red]error:[/bold red] {exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=2)
    print_table(result, console)
    console.print(f"ran {len(result.ran)}, skipped {len(result.skipped)} finished, failed {len(result.failed)}; "
                  f"{result.seconds:.1f} s. CSV {result.csv}" + (f", figure {result.png}" if result.png else ""),
                  highlight=False)
    ok = print_acceptance(check_acceptance(result.rows), console)
    if result.failed:
        for name, error in result.failed.items():
            err.print(f"[bold red]failed:[/bold red] {name}: {error}\n  see {result.root / name / ERROR_FILE}; "
                      f"rerun it alone with --only {name}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=1)
    if strict and not ok:
        raise typer.Exit(code=3)


if __name__ == "__main__":  # pragma: no cover
    app()
