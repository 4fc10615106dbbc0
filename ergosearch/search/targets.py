# SPDX-License-Identifier: GPL-3.0-or-later
"""Simulated targets: drawn from m0, drifting with the flow (RK4, optional Brownian error), detected
by the agents' sensors with the same rate gamma as the sink of m.

They drift in the flow given by a `physics.sampler.FlowSampler`.

`Targets` holds positions and states. Boundaries: a position outside the water polygon but inside
the open-sea box (`outer`) is on land, and a step that ends there is rejected: first its
Brownian part (the target keeps its drift if that stays in the water), else the whole step (it
stays where it was). For the Brownian part this is the Metropolis rule with a symmetric
proposal, which keeps a uniform density uniform up to a wall (the discrete counterpart of the
zero-flux condition on m at the coast); for the drift it leaves a target pushed ashore by the
interpolated flow against the coast until the flow or the noise carries it away. A target whose
step ends outside the open-sea box has left through the open boundary (status LEFT; its position
is the first one outside the box). Without an open-sea box (`outer=None`, e.g. the cavity)
all of the outside is wall. A target can also start STRANDED (an OpenDrift particle on land or
stranded by the drift model): it is neither moved nor detected, and counts among all targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ergosearch.domain.areas import sample_targets
from ergosearch.domain.terms import DETECTED, LEFT, STRANDED, WATER
from ergosearch.mesh.fvmesh import FvMesh, infer_grid
from ergosearch.physics.sampler import FlowSampler

__all__ = ["Targets", "WATER", "DETECTED", "LEFT", "STRANDED", "sample_in_cells"]

_LAND = 4  # where a proposed position lies: on land (not a status)


# -- targets -----------------------------------------------------------------------------------

@dataclass
class Targets:
    """N simulated targets: positions xy (N,2) m, status (N,) (WATER, DETECTED, LEFT, STRANDED), detection
    time t_detect (N,) s (nan while undetected) and detecting agent (N,) (-1 while undetected).
    water: the water polygon (m); outer: the open-sea box polygon (m) or None (closed domain)."""

    xy: np.ndarray
    status: np.ndarray
    t_detect: np.ndarray
    agent: np.ndarray
    water: shapely.Geometry
    outer: shapely.Geometry | None = None

    def __post_init__(self):
        shapely.prepare(self.water)
        if self.outer is not None:
            shapely.prepare(self.outer)

    @classmethod
    def at(cls, xy: np.ndarray, water: shapely.Geometry, outer: shapely.Geometry | None = None,
           status: np.ndarray | None = None) -> Targets:
        """Undetected targets at the given positions (N,2) m; status (N,) WATER (default), LEFT or STRANDED."""
        xy = np.array(xy, dtype=float).reshape(-1, 2)
        n = len(xy)
        st = np.zeros(n, dtype=np.int8) if status is None else np.array(status, dtype=np.int8).reshape(n)
        return cls(xy, st, np.full(n, np.nan), np.full(n, -1, dtype=np.int64), water, outer)

    @classmethod
    def draw(cls, areas: list[dict], n: int, water: shapely.Geometry, rng: np.random.Generator,
             outer: shapely.Geometry | None = None) -> Targets:
        """n targets drawn from the target areas (metres) within the water (areas.sample_targets);
        outer: the open-sea box (Domain.outer when the outer boundary is open sea), else None."""
        return cls.at(sample_targets(areas, n, water, rng), water, outer)

    @classmethod
    def from_density(cls, mesh: FvMesh, m: np.ndarray, n: int, water: shapely.Geometry, rng: np.random.Generator,
                     outer: shapely.Geometry | None = None) -> Targets:
        """n targets drawn from a cell field m (C,) 1/m^2: a cell with probability m A / sum(m A), then a
        point uniformly inside it (`sample_in_cells`)."""
        w = np.asarray(m, dtype=float) * mesh.cell_areas
        total = float(w.sum())
        if not (np.isfinite(total) and total > 0):
            raise ValueError("m holds no probability to draw targets from")
        cells = rng.choice(mesh.n_cells, size=n, p=w / total)
        return cls.at(sample_in_cells(mesh, cells, rng), water, outer)

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def n_detected(self) -> int:
        return int(np.count_nonzero(self.status == DETECTED))

    @property
    def n_left(self) -> int:
        return int(np.count_nonzero(self.status == LEFT))

    @property
    def n_water(self) -> int:
        return int(np.count_nonzero(self.status == WATER))

    def _classify(self, xy: np.ndarray) -> np.ndarray:
        """Where points (N,2) m lie: WATER, _LAND or LEFT (outside the open-sea box)."""
        out = np.zeros(len(xy), dtype=np.int8)
        dry = ~shapely.contains_xy(self.water, xy[:, 0], xy[:, 1])
        if dry.any():
            out[dry] = _LAND
            if self.outer is not None:
                d = np.flatnonzero(dry)
                gone = ~shapely.contains_xy(self.outer, xy[d, 0], xy[d, 1])
                out[d[gone]] = LEFT
        return out

    def advect(self, sampler: FlowSampler, t: float, dt: float, rng: np.random.Generator,
               sigma: float = 0.0, drift=None) -> np.ndarray:
        """Move the undetected targets from t to t + dt (s): one classical RK4 step in the flow, plus
        (if given) drift(indices, xy, t) (K,2) m/s over dt (an Euler step: a target's own leeway), then
        a Brownian error sigma * N(0,1) per axis (m; skipped for sigma = 0). Steps ending on land
        are rejected; targets leaving the open box get status LEFT. Returns the indices of the
        targets that left in this call."""
        act = np.flatnonzero(self.status == WATER)
        if len(act) == 0:
            return act
        x = self.xy[act]
        z = x[:, 0] + 1j * x[:, 1]
        h = float(dt)
        k1 = sampler.velocity_c(z, t)
        k2 = sampler.velocity_c(z + 0.5 * h * k1, t + 0.5 * h)
        k3 = sampler.velocity_c(z + 0.5 * h * k2, t + 0.5 * h)
        k4 = sampler.velocity_c(z + h * k3, t + h)
        z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x_flow = np.column_stack([z.real, z.imag])
        if drift is not None:
            x_flow += h * drift(act, x, t)
        if sigma > 0:
            x_new = x_flow + sigma * rng.standard_normal((len(act), 2))
        else:
            x_new = x_flow
        where = self._classify(x_new)
        land = np.flatnonzero(where == _LAND)
        if len(land) and sigma > 0:  # reject the Brownian part; keep the flow part if it stays wet
            w2 = self._classify(x_flow[land])
            wet = land[w2 == WATER]
            x_new[wet] = x_flow[wet]
            where[wet] = WATER
            land = land[w2 != WATER]
        x_new[land] = x[land]  # reject the whole step
        where[land] = WATER
        self.xy[act] = x_new
        left = act[where == LEFT]
        self.status[left] = LEFT
        return left

    def detect(self, exposures: np.ndarray, rng: np.random.Generator, t: float) -> np.ndarray:
        """Detection draws of one control period: exposures (A, N) (or (N,) for one agent) of each
        target to each agent. An undetected target is detected with probability 1 - exp(-sum_i E_i),
        by agent i with probability E_i / sum E; its time t (s) and agent are recorded. Returns the
        indices of the targets detected in this call."""
        e = np.atleast_2d(np.asarray(exposures, dtype=float))
        if e.shape[1] != len(self):
            raise ValueError(f"detect: exposures for {e.shape[1]} targets, there are {len(self)}")
        total = e.sum(axis=0)
        u = rng.random(len(self))
        hit = np.flatnonzero((self.status == WATER) & (u < -np.expm1(-total)))
        if len(hit):
            cum = np.cumsum(e[:, hit], axis=0)
            pick = rng.random(len(hit)) * total[hit]
            who = np.minimum((cum <= pick[None, :]).sum(axis=0), e.shape[0] - 1)
            self.status[hit] = DETECTED
            self.t_detect[hit] = t
            self.agent[hit] = who
        return hit


def sample_in_cells(mesh: FvMesh, cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One point (x, y) m uniformly inside each of the given cells (K,): in the square of a lattice
    cell, else in a triangle of the fan of the cell's back face chosen by its area."""
    cells = np.asarray(cells, dtype=np.int64)
    grid = infer_grid(mesh)
    if grid is not None:
        u = rng.random((len(cells), 2)) - 0.5
        return mesh.cell_centres[cells, :2] + u * grid["h"]
    back = mesh.back_faces()[cells]
    off, fp = mesh.face_offsets, mesh.face_points
    out = np.empty((len(cells), 2))
    for k, f in enumerate(back):
        pts = mesh.points[fp[off[f]:off[f + 1]], :2]
        a, b, c = pts[0], pts[1:-1], pts[2:]
        area = 0.5 * np.abs((b[:, 0] - a[0]) * (c[:, 1] - a[1]) - (b[:, 1] - a[1]) * (c[:, 0] - a[0]))
        i = rng.choice(len(area), p=area / area.sum())
        r1, r2 = rng.random(2)
        if r1 + r2 > 1.0:
            r1, r2 = 1.0 - r1, 1.0 - r2
        out[k] = a + r1 * (b[i] - a) + r2 * (c[i] - a)
    return out
