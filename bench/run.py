"""ergosearch benchmarks: medians of several runs, printed as a table and written to JSON.

    python bench/run.py [--repeat N] [--only NAME ...] [--load both|quiet|busy] [--out bench/results/bench.json]

Each benchmark times ergosearch and, where there is one, its baseline in the same run. The main
benchmarks (LOADED: the transport kernel, the control step, the cavity scenario, the Unije mission)
run twice in the same run by default: quiet, and with one busy competing process per core that the
benchmark starts and stops itself (bench/load.py); each row under load is named "... [busy]" and
carries `busy_over_quiet`, the ratio of its median to the quiet one's.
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
from pathlib import Path
from typing import Callable

import numpy as np
from rich.console import Console
from rich.table import Table

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.io.foamio import read_field, write_field
from benchcases import case_in
from load import competing_load, cores
from transport import bench_transport
from potential import bench_potential
from step import bench_cavity_scenario, bench_step, bench_unije_mission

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
              "unije_mission": bench_unije_mission}


LOADED = ("transport", "step", "cavity_scenario", "unije_mission")


def _t(seconds: float) -> str:
    return f"{seconds:.3f} s" if seconds >= 1 else f"{1000 * seconds:.3f} ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--only", nargs="*", choices=sorted(BENCHMARKS))
    ap.add_argument("--load", choices=("both", "quiet", "busy"), default="both",
                    help="the main benchmarks quiet, under one busy process per core, or both (default)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "bench.json")
    args = ap.parse_args()
    console = Console()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in args.only or list(BENCHMARKS):
            rep = 3 if name == "init" else args.repeat
            modes = (("quiet", "busy") if args.load == "both" else (args.load,)) if name in LOADED else ("quiet",)
            quiet_rows: list[dict] = []
            for mode in modes:
                with console.status(f"benchmark {name} ({mode})"):
                    if mode == "quiet":
                        rows = BENCHMARKS[name](rep, work)
                    else:
                        with competing_load() as procs:
                            rows = BENCHMARKS[name](rep, work)
                        for k, r in enumerate(rows):  # paired with the quiet run's row in the same place
                            r.update(name=f"{r['name']} [busy]", load=f"{len(procs)} busy processes")
                            if k < len(quiet_rows):
                                r["busy_over_quiet"] = statistics.median(r["seconds"]) / statistics.median(
                                    quiet_rows[k]["seconds"])
                    if mode == "quiet":
                        quiet_rows = rows
                results += rows
    table = Table(title=f"ergosearch benchmarks (median of runs; [busy]: with {cores()} competing busy processes)")
    for col in ("benchmark", "median", "min", "runs", "target", "ok", "busy / quiet"):
        table.add_column(col)
    for r in results:
        r["median_s"] = statistics.median(r["seconds"])
        ok = "" if r["target_s"] is None else ("yes" if r["median_s"] <= r["target_s"] else "NO")
        table.add_row(r["name"], _t(r["median_s"]), _t(min(r["seconds"])), str(len(r["seconds"])),
                      "" if r["target_s"] is None else _t(r["target_s"]), ok,
                      f"{r['busy_over_quiet']:.2f}x" if "busy_over_quiet" in r else "")
    console.print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": platform.machine(),
            "python": platform.python_version(), "cpus": __import__("os").cpu_count()}
    args.out.write_text(json.dumps({"meta": meta, "results": results}, indent=2))
    console.print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
