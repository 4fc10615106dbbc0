# SPDX-License-Identifier: GPL-3.0-or-later
"""The report's figures (matplotlib, Agg backend: no display needed): the domain at a time, eta and
kappa over time, the computation time per step, the overlay of several runs. Case names are
drawn as plain text (no mathtext: a `$` in a name is a dollar sign)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.font_manager import FontProperties  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import PathPatch  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402

from ergosearch.domain.terms import COMPONENTS, DETECTED, LEFT, STRANDED, WATER  # noqa: E402
from ergosearch.io.safewrite import atomic_write  # noqa: E402
from ergosearch.products.exports import clock_text  # noqa: E402
from ergosearch.search.boxloss import shows_pos  # noqa: E402

if TYPE_CHECKING:
    from ergosearch.report.run import Frame, Run

__all__ = ["domain_figure", "eta_kappa_figure", "timing_figure", "overlay_figure", "save", "labels"]

DPI = 150
LAND = "#d9cfb8"
AGENT_COLOURS = ["#d62728", "#ff7f0e", "#e377c2", "#8c564b", "#9467bd", "#17becf", "#bcbd22", "#7f7f7f"]
CASE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"]
COMPONENT_COLOURS = ["#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3"]
COMPONENT_LABELS = {"potential": "potential", "avoidance": "collision avoidance", "sensing": "sensing",
                    "transport": "transport of m", "targets": "targets and motion"}

plt.rcParams.update({"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
                     "axes.grid": False, "savefig.dpi": DPI})


def save(fig: Figure, path: Path, root: Path | None = None) -> Path:
    """Write a figure as PNG, whole or not at all (`io.safewrite.atomic_write`; `root`: the case it
    belongs to), and close it."""
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"), root)
    finally:
        plt.close(fig)


# -- units -----------------------------------------------------------------------------------------

def _length_unit(run: Run) -> tuple[str, float]:
    """('km', 1e-3) for domains wider than 5 km, else ('m', 1)."""
    x0, y0, x1, y1 = run.domain.outer.bounds
    return ("km", 1e-3) if max(x1 - x0, y1 - y0) > 5000 else ("m", 1.0)


def _time_unit(seconds: float) -> tuple[str, float]:
    """A readable unit for a time span of `seconds`: (name, divisor)."""
    if seconds <= 3600:
        return "s", 1.0
    if seconds <= 4 * 3600:
        return "min", 60.0
    return "h", 3600.0


def _fmt_time(t: float) -> str:
    if t < 3600:
        return f"{t:g} s"
    h, rem = divmod(int(round(t)), 3600)
    return f"{t:g} s ({h} h {rem // 60:02d} min)"


def clock(run: Run, t: float) -> str | None:
    """The UTC clock time of t s after the loss ('2026-07-14 05:30 UTC'), or None without a loss time."""
    text = clock_text(t, run.case.epoch)
    return None if text is None else text[:16].replace("T", " ") + " UTC"


def _graticule(ax, run: Run, x0: float, y0: float, x1: float, y1: float) -> None:
    """Lon/lat lines over a projected domain (thin, labelled at the bottom and left edges)."""
    proj = run.domain.projection
    corners = proj.to_lonlat(np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1]))
    lo0, lo1, la0, la1 = corners[0].min(), corners[0].max(), corners[1].min(), corners[1].max()
    step = next(s for s in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
                if max(lo1 - lo0, la1 - la0) / s <= 8)
    sample = np.linspace(0.0, 1.0, 60)
    for lon in np.arange(np.ceil(lo0 / step) * step, lo1, step):
        x, y = proj.to_xy(np.full(60, lon), la0 + (la1 - la0) * sample)
        ax.plot(x, y, color="0.45", lw=0.5, ls=(0, (2, 3)), zorder=6, gid="graticule-lon")
        xb = float(proj.to_xy(np.array([lon]), np.array([la0]))[0][0])
        if x0 < xb < x1:
            ax.annotate(f"{lon:.3f}°E".rstrip("0").replace(".°", "°"), (xb, y0), xytext=(0, 2),
                        textcoords="offset points", fontsize=6, color="0.3", ha="center", va="bottom")
    for lat in np.arange(np.ceil(la0 / step) * step, la1, step):
        x, y = proj.to_xy(lo0 + (lo1 - lo0) * sample, np.full(60, lat))
        ax.plot(x, y, color="0.45", lw=0.5, ls=(0, (2, 3)), zorder=6, gid="graticule-lat")
        yb = float(proj.to_xy(np.array([lo0]), np.array([lat]))[1][0])
        if y0 < yb < y1:
            ax.annotate(f"{lat:.3f}°N".rstrip("0").replace(".°", "°"), (x0, yb), xytext=(2, 0),
                        textcoords="offset points", fontsize=6, color="0.3", ha="left", va="center")


def _clock_axis(ax, run: Run, div: float) -> None:
    """A top axis in UTC clock time (HH:MM) over a bottom axis of time since the loss / div."""
    if run.case.epoch is None:
        return
    top = ax.secondary_xaxis("top")
    lo, hi = (v * div for v in ax.get_xlim())
    day = np.datetime64(run.case.epoch, "s")
    s0 = float((day - day.astype("datetime64[D]")) / np.timedelta64(1, "s"))  # seconds after midnight at t = 0
    step = next(st for st in (60, 120, 300, 600, 900, 1800, 3600, 7200, 10800, 21600, 43200, 86400)
                if (hi - lo) / st <= 8)
    first = np.ceil((s0 + lo) / step) * step - s0
    top.set_xticks(np.arange(first, hi + 1e-9, step) / div)  # on whole clock minutes / hours
    top.xaxis.set_major_formatter(FuncFormatter(lambda v, _: (clock(run, v * div) or "")[11:16]))
    top.set_xlabel(f"UTC, {clock(run, 0.0)[:10]}", fontsize=8)


def _ms(x: float) -> str:
    """Milliseconds, readably."""
    return f"{x:.0f}" if x >= 100 else f"{x:.2g}" if x < 1 else f"{x:.3g}"


def labels(runs: list[Run]) -> list[str]:
    """Legend labels: the case folder's name and method, plus the settings that tell the runs apart
    (flow scale, D)."""
    out = []
    scales = {float(r.settings["flow"]["scale"]) for r in runs}
    def used_d(r: Run) -> float:  # as the run had it: its --set D or the case's DT, and the leeway's
        return r.D

    ds = {used_d(r) for r in runs}
    for r in runs:
        extra = [r.method]
        if len(scales) > 1:
            extra.append(f"flow x{float(r.settings['flow']['scale']):g}")
        if len(ds) > 1:
            extra.append(f"D = {used_d(r):.3g} m²/s")
        out.append(f"{r.name} ({', '.join(extra)})")
    return out


# -- the domain ------------------------------------------------------------------------------------

def _polygon_patch(geom, **kw) -> PathPatch | None:
    """A patch of a (multi)polygon with holes."""
    polys = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, shapely.Polygon) and not g.is_empty]
    if not polys:
        return None
    verts, codes = [], []
    for p in polys:
        for ring in [p.exterior, *p.interiors]:
            c = np.asarray(ring.coords)[:, :2]
            verts.append(c)
            codes.append(np.r_[MplPath.MOVETO, np.full(len(c) - 2, MplPath.LINETO), MplPath.CLOSEPOLY])
    return PathPatch(MplPath(np.concatenate(verts), np.concatenate(codes)), **kw)


def _nice(x: float) -> float:
    """A round number (1, 2 or 5 times a power of ten) near x > 0."""
    e = np.floor(np.log10(x))
    f = x / 10 ** e
    return float((1 if f < 1.5 else 2 if f < 3.5 else 5 if f < 7.5 else 10) * 10 ** e)


def _draw_flow(ax, frame: Frame, size: float) -> None:
    """Flow arrows, scaled to the spacing of the arrows (size: the longer side of the domain, m), with a key."""
    speed = np.hypot(*frame.arrow_uv.T) if len(frame.arrow_uv) else np.zeros(0)
    if len(speed) and speed.max() > 0:
        spacing = size / 22
        q = ax.quiver(frame.arrow_xy[:, 0], frame.arrow_xy[:, 1], frame.arrow_uv[:, 0], frame.arrow_uv[:, 1],
                      color="#555555", angles="xy", scale_units="xy", scale=speed.max() / (0.9 * spacing),
                      width=0.0022, headwidth=4, zorder=4, alpha=0.8)
        ref = _nice(speed.max() / 2)
        ax.quiverkey(q, 0.80, 1.02, ref, f"flow {ref:g} m/s", labelpos="E", coordinates="axes",
                     fontproperties=FontProperties(size=8))


def _draw_targets(ax, frame: Frame) -> list:
    """The targets (in the water, detected, stranded; the count that left); their legend handles."""
    handles: list = []
    if frame.targets_xy is not None and len(frame.targets_xy):
        st = frame.targets_status
        water = st == WATER
        det = st == DETECTED
        ax.scatter(*frame.targets_xy[water].T, s=3, c="k", lw=0, zorder=5)
        ax.scatter(*frame.targets_xy[det].T, s=14, marker="x", c="#2ca02c", lw=0.9, zorder=5)
        handles += [Line2D([], [], ls="", marker="o", ms=2.5, c="k", label=f"targets not detected ({water.sum()})"),
                    Line2D([], [], ls="", marker="x", ms=5, c="#2ca02c", label=f"detected ({det.sum()})")]
        ashore = st == STRANDED
        if ashore.any():
            ax.scatter(*frame.targets_xy[ashore].T, s=6, marker="s", c="#b5651d", lw=0, zorder=5)
            handles.append(Line2D([], [], ls="", marker="s", ms=3, c="#b5651d", label=f"stranded ({ashore.sum()})"))
        if (st == LEFT).any():
            handles.append(Line2D([], [], ls="", label=f"left the domain ({(st == LEFT).sum()})"))
    return handles


def _draw_agents(ax, frame: Frame) -> list:
    """The agents' tracks and positions with headings; their legend handles."""
    handles: list = []
    for i, track in enumerate(frame.tracks):
        col = AGENT_COLOURS[i % len(AGENT_COLOURS)]
        if len(track) > 1:
            ax.plot(track[:, 0], track[:, 1], color=col, lw=0.9, alpha=0.9, zorder=6)
    for i, (p, th, air) in enumerate(zip(frame.agent_xy, frame.agent_theta, frame.airborne)):
        col = AGENT_COLOURS[i % len(AGENT_COLOURS)]
        ax.plot(p[0], p[1], ls="", marker=(3, 0, np.degrees(th) - 90), ms=9, mfc=col if air else "white",
                mec="k", mew=0.7, zorder=7)
    if len(frame.agent_xy):
        what = {None: "trajectory", 0: "trajectory of the last flight"}.get(frame.flight,
                                                                             "trajectory of the current flight")
        handles += [Line2D([], [], ls="", marker=(3, 0, -90), ms=8, mfc=AGENT_COLOURS[0], mec="k", mew=0.7,
                           label=f"agents ({len(frame.agent_xy)}, heading)"),
                    Line2D([], [], color=AGENT_COLOURS[0], lw=0.9, label=what)]
    return handles


