# SPDX-License-Identifier: GPL-3.0-or-later
"""The numbers of a lambda sweep: `ROOT/sweep.csv` (lambda, method, seed, T, eta, kappa, detected,
outflow, wall seconds at several T, read from the points' metrics.csv) and `ROOT/sweep.png` (kappa and
eta against lambda, log x, one line per T and method; mean and +- one standard deviation over seeds).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from ergosearch.case.layout import CaseLayout
from ergosearch.case.output import read_csv as read_table
from ergosearch.sweep.points import METHODS, Point

__all__ = ["CSV_NAME", "PNG_NAME", "CSV_COLUMNS", "collect", "write_csv", "read_csv", "plot"]


CSV_NAME = "sweep.csv"


PNG_NAME = "sweep.png"


CSV_COLUMNS = ["lambda", "method", "seed", "T", "eta", "kappa", "detected", "outflow", "wall_seconds",
               "step_seconds", "scale", "case"]


def collect(root: Path, points: list[Point], markers: dict[str, dict], times: list[float]) -> list[dict]:
    """The metrics of every finished point at the times `times` (s, those <= its T)."""
    rows = []
    for p in points:
        if p.name not in markers:
            continue
        m = read_table(CaseLayout(root / p.name).metrics)
        mk = markers[p.name]
        for t in sorted(times):
            if t > p.t_end + 1e-9:
                continue
            i = int(np.argmin(np.abs(m["time"] - t)))
            if abs(m["time"][i] - t) > 0.5 * p.dt + 1e-9:
                continue
            rows.append({"lambda": p.lam, "method": p.method, "seed": p.seed, "T": float(t), "eta": float(m["eta"][i]),
                         "kappa": float(m["kappa"][i]), "detected": float(m["detected"][i]),
                         "outflow": float(m["outflow"][i]), "wall_seconds": float(mk.get("wall_seconds", math.nan)),
                         "step_seconds": float(mk.get("step_seconds", math.nan)), "scale": p.scale, "case": p.name})
    return rows


def write_csv(path: Path, rows: list[dict]) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    tmp.replace(path)
    return path


def read_csv(path: str | Path) -> list[dict]:
    """The rows of a sweep.csv, numbers as numbers."""
    out = []
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = dict(r)
            for k in ("lambda", "T", "eta", "kappa", "detected", "outflow", "wall_seconds", "step_seconds", "scale"):
                if k in row:
                    row[k] = float(row[k])
            row["seed"] = int(row["seed"])
            out.append(row)
    return out


def _stats(rows: list[dict], method: str, T: float, key: str) -> tuple[list[float], list[float], list[float]]:
    """Per lambda: mean and sample standard deviation (0 for one seed) of `key`."""
    by: dict[float, list[float]] = {}
    for r in rows:
        if r["method"] == method and abs(r["T"] - T) < 1e-9:
            by.setdefault(r["lambda"], []).append(r[key])
    lams = sorted(by)
    mean = [float(np.mean(by[x])) for x in lams]
    sd = [float(np.std(by[x], ddof=1)) if len(by[x]) > 1 else 0.0 for x in lams]
    return lams, mean, sd


def plot(path: Path, rows: list[dict], nominal: float | None = None) -> Path:
    """kappa and eta against lambda (log x) at each T, both methods: the paper's lambda figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    times = sorted({r["T"] for r in rows})
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    n_seeds = len({r["seed"] for r in rows})
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, max(1, len(times))))
    style = {"dynamic": ("-", "o"), "static": ("--", "s")}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharex=True, constrained_layout=True)
    for ax, key, title in ((axes[0], "kappa", r"$\kappa$: targets detected / N"),
                           (axes[1], "eta", r"$\eta = 1 - \int_\Omega m\,dx$: survey accomplishment")):
        for colour, T in zip(colours, times):
            for m in methods:
                lams, mean, sd = _stats(rows, m, T, key)
                ls, mk = style[m]
                ax.plot(lams, mean, ls, marker=mk, ms=4, color=colour, label=f"{m}, T = {T:g} s")
                if n_seeds > 1:
                    ax.fill_between(lams, np.subtract(mean, sd), np.add(mean, sd), color=colour, alpha=0.15, lw=0)
        if nominal is not None and math.isfinite(nominal):
            ax.axvline(nominal, color="0.6", lw=0.8, ls=":")
            ax.text(nominal, 0.02, f" nominal $\\lambda$ = {nominal:.3g}", color="0.4", fontsize=8,
                    transform=ax.get_xaxis_transform())
        ax.set_xscale("log")
        ax.set_xlabel(r"$\lambda = v\,/\,\overline{|w|}$")
        ax.set_title(title, fontsize=11)
        ax.set_ylim(bottom=0)
        ax.grid(True, which="both", alpha=0.25)
    axes[0].set_ylabel("fraction")
    axes[1].legend(fontsize=8, ncol=max(1, len(methods)), loc="best")
    spread = f", mean $\\pm$ 1 s.d. over {n_seeds} seeds" if n_seeds > 1 else ""
    fig.suptitle(f"Lambda sweep: dynamic (solid) against static (dashed){spread}", fontsize=12)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path
