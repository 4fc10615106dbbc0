"""What a run writes into its case, as it goes (OpenFOAM's habit):

- time directories `<t>/m` (volScalarField) and `<t>/uniform/state.json` + `state.npz` (agents,
  targets, random state, mass budget): everything needed to resume exactly. A time directory is
  written as `<t>.tmp` and renamed, so a directory named by a time is always complete;
- `postProcessing/metrics.csv`, `agents.csv`, `targets.csv`, `timing.csv`: a row per control step
  (per agent for agents.csv), flushed as written; on resume the rows after the resume time are cut.
"""

from __future__ import annotations

import csv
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

__all__ = ["CsvLog", "TimeState", "write_time", "write_start", "written_times",
           "latest_time", "covered_until", "read_csv", "last_time", "read_time", "read_start", "clear_after", "write_targets"]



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
    """Write `<t>/m` and `<t>/uniform/state.*` atomically (as `<t>.tmp`, then renamed)."""
    name = time_name(state.time)
    final = case / name
    tmp = case / f"{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    write_field(tmp / "m", state.m, boundary_m(mesh), DIM_M, location=name)
    _write_state(tmp / "uniform", state)
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    return final


def write_start(case: Path, mesh: FvMesh, state: TimeState) -> Path:
    """The state a run starts from. At t = 0 only `0/uniform/state.*` (0/m is m0, the case's own
    input, and stays as it is); at a later start (OpenDrift particles) a whole time directory."""
    if state.time > 0:
        return write_time(case, mesh, state)
    folder = CaseLayout(case).time_dir(0.0)
    tmp = folder / "uniform.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    _write_state(tmp, state)
    shutil.rmtree(folder / "uniform", ignore_errors=True)
    tmp.rename(folder / "uniform")
    return folder


def read_start(case: Path, mesh: FvMesh, t0: float = 0.0) -> TimeState | None:
    """The state the run in `case` started from at t0 s (`write_start`), or None if it wrote none."""
    js, npz = CaseLayout(case).state_files(t0)
    return read_time(case, mesh, t0) if js.is_file() and npz.is_file() else None


def written_times(case: Path, state: bool = True) -> list[tuple[float, Path]]:
    """(time s, folder) of the complete time directories, increasing: 0 with its m, and every later
    one with its m and (if `state`) the run's state (a folder being written is <t>.tmp, not listed)."""
    out = []
    for d in Path(case).iterdir():
        if not d.is_dir() or d.name.endswith(".tmp"):
            continue
        try:
            t = float(d.name)
        except ValueError:
            continue
        if not (math.isfinite(t) and t >= 0 and (d / "m").is_file()):
            continue
        saved = (d / "uniform" / "state.json").is_file() and (d / "uniform" / "state.npz").is_file()
        if t == 0 or not state or saved:
            out.append((t, d))
    return sorted(out)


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
    """Remove written times after `t` and unfinished `.tmp` directories (before resuming at t)."""
    for d in list(case.iterdir()):
        if not d.is_dir():
            continue
        if d.name.endswith(".tmp"):
            shutil.rmtree(d, ignore_errors=True)
            continue
        try:
            td = float(d.name)
        except ValueError:
            continue
        if td > t + 1e-9:
            shutil.rmtree(d, ignore_errors=True)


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