def domain_figure(run: Run, frame: Frame, fig: Figure | None = None) -> Figure:
    """The domain at a time: u as a filled contour, land, coast and open sea, flow arrows, the
    agents' current flight, the targets (detected and not) and the base."""
    d = run.domain
    x0, y0, x1, y1 = d.outer.bounds
    w, h = x1 - x0, y1 - y0
    aspect = min(max(h / w, 0.5), 1.8)
    if fig is None:
        fig = plt.figure(figsize=(6.6, 5.0 * aspect + 1.5), layout="constrained")
    ax = fig.add_subplot()
    unit, k = _length_unit(run)
    fem = run.case.fem
    u = frame.u
    lo = min(0.0, float(u.min()))
    top = float(u.max()) if u.max() > lo else lo + 1.0
    levels = MaxNLocator(nbins=20).tick_values(lo, top)
    cs = ax.tricontourf(fem.points[:, 0], fem.points[:, 1], fem.triangles, u, levels=levels, cmap="YlGnBu")
    cb = fig.colorbar(cs, ax=ax, shrink=0.9, pad=0.02)
    cb.set_label("HEDAC potential u (1/m²)")
    cb.formatter.set_powerlimits((-2, 3))

    land = _polygon_patch(d.outer.difference(d.water), facecolor=LAND, edgecolor="none", zorder=2)
    if land is not None:
        ax.add_patch(land)
    for name, line in d.boundary_segments():
        open_sea = name == d.outer_patch and not d.outer_is_wall
        ax.plot(line[:, 0], line[:, 1], color="#4a6fa5" if open_sea else "k", lw=0.9 if open_sea else 1.1,
                ls="--" if open_sea else "-", zorder=3)

    _draw_flow(ax, frame, max(w, h))
    handles = _draw_targets(ax, frame) + _draw_agents(ax, frame)
    if run.base is not None:
        ax.plot(*run.base, ls="", marker="*", ms=13, mfc="gold", mec="k", mew=0.8, zorder=8)
        handles.append(Line2D([], [], ls="", marker="*", ms=10, mfc="gold", mec="k", label="base"))

    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    fmt = FuncFormatter(lambda v, _: f"{v * k:g}")
    ax.xaxis.set_major_formatter(fmt)
    ax.yaxis.set_major_formatter(fmt)
    if d.crs is not None:
        ax.set_xlabel(f"easting ({unit}, {d.crs})")
        ax.set_ylabel(f"northing ({unit})")
        _graticule(ax, run, x0, y0, x1, y1)
    else:
        ax.set_xlabel(f"x ({unit})")
        ax.set_ylabel(f"y ({unit})")
    flight = "" if frame.flight is None else (", on the ground" if frame.flight == 0 else f", flight {frame.flight}")
    at = clock(run, frame.time)
    ax.set_title(f"{run.settings['name']} ({run.method}): t = {_fmt_time(frame.time)}{f', {at}' if at else ''}"
                 f"{flight}\n"
                 f"{_figures_line(frame.eta, frame.kappa, frame.pos, frame.outflow)}", loc="left", parse_math=False)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False)
    return fig


