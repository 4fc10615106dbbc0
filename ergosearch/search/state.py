# SPDX-License-Identifier: GPL-3.0-or-later
"""A run's state at a written time, and where a run resumes.

The state of a search is its parts' states side by side (the world's agents, targets and random
streams; the estimator's budget and stream, and m; the mission; the avoidance's circles), with the
run's pinned set-up. A run resumes from the latest written state that reads back whole and that
metrics.csv covers from the start; a state of another set-up is refused.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

from ergosearch.case.layout import CaseLayout, time_name
from ergosearch.case.output import TimeState, covered_until, read_time, written_times
from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.mesh.fvmesh import FvMesh
from ergosearch.search.runsetup import pin_changes

__all__ = ["resume_point"]

_UNREADABLE = (CaseFileError, ValueError, KeyError, TypeError, OSError, EOFError, zipfile.BadZipFile)
_UNFIT = (ValueError, KeyError, TypeError, IndexError)


def resume_point(layout: CaseLayout, mesh: FvMesh, pinned: dict, t0: float, dt: float,
                 restore: Callable[[TimeState], None]) -> tuple[float | None, list[str]]:
    """Restore (with `restore`) the latest written state of the case that reads back whole, with
    every metrics row from t0 (s) before it at steps of dt (s), and return its time (None: nothing to
    resume) and notes on the times passed over. A state started with another set-up than `pinned`
    is refused (SettingsError); so is a case whose metrics cover no state (CaseFileError)."""
    path: Path = layout.root
    notes: list[str] = []
    times = [t for t, _ in written_times(path) if t > 0]
    if not times:
        return None, notes
    cover = covered_until(layout.metrics, t0, dt)
    for t in reversed(times):
        where = f"{path / time_name(t)}"
        try:
            st = read_time(path, mesh, t)
            started = st.meta.get("setup")
        except _UNREADABLE as exc:
            notes.append(f"{where}: passed over, its state cannot be read ({exc})")
            continue
        if isinstance(started, dict):
            diff = pin_changes(started, pinned)
            if diff:
                raise SettingsError(f"{path}: this run started with another set-up than the one it is resumed "
                                    f"with ({'; '.join(diff[:3])}{'; ...' if len(diff) > 3 else ''}). A resumed "
                                    "run keeps its set-up: use --restart to start again with the new one")
        if cover is None or t > cover + 1e-9:
            notes.append(f"{where}: passed over, {layout.metrics} has the run's rows only up to "
                         f"{'no time' if cover is None else f't = {cover:g} s'}")
            continue
        try:
            restore(st)
        except _UNFIT as exc:
            notes.append(f"{where}: passed over, its state does not fit this case ({exc})")
            continue
        return t, notes
    raise CaseFileError(f"{path}: no written time can be resumed from ({'; '.join(notes[:3])}); use --restart")
