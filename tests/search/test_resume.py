"""Resuming holds up: a second writer is refused, a changed set-up is refused, missing metrics rows
and broken states fall back to an earlier time (and still give the uninterrupted run's numbers),
a finished run writes nothing, and a cut of the tables that fails part-way loses nothing."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.output import CsvLog
from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.search.loop import Search, effective_settings

SMALL = ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05", "control.duration=20", "control.write_interval=4",
         "targets.count=200", "transport.D=1e-6"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, bytes]:
    """A small cavity case run to its end once, and its metrics (the reference)."""
    path = build_case("cavity", tmp_path_factory.mktemp("resume") / "c", SMALL).path
    c = Case(path)
    Search(c, c.settings).run(restart=True)
    return path, (path / "postProcessing/metrics.csv").read_bytes()


@pytest.fixture()
def case(finished, tmp_path) -> Path:
    dst = tmp_path / "c"
    shutil.copytree(finished[0], dst)
    return dst


def stopped(case: Path, steps: int = 57) -> None:
    c = Case(case)
    Search(c, c.settings).run(restart=True, stop_after=steps)  # written every 4 s = 20 steps


def snapshot(case: Path) -> dict[str, bytes]:
    return {str(p.relative_to(case)): p.read_bytes() for p in sorted(case.rglob("*")) if p.is_file()}


def resume(case: Path, overrides: list[str] = (), method: str | None = None):
    c = Case(case)
    return Search(c, effective_settings(c, method, list(overrides))).run()


def test_a_second_run_of_a_running_case_is_refused(case):
    # a long first run (the duration may change on a restart), stopped at the end of the test
    cmd = [sys.executable, "-m", "ergosearch.cli", "run", str(case), "--restart", "--set", "control.duration=2000"]
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        lock = case / ".ergosearch.lock"
        while time.time() < deadline and f"pid={first.pid}" not in (lock.read_text() if lock.is_file() else ""):
            time.sleep(0.05)
        second = subprocess.run([sys.executable, "-m", "ergosearch.cli", "run", str(case)], capture_output=True,
                                text=True, timeout=60)
        assert second.returncode == 2 and "Traceback" not in second.stderr
        assert f"in use by pid={first.pid}" in second.stderr
        again = subprocess.run([sys.executable, "-m", "ergosearch.cli", "init", "cavity", str(case), "--force",
                                *[a for kv in SMALL for a in ("--set", kv)]], capture_output=True, text=True, timeout=60)
        assert again.returncode == 2 and f"pid={first.pid}" in again.stderr
        assert first.poll() is None, "the first run was still running throughout"
    finally:
        first.kill()
        first.wait()
    times = [float(r.split(",", 1)[0]) for r in (case / "postProcessing/metrics.csv").read_text().splitlines()[1:]
             if r.count(",") == 8]
    assert len(times) > 1 and all(b > a for a, b in zip(times, times[1:]))  # one run's rows, no duplicates


@pytest.mark.parametrize("override, key", [(["control.dt=0.1"], "control.dt"), (["targets.seed=5"], "targets.seed"),
                                           (["transport.D=5e-6"], "transport.D"), (["control.alpha=0.1"], "control.alpha")])
def test_a_resume_with_another_set_up_is_refused(case, override, key):
    stopped(case)
    before = snapshot(case)
    with pytest.raises(SettingsError, match=rf"{key}: started with .*use --restart"):
        resume(case, override)
    assert snapshot(case) == before  # nothing cut, nothing written


def test_a_resume_with_another_method_is_refused(case):
    stopped(case)
    with pytest.raises(SettingsError, match="control.method: started with dynamic, now static"):
        resume(case, method="static")


def test_missing_metrics_rows_resume_from_the_last_time_they_cover(case, finished):
    stopped(case)  # states at 4 and 8 s; metrics to 11.4 s
    metrics = case / "postProcessing/metrics.csv"
    lines = metrics.read_text().splitlines(keepends=True)
    metrics.write_text("".join(lines[:1 + 30]))  # rows up to t = 5.8 s: the state at 8 s is not covered
    summary = resume(case)
    assert summary.resumed_from == pytest.approx(4.0)
    assert any("passed over" in n and "up to t = 5.8 s" in n for n in summary.notes)
    assert metrics.read_bytes() == finished[1]


def test_deleted_metrics_refuse_the_resume(case):
    stopped(case)
    (case / "postProcessing/metrics.csv").unlink()
    before = snapshot(case)
    with pytest.raises(CaseFileError, match="no written time can be resumed from.*--restart"):
        resume(case)
    assert snapshot(case) == before


@pytest.mark.parametrize("damage", ["npz_truncated", "json_empty", "json_no_rng", "targets_cut"])
def test_a_broken_state_falls_back_to_the_previous_time(case, finished, damage):
    import numpy as np

    stopped(case)
    u = case / "8/uniform"
    if damage == "npz_truncated":
        data = (u / "state.npz").read_bytes()
        (u / "state.npz").write_bytes(data[: len(data) // 2])
    elif damage == "json_empty":
        (u / "state.json").write_text("{}")
    elif damage == "json_no_rng":
        import json
        meta = json.loads((u / "state.json").read_text())
        del meta["rng"]
        (u / "state.json").write_text(json.dumps(meta))
    else:
        with np.load(u / "state.npz") as z:
            arrays = {k: z[k] for k in z.files}
        for k in ("xy", "status", "t_detect", "agent"):
            arrays[k] = arrays[k][:150]
        np.savez(u / "state.npz", **arrays)
    summary = resume(case)
    assert summary.resumed_from == pytest.approx(4.0)
    assert any(str(case / "8") in n for n in summary.notes)
    assert (case / "postProcessing/metrics.csv").read_bytes() == finished[1]


def test_a_finished_run_resumed_writes_nothing(case):
    before = snapshot(case)
    def mtimes():  # the lock file is the lock's own bookkeeping, not the case's data
        return {p: p.stat().st_mtime_ns for p in case.rglob("*") if p.name != ".ergosearch.lock"}

    before_mtimes = mtimes()
    summary = resume(case)
    assert summary.resumed_from == pytest.approx(20.0) and summary.steps == 100
    assert snapshot(case) == before
    assert mtimes() == before_mtimes


def test_a_partial_last_row_is_dropped_not_glued(case, finished):
    stopped(case)
    metrics = case / "postProcessing/metrics.csv"
    with metrics.open("a") as f:
        f.write("11.6,0.1234")  # what a full disk leaves: a row without its end
    resume(case)
    assert metrics.read_bytes() == finished[1]


def test_a_cut_that_fails_part_way_loses_nothing(case, monkeypatch):
    """The tables are cut through a temporary file renamed over them: a failure before the rename
    (a kill, a full disk) leaves the old file whole."""
    stopped(case)
    metrics = case / "postProcessing/metrics.csv"
    before = metrics.read_bytes()

    def fail(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        CsvLog.truncate_after(metrics, 4.0)
    assert metrics.read_bytes() == before
    assert not list(metrics.parent.glob(".metrics.csv.tmp-*"))


def test_covered_until():
    import tempfile

    from ergosearch.case.output import covered_until as cu

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "m.csv"
        p.write_text("time,a\n0.0,1\n0.2,1\n0.4,1\n0.8,1\n")
        assert cu(p, 0.0, 0.2) == pytest.approx(0.4)   # 0.6 missing
        p.write_text("time,a\n0.0,1\n0.2,1\n0.4")
        assert cu(p, 0.0, 0.2) == pytest.approx(0.2)   # partial last row
        p.write_text("time,a\n")
        assert cu(p, 0.0, 0.2) is None
        assert cu(Path(d) / "none.csv", 0.0, 0.2) is None


def test_end_products_lost_to_a_kill_are_written_by_the_resume(case):
    """A kill after the last time directory but before targets.csv: the resume computes nothing and
    writes what the end of the run writes."""
    targets = case / "postProcessing/targets.csv"
    reference = targets.read_bytes()
    targets.unlink()
    summary = resume(case)
    assert summary.steps == 100 and targets.read_bytes() == reference


def test_a_key_added_since_the_run_started_is_no_change_at_its_default():
    """A run started before leeway.classes existed resumes when it is at its default now; another
    value is a change, named."""
    from ergosearch.search.runsetup import pin_changes

    started = {"control.dt": 3.0}
    assert pin_changes(started, {"control.dt": 3.0, "leeway.classes": 3}) == []
    assert pin_changes(started, {"control.dt": 3.0, "leeway.classes": 2}) == [
        "leeway.classes: started with (not set), now 2"]
    assert pin_changes({"control.dt": 3.0, "leeway.classes": 3}, {"control.dt": 3.0}) != []
