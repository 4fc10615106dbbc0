# SPDX-License-Identifier: GPL-3.0-or-later
"""P1 triangle meshes of a :class:`~ergosearch.geometry.Domain` made with gmsh.

The water polygon is simplified first (coastlines from GSHHG full resolution
would otherwise force tiny boundary elements), then meshed with gmsh's
Frontal-Delaunay algorithm at a uniform target edge length.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np
import shapely
from numba import njit

from ergosearch.domain.geometry import Domain

WATER = "water"  # physical name of the surface
GMSH_ALGORITHM = 6  # Frontal-Delaunay
MIN_SPACING = 1.0 / 3.0  # ring vertices closer than this * size to their neighbour are dropped
MAX_RETRIES = 8  # halvings of the simplification tolerance before giving up
_BARY_TOL = 1e-10  # barycentric slack: a point this close outside an edge is inside


@dataclass
class FemMesh:
    """A P1 triangle mesh in metres with named boundary edges."""

    points: np.ndarray  # (N,2) float, metres
    triangles: np.ndarray  # (M,3) int, counter-clockwise
    boundary_edges: dict[str, np.ndarray]  # patch name -> (K,2) int node pairs, water on the left

    @property
    def area(self) -> float:
        """Total triangle area (m^2)."""
        return float(triangle_areas(self.points, self.triangles).sum())


def _gmsh():
    """gmsh, imported when a mesh is made (a run does not need it: 15 MB less)."""
    import gmsh

    return gmsh


def triangle_areas(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Signed triangle areas (m^2), positive for counter-clockwise triangles."""
    a, b, c = (points[triangles[:, i]] for i in range(3))
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


# --------------------------------------------------------------------------- point location


