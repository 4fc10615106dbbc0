# SPDX-License-Identifier: GPL-3.0-or-later
"""Files written whole or not at all, and never through a link planted in a case.

`atomic_write(out, write, root)` has `write(tmp)` fill a temporary file of its own beside `out`
(created with O_EXCL, so nothing already there is opened), flushes it to the disk and renames it
over `out`: a reader, a crash or a SIGTERM sees the old file whole or the new one whole, never a
cut one. Before anything is written, `check_file` refuses (CaseFileError naming it) a product path
that is a link (ergosearch never writes links, so one there is not its own: following it would
overwrite its target, replacing it would delete it) or not a plain file, and `check_folder`
refuses a folder of the case that a link takes out of the case (`root`). A write that fails (a
full disk, a file-size limit, an HDF error) is one CaseFileError naming the file; the old file
is kept.

Temporary names are `.<stem>.es-tmp-<pid>-<random><suffix>` (the suffix kept: the writers choose
the format by it); those of a process that is no longer alive (killed mid-write) are removed by
the next write into the same folder, and no other file is.
"""

from __future__ import annotations

import contextlib
import os
import re
import resource
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path

from ergosearch.domain.terms import CaseFileError

__all__ = ["atomic_write", "check_file", "check_folder", "case_root_of", "clear_stale", "process_alive", "TMP_MARK"]

TMP_MARK = ".es-tmp-"
_TMP_NAME = re.compile(r"^\..*\.es-tmp-(\d+)-[a-z0-9_]{8}(\.[^/]*)?$")
_STEM_MAX, _SUFFIX_MAX = 40, 16  # characters of the product's name in its temporary name (a long name stays legal)


def _abs(path: Path) -> Path:
    return Path(os.path.abspath(path))


def _under(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def case_root_of(path: Path) -> Path | None:
    """The nearest folder above `path` that is an ergosearch case (holds constant/search.yaml)."""
    for parent in _abs(path).parents:
        if os.path.isfile(parent / "constant" / "search.yaml"):
            return parent
    return None


def check_folder(folder: Path, root: Path | None = None) -> Path:
    """Refuse a folder inside the case `root` (default: the case holding it) that is, or is reached
    through, a link out of the case, or that is not a folder. Returns `folder`."""
    folder = Path(folder)
    ab = _abs(folder)
    root = case_root_of(ab / "x") if root is None else root
    if root is not None and _under(ab, _abs(root)):
        _inside_case(ab, Path(root))
    if os.path.lexists(ab) and not os.path.isdir(ab):
        raise CaseFileError(f"{folder}: not a folder (ergosearch writes its products into it): move it away")
    return folder


def _inside_case(ab: Path, root: Path) -> None:
    """Refuse a path under the case `root` that a link (at any depth) takes out of the case."""
    real_root = Path(os.path.realpath(root))
    part = _abs(root)
    for name in ab.relative_to(_abs(root)).parts:
        part = part / name
        if not os.path.lexists(part):
            break
        real = Path(os.path.realpath(part))
        if not _under(real, real_root):
            raise CaseFileError(f"{part}: a link out of the case (to {real}); ergosearch writes only inside "
                                f"the case {root}: remove the link")


def check_file(out: Path, root: Path | None = None) -> Path:
    """Refuse (CaseFileError naming it) a product path that is a link, a folder or anything but a
    plain file, or whose folder `check_folder` refuses. Returns `out`."""
    out = Path(out)
    try:
        st = os.lstat(out)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise CaseFileError(f"{out}: cannot be checked ({exc.strerror})") from None
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise CaseFileError(f"{out}: a link (to {os.readlink(out)}), not a file ergosearch wrote; it never "
                            "writes through a link nor replaces one: remove the link")
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise CaseFileError(f"{out}: a folder where ergosearch writes a file: move it away")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise CaseFileError(f"{out}: not a plain file (a FIFO, socket or device) where ergosearch writes a file: "
                            "move it away")
    check_folder(out.parent, case_root_of(out) if root is None else root)
    return out


def process_alive(pid: int) -> bool:
    """Whether a process of this pid is alive (one we may not signal counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def clear_stale(folder: Path) -> list[Path]:
    """Remove the temporary files of writers that are no longer alive from `folder` (plain files
    with ergosearch's temporary names only). Returns what was removed."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TMP_NAME.match(e.name)
        if m is None or int(m.group(1)) == os.getpid() or process_alive(int(m.group(1))):
            continue
        try:
            if e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:
            pass
    return removed


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    """Flush a rename to the disk where the file system lets a folder be flushed (best effort)."""
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _io_error(exc: BaseException, folder: Path) -> str | None:
    """The reason of a failed write, or None for an error that is not one of I/O. An HDF error says
    nothing of its cause: a full disk or a file-size limit is looked for and named."""
    if isinstance(exc, OSError) and exc.errno is not None and exc.errno > 0:
        return exc.strerror or str(exc)
    if not isinstance(exc, (OSError, RuntimeError)):
        return None
    text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    if isinstance(exc, RuntimeError) and "HDF" not in text and "NetCDF" not in text:
        return None
    causes = []
    try:
        st = os.statvfs(folder)
        if st.f_bavail * st.f_frsize < 1 << 20:
            causes.append("the disk is full")
    except OSError:
        pass
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if soft != resource.RLIM_INFINITY:
        causes.append(f"files are limited to {soft:,} bytes here (ulimit -f)")
    return text + (f": {'; '.join(causes)}" if causes else "")


def atomic_write(out: Path, write: Callable[[Path], object], root: Path | None = None) -> Path:
    """`write(tmp)` into a temporary file beside `out`, flushed and renamed over it: `out` is the old
    file or the new one, whole. `root`: the case `out` belongs to (default: the case holding it),
    through whose links nothing is written. Returns `out`."""
    out = check_file(Path(out), root)
    existed = out.exists()
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{out.stem[:_STEM_MAX]}{TMP_MARK}{os.getpid()}-", suffix=out.suffix[:_SUFFIX_MAX],
                                    dir=out.parent)
    except OSError as exc:
        raise CaseFileError(f"{out}: cannot be written ({exc.strerror or exc})") from None
    tmp = Path(name)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())
        finally:
            os.close(fd)
        write(tmp)
        _fsync(tmp)
        os.replace(tmp, out)
    except Exception as exc:
        reason = _io_error(exc, out.parent)
        if reason is None:
            raise
        kept = f"the old {out.name} is kept as it was" if existed else "nothing was written"
        raise CaseFileError(f"{out}: cannot be written ({reason}); {kept}") from None
    finally:
        with contextlib.suppress(OSError):
            if os.path.lexists(tmp):
                tmp.unlink()
    _fsync_folder(out.parent)
    clear_stale(out.parent)
    return out
