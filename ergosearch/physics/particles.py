# SPDX-License-Identifier: GPL-3.0-or-later
"""m as weighted particles carried by the flow: the method of characteristics for the transport.

`dm/dt = D lap(m) - div(w m) - Gamma m` is solved along its characteristics: m0 (cell values,
1/m^2) becomes k x k particles per cell with m0 > 0, at the centres of the cell's k x k sub-cells,
each carrying its share m0 A / k^2 of the probability. A control period moves every particle by
one classical RK4 step in the interpolated flow (`physics.sampler.FlowSampler`, the flow the simulated
targets see), plus a Brownian step sqrt(2 D dt) per axis where D > 0 (seeded), with the targets'
boundary rules (a step ending on land is rejected: first its Brownian part, else all of it; a
particle leaving the open-sea box takes its probability out). Sensing multiplies each particle's
probability by exp(-E), E its exposure to the agents' sensors integrated along their arcs at its
own position. The cell field is the particles' probability per cell over the cell's area.

Nothing is smeared: a probability carried round a vortex for many turns stays on its streamlines
(a grid scheme diffuses it across them), and the mass budget is exact by construction
(initial = detected + outflow + remaining, each a sum over particles). The price is sampling:
the cell field is grainy where the particles have thinned out (the HEDAC potential smooths it).
Needs a lattice of equal square cells (the templates' meshes).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ergosearch.mesh.fvmesh import FvMesh, infer_grid
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.sensing import point_exposure
from ergosearch.physics.threads import ThreadChoice

__all__ = ["ParticleField"]


class ParticleField:
    """m as probability-carrying particles on a lattice mesh (a `ProbabilityField`). `xy` (N,2) m,
    `w` (N,) probability (0 once detected away or gone), `alive` (N,) bool (False once out of the
    open sea). `sensor`: the agents' sensor (set-up agents.sensor), needed by `sense`."""

    def __init__(self, mesh: FvMesh, sampler: FlowSampler, D: float = 0.0, per_cell: int = 4,
                 open_sea: bool = False, sensor: dict | None = None):
        grid = infer_grid(mesh)
        if grid is None or sampler.kind != "grid":
            raise ValueError("the particles scheme needs a lattice of equal axis-aligned square cells")
        self.field_grid, (x0, y0, h, nx, ny) = sampler.grid_field  # the same lattice as grid
        k = int(round(np.sqrt(per_cell)))
        if k * k != per_cell or k < 1:
            raise ValueError(f"transport.particles_per_cell must be a square number (1, 4, 9, ...), got {per_cell}")
        self.k = k
        self.D = float(D)
        self.sensor = sensor
        self.open = bool(open_sea)
        self.sampler = sampler
        self.x0, self.y0, self.h, self.nx, self.ny = float(x0), float(y0), float(h), int(nx), int(ny)
        self.n_cells = mesh.n_cells
        self.areas = mesh.cell_areas
        self.cell_at = np.full(self.nx * self.ny, -1, dtype=np.int64)
        self.cell_at[np.asarray(grid["j"]) * self.nx + np.asarray(grid["i"])] = np.arange(mesh.n_cells)
        self.centres = mesh.cell_centres[:, :2]
        self.xy = np.zeros((0, 2))
        self.w = np.zeros(0)
        self.alive = np.zeros(0, dtype=bool)
        self.choice = ThreadChoice()  # numba's threads or this one, whichever is faster now (same numbers)

    # -- state ---------------------------------------------------------------------------------
    def start(self, m0: np.ndarray) -> None:
        """Particles from a cell field m0 (C,) 1/m^2: k x k per cell where m0 > 0."""
        m0 = np.asarray(m0, dtype=float)
        cells = np.flatnonzero(m0 > 0)
        k, h = self.k, self.h
        off = (np.arange(k) + 0.5) / k - 0.5
        ox, oy = np.meshgrid(off * h, off * h, indexing="xy")
        ox, oy = ox.ravel(), oy.ravel()
        c = np.repeat(cells, k * k)
        self.xy = np.column_stack([self.centres[c, 0] + np.tile(ox, len(cells)),
                                   self.centres[c, 1] + np.tile(oy, len(cells))])
        self.w = (m0[c] * self.areas[c]) / (k * k)
        self.alive = np.ones(len(c), dtype=bool)

    def state(self) -> dict[str, np.ndarray]:
        return {"particle_xy": self.xy, "particle_w": self.w, "particle_alive": self.alive}

    def restore(self, m: np.ndarray, arrays: dict[str, np.ndarray]) -> None:
        """The particles of a saved state (m, the cell field, is theirs and not needed)."""
        if "particle_xy" not in arrays:
            raise ValueError("the state has no particles (written by a grid scheme's run): run with --restart")
        self.xy = np.array(arrays["particle_xy"], dtype=float)
        self.w = np.array(arrays["particle_w"], dtype=float)
        self.alive = np.array(arrays["particle_alive"], dtype=bool)

    def mass(self) -> float:
        """The probability still in the water (sum of the live particles' shares)."""
        return float(self.w[self.alive].sum())

    def field(self) -> np.ndarray:
        """The cell field (C,) 1/m^2: each cell's particles' probability over its area."""
        with self.choice.using():
            cell = _cells_of(self.xy, self.alive, self.cell_at, self.x0, self.y0, self.h, self.nx, self.ny)
        ok = cell >= 0
        return np.bincount(cell[ok], self.w[ok], self.n_cells) / self.areas

    # -- one control period ----------------------------------------------------------------------
    def sense(self, x, y, theta, omega, v, dt: float) -> float:
        """Apply the agents' sensing (agent states (A,): m, m, rad, rad/s, m/s) over dt s; return
        the probability detected."""
        if self.sensor is None:
            raise ValueError("ParticleField: no sensor given")
        live = np.flatnonzero(self.alive & (self.w > 0))
        if len(live) == 0 or len(x) == 0:
            return 0.0
        e = point_exposure(self.sensor, self.xy[live], x, y, theta, omega, v, dt).sum(axis=0)
        hit = np.flatnonzero(e > 0)
        if len(hit) == 0:
            return 0.0
        idx = live[hit]
        before = self.w[idx]
        after = before * np.exp(-e[hit])
        self.w[idx] = after
        return float((before - after).sum())

    def advance(self, t: float, dt: float, rng: np.random.Generator | None) -> float:
        """Move the live particles from t to t + dt s; return the probability that left through the open sea."""
        s = self.sampler
        kk = [s.time_weights(tt) for tt in (t, t + 0.5 * dt, t + dt)]
        k0 = np.array([a for a, _, _ in kk], dtype=np.int64)
        k1 = np.array([b for _, b, _ in kk], dtype=np.int64)
        wt = np.array([c for _, _, c in kk])
        sigma = float(np.sqrt(2.0 * self.D * dt)) if self.D > 0 else 0.0
        noise = rng.standard_normal(self.xy.shape) * sigma if sigma > 0 else np.zeros((1, 2))
        with self.choice.timed():
            gone = _advect(self.xy, self.w, self.alive, self.field_grid, k0, k1, wt, float(dt), s.scale, self.x0,
                           self.y0, self.h, self.nx, self.ny, self.cell_at, self.open, noise, sigma > 0)
        return float(gone)