def _figures_line(eta: float, kappa: float, pos: float, outflow: float) -> str:
    """'η = 0.607, κ = 0.512'; once m has left the box (`search.boxloss.shows_pos`), POS first, as the
    crew's figure, and on a line of its own (clear of the flow key) the share η counts that left."""
    if not shows_pos(outflow):
        return f"η = {eta:.3f}, κ = {kappa:.3f}"
    return f"POS = {pos:.3f}, κ = {kappa:.3f}\nη = {eta:.3f} counts the {max(eta - pos, 0.0):.3f} that left the box"


# -- time series -----------------------------------------------------------------------------------

def _ground_spans(run: Run) -> list[tuple[float, float]]:
    """Time spans (s) with no agent in the air (mission delay and breaks)."""
    m = run.metrics
    if "flying" not in m or len(m["time"]) < 2:
        return []
    down = m["flying"] <= 0
    t = m["time"]
    spans, start = [], None
    for i in range(len(t)):
        if down[i] and start is None:
            start = t[i]
        if start is not None and (not down[i] or i == len(t) - 1):
            spans.append((start, t[i]))
            start = None
    return spans


def eta_kappa_figure(run: Run) -> Figure:
    """eta and kappa over time, with the detected probability and the outflow; once m has left the box
    (`search.boxloss.shows_pos`), the detected probability is POS, drawn beside eta as the crew's figure."""
    m = run.metrics
    unit, div = _time_unit(float(m["time"][-1]))
    t = m["time"] / div
    left = shows_pos(float(m["outflow"].max()))
    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    for a, b in _ground_spans(run):
        ax.axvspan(a / div, b / div, color="0.92", lw=0, zorder=0)
    ax.plot(t, m["eta"], color="#1f77b4", lw=1.6, label="η: survey accomplishment (1 − ∫m)"
            + (", counts what left the box" if left else ""))
    ax.step(t, m["kappa"], where="post", color="#d62728", lw=1.4, label="κ: targets detected")
    if left:
        ax.plot(t, m["detected"], color="#2ca02c", lw=1.6, label="POS: probability found (the crew's figure)")
    else:
        ax.plot(t, m["detected"], color="#2ca02c", lw=1.1, ls="--", label="probability detected")
    if np.any(m["outflow"] > 1e-12):
        ax.plot(t, m["outflow"], color="#7f7f7f", lw=1.1, ls=":", label="probability out (open sea)")
    if "stranded" in m and np.any(m["stranded"] > 1e-12):
        ax.plot(t, m["stranded"], color="#b5651d", lw=1.1, ls=":", label="probability stranded")
    if _ground_spans(run):
        ax.fill_between([], [], color="0.92", label="agents on the ground")
    ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1)
    ax.set_ylim(0, max(0.05, 1.08 * float(max(m["eta"].max(), m["kappa"].max(), m["outflow"].max()))))
    ax.set_xlabel(f"time since the loss ({unit})")
    _clock_axis(ax, run, div)  # after set_xlim: its ticks fall on whole clock minutes within the limits
    ax.set_ylabel("fraction of the targets / probability")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", frameon=False)
    last = _figures_line(float(m["eta"][-1]), float(m["kappa"][-1]), float(m["detected"][-1]),
                         float(m["outflow"][-1]))
    at = f"t = {_fmt_time(float(m['time'][-1]))}"
    ax.set_title(f"{run.settings['name']} ({run.method}) at {at}:\n{last}" if left else
                 f"{run.settings['name']} ({run.method}): {last} at {at}", loc="left", parse_math=False)
    return fig


