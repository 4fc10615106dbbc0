# SPDX-License-Identifier: GPL-3.0-or-later
"""One writer per case: `run`, `init --force`, `export` and the sweep's points hold the case's lock
while they write (an advisory `fcntl.flock` on CASE/.ergosearch.lock, which also records who holds
it). A second writer is refused at once, naming the holder; a lock left by a process that died is
no lock (the kernel drops a dead process's flock), so it is taken over without asking. On a file
system without flock (some network mounts) the recorded pid decides: a live one holds the case.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import sys
import time
from pathlib import Path

from ergosearch.case.layout import CaseLayout
from ergosearch.domain.terms import CaseFileError

__all__ = ["CaseBusy", "CaseLock"]


class CaseBusy(CaseFileError):
    """Another process is writing the case."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class CaseLock:
    """`with CaseLock(case, "run"):` — hold the case's lock for the block, or raise CaseBusy naming
    the holder's pid and what it is doing. Re-entrant within one process for one case (a sweep
    point's run inside the point's own lock)."""

    _held: dict[Path, int] = {}  # case lock file -> depth, in this process

    def __init__(self, case: str | Path, what: str):
        self.case = Path(case)
        self.what = what
        self.path = CaseLayout(self.case).lock
        self._fd: int | None = None

    def _holder(self) -> str:
        try:
            text = self.path.read_text().strip()
        except OSError:
            text = ""
        return text or "another process"

    def __enter__(self) -> CaseLock:
        key = self.path.resolve()
        if key in self._held:
            self._held[key] += 1
            return self
        if not self.case.is_dir():
            raise CaseFileError(f"{self.case}: no such case folder")
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise CaseFileError(f"{self.path}: cannot open the case's lock file ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise CaseBusy(f"{self.case}: in use by {self._holder()}; one writer at a time: wait for it to end or "
                           "stop it") from None
        except OSError as exc:
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                os.close(fd)
                raise CaseFileError(f"{self.path}: cannot lock the case ({exc.strerror})") from None
            holder = self._holder().split()
            if holder and holder[0].startswith("pid=") and holder[0][4:].isdigit():
                pid = int(holder[0][4:])
                if pid != os.getpid() and _alive(pid):
                    os.close(fd)
                    raise CaseBusy(f"{self.case}: in use by {' '.join(holder)}; one writer at a time") from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"pid={os.getpid()} on {socket.gethostname()} ({self.what}, "
                         f"{os.path.basename(sys.argv[0]) or 'python'}) since {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n"
                         .encode())
        except OSError as exc:  # a full disk: the lock is not kept half-taken
            os.close(fd)
            raise CaseFileError(f"{self.path}: cannot write the case's lock file ({exc.strerror})") from None
        self._fd = fd
        self._held[key] = 1
        return self

    def __exit__(self, *exc) -> None:
        key = self.path.resolve()
        if self._held.get(key, 0) > 1:
            self._held[key] -= 1
            return
        self._held.pop(key, None)
        if self._fd is not None:
            try:
                os.ftruncate(self._fd, 0)
            except OSError:
                pass
            os.close(self._fd)  # closing drops the flock
            self._fd = None
