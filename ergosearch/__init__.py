"""ergosearch: ergodic UAV-swarm search for targets drifting with the sea current."""

import os

# Our linear algebra is sparse (SuperLU) and our hot loops are numba kernels with their own
# threads. OpenBLAS's threads spin after each dense call and fight numba's for the cores: a
# control step on the unije template took 29 ms with them and 14 ms without (bench/step.py).
# A user who wants threaded BLAS in the same process sets OPENBLAS_NUM_THREADS before import.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"


def _return_freed_memory() -> None:
    """glibc raises its mmap threshold after large frees, so later big numpy temporaries come from
    the heap and freed ones are not given back: a fixed threshold keeps arrays >= 1 MiB in their own
    mappings (returned on free). Set-up temporaries then leave no lasting footprint (bench/transport.py)."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD: fixed (this disables the dynamic adjustment)
        libc.mallopt(-1, 8 << 20)  # M_TRIM_THRESHOLD: give back heap tops beyond 8 MiB
    except (OSError, AttributeError):
        pass


_return_freed_memory()
