"""`ergosearch report`: figures that are real images, numbers equal to the run's, VTK files that read
back, the overlay of two runs, the animation, and one clear line for every bad input (exit 2)."""

import csv
import json
import shutil
import stat
from pathlib import Path

import meshio
import numpy as np
import pytest
from conftest import SMALL_CAVITY
from PIL import Image
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import read_csv, read_time
from ergosearch.cli import app
from ergosearch.report.run import Run
from ergosearch.search.loop import Search, effective_settings

SMALL = ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.04", "control.duration=30", "control.write_interval=10",
         "targets.count=50"]
TIMES = [0.0, 10.0, 20.0, 30.0]

runner = CliRunner()


def _run(path: Path, method: str | None = None) -> Path:
    c = Case(path)
    Search(c, effective_settings(c, method, [])).run(restart=True)
    return path


@pytest.fixture(scope="module")
def cases(tmp_path_factory) -> tuple[Path, Path]:
    """A dynamic and a static run of a small cavity (30 s, 150 steps each)."""
    root = tmp_path_factory.mktemp("report")
    dyn = build_case("cavity", root / "dyn", SMALL).path
    sta = root / "sta"
    shutil.copytree(dyn, sta)
    return _run(dyn), _run(sta, "static")


def report(*args):
    return runner.invoke(app, ["report", *map(str, args)], env={"COLUMNS": "160"})


def assert_real_image(path: Path, min_size=(500, 350)):
    assert path.is_file(), path
    with Image.open(path) as im:
        assert im.width >= min_size[0] and im.height >= min_size[1], (path, im.size)
        rgb = np.asarray(im.convert("RGB"))
    colours = len(np.unique(rgb.reshape(-1, 3), axis=0))
    assert colours > 100, (path, colours)   # not a blank or two-colour image
    assert rgb.std() > 20, (path, rgb.std())
    assert (rgb < 250).any(axis=2).mean() > 0.05, path  # some ink on the page


def test_report_writes_figures_numbers_and_vtk(cases):
    dyn, _ = cases
    out = report(dyn)
    assert out.exit_code == 0, out.output
    assert "eta" in out.output and "kappa" in out.output and "report.json" in out.output
    rdir = dyn / "report"
    for name in ("domain_30.png", "eta_kappa.png", "timing.png"):
        assert_real_image(rdir / name)

    # report.json carries the last metrics row exactly, and the step times of timing.csv
    js = json.loads((rdir / "report.json").read_text())
    with (dyn / "postProcessing/metrics.csv").open() as f:
        last = list(csv.DictReader(f))[-1]
    for key in ("time", "eta", "kappa", "detected", "outflow", "remaining"):
        assert js[key] == float(last[key]), key
    assert js["method"] == "dynamic" and js["drawn_time"] == 30.0 and js["finished"]
    assert js["targets_detected"] == round(float(last["kappa"]) * 50)
    timing = read_csv(dyn / "postProcessing/timing.csv")
    assert js["max_step_seconds"] == timing["total"].max()
    assert js["median_step_seconds"] == pytest.approx(np.median(timing["total"]))
    assert js["written_times"] == TIMES

    # VTK: m on every finite-volume cell, u on every FEM node, equal to the run's fields
    c = Case(dyn)
    vm = meshio.read(rdir / "m_30.vtu")
    assert sum(len(b.data) for b in vm.cells) == c.mesh.n_cells
    cell = np.concatenate(vm.cell_data["cell"])
    m = np.empty(c.mesh.n_cells)
    m[cell] = np.concatenate(vm.cell_data["m"])
    np.testing.assert_array_equal(m, read_time(dyn, c.mesh, 30.0).m)
    vu = meshio.read(rdir / "u_30.vtu")
    assert len(vu.points) == len(c.fem.points) and len(vu.cells[0].data) == len(c.fem.triangles)
    run = Run(dyn)
    np.testing.assert_allclose(vu.point_data["u"], run.potential.solve(m), rtol=1e-12, atol=0)
    assert vu.point_data["u"].max() > 0


