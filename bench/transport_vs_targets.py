"""Diagnostic: m against the targets without sensing, on a case's own mesh.

Advects m (the transport kernel) and N targets (their sampler) side by side for T seconds with
no agents, and prints the total-variation distance between m's mass and the targets' share in
20 x 20 boxes of the domain. Run it on two resolutions: the target distributions agree with each
other when the targets are converged, so what is left is m's error (numerical diffusion).

    python bench/transport_vs_targets.py CASE T [--set flow.scale=25 ...]
"""

from __future__ import annotations

import argparse

import numpy as np

import ergosearch  # noqa: F401  (first: single-threaded OpenBLAS)
from ergosearch.case.folder import Case
from ergosearch.search.loop import Search, effective_settings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case")
    ap.add_argument("T", type=float)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--targets", type=int, default=20000)
    ap.add_argument("--boxes", type=int, default=20)
    args = ap.parse_args()
    c = Case(args.case)
    search = Search(c, effective_settings(c, None, [*args.sets, f"targets.count={args.targets}"]))
    search.reset()
    if search.s["control"]["method"] == "static":
        raise SystemExit("the case's method is static: nothing is transported")
    xy, area = c.mesh.cell_centres[:, :2], c.mesh.cell_areas
    x0, y0, x1, y1 = search.setup.domain.water.bounds
    bins = [np.linspace(x0, x1, args.boxes + 1), np.linspace(y0, y1, args.boxes + 1)]

    def tv(m: np.ndarray) -> float:
        hm = np.histogram2d(xy[:, 0], xy[:, 1], bins=bins, weights=m * area)[0]
        ht = np.histogram2d(search.world.targets.xy[:, 0], search.world.targets.xy[:, 1], bins=bins)[0]
        return 0.5 * float(np.abs(hm / hm.sum() - ht / max(ht.sum(), 1)).sum())

    rng = np.random.default_rng(7)
    m, t, dt = search.m.copy(), search.t, search.setup.steps.dt
    prng = np.random.default_rng(8)
    print(f"t = {t:g} s: TV(m, targets) = {tv(m):.4f}")
    k, every = 0, max(1, int(round(args.T / dt / 6)))
    while t < args.T - 1e-9:
        search.estimator.field.advance(t, dt, prng)  # the run's own scheme (weno5, linear or particles)
        m = search.estimator.field.field()
        search.world.targets.advect(search.sampler, t, dt, rng, search.sigma)
        t += dt
        k += 1
        if k % every == 0 or t >= args.T - 1e-9:
            print(f"t = {t:g} s: TV(m, targets) = {tv(m):.4f}, max m {m.max():.4g}")


if __name__ == "__main__":
    from ergosearch.runtime import configure

    configure()
    main()
