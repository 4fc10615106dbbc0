"""The finite-volume mesh: an OpenFOAM polyMesh (one cell thick) and its geometry.

`FvMesh` holds the five polyMesh lists and computes the cell and face geometry the way
OpenFOAM does (face triangles about the face average point, cell pyramids about the mean of
the face centres), so it works for any polyMesh a case holds. `structured_mesh` makes the
templates' meshes: a uniform grid of square cells over the domain's box, keeping the cells
whose centre is water (a staircase fit of the coast), largest 4-connected part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import shapely
from scipy import ndimage

from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.foamio import read_faces, read_list, write_list

__all__ = ["Patch", "FvMesh", "structured_mesh", "read_polymesh", "write_polymesh", "infer_grid"]


@dataclass(frozen=True)
class Patch:
    """A boundary patch: `type` is 'wall', 'patch' or 'empty'; faces start..start+n."""

    name: str
    type: str
    start: int
    n: int

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.n)


@dataclass
class FvMesh:
    """An OpenFOAM polyMesh: points (P,3) m, faces as CSR (offsets (F+1,), indices),
    owner (F,), neighbour (Fi,), patches in file order."""

    points: np.ndarray
    face_offsets: np.ndarray
    face_points: np.ndarray
    owner: np.ndarray
    neighbour: np.ndarray
    patches: list[Patch]
    grid: dict | None = field(default=None, repr=False)  # structured-grid description, if any

    # -- sizes -------------------------------------------------------------------------------
    @property
    def n_faces(self) -> int:
        return len(self.face_offsets) - 1

    @property
    def n_internal(self) -> int:
        return len(self.neighbour)

    @cached_property
    def n_cells(self) -> int:
        return int(self.owner.max()) + 1

    def patch(self, name: str) -> Patch:
        for p in self.patches:
            if p.name == name:
                return p
        raise KeyError(name)

    # -- geometry ----------------------------------------------------------------------------
    @cached_property
    def _face_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        # faces of the same size are done together, corner by corner, so the temporaries are
        # (faces, 3) and not (face points, 3): a 60k-cell mesh has a million face points
        counts = np.diff(self.face_offsets)
        cf = np.zeros((self.n_faces, 3))
        sf = np.zeros((self.n_faces, 3))
        for n in np.unique(counts):
            ids = np.flatnonzero(counts == n)
            idx = self.face_points[self.face_offsets[ids][:, None] + np.arange(n)[None, :]]
            avg = self.points[idx].mean(axis=1)
            tri_n = []
            for k in range(n):
                p, q = self.points[idx[:, k]] - avg, self.points[idx[:, (k + 1) % n]] - avg
                tri_n.append(0.5 * np.cross(p, q))
            total = np.sum(tri_n, axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):  # a face without area: named by check()
                unit = total / np.linalg.norm(total, axis=1)[:, None]
            centre = np.zeros((len(ids), 3))
            weight = np.zeros(len(ids))
            for k in range(n):
                w = np.einsum("ij,ij->i", tri_n[k], unit)
                centre += w[:, None] * (self.points[idx[:, k]] + self.points[idx[:, (k + 1) % n]] + avg) / 3.0
                weight += w
            with np.errstate(invalid="ignore", divide="ignore"):
                cf[ids] = centre / weight[:, None]
            sf[ids] = total
        return cf, sf

    @property
    def face_centres(self) -> np.ndarray:
        """Face centres (F,3), m."""
        return self._face_geometry[0]

    @property
    def face_areas(self) -> np.ndarray:
        """Face area vectors Sf (F,3), m^2, pointing from owner to neighbour (out of the domain on boundaries)."""
        return self._face_geometry[1]

    @cached_property
    def _cell_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        cf, sf = self._face_geometry
        nc, ni = self.n_cells, self.n_internal
        own, nei = self.owner, self.neighbour
        est = np.zeros((nc, 3))
        cnt = np.zeros(nc)
        np.add.at(est, own, cf)
        np.add.at(est, nei, cf[:ni])
        np.add.at(cnt, own, 1.0)
        np.add.at(cnt, nei, 1.0)
        est /= cnt[:, None]
        vol_o = np.einsum("ij,ij->i", sf, cf - est[own]) / 3.0
        vol_n = -np.einsum("ij,ij->i", sf[:ni], cf[:ni] - est[nei]) / 3.0
        vol = np.zeros(nc)
        np.add.at(vol, own, vol_o)
        np.add.at(vol, nei, vol_n)
        cen = np.zeros((nc, 3))
        np.add.at(cen, own, (0.75 * cf + 0.25 * est[own]) * vol_o[:, None])
        np.add.at(cen, nei, (0.75 * cf[:ni] + 0.25 * est[nei]) * vol_n[:, None])
        cen /= vol[:, None]
        return cen, vol

    @property
    def cell_centres(self) -> np.ndarray:
        """Cell centres (C,3), m."""
        return self._cell_geometry[0]

    @property
    def cell_volumes(self) -> np.ndarray:
        """Cell volumes (C,), m^3."""
        return self._cell_geometry[1]

    @cached_property
    def thickness(self) -> float:
        """The extent of the one-cell-thick mesh along z, m."""
        z = self.points[:, 2]
        return float(z.max() - z.min())

    @property
    def cell_areas(self) -> np.ndarray:
        """Plan-view cell areas (C,), m^2: the measure of the 2-D integrals (integral of m = sum m*A)."""
        return self.cell_volumes / self.thickness

    def back_faces(self) -> np.ndarray:
        """The back ('empty', lowest z) face of each cell (C,), in cell order. ValueError if the mesh is
        not one cell thick with one such face per cell. Its points, reversed, run counter-clockwise
        seen from +z."""
        off, fp = self.face_offsets, self.face_points
        sizes = np.diff(off)
        zc = np.add.reduceat(self.points[fp, 2], off[:-1]) / sizes
        empty = np.flatnonzero(self.empty_mask())
        back = empty[zc[empty] <= self.points[:, 2].min() + 0.5 * self.thickness]
        back = back[np.argsort(self.owner[back], kind="stable")]
        if len(back) != self.n_cells or np.any(self.owner[back] != np.arange(self.n_cells)):
            raise ValueError("the mesh is not one cell thick with an 'empty' back face per cell")
        return back

    def empty_mask(self) -> np.ndarray:
        """True for faces of 'empty' patches (the front and back of a 2-D mesh)."""
        mask = np.zeros(self.n_faces, dtype=bool)
        for p in self.patches:
            if p.type == "empty":
                mask[p.slice] = True
        return mask

    def check(self, where: str = "polyMesh") -> None:
        """Raise CaseFileError if the lists break OpenFOAM's polyMesh rules."""
        nf, ni = self.n_faces, self.n_internal
        if len(self.owner) != nf:
            raise CaseFileError(f"{where}/owner: {len(self.owner)} entries for {nf} faces")
        bad = np.flatnonzero(~np.isfinite(self.points).all(axis=1))
        if len(bad):
            raise CaseFileError(f"{where}/points: point {int(bad[0])} is not finite ({self.points[bad[0]].tolist()})")
        for name, labels in (("owner", self.owner), ("neighbour", self.neighbour)):
            neg = np.flatnonzero(labels < 0)
            if len(neg):
                raise CaseFileError(f"{where}/{name}: entry {int(neg[0])} is {int(labels[neg[0]])}, a cell label must "
                                    "be >= 0")
        n_own = int(self.owner.max(initial=-1)) + 1  # every cell owns a face (OpenFOAM's nCells)
        far = np.flatnonzero(self.neighbour >= n_own)
        if len(far):
            raise CaseFileError(f"{where}/neighbour: entry {int(far[0])} is cell {int(self.neighbour[far[0]])}, but "
                                f"owner names only {n_own} cells (0 .. {n_own - 1})")
        if ni and np.any(self.owner[:ni] >= self.neighbour):
            raise CaseFileError(f"{where}/neighbour: owner < neighbour is violated on internal faces")
        if ni > 1:
            key = self.owner[:ni].astype(np.int64) * (self.n_cells + 1) + self.neighbour
            if np.any(np.diff(key) <= 0):
                raise CaseFileError(f"{where}/owner: internal faces are not in upper-triangular order")
        start = ni
        for p in self.patches:
            if p.start != start:
                raise CaseFileError(f"{where}/boundary: patch {p.name} starts at {p.start}, expected {start}")
            start += p.n
        if start != nf:
            raise CaseFileError(f"{where}/boundary: patches cover {start - ni} faces, there are {nf - ni} boundary faces")
        if self.face_points.max(initial=-1) >= len(self.points) or self.face_points.min(initial=0) < 0:
            raise CaseFileError(f"{where}/faces: a face refers to a point that does not exist")
        area = np.linalg.norm(self.face_areas, axis=1)
        tiny = 1e-12 * float(area.max(initial=0.0))
        flat = np.flatnonzero(~(area > tiny))
        if len(flat):
            raise CaseFileError(f"{where}/faces: face {int(flat[0])} has no area (its points are on one line or "
                                "coincide); the solvers need every face to have an area > 0")
        vol = self.cell_volumes
        empty = np.flatnonzero(~(vol > 1e-12 * float(vol.max(initial=0.0))))
        if len(empty):
            raise CaseFileError(f"{where}: cell {int(empty[0])} has no volume (its faces do not close it)")


