# SPDX-License-Identifier: GPL-3.0-or-later
"""The flow velocity at any point and time, for whatever drifts in it (targets, m's particles).

`FlowSampler` gives the flow velocity at any point and time: the cell velocities of each flow
snapshot (from its face fluxes), linear in time between snapshots (held constant before the
first and after the last), and in space bilinear between cell centres on a structured grid
(cells missing from the grid - land - count as zero velocity, so targets slow down toward the
coast) or, on any other mesh, barycentric on a Delaunay triangulation of the cell centres.

On an open-sea mesh the grid is extended beyond its edge by its edge values (the current flows
on out of the box); on a closed one the velocity beyond the edge is zero (walls).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from ergosearch.mesh.fvmesh import FvMesh, infer_grid
from ergosearch.physics.flow import cell_velocity

__all__ = ["FlowSampler"]


class FlowSampler:
    """Flow velocity (m/s) at arbitrary points and times, from per-snapshot face fluxes.

    mesh: the finite-volume mesh; fluxes (S, F) m^3/s per snapshot (or (F,) for a steady flow);
    times (S,) s, increasing; scale multiplies the flow (flow.scale of the set-up);
    interpolation: 'auto' (grid when the mesh is a structured grid, else 'delaunay'), 'grid'
    or 'delaunay'."""

    def __init__(self, mesh: FvMesh, fluxes: np.ndarray, times, scale: float = 1.0,
                 interpolation: str = "auto"):
        fluxes = np.atleast_2d(np.asarray(fluxes, dtype=float))
        u = np.stack([cell_velocity(mesh, f)[:, :2] for f in fluxes])
        self._setup(mesh, u, times, scale, interpolation)

    @classmethod
    def from_cells(cls, mesh: FvMesh, u_cells: np.ndarray, times, scale: float = 1.0,
                   interpolation: str = "auto") -> FlowSampler:
        """A sampler from cell velocities (S, C, 2 or 3) m/s instead of fluxes."""
        self = cls.__new__(cls)
        u = np.asarray(u_cells, dtype=float)
        u = u[None] if u.ndim == 2 else u
        self._setup(mesh, u[..., :2], times, scale, interpolation)
        return self

    def _setup(self, mesh, u, times, scale, interpolation):
        self.times = np.atleast_1d(np.asarray(times, dtype=float))
        if len(self.times) != len(u):
            raise ValueError(f"FlowSampler: {len(u)} flow snapshots but {len(self.times)} times")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("FlowSampler: snapshot times must increase")
        self.scale = float(scale)
        self.open = any(p.type not in ("wall", "empty") for p in mesh.patches)
        grid = infer_grid(mesh) if interpolation in ("auto", "grid") else None
        if interpolation == "grid" and grid is None:
            raise ValueError("FlowSampler: the mesh is not a structured grid")
        if interpolation not in ("auto", "grid", "delaunay"):
            raise ValueError(f"FlowSampler: unknown interpolation {interpolation!r}")
        self.kind = "grid" if grid is not None else "delaunay"
        uc = u[..., 0] + 1j * u[..., 1]  # velocities as complex numbers: fast 1-D gathers
        if grid is not None:
            nx, ny = grid["nx"], grid["ny"]
            field = np.zeros((len(uc), ny, nx), dtype=complex)
            field[:, grid["j"], grid["i"]] = uc
            mode = "edge" if self.open else "constant"  # beyond the grid: open sea extends, walls are 0
            self._field = np.pad(field, ((0, 0), (1, 1), (1, 1)), mode=mode).reshape(len(uc), -1)
            self._grid = (float(grid["x0"]), float(grid["y0"]), float(grid["h"]), nx, ny)
        else:
            self._setup_delaunay(mesh, uc)

    def _setup_delaunay(self, mesh: FvMesh, uc: np.ndarray) -> None:
        """Delaunay triangles of the cell centres, their barycentric maps, and a bucket table of the
        triangles overlapping each square of a uniform grid (point location without a tree walk)."""
        xy = mesh.cell_centres[:, :2]
        tri = Delaunay(xy)
        simp = tri.simplices
        p0, p1, p2 = xy[simp[:, 0]], xy[simp[:, 1]], xy[simp[:, 2]]
        longest = np.sqrt(np.max([((p1 - p0) ** 2).sum(1), ((p2 - p1) ** 2).sum(1), ((p0 - p2) ** 2).sum(1)],
                                 axis=0))
        local = np.sqrt(mesh.cell_areas[simp]).max(axis=1)
        a, b = p0 - p2, p1 - p2
        det = a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]
        flat = np.abs(det) <= 1e-12 * longest ** 2
        det = np.where(flat, 1.0, det)
        # barycentric coordinates (l0, l1) = M (x - p2), l2 = 1 - l0 - l1
        self._m = (b[:, 1] / det, -b[:, 0] / det, -a[:, 1] / det, a[:, 0] / det)
        self._origin = p2
        good = np.flatnonzero(~(flat | (longest > 2.5 * local)))  # others bridge land (islands, bays)
        h = float(np.sqrt(np.median(mesh.cell_areas)))
        lo = xy.min(axis=0)
        nb = np.floor((xy.max(axis=0) - lo) / h).astype(np.int64) + 1
        tmin = np.minimum(np.minimum(p0, p1), p2)[good]
        tmax = np.maximum(np.maximum(p0, p1), p2)[good]
        b0 = np.minimum(np.floor((tmin - lo) / h).astype(np.int64), nb - 1)
        b1 = np.minimum(np.floor((tmax - lo) / h).astype(np.int64), nb - 1)
        wx, wy = b1[:, 0] - b0[:, 0] + 1, b1[:, 1] - b0[:, 1] + 1
        cnt = wx * wy
        k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        bucket = ((np.repeat(b0[:, 1], cnt) + k // np.repeat(wx, cnt)) * nb[0]
                  + np.repeat(b0[:, 0], cnt) + k % np.repeat(wx, cnt))
        owner = np.repeat(good, cnt)
        order = np.argsort(bucket, kind="stable")
        per = np.bincount(bucket, minlength=int(nb[0] * nb[1]))
        pos = np.arange(len(bucket)) - np.repeat(np.cumsum(per) - per, per)
        table = np.full((len(per), int(per.max(initial=1))), -1, dtype=np.int64)
        table[bucket[order], pos] = owner[order]
        self._tri, self._table, self._bucket = tri, table, (lo, h, nb)
        self._tree = cKDTree(xy) if self.open else None
        self._hull = tri.points[tri.convex_hull]  # hull edges (E, 2, 2), to tell 'beyond the hull'
        self._u = uc

    def time_weights(self, t: float) -> tuple[int, int, float]:
        """Snapshot pair (k0, k1) and the weight of k1 at time t s: linear, clamped outside."""
        ts = self.times
        if len(ts) == 1 or t <= ts[0]:
            return 0, 0, 0.0
        if t >= ts[-1]:
            return len(ts) - 1, len(ts) - 1, 0.0
        k = int(np.searchsorted(ts, t, side="right")) - 1
        return k, k + 1, float((t - ts[k]) / (ts[k + 1] - ts[k]))

    @property
    def grid_field(self) -> tuple[np.ndarray, tuple[float, float, float, int, int]]:
        """On a structured grid: the velocities u + i v (S, (ny + 2) (nx + 2)) m/s (without `scale`)
        on the grid padded by one cell, and (x0, y0, h, nx, ny) (m, m, m, cells, cells)."""
        if self.kind != "grid":
            raise ValueError("FlowSampler: not a structured grid")
        return self._field, self._grid

    def velocity(self, xy: np.ndarray, t: float) -> np.ndarray:
        """Velocity (N,2) m/s at points (N,2) m at time t s (times `scale`)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        w = self.velocity_c(xy[:, 0] + 1j * xy[:, 1], t)
        return np.column_stack([w.real, w.imag])

    def velocity_c(self, z: np.ndarray, t: float) -> np.ndarray:
        """Velocity u + i v (N,) m/s at points x + i y (N,) m at time t s (times `scale`)."""
        k0, k1, w = self.time_weights(float(t))
        out = self._bilinear(z, k0, k1, w) if self.kind == "grid" else self._barycentric(z, k0, k1, w)
        return out * self.scale if self.scale != 1.0 else out

    def _bilinear(self, z, k0, k1, w):
        x0, y0, h, nx, ny = self._grid
        fx = np.minimum(np.maximum((z.real - x0) / h - 0.5, -1.0), float(nx))
        fy = np.minimum(np.maximum((z.imag - y0) / h - 0.5, -1.0), float(ny))
        i0 = np.minimum(np.floor(fx), nx - 1.0)
        j0 = np.minimum(np.floor(fy), ny - 1.0)
        tx, ty = fx - i0, fy - j0
        b00 = ((j0 + 1.0) * (nx + 2) + (i0 + 1.0)).astype(np.int64)
        b10 = b00 + 1
        b01 = b00 + (nx + 2)
        b11 = b01 + 1
        w00, w10, w01, w11 = (1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty

        def at(f):
            return w00 * f.take(b00) + w10 * f.take(b10) + w01 * f.take(b01) + w11 * f.take(b11)

        out = at(self._field[k0])
        if w > 0.0:
            out = (1.0 - w) * out + w * at(self._field[k1])
        return out

    def _barycentric(self, z, k0, k1, w):
        u = self._u[k0] if w == 0.0 else (1.0 - w) * self._u[k0] + w * self._u[k1]
        (lo, h, nb), table = self._bucket, self._table
        ix = np.minimum(np.maximum(np.floor((z.real - lo[0]) / h), 0), nb[0] - 1).astype(np.int64)
        iy = np.minimum(np.maximum(np.floor((z.imag - lo[1]) / h), 0), nb[1] - 1).astype(np.int64)
        cand = table[iy * nb[0] + ix]  # (N, K) triangles overlapping the query's square
        n, kk = cand.shape
        cs = np.maximum(cand, 0).ravel()
        dx = np.repeat(z.real, kk) - self._origin[cs, 0]
        dy = np.repeat(z.imag, kk) - self._origin[cs, 1]
        m00, m01, m10, m11 = self._m
        l0 = m00.take(cs) * dx + m01.take(cs) * dy
        l1 = m10.take(cs) * dx + m11.take(cs) * dy
        l2 = 1.0 - l0 - l1
        eps = -1e-12
        ok = ((cand.ravel() >= 0) & (l0 >= eps) & (l1 >= eps) & (l2 >= eps)).reshape(n, kk)
        first = np.argmax(ok, axis=1)
        found = ok[np.arange(n), first]
        pick = np.arange(n) * kk + first
        si = cs[pick]
        vert = self._tri.simplices[si]
        out = l0[pick] * u[vert[:, 0]] + l1[pick] * u[vert[:, 1]] + l2[pick] * u[vert[:, 2]]
        out[~found] = 0.0  # on land (a triangle bridging it) or beyond the hull: walls are 0
        if self.open and not found.all():  # open sea: beyond the hull, the nearest cell's velocity
            miss = np.flatnonzero(~found)
            beyond = miss[self._beyond_hull(z[miss])]
            if len(beyond):
                _, near = self._tree.query(np.column_stack([z[beyond].real, z[beyond].imag]))
                out[beyond] = u[near]
        return out

    def _beyond_hull(self, z: np.ndarray) -> np.ndarray:
        """True for points outside the convex hull of the cell centres."""
        e = self._hull
        d = e[:, 1] - e[:, 0]
        mid = 0.5 * (e[:, 0] + e[:, 1])
        centre = self._tri.points.mean(axis=0)
        normal = np.column_stack([d[:, 1], -d[:, 0]])
        normal *= np.sign(((mid - centre) * normal).sum(axis=1))[:, None]  # outward
        side = ((z.real[:, None] - mid[None, :, 0]) * normal[None, :, 0]
                + (z.imag[:, None] - mid[None, :, 1]) * normal[None, :, 1])
        return (side > 0).any(axis=1)
