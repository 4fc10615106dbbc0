"""Benchmark of the built-in transport kernel: one control period (10 substeps) on the unije mesh,
side by side with the paper's way (write m into the case, run scalarTransportFoam for dt, read m
back), and the kernel on 4x and 16x the cells (cost per cell and substep: linear growth)."""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchcases import case_in

from ergosearch.case import openfoam
from ergosearch.case.foamfiles import DIM_M, boundary_m
from ergosearch.case.folder import Case
from ergosearch.io.foamio import write_dict, write_field
from ergosearch.physics.transport import Transport

TARGET_PERIOD_S = 0.010   # one control period of the kernel, 61k cells
TARGET_SPEEDUP = 50.0     # against the scalarTransportFoam round trip
TARGET_MEMORY_MB = 300.0  # the whole process, 61k cells

_MEMORY_PROBE = """
import resource, sys
from ergosearch.runtime import configure
configure()  # the process set-up of a run (as the CLI has it)
import numpy as np
from ergosearch.case.folder import Case
from ergosearch.physics.transport import Transport
c = Case(sys.argv[1])
flux, times = c.fluxes()[0], c.flow_times()
tr = Transport(c.mesh, flux, times, c.D)
m = c.m0
for k in range(20):
    m, _ = tr.step(m, 10800.0 + 3.0 * k, 3.0)
# VmHWM, the peak of this process's own memory: ru_maxrss would carry over the parent's peak
# through fork + exec (Linux keeps it across execve), i.e. measure the benchmark, not the probe
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")]
peak = float(hwm[0].split()[1]) / 1024 if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(peak, tr.nbytes() / 2**20)
"""


def _kernel_times(case: Path, runs: int, snapshots: slice = slice(None), scheme: str = "linear",
                  substeps: int | None = None) -> tuple[list[float], Transport]:
    c = Case(case)
    flux, times = c.fluxes()[0][snapshots], c.flow_times()[snapshots]
    dt = c.settings["control"]["dt"]
    tr = Transport(c.mesh, flux, times, c.D, substeps=substeps, scheme=scheme)
    m = c.m0
    t = float(times[0]) + 0.5 * (float(times[-1]) - float(times[0])) if len(times) > 1 else 0.0
    for k in range(3):  # compile (cached after the first run) and warm up
        m, _ = tr.step(m, t + k * dt, dt)
    out = []
    for k in range(runs):
        t0 = time.perf_counter()
        m, _ = tr.step(m, t + k * dt, dt)
        out.append(time.perf_counter() - t0)
    return out, tr


def _foam_round_trip(case: Path, work: Path, runs: int) -> list[float]:
    """The paper's way, per control period: write m as T, run scalarTransportFoam from 0 to dt with
    deltaT = dt/10 on the case's fluxes (phi written once), read T back."""
    shutil.rmtree(work / "foam-round-trip", ignore_errors=True)  # a second run (under load) starts afresh
    run_case = openfoam.copy_case(case, work / "foam-round-trip")
    c = Case(run_case)
    mesh = c.mesh
    dt = c.settings["control"]["dt"]
    openfoam.prepare_scalar_transport(run_case, c.m0, Case(case).fluxes()[0][0])
    write_dict(run_case / "system/controlDict", "controlDict", {
        "application": "scalarTransportFoam", "startFrom": "startTime", "startTime": 0, "stopAt": "endTime",
        "endTime": dt, "deltaT": dt / (c.settings["transport"]["substeps"] or 10), "writeControl": "runTime",
        "writeInterval": dt, "writeFormat": "binary", "writePrecision": 17, "timeFormat": "general",
        "timePrecision": 8, "runTimeModifiable": False}, location="system")
    m = c.m0
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        write_field(run_case / "0/T", m, boundary_m(mesh), DIM_M, location="0")
        res = openfoam.run(run_case, "scalarTransportFoam")
        if res.returncode != 0:
            raise RuntimeError(f"scalarTransportFoam failed: {res.stdout[-2000:]}")
        m = openfoam.read_T(run_case, dt)
        out.append(time.perf_counter() - t0)
    return out