# -- structured staircase mesh ------------------------------------------------------------------

def structured_mesh(domain: Domain, cell_size: float, thickness: float | None = None) -> FvMesh:
    """A uniform grid of square cells (edge `cell_size`, m) over the domain's box, keeping cells
    whose centre lies in the water (largest 4-connected part). Boundary faces take the patch of
    the region across them (`Domain.classify_outside`); front and back form 'frontAndBack'."""
    h = float(cell_size)
    if not h > 0:
        raise ValueError("cell size must be > 0")
    x0, y0, x1, y1 = domain.outer.bounds
    nx = max(1, int(np.ceil((x1 - x0) / h - 1e-9)))
    ny = max(1, int(np.ceil((y1 - y0) / h - 1e-9)))
    dz = h if thickness is None else float(thickness)
    xs = x0 + (np.arange(nx) + 0.5) * h
    ys = y0 + (np.arange(ny) + 0.5) * h
    cx, cy = np.meshgrid(xs, ys)  # (ny, nx): row j, column i
    water = shapely.contains_xy(domain.water, cx, cy)
    labels, nlab = ndimage.label(water)
    if nlab == 0:
        raise ValueError("no grid cell centre lies in the water: the cell size is too coarse for the domain")
    sizes = np.bincount(labels.ravel())[1:]
    keep = labels == (1 + int(np.argmax(sizes)))
    cell_id = np.full((ny + 2, nx + 2), -1, dtype=np.int64)  # padded by one ring
    jj, ii = np.nonzero(keep)  # row-major order: j major, i minor
    nc = len(ii)
    cell_id[jj + 1, ii + 1] = np.arange(nc)

    # nodes used by kept cells, numbered row-major on the (ny+1, nx+1) node grid
    used = np.zeros((ny + 1, nx + 1), dtype=bool)
    for dj in (0, 1):
        for di in (0, 1):
            used[jj + dj, ii + di] = True
    node_id = np.full((ny + 1, nx + 1), -1, dtype=np.int64)
    nj, ni_ = np.nonzero(used)
    npl = len(nj)
    node_id[nj, ni_] = np.arange(npl)
    pts2 = np.column_stack([x0 + ni_ * h, y0 + nj * h])
    points = np.vstack([np.column_stack([pts2, np.zeros(npl)]), np.column_stack([pts2, np.full(npl, dz)])])

    def nd(j, i, layer):
        return node_id[j, i] + layer * npl

    # the six face types of cell (j, i), points ordered so the normal points out of the cell
    def east(j, i):
        return np.column_stack([nd(j, i + 1, 0), nd(j + 1, i + 1, 0), nd(j + 1, i + 1, 1), nd(j, i + 1, 1)])

    def west(j, i):
        return np.column_stack([nd(j, i, 0), nd(j, i, 1), nd(j + 1, i, 1), nd(j + 1, i, 0)])

    def north(j, i):
        return np.column_stack([nd(j + 1, i, 0), nd(j + 1, i, 1), nd(j + 1, i + 1, 1), nd(j + 1, i + 1, 0)])

    def south(j, i):
        return np.column_stack([nd(j, i, 0), nd(j, i + 1, 0), nd(j, i + 1, 1), nd(j, i, 1)])

    def back(j, i):
        return np.column_stack([nd(j, i, 0), nd(j + 1, i, 0), nd(j + 1, i + 1, 0), nd(j, i + 1, 0)])

    def front(j, i):
        return np.column_stack([nd(j, i, 1), nd(j, i + 1, 1), nd(j + 1, i + 1, 1), nd(j + 1, i, 1)])

    own = np.arange(nc)
    e_nb = cell_id[jj + 1, ii + 2]
    n_nb = cell_id[jj + 2, ii + 1]
    w_nb = cell_id[jj + 1, ii]
    s_nb = cell_id[jj, ii + 1]

    # internal faces: east and north neighbours; sort by (owner, neighbour)
    ie, inn = e_nb >= 0, n_nb >= 0
    int_faces = np.vstack([east(jj[ie], ii[ie]), north(jj[inn], ii[inn])])
    int_own = np.concatenate([own[ie], own[inn]])
    int_nei = np.concatenate([e_nb[ie], n_nb[inn]])
    order = np.lexsort((int_nei, int_own))
    int_faces, int_own, int_nei = int_faces[order], int_own[order], int_nei[order]

    # boundary faces with the point just across them
    bnd_faces, bnd_own, outside = [], [], []
    for nb, maker, di, dj in ((e_nb, east, 1, 0), (n_nb, north, 0, 1), (w_nb, west, -1, 0), (s_nb, south, 0, -1)):
        b = nb < 0
        bnd_faces.append(maker(jj[b], ii[b]))
        bnd_own.append(own[b])
        outside.append(np.column_stack([xs[0] + (ii[b] + di) * h, ys[0] + (jj[b] + dj) * h]))
    bnd_faces = np.vstack(bnd_faces)
    bnd_own = np.concatenate(bnd_own)
    names = np.asarray(domain.classify_outside(np.vstack(outside))).astype(str)

    patch_order = [domain.outer_patch] + [name for name, _ in domain.solids]
    faces = [int_faces]
    owners = [int_own]
    patches: list[Patch] = []
    start = len(int_faces)
    for name in patch_order:
        sel = np.flatnonzero(names == name)
        if len(sel) == 0:
            continue
        sel = sel[np.argsort(bnd_own[sel], kind="stable")]
        faces.append(bnd_faces[sel])
        owners.append(bnd_own[sel])
        ptype = "wall" if (name != domain.outer_patch or domain.outer_is_wall) else "patch"
        patches.append(Patch(name, ptype, start, len(sel)))
        start += len(sel)
    # front and back: per cell, back then front
    fb = np.empty((2 * nc, 4), dtype=np.int64)
    fb[0::2] = back(jj, ii)
    fb[1::2] = front(jj, ii)
    faces.append(fb)
    owners.append(np.repeat(own, 2))
    patches.append(Patch("frontAndBack", "empty", start, 2 * nc))

    faces_arr = np.vstack(faces)
    grid = {"x0": x0, "y0": y0, "h": h, "nx": nx, "ny": ny, "i": ii, "j": jj}
    return FvMesh(points=points, face_offsets=np.arange(0, 4 * len(faces_arr) + 1, 4),
                  face_points=faces_arr.ravel(), owner=np.concatenate(owners), neighbour=int_nei,
                  patches=patches, grid=grid)


