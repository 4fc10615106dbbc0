"""Tests of ergosearch.physics.threads: the thread budget and the measured choice of the way."""

from __future__ import annotations

import numba
import pytest

from ergosearch.physics.threads import ThreadChoice, threads
from ergosearch.runtime import cores


def drive(choice: ThreadChoice, cost, calls: int) -> list[bool]:
    """Run `calls` calls whose time per unit is cost(parallel, k); the ways taken."""
    ways = []
    for k in range(calls):
        p = choice.pick()
        choice.record(p, cost(p, k))
        ways.append(p)
    return ways


def test_threads_follow_affinity_numba_and_the_environment(monkeypatch):
    monkeypatch.delenv("ERGOSEARCH_THREADS", raising=False)
    assert threads() == min(cores(), numba.get_num_threads())
    before = numba.get_num_threads()
    numba.set_num_threads(1)  # a caller's own limit (a Dask worker thread) is kept
    try:
        assert threads() == 1
    finally:
        numba.set_num_threads(before)
    monkeypatch.setenv("ERGOSEARCH_THREADS", "1")
    assert threads() == 1
    monkeypatch.setenv("ERGOSEARCH_THREADS", "64")
    assert threads() == min(cores(), numba.get_num_threads())
    for bad in ("two", "0", "-3", "1.5"):
        monkeypatch.setenv("ERGOSEARCH_THREADS", bad)
        with pytest.raises(ValueError, match="ERGOSEARCH_THREADS"):
            threads()


def test_one_thread_is_always_serial_and_untimed():
    ch = ThreadChoice(1)
    assert not any(drive(ch, lambda p, k: 1.0, 50))
    assert ch.parallel is False and ch.serial_calls == 50


def test_the_faster_way_is_used_after_both_are_measured():
    # quiet: parallel 2 ms, serial 3.5 ms (the unije weno5 step's ratio)
    ch = ThreadChoice(2, probe_every=32)
    ways = drive(ch, lambda p, k: 2.0 if p else 3.5, 200)
    assert ch.parallel
    # after warm-up and the two windows (8 calls) only the periodic probes run serially
    assert sum(not w for w in ways[8:]) <= len(ways[8:]) // 32 + 1
    # busy: threads wait on each other (8x), one thread 1.2x
    ch = ThreadChoice(2)
    drive(ch, lambda p, k: 16.0 if p else 4.2, 200)
    assert not ch.parallel


def test_a_change_of_load_is_followed_within_a_few_calls():
    """Quiet for 100 calls, then busy (threads 8x slower, one thread 1.2x), then quiet again."""
    def cost(p, k):
        busy = 100 <= k < 300
        return (16.0 if busy else 2.0) if p else (4.2 if busy else 3.5)

    ch = ThreadChoice(2, probe_every=32)
    ways = drive(ch, cost, 500)
    assert sum(ways[68:100]) >= 31                # quiet: threads (but for one periodic probe)
    assert not any(ways[105:128])                 # busy: one thread within 5 calls...
    assert sum(ways[105:300]) <= 195 // 32 + 1    # ...and only the periodic probes in threads
    back = next(k for k in range(300, 500) if all(ways[k:k + 20]))
    assert back - 300 <= 2 * 32 + 3               # quiet again: back to threads within two probes


def test_fixed_ways():
    assert all(drive(ThreadChoice(2, way="parallel"), lambda p, k: 9.0 if p else 1.0, 20))
    assert not any(drive(ThreadChoice(2, way="serial"), lambda p, k: 1.0 if p else 9.0, 20))
    assert not any(drive(ThreadChoice(1, way="parallel"), lambda p, k: 1.0, 5))
    with pytest.raises(ValueError, match="way"):
        ThreadChoice(2, way="fast")
