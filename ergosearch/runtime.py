# SPDX-License-Identifier: GPL-3.0-or-later
"""Process set-up for the entry points (the CLI, sweep workers, benchmarks, the tests); importing
the library changes nothing. `configure()` is called once, before the work starts."""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ["configure", "cores"]

_limits = None  # the threadpoolctl limiter in force (kept so that it is not collected)


def configure(blas_threads: int = 1) -> None:
    """Limit BLAS to `blas_threads` threads and make freed large arrays go back to the system.

    Our linear algebra is sparse (SuperLU) and our hot loops are numba kernels with their own
    threads. OpenBLAS's threads spin after each dense call and fight numba's for the cores: a
    control step on the unije template took 29 ms with them and 14 ms without (bench/step.py).
    BLAS libraries already loaded are limited with threadpoolctl; OPENBLAS_NUM_THREADS (unless the
    user set it) covers those loaded later. A user who wants threaded BLAS sets it before starting.
    """
    global _limits
    os.environ.setdefault("OPENBLAS_NUM_THREADS", str(blas_threads))
    import numpy  # noqa: F401  (loads numpy's BLAS, so that the limit reaches it)
    import scipy.linalg  # noqa: F401  (and scipy's, where it has its own)
    from threadpoolctl import threadpool_limits

    _limits = threadpool_limits(limits=int(os.environ["OPENBLAS_NUM_THREADS"]), user_api="blas")
    _return_freed_memory()


def _return_freed_memory() -> None:
    """glibc raises its mmap threshold after large frees, so later big numpy temporaries come from
    the heap and freed ones are not given back: a fixed threshold keeps arrays >= 1 MiB in their own
    mappings (returned on free). Set-up temporaries then leave no lasting footprint (bench/transport.py)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD: fixed (this disables the dynamic adjustment)
        libc.mallopt(-1, 8 << 20)  # M_TRIM_THRESHOLD: give back heap tops beyond 8 MiB
    except (OSError, AttributeError):
        pass


def cores() -> int:
    """The cores this process may run on (its affinity), not the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1
