"""Competing loads for the benchmarks, started and stopped by the benchmark itself: one busy
single-threaded process per core (what a laptop with other work running, or a ground-station
computer with its own software, gives a search planner), or other ergosearch runs (a crew
planning two more searches on the same machine)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ergosearch.runtime import cores

__all__ = ["competing_load", "competing_runs", "cores"]

BUSY = "while True: pass"


@contextmanager
def _running(commands: list[list[str]], settle: float) -> Iterator[list[subprocess.Popen]]:
    """The commands as processes for the duration of the block (after `settle` s, checked still
    running); killed on leaving it, whatever happens inside."""
    procs = [subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for cmd in commands]
    try:
        time.sleep(settle)
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f"a competing process exited with code {p.returncode}: {p.args}")
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def competing_load(n: int | None = None):
    """n (default: one per core) busy-looping Python processes for the duration of the block."""
    return _running([[sys.executable, "-c", BUSY] for _ in range(n or cores())], 0.5)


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


def competing_runs(work: Path, n: int = 2):
    """n other ergosearch runs (the cavity template, its default size, each in its own case under
    work, restarted whenever it ends) for the duration of the block; past their set-up (reading
    the case, factorising) before it starts."""
    from benchcases import case_in

    cases = [case_in(work, f"peer-{k}", "cavity") for k in range(n)]
    return _running([[sys.executable, "-c", _RUN_LOOP, str(c)] for c in cases], 5.0)
