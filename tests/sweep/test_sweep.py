"""The lambda sweep on Dask (issue 6), as a smoke sweep on a small cavity: the cases, the CSV and the
figure; reruns that skip what is finished, rerun one point, report a failure; the same numbers as a
direct run; the acceptance checks."""

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ergosearch.sweep as sw
from ergosearch.case.folder import Case
from ergosearch.cli import app
from ergosearch.search.loop import Search

SMALL = ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.04", "targets.count=100",
         "transport.scheme=particles"]  # as `make sweep`
LAMBDAS = (1.0, 50.0, 1000.0)
T = 30.0
NAMES = sorted(f"lam{n}-{m}" for n in ("0001", "0050", "1000") for m in ("dynamic", "static"))


@pytest.fixture(scope="module")
def client():
    with sw.dask_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("sweep") / "sweep"


def run(root, client, **kw):
    return sw.run_sweep(lambdas=LAMBDAS, duration=T, root=root, overrides=SMALL, client=client, **kw)


@pytest.fixture(scope="module")
def first(root, client):
    return run(root, client)


def mtimes(root: Path, skip=()) -> dict:
    return {str(p): p.stat().st_mtime_ns for d in root.iterdir() if d.is_dir() and d.name not in skip
            for p in d.rglob("*")}


def test_the_sweep_makes_a_case_per_point_a_csv_and_a_figure(first, root):
    assert sorted(first.ran) == NAMES and not first.failed and not first.skipped
    assert first.nominal["lambda"] == pytest.approx(50.0, rel=1e-9)
    # each worker ran numba single-threaded (2 workers on 2 cores)
    assert {m["numba_threads"] for m in first.markers.values()} == {1}
    rows = sw.read_csv(root / "sweep.csv")
    assert list(rows[0]) == sw.CSV_COLUMNS
    assert len(rows) == 6 * 3
    assert sorted({r["T"] for r in rows}) == [10.0, 20.0, 30.0]
    assert {(r["lambda"], r["method"], r["seed"]) for r in rows} == {(x, m, 1) for x in LAMBDAS
                                                                      for m in ("dynamic", "static")}
    scale = {r["lambda"]: r["scale"] for r in rows}
    assert scale == {1.0: 50.0, 50.0: 1.0, 1000.0: 0.05}
    base_flux = (root / "base/constant/cache/fluxes.npz").read_bytes()
    for r in rows:
        case = root / r["case"]
        s = Case(case).settings
        assert (s["flow"]["scale"], s["control"]["method"], s["control"]["duration"]) == (r["scale"], r["method"], T)
        assert (case / "30/m").is_file() and (case / sw.MARKER).is_file()
        # the fluxes were copied from the base, not recomputed
        assert (case / "constant/cache/fluxes.npz").read_bytes() == base_flux
        m = np.genfromtxt(case / "postProcessing/metrics.csv", delimiter=",", names=True)
        i = int(np.argmin(np.abs(m["time"] - r["T"])))
        assert (r["eta"], r["kappa"], r["outflow"]) == (m["eta"][i], m["kappa"][i], m["outflow"][i])
        assert 0 <= r["kappa"] <= 1 and 0 <= r["eta"] <= 1 and r["wall_seconds"] > 0
    # static: m stays where it is, so eta does not depend on lambda; dynamic: it does
    end = {(r["lambda"], r["method"]): r for r in rows if r["T"] == T}
    assert len({end[x, "static"]["eta"] for x in LAMBDAS}) == 1
    assert len({end[x, "dynamic"]["eta"] for x in LAMBDAS}) == 3

    from PIL import Image

    with Image.open(root / "sweep.png") as im:
        assert im.format == "PNG" and im.size[0] >= 800 and im.size[1] >= 400
        px = np.asarray(im.convert("L"), dtype=float)
    assert px.std() > 10 and (px < 128).mean() > 0.005   # drawn, not blank


