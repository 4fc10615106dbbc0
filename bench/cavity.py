"""Scenario 1 at the paper's size: the dynamic method against the static baseline, with each potential.

    python bench/cavity.py [--seeds 1] [--root cases/cavity-study]

Builds the cavity template once (the paper's flow: simpleFoam k-omega SST, shipped), then runs
dynamic and static with control.potential two_scale (the default) and single (the paper's), and
writes bench/results/cavity.csv: kappa, eta and the probability detected at t = 300, 600 and 900 s,
the ratio kappa dynamic / static, and the largest |eta - kappa| over the run.
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing as mp
import os
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TIMES = (300.0, 600.0, 900.0)


def run_one(job: tuple[str, str, str, int]) -> dict:
    from ergosearch.runtime import configure

    configure()
    from ergosearch.case.folder import Case
    from ergosearch.case.output import read_csv
    from ergosearch.search.loop import Search
    from ergosearch.search.runsetup import effective_settings

    base, method, potential, seed = job
    path = Path(base).parent / f"{method}-{potential}-s{seed}"
    shutil.rmtree(path, ignore_errors=True)
    shutil.copytree(base, path, ignore=shutil.ignore_patterns("postProcessing", "[1-9]*"))
    c = Case(path)
    Search(c, effective_settings(c, method, [f"control.potential={potential}", f"targets.seed={seed}"])).run(
        restart=True)
    m = read_csv(c.layout.metrics)
    out = {"method": method, "potential": potential, "seed": seed,
           "max_abs_eta_minus_kappa": float(np.abs(m["eta"] - m["kappa"]).max())}
    for t in TIMES:
        i = int(np.argmin(np.abs(m["time"] - t)))
        out.update({f"kappa_{t:g}": float(m["kappa"][i]), f"eta_{t:g}": float(m["eta"][i]),
                    f"detected_{t:g}": float(m["detected"][i])})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="The cavity scenario: dynamic against static, both potentials.")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--root", type=Path, default=ROOT / "cases" / "cavity-study")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    from ergosearch.runtime import configure

    configure()  # as the CLI: the bases are built as `ergosearch init` builds them (single-threaded BLAS)
    from ergosearch.case.builder import build_case

    root = args.root.resolve()
    base = build_case("cavity", root / "base", force=True).path
    seeds = [int(s) for s in args.seeds.split(",") if s]
    jobs = [(str(base), m, p, s) for p in ("two_scale", "single") for m in ("dynamic", "static") for s in seeds]
    os.environ["NUMBA_NUM_THREADS"] = "1"
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = pool.map(run_one, jobs)
    by = {(r["method"], r["potential"], r["seed"]): r for r in rows}
    for r in rows:
        st = by[("static", r["potential"], r["seed"])]
        for t in TIMES:
            r[f"ratio_{t:g}"] = r[f"kappa_{t:g}"] / st[f"kappa_{t:g}"]
    cols = ["method", "potential", "seed"] + [f"{k}_{t:g}" for t in TIMES for k in ("kappa", "eta", "detected",
                                                                                     "ratio")] + \
        ["max_abs_eta_minus_kappa"]
    out = ROOT / "bench" / "results" / "cavity.csv"
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    for r in rows:
        print(f"{r['method']:>8} {r['potential']:>9} s{r['seed']}: kappa " +
              " ".join(f"{r[f'kappa_{t:g}']:.3f}" for t in TIMES) + "  ratio " +
              " ".join(f"{r[f'ratio_{t:g}']:.2f}" for t in TIMES) + f"  max|eta-kappa| {r['max_abs_eta_minus_kappa']:.3f}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
