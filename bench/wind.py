# SPDX-License-Identifier: GPL-3.0-or-later
"""The acceptance of an honest eta in the wind, into bench/results/wind.json (and one CSV per run).

Fixed before any result was seen (issue "An honest eta in the wind"):

- search: the Unije template at full size, leeway.object PIW-1, leeway.wind [6.0, -4.0] (7.2 m/s),
  targets.seed 1, 2, 3; compensated (the template's D + the leeway's members) and with no
  compensation at all (transport.D=0). Per run: kappa, POS (the detected share of m), eta and the
  share that left at T; max |POS - kappa| over every row of metrics.csv and within each flight.
  Pass: max |POS - kappa| <= 0.02 in every seed; compensated kappa - uncompensated kappa >= 0.05
  (mean over the seeds).
- covariance: the same case without flights (mission.delay = T), 20 000 targets, written every
  1800 s, and bench/leeway.py's 40 km square in still water (10 m/s wind): at every written time
  the 2x2 covariance of m against that of the targets still in the water, relative error
  |C_m - C_targets|_F / |C_targets|_F. Pass: <= 0.05 at every written time (the first 1800 s,
  where both are the initial spread, included).

    .venv/bin/python bench/wind.py [--only search|covariance] [--seeds 1 2 3] [--out NAME] [--set KEY=VALUE]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import read_time, written_times
from ergosearch.domain.terms import WATER
from ergosearch.search.loop import Search, effective_settings
from ergosearch.search.mission import flights

ROOT = Path(__file__).resolve().parents[1]
WIND = ["leeway.object=PIW-1", "leeway.wind=[6.0, -4.0]"]
SQUARE = ["domain.size=[40000, 40000]", "domain.obstacles=[]", "mesh.fvm_cell_size=400", "mesh.fem_size=1500",
          "flow.kind=none", "targets.areas=[{kind: gaussian, weight: 1, centre: [20000, 14000], "
          "sigma: [1000, 1000], radius: 0}]", "targets.count=20000", "agents.count=1", "agents.speed=20",
          "agents.min_turn_radius=200", "agents.clearance=50", "agents.start=[[20000, 1000, 90]]",
          "agents.sensor={kind: gaussian, mu: 0.8, sigma: 30, radius: 30}", "control.dt=60",
          "control.duration=21600", "control.write_interval=1800", "mission.delay=21600",
          "transport.D=0.5", "targets.sigma=7.745966692414834",  # sqrt(2 D dt): the targets' share of D
          "leeway.object=PIW-1", "leeway.wind=[0, 10.0]"]
POS_TOL, GAIN_MIN, COV_TOL = 0.02, 0.05, 0.05


def _run(template: str, sets: list[str], work: Path, name: str) -> tuple[Case, Search, float]:
    c = build_case(template, work / name, sets)
    case = Case(c.path)
    search = Search(case, effective_settings(case, None, []))
    t0 = time.perf_counter()
    search.run(restart=True)
    return case, search, time.perf_counter() - t0


def _metrics(case: Case) -> list[dict]:
    with (case.path / "postProcessing" / "metrics.csv").open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def search_run(seed: int, compensated: bool, work: Path, extra: list[str] = ()) -> dict:
    sets = WIND + [f"targets.seed={seed}"] + ([] if compensated else ["transport.D=0"]) + list(extra)
    case, search, wall = _run("unije", sets, work, f"s{seed}{'c' if compensated else 'n'}")
    rows = _metrics(case)
    gap = np.array([r["detected"] - r["kappa"] for r in rows])
    times = np.array([r["time"] for r in rows])
    s = search.setup.settings
    per_flight = []
    for f in flights(s["mission"], float(s["control"]["duration"])):
        inside = (times >= f.takeoff) & (times <= f.landing)
        last = rows[int(np.flatnonzero(inside)[-1])]
        per_flight.append({"flight": f.number, "max_abs_pos_minus_kappa": float(np.abs(gap[inside]).max()),
                           "kappa_at_landing": last["kappa"], "pos_at_landing": last["detected"]})
    end = rows[-1]
    return {"seed": seed, "compensated": compensated, "kappa": end["kappa"], "pos": end["detected"],
            "eta": end["eta"], "outflow": end["outflow"], "max_abs_pos_minus_kappa": float(np.abs(gap).max()),
            "at_time_s": float(times[int(np.abs(gap).argmax())]), "flights": per_flight,
            "diffusion": search.setup.diffusion.describe(), "wall_s": wall}


def search_targets(sets: list[str]) -> int:
    """The targets of the search runs: the template's 1000 unless a --set says."""
    counts = [int(x.split("=", 1)[1]) for x in sets if x.startswith("targets.count=")]
    return counts[-1] if counts else 1000


