# SPDX-License-Identifier: GPL-3.0-or-later
"""Where everything lives in a case folder: the one place that names its files.

A case is an OpenFOAM case and the whole state of a search (see docs/case-format.md):

    CASE/CASE.foam                 empty, so that ParaView opens the case
    CASE/0/m, 0/U                  m0 (1/m^2) and the flow at t = 0 (m/s)
    CASE/constant/polyMesh/        the finite-volume mesh (one cell thick, front/back 'empty')
    CASE/constant/transportProperties   DT, the diffusion D (m^2/s)
    CASE/constant/search.yaml      the search set-up (human-edited)
    CASE/constant/fem.msh          the FEM triangle mesh (gmsh) for the HEDAC potential
    CASE/constant/flow/<t>/U       flow snapshots of a transient current (if any)
    CASE/constant/<coastline>.geojson   the coastline of a geojson domain (lon/lat)
    CASE/constant/cache/           derived data (fluxes), rebuilt when its sources change
    CASE/system/controlDict, fvSchemes, fvSolution
    CASE/<t>/m, <t>/uniform/state.json + state.npz   what a run writes at its write times
    CASE/postProcessing/           the run's tables (metrics, agents, targets, timing), the set-up
                                   it used, and its exports (trajectories.geojson, m.nc)
    CASE/report/                   what `ergosearch report` draws

It also tells, by name alone, which files and folders of a case are ones ergosearch writes
(`ours_by_name`, `ours_dir`): `init --force` replaces, and a run clears, only those. The time
folders, whose own state tells whether a run wrote them, are `case.output`'s.
"""

from __future__ import annotations

import os
import re
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

__all__ = ["CaseLayout", "time_name", "SETUP_FILE", "FEM_FILE", "POST_DIR", "REPORT_DIR", "PLANS_DIR", "LOCK_FILE",
           "SWEEP_FILES", "is_temporary", "is_plan_file", "ours_by_name", "ours_dir"]

SETUP_FILE = "constant/search.yaml"
FEM_FILE = "constant/fem.msh"
POST_DIR = "postProcessing"
REPORT_DIR = "report"
PLANS_DIR = "plans"
LOCK_FILE = ".ergosearch.lock"
NAME_MAX = 255  # bytes of one name on the usual file systems (ext4, xfs, btrfs, tmpfs)

SWEEP_FILES = frozenset({"sweep-done.json", "sweep-error.txt", "sweep-base.json"})  # a sweep's marks in a case
_INPUTS = {"0": {"m", "U"}, "system": {"controlDict", "fvSchemes", "fvSolution"},
           "constant": {"search.yaml", "fem.msh", "transportProperties"}}
_POLYMESH = frozenset({"points", "faces", "owner", "neighbour", "boundary"})
_POST = frozenset({"metrics.csv", "agents.csv", "targets.csv", "timing.csv", "search.yaml", "trajectories.geojson",
                   "m.nc"})
_PLAN = re.compile(r"agent\d+-flight\d+\.(plan|waypoints)|flights\.(kml|gpx)")
_REPORT = re.compile(r"(eta_kappa|timing|overlay)\.png|domain_.+\.png|[mu]_.+\.vtu|(report|overlay)\.json|"
                     r"search\.(gif|mp4)|map\.html")
# .NAME.tmp-PID, NAME.tmp, NAME.tmp.png, and io.safewrite's .STEM.es-tmp-PID-RANDOM.SUFFIX
_TEMPORARY = re.compile(r"\..+\.tmp-\d+|.+\.tmp(\.[A-Za-z0-9]+)?|\..*\.es-tmp-\d+-[a-z0-9_]{8}(\.[^/]*)?")


def is_temporary(name: str) -> bool:
    """Whether a file name is one of ergosearch's temporaries (written, then renamed over its file)."""
    return _TEMPORARY.fullmatch(name) is not None


def is_plan_file(name: str) -> bool:
    """Whether a file name is one of the flight plans' (postProcessing/plans/)."""
    return _PLAN.fullmatch(name) is not None


def ours_by_name(rel: PurePosixPath, data_files: Collection[str] = ()) -> bool:
    """Whether the file at `rel` (relative to the case folder) is one ergosearch writes there, by its
    name alone; `data_files`: the names of the inputs init copied into constant/ (the set-up names them)."""
    parts, name = rel.parts, rel.name
    if len(parts) == 1:
        return name.endswith(".foam") or name == LOCK_FILE or name in SWEEP_FILES or (
            name.endswith(".tmp") and name[:-4] in SWEEP_FILES)
    top, rest = parts[0], parts[1:]
    if len(rest) == 1 and name in _INPUTS.get(top, ()):
        return True
    if top == "0":
        return len(rest) == 2 and rest[0] in ("uniform", "uniform.tmp") and name in ("state.json", "state.npz")
    if top == "constant":
        return ((len(rest) == 1 and name in data_files) or (rest[:1] == ("polyMesh",) and len(rest) == 2
                and name in _POLYMESH) or (rest[:1] == ("flow",) and len(rest) == 3 and name == "U")
                or rest[0] == "cache")
    if top == POST_DIR:
        if len(rest) == 2 and (rest[0] == PLANS_DIR or is_temporary(rest[0])):  # plans/, and .plans.tmp-PID/
            return is_plan_file(name) or is_temporary(name)
        return len(rest) == 1 and (name in _POST or is_temporary(name))
    if top == REPORT_DIR:
        return len(rest) == 1 and (_REPORT.fullmatch(name) is not None or is_temporary(name))
    return False


