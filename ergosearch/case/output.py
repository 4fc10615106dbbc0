"""What a run writes into its case, as it goes (OpenFOAM's habit):

- time directories `<t>/m` (volScalarField) and `<t>/uniform/state.json` + `state.npz` (agents,
  targets, random state, mass budget): everything needed to resume exactly. A time directory is
  written as `<t>.tmp` and renamed, so a directory named by a time is always complete;
- `postProcessing/metrics.csv`, `agents.csv`, `targets.csv`, `timing.csv`: a row per control step
  (per agent for agents.csv), flushed as written; on resume the rows after the resume time are cut.

Only what ergosearch wrote is cleared or replaced: a time folder is the run's when its name is the
time's own (`time_name`) and its `uniform/state.json` is a run's state of that time (`run_time`);
its temporary is exactly `<time_name(t)>.tmp` holding nothing but the run's files. Any other folder
(`inf/`, `1_000/`, a user's `notes.tmp/`, the `0.2/` a real scalarTransportFoam writes) is kept and
is not one of the run's times; a file of someone else's inside a time folder of the run is kept too.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ergosearch.case.foamfiles import DIM_M, boundary_m
from ergosearch.case.layout import CaseLayout, time_name
from ergosearch.domain.terms import DETECTED, TARGETS, CaseFileError
from ergosearch.io.foamio import read_field, write_field
from ergosearch.mesh.fvmesh import FvMesh

__all__ = ["CsvLog", "TimeState", "write_time", "write_start", "written_times", "run_time", "not_ours_in",
           "check_free", "is_run_temporary", "remove_start", "rename_noreplace", "exchange", "latest_time",
           "covered_until", "read_csv", "last_time", "read_time", "read_start", "clear_after", "write_targets"]

STATE_FILES = ("state.json", "state.npz")
MAX_STATE_JSON = 256 * 2**20  # bytes: a run's state.json is far smaller; a bigger file is not one


class CsvLog:
    """An append-only CSV file with a header; `truncate_after(t)` keeps the rows with time <= t."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = path
        self.columns = columns
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.exists() or path.stat().st_size == 0
        self._file = path.open("a", newline="")
        self._writer = csv.writer(self._file, lineterminator="\n")
        if new:
            self._writer.writerow(columns)
            self._file.flush()

    def write(self, rows: list[list[Any]]) -> None:
        self._writer.writerows([[_fmt(v) for v in row] for row in rows])
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    @staticmethod
    def truncate_after(path: Path, t: float) -> None:
        """Drop the rows whose time is after `t` (s), and any row that is not whole (a last row
        without its newline, a row with too few fields: what a kill or a full disk leaves); keep
        the header. Written to a temporary file and renamed over the old one, so that a kill
        during the cut leaves the old file or the new one, never a part."""
        if not path.exists():
            return
        keep = [*_header(path)]
        keep += [ln for tm, ln in _rows(path) if tm <= t + 1e-9]
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            with tmp.open("w", newline="") as f:
                f.write("".join(ln + "\n" for ln in keep))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)


def _header(path: Path) -> list[str]:
    with path.open(errors="replace") as f:
        first = f.readline()
    return [first.rstrip("\n")] if first.endswith("\n") else []


def _rows(path: Path) -> list[tuple[float, str]]:
    """(time, line) of the whole rows of a postProcessing CSV file: ended by a newline, with the
    header's number of fields and a number in the first."""
    lines = path.read_text(errors="replace").split("\n")
    if len(lines) < 2:
        return []
    fields = lines[0].count(",")
    out = []
    for ln in lines[1:-1]:  # the last piece is "" after a final newline, else a partial row
        if ln.count(",") != fields:
            continue
        try:
            tm = float(ln.split(",", 1)[0])
        except ValueError:
            continue
        if math.isfinite(tm):
            out.append((tm, ln))
    return out


def covered_until(path: Path, t0: float, dt: float) -> float | None:
    """The last time T (s) such that the table has a whole row at every t0 + k dt up to T, in order
    from t0 (a resumed run needs every row before its resume time), or None if not even t0's."""
    if not path.is_file():
        return None
    times = np.array([tm for tm, _ in _rows(path)])
    if len(times) == 0:
        return None
    expected = t0 + dt * np.arange(len(times))
    bad = np.flatnonzero(np.abs(times - expected) > 1e-6 * max(dt, 1e-300) + 1e-9)
    n = int(bad[0]) if len(bad) else len(times)
    return None if n == 0 else float(expected[n - 1])


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


@dataclass
class TimeState:
    """The complete state of a run at a written time."""

    time: float
    step: int
    m: np.ndarray
    meta: dict            # agents, budget, rng state, ... (JSON)
    arrays: dict          # targets etc. (npz)


