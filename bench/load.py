"""Competing loads for the benchmarks, started and stopped by the benchmark itself: one busy
single-threaded process per core (what a laptop with other work running, or a ground-station
computer with its own software, gives a search planner), or other ergosearch runs (a crew
planning two more searches on the same machine)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from contextlib import contextmanager
from typing import Iterator

from ergosearch.runtime import cores

__all__ = ["competing_load", "competing_runs", "cores"]

BUSY = "while True: pass"


@contextmanager
def competing_load(n: int | None = None) -> Iterator[list[subprocess.Popen]]:
    """n (default: one per core) busy-looping Python processes for the duration of the block; they
    are killed on leaving it, whatever happens inside."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for _ in range(n or cores())]
    try:
        time.sleep(0.5)  # let them be scheduled before the timing starts
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


_RUN_LOOP = """
import sys
from ergosearch.cli import app
while True:  # the cavity scenario at its default size, over and over, as `ergosearch run --restart` does it
    try:
        app(["run", sys.argv[1], "--restart"])
    except SystemExit as e:
        if e.code:
            raise
"""


@contextmanager
def competing_runs(work: Path, n: int = 2) -> Iterator[list[subprocess.Popen]]:
    """n other ergosearch runs (the cavity template, its default size, each in its own case under
    work, restarted whenever it ends) for the duration of the block; killed on leaving it."""
    from benchcases import case_in

    cases = [case_in(work, f"peer-{k}", "cavity") for k in range(n)]
    procs = [subprocess.Popen([sys.executable, "-c", _RUN_LOOP, str(c)], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for c in cases]
    try:
        time.sleep(5.0)  # past their set-up (reading the case, factorising): into their stepping
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f"a competing ergosearch run exited with code {p.returncode}")
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()
