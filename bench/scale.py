"""Benchmarks at scale: the Unije mission on a 10 m finite-volume mesh (about 1M cells) from start
to end, and a swarm of 50 UAVs on the Unije template; time per control step by component (the
run's own postProcessing/timing.csv, or Search.step's), and the peak memory of the process.

Both run in a fresh process (a probe) so that the peak memory is the run's own."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from benchcases import case_in

ROOT = Path(__file__).resolve().parents[1]
COMPONENTS = ("potential", "avoidance", "sensing", "transport", "targets", "total")

TARGET_REALTIME = 20.0        # a whole mission at least 20x faster than real time
TARGET_MEMORY_GB = 4.0        # peak memory of the 1M-cell run
TARGET_PER_CELL = 1.5         # transport cost per cell and substep within 1.5x the 61k mesh's
TARGET_SWARM_STEP_S = 0.020   # a control step with 50 UAVs

_HWM = """
def peak_mb():
    # VmHWM: this process's own peak (ru_maxrss would carry the parent's over fork + exec)
    return float([ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0].split()[1]) / 1024
"""

_MISSION = _HWM + """
import json, statistics, sys, time
from ergosearch.runtime import configure
configure()
from ergosearch.case.folder import Case
from ergosearch.case.output import read_csv
from ergosearch.search.loop import Search
c = Case(sys.argv[1])
t0 = time.perf_counter()
search = Search(c, c.settings)
setup = time.perf_counter() - t0
summary = search.run(restart=True)
wall = time.perf_counter() - t0
tm = read_csv(c.layout.timing)
tr = search.estimator.field.transport
steps = sys.argv[2].split(",")
print(json.dumps({"setup_s": setup, "wall_s": wall, "steps": summary.steps, "T": summary.time, "eta": summary.eta,
                  "kappa": summary.kappa, "cells": c.mesh.n_cells, "peak_mb": peak_mb(),
                  "max_step_s": summary.max_step_seconds,
                  "parallel_share": tr.choice.parallel_calls / max(1, tr.choice.parallel_calls + tr.choice.serial_calls),
                  "median_s": {k: statistics.median(tm[k]) for k in steps}}))
"""


def _probe(code: str, *args: str) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"probe failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_mission_1m(repeat: int, work: Path) -> list[dict]:
    """The whole Unije mission (the template's set-up, 7100 steps) on a 10 m mesh; once (minutes)."""
    case = case_in(work, "unije-10m", "unije", ["mesh.fvm_cell_size=10"])
    r = _probe(_MISSION, str(case), ",".join(COMPONENTS))
    realtime = r["T"] / r["wall_s"]
    per = {k: r["median_s"][k] for k in COMPONENTS}
    parts = ", ".join(f"{k} {1e3 * v:.1f} ms" for k, v in per.items())
    return [{"name": f"whole unije mission on a 10 m mesh ({r['cells']} cells, {r['steps']} steps): "
                     f"{realtime:.0f}x real time (target >= {TARGET_REALTIME:.0f}x), peak memory "
                     f"{r['peak_mb'] / 1024:.2f} GB (target <= {TARGET_MEMORY_GB:.0f}); median step: {parts}; "
                     f"eta {r['eta']:.3f}, kappa {r['kappa']:.3f}",
             "seconds": [r["wall_s"]], "target_s": r["T"] / TARGET_REALTIME, "cells": r["cells"],
             "realtime_factor": realtime, "peak_mb": r["peak_mb"], "memory_ok": r["peak_mb"] <= 1024 * TARGET_MEMORY_GB,
             "setup_s": r["setup_s"], "step_median_s": per, "max_step_s": r["max_step_s"],
             "parallel_share": r["parallel_share"], "eta": r["eta"], "kappa": r["kappa"]}]


_SWARM = _HWM + """
import json, statistics, sys
import numpy as np
from ergosearch.runtime import configure
configure()
sys.path.insert(0, sys.argv[3])
from step import COMPONENTS
from ergosearch.search.audit import ClearanceAudit
from ergosearch.case.folder import Case
from ergosearch.search.loop import Search, effective_settings
c = Case(sys.argv[1])
search = Search(c, effective_settings(c, None, ["mission.delay=0"]))
search.reset()
log = ClearanceAudit(search)
n = search.setup.n_agents
steps = int(sys.argv[2])
per = {k: [] for k in COMPONENTS}
timed = 0
for k in range(steps):
    before = log.before()
    secs = search.step()[1:]
    log.after(before)
    if int(search.mission.flight.astype(bool).sum()) == n:  # all airborne: the swarm's full step
        for name, v in zip(COMPONENTS, secs):
            per[name].append(v)
print(json.dumps({"agents": n, "steps": steps, "timed_steps": len(per["total"]), "peak_mb": peak_mb(),
                  "median_s": {k: statistics.median(v) for k, v in per.items()}, **log.summary()}))
"""


def bench_swarm50(repeat: int, work: Path) -> list[dict]:
    """50 UAVs on the Unije template (mission from t = 0), 150 s of take-offs and then the swarm's
    steps; every arc checked for the clearance to the coast and to every other UAV."""
    case = case_in(work, "unije-50uav", "unije", ["agents.count=50"])
    r = _probe(_SWARM, str(case), str(300 + 100 * repeat), str(ROOT / "bench"))
    per = r["median_s"]
    parts = ", ".join(f"{k} {1e3 * v:.2f} ms" for k, v in per.items())
    d = r["clearance_m"]
    return [{"name": f"control step with 50 UAVs on unije ({r['timed_steps']} steps all airborne): {parts}; closest "
                     f"approach {r['min_agents_m']:.1f} m between UAVs, {r['min_coast_m']:.1f} m to the coast "
                     f"(clearance {d:.0f} m, {r['arcs_checked']} arcs checked, {r['violations']} violations)",
             "seconds": [per["total"]], "target_s": TARGET_SWARM_STEP_S, "agents": r["agents"], "step_median_s": per,
             "peak_mb": r["peak_mb"], "clearance_ok": r["violations"] == 0, **{k: r[k] for k in (
                 "min_agents_m", "min_coast_m", "clearance_m", "arcs_checked", "violations")}}]