class PointLocator:
    """Find the triangle containing each query point (uniform bucket grid)."""

    def __init__(self, points: np.ndarray, triangles: np.ndarray) -> None:
        self.p = np.asarray(points, dtype=float)[:, :2]
        self.t = np.asarray(triangles, dtype=np.int64)
        p0 = self.p[self.t[:, 0]]
        e1 = self.p[self.t[:, 1]] - p0
        e2 = self.p[self.t[:, 2]] - p0
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        # inverse of [e1 e2] per triangle, rows give (l1, l2)
        self._p0 = p0
        self._inv = np.stack([np.stack([e2[:, 1], -e2[:, 0]], 1),
                              np.stack([-e1[:, 1], e1[:, 0]], 1)], 1) / det[:, None, None]
        self._build_grid()

    def _build_grid(self) -> None:
        corners = self.p[self.t]                      # (M,3,2)
        bmin, bmax = corners.min(axis=1), corners.max(axis=1)
        self._lo = self.p.min(axis=0)
        span = np.maximum(self.p.max(axis=0) - self._lo, 1e-300)
        m = len(self.t)
        n = np.maximum(np.ceil(np.sqrt(m) * np.sqrt(span / span[::-1])), 1).astype(np.int64)
        self._n = n
        self._h = span / n
        imin = self._cell_index(bmin)
        imax = self._cell_index(bmax)
        w = imax - imin + 1                           # (M,2) cells spanned
        counts = w[:, 0] * w[:, 1]
        elem = np.repeat(np.arange(m), counts)
        local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        cx = imin[elem, 0] + local % w[elem, 0]
        cy = imin[elem, 1] + local // w[elem, 0]
        cell = cx + n[0] * cy
        order = np.argsort(cell, kind="stable")
        self._cell_elems = elem[order]
        self._cell_start = np.searchsorted(cell[order], np.arange(n[0] * n[1] + 1))

    def _cell_index(self, xy: np.ndarray) -> np.ndarray:
        i = np.floor((xy - self._lo) / self._h).astype(np.int64)
        return np.clip(i, 0, self._n - 1)

    def locate(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (element index or -1 if outside, barycentric coords (N,3)) of points xy (N,2), m.

        A point on an edge shared by several triangles gets the first in its bucket."""
        xy = np.ascontiguousarray(np.atleast_2d(np.asarray(xy, dtype=float))[:, :2])
        elements = np.empty(len(xy), dtype=np.int64)
        bary = np.empty((len(xy), 3))
        _locate_kernel(xy, self._lo, self._h, self._n, self._cell_start, self._cell_elems,
                       self._p0, self._inv, _BARY_TOL, elements, bary)
        return elements, bary


@njit(cache=True)
def _locate_kernel(xy, lo, h, n, cell_start, cell_elems, p0, inv, tol, elements, bary):
    """Compiled bucket search: a single call costs microseconds, which matters for a handful
    of agents per control step (the NumPy version spent ~50 us in call overhead)."""
    for k in range(xy.shape[0]):
        elements[k] = -1
        bary[k, 0] = bary[k, 1] = bary[k, 2] = 0.0
        x, y = xy[k, 0], xy[k, 1]
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        ix = min(max(int(np.floor((x - lo[0]) / h[0])), 0), n[0] - 1)
        iy = min(max(int(np.floor((y - lo[1]) / h[1])), 0), n[1] - 1)
        cell = ix + n[0] * iy
        for j in range(cell_start[cell], cell_start[cell + 1]):
            e = cell_elems[j]
            dx, dy = x - p0[e, 0], y - p0[e, 1]
            l1 = inv[e, 0, 0] * dx + inv[e, 0, 1] * dy
            l2 = inv[e, 1, 0] * dx + inv[e, 1, 1] * dy
            l0 = 1.0 - l1 - l2
            if min(l0, l1, l2) >= -tol:
                elements[k] = e
                bary[k, 0], bary[k, 1], bary[k, 2] = l0, l1, l2
                break


# --------------------------------------------------------------------------- simplification


def _drop_close(line: np.ndarray, min_len: float) -> np.ndarray:
    """Drop interior vertices of a polyline closer than min_len (m) to the last kept one; keep endpoints."""
    keep = [0]
    for i in range(1, len(line) - 1):
        if np.hypot(*(line[i] - line[keep[-1]])) >= min_len:
            keep.append(i)
    if len(keep) > 1 and np.hypot(*(line[-1] - line[keep[-1]])) < min_len:
        keep.pop()
    keep.append(len(line) - 1)
    return line[keep]


def _simplify_line(line: np.ndarray, tol: float, min_len: float) -> np.ndarray:
    """Douglas-Peucker (tolerance tol, m) then close-vertex removal; endpoints are kept."""
    if tol > 0 and len(line) > 2:
        line = np.asarray(shapely.LineString(line).simplify(tol, preserve_topology=False).coords)
    if min_len > 0 and len(line) > 2:
        line = _drop_close(line, min_len)
    return line


def _simplify_ring(pieces, tol: float, min_len: float):
    """Simplified ring as (vertices (n,2), edge names (n,)) or None if it collapses."""
    verts, names = [], []
    for name, line in pieces:
        line = _simplify_line(line, tol, min_len)
        verts.append(line[:-1])
        names.extend([name] * (len(line) - 1))
    verts = np.concatenate(verts)
    if len(verts) < 3 or shapely.Polygon(verts).area <= 0:
        return None
    return verts, np.array(names, dtype=object)


def simplified_boundary(domain: Domain, tol: float, min_len: float):
    """Water rings simplified with tolerance tol (m) and min vertex spacing min_len (m).

    Returns a list of (vertices (n,2), edge names (n,)) rings, exterior first;
    holes that collapse below the tolerance are dropped. The tolerance is halved
    until the rings form a valid polygon (at worst, the unsimplified boundary).
    """
    rings = domain.boundary_rings()
    for _ in range(MAX_RETRIES):
        out = [_simplify_ring(pieces, tol, min_len) for pieces in rings]
        if out[0] is not None:
            out = [out[0]] + [r for r in out[1:] if r is not None]
            if shapely.Polygon(out[0][0], [r[0] for r in out[1:]]).is_valid:
                return out
        tol, min_len = 0.5 * tol, 0.5 * min_len
    return [_simplify_ring(pieces, 0.0, 0.0) for pieces in rings]


# --------------------------------------------------------------------------- gmsh


def _build_geometry(rings, size: float, order: tuple[str, ...]) -> dict[str, list[int]]:
    """Add points, lines, loops and the plane surface to the current gmsh model; lines by name.

    Physical groups are created in the order of `order` (names not listed go last).
    """
    gmsh = _gmsh()
    geo = gmsh.model.geo
    point_tags: dict[tuple[float, float], int] = {}
    lines: dict[str, list[int]] = {}
    loops = []
    for verts, names in rings:
        tags = []
        for x, y in verts:
            key = (float(x), float(y))
            if key not in point_tags:
                point_tags[key] = geo.addPoint(key[0], key[1], 0.0, size)
            tags.append(point_tags[key])
        ring_lines = []
        for k, name in enumerate(names):
            tag = geo.addLine(tags[k], tags[(k + 1) % len(tags)])
            ring_lines.append(tag)
            lines.setdefault(str(name), []).append(tag)
        loops.append(geo.addCurveLoop(ring_lines))
    surface = geo.addPlaneSurface(loops)
    geo.synchronize()
    rank = {name: i for i, name in enumerate(order)}
    lines = dict(sorted(lines.items(), key=lambda item: rank.get(item[0], len(rank))))
    for name, tags in lines.items():
        gmsh.model.addPhysicalGroup(1, tags, name=name)
    gmsh.model.addPhysicalGroup(2, [surface], name=WATER)
    return lines


def _set_options(size: float) -> None:
    """Uniform-size, single-threaded, deterministic 2-D meshing options."""
    gmsh = _gmsh()
    opt = gmsh.option.setNumber
    opt("General.Terminal", 0)
    opt("General.Verbosity", 1)
    opt("General.NumThreads", 1)
    opt("Mesh.MaxNumThreads2D", 1)
    opt("Mesh.RandomSeed", 1)
    opt("Mesh.Algorithm", GMSH_ALGORITHM)
    opt("Mesh.MeshSizeMax", size)
    opt("Mesh.MeshSizeFromCurvature", 0)
    opt("Mesh.MeshSizeExtendFromBoundary", 0)
    opt("Mesh.ElementOrder", 1)


def _extract(lines: dict[str, list[int]]) -> FemMesh:
    """Read nodes, triangles and named line elements out of the meshed gmsh model."""
    gmsh = _gmsh()
    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = np.asarray(coords, dtype=float).reshape(-1, 3)[:, :2]
    order = np.argsort(tags)
    tags, coords = np.asarray(tags)[order], coords[order]
    tri = []
    for etype, _, nodes in zip(*gmsh.model.mesh.getElements(2)):
        if etype != 2:
            raise RuntimeError(f"gmsh produced 2-D elements of type {etype}, expected 3-node triangles")
        tri.append(np.asarray(nodes).reshape(-1, 3))
    tri = np.concatenate(tri)
    edges = {}
    for name, curves in lines.items():
        parts = []
        for curve in curves:
            for etype, _, nodes in zip(*gmsh.model.mesh.getElements(1, curve)):
                if etype == 1:
                    parts.append(np.asarray(nodes).reshape(-1, 2))
        edges[name] = np.concatenate(parts)
    used = np.unique(tri)
    index = np.searchsorted(tags, used)
    points = coords[index]
    return _orient(FemMesh(
        points=points,
        triangles=np.searchsorted(used, tri).astype(np.int64),
        boundary_edges={n: np.searchsorted(used, e).astype(np.int64) for n, e in edges.items()},
    ))


def _orient(mesh: FemMesh) -> FemMesh:
    """Make all triangles counter-clockwise (in place) and return the mesh."""
    flip = triangle_areas(mesh.points, mesh.triangles) < 0
    mesh.triangles[flip] = mesh.triangles[flip][:, [0, 2, 1]]
    return mesh


def triangulate(domain: Domain, size: float, simplify: float | None = None) -> FemMesh:
    """P1 triangle mesh of domain.water with target edge length `size` (m).

    The boundary is first simplified with Douglas-Peucker tolerance `simplify`
    (m, default 0.25*size) and ring vertices closer than size/3 to their
    neighbour are dropped (simplify=0 disables both); patch junctions are kept;
    holes smaller than the tolerance are dropped. Physical groups:
    one per patch name (curves) and "water" (surface). If gmsh is already
    initialised by the caller, a temporary model is used and left removed.
    """
    gmsh = _gmsh()
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"triangulate: size must be a positive length in metres, got {size}")
    tol = 0.25 * size if simplify is None else float(simplify)
    rings = simplified_boundary(domain, tol, MIN_SPACING * size if tol > 0 else 0.0)
    owner = not gmsh.isInitialized()
    if owner:
        gmsh.initialize(["-noenv"], readConfigFiles=False, interruptible=False)
    try:
        _set_options(size)
        gmsh.model.add("ergosearch_water")
        lines = _build_geometry(rings, size, domain.patch_names)
        gmsh.model.mesh.generate(2)
        return _extract(lines)
    finally:
        if owner:
            gmsh.finalize()
        else:  # a caller's gmsh session: only drop our model
            gmsh.model.setCurrent("ergosearch_water")
            gmsh.model.remove()


# --------------------------------------------------------------------------- .msh files


def write_msh(mesh: FemMesh, path: str | Path) -> None:
    """Write the mesh as an ASCII gmsh 2.2 .msh file with physical names (patches, "water")."""
    cells = [("triangle", mesh.triangles)]
    physical = [np.full(len(mesh.triangles), 1, dtype=int)]
    field_data = {WATER: np.array([1, 2])}
    for tag, (name, edges) in enumerate(mesh.boundary_edges.items(), start=2):
        cells.append(("line", edges))
        physical.append(np.full(len(edges), tag, dtype=int))
        field_data[name] = np.array([tag, 1])
    out = meshio.Mesh(
        points=np.column_stack([mesh.points, np.zeros(len(mesh.points))]),
        cells=cells,
        cell_data={"gmsh:physical": physical, "gmsh:geometrical": [p.copy() for p in physical]},
        field_data=field_data,
    )
    meshio.write(str(path), out, file_format="gmsh22", binary=False)


def read_msh(path: str | Path) -> FemMesh:
    """Read a gmsh .msh file (any version meshio reads): triangles and named boundary lines."""
    try:
        m = meshio.read(str(path), file_format="gmsh")
    except FileNotFoundError:
        raise
    except Exception as exc:  # meshio raises many types on malformed input
        raise ValueError(f"{path}: not a readable gmsh mesh ({type(exc).__name__}: {exc})") from None
    names = {int(v[0]): k for k, v in m.field_data.items() if int(v[1]) == 1}
    phys = m.cell_data.get("gmsh:physical")
    tri, edges = [], {}
    for i, block in enumerate(m.cells):
        if block.type == "triangle":
            tri.append(block.data)
        elif block.type == "line":
            tags = phys[i] if phys is not None else np.zeros(len(block.data), dtype=int)
            for tag in dict.fromkeys(np.asarray(tags).tolist()):
                name = names.get(int(tag), f"boundary{int(tag)}")
                part = block.data[np.asarray(tags) == tag]
                edges[name] = np.concatenate([edges[name], part]) if name in edges else part
    if not tri:
        raise ValueError(f"{path}: holds no triangles")
    tri = np.concatenate(tri)
    used = np.unique(np.concatenate([tri.ravel(), *[e.ravel() for e in edges.values()]]))
    if used[-1] >= len(m.points):
        raise ValueError(f"{path}: elements refer to missing nodes")
    return _orient(FemMesh(
        points=np.ascontiguousarray(m.points[used, :2], dtype=float),
        triangles=np.searchsorted(used, tri).astype(np.int64),
        boundary_edges={n: np.searchsorted(used, e).astype(np.int64) for n, e in edges.items()},
    ))
