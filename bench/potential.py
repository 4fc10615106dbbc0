"""Benchmark of the HEDAC potential (ergosearch.potential) on the unije template.

    bench_potential(repeat, work) -> rows {"name", "seconds", "target_s"}

Construction is timed `repeat` times; solve and gradient are timed call by call
(20 * repeat control steps, each with a new m and new agent positions, so the caches are
as cold as in a run), and their rows hold the per-call times.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from benchcases import case_in

from ergosearch.case.folder import Case
from ergosearch.physics.potential import Potential

AGENTS = 5
STEPS_PER_REPEAT = 20


def _case(work: Path) -> Case:
    return Case(case_in(work, "pot-unije"))


def bench_potential(repeat: int, work: Path) -> list[dict]:
    c = _case(work)
    fem, mesh = c.fem, c.mesh
    alpha = float(c.settings["control"]["alpha"])
    xy, area, m0 = mesh.cell_centres[:, :2], mesh.cell_areas, c.m0
    size = f"{len(fem.points)} nodes, {mesh.n_cells} cells"
    rng = np.random.default_rng(0)
    rows = []
    for proj in ("nearest", "linear", "conservative"):
        build = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            pot = Potential(fem, alpha, xy, area, proj)
            build.append(time.perf_counter() - t0)
        solve, grad = [], []
        for _ in range(STEPS_PER_REPEAT * repeat):
            m = m0 * (0.5 + rng.random(len(m0)))
            agents = pot.points[pot.triangles[rng.integers(0, len(pot.triangles), AGENTS)]].mean(axis=1)
            t0 = time.perf_counter()
            u = pot.solve(m)
            t1 = time.perf_counter()
            pot.gradient(u, agents)
            t2 = time.perf_counter()
            solve.append(t1 - t0)
            grad.append(t2 - t1)
        rows.append({"name": f"potential build, {proj} (unije, {size})", "seconds": build, "target_s": 2.0})
        rows.append({"name": f"potential solve, {proj} (unije, {size})", "seconds": solve, "target_s": 0.005})
        rows.append({"name": f"potential gradient, {proj} ({AGENTS} agents)", "seconds": grad, "target_s": 2e-4})
    return rows


if __name__ == "__main__":
    from ergosearch.runtime import configure

    configure()
    import statistics
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for row in bench_potential(3, Path(tmp)):
            print(f"{row['name']:60s} median {statistics.median(row['seconds']) * 1e3:8.3f} ms"
                  f"  target {row['target_s'] * 1e3:g} ms")