def _write_state(uniform: Path, state: TimeState) -> None:
    """state.npz and state.json of a state into the folder `uniform`."""
    uniform.mkdir(parents=True, exist_ok=True)
    np.savez(uniform / "state.npz", **state.arrays)
    meta = dict(state.meta, time=state.time, step=state.step)
    (uniform / "state.json").write_text(json.dumps(meta, indent=1))


def write_time(case: Path, mesh: FvMesh, state: TimeState) -> Path:
    """Write `<t>/m` and `<t>/uniform/state.*` atomically (as `<t>.tmp`, then renamed). A `<t>/`
    that is not the run's is refused if it holds an m or a state, else the run's files join it."""
    name = time_name(state.time)
    final = case / name
    tmp = case / f"{name}.tmp"
    check_free(case, [state.time])
    _remove_temporary(tmp)
    write_field(tmp / "m", state.m, boundary_m(mesh), DIM_M, location=name)
    _write_state(tmp / "uniform", state)
    if not final.exists():
        tmp.rename(final)
    elif not not_ours_in(final):
        shutil.rmtree(final)
        tmp.rename(final)
    else:  # someone else's files beside the run's (OpenFOAM's T, phi, uniform/time): kept
        _join(tmp, final, ["m", "uniform/state.npz", "uniform/state.json"])
    return final


def write_start(case: Path, mesh: FvMesh, state: TimeState) -> Path:
    """The state a run starts from. At t = 0 only `0/uniform/state.*` (0/m is m0, the case's own
    input, and stays as it is); at a later start (OpenDrift particles) a whole time directory."""
    if state.time > 0:
        return write_time(case, mesh, state)
    folder = CaseLayout(case).time_dir(0.0)
    uniform, tmp = folder / "uniform", folder / "uniform.tmp"
    _refuse_foreign_state(uniform, "0")
    if tmp.is_symlink() or (tmp.exists() and not _holds_only(tmp, set(STATE_FILES))):
        raise CaseFileError(f"{tmp}: not a folder ergosearch wrote; a run writes its start through it: move it away")
    shutil.rmtree(tmp, ignore_errors=True)
    _write_state(tmp, state)
    if not uniform.exists() or _holds_only(uniform, set(STATE_FILES)):
        shutil.rmtree(uniform, ignore_errors=True)
        tmp.rename(uniform)
    else:
        _join(tmp, uniform, ["state.npz", "state.json"])
    return folder


def remove_start(case: Path) -> None:
    """Remove the start state a run wrote into 0/uniform (and the folder, if nothing else is in it)."""
    uniform = CaseLayout(case).time_dir(0.0) / "uniform"
    if uniform.is_symlink() or not uniform.is_dir() or _state_of(uniform.parent, "0") is None:
        return
    for f in STATE_FILES:
        (uniform / f).unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        uniform.rmdir()


def _join(tmp: Path, final: Path, files: list[str]) -> None:
    """Move the run's `files` (relative paths, state.json last) from `tmp` into `final`, which holds
    files of someone else's too; the folder counts as written only once its state.json is there."""
    if (final / "uniform").is_dir():
        (final / "uniform" / "state.json").unlink(missing_ok=True)
    for rel in files:
        (final / rel).parent.mkdir(exist_ok=True)
        os.replace(tmp / rel, final / rel)
    shutil.rmtree(tmp, ignore_errors=True)


def read_start(case: Path, mesh: FvMesh, t0: float = 0.0) -> TimeState | None:
    """The state the run in `case` started from at t0 s (`write_start`), or None if it wrote none."""
    js, npz = CaseLayout(case).state_files(t0)
    return read_time(case, mesh, t0) if js.is_file() and npz.is_file() else None


def written_times(case: Path, state: bool = True) -> list[tuple[float, Path]]:
    """(time s, folder) of the complete time directories, increasing: `0` with its m, and every later
    one that the run wrote (`run_time`) with its m and (if `state`) its state.npz; a folder being
    written is <t>.tmp, and folders of anyone else's (`0.2/` of OpenFOAM, `inf/`) are not listed."""
    out = []
    for d in Path(case).iterdir():
        if d.is_symlink() or not d.is_dir():
            continue
        t = 0.0 if d.name == "0" else run_time(d)
        if t is None or not (d / "m").is_file():
            continue
        if t == 0 or not state or (d / "uniform" / "state.npz").is_file():
            out.append((t, d))
    return sorted(out)


def _canonical_time(name: str) -> float | None:
    """The time (s) a folder name stands for, if it is exactly `time_name` of a finite time >= 0."""
    try:
        t = float(name)
    except ValueError:
        return None
    return t if math.isfinite(t) and t >= 0 and time_name(t) == name else None