def _memory(case: Path) -> tuple[float, float]:
    """Peak RSS (MB) of a fresh process that loads the case and runs 20 periods, and the kernel's own arrays (MB)."""
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))}
    res = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(case)], capture_output=True, text=True,
                         cwd=root, env=env, check=True)
    rss, own = map(float, res.stdout.split())
    return rss, own


def bench_transport(repeat: int, work: Path) -> list[dict]:
    rows = []
    base = case_in(work, "init-unije")
    runs = max(20, 4 * repeat)
    k61, tr = _kernel_times(base, runs)
    n0 = tr.n_cells
    per_cell = statistics.median(k61) / (n0 * tr.last_substeps)
    rss, own = _memory(base)
    rows.append({"name": f"transport kernel (linear): one control period (10 substeps), unije, {n0} cells, {tr.kernel} "
                         f"kernel; {1e9 * per_cell:.1f} ns per cell and substep; peak memory {rss:.0f} MB "
                         f"(target {TARGET_MEMORY_MB:.0f}; kernel arrays {own:.0f} MB)",
                 "seconds": k61, "target_s": TARGET_PERIOD_S, "cells": n0, "ns_per_cell_substep": 1e9 * per_cell,
                 "memory_mb": rss, "kernel_mb": own, "memory_ok": rss <= TARGET_MEMORY_MB})
    # the default scheme: weno5 with as many substeps as its Courant limit needs, and at the paper's 10
    w_auto, trw = _kernel_times(base, runs, scheme="weno5")
    rows.append({"name": f"transport kernel (weno5, the default): one control period ({trw.last_substeps} substep(s) "
                         f"by its Courant limit), unije, {n0} cells",
                 "seconds": w_auto, "target_s": TARGET_PERIOD_S, "cells": n0, "substeps": trw.last_substeps})
    w10, trw = _kernel_times(base, runs, scheme="weno5", substeps=10)
    pw = statistics.median(w10) / (n0 * trw.last_substeps)
    rows.append({"name": f"transport kernel (weno5): one control period at 10 substeps; {1e9 * pw:.1f} ns per cell "
                         f"and substep ({pw / per_cell:.2f}x linear's)",
                 "seconds": w10, "target_s": None, "cells": n0, "ns_per_cell_substep": 1e9 * pw})
    if openfoam.available():
        foam = _foam_round_trip(base, work, max(3, repeat))
        speedup = statistics.median(foam) / statistics.median(k61)
        rows.append({"name": f"scalarTransportFoam round trip: write T, run dt (10 steps), read T, {n0} cells",
                     "seconds": foam, "target_s": None})
        rows.append({"name": f"transport kernel vs scalarTransportFoam: {speedup:.0f}x faster (target "
                             f"{TARGET_SPEEDUP:.0f}x: kernel <= round trip / {TARGET_SPEEDUP:.0f})",
                     "seconds": k61, "target_s": statistics.median(foam) / TARGET_SPEEDUP, "speedup": speedup})
    for factor, size in ((4, 20), (16, 10)):
        # two flow snapshots (0 and 1800 s) instead of 13: the same kernel work, a quicker init
        case = case_in(work, f"init-unije-{size}m", "unije", [f"mesh.fvm_cell_size={size}", "flow.duration=1800"])
        times, trk = _kernel_times(case, max(5, repeat), slice(0, 2))  # two snapshots keep memory moderate
        pc = statistics.median(times) / (trk.n_cells * trk.last_substeps)
        rows.append({"name": f"transport kernel: {factor}x cells ({trk.n_cells}), one control period; "
                             f"{1e9 * pc:.1f} ns per cell and substep ({pc / per_cell:.2f}x the 61k mesh's)",
                     "seconds": times, "target_s": None, "cells": trk.n_cells, "ns_per_cell_substep": 1e9 * pc})
    return rows


if __name__ == "__main__":
    from ergosearch.runtime import configure

    configure()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        result = bench_transport(int(sys.argv[1]) if len(sys.argv) > 1 else 5, Path(tmp))
    for r in result:
        print(f"{statistics.median(r['seconds']):10.5f} s  {r['name']}")
