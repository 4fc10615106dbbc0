# SPDX-License-Identifier: GPL-3.0-or-later
"""Threads for the compiled kernels that hold up when the machine is busy.

A parallel region is only as fast as its slowest thread. On a quiet machine the kernels' threads
each have a core and the transport of m runs about 1.5x faster on 2 cores; with other work on
every core, each region waits for a thread the scheduler has put aside, and the same kernel runs
several times slower than on one thread (bench/results/threads.json). Which way is faster
depends on the load at the moment of use, so it is measured, not guessed: `ThreadChoice` times
both as the run goes and uses the faster, trying the other again every so often and at once when
the one in use turns much slower (the load changed).

One thread is the same compiled kernel with numba's thread count set to 1: OpenMP (numba's
threading layer here) then runs the loop in the calling thread, with none of the others woken,
and keeps the vectorised code of the parallel build (a build without `parallel=True` runs the
weno5 kernel 2.2x slower: its many array arguments defeat LLVM's alias checks). Every loop
writes disjoint entries, so the numbers are the same bit for bit either way (tested).
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager

import numba

from ergosearch.runtime import cores, thread_count

__all__ = ["ThreadChoice", "threads"]


def threads() -> int:
    """Threads the kernels may use: the cores this process may run on (its affinity), at most
    ERGOSEARCH_THREADS if set and at most numba's threads for the calling thread
    (`numba.get_num_threads()`: NUMBA_NUM_THREADS, or what the caller set; the sweep's Dask workers
    set 1 per worker thread)."""
    n = min(cores(), numba.get_num_threads())
    env = os.environ.get("ERGOSEARCH_THREADS", "")
    if env.strip():
        n = min(n, thread_count("ERGOSEARCH_THREADS", env))  # ValueError naming it (checked by configure() first)
    return max(1, n)


class ThreadChoice:
    """Serial or parallel for one kernel call site, by the time per unit of work each has taken
    lately (median of the last `window` calls). Each way is tried `window` times first (after one
    warm-up call each, which compiles; the serial way first), then the faster is used; the other is tried again every
    `probe_every` calls, and on the next call when the one in use takes more than `jump` times its
    recent median. With `n_threads` 1 it is always serial and times nothing; `way` "parallel" or
    "serial" fixes the way (benchmarks and tests), "measured" (default) chooses."""

    WAYS = ("measured", "parallel", "serial")

    def __init__(self, n_threads: int | None = None, window: int = 3, probe_every: int = 32, jump: float = 2.0,
                 way: str = "measured"):
        if way not in self.WAYS:
            raise ValueError(f"way must be one of {', '.join(self.WAYS)}, got {way!r}")
        self.way = way
        self.n_threads = threads() if n_threads is None else max(1, int(n_threads))
        self.window, self.probe_every, self.jump = window, probe_every, jump
        self._times = {False: deque(maxlen=window), True: deque(maxlen=window)}
        self._warm = {False: False, True: False}
        self._calls = 0
        self._probe: bool | None = None  # a way to try on the next call
        self.parallel_calls = 0
        self.serial_calls = 0

    def _median(self, parallel: bool) -> float:
        s = sorted(self._times[parallel])
        return s[len(s) // 2]

    def pick(self) -> bool:
        """True: run this call in parallel."""
        if self.n_threads == 1 or self.way != "measured":
            return self.n_threads > 1 and self.way == "parallel"
        for way in (False, True):  # warm up, then fill both windows, alternately
            if not self._warm[way] or len(self._times[way]) < self.window:
                return way
        best = self._median(True) < self._median(False)
        if self._probe is not None:
            return self._probe  # the way other than the one that turned slow
        if self._calls % self.probe_every == 0:
            return not best
        return best

    def record(self, parallel: bool, seconds_per_unit: float) -> None:
        """The time one call took, per unit of its work (e.g. per substep)."""
        self._calls += 1
        if parallel:
            self.parallel_calls += 1
        else:
            self.serial_calls += 1
        if self.n_threads == 1 or self.way != "measured":
            return
        if not self._warm[parallel]:
            self._warm[parallel] = True
            return
        times = self._times[parallel]
        was_probe = self._probe is not None
        self._probe = None
        if len(times) == self.window and not was_probe and seconds_per_unit > self.jump * self._median(parallel):
            self._probe = not parallel  # much slower than lately: is the other way faster now?
        times.append(seconds_per_unit)

    @property
    def parallel(self) -> bool:
        """The way in use now."""
        if self.n_threads == 1 or self.way != "measured":
            return self.n_threads > 1 and self.way == "parallel"
        if any(len(v) == 0 for v in self._times.values()):
            return False
        return self._median(True) < self._median(False)

    @contextmanager
    def timed(self, units: float = 1.0) -> Iterator[bool]:
        """Run the block the way `pick` chooses, timed per unit of its work (e.g. per substep);
        yields True when it runs in parallel."""
        parallel = self.pick()
        before = numba.get_num_threads()
        numba.set_num_threads(min(self.n_threads, numba.config.NUMBA_NUM_THREADS) if parallel else 1)
        t0 = time.perf_counter()
        try:
            yield parallel
        finally:
            self.record(parallel, (time.perf_counter() - t0) / max(units, 1e-300))
            numba.set_num_threads(before)

    @contextmanager
    def using(self) -> Iterator[None]:
        """Run the block (untimed) the way in use now."""
        before = numba.get_num_threads()
        numba.set_num_threads(min(self.n_threads, numba.config.NUMBA_NUM_THREADS) if self.parallel else 1)
        try:
            yield
        finally:
            numba.set_num_threads(before)
