"""Steady lid-driven Stokes flow on a 2-D triangle mesh (Taylor-Hood P2/P1).

Solves the dimensionless Stokes problem

    -lap(u) + grad(p) = 0,   div(u) = 0

with u = lid velocity on the lid edges and u = 0 (no slip) on every other
boundary edge (cavity walls and obstacle boundaries).  Lengths are in m,
velocities in m/s; with unit viscosity the pressure is in units of
viscosity * velocity / length (kinematic pressure scale), fixed to zero mean.

Lid corners: a node shared by a lid edge and a no-slip edge gets u = 0
(the usual regularised choice); on the corner lid edges the velocity then
ramps from 0 at the corner to the lid value at the edge midpoint.
"""

from __future__ import annotations

import numpy as np
import skfem
from scipy.sparse import bmat, coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import LinearOperator, cg, splu, spsolve
from skfem import Basis, BilinearForm, ElementTriP1, ElementTriP2, ElementVector, MeshTri, asm
from skfem.helpers import div, grad
from skfem.models.poisson import laplace, mass

from ergosearch.mesh.femmesh import PointLocator

__all__ = ["lid_driven_stokes", "StokesFlow", "PointLocator"]


@BilinearForm
def _divergence(u, q, w):
    return div(u) * q


def _factor_spd(a: csr_matrix):
    """Sparse LU of a symmetric positive definite matrix (symmetric ordering)."""
    return splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True})


def _edge_keys(edges: np.ndarray, n_nodes: int) -> np.ndarray:
    """Order-independent integer key for each node pair in edges (K,2)."""
    e = np.sort(np.asarray(edges, dtype=np.int64), axis=1)
    return e[:, 0] * n_nodes + e[:, 1]


