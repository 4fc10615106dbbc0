# SPDX-License-Identifier: GPL-3.0-or-later
"""One writer per case: `run`, `init --force`, `export` and the sweep's points hold the case's lock
while they write (an advisory `fcntl.flock` on CASE/.ergosearch.lock, which also records who holds
it). A second writer is refused at once, naming the holder; a lock left by a process that died is
no lock (the kernel drops a dead process's flock), so it is taken over without asking. On a file
system without flock (some network mounts) the recorded pid decides: a live one holds the case.

The lock file is opened without following a link (O_NOFOLLOW; made anew with O_EXCL) and only
ever emptied when it is ergosearch's own: a lock path that is a link (dangling or not), a folder,
a FIFO, a file with hard links or with content ergosearch did not write is refused, named, and
left as it is (a case that arrives by zip or git with `.ergosearch.lock -> ~/.bashrc`).
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import socket
import stat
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


_OURS = re.compile(r"pid=\d+[^\n]*\n?")  # what `CaseLock` writes into its file (or nothing; or cut short)
_MAX_OURS = 1024  # bytes: a lock file of ours is one short line


def _refuse_foreign(path: Path, st: os.stat_result) -> None:
    """Refuse a lock path that is not a plain file of ergosearch's own: a link (followed, it would
    open and empty its target), a folder, a FIFO, a file with other names or foreign content."""
    if stat.S_ISLNK(st.st_mode):
        raise CaseFileError(f"{path}: the case's lock file is a link (to {os.readlink(path)}); ergosearch makes "
                            "its own lock file and never opens a link for it: remove the link")
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a plain file (a FIFO, socket or device)"
        raise CaseFileError(f"{path}: the case's lock file is {kind}; ergosearch makes its own lock file "
                            "there: move it away")
    if st.st_nlink > 1:
        raise CaseFileError(f"{path}: the case's lock file has other names (hard links: {st.st_nlink}); "
                            "ergosearch makes its own lock file: remove it")


def _check_ours(path: Path, fd: int) -> None:
    """Refuse an opened lock file that ergosearch did not write (it would be emptied)."""
    st = os.fstat(fd)
    _refuse_foreign(path, st)
    text = os.pread(fd, _MAX_OURS + 1, 0) if st.st_size else b""
    if st.st_size > _MAX_OURS or (text and _OURS.fullmatch(text.decode("utf-8", "replace")) is None):
        raise CaseFileError(f"{path}: not a lock file of ergosearch's ({st.st_size} bytes of something else); "
                            "it is left as it is: move it away")


def _open_lock(path: Path) -> int:
    """The lock file, opened without following a link: made anew (O_EXCL), or ergosearch's own."""
    flags = os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK
    try:
        return os.open(path, flags | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        pass
    except OSError as exc:
        raise CaseFileError(f"{path}: cannot make the case's lock file ({exc.strerror})") from None
    try:
        _refuse_foreign(path, os.lstat(path))
        fd = os.open(path, flags)
    except FileNotFoundError:  # removed in between: make it
        return _open_lock(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # made a link in between
            _refuse_foreign(path, os.lstat(path))
        raise CaseFileError(f"{path}: cannot open the case's lock file ({exc.strerror})") from None
    try:
        _check_ours(path, fd)
    except BaseException:
        os.close(fd)
        raise
    return fd


class CaseLock:
    """`with CaseLock(case, "run"):` — hold the case's lock for the block, or raise CaseBusy naming
    the holder's pid and what it is doing. Re-entrant within one process for one case (a sweep
    point's run inside the point's own lock). The lock file is never a link, and never a file that
    ergosearch did not write: such a path is refused, named, and left as it is."""

    _held: dict[Path, int] = {}  # case lock file -> depth, in this process

    def __init__(self, case: str | Path, what: str):
        self.case = Path(case)
        self.what = what
        self.path = CaseLayout(self.case).lock
        self._fd: int | None = None

    @staticmethod
    def _holder(fd: int) -> str:
        try:
            text = os.pread(fd, _MAX_OURS, 0).decode("utf-8", "replace").strip()
        except OSError:
            text = ""
        return text or "another process"

    def _key(self) -> Path:
        return self.case.resolve() / self.path.name  # the case's folder resolved, never the lock's own link

    def __enter__(self) -> CaseLock:
        key = self._key()
        if key in self._held:
            self._held[key] += 1
            return self
        if not self.case.is_dir():
            raise CaseFileError(f"{self.case}: no such case folder")
        fd = _open_lock(self.path)
        try:
            self._take(fd)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid={os.getpid()} on {socket.gethostname()} ({self.what}, "
                          f"{os.path.basename(sys.argv[0]) or 'python'}) since {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n"
                          .encode(), 0)
        except OSError as exc:  # a full disk: the lock is not kept half-taken
            os.close(fd)
            raise CaseFileError(f"{self.path}: cannot write the case's lock file ({exc.strerror})") from None
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        self._held[key] = 1
        return self

    def _take(self, fd: int) -> None:
        """flock the opened lock file, or raise CaseBusy naming the holder."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CaseBusy(f"{self.case}: in use by {self._holder(fd)}; one writer at a time: wait for it to end or "
                           "stop it") from None
        except OSError as exc:
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                raise CaseFileError(f"{self.path}: cannot lock the case ({exc.strerror})") from None
            holder = self._holder(fd).split()
            if holder and holder[0].startswith("pid=") and holder[0][4:].isdigit():
                pid = int(holder[0][4:])
                if pid != os.getpid() and _alive(pid):
                    raise CaseBusy(f"{self.case}: in use by {' '.join(holder)}; one writer at a time") from None

    def __exit__(self, *exc) -> None:
        key = self._key()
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