def test_a_rerun_skips_every_finished_point_and_touches_no_case_file(first, root, client):
    before = mtimes(root)
    t0 = time.perf_counter()
    again = run(root, client)
    assert time.perf_counter() - t0 < 15
    assert again.ran == [] and sorted(again.skipped) == NAMES and not again.failed
    assert mtimes(root) == before
    assert again.rows == first.rows


def test_a_point_without_its_marker_runs_again_alone(first, root, client):
    name = "lam0050-static"
    (root / name / sw.MARKER).unlink()
    others = mtimes(root, skip=(name,))
    again = run(root, client)
    assert again.ran == [name] and len(again.skipped) == 5
    assert (root / name / sw.MARKER).is_file()
    assert mtimes(root, skip=(name,)) == others
    assert [{k: v for k, v in r.items() if "seconds" not in k} for r in again.rows] == \
        [{k: v for k, v in r.items() if "seconds" not in k} for r in first.rows]


def test_a_failed_point_is_reported_and_can_be_rerun_alone(first, root, client):
    name = "lam0001-dynamic"
    case = root / name
    metrics = (case / "postProcessing/metrics.csv").read_bytes()
    (case / sw.MARKER).unlink()
    (case / "30/m").write_text("not a field\n")   # the resume from t = 30 s fails to read it
    again = run(root, client)
    assert list(again.failed) == [name] and again.ran == []
    assert "m" in again.failed[name] and (case / sw.ERROR_FILE).is_file()
    assert name not in {r["case"] for r in again.rows} and len(again.rows) == 5 * 3
    fixed = run(root, client, only=[name], force=True)      # from t = 0
    assert fixed.ran == [name] and not fixed.failed and not (case / sw.ERROR_FILE).exists()
    assert (case / "postProcessing/metrics.csv").read_bytes() == metrics
    assert len(fixed.rows) == 6 * 3
    with pytest.raises(sw.SweepError, match="not a point"):
        run(root, client, only=["lam0002-dynamic"])


def test_a_point_gives_the_same_numbers_as_a_direct_run(first, root, tmp_path):
    name = "lam0050-dynamic"
    direct = tmp_path / name
    for sub in ("0", "constant", "system"):
        shutil.copytree(root / name / sub, direct / sub)
    c = Case(direct)
    Search(c, c.settings).run()
    assert (direct / "postProcessing/metrics.csv").read_bytes() == \
        (root / name / "postProcessing/metrics.csv").read_bytes()


