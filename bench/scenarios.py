"""The scenario suite: Unije missions on target layouts nobody tuned, at full size.

    python bench/scenarios.py [--layouts spread,line,...] [--seeds 1,2,3] [--set KEY=VALUE ...]
                              [--tag NAME] [--workers 2] [--root cases/scenarios]

Six layouts of the targets at the loss (lon/lat, fixed before any result was seen), each run on
the Unije template at the paper's size with and without compensation (D = e^2 / (2 t) = 5.04 m^2/s
against `--set transport.D=0`), at three seeds (targets.seed). `--set` applies set-up keys to every
run (e.g. `--set control.potential=single` for the paper's potential). Every run is a case folder
ROOT/<layout>/<comp|none>-s<seed>, a copy of ROOT/<layout>/base (built once per layout by `init`).

Written: bench/results/scenarios[-TAG].csv (a row per run: the end of the mission) and
bench/results/scenarios[-TAG]-summary.csv (mean and sample standard deviation over the seeds of
kappa, eta, the probability detected POS, eta - kappa and POS - kappa), and the acceptance table:
for every spread layout with compensation kappa >= 0.90, |POS - kappa| <= 0.03 and kappa at least
0.02 above the uncompensated runs; the tight group kappa >= 0.99 (means over seeds).
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing as mp
import os
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"

# kind "spread": groups kilometres apart (the acceptance's spread layouts); "tight": one group
LAYOUTS: dict[str, tuple[str, list[dict]]] = {
    # the layout the Unije template first shipped: a main group, a second 4 km south-west, a uniform patch
    "spread": ("spread", [
        {"kind": "gaussian", "weight": 3, "centre": [14.318, 44.655], "sigma": [150.0, 150.0], "radius": 0.0},
        {"kind": "gaussian", "weight": 1, "centre": [14.300, 44.625], "sigma": [250.0, 120.0], "radius": 0.0},
        {"kind": "uniform", "weight": 1,
         "polygon": [[14.330, 44.600], [14.345, 44.600], [14.345, 44.612], [14.330, 44.612]]}]),
    # two equal groups 9 km apart, north and south of the channel
    "far_pair": ("spread", [
        {"kind": "gaussian", "weight": 1, "centre": [14.305, 44.685], "sigma": [150.0, 150.0], "radius": 0.0},
        {"kind": "gaussian", "weight": 1, "centre": [14.345, 44.605], "sigma": [150.0, 150.0], "radius": 0.0}]),
    # a line of debris 6.4 km long across the channel
    "line": ("spread", [
        {"kind": "gaussian", "weight": 1, "centre": [14.295 + 0.01 * k, 44.615 + 0.0125 * k],
         "sigma": [100.0, 100.0], "radius": 0.0} for k in range(5)]),
    # the boat lost at one known position: three groups within 700 m (the template's layout until now)
    "tight": ("tight", [
        {"kind": "gaussian", "weight": 3, "centre": [14.318, 44.655], "sigma": [60.0, 60.0], "radius": 0.0},
        {"kind": "gaussian", "weight": 1, "centre": [14.312, 44.650], "sigma": [60.0, 60.0], "radius": 0.0},
        {"kind": "gaussian", "weight": 1, "centre": [14.324, 44.651], "sigma": [60.0, 60.0], "radius": 0.0}]),
    # two groups a few hundred metres off the coasts of Unije and of Losinj
    "coast": ("spread", [
        {"kind": "gaussian", "weight": 1, "centre": [14.289, 44.672], "sigma": [120.0, 120.0], "radius": 0.0},
        {"kind": "gaussian", "weight": 1, "centre": [14.343, 44.655], "sigma": [120.0, 120.0], "radius": 0.0}]),
    # two groups 900 m inside the open boundaries, south and north
    "boundary": ("spread", [
        {"kind": "gaussian", "weight": 1, "centre": [14.335, 44.578], "sigma": [150.0, 150.0], "radius": 0.0},
        {"kind": "gaussian", "weight": 1, "centre": [14.320, 44.692], "sigma": [150.0, 150.0], "radius": 0.0}]),
}
COMPENSATION = {"comp": [], "none": ["transport.D=0"]}
COLUMNS = ["layout", "kind", "compensation", "seed", "time", "kappa", "eta", "detected", "outflow", "eta_minus_kappa",
           "pos_minus_kappa", "targets_out_at_start", "kappa_of_reachable", "wall_seconds", "potential", "set"]
KAPPA_MIN, POS_TOL, GAIN_MIN, TIGHT_MIN = 0.90, 0.03, 0.02, 0.99


def areas_value(areas: list[dict]) -> str:
    """The target areas as a --set value (YAML flow style)."""
    return yaml.safe_dump(areas, default_flow_style=True, width=10_000).strip()


def build_base(root: Path, layout: str) -> Path:
    """ROOT/<layout>/base: the Unije template with the layout's target areas (built once)."""
    from ergosearch.case.builder import build_case

    base = root / layout / "base"
    marker = base / "scenario.yaml"
    from ergosearch.case.settings import validate
    from ergosearch.case.templates import template_settings

    # the marker pins the layout and the set-up init wrote (a base made before a default changed is rebuilt)
    want = {"layout": layout, "areas": LAYOUTS[layout][1], "template": validate(template_settings("unije"))}
    if marker.is_file() and yaml.safe_load(marker.read_text()) == want:
        return base
    build_case("unije", base, [f"targets.areas={areas_value(LAYOUTS[layout][1])}"], force=True)
    marker.write_text(yaml.safe_dump(want))
    return base