def test_time_option_and_animation(cases, tmp_path, monkeypatch):
    dyn, _ = cases
    # a stand-in ffmpeg that stores the raw frames it is fed, to check the MP4 path
    fake = tmp_path / "bin" / "ffmpeg"
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\nfor last; do :; done\ncat > "$last"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{fake.parent}:/usr/bin:/bin")
    out = report(dyn, "--time", "10", "--animate")
    assert out.exit_code == 0, out.output
    rdir = dyn / "report"
    assert_real_image(rdir / "domain_10.png")
    assert (rdir / "m_10.vtu").is_file() and (rdir / "u_10.vtu").is_file()
    assert json.loads((rdir / "report.json").read_text())["drawn_time"] == 10.0
    with Image.open(rdir / "search.gif") as gif:
        assert gif.n_frames == len(TIMES)
        w, h = gif.size
        gif.seek(len(TIMES) - 1)
        assert len(np.unique(np.asarray(gif.convert("RGB")).reshape(-1, 3), axis=0)) > 50
    assert (rdir / "search.mp4").stat().st_size == len(TIMES) * w * h * 3


def test_overlay_of_a_dynamic_and_a_static_run(cases, tmp_path):
    dyn, sta = cases
    out = report(dyn, sta)
    assert out.exit_code == 0, out.output
    assert "static" in out.output and "dynamic" in out.output
    assert_real_image(dyn / "report/overlay.png")
    js = json.loads((dyn / "report/overlay.json").read_text())
    assert [c["method"] for c in js["cases"]] == ["dynamic", "static"]
    assert js["cases"][1]["kappa"] == read_csv(sta / "postProcessing/metrics.csv")["kappa"][-1]
    out = report(dyn, sta, "--out", tmp_path / "both.png")
    assert out.exit_code == 0, out.output
    assert_real_image(tmp_path / "both.png")


