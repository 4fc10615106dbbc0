"""The search loop on small cases: budget, metrics, reproducibility, resuming after a kill."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.search.loop import Search, effective_settings

SMALL = ["mesh.fvm_cell_size=0.01", "mesh.fem_size=0.02", "control.duration=40", "control.write_interval=4",
         "targets.count=300", "transport.D=1e-6"]


def _metrics(case: Path) -> np.ndarray:
    return np.genfromtxt(case / "postProcessing/metrics.csv", delimiter=",", names=True)


@pytest.fixture(scope="module", params=["auto", "particles"])
def small_case(tmp_path_factory, request) -> Path:
    """A small cavity case, with the grid scheme (weno5) and with the particles."""
    return build_case("cavity", tmp_path_factory.mktemp("search") / "c",
                      [*SMALL, f"transport.scheme={request.param}"]).path


def test_a_run_writes_its_outputs_and_keeps_the_budget(small_case):
    c = Case(small_case)
    summary = Search(c, c.settings).run(restart=True)
    assert summary.steps == 200 and summary.time == pytest.approx(40.0)
    m = _metrics(small_case)
    assert list(m.dtype.names)[:7] == ["time", "eta", "kappa", "detected", "outflow", "stranded", "remaining"]
    assert np.all(m["stranded"] == 0), "areas in the water: nothing starts ashore, and m cannot strand"
    assert len(m) == 201
    # closed cavity: nothing flows out; what is not detected remains
    np.testing.assert_allclose(m["detected"] + m["outflow"] + m["remaining"], 1.0, atol=1e-12)
    assert np.all(m["outflow"] == 0)
    np.testing.assert_allclose(m["eta"], 1 - m["remaining"], atol=1e-15)
    assert np.all(np.diff(m["eta"]) >= -1e-15) and m["eta"][-1] > 0.005
    assert m["kappa"][-1] > 0
    for t in (4, 20, 40):
        assert (small_case / str(t) / "m").is_file() and (small_case / str(t) / "uniform/state.json").is_file()
    agents = np.genfromtxt(small_case / "postProcessing/agents.csv", delimiter=",", names=True)
    assert len(agents) == 3 * 201
    omega_max = 0.015 / 0.01
    assert np.abs(agents["omega"]).max() <= omega_max * (1 + 1e-12)
    targets = np.genfromtxt(small_case / "postProcessing/targets.csv", delimiter=",", names=True)
    assert len(targets) == 300 and targets["detected"].sum() == round(m["kappa"][-1] * 300)
    timing = np.genfromtxt(small_case / "postProcessing/timing.csv", delimiter=",", names=True)
    assert len(timing) == 200 and np.all(timing["total"] > 0)


def test_the_same_case_and_seed_give_the_same_metrics(small_case):
    first = (small_case / "postProcessing/metrics.csv").read_bytes()
    c = Case(small_case)
    Search(c, c.settings).run(restart=True)
    assert (small_case / "postProcessing/metrics.csv").read_bytes() == first


def test_resume_after_a_stop_gives_the_same_metrics(small_case, tmp_path):
    reference = (small_case / "postProcessing/metrics.csv").read_bytes()
    c = Case(small_case)
    Search(c, c.settings).run(restart=True, stop_after=57)  # stops between two written times
    assert (small_case / "postProcessing/metrics.csv").read_bytes() != reference
    summary = Search(Case(small_case), c.settings).run()
    assert summary.resumed_from == pytest.approx(8.0)  # written every 4 s = 20 steps
    assert (small_case / "postProcessing/metrics.csv").read_bytes() == reference


def test_resume_after_kill_9_gives_the_same_metrics(small_case):
    reference = (small_case / "postProcessing/metrics.csv").read_bytes()
    cmd = [sys.executable, "-m", "ergosearch.cli", "run", str(small_case), "--restart"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (small_case / "12").is_dir():
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (small_case / "12").is_dir(), "the run got far enough before the kill"
    out = subprocess.run([sys.executable, "-m", "ergosearch.cli", "run", str(small_case)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "resumed from" in out.stdout
    assert (small_case / "postProcessing/metrics.csv").read_bytes() == reference


def test_static_baseline_keeps_m_in_place(small_case):
    c = Case(small_case)
    s = effective_settings(c, "static", ["control.duration=2"])
    Search(c, s).run(restart=True)
    m = _metrics(small_case)
    np.testing.assert_allclose(m["detected"] + m["remaining"], 1.0, atol=1e-12)


@pytest.mark.slow
def test_cavity_scenario_reproduces_the_papers_result(cavity_case, tmp_path):
    """The paper's scenario 1 at T = 900 s with the paper's flow (simpleFoam k-omega SST, shipped with
    the template): the dynamic method finds at least 1.4x the targets of the static baseline at T
    and 1.3x at 300 and 600 s (the paper: about 1.5x throughout), its eta tracks kappa within 0.05 at
    every step, and the baseline's eta overstates kappa by at least 0.1 at the end."""
    import shutil

    assert Case(cavity_case).settings["flow"]["kind"] == "simplefoam"
    rows = {}
    for method in ("dynamic", "static"):
        case = tmp_path / method
        shutil.copytree(cavity_case, case, ignore=shutil.ignore_patterns("postProcessing", "[1-9]*"))
        c = Case(case)
        Search(c, effective_settings(c, method, [])).run(restart=True)
        rows[method] = _metrics(case)
    dyn, st = rows["dynamic"], rows["static"]
    assert dyn["time"][-1] == pytest.approx(900.0) and st["time"][-1] == pytest.approx(900.0)
    at = {t: int(np.argmin(np.abs(dyn["time"] - t))) for t in (300.0, 600.0, 900.0)}
    ratio = {t: dyn["kappa"][i] / st["kappa"][i] for t, i in at.items()}
    print("kappa dynamic / static:", {t: round(r, 3) for t, r in ratio.items()})
    assert ratio[900.0] >= 1.4 and ratio[300.0] >= 1.3 and ratio[600.0] >= 1.3
    assert np.abs(dyn["eta"] - dyn["kappa"]).max() <= 0.05
    assert st["eta"][-1] - st["kappa"][-1] >= 0.1


