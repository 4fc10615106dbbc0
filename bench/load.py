"""A competing load for the benchmarks: one busy single-threaded process per core, started and
stopped by the benchmark itself (what a laptop with other work running, or a ground-station
computer with its own software, gives a search planner)."""

from __future__ import annotations

import subprocess
import sys
import time
from contextlib import contextmanager
from typing import Iterator

from ergosearch.runtime import cores

__all__ = ["competing_load", "cores"]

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
