# SPDX-License-Identifier: GPL-3.0-or-later
"""The leeway acceptance figures (issue 15, point 1) into bench/results/leeway.json: a person in the
water (PIW-1) in still water and a steady 10 m/s wind toward the north, 20 000 targets in a 40 km
square, 6 h; the targets' and m's mean drift and spread against the ensemble moments of the Leeway
equations with the published coefficients (physics.leeway.LeewayClass.displacement_moments; the
test derives the same numbers independently, tests/search/test_leeway_drift.py).

    .venv/bin/python bench/leeway.py        (about 10 s)
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import read_time
from ergosearch.physics.leeway import jibe_rate, leeway_class
from ergosearch.search.loop import Search, effective_settings

ROOT = Path(__file__).resolve().parents[1]
T, WIND, N = 21600.0, 10.0, 20000
SCENARIO = ["domain.size=[40000, 40000]", "domain.obstacles=[]", "mesh.fvm_cell_size=400", "mesh.fem_size=1500",
            "flow.kind=none", "targets.areas=[{kind: gaussian, weight: 1, centre: [20000, 14000], "
            "sigma: [1000, 1000], radius: 0}]", f"targets.count={N}", "agents.count=1", "agents.speed=20",
            "agents.min_turn_radius=200", "agents.clearance=50", "agents.start=[[20000, 1000, 90]]",
            "agents.sensor={kind: gaussian, mu: 0.8, sigma: 30, radius: 30}", "control.dt=60",
            f"control.duration={T}", f"control.write_interval={T}", f"mission.delay={T}", "transport.D=0",
            "leeway.object=PIW-1", f"leeway.wind=[0, {WIND}]"]


def main() -> None:
    obj = leeway_class("PIW-1")
    mean_d, mean_c, var_d, var_c = obj.displacement_moments(WIND, T, jibe_rate(0.04))
    with tempfile.TemporaryDirectory() as tmp:
        c = build_case("cavity", Path(tmp) / "c", SCENARIO)
        case = Case(c.path)
        search = Search(case, effective_settings(case, None, []))
        search.run(restart=True)
        a, b = read_time(case.path, case.mesh, 0.0), read_time(case.path, case.mesh, T)
        areas, xy = case.mesh.cell_areas, case.mesh.cell_centres[:, :2]

        def m_moments(m):
            w = m * areas / np.dot(m, areas)
            cen = w @ xy
            return cen, w @ (xy - cen) ** 2

        (c0, v0), (c1, v1) = m_moments(a.m), m_moments(b.m)
        td = b.arrays["xy"].mean(axis=0) - a.arrays["xy"].mean(axis=0)
        tv = b.arrays["xy"].var(axis=0) - a.arrays["xy"].var(axis=0)
        out = {
            "scenario": "PIW-1, still water, wind 10 m/s toward north, 6 h, 20000 targets, 400 m cells",
            "expected": {"mean_downwind_m": mean_d, "mean_crosswind_m": mean_c, "std_downwind_m": var_d ** 0.5,
                         "std_crosswind_m": var_c ** 0.5},
            "targets": {"mean_downwind_m": float(td[1]), "mean_crosswind_m": float(td[0]),
                        "std_downwind_growth_m": float(tv[1]) ** 0.5, "std_crosswind_growth_m": float(tv[0]) ** 0.5},
            "m": {"mean_downwind_m": float(c1[1] - c0[1]), "mean_crosswind_m": float(c1[0] - c0[0]),
                  "std_mean_axis_growth_m": float(np.mean(v1 - v0)) ** 0.5,
                  "expected_std_mean_axis_m": (0.5 * (var_d + var_c)) ** 0.5},
            "leeway_D_m2_per_s": search.D,
            "command": "python bench/leeway.py",
        }
    dest = ROOT / "bench/results/leeway.json"
    dest.write_text(json.dumps(out, indent=1) + "\n")
    json.dump(out, sys.stdout, indent=1)
    print(f"\nwrote {dest}")


if __name__ == "__main__":
    main()