def timing_figure(run: Run) -> Figure:
    """Computation time per control step, stacked by component, with the control period dt
    (log scale: dt is often far above the step time)."""

    tm = run.timing
    unit, div = _time_unit(float(tm["time"][-1]))
    t = tm["time"] / div
    comps = [c for c in COMPONENTS if c in tm]
    ms = np.stack([tm[c] for c in comps]) * 1e3
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(8.0, 3.8), width_ratios=[3, 1.15], layout="constrained")
    ax.stackplot(t, ms, colors=COMPONENT_COLOURS[:len(comps)], labels=[COMPONENT_LABELS[c] for c in comps],
                 lw=0)
    total = tm["total"] * 1e3
    ax.axhline(run.dt * 1e3, color="k", ls="--", lw=1.1, label=f"Δt = {run.dt * 1e3:g} ms")
    ax.set_yscale("log")
    low = max(float(np.percentile(ms[0], 1)) * 0.5, 1e-3)
    ax.set_ylim(low, max(run.dt * 1e3, float(total.max())) * 2.0)
    ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1)
    ax.set_xlabel(f"time ({unit})")
    ax.set_ylabel("computation per control step (ms, stacked; log)")
    ax.grid(alpha=0.3, which="major")
    ax.legend(loc="upper center", ncol=3, frameon=False, bbox_to_anchor=(0.5, -0.16))
    ax.set_title(f"{run.settings['name']} ({run.method}): median step {_ms(np.median(total))} ms, "
                 f"max {_ms(total.max())} ms, Δt = {run.dt * 1e3:g} ms", loc="left", parse_math=False)
    mean = ms.mean(axis=1)
    y = np.arange(len(comps))[::-1]
    bx.barh(y, mean, color=COMPONENT_COLOURS[:len(comps)])
    bx.set_yticks(y, [COMPONENT_LABELS[c] for c in comps])
    share = mean / max(mean.sum(), 1e-300)
    for yi, v, s in zip(y, mean, share):
        bx.text(v, yi, f" {_ms(v)} ({100 * s:.0f}%)", va="center", fontsize=7)
    bx.set_xlim(0, mean.max() * 1.6 if mean.max() > 0 else 1)
    bx.set_xlabel("mean per step (ms)")
    bx.set_title("share", loc="left")
    return fig