def _cov(xy: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    return np.cov(xy.T, aweights=w, bias=True)


def covariance_run(template: str, sets: list[str], work: Path, name: str) -> dict:
    case, search, wall = _run(template, sets, work, name)
    mesh = case.mesh
    xy, areas = mesh.cell_centres[:, :2], mesh.cell_areas
    rows = []
    for t, _ in written_times(case.path):
        st = read_time(case.path, mesh, t)
        tg = st.arrays["xy"][st.arrays["status"] == WATER]
        ct, cm = _cov(tg), _cov(xy, st.m * areas)
        rows.append({"time_s": t, "targets_in_water": int(len(tg)),
                     "rel_error": float(np.linalg.norm(cm - ct) / np.linalg.norm(ct)),
                     "targets_cov_m2": ct.tolist(), "m_cov_m2": cm.tolist()})
    return {"case": name, "diffusion": search.setup.diffusion.describe(), "times": rows,
            "max_rel_error": max(r["rel_error"] for r in rows), "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["search", "covariance"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--out", default="wind.json")
    ap.add_argument("--set", action="append", default=[], dest="sets",
                    help="a diagnostic beside the acceptance (e.g. targets.count=20000: kappa's sampling error "
                         "sqrt(k (1 - k) / N) is 0.016 with the template's 1000 targets); with it, compensated runs only")
    a = ap.parse_args(argv)
    out: dict = {"command": "python bench/wind.py " + " ".join(argv or sys.argv[1:]),
                 "thresholds": {"max_abs_pos_minus_kappa": POS_TOL, "compensation_gain_min": GAIN_MIN,
                                "covariance_rel_error": COV_TOL}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if a.only in (None, "covariance"):
            out["covariance"] = [
                covariance_run("cavity", SQUARE, work, "square"),
                covariance_run("unije", WIND + ["targets.count=20000", "mission.delay=21300",
                                                "control.write_interval=1800"], work, "unije-no-flights")]
            print(json.dumps([(c["case"], c["max_rel_error"]) for c in out["covariance"]]), flush=True)
        if a.only in (None, "search"):
            runs = []
            for seed in a.seeds:
                for comp in ((True,) if a.sets else (True, False)):
                    runs.append(search_run(seed, comp, work, a.sets))
                    r = runs[-1]
                    print(f"seed {seed} {'with' if comp else 'without'} compensation: kappa {r['kappa']:.3f} "
                          f"POS {r['pos']:.3f} eta {r['eta']:.3f} max|POS-kappa| {r['max_abs_pos_minus_kappa']:.3f} "
                          f"({r['wall_s']:.0f} s)", flush=True)
            out["search"] = runs
            comp = [r for r in runs if r["compensated"]]
            none = [r for r in runs if not r["compensated"]]
            n = len(comp)
            out["summary"] = {
                "max_abs_pos_minus_kappa": max(r["max_abs_pos_minus_kappa"] for r in comp),
                "mean_kappa": float(np.mean([r["kappa"] for r in comp])), "pos": comp[0]["pos"],
                "kappa_sampling_error": float(np.sqrt(np.mean([r["kappa"] * (1 - r["kappa"]) for r in comp]) /
                                                      search_targets(a.sets) / n)),
            }
            if none:
                out["summary"]["compensation_gain_kappa"] = float(np.mean([r["kappa"] for r in comp])
                                                                  - np.mean([r["kappa"] for r in none]))
            out["sets"] = a.sets
    ok = []
    if "summary" in out:
        ok += [out["summary"]["max_abs_pos_minus_kappa"] <= POS_TOL,
               out["summary"].get("compensation_gain_kappa", GAIN_MIN) >= GAIN_MIN]
    if "covariance" in out:
        ok += [c["max_rel_error"] <= COV_TOL for c in out["covariance"]]
    out["pass"] = all(ok)
    dest = ROOT / "bench/results" / a.out
    dest.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out.get("summary", {}), indent=1))
    print(f"pass: {out['pass']}; wrote {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
