"""The box that loses m through the open sea before anyone flies, as a user meets it: `init` and
`run` warn about it (the scenario suite's `boundary` layout: half of it gone before the first
take-off), `run` says what it measured, and the run's and the report's tables give POS as the
crew's figure beside eta with the share that left; a box walled all round, or the template's own
layout, is not warned about and keeps eta alone."""

import re
import subprocess
import sys

import numpy as np
import pytest
from openbox import boundary_areas

from ergosearch.case.output import read_csv

COARSE = ["mesh.fvm_cell_size=200", "mesh.fem_size=400", "targets.count=200"]
WARNING = re.compile(r"warning: about (\d+)% of the probability m leaves the box through the open sea before the "
                     r"first take-off at t = 10800 s \(3 h 00 min\)")


def es(*args):
    return subprocess.run([sys.executable, "-m", "ergosearch.cli", *map(str, args)], capture_output=True, text=True,
                          env={"COLUMNS": "200", "PATH": "/usr/bin:/bin"})


def sets(*kv: str) -> list[str]:
    return [a for x in kv for a in ("--set", x)]


@pytest.fixture(scope="module")
def boundary(tmp_path_factory):
    """The `boundary` layout on a coarse Unije case: init, then a run to 30 s after the first take-off."""
    case = tmp_path_factory.mktemp("box") / "b"
    init = es("init", "unije", case, *sets(*COARSE, f"targets.areas={boundary_areas()}"))
    run = es("run", case, *sets("control.duration=10830"))
    return case, init, run


def test_init_and_run_warn_about_a_box_too_small_for_the_drift(boundary):
    case, init, run = boundary
    for out in (init, run):
        assert out.returncode == 0, out.stderr[-3000:]
        found = WARNING.search(out.stderr)
        assert found and 40 <= int(found.group(1)) <= 60, out.stderr
        assert "the box is too small for the drift" in out.stderr and "domain.bbox" in out.stderr
        assert "mission.delay" in out.stderr and "Traceback" not in out.stderr
    assert WARNING.search(run.stderr).start() < run.stderr.index("measured:")  # before the run, then after it


def test_run_says_what_it_measured_and_shows_pos_as_the_crews_figure(boundary):
    case, _, run = boundary
    m = read_csv(case / "postProcessing/metrics.csv")
    k = int(np.flatnonzero(m["flying"] > 0)[0])
    assert m["time"][k] == 10800.0 and m["outflow"][k] > 0.4
    line = next(x for x in run.stderr.splitlines() if x.startswith("warning: measured:"))
    assert line.startswith(f"warning: measured: {m['outflow'][k]:.3f} of m out through the open sea by the first "
                           f"take-off at t = 10800 s (3 h 00 min), in {case / 'postProcessing/metrics.csv'} "
                           "(estimated before the run: 0.5"), line
    assert "more than 10%: the box was too small for the drift" in line and "POS, not eta" in line
    eta, pos = float(m["eta"][-1]), float(m["detected"][-1])
    table = " ".join(run.stdout.split())  # the table's cells without their padding
    assert f"│ POS (the crew's figure) │ {pos:.4f} (the share of the probability found) │" in table, run.stdout
    assert (f"│ eta (survey accomplishment) │ {eta:.4f} (counts the {eta - pos:.4f} that left the box as covered) │"
            in table), run.stdout
    assert run.stdout.index("POS (the crew's figure)") < run.stdout.index("eta (survey accomplishment)")


def test_the_report_shows_pos_and_what_left_before_the_first_takeoff(boundary):
    case, _, _ = boundary
    out = es("report", case)
    assert out.returncode == 0, out.stderr[-3000:]
    m = read_csv(case / "postProcessing/metrics.csv")
    assert "POS (the crew's figure)" in out.stdout and "that left the box as covered" in out.stdout
    assert "box too small for the drift" in out.stdout
    k = int(np.flatnonzero(m["flying"] > 0)[0])
    assert f"{m['outflow'][k]:.3f} of m out through the open sea by the first take-off" in out.stdout


def test_an_earlier_takeoff_is_not_warned_about(boundary, tmp_path):
    """The advice taken: the first take-off at the loss, nothing has left by then."""
    case, _, _ = boundary
    out = es("run", case, "--restart", *sets("mission.delay=0", "control.duration=30"))
    assert out.returncode == 0, out.stderr[-3000:]
    assert "leaves the box" not in out.stderr and "measured:" not in out.stderr


def test_a_walled_box_and_the_templates_layout_are_not_warned_about(tmp_path):
    cav = tmp_path / "c"
    init = es("init", "cavity", cav, *sets("mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05", "control.duration=2",
                                           "targets.count=50"))
    run = es("run", cav)
    for out in (init, run):
        assert out.returncode == 0, out.stderr[-3000:]
        assert "leaves the box" not in out.stderr and "measured:" not in out.stderr
    assert "eta (survey accomplishment)" in run.stdout and "POS" not in run.stdout  # as it was: eta alone
    uni = es("init", "unije", tmp_path / "u", *sets(*COARSE))
    assert uni.returncode == 0, uni.stderr[-3000:]
    assert "leaves the box" not in uni.stderr and "no estimate" not in uni.stderr
