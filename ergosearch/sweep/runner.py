# SPDX-License-Identifier: GPL-3.0-or-later
"""Lambda sweeps on Dask: the paper's study of lambda = v / mean|w| on the cavity (scenario 1).

Each point (`sweep.points`) runs `Search(Case(path), settings).run()` in a Dask task, on a
LocalCluster of one single-threaded worker process per core, or on the scheduler given by its
address (the root must then be on a file system the workers share, and ergosearch installed there).
A rerun skips the finished points; any other point runs again, resuming from its latest complete
time directory as `ergosearch run` does (an interrupted sweep goes on where it stopped), or from
t = 0 with force or when the set-up it ran with differs. A failed point is reported with its error
(also in `sweep-error.txt` in its folder) and can be rerun alone (`only`, or `ergosearch run
ROOT/NAME`). At the end the CSV and the figure of `sweep.results` are written.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import sys
import time
import traceback
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.text import Text

from ergosearch.case.folder import Case
from ergosearch.case.layout import CaseLayout
from ergosearch.case.lock import CaseBusy
from ergosearch.case.output import last_time, read_csv
from ergosearch.runtime import cores
from ergosearch.sweep.points import (
    BASE,
    ERROR_FILE,
    LAMBDAS,
    MARKER,
    METHODS,
    Point,
    SweepError,
    check_point_folder,
    ensure_base,
    is_finished,
    make_points,
    point_name,
    prepare_point,
    read_json,
    write_json,
)
from ergosearch.sweep.results import CSV_COLUMNS, CSV_NAME, PNG_NAME, collect, plot, write_csv

__all__ = ["run_sweep", "run_point", "dask_client", "SweepResult", "THREAD_ENV"]


# Threads of the libraries a worker uses: one each, so that N workers on N cores do not fight.
THREAD_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _single_threaded() -> None:
    """One thread for numba, OpenMP and BLAS in this worker (N single-threaded workers on N cores)."""
    if "numba" not in sys.modules:  # the variable is read when numba is imported
        os.environ["NUMBA_NUM_THREADS"] = "1"
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    import numba

    from ergosearch.runtime import configure

    configure()
    numba.set_num_threads(1)  # per thread: the Transport's default (`threads=None`) then uses 1


def run_point(path: str, params: dict, restart: bool) -> dict:
    """Run (or resume) the search of one point in its case folder and write its marker; the task each
    Dask worker runs. Returns the marker, or {'status': 'failed', 'error': ..., 'traceback': ...}."""
    t0 = time.perf_counter()
    case_path = Path(path)
    try:
        _single_threaded()
        from ergosearch.products import write_run_products
        from ergosearch.search.loop import Search
        from ergosearch.search.runsetup import Steps

        done = read_json(case_path / MARKER)
        if done is not None and done.get("status") == "done" and all(done.get(k) == v for k, v in params.items()):
            steps = Steps.of(Case(case_path).settings)
            if steps.finished(last_time(CaseLayout(case_path).metrics)):
                return done  # finished already (a task run twice): never computed again
        case = Case(case_path)
        s = case.settings
        got = {"scale": s["flow"]["scale"], "method": s["control"]["method"], "seed": s["targets"]["seed"],
               "T": s["control"]["duration"]}
        want = {k: params[k] for k in got}
        if got != want:
            raise RuntimeError(f"{case_path}/constant/search.yaml has {got}, the sweep expects {want}")
        search = Search(case, s)
        summary = search.run(restart=restart, products=write_run_products)
        n_steps = search.setup.steps.n_steps
        if summary.steps != n_steps:
            raise RuntimeError(f"the run stopped at step {summary.steps} of {n_steps}")
        timing = CaseLayout(case_path).timing
        total = read_csv(timing)["total"] if timing.is_file() else []
        marker = dict(params, status="done", name=case_path.name, eta=summary.eta, kappa=summary.kappa,
                      detected=summary.detected, outflow=summary.outflow, steps=summary.steps,
                      wall_seconds=time.perf_counter() - t0, step_seconds=float(np.sum(total)),
                      resumed_from=summary.resumed_from, max_step_seconds=summary.max_step_seconds,
                      finished=datetime.now(UTC).isoformat(timespec="seconds"), host=socket.gethostname(),
                      numba_threads=__import__("numba").get_num_threads())
        write_json(case_path / MARKER, marker)
        (case_path / ERROR_FILE).unlink(missing_ok=True)
        return marker
    except Exception as exc:  # reported by the client, with the folder to look in
        tb = traceback.format_exc()
        if "--restart" in str(exc):  # the sweep's way to start a point again
            exc = type(exc)(f"{exc} (for this sweep point: ergosearch sweep --force --only {case_path.name})")
        try:
            (case_path / ERROR_FILE).write_text(tb)
        except OSError:
            pass
        return {"status": "failed", "name": case_path.name, "error": f"{type(exc).__name__}: {exc}", "traceback": tb,
                "wall_seconds": time.perf_counter() - t0}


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
    with LocalCluster(n_workers=workers or cores(), threads_per_worker=1, processes=True, env=dict(THREAD_ENV),
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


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


def run_sweep(lambdas: Sequence[float] = LAMBDAS, methods: Sequence[str] = METHODS, seeds: Sequence[int] = (1,),
              duration: float | None = None, root: str | Path = "cases/sweep", template: str = "cavity",
              overrides: Sequence[str] = (), scheduler: str | None = None, workers: int | None = None,
              force: bool = False, only: Sequence[str] = (), times: Sequence[float] | None = None,
              client: Any = None, console: Console | None = None, report_only: bool = False) -> SweepResult:
    """Build the base case (once), the point cases, run what is not finished on Dask (`client`, or one
    made from `scheduler`/`workers`), then write ROOT/sweep.csv and ROOT/sweep.png."""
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
    _check_root(root, lambdas, methods, seeds, only, force, report_only)
    root.mkdir(parents=True, exist_ok=True)
    info = ensure_base(root, template, list(overrides), force and not only, say, report_only=report_only)
    base = root / BASE
    base_settings = Case(base).settings
    T = float(duration if duration is not None else base_settings["control"]["duration"])
    points = make_points(lambdas, methods, seeds, T, float(base_settings["control"]["dt"]), info["agent_speed"],
                     info["mean_speed"])
    result = SweepResult(root=root, points=points, nominal=info)
    selected = [p for p in points if not only or p.name in only]
    todo: list[tuple[Point, bool]] = []
    if not report_only:
        for p in selected:
            if not force and is_finished(root / p.name, p):
                result.skipped.append(p.name)
                continue
            try:
                prepare_point(root, base, base_settings, p, force)
            except CaseBusy as exc:  # a task of an earlier sweep still writes it
                result.failed[p.name] = str(exc)
                continue
            todo.append((p, False))  # every run resumes: a retried task goes on from its last written time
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
        m = read_json(root / p.name / MARKER)
        if m is not None and is_finished(root / p.name, p):
            result.markers[p.name] = m
    if times is None:
        times = [T / 3, 2 * T / 3, T]
    result.rows = collect(root, points, result.markers, [float(t) for t in times])
    result.csv = write_csv(root / CSV_NAME, result.rows)
    result.png = plot(root / PNG_NAME, result.rows, nominal=info["lambda"]) if result.rows else None
    result.seconds = time.perf_counter() - t_start
    return result


def _check_root(root: Path, lambdas: list[float], methods: list[str], seeds: list[int], only: Sequence[str],
                force: bool, report_only: bool) -> None:
    """Everything a sweep could refuse about its folder, before anything is written: ROOT a file,
    --only naming no point, a point's folder that is not ergosearch's (`check_point_folder`), a
    sweep.csv or sweep.png of anyone else's; with --report-only, a ROOT that does not exist."""
    names = {point_name(lam, m, sd, len(seeds) > 1) for lam in lambdas for m in methods for sd in seeds}
    unknown = [n for n in only if n not in names]
    if unknown:
        raise SweepError(f"--only: {', '.join(unknown)} is not a point of this sweep (points: "
                         f"{', '.join(sorted(names))})")
    if os.path.lexists(root) and not root.is_dir():
        raise SweepError(f"{root}: not a folder (--root: the folder of the sweep's cases)")
    if report_only and not root.is_dir():
        raise SweepError(f"{root}: no such sweep folder; --report-only runs and writes nothing: run the sweep first")
    if not root.is_dir():
        return
    for name in sorted(n for n in names if not only or n in only):
        check_point_folder(root / name, force)
    csv_path, png_path = root / CSV_NAME, root / PNG_NAME
    ours_csv = False
    if os.path.lexists(csv_path):
        try:
            with open(csv_path, newline="") as f:
                ours_csv = not csv_path.is_symlink() and f.readline().startswith(",".join(CSV_COLUMNS[:6]) + ",")
        except (OSError, UnicodeDecodeError):
            ours_csv = False
        if not ours_csv:
            raise SweepError(f"{csv_path}: not a sweep table ergosearch wrote; the sweep writes its {CSV_NAME} there: "
                             "move it away or use another --root")
    if os.path.lexists(png_path) and (png_path.is_symlink() or not png_path.is_file() or not ours_csv):
        raise SweepError(f"{png_path}: not a sweep figure ergosearch drew (no sweep table {CSV_NAME} of its own beside "
                         "it); the sweep draws its figure there: move it away or use another --root")


