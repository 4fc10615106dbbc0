# SPDX-License-Identifier: GPL-3.0-or-later
"""The paper's lambda pattern checked on a sweep's numbers (at the final T, means over seeds): the
dynamic method above the static one near lambda = 50, the two meeting at lambda = 1000, and eta
tracking kappa for the dynamic method at every lambda.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ergosearch.sweep.results import read_csv

__all__ = ["TOLERANCE", "Check", "check_acceptance"]


TOLERANCE = 0.05   # issue 6: |kappa_dynamic - kappa_static| at lambda = 1000, |eta - kappa| of the dynamic method


@dataclass
class Check:
    statement: str
    status: str        # "pass", "fail" or "n/a"
    detail: str


def _nearest(lams: list[float], target: float, factor: float) -> float | None:
    near = [x for x in lams if target / factor <= x <= target * factor]
    return min(near, key=lambda x: abs(math.log(x / target))) if near else None


def check_acceptance(rows: list[dict] | str | Path, tol: float = TOLERANCE) -> list[Check]:
    """Issue 6's statements on the sweep's numbers at the final T (means over seeds):
    1. the dynamic method's kappa above the static one's near lambda = 50;
    2. the two kappas within `tol` at lambda = 1000;
    3. eta within `tol` of kappa for the dynamic method at every lambda (and every T of the CSV)."""
    if not isinstance(rows, list):
        rows = read_csv(rows)
    if not rows:
        return [Check("the sweep has numbers", "fail", "no finished point")]
    T = max(r["T"] for r in rows)

    def mean_at(method: str, lam: float, key: str, t: float = T) -> float | None:
        v = [r[key] for r in rows if r["method"] == method and r["lambda"] == lam and abs(r["T"] - t) < 1e-9]
        return sum(v) / len(v) if v else None

    lams = sorted({r["lambda"] for r in rows})
    out = []
    s1 = "dynamic kappa > static kappa near lambda = 50"
    lam = _nearest(lams, 50.0, 2.5)
    kd, ks = (mean_at("dynamic", lam, "kappa"), mean_at("static", lam, "kappa")) if lam else (None, None)
    if kd is None or ks is None:
        out.append(Check(s1, "n/a", "no lambda in [20, 125] with both methods"))
    else:
        out.append(Check(s1, "pass" if kd > ks else "fail",
                         f"lambda {lam:g}, T {T:g} s: {kd:.4f} vs {ks:.4f} (ratio {kd / ks if ks else math.inf:.2f})"))
    s2 = f"|kappa dynamic - kappa static| <= {tol:g} at lambda = 1000"
    lam = _nearest(lams, 1000.0, 2.0)
    kd, ks = (mean_at("dynamic", lam, "kappa"), mean_at("static", lam, "kappa")) if lam else (None, None)
    if kd is None or ks is None:
        out.append(Check(s2, "n/a", "no lambda in [500, 2000] with both methods"))
    else:
        out.append(Check(s2, "pass" if abs(kd - ks) <= tol else "fail",
                         f"lambda {lam:g}, T {T:g} s: {kd:.4f} vs {ks:.4f} (difference {kd - ks:+.4f})"))
    s3 = f"|eta - kappa| <= {tol:g} for the dynamic method at every lambda"
    worst = None
    over: dict[float, list[float]] = {}
    for t in sorted({r["T"] for r in rows}):
        for x in lams:
            e, k = mean_at("dynamic", x, "eta", t), mean_at("dynamic", x, "kappa", t)
            if e is None or k is None:
                continue
            if worst is None or abs(e - k) > abs(worst[2] - worst[3]):
                worst = (x, t, e, k)
            if abs(e - k) > tol:
                over.setdefault(x, []).append(t)
    n_dyn = len({r["lambda"] for r in rows if r["method"] == "dynamic"})
    if worst is None:
        out.append(Check(s3, "n/a", "no dynamic point"))
    else:
        x, t, e, k = worst
        out.append(Check(s3, "pass" if abs(e - k) <= tol else "fail",
                         f"{n_dyn} lambdas, every T of the CSV; worst lambda {x:g} at T {t:g} s: eta {e:.4f}, "
                         f"kappa {k:.4f} (difference {e - k:+.4f})"
                         + ("; over the tolerance at lambda " + ", ".join(
                             f"{lam:g} (T {', '.join(f'{u:g}' for u in ts)} s)" for lam, ts in sorted(over.items()))
                            if over else "")))
    return out
