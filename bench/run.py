"""ergosearch benchmarks: medians of several runs, printed as a table and written to JSON.

    python bench/run.py [--repeat N] [--only NAME ...] [--load all|both|quiet|busy|runs] [--out FILE]

Each benchmark times ergosearch and, where there is one, its baseline in the same run. The main
benchmarks (LOADED: the transport kernel, the control step, the cavity scenario, the Unije mission)
run three times in the same run by default: quiet; with one busy competing process per core; and
with two other ergosearch runs alongside (the cavity scenario, over and over); the benchmark starts
and stops the load itself (bench/load.py). Rows under load are named "... [busy]" / "... [2 runs]"
and carry `over_quiet`, the ratio of their median to the quiet one's (and `target_ratio`: 2.5 busy,
3 with the runs). The scale benchmarks (bench/scale.py: a 1M-cell mission, 50 UAVs) run quiet.
"""

from __future__ import annotations

from ergosearch.runtime import configure

configure()  # first: the process set-up of a run (single-threaded BLAS), as the CLI has it

import argparse
import json
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from benchcases import case_in
from load import competing_load, competing_runs, cores
from potential import bench_potential
from rich.console import Console
from rich.table import Table
from scale import bench_mission_1m, bench_swarm50
from step import bench_cavity_scenario, bench_step, bench_unije_mission
from transport import bench_transport

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.io.foamio import read_field, write_field

ROOT = Path(__file__).resolve().parents[1]


def timed(fn: Callable[[], object], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_init(repeat: int, work: Path) -> list[dict]:
    rows = []
    for template in ("unije", "cavity"):
        dest = work / f"init-{template}"
        times = timed(lambda: build_case(template, dest, force=True), repeat)
        n = Case(dest).mesh.n_cells
        rows.append({"name": f"init {template} (default size, {n} cells)", "seconds": times,
                     "target_s": 30.0 if template == "unije" else None})
    return rows


def bench_field_io(repeat: int, work: Path) -> list[dict]:
    c = Case(case_in(work, "init-unije"))
    n = c.mesh.n_cells
    m = np.random.default_rng(0).random(n)
    u = np.random.default_rng(1).random((n, 3))
    bnd = {p.name: {"type": "empty" if p.type == "empty" else "zeroGradient"} for p in c.mesh.patches}
    path = work / "field"
    rows = []
    for label, values, comps in (("scalar", m, 1), ("vector", u, 3)):
        w = timed(lambda: write_field(path, values, bnd, [0, 0, 0, 0, 0, 0, 0]), repeat)
        r = timed(lambda: read_field(path, n, components=comps), repeat)
        rows.append({"name": f"write {label} field, binary ({n} cells)", "seconds": w, "target_s": 0.2})
        rows.append({"name": f"read {label} field, binary ({n} cells)", "seconds": r, "target_s": 0.2})
        wa = timed(lambda: write_field(path, values, bnd, [0, 0, 0, 0, 0, 0, 0], binary=False), repeat)
        ra = timed(lambda: read_field(path, n, components=comps), repeat)
        rows.append({"name": f"write {label} field, ascii ({n} cells)", "seconds": wa, "target_s": None})
        rows.append({"name": f"read {label} field, ascii ({n} cells)", "seconds": ra, "target_s": None})
    return rows


BENCHMARKS = {"init": bench_init, "field_io": bench_field_io, "potential": bench_potential, "step": bench_step,
              "cavity_scenario": bench_cavity_scenario, "transport": bench_transport,
              "unije_mission": bench_unije_mission, "swarm50": bench_swarm50, "mission_1m": bench_mission_1m}


LOADED = ("transport", "step", "cavity_scenario", "unije_mission")
LOADS = {"all": ("quiet", "busy", "runs"), "both": ("quiet", "busy"), "quiet": ("quiet",), "busy": ("busy",),
         "runs": ("runs",)}
TAGS = {"busy": ("[busy]", 2.5), "runs": ("[2 runs]", 3.0)}  # label of the rows, target ratio to quiet


def _t(seconds: float) -> str:
    return f"{seconds:.3f} s" if seconds >= 1 else f"{1000 * seconds:.3f} ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--only", nargs="*", choices=sorted(BENCHMARKS))
    ap.add_argument("--load", choices=sorted(LOADS), default="all",
                    help="the main benchmarks quiet, under one busy process per core, with two other ergosearch "
                         "runs, or all three (default; both: quiet and busy)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "bench.json")
    args = ap.parse_args()
    console = Console()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in args.only or list(BENCHMARKS):
            rep = 3 if name == "init" else args.repeat
            modes = LOADS[args.load] if name in LOADED else ("quiet",)
            quiet_rows: list[dict] = []
            for mode in modes:
                with console.status(f"benchmark {name} ({mode})"):
                    if mode == "quiet":
                        rows = BENCHMARKS[name](rep, work)
                        quiet_rows = rows
                    else:
                        load = competing_load() if mode == "busy" else competing_runs(work)
                        with load as procs:
                            rows = BENCHMARKS[name](rep, work)
                        tag, target = TAGS[mode]
                        what = f"{len(procs)} busy processes" if mode == "busy" else f"{len(procs)} ergosearch runs"
                        for k, r in enumerate(rows):  # paired with the quiet run's row in the same place
                            r.update(name=f"{r['name']} {tag}", load=what, target_ratio=target)
                            if k < len(quiet_rows):
                                r["over_quiet"] = statistics.median(r["seconds"]) / statistics.median(
                                    quiet_rows[k]["seconds"])
                                r["ratio_ok"] = r["over_quiet"] <= target
                results += rows
    table = Table(title=f"ergosearch benchmarks (median of runs; [busy]: with {cores()} competing busy processes, "
                        "[2 runs]: with two other ergosearch runs)")
    for col in ("benchmark", "median", "min", "runs", "target", "ok", "/ quiet"):
        table.add_column(col)
    for r in results:
        r["median_s"] = statistics.median(r["seconds"])
        ok = "" if r["target_s"] is None else ("yes" if r["median_s"] <= r["target_s"] else "NO")
        table.add_row(r["name"], _t(r["median_s"]), _t(min(r["seconds"])), str(len(r["seconds"])),
                      "" if r["target_s"] is None else _t(r["target_s"]), ok,
                      f"{r['over_quiet']:.2f}x (<= {r['target_ratio']}x)" if "over_quiet" in r else "")
    console.print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": platform.machine(),
            "python": platform.python_version(), "cpus": __import__("os").cpu_count()}
    args.out.write_text(json.dumps({"meta": meta, "results": results}, indent=2))
    console.print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
