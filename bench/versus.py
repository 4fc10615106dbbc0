# SPDX-License-Identifier: GPL-3.0-or-later
"""This code against an earlier commit, in the same minutes: bench/run.py's quiet benchmarks of both,
alternating, and in turn first (base, this; this, base; ...), so that the machine's drift falls on both alike.

    .venv/bin/python bench/versus.py REV [--only step cavity_scenario] [--rounds 2] [--out FILE]

REV is checked out into a temporary git worktree and run with this venv (PYTHONPATH puts its package
first). Writes the medians of each benchmark per side and their ratio (this / base) to JSON
(default bench/results/versus-REV.json)."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bench(tree: Path, only: list[str], out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, str(tree / "bench/run.py"), "--only", *only, "--load", "quiet", "--out", str(out)],
                   check=True, cwd=tree, env=env, stdout=subprocess.DEVNULL)
    rows = json.loads(out.read_text())
    rows = rows.get("results", rows) if isinstance(rows, dict) else rows
    return {r["name"]: float(r["median_s"]) for r in rows if "median_s" in r}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rev")
    ap.add_argument("--only", nargs="+", default=["step", "cavity_scenario"])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    sha = subprocess.run(["git", "rev-parse", "--short", a.rev], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    runs: dict[str, list[dict]] = {"base": [], "this": []}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", str(base), sha], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            for k in range(a.rounds):
                order = (("base", base), ("this", ROOT)) if k % 2 == 0 else (("this", ROOT), ("base", base))
                for side, tree in order:
                    runs[side].append(_bench(tree, a.only, Path(tmp) / f"{side}{k}.json"))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, capture_output=True)
    names = sorted(set(runs["base"][0]) & set(runs["this"][0]))
    out = {"base": sha, "this": head, "rounds": a.rounds, "command": " ".join(["python bench/versus.py", *sys.argv[1:]]),
           "benchmarks": {}}
    for n in names:
        b = sorted(r[n] for r in runs["base"])
        t = sorted(r[n] for r in runs["this"])
        mb, mt = statistics.median(b), statistics.median(t)
        out["benchmarks"][n] = {"base_median_s": mb, "this_median_s": mt, "this_over_base": mt / mb,
                                "base_runs_s": b, "this_runs_s": t}
    dest = a.out or ROOT / f"bench/results/versus-{sha}.json"
    dest.write_text(json.dumps(out, indent=1) + "\n")
    for n, v in out["benchmarks"].items():
        print(f"{n:55s} base {v['base_median_s']:.4g} s  this {v['this_median_s']:.4g} s  x{v['this_over_base']:.3f}")
    print(f"wrote {dest}")


if __name__ == "__main__":
    main()