@njit(cache=True)
def _cell(px, py, cell_at, x0, y0, h, nx, ny):
    """The cell holding (px, py): >= 0; -1 on land inside the box; -2 outside the box."""
    fi = (px - x0) / h
    fj = (py - y0) / h
    if not (fi >= 0.0 and fj >= 0.0 and fi < nx and fj < ny):
        return -2
    return cell_at[int(fj) * nx + int(fi)]


@njit(cache=True, parallel=True)
def _cells_of(xy, alive, cell_at, x0, y0, h, nx, ny):
    out = np.full(len(xy), -1, dtype=np.int64)
    for p in prange(len(xy)):
        if alive[p]:
            c = _cell(xy[p, 0], xy[p, 1], cell_at, x0, y0, h, nx, ny)
            out[p] = c if c >= 0 else -1
    return out


@njit(cache=True, inline="always")
def _velocity(field, k0, k1, w, zx, zy, scale, x0, y0, h, nx, ny):
    """`FlowSampler._bilinear` at one point (zx, zy), times `scale` (the same numbers)."""
    fx = min(max((zx - x0) / h - 0.5, -1.0), float(nx))
    fy = min(max((zy - y0) / h - 0.5, -1.0), float(ny))
    i0 = min(np.floor(fx), nx - 1.0)
    j0 = min(np.floor(fy), ny - 1.0)
    tx, ty = fx - i0, fy - j0
    b00 = int((j0 + 1.0) * (nx + 2) + (i0 + 1.0))
    b10 = b00 + 1
    b01 = b00 + (nx + 2)
    b11 = b01 + 1
    w00, w10, w01, w11 = (1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty
    f = field[k0]
    out = w00 * f[b00] + w10 * f[b10] + w01 * f[b01] + w11 * f[b11]
    if w > 0.0:
        g = field[k1]
        out = (1.0 - w) * out + w * (w00 * g[b00] + w10 * g[b10] + w01 * g[b01] + w11 * g[b11])
    return out * scale if scale != 1.0 else out


@njit(cache=True, parallel=True)
def _advect(xy, wgt, alive, field, k0, k1, wt, dt, scale, x0, y0, h, nx, ny, cell_at, open_sea, noise, brownian):
    gone = np.zeros(len(xy))
    for p in prange(len(xy)):
        if not alive[p]:
            continue
        zx, zy = xy[p, 0], xy[p, 1]
        v1 = _velocity(field, k0[0], k1[0], wt[0], zx, zy, scale, x0, y0, h, nx, ny)
        v2 = _velocity(field, k0[1], k1[1], wt[1], zx + 0.5 * dt * v1.real, zy + 0.5 * dt * v1.imag, scale, x0, y0,
                       h, nx, ny)
        v3 = _velocity(field, k0[1], k1[1], wt[1], zx + 0.5 * dt * v2.real, zy + 0.5 * dt * v2.imag, scale, x0, y0,
                       h, nx, ny)
        v4 = _velocity(field, k0[2], k1[2], wt[2], zx + dt * v3.real, zy + dt * v3.imag, scale, x0, y0, h, nx, ny)
        vv = (dt / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
        fx, fy = zx + vv.real, zy + vv.imag
        nx_, ny_ = fx, fy
        if brownian:
            nx_ += noise[p, 0]
            ny_ += noise[p, 1]
        c = _cell(nx_, ny_, cell_at, x0, y0, h, nx, ny)
        if c == -1 or (c == -2 and not open_sea):
            if brownian:       # reject the Brownian part; keep the drift if it stays wet
                c2 = _cell(fx, fy, cell_at, x0, y0, h, nx, ny)
                if c2 >= 0 or (c2 == -2 and open_sea):
                    nx_, ny_, c = fx, fy, c2
                else:
                    nx_, ny_, c = zx, zy, 0
            else:
                nx_, ny_, c = zx, zy, 0
        xy[p, 0] = nx_
        xy[p, 1] = ny_
        if c == -2:            # out through the open sea
            alive[p] = False
            gone[p] = wgt[p]
    return gone.sum()

