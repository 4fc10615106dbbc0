# SPDX-License-Identifier: GPL-3.0-or-later
"""The leeway acceptance figures (issue 15, point 1) into bench/results/leeway.json: a person in the
water (PIW-1) in still water and a steady 10 m/s wind toward the north, 20 000 targets in a 40 km
square, 6 h; the targets' and m's mean drift and spread against the ensemble moments of the Leeway
equations with the published coefficients (physics.leeway.LeewayClass.displacement_moments; the
test derives the same numbers independently, tests/search/test_leeway_drift.py); and the file of the real
OpenDrift Leeway model in tests/data/opendrift/ (2000 PIW-1 objects, the same wind, a 0.1 m/s current):
its ensemble's statistics after 6 h on the WGS84 ellipsoid, and how far from OpenDrift's positions
ergosearch's equations put the objects that kept their side (tests/io/test_opendrift_leeway_file.py).
The members' study: m as 1, 2, 3, 4 classes per axis (2, 8, 18, 32 members): its covariance against
the targets' every 30 min, and what a member costs in the control step on the Unije template.

    .venv/bin/python bench/leeway.py        (a few minutes)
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
from ergosearch.case.output import read_time, written_times
from ergosearch.physics.leeway import LeewayEnsemble, jibe_rate, leeway_class
from ergosearch.search.loop import Search, effective_settings

ROOT = Path(__file__).resolve().parents[1]
T, WIND, N = 21600.0, 10.0, 20000
D_SET = 0.5  # m^2/s, the set-up's D (D = 0 would turn all compensation off), the targets' Brownian error alike
SCENARIO = ["domain.size=[40000, 40000]", "domain.obstacles=[]", "mesh.fvm_cell_size=400", "mesh.fem_size=1500",
            "flow.kind=none", "targets.areas=[{kind: gaussian, weight: 1, centre: [20000, 14000], "
            "sigma: [1000, 1000], radius: 0}]", f"targets.count={N}", "agents.count=1", "agents.speed=20",
            "agents.min_turn_radius=200", "agents.clearance=50", "agents.start=[[20000, 1000, 90]]",
            "agents.sensor={kind: gaussian, mu: 0.8, sigma: 30, radius: 30}", "control.dt=60",
            f"control.duration={T}", f"control.write_interval={T / 12}", f"mission.delay={T}", f"transport.D={D_SET}",
            f"targets.sigma={(2 * D_SET * 60) ** 0.5}", "leeway.object=PIW-1", f"leeway.wind=[0, {WIND}]"]
CLASSES = (1, 2, 3, 4)  # the members' classes per axis the study runs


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


def _moments(m: np.ndarray, xy: np.ndarray, areas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = m * areas / np.dot(m, areas)
    cen = w @ xy
    d = xy - cen
    return cen, (w[:, None, None] * np.einsum("ci,cj->cij", d, d)).sum(axis=0)


def square_run(tmp: Path, classes: int) -> dict:
    """The 40 km square with `classes` x `classes` classes per slope: m's mean and covariance against
    the 20 000 targets' at every written time (every 30 min)."""
    c = build_case("cavity", tmp / f"c{classes}", SCENARIO + [f"leeway.classes={classes}"])
    case = Case(c.path)
    search = Search(case, effective_settings(case, None, []))
    search.run(restart=True)
    areas, xy = case.mesh.cell_areas, case.mesh.cell_centres[:, :2]
    rows = []
    for t, _ in written_times(case.path):
        st = read_time(case.path, case.mesh, t)
        cen, cov = _moments(st.m, xy, areas)
        txy = st.arrays["xy"]
        tc = np.cov(txy.T, bias=True)
        rows.append({"time_s": t, "rel_cov_error": float(np.linalg.norm(cov - tc) / np.linalg.norm(tc)),
                     "mean_miss_m": float(np.linalg.norm(cen - txy.mean(axis=0)))})
    return {"classes": classes, "members": len(search.setup.forcing.members.members),
            "diffusion": search.setup.diffusion.describe(), "times": rows,
            "max_rel_cov_error": max(r["rel_cov_error"] for r in rows[1:]), "search": search}