@pytest.mark.slow
def test_a_users_own_flow_and_m0_keep_eta_on_kappa(cavity_case, tmp_path):
    """A cavity case at the paper's size with a user-written 0/U (a smooth vortex that vanishes on the
    walls) and 0/m (two blobs where no target area is): the targets come from that m0, and the
    dynamic method's eta tracks kappa within 0.05 at every step."""
    import shutil

    from ergosearch.case.foamfiles import DIM_M, DIM_U, boundary_m, boundary_u
    from ergosearch.io.foamio import write_field

    case = tmp_path / "own"
    shutil.copytree(cavity_case, case, ignore=shutil.ignore_patterns("postProcessing", "[1-9]*", "cache"))
    c = Case(case)
    x, y = c.mesh.cell_centres[:, 0], c.mesh.cell_centres[:, 1]
    s, cs = np.sin(np.pi * x), np.sin(np.pi * y)
    u = np.zeros((c.mesh.n_cells, 3))  # psi = 1e-3 / pi sin^2(pi x) sin^2(pi y): u = dpsi/dy, v = -dpsi/dx
    u[:, 0] = 2e-3 * s ** 2 * cs * np.cos(np.pi * y)
    u[:, 1] = -2e-3 * cs ** 2 * s * np.cos(np.pi * x)
    write_field(c.layout.u0, u, boundary_u(c.mesh), DIM_U, location="0")
    m = np.exp(-((x - 0.3) ** 2 + (y - 0.45) ** 2) / (2 * 0.06 ** 2)) + 0.5 * np.exp(
        -((x - 0.6) ** 2 + (y - 0.15) ** 2) / (2 * 0.04 ** 2))
    write_field(c.layout.m0, m / (m @ c.mesh.cell_areas), boundary_m(c.mesh), DIM_M, location="0")
    c = Case(case)
    search = Search(c, effective_settings(c, None, []))
    assert search.setup.targets_from == "m0"
    search.run(restart=True)
    dyn = _metrics(case)
    assert dyn["time"][-1] == pytest.approx(900.0) and dyn["kappa"][-1] > 0.5
    print(f"own U and m0: kappa {dyn['kappa'][-1]:.3f}, eta {dyn['eta'][-1]:.3f}, "
          f"max |eta - kappa| {np.abs(dyn['eta'] - dyn['kappa']).max():.3f}")
    assert np.abs(dyn["eta"] - dyn["kappa"]).max() <= 0.05
