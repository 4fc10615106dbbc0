# SPDX-License-Identifier: GPL-3.0-or-later
"""The OpenFOAM dictionaries and boundary conditions of a case: what `init` writes for m, U, DT
and system/ (scalarTransportFoam, as the paper runs it).
"""

from __future__ import annotations

from pathlib import Path

from foamlib import FoamFile

from ergosearch.case.layout import CaseLayout
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.foamio import read_dict, write_dict
from ergosearch.mesh.fvmesh import FvMesh

__all__ = ["DIM_M", "DIM_U", "DIM_DT", "boundary_m", "boundary_u", "control_times", "check_control_dict", "write_system",
           "write_transport"]


DIM_M = [0, -2, 0, 0, 0, 0, 0]      # m is a 2-D probability density, 1/m^2


DIM_U = [0, 1, -1, 0, 0, 0, 0]


DIM_DT = [0, 2, -1, 0, 0, 0, 0]


def boundary_m(mesh: FvMesh) -> dict[str, dict]:
    """boundaryField of m: walls zeroGradient, open sea inletOutlet (inflow brings m = 0), empty."""
    out = {}
    for p in mesh.patches:
        if p.type == "empty":
            out[p.name] = {"type": "empty"}
        elif p.type == "wall":
            out[p.name] = {"type": "zeroGradient"}
        else:
            out[p.name] = {"type": "inletOutlet", "inletValue": 0.0, "value": 0.0}
    return out


def boundary_u(mesh: FvMesh) -> dict[str, dict]:
    """boundaryField of U: walls noSlip, open sea zeroGradient, empty."""
    out = {}
    for p in mesh.patches:
        if p.type == "empty":
            out[p.name] = {"type": "empty"}
        elif p.type == "wall":
            out[p.name] = {"type": "noSlip"}
        else:
            out[p.name] = {"type": "zeroGradient"}
    return out


def control_times(s: dict) -> dict[str, float]:
    """controlDict's times for the set-up s (s): the transport substep deltaT (scalarTransportFoam's,
    control.dt over the substeps, 10 if none set, as the paper), endTime and writeInterval."""
    return {"deltaT": s["control"]["dt"] / (s["transport"]["substeps"] or 10), "endTime": s["control"]["duration"],
            "writeInterval": s["control"]["write_interval"]}


def check_control_dict(root: Path, s: dict, setup: Path) -> None:
    """The case's system/controlDict holds the times of its set-up (one source of truth: an
    OpenFOAM user edits controlDict, an ergosearch user the set-up); raises CaseFileError naming
    both files and the entry that differs."""
    path = root / "system/controlDict"
    got = read_dict(path)
    for key, want in control_times(s).items():
        if key not in got:
            raise CaseFileError(f"{path}: no {key} entry (it must be {want:g} s, from {setup})")
        value = got[key]
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise CaseFileError(f"{path}: {key} must be a number of seconds, got {value!r}") from None
        if not abs(value - want) <= 1e-9 * max(abs(want), 1e-300):
            name = {"deltaT": "control.dt / transport.substeps", "endTime": "control.duration",
                    "writeInterval": "control.write_interval"}[key]
            raise CaseFileError(f"{path}: {key} {value:g} disagrees with {setup} ({name} gives {want:g} s); the two "
                                "must agree: change the set-up (ergosearch writes controlDict from it with init) or "
                                "set controlDict back")


def write_system(root: Path, s: dict) -> None:
    """Write system/controlDict, fvSchemes and fvSolution for the set-up s (scalarTransportFoam, as the paper)."""
    times = control_times(s)
    write_dict(root / "system/controlDict", "controlDict", {
        "application": "scalarTransportFoam",
        "startFrom": "latestTime",
        "startTime": 0,
        "stopAt": "endTime",
        "endTime": times["endTime"],
        "deltaT": times["deltaT"],
        "writeControl": "adjustableRunTime",
        "writeInterval": times["writeInterval"],
        "purgeWrite": 0,
        "writeFormat": "binary",
        "writePrecision": 17,
        "writeCompression": False,
        "timeFormat": "general",
        "timePrecision": 10,
        "runTimeModifiable": False,
    }, location="system")
    write_dict(root / "system/fvSchemes", "fvSchemes", {
        "ddtSchemes": {"default": "Euler"},
        "gradSchemes": {"default": ("Gauss", "linear")},
        "divSchemes": {"default": "none", "div(phi,m)": ("Gauss", "linearUpwind", "grad(m)"),
                       "div(phi,T)": ("Gauss", "linearUpwind", "grad(T)")},
        "laplacianSchemes": {"default": ("Gauss", "linear", "corrected")},
        "interpolationSchemes": {"default": "linear"},
        "snGradSchemes": {"default": "corrected"},
    }, location="system")
    write_dict(root / "system/fvSolution", "fvSolution", {
        "solvers": {'"(m|T)"': {"solver": "PBiCGStab", "preconditioner": "DILU", "tolerance": 1e-14, "relTol": 0}},
        "SIMPLE": {"nNonOrthogonalCorrectors": 0},
    }, location="system")


def write_transport(root: Path, d: float) -> None:
    """constant/transportProperties with DT = d (m^2/s)."""
    write_dict(CaseLayout(root).transport_properties, "transportProperties",
               {"DT": FoamFile.Dimensioned(float(d), DIM_DT, "DT")}, location="constant")