def _lid_facets(mesh: MeshTri, lid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split the boundary facets into (lid facets, no-slip facets)."""
    bfacets = mesh.boundary_facets()
    keys = _edge_keys(mesh.facets[:, bfacets].T, mesh.p.shape[1])
    lid_keys = np.unique(_edge_keys(np.reshape(lid, (-1, 2)), mesh.p.shape[1]))
    is_lid = np.isin(keys, lid_keys)
    if is_lid.sum() != lid_keys.size:
        raise ValueError("some lid edges are not boundary edges of the mesh")
    return bfacets[is_lid], bfacets[~is_lid]


def _p2_shape(bary: np.ndarray) -> np.ndarray:
    """P2 shape functions in skfem's local order (nodes 0,1,2; edges 01,12,02)."""
    l0, l1, l2 = bary.T
    return np.column_stack([l0 * (2 * l0 - 1), l1 * (2 * l1 - 1), l2 * (2 * l2 - 1),
                            4 * l0 * l1, 4 * l1 * l2, 4 * l0 * l2])


class StokesFlow:
    """Solved Taylor-Hood Stokes field with fast point evaluation.

    `mesh` is the solver mesh (input mesh without orphan nodes), `u` the
    vector P2 velocity DOFs (m/s) on `basis_u`, `p` the P1 pressure DOFs."""

    def __init__(self, mesh: MeshTri, basis_u: Basis, basis_p: Basis,
                 u: np.ndarray, p: np.ndarray, lid_nodes: np.ndarray) -> None:
        self.mesh = mesh
        self.basis_u = basis_u
        self.basis_p = basis_p
        self.u = u                                    # vector P2 DOFs, m/s
        self.p = p                                    # P1 DOFs, zero mean
        self.lid_nodes = lid_nodes
        self._scalar = basis_u.with_element(ElementTriP2())
        comps = [u[ix] for ix in basis_u.split_indices()]
        self._ux, self._uy = comps                    # scalar P2 DOFs
        self._locator = PointLocator(mesh.p.T, mesh.t.T)
        self._psi: np.ndarray | None = None

    def _eval_p2(self, fields: list[np.ndarray], xy: np.ndarray) -> np.ndarray:
        elements, bary = self._locator.locate(xy)
        found = elements >= 0
        out = np.zeros((len(elements), len(fields)))
        dofs = self._scalar.element_dofs[:, elements[found]].T   # (n,6)
        phi = _p2_shape(bary[found])
        for k, f in enumerate(fields):
            out[found, k] = np.sum(phi * f[dofs], axis=1)
        return out

    def velocity(self, xy: np.ndarray) -> np.ndarray:
        """Velocity (N,2) in m/s at points xy (N,2) in m; 0 outside the mesh."""
        return self._eval_p2([self._ux, self._uy], xy)

    def stream_function_dofs(self) -> np.ndarray:
        """P2 stream function psi (m^2/s), u = d(psi)/dy, v = -d(psi)/dx.

        Galerkin solution of (grad psi, grad phi) = ((-v, u), grad phi) with
        psi = 0 on the outer boundary (the one holding the lid) and psi an
        unknown constant on each obstacle boundary (multiply connected)."""
        if self._psi is None:
            sb = self._scalar
            ux, uy = sb.interpolate(self._ux), sb.interpolate(self._uy)

            @skfem.LinearForm
            def rhs(v, w):
                return -w["uy"] * grad(v)[0] + w["ux"] * grad(v)[1]

            prolong = _stream_function_space(sb, self.lid_nodes[0])
            a = prolong.T @ asm(laplace, sb) @ prolong
            b = prolong.T @ asm(rhs, sb, ux=ux, uy=uy)
            self._psi = prolong @ _factor_spd(a).solve(b)
        return self._psi

    def stream_function(self, xy: np.ndarray) -> np.ndarray:
        """Stream function (N,) in m^2/s at points xy (N,2); 0 outside the mesh."""
        return self._eval_p2([self.stream_function_dofs()], xy)[:, 0]


def _stream_function_space(sb: Basis, lid_node: int) -> csr_matrix:
    """Prolongation (N, n) onto P2 functions that vanish on the boundary
    component containing lid_node and are constant on every other one."""
    mesh = sb.mesh
    bf = mesh.boundary_facets()
    e = mesh.facets[:, bf]
    graph = coo_matrix((np.ones(e.shape[1]), (e[0], e[1])),
                       shape=(mesh.nvertices, mesh.nvertices))
    _, comp = connected_components(graph, directed=False)
    facet_comp = comp[e[0]]
    index = np.full(sb.N, -2, dtype=np.int64)        # -2: interior (free)
    n_const = 0
    for c in np.unique(facet_comp):
        dofs = sb.get_dofs(facets=bf[facet_comp == c]).all()
        if c == comp[lid_node]:
            index[dofs] = -1                          # outer boundary: psi = 0
        else:
            index[dofs] = n_const                     # obstacle: one constant
            n_const += 1
    interior = np.nonzero(index == -2)[0]
    index[interior] = n_const + np.arange(interior.size)
    rows = np.nonzero(index >= 0)[0]
    return coo_matrix((np.ones(rows.size), (rows, index[rows])),
                      shape=(sb.N, n_const + interior.size)).tocsr()


def _solve_saddle(lap: csr_matrix, b1: csr_matrix, b2: csr_matrix, mass_p: csr_matrix,
                  fixed: np.ndarray, g1: np.ndarray, g2: np.ndarray,
                  rtol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve [[L,0,-B1^T],[0,L,-B2^T],[-B1,-B2,0]] (u1,u2,p) = 0 with u_k = g_k on `fixed`.

    Pressure Schur complement S = sum_k B_k L^-1 B_k^T solved by CG,
    preconditioned with the pressure mass matrix; L is factorised once."""
    n = lap.shape[0]
    free = np.setdiff1d(np.arange(n), fixed)
    l_ii = lap[free][:, free].tocsc()
    l_ib = lap[free][:, fixed]
    lu = _factor_spd(l_ii)
    bi = [bk[:, free].tocsr() for bk in (b1, b2)]
    f = [-(l_ib @ gk[fixed]) for gk in (g1, g2)]
    w = [lu.solve(fk) for fk in f]
    rhs = -sum(bk[:, fixed] @ gk[fixed] for bk, gk in zip((b1, b2), (g1, g2)))
    rhs = rhs - sum(bik @ wk for bik, wk in zip(bi, w))
    rhs -= rhs.mean()                                 # consistent with constant null space

    def schur(p: np.ndarray) -> np.ndarray:
        p = p - p.mean()
        y = lu.solve(np.column_stack([bik.T @ p for bik in bi]))
        return bi[0] @ y[:, 0] + bi[1] @ y[:, 1]

    mlu = _factor_spd(mass_p)

    def precond(r: np.ndarray) -> np.ndarray:
        z = mlu.solve(r)
        return z - z.mean()

    npr = rhs.size
    p, info = cg(LinearOperator((npr, npr), schur), rhs, rtol=rtol, atol=0.0,
                 M=LinearOperator((npr, npr), precond), maxiter=1000)
    if info != 0:                                     # stagnation: direct fallback
        return _solve_direct(lap, b1, b2, fixed, g1, g2)
    u = []
    for bik, wk, gk in zip(bi, w, (g1, g2)):
        uk = gk.astype(float).copy()
        uk[free] = wk + lu.solve(bik.T @ p)
        u.append(uk)
    return u[0], u[1], p


def _drop_orphan_nodes(points: np.ndarray, triangles: np.ndarray, lid: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remove nodes used by no triangle; renumber triangles and lid edges."""
    used = np.unique(triangles)
    if used.size == len(points):
        return points, triangles, lid
    new_index = np.full(len(points), -1, dtype=np.int64)
    new_index[used] = np.arange(used.size)
    if np.any(new_index[lid] < 0):
        raise ValueError("lid edges reference nodes of no triangle")
    return points[used], new_index[triangles], new_index[lid]


def _solve_direct(lap: csr_matrix, b1: csr_matrix, b2: csr_matrix, fixed: np.ndarray,
                  g1: np.ndarray, g2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Same system as _solve_saddle by sparse LU (pressure DOF 0 pinned)."""
    n = lap.shape[0]
    k = bmat([[lap, None, -b1.T], [None, lap, -b2.T], [-b1, -b2, None]], format="csc")
    x = np.concatenate([g1, g2, np.zeros(b1.shape[0])])
    known = np.concatenate([fixed, n + fixed, [2 * n]])
    free = np.setdiff1d(np.arange(k.shape[0]), known)
    rhs = -(k[:, known] @ x[known])[free]
    x[free] = spsolve(k[free][:, free].tocsc(), rhs)
    return x[:n], x[n:2 * n], x[2 * n:]


def lid_driven_stokes(points: np.ndarray, triangles: np.ndarray, lid: np.ndarray,
                      lid_velocity: tuple[float, float] = (1.0, 0.0)) -> StokesFlow:
    """Solve -lap(u) + grad(p) = 0, div(u) = 0 on the P1 mesh (points (N,2) m,
    triangles (M,3)); u = lid_velocity (m/s) on the boundary edges in `lid`
    ((K,2) node pairs), u = 0 on all other boundary edges and at lid corner
    nodes.  Pressure has zero mean.  Returns a StokesFlow."""
    pts, tri, lid = _drop_orphan_nodes(np.asarray(points, dtype=float)[:, :2],
                                       np.asarray(triangles, dtype=np.int64),
                                       np.reshape(np.asarray(lid, dtype=np.int64), (-1, 2)))
    mesh = MeshTri(np.ascontiguousarray(pts.T), np.ascontiguousarray(tri.T))
    basis_u = Basis(mesh, ElementVector(ElementTriP2()), intorder=2)
    basis_p = basis_u.with_element(ElementTriP1())
    scalar = basis_u.with_element(ElementTriP2())
    b = asm(_divergence, basis_u, basis_p).tocsc()
    ix1, ix2 = basis_u.split_indices()
    lap = asm(laplace, scalar).tocsr()
    mass_p = asm(mass, basis_p)

    lid_f, wall_f = _lid_facets(mesh, lid)
    fixed = scalar.get_dofs(facets=mesh.boundary_facets()).all()
    g1, g2 = scalar.zeros(), scalar.zeros()
    lid_dofs = scalar.get_dofs(facets=lid_f).all()
    g1[lid_dofs], g2[lid_dofs] = lid_velocity
    wall_dofs = scalar.get_dofs(facets=wall_f).all()
    g1[wall_dofs] = g2[wall_dofs] = 0.0               # corners: no slip
    u1, u2, p = _solve_saddle(lap, b[:, ix1], b[:, ix2], mass_p, fixed, g1, g2)

    u = basis_u.zeros()
    u[ix1], u[ix2] = u1, u2
    ones = np.ones_like(p)
    p = p - (ones @ (mass_p @ p)) / (ones @ (mass_p @ ones))
    lid_nodes = np.unique(mesh.facets[:, lid_f])
    return StokesFlow(mesh, basis_u, basis_p, u, p, lid_nodes)