def test_flight_column_selects_the_current_flight(cases, tmp_path):
    dyn, _ = cases
    case = tmp_path / "flights"
    shutil.copytree(dyn, case, ignore=shutil.ignore_patterns("report"))
    path = case / "postProcessing/agents.csv"
    a = read_csv(path)
    a.pop("flight", None)
    t = a["time"]
    a["flight"] = np.where(t <= 18, 1, np.where(t < 22, 0, 2))
    names = list(a)
    rows = np.column_stack([a[n] for n in names])
    np.savetxt(path, rows, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    run = Run(case)
    f10, f20, f30 = run.frame(10.0), run.frame(20.0), run.frame(30.0)
    n_agents = len(np.unique(a["agent"]))
    assert f10.flight == 1 and f10.airborne.all()
    assert all(len(tr) == np.sum(t[a["agent"] == 0] <= 10) for tr in f10.tracks)
    assert f20.flight == 0 and not f20.airborne.any()  # in the break: the flight just flown is shown
    assert all(len(tr) == np.sum(t[a["agent"] == 0] <= 18) for tr in f20.tracks)
    assert f30.flight == 2 and len(f30.tracks) == n_agents
    assert all(len(tr) == np.sum((t[a["agent"] == 0] >= 22) & (t[a["agent"] == 0] <= 30)) for tr in f30.tracks)
    out = report(case, "--time", "20")
    assert out.exit_code == 0, out.output
    assert_real_image(case / "report/domain_20.png")


def _assert_clean_error(out, *parts):
    assert out.exit_code == 2, out.output
    assert "Traceback" not in out.output and isinstance(out.exception, SystemExit)
    text = out.stderr.strip()
    assert text.startswith("error:") and "\n" not in text, text
    for p in parts:
        assert p in text, text


def test_bad_input_exits_2_with_one_line(cases, tmp_path):
    dyn, sta = cases
    _assert_clean_error(report(tmp_path / "nowhere"), "nowhere", "no such case folder")
    (tmp_path / "empty").mkdir()
    _assert_clean_error(report(tmp_path / "empty"), "empty", "not an ergosearch case")
    fresh = tmp_path / "fresh"
    shutil.copytree(dyn, fresh, ignore=shutil.ignore_patterns("postProcessing", "[1-9]*", "report"))
    _assert_clean_error(report(fresh), "fresh", "no run yet")
    _assert_clean_error(report(dyn, "--time", "15"), str(dyn), "no time directory for --time 15", "0, 10, 20, 30")
    _assert_clean_error(report(dyn, sta, "--animate"), "--animate")
    _assert_clean_error(report(dyn, fresh), "fresh", "no run yet")


def test_overlay_labels_tell_runs_apart_by_the_D_they_used(tmp_path):
    """The report's D is the one the run transported m with, as its state pinned it: the case's DT,
    a --set D, and with a Leeway object as particles the leeway's spread on top (the report once left
    that out); on cells the leeway's members hold the spread and D stays the set-up's."""
    from ergosearch.report.figures import labels
    from ergosearch.report.run import Run

    sets = [*SMALL_CAVITY, "control.duration=2", "targets.count=20"]
    runs = {}
    lw = ["leeway.object=PIW-1", "leeway.wind=[8, 0]"]
    for name, extra in (("U", ["transport.D=2e-5"]), ("U0", ["transport.D=0"]),
                        ("W", ["transport.D=2e-5", *lw, "transport.scheme=particles"]),
                        ("M", ["transport.D=2e-5", *lw])):
        c = Case(build_case("cavity", tmp_path / name, sets).path)
        search = Search(c, effective_settings(c, None, extra))
        search.run(restart=True)
        runs[name] = (Run(c.path), search.D, search.setup.diffusion.leeway)
    for name, (r, d, _) in runs.items():
        assert r.D == d, name  # the run's own D, read back from its state
    # as particles, m holds the leeway's spread as one D on top; on cells, as members beside the set D
    assert runs["W"][2] > 0 and runs["W"][1] == runs["U"][1] + runs["W"][2]
    assert runs["M"][2] == 0 and runs["M"][1] == runs["U"][1]
    a, b = labels([runs["U"][0], runs["U0"][0]])
    assert a == f"U (dynamic, D = {runs['U'][1]:.3g} m²/s)" and b == "U0 (dynamic, D = 0 m²/s)"
    w = labels([runs["U"][0], runs["W"][0]])[1]
    assert w == f"W (dynamic, D = {runs['W'][1]:.3g} m²/s)"
    assert labels([runs["U"][0], runs["U"][0]]) == ["U (dynamic)", "U (dynamic)"]


def test_a_case_with_a_loss_time_shows_utc_clock_times_and_a_lon_lat_graticule(tmp_path):
    """Figures and tables in UTC clock time when the case has a loss time; the domain figure's
    graticule lines are lines of constant longitude / latitude (checked back through pyproj)."""
    import pyproj

    from ergosearch.case.builder import build_case
    from ergosearch.case.folder import Case
    from ergosearch.report import figures
    from ergosearch.report.command import make_report
    from ergosearch.report.run import Run
    from ergosearch.search.loop import Search

    path = build_case("unije", tmp_path / "u", ["mesh.fvm_cell_size=250", "mesh.fem_size=500", "control.duration=600",
                                                "control.write_interval=300", "mission.delay=0", "targets.count=50",
                                                "flow.duration=1800", "mission.loss_time=2026-07-14T03:30:00+02:00"]).path
    c = Case(path)
    Search(c, c.settings).run(restart=True)
    rep = make_report(path, None, False)
    assert rep.summary["loss_time"] == "2026-07-14T01:30:00Z"
    assert rep.summary["drawn_clock_time"] == "2026-07-14 01:40 UTC"   # t = 600 s
    run = Run(path)
    fig = figures.domain_figure(run, run.frame(600.0))
    ax = fig.axes[0]
    assert "2026-07-14 01:40 UTC" in ax.get_title(loc="left")
    to_ll = pyproj.Transformer.from_crs(c.settings["domain"]["crs"], "EPSG:4326", always_xy=True)
    lons = [ln for ln in ax.lines if ln.get_gid() == "graticule-lon"]
    lats = [ln for ln in ax.lines if ln.get_gid() == "graticule-lat"]
    assert len(lons) >= 2 and len(lats) >= 2
    for ln in lons:
        lon, _ = to_ll.transform(*ln.get_data())
        assert np.ptp(lon) < 1e-9
    for ln in lats:
        _, lat = to_ll.transform(*ln.get_data())
        assert np.ptp(lat) < 1e-9
    ek = figures.eta_kappa_figure(run)
    top = [a for a in ek.axes[0].child_axes]
    assert top and "UTC, 2026-07-14" in top[0].get_xlabel()
    ek.canvas.draw()
    labels = [t.get_text() for t in top[0].get_xticklabels() if t.get_text()]
    assert labels and all(len(t) == 5 and t[2] == ":" for t in labels)  # HH:MM
    assert labels[0].startswith("01:")
