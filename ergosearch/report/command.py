# SPDX-License-Identifier: GPL-3.0-or-later
"""`ergosearch report`: the figures, numbers and ParaView files of a finished (or running) case.

For one case it writes into ``CASE/report/``:

- ``domain_<t>.png``: the domain at time t (default: the latest written time): the HEDAC
  potential u of that time's m as a filled contour, coast and obstacles, flow arrows, the
  agents' trajectories of the current flight with their positions and headings, the targets
  (detected and not) and the base;
- ``eta_kappa.png``: eta and kappa over time, with the detected probability and the outflow
  (once m has left the box, the detected probability is POS, drawn beside eta as the crew's
  figure: `search.boxloss`);
- ``timing.png``: the computation time per control step, stacked by component, with dt;
- ``m_<t>.vtu`` (m as cell data on the finite-volume cells) and ``u_<t>.vtu`` (u and the nodal
  m as point data on the FEM triangles), for ParaView (meshio);
- ``report.json``: the numbers (final eta, kappa, detected, outflow, step times, ...; POS and the
  share eta counts that left the box: pos, left_the_box, crew_figure, crew_line; the outflow at
  the first take-off);
- with ``animate``: ``search.gif`` (and ``search.mp4`` where ``ffmpeg`` is on PATH), the domain
  figure over every written time.

For several cases, `overlay` draws eta and kappa of all of them in one figure.
Every file is written whole (a temporary file renamed over the old one: a SIGTERM leaves the old
file or the new one), and never through a link planted in the case (refused, named, before
anything is written).
Times are in s, lengths in m, m and u in 1/m^2.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ergosearch.case.layout import time_name
from ergosearch.io.safewrite import atomic_write, check_file
from ergosearch.report import animation, figures
from ergosearch.report.run import Progress, Run
from ergosearch.report.vtk import vtk_paths, write_vtk

__all__ = ["Report", "make_report", "overlay", "report_paths"]


@dataclass
class Report:
    """What `make_report` wrote, and the numbers."""

    summary: dict
    time: float                      # the drawn time, s
    files: list[Path]


def report_paths(run: Run, t: float, animate: bool = False) -> list[Path]:
    """Every file `make_report` writes for the drawn time t (s), in CASE/report/ (with the page
    `--html` adds, map.html, which shares the folder)."""
    out = run.layout.report
    paths = [out / "eta_kappa.png"]
    if run.timing is not None and len(run.timing.get("total", ())) > 0:
        paths.append(out / "timing.png")
    paths += [out / f"domain_{time_name(t)}.png", *vtk_paths(out, t), out / "report.json", out / "map.html"]
    if animate:
        paths += [out / "search.gif"] + ([out / "search.mp4"] if animation.ffmpeg() is not None else [])
    return paths


def make_report(case: str | Path | Run, time: float | None = None, animate: bool = False,
                progress: Progress | None = None) -> Report:
    """Figures, VTK files and report.json of one case (a folder, or its Run) into CASE/report/; see
    the module doc. `time` (s) must be a written time (default: the latest); `progress(what, done, total)`.
    Every file is written whole or not at all; a product path that is a link, or a report folder
    that a link takes out of the case, is refused before anything is written."""
    say = progress or (lambda what, done, total: None)
    run = case if isinstance(case, Run) else Run(case)
    t = run.select_time(time)
    out = run.layout.report
    for p in report_paths(run, t, animate):
        check_file(p, run.path)
    files: list[Path] = []
    say("eta and kappa", 0, None)
    files.append(figures.save(figures.eta_kappa_figure(run), out / "eta_kappa.png", run.path))
    if run.timing is not None and len(run.timing.get("total", ())) > 0:
        say("timing", 0, None)
        files.append(figures.save(figures.timing_figure(run), out / "timing.png", run.path))
    say(f"domain at t = {t:g} s", 0, None)
    frame = run.frame(t)
    files.append(figures.save(figures.domain_figure(run, frame), out / f"domain_{time_name(t)}.png", run.path))
    say("VTK files", 0, None)
    files += write_vtk(run, frame, out)
    if animate:
        files += animation.animate(run, out / "search", progress=say)
    summary = run.summary()
    summary["drawn_time"] = t
    summary["loss_time"] = run.settings["mission"]["loss_time"]
    summary["drawn_clock_time"] = figures.clock(run, t)  # UTC, or None without a loss time
    summary["files"] = [str(f) for f in files + [out / "report.json"]]
    text = json.dumps(summary, indent=1) + "\n"
    files.append(atomic_write(out / "report.json", lambda tmp: tmp.write_text(text), run.path))
    return Report(summary=summary, time=t, files=files)


def overlay(paths: list[str | Path], out: str | Path | None = None, time: float | None = None) -> Report:
    """eta and kappa of several cases in one figure (default CASE_A/report/overlay.png), and
    overlay.json beside it with each case's numbers; `time` (s) is marked if given. Both are
    written whole or not at all, never through a link."""
    runs = [Run(p) for p in paths]
    root = runs[0].path if out is None else None  # None: the case that holds --out, if any
    out = Path(out) if out is not None else runs[0].layout.report / "overlay.png"
    if out.suffix.lower() != ".png":
        raise ValueError(f"{out}: the overlay figure must be a .png file")
    js = out.with_suffix(".json")
    for p in (out, js):
        check_file(p, root)
    png = figures.save(figures.overlay_figure(runs, time), out, root)
    summary = {"cases": [dict(r.summary(), label=lab) for r, lab in zip(runs, figures.labels(runs))]}
    text = json.dumps(summary, indent=1) + "\n"
    atomic_write(js, lambda tmp: tmp.write_text(text), root)
    return Report(summary=summary, time=float("nan") if time is None else time, files=[png, js])
