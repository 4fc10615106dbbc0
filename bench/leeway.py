# SPDX-License-Identifier: GPL-3.0-or-later
"""The leeway acceptance figures (issue 15, point 1) into bench/results/leeway.json: a person in the
water (PIW-1) in still water and a steady 10 m/s wind toward the north, 20 000 targets in a 40 km
square, 6 h; the targets' and m's mean drift and spread against the ensemble moments of the Leeway
equations with the published coefficients (physics.leeway.LeewayClass.displacement_moments; the
test derives the same numbers independently, tests/search/test_leeway_drift.py); and the file of the real
OpenDrift Leeway model in tests/data/opendrift/ (2000 PIW-1 objects, the same wind, a 0.1 m/s current):
its ensemble's statistics after 6 h on the WGS84 ellipsoid, and how far from OpenDrift's positions
ergosearch's equations put the objects that kept their side (tests/io/test_opendrift_leeway_file.py).

    .venv/bin/python bench/leeway.py        (about 10 s)
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyproj
import xarray as xr

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import read_time
from ergosearch.physics.leeway import LeewayEnsemble, jibe_rate, leeway_class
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


OPENDRIFT_FILE = ROOT / "tests/data/opendrift/leeway_piw1.nc"
LON0, LAT0 = 14.33, 44.64  # its seeding point


def opendrift_comparison() -> dict:
    """The real OpenDrift file's 6 h statistics (m on the ellipsoid) and ergosearch's miss per object."""
    geod = pyproj.Geod(ellps="WGS84")
    with xr.open_dataset(OPENDRIFT_FILE) as ds:
        lon, lat = ds.lon.values.astype(float), ds.lat.values.astype(float)
        slope = ds.crosswind_slope.values.astype(float)
        coef = {k: ds[v].values[:, 0].astype(float) for k, v in (
            ("eps_d", "downwind_eps"), ("eps_c", "crosswind_eps"), ("cw_slope", "crosswind_slope"),
            ("cw_offset", "crosswind_offset"), ("side", "orientation"))}
        version = str(ds.attrs.get("opendrift_version", "?"))
    n = len(lon)
    end_lon, end_lat = lon[:, -1], lat[:, -1]
    dy = geod.inv(np.full(n, LON0), np.full(n, LAT0), np.full(n, LON0), end_lat)[2] * np.sign(end_lat - LAT0)
    dx = geod.inv(np.full(n, LON0), end_lat, end_lon, end_lat)[2] * np.sign(end_lon - LON0)
    steady = np.all(slope == slope[:, :1], axis=1)
    ens = LeewayEnsemble.from_particles(leeway_class("PIW-1"), coef, np.arange(n), 0.04)
    v = ens.velocity(np.arange(n), np.tile([0.0, WIND], (n, 1))) + np.array([0.1, 0.0])
    de, dn = T * v[:, 0], T * v[:, 1]
    elon, elat, _ = geod.fwd(np.full(n, LON0), np.full(n, LAT0), np.degrees(np.arctan2(de, dn)), np.hypot(de, dn))
    miss = geod.inv(elon, elat, end_lon, end_lat)[2][steady]
    return {"file": str(OPENDRIFT_FILE.relative_to(ROOT)), "opendrift_version": version, "objects": n,
            "mean_downwind_m": float(dy.mean()), "mean_east_m": float(dx.mean()),
            "std_downwind_m": float(dy.std()), "std_crosswind_m": float(dx.std()),
            "objects_that_kept_their_side": int(steady.sum()),
            "ergosearch_miss_median_m": float(np.median(miss)), "ergosearch_miss_p95_m": float(np.percentile(miss, 95))}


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
            "opendrift": opendrift_comparison(),
            "command": "python bench/leeway.py",
        }
    dest = ROOT / "bench/results/leeway.json"
    dest.write_text(json.dumps(out, indent=1) + "\n")
    json.dump(out, sys.stdout, indent=1)
    print(f"\nwrote {dest}")


if __name__ == "__main__":
    main()