def _run_on(client: Any, todo: list[tuple[Point, bool]], root: Path, result: SweepResult, console: Console) -> None:
    from distributed import as_completed
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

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
    try:
        _follow(futures, pending, as_completed(list(futures)), root, result, console, columns)
    except BaseException:  # Ctrl-C, a kill of the sweep: its tasks are cancelled, not left running
        client.cancel(list(pending), force=True)
        raise


def _follow(futures: dict, pending: dict, ac: Any, root: Path, result: SweepResult, console: Console,
            columns: tuple) -> None:
    from rich.progress import Progress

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
                    progress.console.print(Text.assemble(
                        ("done", "green"), f"   {p.name:<22} kappa {res['kappa']:.4f}  eta {res['eta']:.4f}  "
                                           f"{res['wall_seconds']:.1f} s"), highlight=False)
                else:
                    result.failed[p.name] = res.get("error", "?")
                    progress.console.print(Text.assemble(
                        ("failed", "bold red"), f" {p.name:<22} {res.get('error')} (see {root / p.name / ERROR_FILE})"),
                        highlight=False)
                progress.advance(cases)
            now = time.perf_counter()
            if now - last_poll > 2.0 or batch:
                last_poll = now
                done_steps = sum(p.steps for f, p in futures.items() if f not in pending)
                for p in pending.values():
                    t = last_time(CaseLayout(root / p.name).metrics)
                    done_steps += min(p.steps, int(round(t / p.dt))) if t is not None else 0
                progress.update(steps, completed=done_steps)
            if not batch:
                time.sleep(0.25)