def test_the_command_line(first, root):
    env = {"COLUMNS": "200", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    out = subprocess.run([sys.executable, "-m", "ergosearch.cli", "sweep", "--root", str(root), "--lambdas", "1,50,1000",
                          "--duration", "30", "--report-only", *sum((["--set", s] for s in SMALL), [])],
                         capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "acceptance" in out.stdout and "PASS" in out.stdout and "lam" not in out.stderr
    from typer.testing import CliRunner

    out = CliRunner().invoke(app, ["sweep", "--root", str(root), "--methods", "fast"])
    assert out.exit_code == 2 and "--methods" in out.output and "Traceback" not in out.output, out.output


def test_point_names_and_seed_ensembles():
    assert sw.point_name(50, "dynamic", 1) == "lam0050-dynamic"
    assert sw.point_name(0.25, "static", 3, seeded=True) == "lam0000.25-static-s3"
    assert sw.point_name(1000, "static", 1) == "lam1000-static"
    pts = sw.make_points([0.5, 50], ["dynamic"], [1, 2], 900.0, 0.2, 0.015, 3e-4)
    assert [p.name for p in pts] == ["lam0000.5-dynamic-s1", "lam0000.5-dynamic-s2", "lam0050-dynamic-s1",
                                     "lam0050-dynamic-s2"]
    assert [p.scale for p in pts] == [100.0, 100.0, 1.0, 1.0] and pts[0].steps == 4500


def _rows(values):
    return [{"lambda": lam, "method": m, "seed": sd, "T": 900.0, "kappa": k, "eta": e}
            for lam, m, sd, k, e in values]


def test_the_acceptance_checks():
    good = _rows([(50, "dynamic", 1, 0.60, 0.62), (50, "static", 1, 0.40, 0.70),
                  (1000, "dynamic", 1, 0.41, 0.43), (1000, "static", 1, 0.40, 0.70),
                  (1, "dynamic", 1, 0.50, 0.52), (1, "static", 1, 0.45, 0.70)])
    assert [c.status for c in sw.check_acceptance(good)] == ["pass", "pass", "pass"]
    bad = _rows([(50, "dynamic", 1, 0.40, 0.42), (50, "static", 1, 0.40, 0.70),
                 (1000, "dynamic", 1, 0.50, 0.52), (1000, "static", 1, 0.40, 0.70),
                 (1, "dynamic", 1, 0.50, 0.60)])
    checks = sw.check_acceptance(bad)
    assert [c.status for c in checks] == ["fail", "fail", "fail"]
    assert "over the tolerance at lambda 1 (T 900 s)" in checks[2].detail
    # seeds are averaged: one seed below, the mean above
    seeds = _rows([(50, "dynamic", 1, 0.38, 0.40), (50, "dynamic", 2, 0.50, 0.52), (50, "static", 1, 0.40, 0.7),
                   (50, "static", 2, 0.40, 0.7)])
    assert [c.status for c in sw.check_acceptance(seeds)] == ["pass", "n/a", "pass"]


def test_a_finished_point_run_again_is_not_computed_again(first, root):
    """A task that runs twice (a retry after its worker died, a second client) returns the marker."""
    from ergosearch.sweep.runner import run_point

    name = "lam1000-static"
    before = mtimes(root)
    params = next(p for p in first.points if p.name == name).params()
    t0 = time.perf_counter()
    marker = run_point(str(root / name), params, False)
    assert marker["status"] == "done" and marker["name"] == name
    assert time.perf_counter() - t0 < 5.0
    assert mtimes(root) == before


def test_a_retried_point_resumes_from_its_last_written_time(first, root, tmp_path):
    """A point whose task was cut off part-way resumes (the run's outputs are cleared only when its
    set-up changed, by prepare_point under the case's lock), and ends with the same numbers."""
    from ergosearch.sweep.runner import run_point

    name = "lam0001-static"
    case = tmp_path / name
    shutil.copytree(root / name, case)
    reference = (case / "postProcessing/metrics.csv").read_bytes()
    (case / sw.MARKER).unlink()
    c = Case(case)
    # cut off after 60 % of T, with a state written every 6 s (write_interval changes no number)
    from ergosearch.search.loop import effective_settings
    Search(c, effective_settings(c, None, ["control.write_interval=6"])).run(
        restart=True, stop_after=int(0.6 * T / c.settings["control"]["dt"]))
    params = next(p for p in first.points if p.name == name).params()
    marker = run_point(str(case), params, False)
    assert marker["status"] == "done" and marker["resumed_from"] is not None and marker["resumed_from"] > 0
    assert (case / "postProcessing/metrics.csv").read_bytes() == reference


def test_a_forced_point_still_written_by_another_process_is_not_replaced(first, root, client):
    """`sweep --force` replaces a point's folder only under its lock: while an earlier sweep's task
    (here another process holding the lock) writes it, the point is reported, not deleted."""
    name = "lam0050-static"
    hold = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom ergosearch.case.lock import CaseLock\n"
                             "with CaseLock(sys.argv[1], 'run'):\n    print('held', flush=True)\n    time.sleep(60)",
                             str(root / name)], stdout=subprocess.PIPE, text=True)
    try:
        assert hold.stdout.readline().strip() == "held"
        before = mtimes(root)
        again = run(root, client, only=[name], force=True)
        assert list(again.failed) == [name] and f"pid={hold.pid}" in again.failed[name]
        assert mtimes(root) == before  # nothing of the point deleted or rewritten
    finally:
        hold.kill()
        hold.wait()
