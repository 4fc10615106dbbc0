# SPDX-License-Identifier: GPL-3.0-or-later
"""The HEDAC potential: P1 finite elements (scikit-fem) on the case's FEM triangle mesh.

Solves ``alpha * lap(u) - u + m = 0`` on the water with ``du/dn = 0`` on every boundary,
in weak form ``alpha (grad u, grad v) + (u, v) = (m, v)``. Lengths are in m, alpha in m^2,
m in 1/m^2 (so u is in 1/m^2 and grad u in 1/m^3).

The matrix never changes during a run: it is assembled and factorised once, and each
control step is one sparse mat-vec (cells -> load vector) and one pair of triangular solves.

m lives on the finite-volume cells; three transfers to the FEM load vector are offered:

- ``nearest`` (the paper's): each FEM node takes m of the nearest cell centre; load M m_nodes.
- ``linear``: m at each node interpolated linearly in the most compact triangle of its
  nearest cell centres that holds it (nonnegative weights); nodes that no short-edged such
  triangle holds (the band between the outermost cell centres and the coast) take a
  weighted least-squares plane
  through the nearby centres. Exact for linear m, so second order; that extrapolation can
  undershoot, so the nodal m is clipped at 0 (m is a density); load M m_nodes.
- ``conservative``: the load (m, phi_i) by midpoint quadrature over the cells,
  ``sum_c m_c A_c phi_i(x_c)``; the phi_i sum to one, so the load (and with Neumann
  conditions the integral of u) carries exactly the integral of m over the cells.

Two scales (`far_alpha`): the kernel of one alpha, about e^(-r / sqrt(alpha)), leaves probability
more than a few sqrt(alpha) away without pull on the agents while any nearby remainder exists. With
a second, far scale A the potential is u = (alpha u_alpha + A u_A) / (alpha + A): near a mass
both parts pull like (alpha u) ~ M / (2 pi r), the paper's behaviour, and beyond sqrt(alpha) the far
part keeps pulling like M / (2 pi r) up to sqrt(A) (for A the domain's area: the whole domain),
so a distant group of probability M at distance R competes with a local remainder m at r as
M / R against m / r. Both parts keep the integral of m, so u does.

Positivity: u >= 0 for m >= 0 whenever the matrix is an M-matrix. With the consistent mass
matrix that needs a Delaunay-like mesh and ``h^2`` well below ``alpha`` (about h^2 < 8 alpha
for equilateral triangles: the templates have h^2/alpha of 2e-3 and 0.13); ``lumped=True``
(row-sum mass) drops that condition and keeps the integral of u.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree
from skfem import Basis, ElementTriP1, MeshTri, asm
from skfem.models.poisson import laplace
from skfem.models.poisson import mass as mass_form

from ergosearch.mesh.femmesh import FemMesh, PointLocator

try:  # optional: a supernodal Cholesky is faster than SuperLU where it is installed
    from sksparse.cholmod import cholesky as _cholmod
except ImportError:  # pragma: no cover - depends on the environment
    _cholmod = None

__all__ = ["Potential", "PROJECTIONS"]

PROJECTIONS = ("nearest", "linear", "conservative")
LINEAR_NEIGHBOURS = 8  # nearest cell centres searched by 'linear' (triangles, or the plane fit)
LINEAR_RADIUS = 2.5  # ... within this many local cell sizes of the node
CHUNK = 2048  # nodes per batch of the triangle search of 'linear'
NEAR_ELEMENTS = 6  # candidates (by centroid) for the element nearest a point outside the mesh


class _Factor:
    """A once-factorised SPD matrix: CHOLMOD where importable, else SuperLU (symmetric mode)."""

    def __init__(self, a: sp.csr_matrix) -> None:
        a = sp.csc_matrix(a)
        if _cholmod is not None:
            self.backend = "cholmod"
            self._solve = _cholmod(a)
        else:
            self.backend = "splu"
            self._solve = splu(a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                               options={"SymmetricMode": True}).solve

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._solve(b)


def shape_gradients(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Gradients (M,3,2) in 1/m of the three P1 shape functions of each triangle."""
    p0, p1, p2 = (points[triangles[:, k]] for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    g1 = np.column_stack([e2[:, 1], -e2[:, 0]]) / det[:, None]
    g2 = np.column_stack([-e1[:, 1], e1[:, 0]]) / det[:, None]
    return np.stack([-g1 - g2, g1, g2], axis=1)


def _barycentric(points: np.ndarray, triangles: np.ndarray, elements: np.ndarray,
                 xy: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (K,3) of xy (K,2) in the given elements (K,), maybe negative."""
    g = shape_gradients(points, triangles[elements])
    p0 = points[triangles[elements, 0]]
    lam12 = np.einsum("kjd,kd->kj", g[:, 1:], xy - p0)
    return np.column_stack([1.0 - lam12.sum(axis=1), lam12])


def _lsq_weights(nodes: np.ndarray, cell_xy: np.ndarray, cell_areas: np.ndarray,
                 tree: cKDTree) -> tuple[np.ndarray, np.ndarray]:
    """Weights and cell indices (N,k) of a weighted least-squares plane through the cell values
    near each node (exact for linear m).

    Neighbours: up to LINEAR_NEIGHBOURS cell centres within LINEAR_RADIUS local cell sizes
    (so the fit does not reach across an obstacle); a node whose neighbours cannot carry a
    plane (fewer than 3 or collinear) takes its nearest cell.
    """
    k = min(LINEAR_NEIGHBOURS, len(cell_xy))
    d, idx = tree.query(nodes, k=k)
    d, idx = d.reshape(len(nodes), k), idx.reshape(len(nodes), k)
    h = np.sqrt(cell_areas[idx[:, 0]])[:, None]
    use = d <= LINEAR_RADIUS * h
    use[:, 0] = True
    dx = (cell_xy[idx] - nodes[:, None, :]) / h[:, :, None]  # dimensionless offsets
    w = np.where(use, np.exp(-0.5 * (d / h) ** 2), 0.0)
    v = np.concatenate([np.ones((len(nodes), k, 1)), dx], axis=2)  # (N,k,3) design
    g = np.einsum("nk,nki,nkj->nij", w, v, v)
    ev = np.linalg.eigvalsh(g)
    ok = (use.sum(axis=1) >= 3) & (ev[:, 0] > 1e-8 * ev[:, -1])
    e0 = np.zeros((int(ok.sum()), 3, 1))
    e0[:, 0] = 1.0
    r = np.zeros((len(nodes), 3))
    r[ok] = np.linalg.solve(g[ok], e0)[..., 0]
    weights = np.einsum("nkj,nj->nk", v, r) * w
    weights[~ok] = 0.0
    weights[~ok, 0] = 1.0
    return weights, idx


def _local_triangles(nodes: np.ndarray, cell_xy: np.ndarray, cell_areas: np.ndarray,
                     idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each node, the most compact triangle of its nearby cell centres idx (N,k) that holds
    it and has no edge longer than LINEAR_RADIUS local cell sizes (so it bridges no obstacle).

    Returns (found (N,) bool, vertices (N,3) cell indices, barycentric weights (N,3) >= 0).
    """
    k = idx.shape[1]
    combos = np.array([c for c in combinations(range(k), 3)])  # (T,3)
    verts = idx[:, combos]  # (N,T,3)
    c = cell_xy[verts]  # (N,T,3,2)
    e1, e2 = c[:, :, 1] - c[:, :, 0], c[:, :, 2] - c[:, :, 0]
    det = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    size2 = (e1 ** 2).sum(-1) + (e2 ** 2).sum(-1) + ((e2 - e1) ** 2).sum(-1)
    longest = np.maximum.reduce([(e1 ** 2).sum(-1), (e2 ** 2).sum(-1), ((e2 - e1) ** 2).sum(-1)])
    h2 = cell_areas[verts].max(axis=2)
    ok = (np.abs(det) > 1e-9 * size2) & (longest <= LINEAR_RADIUS ** 2 * h2)
    r = nodes[:, None, :] - c[:, :, 0]
    safe = np.where(ok, det, 1.0)
    l1 = (r[..., 0] * e2[..., 1] - r[..., 1] * e2[..., 0]) / safe
    l2 = (e1[..., 0] * r[..., 1] - e1[..., 1] * r[..., 0]) / safe
    lam = np.stack([1.0 - l1 - l2, l1, l2], axis=-1)
    ok &= lam.min(axis=-1) >= -1e-12
    best = np.argmin(np.where(ok, size2, np.inf), axis=1)
    rows = np.arange(len(nodes))
    found = ok[rows, best]
    lam = np.clip(lam[rows, best], 0.0, None)
    return found, verts[rows, best], lam / lam.sum(axis=1, keepdims=True)


def _linear_weights(nodes: np.ndarray, cell_xy: np.ndarray, cell_areas: np.ndarray,
                    tree: cKDTree) -> sp.csr_matrix:
    """(N,C) linear interpolation of cell-centre values to the nodes.

    A node inside a compact triangle of its nearest cell centres takes that triangle's
    barycentric weights (nonnegative); the others (the band between the outermost cell
    centres and the coast, where no such triangle holds them) take a least-squares plane
    (_lsq_weights), an extrapolation whose weights can be negative.
    """
    k = min(LINEAR_NEIGHBOURS, len(cell_xy))
    idx = tree.query(nodes, k=k)[1].reshape(len(nodes), k)
    parts = [_local_triangles(nodes[s], cell_xy, cell_areas, idx[s])  # chunks bound the memory
             for s in (slice(i, i + CHUNK) for i in range(0, len(nodes), CHUNK))]
    found, verts, lam = (np.concatenate(x) for x in zip(*parts))
    rows = [np.repeat(np.nonzero(found)[0], 3)]
    cols = [verts[found].ravel()]
    vals = [lam[found].ravel()]
    rest = np.nonzero(~found)[0]
    if rest.size:
        w, idx = _lsq_weights(nodes[rest], cell_xy, cell_areas, tree)
        rows.append(np.repeat(rest, w.shape[1]))
        cols.append(idx.ravel())
        vals.append(w.ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(len(nodes), len(cell_xy)))


class Potential:
    """The HEDAC potential of one FEM mesh and one cell layout; factorised once.

    fem: the P1 mesh (m); alpha: m^2; cell_xy (C,2) or (C,3): FVM cell centres (m);
    cell_areas (C,): m^2; projection: 'nearest', 'linear' or 'conservative' (module doc);
    lumped: row-sum (lumped) mass matrix instead of the consistent one.
    """

    def __init__(self, fem: FemMesh, alpha: float, cell_xy: np.ndarray, cell_areas: np.ndarray,
                 projection: str = "nearest", lumped: bool = False, far_alpha: float | None = None) -> None:
        alpha = float(alpha)
        if not (np.isfinite(alpha) and alpha > 0):
            raise ValueError(f"Potential: alpha must be a positive number of m^2, got {alpha}")
        if far_alpha is not None and not (np.isfinite(far_alpha) and far_alpha > 0):
            raise ValueError(f"Potential: far_alpha must be a positive number of m^2, got {far_alpha}")
        if projection not in PROJECTIONS:
            raise ValueError(f"Potential: projection must be one of {', '.join(PROJECTIONS)}, got {projection!r}")
        cell_xy = np.ascontiguousarray(np.asarray(cell_xy, dtype=float)[:, :2])
        cell_areas = np.asarray(cell_areas, dtype=float).ravel()
        if len(cell_areas) != len(cell_xy) or len(cell_xy) == 0:
            raise ValueError(f"Potential: {len(cell_xy)} cell centres but {len(cell_areas)} cell areas")
        self.fem = fem
        self.alpha = alpha
        self.projection = projection
        self.lumped = bool(lumped)
        self.n_cells = len(cell_xy)
        self.points = np.ascontiguousarray(fem.points[:, :2], dtype=float)
        self.triangles = np.ascontiguousarray(fem.triangles, dtype=np.int64)

        if np.bincount(self.triangles.ravel(), minlength=len(self.points)).min() == 0:
            raise ValueError("Potential: the FEM mesh has nodes in no triangle (the matrix would be singular)")
        mesh = MeshTri(np.ascontiguousarray(self.points.T), np.ascontiguousarray(self.triangles.T))
        basis = Basis(mesh, ElementTriP1())
        stiffness = asm(laplace, basis).tocsr()
        mass = asm(mass_form, basis).tocsr()
        self.node_weights = np.asarray(mass.sum(axis=1)).ravel()  # integral of phi_i, m^2
        if self.lumped:
            mass = sp.diags(self.node_weights, format="csr")
        self.matrix = (alpha * stiffness + mass).tocsr()
        self.factorizations = 0
        self._factor = self._factorize(self.matrix)
        # two scales: u = (alpha u_alpha + far_alpha u_far) / (alpha + far_alpha) (see the module doc)
        self.far_alpha = None if far_alpha is None else float(far_alpha)
        self._far = None if far_alpha is None else self._factorize((self.far_alpha * stiffness + mass).tocsr())

        self.grad_phi = shape_gradients(self.points, self.triangles)  # (M,3,2), 1/m
        self.locator = PointLocator(self.points, self.triangles)
        self._centroids = cKDTree(self.points[self.triangles].mean(axis=1))

        self._mass = mass
        if projection == "conservative":
            self._load = self._conservative_load(cell_xy, cell_areas)
            self._nodal = (sp.diags(1.0 / self.node_weights) @ self._load).tocsr()
        else:
            cells = cKDTree(cell_xy)
            if projection == "nearest":
                near = cells.query(self.points)[1]
                self._nodal = sp.csr_matrix((np.ones(len(near)), (np.arange(len(near)), near)),
                                            shape=(len(near), self.n_cells))
                self._load = (mass @ self._nodal).tocsr()
            else:  # the load is M max(P m, 0): not a fixed matrix
                self._nodal = _linear_weights(self.points, cell_xy, cell_areas, cells)

    @property
    def backend(self) -> str:
        """'cholmod' or 'splu': the sparse factorisation in use."""
        return self._factor.backend

    def _factorize(self, a: sp.csr_matrix) -> _Factor:
        self.factorizations += 1
        return _Factor(a)

    def _nearest_elements(self, xy: np.ndarray) -> np.ndarray:
        """For points outside the mesh: of the elements with the NEAR_ELEMENTS nearest centroids,
        the one the point is least outside (largest smallest barycentric coordinate), so a point
        just across a boundary edge gets the element of that edge."""
        k = min(NEAR_ELEMENTS, len(self.triangles))
        cand = self._centroids.query(xy, k=k)[1].reshape(len(xy), k)
        lam = _barycentric(self.points, self.triangles, cand.ravel(), np.repeat(xy, k, axis=0))
        best = np.argmax(lam.min(axis=1).reshape(len(xy), k), axis=1)
        return cand[np.arange(len(xy)), best]

    def _elements(self, xy: np.ndarray) -> np.ndarray:
        """Element (K,) holding each point (the nearest one for points outside the mesh)."""
        elements, _ = self.locator.locate(xy)
        out = elements < 0
        if out.any():
            elements[out] = self._nearest_elements(xy[out])
        return elements

    def _conservative_load(self, cell_xy: np.ndarray, cell_areas: np.ndarray) -> sp.csr_matrix:
        """(N,C) matrix of A_c phi_i(x_c); every column sums to A_c."""
        elements, bary = self.locator.locate(cell_xy)
        out = elements < 0
        if out.any():
            # a cell centre outside the FEM polygon: the nearest element, with its barycentric
            # coordinates clipped to the triangle so the weights stay nonnegative and sum to one
            elements[out] = self._nearest_elements(cell_xy[out])
            lam = np.clip(_barycentric(self.points, self.triangles, elements[out], cell_xy[out]), 0.0, None)
            bary[out] = lam / lam.sum(axis=1, keepdims=True)
        rows = self.triangles[elements].ravel()
        cols = np.repeat(np.arange(len(cell_xy)), 3)
        vals = (bary * cell_areas[:, None]).ravel()
        return sp.csr_matrix((vals, (rows, cols)), shape=(len(self.points), len(cell_xy)))

    def load(self, m_cells: np.ndarray) -> np.ndarray:
        """Load vector (N,) (m, phi_i) (dimensionless) from m (C,) in 1/m^2 on the cells."""
        m_cells = np.asarray(m_cells, dtype=float)
        if m_cells.shape != (self.n_cells,):
            raise ValueError(f"Potential: m has shape {m_cells.shape}, expected ({self.n_cells},)")
        if self.projection == "linear":
            return self._mass @ np.maximum(self._nodal @ m_cells, 0.0)
        return self._load @ m_cells

    def solve(self, m_cells: np.ndarray) -> np.ndarray:
        """u (N,) in 1/m^2 at the FEM nodes for m (C,) in 1/m^2 on the cells."""
        b = self.load(m_cells)
        u = self._factor.solve(b)
        if self._far is None:
            return u
        a, f = self.alpha, self.far_alpha
        return (a * u + f * self._far.solve(b)) / (a + f)

    def nodal_m(self, m_cells: np.ndarray) -> np.ndarray:
        """m (N,) at the FEM nodes as the potential sees it (for reports and VTK).

        'conservative' gives the load divided by the integral of each phi_i (a local average);
        'linear' clips the extrapolated values at the coast to m >= 0.
        """
        m = self._nodal @ np.asarray(m_cells, dtype=float)
        return np.maximum(m, 0.0) if self.projection == "linear" else m

    def integral(self, u: np.ndarray) -> float:
        """Integral over the FEM mesh of the P1 field with nodal values u (N,)."""
        return float(self.node_weights @ u)

    def gradient(self, u: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """grad u (K,2) at points xy (K,2) in m, from the P1 element holding each point
        (a point outside the mesh uses the nearest element, see _nearest_elements)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))[:, :2]
        e = self._elements(xy)
        return np.einsum("kj,kjd->kd", u[self.triangles[e]], self.grad_phi[e])
