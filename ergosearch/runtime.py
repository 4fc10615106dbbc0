# SPDX-License-Identifier: GPL-3.0-or-later
"""Process set-up for the entry points (the CLI, sweep workers, benchmarks, the tests); importing
the library changes nothing. `configure()` is called once, before the work starts.

The environment's thread settings are checked first, before numpy, numba or a BLAS reads them:
OPENBLAS_NUM_THREADS, OMP_NUM_THREADS, MKL_NUM_THREADS, NUMBA_NUM_THREADS and ergosearch's own
ERGOSEARCH_THREADS must each be a whole number from 1 to MAX_THREADS (OMP_NUM_THREADS may be a
comma-separated list of them, one per nesting level), NUMBA_THREADING_LAYER one of numba's layer
names. A bad value is refused, not ignored: `configure()` prints one line naming the variable and
what it may be, and exits with code 2 (the code of bad input), before anything is read or written.
A variable set to an empty string counts as unset (it is removed, as the shells' `X= cmd` means).
"""

from __future__ import annotations

import ctypes
import os
import re
import sys
from collections.abc import Mapping

__all__ = ["configure", "cores", "check_environment", "thread_count", "THREAD_VARIABLES", "MAX_THREADS", "GuardedStdout",
           "StdoutLost"]

_limits = None  # the threadpoolctl limiter in force (kept so that it is not collected)

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
                    "ERGOSEARCH_THREADS")
MAX_THREADS = 1024  # more threads than any machine this runs on has cores; numba starts them all
_LAYERS = ("default", "safe", "threadsafe", "forksafe", "omp", "tbb", "workqueue")
_WHOLE = re.compile(r"[0-9]+")


def thread_count(name: str, raw: str) -> int:
    """The thread count an environment variable `name` gives as `raw`; ValueError naming the variable
    and what it may be unless it is a whole number from 1 to MAX_THREADS."""
    text = raw.strip()
    if _WHOLE.fullmatch(text) and 1 <= int(text) <= MAX_THREADS:
        return int(text)
    raise ValueError(f"{name}={raw!r}: expected a whole number of threads from 1 to {MAX_THREADS} "
                     f"(or unset it for the default)")


def check_environment(env: Mapping[str, str] | None = None) -> None:
    """Check the thread settings of the environment (see the module doc); ValueError naming the first
    bad variable and what it may be."""
    env = os.environ if env is None else env
    for name in THREAD_VARIABLES:
        raw = env.get(name)
        if raw is None or not raw.strip():
            continue
        if name == "OMP_NUM_THREADS" and "," in raw:  # one count per nesting level
            try:
                for part in raw.split(","):
                    thread_count(name, part)
            except ValueError:
                raise ValueError(f"{name}={raw!r}: expected a whole number of threads from 1 to {MAX_THREADS}, or a "
                                 "comma-separated list of them (or unset it for the default)") from None
        else:
            thread_count(name, raw)
    layer = env.get("NUMBA_THREADING_LAYER")
    if layer is not None and layer.strip() and layer.strip().lower() not in _LAYERS:
        raise ValueError(f"NUMBA_THREADING_LAYER={layer!r}: expected one of {', '.join(_LAYERS)} (or unset it)")


def configure(blas_threads: int = 1) -> None:
    """Check the environment's thread settings (exit 2 with one line naming a bad one, see the module
    doc), limit BLAS to `blas_threads` threads and make freed large arrays go back to the system.

    Our linear algebra is sparse (SuperLU) and our hot loops are numba kernels with their own
    threads. OpenBLAS's threads spin after each dense call and fight numba's for the cores: a
    control step on the unije template took 29 ms with them and 14 ms without (bench/step.py).
    BLAS libraries already loaded are limited with threadpoolctl; OPENBLAS_NUM_THREADS (unless the
    user set it) covers those loaded later. A user who wants threaded BLAS sets it before starting.
    """
    global _limits
    for name in (*THREAD_VARIABLES, "NUMBA_THREADING_LAYER"):
        if name in os.environ and not os.environ[name].strip():
            del os.environ[name]  # empty: unset (numba would print a parse failure with a traceback)
    try:
        check_environment()
    except ValueError as exc:
        sys.stderr.write(f"error: {exc}\n")
        raise SystemExit(2) from None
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


class StdoutLost(Exception):
    """Standard output cannot be written (a full disk, a closed pipe): not a fault of the case."""

    def __init__(self, exc: OSError):
        super().__init__(exc.strerror or str(exc))


class GuardedStdout:
    """A console's file: sys.stdout (whatever it is at the time), each failed write or flush one
    StdoutLost."""

    def write(self, text: str) -> int:
        try:
            return sys.stdout.write(text)
        except OSError as exc:
            raise StdoutLost(exc) from None

    def flush(self) -> None:
        try:
            sys.stdout.flush()
        except OSError as exc:
            raise StdoutLost(exc) from None

    def __getattr__(self, name: str):
        return getattr(sys.stdout, name)
