"""Flow on the finite-volume mesh: face fluxes, their projection to a discretely
divergence-free field, cell velocities, and the templates' currents.

Fluxes are volumetric (m^3/s through each face, positive from owner to neighbour; on boundary
faces, out of the domain). The projection solves one Poisson problem for a potential on the
cells with the two-point Laplacian of the mesh, so that the corrected fluxes sum to zero in every
cell to round-off, on any polyMesh. Walls carry no flux; the open sea keeps its normal flux
(`open_bc="flux"`, after a uniform correction that balances in- and outflow) or takes the flux
that a zero far-field correction potential gives (`open_bc="potential"`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.sparse.linalg import splu

from ergosearch.mesh.fvmesh import FvMesh

__all__ = [
    "Projector",
    "FluxReport",
    "interpolate_to_faces",
    "divergence",
    "imbalance",
    "project",
    "cell_velocity",
    "uniform_flux",
    "open_faces",
    "wall_faces",
    "mean_speed",
]


@dataclass(frozen=True)
class FluxReport:
    """Largest cell imbalance |sum of outflows| relative to the largest face flux, before and after."""

    before: float
    after: float
    max_flux: float  # m^3/s

    def __str__(self) -> str:
        return (f"largest cell imbalance {self.before:.2e} -> {self.after:.2e} "
                f"of the largest face flux ({self.max_flux:.3e} m^3/s)")


def open_faces(mesh: FvMesh) -> np.ndarray:
    """Indices of the faces on non-wall, non-empty patches (open sea: in- and outflow)."""
    idx = [np.arange(p.start, p.start + p.n) for p in mesh.patches if p.type not in ("wall", "empty")]
    return np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)


def wall_faces(mesh: FvMesh) -> np.ndarray:
    """Indices of the faces on wall patches (coast, walls, obstacles)."""
    idx = [np.arange(p.start, p.start + p.n) for p in mesh.patches if p.type == "wall"]
    return np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)


def _weights(mesh: FvMesh) -> np.ndarray:
    """Linear interpolation weights of the owner on internal faces (OpenFOAM's)."""
    ni = mesh.n_internal
    sf = mesh.face_areas[:ni]
    cf = mesh.face_centres[:ni]
    cp = mesh.cell_centres[mesh.owner[:ni]]
    cn = mesh.cell_centres[mesh.neighbour]
    dp = np.abs(np.einsum("ij,ij->i", sf, cf - cp))
    dn = np.abs(np.einsum("ij,ij->i", sf, cn - cf))
    return dn / (dp + dn)


def interpolate_to_faces(mesh: FvMesh, u_cells: np.ndarray) -> np.ndarray:
    """Face fluxes (F,) m^3/s from cell velocities (C,3) m/s: linear on internal faces, the owner's
    value on open faces (zero gradient), zero on walls and empty faces."""
    ni = mesh.n_internal
    u = np.asarray(u_cells, dtype=float)
    flux = np.zeros(mesh.n_faces)
    w = _weights(mesh)
    uf = w[:, None] * u[mesh.owner[:ni]] + (1 - w)[:, None] * u[mesh.neighbour]
    flux[:ni] = np.einsum("ij,ij->i", uf, mesh.face_areas[:ni])
    of = open_faces(mesh)
    flux[of] = np.einsum("ij,ij->i", u[mesh.owner[of]], mesh.face_areas[of])
    return flux


def uniform_flux(mesh: FvMesh, velocity: tuple[float, float]) -> np.ndarray:
    """Face fluxes of a uniform velocity (m/s) on internal and open faces; zero on walls."""
    v = np.array([velocity[0], velocity[1], 0.0])
    flux = mesh.face_areas @ v
    flux[wall_faces(mesh)] = 0.0
    flux[mesh.empty_mask()] = 0.0
    return flux


def divergence(mesh: FvMesh, flux: np.ndarray) -> np.ndarray:
    """Net outflow of every cell (C,), m^3/s."""
    ni = mesh.n_internal
    div = np.bincount(mesh.owner, weights=flux, minlength=mesh.n_cells)
    div -= np.bincount(mesh.neighbour, weights=flux[:ni], minlength=mesh.n_cells)
    return div


def imbalance(mesh: FvMesh, flux: np.ndarray) -> float:
    """Largest |net outflow| of a cell relative to the largest |face flux| (0 for no flow)."""
    scale = float(np.abs(flux).max(initial=0.0))
    return float(np.abs(divergence(mesh, flux)).max() / scale) if scale > 0 else 0.0


def _laplacian(mesh: FvMesh, dirichlet_faces: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """Two-point Laplacian A (graph Laplacian, SPD up to the null space) with face coefficients
    c_f = |Sf|^2 / (Sf . d); Dirichlet (zero) on `dirichlet_faces`."""
    ni, nc = mesh.n_internal, mesh.n_cells
    own, nei = mesh.owner[:ni], mesh.neighbour
    sf = mesh.face_areas[:ni]
    d = mesh.cell_centres[nei] - mesh.cell_centres[own]
    c = np.einsum("ij,ij->i", sf, sf) / np.einsum("ij,ij->i", sf, d)
    sfb = mesh.face_areas[dirichlet_faces]
    db = mesh.face_centres[dirichlet_faces] - mesh.cell_centres[mesh.owner[dirichlet_faces]]
    cb = np.einsum("ij,ij->i", sfb, sfb) / np.einsum("ij,ij->i", sfb, db)
    rows = np.concatenate([own, nei, own, nei, mesh.owner[dirichlet_faces]])
    cols = np.concatenate([own, nei, nei, own, mesh.owner[dirichlet_faces]])
    vals = np.concatenate([c, c, -c, -c, cb])
    a = sp.csc_matrix((vals, (rows, cols)), shape=(nc, nc))
    return a, c, cb


class Projector:
    """Makes face fluxes of one mesh discretely divergence-free: F <- F - c_f (phi_N - phi_P),
    A phi = -div F. The Laplacian A is assembled and factorised once (SuperLU in symmetric mode
    with a minimum-degree ordering of A + A^T: A is SPD once one cell of each part without a
    Dirichlet face is pinned), so that projecting many snapshots costs one pair of triangular
    solves each; on the Unije mesh at 10 m (1M cells) a factorisation per snapshot took minutes
    and 3.5 GB.

    Walls and empty faces are set to zero flux. `open_bc="flux"` keeps the open-sea fluxes
    (balanced first by a correction proportional to face area); `"potential"` lets them change
    (zero correction potential outside)."""

    def __init__(self, mesh: FvMesh, open_bc: str = "flux"):
        if open_bc not in ("flux", "potential"):
            raise ValueError("open_bc must be 'flux' or 'potential'")
        self.mesh, self.open_bc = mesh, open_bc
        self._walls = np.concatenate([wall_faces(mesh), np.flatnonzero(mesh.empty_mask())])
        self._open = open_faces(mesh)
        self._area = np.linalg.norm(mesh.face_areas[self._open], axis=1)
        self._dir = self._open if open_bc == "potential" else np.zeros(0, dtype=np.int64)
        a, self._c, self._cb = _laplacian(mesh, self._dir)
        ncomp, labels = connected_components(a, directed=False)
        anchored = np.zeros(ncomp, dtype=bool)
        anchored[labels[mesh.owner[self._dir]]] = True
        free = np.ones(mesh.n_cells, dtype=bool)
        for k in np.flatnonzero(~anchored):
            free[np.flatnonzero(labels == k)[0]] = False
        self._idx = np.flatnonzero(free)
        self._a = a[self._idx][:, self._idx].tocsc()
        self._lu = splu(self._a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def __call__(self, flux: np.ndarray) -> tuple[np.ndarray, FluxReport]:
        """The projected fluxes (F,) m^3/s and the imbalance report."""
        mesh = self.mesh
        f = np.array(flux, dtype=float)
        before = imbalance(mesh, f)
        f[self._walls] = 0.0
        if self.open_bc == "flux" and len(self._open):
            f[self._open] -= self._area * (f[self._open].sum() / self._area.sum())
        rhs = -divergence(mesh, f)[self._idx]
        sol = self._lu.solve(rhs)
        sol += self._lu.solve(rhs - self._a @ sol)  # one step of iterative refinement
        phi = np.zeros(mesh.n_cells)
        phi[self._idx] = sol
        ni = mesh.n_internal
        f[:ni] -= self._c * (phi[mesh.neighbour] - phi[mesh.owner[:ni]])
        if len(self._dir):
            f[self._dir] += self._cb * phi[mesh.owner[self._dir]]
        f = _sweep_residual(mesh, f, self._dir)
        return f, FluxReport(before=before, after=imbalance(mesh, f), max_flux=float(np.abs(f).max(initial=0.0)))


def project(mesh: FvMesh, flux: np.ndarray, open_bc: str = "flux") -> tuple[np.ndarray, FluxReport]:
    """One snapshot through a `Projector` (for many snapshots of one mesh, keep the Projector)."""
    return Projector(mesh, open_bc)(flux)


def _sweep_residual(mesh: FvMesh, flux: np.ndarray, sink_faces: np.ndarray) -> np.ndarray:
    """Remove the round-off left by the solve: push every cell's net outflow to its parent along a
    breadth-first spanning tree of the cells (deepest first), one face flux change per cell. The
    root of each part keeps the part's total, which is the exact sum of its boundary fluxes up to
    round-off; where the part has a face in `sink_faces` (open sea with a free flux) the root is
    such a cell and its remainder leaves through that face."""
    ni, nc = mesh.n_internal, mesh.n_cells
    own, nei = mesh.owner[:ni], mesh.neighbour
    g = sp.csr_matrix((np.arange(1, ni + 1, dtype=np.float64), (own, nei)), shape=(nc, nc))
    g = (g + g.T).tocsr()
    ncomp, labels = connected_components(g, directed=False)
    f = flux.copy()
    d = divergence(mesh, f)
    sink_cell = {}
    for fid in sink_faces[::-1]:
        sink_cell[int(labels[mesh.owner[fid]])] = int(fid)
    for k in range(ncomp):
        cells = np.flatnonzero(labels == k)
        root = int(mesh.owner[sink_cell[k]]) if k in sink_cell else int(cells[0])
        order, pred = breadth_first_order(g, root, directed=False, return_predecessors=True)
        depth = np.zeros(nc, dtype=np.int64)
        for v in order[1:].tolist():  # BFS order: a parent always comes before its children
            depth[v] = depth[pred[v]] + 1
        lv = depth[order]
        for level in range(int(lv.max(initial=0)), 0, -1):
            v = order[lv == level]
            p = pred[v]
            fid = np.asarray(g[v, p]).ravel().astype(np.int64) - 1
            sign = np.where(own[fid] == v, -1.0, 1.0)
            f[fid] += sign * d[v]
            np.add.at(d, p, d[v])
            d[v] = 0.0
        if k in sink_cell:
            f[sink_cell[k]] -= d[root]
            d[root] = 0.0
    return f


def cell_velocity(mesh: FvMesh, flux: np.ndarray) -> np.ndarray:
    """Cell velocities (C,3) m/s reconstructed from face fluxes: U_P = sum_f F_out (x_f - x_P) / V_P,
    exact for uniform flow on any mesh."""
    ni, nc = mesh.n_internal, mesh.n_cells
    xf = mesh.face_centres
    xc = mesh.cell_centres
    own, nei = mesh.owner, mesh.neighbour
    acc = np.zeros((nc, 3))
    for k in range(2):  # z carries no flux in a one-cell-thick mesh
        acc[:, k] = (np.bincount(own, weights=flux * (xf[:, k] - xc[own, k]), minlength=nc)
                     - np.bincount(nei, weights=flux[:ni] * (xf[:ni, k] - xc[nei, k]), minlength=nc))
    u = acc / mesh.cell_volumes[:, None]
    u[:, 2] = 0.0
    return u


def mean_speed(mesh: FvMesh, u_cells: np.ndarray) -> float:
    """Area-weighted mean speed of cell velocities, m/s."""
    a = mesh.cell_areas
    return float(np.sum(np.linalg.norm(u_cells[:, :2], axis=1) * a) / a.sum())