def _state_of(d: Path, name: str) -> dict | None:
    """The run's state in `d/uniform/state.json`, if it is one: a JSON object with the step and the
    time of the folder's name `name`, as `write_time`/`write_start` write it."""
    js = d / "uniform" / "state.json"
    try:
        if js.is_symlink() or not js.is_file() or js.stat().st_size > MAX_STATE_JSON:
            return None
        meta = json.loads(js.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not (isinstance(meta, dict) and isinstance(meta.get("step"), int) and isinstance(meta.get("time"), (int, float))
            and "setup" in meta):
        return None
    return meta if time_name(float(meta["time"])) == name else None


def run_time(d: Path) -> float | None:
    """The time (s) of a time folder written by a run of ergosearch (its name the time's own, its
    uniform/state.json the run's state of that time), or None for any other folder."""
    t = _canonical_time(d.name)
    if t is None or t == 0 or d.is_symlink() or not d.is_dir():
        return None
    return t if _state_of(d, d.name) is not None or _is_run_layout(d) else None


def _is_run_layout(d: Path) -> bool:
    """Whether `d` holds exactly what `write_time` writes, m and uniform/state.json + state.npz (plain
    files): a state of the run that was damaged afterwards is still the run's (passed over on resume)."""
    def files(folder: Path) -> dict[str, bool]:
        return {e.name: e.is_file() and not e.is_symlink() for e in folder.iterdir()}

    top = {e.name: e for e in d.iterdir()}
    if set(top) != {"m", "uniform"} or not top["m"].is_file() or top["m"].is_symlink():
        return False
    uniform = top["uniform"]
    return uniform.is_dir() and not uniform.is_symlink() and files(uniform) == {"state.json": True, "state.npz": True}


def not_ours_in(d: Path) -> list[str]:
    """The entries (relative to `d`) of a run's time folder that the run did not write."""
    out = []
    for e in sorted(d.iterdir()):
        if e.name == "uniform" and e.is_dir() and not e.is_symlink():
            out += [f"uniform/{u.name}" for u in sorted(e.iterdir())
                    if u.name not in STATE_FILES or u.is_symlink() or not u.is_file()]
        elif e.name != "m" or e.is_symlink() or not e.is_file():
            out.append(e.name)
    return out


def _holds_only(d: Path, names: set[str], sub: str = "uniform") -> bool:
    """Whether folder `d` holds only files named in `names` and a folder `sub` holding only state files."""
    for e in d.iterdir():
        if e.is_symlink():
            return False
        if e.is_dir():
            if e.name != sub or not _holds_only(e, set(STATE_FILES), sub=""):
                return False
        elif e.name not in names:
            return False
    return True


def is_run_temporary(d: Path) -> bool:
    """`<time_name(t)>.tmp` holding nothing but what `write_time` puts there."""
    return (d.name.endswith(".tmp") and _canonical_time(d.name[:-4]) is not None and not d.is_symlink()
            and d.is_dir() and _holds_only(d, {"m"}))


def _remove_temporary(tmp: Path) -> None:
    if os.path.lexists(tmp):
        if not is_run_temporary(tmp):
            raise CaseFileError(f"{tmp}: not a folder ergosearch wrote; the run writes its time {tmp.name[:-4]} s "
                                "through it: move it away")
        shutil.rmtree(tmp)


def _refuse_foreign_state(uniform: Path, name: str) -> None:
    if os.path.lexists(uniform / "state.json") and _state_of(uniform.parent, name) is None:
        raise CaseFileError(f"{uniform / 'state.json'}: not a run's state written by ergosearch; a run writes its "
                            "start there: move it away")


def check_free(case: Path, times: list[float]) -> None:
    """Refuse (CaseFileError naming the folder) a time a run is to write whose folder or temporary
    holds what ergosearch would have to replace but did not write: an m or a state that is not the
    run's, a link, a file."""
    for t in times:
        name = time_name(t)
        d, tmp = case / name, case / f"{name}.tmp"
        if os.path.lexists(tmp) and not is_run_temporary(tmp):
            raise CaseFileError(f"{tmp}: not a folder ergosearch wrote; the run writes its time {name} s through it: "
                                "move it away")
        if not os.path.lexists(d) or run_time(d) is not None:
            continue
        if d.is_symlink() or not d.is_dir():
            raise CaseFileError(f"{d}: not a time folder (a link or a file); the run writes its time {name} s "
                                "there: move it away")
        taken = [f for f in ("m", "uniform/state.json", "uniform/state.npz") if os.path.lexists(d / f)]
        if taken or (os.path.lexists(d / "uniform") and not (d / "uniform").is_dir()):
            raise CaseFileError(f"{d}: a time folder ergosearch did not write (its {', '.join(taken) or 'uniform'} is "
                                f"not a run's); the run writes its time {name} s there: move it away")


def latest_time(case: Path) -> float | None:
    """The latest complete written time (> 0) of a run, or None."""
    times = [t for t, _ in written_times(case) if t > 0]
    return times[-1] if times else None


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """One of the numeric CSV files of postProcessing/ as columns; a half-written last line (a
    running case) is skipped. Raises CaseFileError naming the file if it cannot be read."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise CaseFileError(f"{path}: cannot be read ({exc.strerror})") from None
    if not lines:
        raise CaseFileError(f"{path}: empty file (no header)")
    names = [n.strip() for n in lines[0].split(",")]
    rows = lines[1:]
    if rows and rows[-1].count(",") != len(names) - 1:
        rows = rows[:-1]  # being written
    if any(r.count(",") != len(names) - 1 for r in rows):
        raise CaseFileError(f"{path}: rows do not match the header ({', '.join(names)})")
    try:
        data = np.loadtxt(rows, delimiter=",", ndmin=2) if rows else np.zeros((0, len(names)))
    except ValueError as exc:
        raise CaseFileError(f"{path}: not a numeric table ({exc})") from None
    return {n: data[:, i] for i, n in enumerate(names)}


def last_time(path: Path) -> float | None:
    """The time (first column) of the last complete row of one of the postProcessing CSV files,
    read from its tail (cheap on a running case), or None if it has none or cannot be read."""
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            tail = f.read().decode(errors="replace")
    except OSError:
        return None
    rows = tail.split("\n")
    rows = rows[:-1] if not tail.endswith("\n") else rows  # a half-written last row does not count
    for row in reversed([r for r in rows if r.strip()]):
        try:
            return float(row.split(",", 1)[0])
        except ValueError:
            return None
    return None


def read_time(case: Path, mesh: FvMesh, t: float) -> TimeState:
    """Read back a state written by `write_time`."""
    d = case / time_name(t)
    m, _ = read_field(d / "m", mesh.n_cells, nonnegative=True)
    meta = json.loads((d / "uniform" / "state.json").read_text())
    with np.load(d / "uniform" / "state.npz") as z:
        arrays = {k: z[k] for k in z.files}
    return TimeState(time=float(meta["time"]), step=int(meta["step"]), m=m, meta=meta, arrays=arrays)


def clear_after(case: Path, t: float) -> None:
    """Remove the run's time folders after `t` and its unfinished `<t>.tmp` folders (before resuming
    at t); of a time folder holding files of someone else's too, only the run's files go. Nothing
    else is touched."""
    for d in list(case.iterdir()):
        if d.is_symlink() or not d.is_dir():
            continue
        if is_run_temporary(d):
            shutil.rmtree(d)
            continue
        td = run_time(d)
        if td is None or td <= t + 1e-9:
            continue
        if not not_ours_in(d):
            shutil.rmtree(d)
            continue
        for rel in ("uniform/state.json", "uniform/state.npz", "m"):  # the mark of a written time first
            (d / rel).unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            (d / "uniform").rmdir()


_AT_FDCWD, _RENAME_NOREPLACE, _RENAME_EXCHANGE = -100, 1, 2


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """rename(2) with `flags` (Linux renameat2); False where the system or file system has none."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def rename_noreplace(src: Path, dst: Path) -> None:
    """Rename `src` to `dst`, which must not exist (FileExistsError naming it), atomically where the
    system can."""
    if not _renameat2(src, dst, _RENAME_NOREPLACE):
        if os.path.lexists(dst):
            raise FileExistsError(errno.EEXIST, "File exists", str(dst))
        os.rename(src, dst)


def exchange(a: Path, b: Path) -> None:
    """Swap the names of `a` and `b` (both exist): atomically where the system can, else by a third
    name `a.old` (an interruption then leaves b's old entry under it)."""
    if not _renameat2(a, b, _RENAME_EXCHANGE):
        aside = a.with_name(a.name + ".old")
        os.rename(b, aside)
        os.rename(a, b)
        os.rename(aside, a)


def write_targets(path: Path, xy: np.ndarray, status: np.ndarray, t_detect: np.ndarray, agent: np.ndarray) -> None:
    """postProcessing/targets.csv: id, x, y, detected (0/1), detection time (s, empty if not), agent, status."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(TARGETS)
        for i in range(len(xy)):
            det = int(status[i] == DETECTED)
            w.writerow([i, repr(float(xy[i, 0])), repr(float(xy[i, 1])), det,
                        repr(float(t_detect[i])) if det else "", int(agent[i]) if det else "", int(status[i])])
    tmp.replace(path)
