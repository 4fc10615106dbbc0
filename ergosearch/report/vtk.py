# SPDX-License-Identifier: GPL-3.0-or-later
"""ParaView files of a report: m on the finite-volume cells and u (with the nodal m) on the FEM
triangles, as VTK unstructured grids (meshio)."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from ergosearch.case.layout import time_name
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.safewrite import atomic_write
from ergosearch.report.run import Frame, Run

__all__ = ["write_vtk", "vtk_paths"]


def _fvm_cells_2d(run: Run) -> tuple[np.ndarray, list[tuple[str, np.ndarray]], np.ndarray]:
    """The back face of every finite-volume cell as a polygon: points (P,3), cell blocks, and the
    cell index of each polygon in block order."""
    mesh = run.case.mesh
    off, fp = mesh.face_offsets, mesh.face_points
    sizes = np.diff(off)
    try:
        back = mesh.back_faces()
    except ValueError as exc:
        raise CaseFileError(f"{run.layout.polymesh}: {exc} (cannot write m for ParaView)") from None
    conns, order = [], []
    for k in np.unique(sizes[back]):
        faces = back[sizes[back] == k]
        conns.append(fp[off[faces][:, None] + np.arange(k)[::-1]])  # reversed: counter-clockwise from +z
        order.append(mesh.owner[faces])
    used, inverse = np.unique(np.concatenate([c.ravel() for c in conns]), return_inverse=True)
    parts = np.split(inverse, np.cumsum([c.size for c in conns])[:-1])
    blocks = [({3: "triangle", 4: "quad"}.get(c.shape[1], "polygon"), p.reshape(c.shape)) for c, p in zip(conns, parts)]
    return mesh.points[used], blocks, np.concatenate(order)


def vtk_paths(folder: Path, t: float) -> list[Path]:
    """The files `write_vtk` writes for time t (s): m_<t>.vtu and u_<t>.vtu."""
    name = time_name(t)
    return [folder / f"m_{name}.vtu", folder / f"u_{name}.vtu"]


def write_vtk(run: Run, frame: Frame, folder: Path) -> list[Path]:
    """m_<t>.vtu (m, 1/m^2, cell data on the FVM cells) and u_<t>.vtu (u and the nodal m, 1/m^2,
    point data on the FEM triangles), both in the plane of the mesh's back faces (z = min z); each
    written whole or not at all, never through a link (`io.safewrite.atomic_write`)."""
    p_m, p_u = vtk_paths(folder, frame.time)
    points, blocks, cells = _fvm_cells_2d(run)
    sizes = [len(c) for _, c in blocks]
    split = np.split(cells, np.cumsum(sizes)[:-1])
    m_mesh = meshio.Mesh(points, blocks, cell_data={"m": [frame.m[c] for c in split],
                                                    "cell": [c.astype(np.int64) for c in split]})
    atomic_write(p_m, lambda tmp: meshio.write(tmp, m_mesh, file_format="vtu"), run.path)
    fem = run.case.fem
    z = np.full(len(fem.points), float(run.case.mesh.points[:, 2].min()))
    u_mesh = meshio.Mesh(np.column_stack([fem.points[:, :2], z]), [("triangle", fem.triangles)],
                         point_data={"u": frame.u, "m": run.potential.nodal_m(frame.m)})
    atomic_write(p_u, lambda tmp: meshio.write(tmp, u_mesh, file_format="vtu"), run.path)
    return [p_m, p_u]
