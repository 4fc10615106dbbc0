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
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["CaseLayout", "time_name", "SETUP_FILE", "FEM_FILE", "POST_DIR", "REPORT_DIR"]

SETUP_FILE = "constant/search.yaml"
FEM_FILE = "constant/fem.msh"
POST_DIR = "postProcessing"
REPORT_DIR = "report"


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
        return self.root / f"{self.root.name}.foam"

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
        return self.root / ".ergosearch.lock"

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
    def report(self) -> Path:
        return self.root / REPORT_DIR