def run_one(job: tuple[str, str, str, int, list[str]]) -> dict:
    """Run one point in its own copy of the layout's base case; the end of its metrics."""
    from ergosearch.runtime import configure

    configure()
    from ergosearch.case.folder import Case
    from ergosearch.search.loop import Search
    from ergosearch.search.runsetup import effective_settings

    root, layout, comp, seed, sets = job
    base = Path(root) / layout / "base"
    path = Path(root) / layout / f"{comp}-s{seed}"
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    for sub in ("0", "constant", "system"):
        shutil.copytree(base / sub, path / sub)
    t0 = time.perf_counter()
    case = Case(path)
    s = effective_settings(case, None, [*COMPENSATION[comp], f"targets.seed={seed}", *sets])
    Search(case, s).run(restart=True)
    (path / "wall_seconds.txt").write_text(f"{time.perf_counter() - t0:.3f}\n")
    return row_of(job)  # the case stays whole: `ergosearch report` draws any of them


def row_of(job: tuple[str, str, str, int, list[str]]) -> dict:
    """The end of one point's run, read from its own postProcessing/metrics.csv and its set-up."""
    from ergosearch.case.output import read_csv

    root, layout, comp, seed, sets = job
    path = Path(root) / layout / f"{comp}-s{seed}"
    m = read_csv(path / "postProcessing" / "metrics.csv")
    used = yaml.safe_load((path / "postProcessing" / "search.yaml").read_text())
    n = int(used["targets"]["count"])
    start = float(used["mission"]["delay"])  # the first take-off
    out_at_start = float(m["targets_out"][int(np.argmin(np.abs(m["time"] - start)))])
    wall = path / "wall_seconds.txt"
    return {"layout": layout, "kind": LAYOUTS[layout][0], "compensation": comp, "seed": seed,
            "time": float(m["time"][-1]), "kappa": float(m["kappa"][-1]), "eta": float(m["eta"][-1]),
            "detected": float(m["detected"][-1]), "outflow": float(m["outflow"][-1]),
            "eta_minus_kappa": float(m["eta"][-1] - m["kappa"][-1]),
            "pos_minus_kappa": float(m["detected"][-1] - m["kappa"][-1]),
            "targets_out_at_start": int(out_at_start),
            "kappa_of_reachable": float(m["kappa"][-1]) * n / max(1.0, n - out_at_start),
            "wall_seconds": float(wall.read_text()) if wall.is_file() else math.nan,
            "potential": used["control"]["potential"], "set": " ".join(sets)}


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    keys = sorted({(r["layout"], r["compensation"]) for r in rows}, key=lambda k: (list(LAYOUTS).index(k[0]), k[1]))
    for layout, comp in keys:
        sel = [r for r in rows if r["layout"] == layout and r["compensation"] == comp]
        row = {"layout": layout, "kind": LAYOUTS[layout][0], "compensation": comp, "seeds": len(sel)}
        for k in ("kappa", "eta", "detected", "eta_minus_kappa", "pos_minus_kappa", "kappa_of_reachable"):
            v = [float(r[k]) for r in sel]
            row[f"{k}_mean"] = statistics.fmean(v)
            row[f"{k}_sd"] = statistics.stdev(v) if len(v) > 1 else 0.0
        out.append(row)
    return out