def overlay_figure(runs: list[Run], time: float | None = None) -> Figure:
    """eta (dashed) and kappa (solid) of several runs in one figure."""
    unit, div = _time_unit(max(float(r.metrics["time"][-1]) for r in runs))
    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    handles = []
    for i, (r, lab) in enumerate(zip(runs, labels(runs))):
        col = CASE_COLOURS[i % len(CASE_COLOURS)]
        m = r.metrics
        ax.step(m["time"] / div, m["kappa"], where="post", color=col, lw=1.4)
        ax.plot(m["time"] / div, m["eta"], color=col, lw=1.4, ls="--")
        handles.append(Line2D([], [], color=col, lw=2,
                              label=f"{lab}: κ = {m['kappa'][-1]:.3f}, η = {m['eta'][-1]:.3f}"))
    handles += [Line2D([], [], color="k", lw=1.4, label="κ (targets detected)"),
                Line2D([], [], color="k", lw=1.4, ls="--", label="η (1 − ∫m)")]
    if time is not None:
        ax.axvline(time / div, color="0.4", lw=0.8, ls=":")
    top = max(max(float(r.metrics["eta"].max()), float(r.metrics["kappa"].max())) for r in runs)
    ax.set_ylim(0, max(0.05, 1.1 * top))
    ax.set_xlim(0, max(float(r.metrics["time"][-1]) for r in runs) / div or 1)
    ax.set_xlabel(f"time since the loss ({unit})")
    if len({str(r.case.epoch) for r in runs}) == 1:  # one loss time: the clock axis holds for all
        _clock_axis(ax, runs[0], div)
    ax.set_ylabel("fraction of the targets / probability")
    ax.grid(alpha=0.3)
    for text in ax.legend(handles=handles, loc="upper left", frameon=False).get_texts():
        text.set_parse_math(False)  # the labels hold case names: plain text
    ax.set_title("η and κ over time: " + " vs ".join(r.name for r in runs), loc="left", parse_math=False)
    return fig