# -- polyMesh files ------------------------------------------------------------------------------

def write_polymesh(mesh: FvMesh, directory: str | Path) -> None:
    """Write constant/polyMesh (points, faces, owner, neighbour, boundary) in OpenFOAM format."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    note = f"nPoints:{len(mesh.points)}  nCells:{mesh.n_cells}  nFaces:{mesh.n_faces}  nInternalFaces:{mesh.n_internal}"
    loc = "constant/polyMesh"
    write_list(d / "points", mesh.points, "vectorField", "points", binary=True, location=loc)
    counts = np.diff(mesh.face_offsets)
    if np.all(counts == counts[0]):
        faces = mesh.face_points.reshape(-1, int(counts[0]))
    else:
        faces = [mesh.face_points[a:b] for a, b in zip(mesh.face_offsets[:-1], mesh.face_offsets[1:])]
    # foamlib's binary faceCompactList is not OpenFOAM's layout: faces are written in ASCII
    _write_int_lists(d / "faces", faces, "faceList", "faces", loc)
    _write_labels(d / "owner", mesh.owner, "owner", loc, note)
    _write_labels(d / "neighbour", mesh.neighbour, "neighbour", loc, note)
    entries = []
    for p in mesh.patches:
        e: dict = {"type": p.type}
        if p.type == "wall":
            e["inGroups"] = ["wall"]
        e["nFaces"] = p.n
        e["startFace"] = p.start
        entries.append((p.name, e))
    write_list(d / "boundary", entries, "polyBoundaryMesh", "boundary", binary=False, location=loc)


def _header_text(cls: str, obj: str, location: str, note: str | None = None) -> str:
    extra = f'    note        "{note}";\n' if note else ""
    return (
        "FoamFile\n{\n    version     2.0;\n    format      ascii;\n"
        f"    class       {cls};\n{extra}    location    \"{location}\";\n    object      {obj};\n}}\n\n"
    )


def _write_labels(path: Path, labels: np.ndarray, obj: str, location: str, note: str) -> None:
    # Plain ASCII labelList written with numpy: foamlib writes 64-bit binary labels, which a
    # 32-bit-label OpenFOAM build misreads, and its ASCII writer is slow for 10^5 labels.
    body = "\n".join(map(str, np.asarray(labels, dtype=np.int64).tolist()))
    path.write_text(_header_text("labelList", obj, location, note) + f"{len(labels)}\n(\n{body}\n)\n")


def _write_int_lists(path: Path, lists, cls: str, obj: str, location: str) -> None:
    rows = [f"{len(f)}({' '.join(map(str, f))})" for f in (lists.tolist() if isinstance(lists, np.ndarray) else
                                                           [x.tolist() for x in lists])]
    path.write_text(_header_text(cls, obj, location) + f"{len(rows)}\n(\n" + "\n".join(rows) + "\n)\n")


def read_polymesh(directory: str | Path) -> FvMesh:
    """Read constant/polyMesh (ASCII or binary) into an FvMesh; raise CaseFileError if malformed."""
    d = Path(directory)
    points = np.asarray(read_list(d / "points"), dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CaseFileError(f"{d / 'points'}: expected a list of 3-vectors")
    offsets, fp = read_faces(d / "faces")
    owner = np.asarray(read_list(d / "owner"), dtype=np.int64)
    neighbour = np.asarray(read_list(d / "neighbour"), dtype=np.int64)
    entries = read_list(d / "boundary")
    patches = []
    try:
        for name, e in entries:
            patches.append(Patch(str(name), str(e["type"]), int(e["startFace"]), int(e["nFaces"])))
    except (TypeError, ValueError, KeyError) as exc:
        raise CaseFileError(f"{d / 'boundary'}: each patch needs type, nFaces and startFace ({exc})") from None
    mesh = FvMesh(points, offsets, fp, owner, neighbour, patches)
    mesh.check(str(d))
    return mesh


def infer_grid(mesh: FvMesh) -> dict | None:
    """The structured-grid description {x0, y0, h, nx, ny, i, j} of a mesh whose cells are equal
    squares on one lattice (as the templates' meshes read back from polyMesh), else None."""
    if mesh.grid is not None:
        return mesh.grid
    xy = mesh.cell_centres[:, :2]
    area = mesh.cell_areas
    if len(area) == 0 or np.ptp(area) > 1e-9 * area.mean():
        return None
    h = math.sqrt(float(area.mean()))
    x0, y0 = xy[:, 0].min() - 0.5 * h, xy[:, 1].min() - 0.5 * h
    fi = (xy[:, 0] - x0) / h - 0.5
    fj = (xy[:, 1] - y0) / h - 0.5
    i, j = np.rint(fi).astype(np.int64), np.rint(fj).astype(np.int64)
    if max(np.abs(fi - i).max(), np.abs(fj - j).max()) > 1e-6:
        return None
    nx, ny = int(i.max()) + 1, int(j.max()) + 1
    if len(np.unique(j * nx + i)) != len(i):
        return None
    return {"x0": x0, "y0": y0, "h": h, "nx": nx, "ny": ny, "i": i, "j": j}
