"""One writer per case: the lock refuses a second writer at once, naming the holder, and a lock
left by a process that died is taken over."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ergosearch.case.lock import CaseBusy, CaseLock

HOLD = """
import sys, time
from ergosearch.case.lock import CaseLock
with CaseLock(sys.argv[1], "run"):
    print("held", flush=True)
    time.sleep(60)
"""


def hold(case: Path) -> subprocess.Popen:
    """Another process holding the case's lock (until killed)."""
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(case)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    p = hold(tmp_path)
    try:
        t0 = time.perf_counter()
        with pytest.raises(CaseBusy, match=rf"in use by pid={p.pid} on \S+ \(run"):
            with CaseLock(tmp_path, "export"):
                pass
        assert time.perf_counter() - t0 < 1.0  # refused at once, not after a wait
    finally:
        p.kill()
        p.wait()


def test_the_lock_of_a_dead_process_is_taken_over(tmp_path):
    p = hold(tmp_path)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert f"pid={p.pid}" in (tmp_path / ".ergosearch.lock").read_text()  # what it left behind
    with CaseLock(tmp_path, "run"):
        assert f"pid={os.getpid()}" in (tmp_path / ".ergosearch.lock").read_text()


def test_the_lock_is_reentrant_in_one_process_and_released(tmp_path):
    with CaseLock(tmp_path, "sweep point"):
        with CaseLock(tmp_path, "run"):
            pass
        # still held after the inner block: another process is refused
        out = subprocess.run([sys.executable, "-c", HOLD, str(tmp_path)], capture_output=True, text=True, timeout=30)
        assert out.returncode != 0 and "in use by" in out.stderr
    p = hold(tmp_path)  # released: another process takes it
    p.kill()
    p.wait()


def test_a_missing_case_is_named(tmp_path):
    with pytest.raises(Exception, match="no such case folder"):
        with CaseLock(tmp_path / "nope", "run"):
            pass
