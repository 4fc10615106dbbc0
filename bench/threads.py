"""Which threading wins, quiet and under load: the control step on the unije template (its parts)
and one weno5 transport period, in a fresh process per configuration (numba's threading layer,
its thread count and OpenMP's wait policy are fixed at process start), quiet and with one busy
competing process per core.

    python bench/threads.py [--steps N] [--out bench/results/threads.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from load import competing_load

ROOT = Path(__file__).resolve().parents[1]
COMPONENTS_TIMED = ("potential", "avoidance", "sensing", "transport", "targets", "total")

# name -> environment of the probe process
# name -> (environment of the probe process, way forced: "parallel", "serial" or None for ergosearch's choice)
CONFIGS = {
    "threads always, omp (numba's default layer here)": ({"NUMBA_THREADING_LAYER": "omp"}, "parallel"),
    "threads always, omp, OMP_WAIT_POLICY=passive": ({"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": "passive"},
                                                     "parallel"),
    "threads always, workqueue": ({"NUMBA_THREADING_LAYER": "workqueue"}, "parallel"),
    "one thread always": ({}, "serial"),
    "ergosearch: the faster way, measured as it runs (default)": ({}, None),
}

_PROBE = """
import json, statistics, sys
from ergosearch.runtime import configure
configure()
sys.path.insert(0, sys.argv[3])
from ergosearch.physics.threads import ThreadChoice
if sys.argv[4] != "none":
    ThreadChoice.pick = lambda self, way=sys.argv[4] == "parallel": way and self.n_threads > 1
from step import COMPONENTS
from ergosearch.case.folder import Case
from ergosearch.search.loop import Search, effective_settings
c = Case(sys.argv[1])
search = Search(c, effective_settings(c, None, ["mission.delay=0"]))
search.reset()
for _ in range(20):
    search.step()
per = {k: [] for k in COMPONENTS}
for _ in range(int(sys.argv[2])):
    for k, v in zip(COMPONENTS, search.step()[1:]):
        per[k].append(v)
import numba
ch = search.estimator.field.transport.choice
print(json.dumps({k: statistics.median(v) for k, v in per.items()} | {"layer": numba.threading_layer(),
      "threads": ch.n_threads, "parallel_share": ch.parallel_calls / max(1, ch.parallel_calls + ch.serial_calls)}))
"""


def probe(case: Path, steps: int, env: dict, way: str | None) -> dict:
    full = {k: v for k, v in os.environ.items() if k not in ("NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS",
                                                              "OMP_WAIT_POLICY", "ERGOSEARCH_THREADS")}
    full.update(env, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    res = subprocess.run([sys.executable, "-c", _PROBE, str(case), str(steps), str(ROOT / "bench"), way or "none"],
                         capture_output=True, text=True, env=full, check=True, cwd=ROOT)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "threads.json")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "bench"))
    from benchcases import case_in

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        case = case_in(Path(tmp), "init-unije")
        probe(case, 5, {}, None)  # compile and cache the kernels once
        for name, (env, way) in CONFIGS.items():
            quiet = probe(case, args.steps, env, way)
            with competing_load() as procs:
                busy = probe(case, args.steps, env, way)
            rows.append({"config": name, "env": env, "way": way or "measured", "quiet": quiet, "busy": busy,
                         "load": f"{len(procs)} busy processes",
                         "busy_over_quiet": {k: busy[k] / quiet[k] for k in COMPONENTS_TIMED}})
            r = rows[-1]
            print(f"{name:45s} step {1e3 * quiet['total']:6.2f} ms quiet, {1e3 * busy['total']:6.2f} ms busy "
                  f"({r['busy_over_quiet']['total']:.2f}x); transport {1e3 * quiet['transport']:.2f} / "
                  f"{1e3 * busy['transport']:.2f}; potential {1e3 * quiet['potential']:.2f} / {1e3 * busy['potential']:.2f}; "
                  f"in parallel {quiet['parallel_share']:.0%} / {busy['parallel_share']:.0%}",
                  flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M:%S"), "steps": args.steps, "rows": rows},
                                   indent=2))
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