def ours_dir(rel: PurePosixPath) -> bool:
    """Whether the folder at `rel` (relative to the case folder, not a time folder of a run) is one
    ergosearch makes there."""
    parts = rel.parts
    if len(parts) == 1:
        return parts[0] in ("0", "constant", "system", POST_DIR, REPORT_DIR)
    if parts[0] == "0":
        return parts[1:] in (("uniform",), ("uniform.tmp",))
    if parts[0] == "constant":
        return parts[1] == "cache" or parts[1:] == ("polyMesh",) or (parts[1] == "flow" and len(parts) <= 3)
    return parts[0] == POST_DIR and len(parts) == 2 and (parts[1] == PLANS_DIR or is_temporary(parts[1]))


def time_name(t: float) -> str:
    """OpenFOAM's 'general' time directory name of a time in seconds."""
    return f"{t:.10g}"


@dataclass(frozen=True)
class CaseLayout:
    """The named paths of a case folder at `root` (nothing is read or checked here)."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    # -- inputs ----------------------------------------------------------------------------------
    @property
    def foam_file(self) -> Path:
        """CASE/CASE.foam; for a name too long to take `.foam`, its first bytes that leave room."""
        raw = os.fsencode(self.root.name)
        return self.root / (os.fsdecode(raw[:NAME_MAX - len(b".foam")]) + ".foam")

    @property
    def constant(self) -> Path:
        return self.root / "constant"

    @property
    def system(self) -> Path:
        return self.root / "system"

    @property
    def setup(self) -> Path:
        return self.root / SETUP_FILE

    @property
    def fem(self) -> Path:
        return self.root / FEM_FILE

    @property
    def polymesh(self) -> Path:
        return self.constant / "polyMesh"

    @property
    def polymesh_files(self) -> list[Path]:
        return [self.polymesh / n for n in ("points", "faces", "owner", "neighbour", "boundary")]

    @property
    def transport_properties(self) -> Path:
        return self.constant / "transportProperties"

    @property
    def flow_dir(self) -> Path:
        return self.constant / "flow"

    def flow_snapshot(self, t: float) -> Path:
        return self.flow_dir / time_name(t) / "U"

    @property
    def flux_cache(self) -> Path:
        return self.constant / "cache" / "fluxes.npz"

    @property
    def m0(self) -> Path:
        return self.root / "0" / "m"

    @property
    def u0(self) -> Path:
        return self.root / "0" / "U"

    @property
    def lock(self) -> Path:
        """The file whose lock marks the case's one writer (`case.lock.CaseLock`)."""
        return self.root / LOCK_FILE

    # -- what a run writes -----------------------------------------------------------------------
    def time_dir(self, t: float) -> Path:
        return self.root / time_name(t)

    def state_files(self, t: float) -> tuple[Path, Path]:
        """(state.json, state.npz) of the run's state at time t (s)."""
        u = self.time_dir(t) / "uniform"
        return u / "state.json", u / "state.npz"

    @property
    def post(self) -> Path:
        return self.root / POST_DIR

    @property
    def metrics(self) -> Path:
        return self.post / "metrics.csv"

    @property
    def agents(self) -> Path:
        return self.post / "agents.csv"

    @property
    def targets(self) -> Path:
        return self.post / "targets.csv"

    @property
    def timing(self) -> Path:
        return self.post / "timing.csv"

    @property
    def run_logs(self) -> list[Path]:
        """The tables a run appends to as it goes (cut back on resume)."""
        return [self.metrics, self.agents, self.timing]

    @property
    def used_setup(self) -> Path:
        """The set-up the run used (its --set and --method applied)."""
        return self.post / "search.yaml"

    @property
    def trajectories(self) -> Path:
        return self.post / "trajectories.geojson"

    @property
    def m_netcdf(self) -> Path:
        return self.post / "m.nc"

    @property
    def plans(self) -> Path:
        """The folder of the flight plans (postProcessing/plans)."""
        return self.post / PLANS_DIR

    @property
    def report(self) -> Path:
        return self.root / REPORT_DIR
