"""Real OpenFOAM beside ergosearch: run its utilities on a case, and prepare a case for
scalarTransportFoam (the reference the built-in transport is checked and timed against).

OpenFOAM is optional: ergosearch never needs it to run. scalarTransportFoam reads its scalar
under the name T and the fluxes phi if present (otherwise it makes them from U, which are
not divergence-free), so `prepare_scalar_transport` writes both from the case's own data.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from ergosearch.case.foamfiles import DIM_M, boundary_m
from ergosearch.case.folder import Case
from ergosearch.case.layout import time_name
from ergosearch.io.foamio import read_field, write_field, write_surface_field

__all__ = ["BASHRC", "available", "run", "prepare_scalar_transport", "read_T"]

BASHRC = Path("/usr/share/openfoam/etc/bashrc")  # Debian's openfoam package (ESI v1912)
DIM_PHI = [0, 3, -1, 0, 0, 0, 0]


def available() -> bool:
    """True if Debian's OpenFOAM is installed."""
    return BASHRC.is_file()


def run(case: str | Path, *command: str, timeout: float = 3600) -> subprocess.CompletedProcess:
    """Run an OpenFOAM command line in `case` with OpenFOAM's environment; output captured."""
    if not available():
        raise FileNotFoundError(f"{BASHRC}: OpenFOAM is not installed (apt-get install openfoam, or `make openfoam`)")
    script = f"source {BASHRC} >/dev/null 2>&1; cd '{Path(case).resolve()}' && {' '.join(command)}"
    return subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=timeout)


def prepare_scalar_transport(case: str | Path, m: np.ndarray | None = None, flux: np.ndarray | None = None,
                             time: float = 0.0) -> None:
    """Write <time>/T (m, default 0/m) and <time>/phi (the case's projected fluxes of snapshot 0,
    or `flux`) so that scalarTransportFoam transports exactly what ergosearch does."""
    c = Case(case)
    mesh = c.mesh
    m = c.m0 if m is None else m
    if flux is None:
        flux = c.fluxes()[0][0]
    tdir = c.path / time_name(time)
    write_field(tdir / "T", m, boundary_m(mesh), DIM_M, location=time_name(time))
    write_surface_field(tdir / "phi", flux[: mesh.n_internal],
                        [(p.name, p.type, flux[p.slice]) for p in mesh.patches], DIM_PHI, location=time_name(time))


def read_T(case: str | Path, time: float) -> np.ndarray:
    """T (C,) written by scalarTransportFoam at `time` s."""
    c = Case(case)
    return read_field(c.path / time_name(time) / "T", c.mesh.n_cells)[0]


def copy_case(src: str | Path, dst: str | Path) -> Path:
    """Copy a case (without its cache and written times) for an OpenFOAM run."""
    src, dst = Path(src), Path(dst)
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("cache"))
    return dst