def acceptance(summary: list[dict]) -> list[tuple[str, bool, str]]:
    by = {(r["layout"], r["compensation"]): r for r in summary}
    checks = []
    for layout, (kind, _) in LAYOUTS.items():
        c, n = by.get((layout, "comp")), by.get((layout, "none"))
        if c is None:
            continue
        if kind == "tight":
            checks.append((f"{layout}: kappa >= {TIGHT_MIN}", c["kappa_mean"] >= TIGHT_MIN, f"{c['kappa_mean']:.3f}"))
            continue
        checks.append((f"{layout}: kappa >= {KAPPA_MIN} with compensation", c["kappa_mean"] >= KAPPA_MIN,
                       f"{c['kappa_mean']:.3f} +- {c['kappa_sd']:.3f}"))
        checks.append((f"{layout}: |POS - kappa| <= {POS_TOL}", abs(c["pos_minus_kappa_mean"]) <= POS_TOL,
                       f"{c['pos_minus_kappa_mean']:+.3f}"))
        if n is not None:
            gain = c["kappa_mean"] - n["kappa_mean"]
            checks.append((f"{layout}: kappa >= uncompensated + {GAIN_MIN}", gain >= GAIN_MIN,
                           f"{c['kappa_mean']:.3f} vs {n['kappa_mean']:.3f} ({gain:+.3f})"))
    return checks


def write_csv(path: Path, rows: list[dict], columns: list[str]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, columns, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k in columns})
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="The scenario suite: Unije layouts nobody tuned, at full size.")
    ap.add_argument("--layouts", default=",".join(LAYOUTS))
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--compensation", default="comp,none")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--tag", default="")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--root", type=Path, default=ROOT / "cases" / "scenarios")
    ap.add_argument("--collect", action="store_true", help="run nothing: the tables from the points' own outputs")
    args = ap.parse_args(argv)
    from ergosearch.runtime import configure

    configure()  # as the CLI: the bases are built as `ergosearch init` builds them (single-threaded BLAS)
    layouts = [x for x in args.layouts.split(",") if x]
    unknown = [x for x in layouts if x not in LAYOUTS]
    if unknown:
        raise SystemExit(f"--layouts: unknown {unknown} (known: {', '.join(LAYOUTS)})")
    seeds = [int(x) for x in args.seeds.split(",") if x]
    comps = [x for x in args.compensation.split(",") if x]
    root = args.root.resolve()
    jobs = [(str(root), lay, comp, sd, list(args.sets)) for lay in layouts for comp in comps for sd in seeds]
    t0 = time.perf_counter()
    rows = []
    if args.collect:
        rows = [row_of(j) for j in jobs]
    else:
        for layout in layouts:
            print(f"base case of {layout} ...", flush=True)
            build_base(root, layout)
        os.environ["NUMBA_NUM_THREADS"] = "1"  # one single-threaded process per core
        with mp.get_context("spawn").Pool(args.workers) as pool:
            for row in pool.imap_unordered(run_one, jobs):
                rows.append(row)
                print(f"{row['layout']:>9} {row['compensation']:>4} s{row['seed']}: kappa {row['kappa']:.3f} eta "
                      f"{row['eta']:.3f} POS {row['detected']:.3f} ({row['wall_seconds']:.0f} s)", flush=True)
    rows.sort(key=lambda r: (list(LAYOUTS).index(r["layout"]), r["compensation"], r["seed"]))
    tag = f"-{args.tag}" if args.tag else ""
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_csv(RESULTS / f"scenarios{tag}.csv", rows, COLUMNS)
    summary = summarise(rows)
    scols = ["layout", "kind", "compensation", "seeds"] + [f"{k}_{s}" for k in (
        "kappa", "eta", "detected", "eta_minus_kappa", "pos_minus_kappa", "kappa_of_reachable") for s in ("mean", "sd")]
    write_csv(RESULTS / f"scenarios{tag}-summary.csv", summary, scols)
    print(f"\n{len(rows)} runs in {time.perf_counter() - t0:.0f} s; --set {' '.join(args.sets) or '(none)'}")
    print(f"{'layout':>9} {'comp':>5} {'kappa':>13} {'eta':>13} {'POS':>13} {'eta-kappa':>10} {'POS-kappa':>10}")
    for r in summary:
        print(f"{r['layout']:>9} {r['compensation']:>5} {r['kappa_mean']:.3f} +- {r['kappa_sd']:.3f} "
              f"{r['eta_mean']:.3f} +- {r['eta_sd']:.3f} {r['detected_mean']:.3f} +- {r['detected_sd']:.3f} "
              f"{r['eta_minus_kappa_mean']:+10.3f} {r['pos_minus_kappa_mean']:+10.3f}  of those in the box at the "
              f"search start: {r['kappa_of_reachable_mean']:.3f}")
    checks = acceptance(summary)
    for text, ok, detail in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {text}: {detail}")
    return 0 if all(ok for _, ok, _ in checks) else 3


if __name__ == "__main__":
    sys.exit(main())