def member_cost(classes: int, cycles: int = 30) -> dict:
    """The control step on the Unije template (60k cells, weno5, 5 UAVs, 1000 targets) with the PIW-1
    members of `classes` classes in a 7.2 m/s wind, flying from the start (mission.delay=0) and at the
    first take-off of the template (3 h: the members' D has grown): the mean over whole transport
    periods (the members move every 20th step, so the median step would leave their transport out),
    seconds of the whole step and of the transport, and the transport per member and period."""
    out = {"classes": classes}
    for name, start in (("from_loss", 0.0), ("at_3h", 10800.0)):
        with tempfile.TemporaryDirectory() as tmp:
            c = build_case("unije", Path(tmp) / "u", ["leeway.object=PIW-1", "leeway.wind=[6.0, -4.0]",
                                                       f"leeway.classes={classes}", f"mission.delay={start}"])
            case = Case(c.path)
            search = Search(case, effective_settings(case, None, []))
            search.reset()
            field = search.estimator.field
            every = field.every
            if start:  # drift to the take-off without flying or timing (the transport as the run moves it)
                while search.t < start - 1e-9:
                    field.advance(search.t, search.setup.steps.dt)
                    search.t += search.setup.steps.dt
                    search.k += 1
            for _ in range(2 * every + 20):  # warm-up: kernels, caches, all agents airborne
                search.step()
            rows = [search.step() for _ in range(cycles * every)]
        k = len(field.members)
        tr = float(np.mean([r.transport for r in rows]))
        out[name] = {"members": k, "every_steps": every, "mean_step_s": float(np.mean([r.total for r in rows])),
                     "mean_transport_s": tr, "transport_per_member_and_period_s": tr * every / k,
                     "median_step_s": float(np.median([r.total for r in rows]))}
    return out


def main() -> None:
    obj = leeway_class("PIW-1")
    mean_d, mean_c, var_d, var_c = obj.displacement_moments(WIND, T, jibe_rate(0.04))
    grow = 2 * D_SET * T  # the set-up's D, in the targets and in m alike
    with tempfile.TemporaryDirectory() as tmp:
        study = [square_run(Path(tmp), k) for k in CLASSES]
        main_run = next(r for r in study if r["classes"] == 3)
        search = main_run.pop("search")
        for r in study:
            r.pop("search", None)
        case = search.case
        a, b = read_time(case.path, case.mesh, 0.0), read_time(case.path, case.mesh, T)
        areas, xy = case.mesh.cell_areas, case.mesh.cell_centres[:, :2]
        (c0, v0), (c1, v1) = _moments(a.m, xy, areas), _moments(b.m, xy, areas)
        td = b.arrays["xy"].mean(axis=0) - a.arrays["xy"].mean(axis=0)
        tv = b.arrays["xy"].var(axis=0) - a.arrays["xy"].var(axis=0) - grow
        out = {
            "scenario": f"PIW-1, still water, wind 10 m/s toward north, 6 h, 20000 targets, 400 m cells, D = {D_SET} "
                        "m^2/s (set-up) in m and the targets",
            "expected": {"mean_downwind_m": mean_d, "mean_crosswind_m": mean_c, "std_downwind_m": var_d ** 0.5,
                         "std_crosswind_m": var_c ** 0.5},
            "targets": {"mean_downwind_m": float(td[1]), "mean_crosswind_m": float(td[0]),
                        "std_downwind_growth_m": float(tv[1]) ** 0.5, "std_crosswind_growth_m": float(tv[0]) ** 0.5},
            "m": {"mean_downwind_m": float(c1[1] - c0[1]), "mean_crosswind_m": float(c1[0] - c0[0]),
                  "std_downwind_growth_m": float(v1[1, 1] - v0[1, 1] - grow) ** 0.5,
                  "std_crosswind_growth_m": float(v1[0, 0] - v0[0, 0] - grow) ** 0.5},
            "diffusion": search.setup.diffusion.describe(),
            "members_study": study,
            "member_cost_unije": [member_cost(k) for k in CLASSES],
            "opendrift": opendrift_comparison(),
            "command": "python bench/leeway.py",
        }
    dest = ROOT / "bench/results/leeway.json"
    dest.write_text(json.dumps(out, indent=1) + "\n")
    json.dump(out, sys.stdout, indent=1)
    print(f"\nwrote {dest}")


if __name__ == "__main__":
    main()
