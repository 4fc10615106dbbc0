# SPDX-License-Identifier: GPL-3.0-or-later
"""Guaranteed collision avoidance for Dubins agents by escape circles.

An agent at z with heading theta can loiter, turning at omega = s*omega_max, on the circle
of radius R = R_min centred at z + s*R*(-sin theta, cos theta), s = +1 (left) or -1 (right).
A circle is *clear* when its centre lies in the water at least R + delta from the water
boundary (coast, walls, obstacles and open-sea edges alike) and at least 2R + delta from
every other agent's committed centre: agents on such circles stay delta clear of the
boundary and of each other whatever their phase.

Invariant: every agent sits on a committed clear circle. Each control step the agents are
processed in index order (agent 0 gets its wish first; a fixed order keeps runs
reproducible). Agent i tries the desired turn rate, then a fixed grid of N_GRID rates
sorted by closeness to it, and takes the first one whose arc over dt

* stays delta clear of the boundary,
* stays delta clear, at equal times, of the arcs already chosen this step for agents < i
  and of the committed-circle arcs (the fallback) of agents > i,
* ends in a state with a clear circle w.r.t. the boundary and the other agents' committed
  circles (new ones for agents < i, current ones for agents > i);

it commits to that end circle (of its two, the one with the larger slack). If none passes
it flies its committed circle, which is clear by the invariant and against which every
other choice of this step was checked. So no pair (chosen/chosen, chosen/fallback,
fallback/fallback) can come within delta.

The checks hold for the continuous trajectories: each arc is sampled at n_sub+1 equal
times, and a constant-speed path with acceleration a = v*|omega| stays within
(dt/n_sub)^2 * a / 8 of the chord between two samples at every time in between. Exact
segment/segment and point/segment distances of the sampled polylines minus that bound are
lower bounds of the true distances. A margin of 1e-6*delta (plus rounding of the
coordinates) on every requirement absorbs floating-point error. A circle centre with
clearance > R from the boundary lies in the water because the agent on it does.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ergosearch.search.clearance import first_admissible, min_distance, sample_arc

DENSE_NEIGHBOURS = 16  # up to this many agents, neighbours by the n x n distances; beyond, by a k-d tree

N_GRID = 21  # turn rates tried besides the desired one, evenly over [-omega_max, omega_max]
INTERP_FRACTION = 0.005  # the sampling bound is kept below this fraction of delta
MAX_SEARCH_NODES = 200_000  # left/right assignments tried by start() before giving up
MAX_CELLS = 250_000  # above this the boundary look-up queries the STRtree each time


def _others(idx: list[int], i: int) -> np.ndarray:
    """The sorted neighbour indices `idx` of agent i without i itself."""
    a = np.asarray(idx, dtype=np.int64)
    return a[a != i]


def _normal(theta: np.ndarray) -> np.ndarray:
    """Unit left normal (-sin theta, cos theta), shape theta.shape + (2,)."""
    return np.stack([-np.sin(theta), np.cos(theta)], axis=-1)


class Avoidance:
    """Escape-circle collision avoidance for agents of speed v (m/s) and turn radius r_min (m).

    water: the domain (m), holes are islands/obstacles; its whole boundary is kept
    `clearance` (m) away. dt (s) is the control period over which each approved turn rate
    is flown (with agents.advance).
    """

    def __init__(self, water: shapely.Polygon, r_min: float, clearance: float, v: float, dt: float):
        if not isinstance(water, shapely.Polygon) or water.is_empty:
            raise ValueError("Avoidance: water must be a non-empty shapely Polygon")
        for name, val in (("r_min", r_min), ("clearance", clearance), ("v", v), ("dt", dt)):
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"Avoidance: {name} must be positive and finite, got {val}")
        self.water = water
        shapely.prepare(water)
        self.r_min, self.clearance, self.v, self.dt = float(r_min), float(clearance), float(v), float(dt)
        self.omega_max = self.v / self.r_min
        x0, y0, x1, y1 = water.bounds
        # local coordinates: subtracting a nearby origin is exact and keeps the geometry accurate
        self._origin = np.array([round(0.5 * (x0 + x1)), round(0.5 * (y0 + y1))], dtype=float)
        scale = max(abs(x0), abs(x1), abs(y0), abs(y1), x1 - x0, y1 - y0)
        self._margin = 1e-6 * self.clearance + 64.0 * np.finfo(float).eps * scale
        self._follow_tol = 0.25 * self._margin
        self.reach = self.v * self.dt  # path length (m) per control period
        accel = self.v * self.omega_max
        self.n_sub = int(np.clip(np.ceil(self.dt * np.sqrt(accel / (8 * INTERP_FRACTION * self.clearance))), 3, 64))
        self._interp = (self.dt / self.n_sub) ** 2 * self.v / 8.0  # times |omega|: the sampling bound (m)
        self._grid = np.linspace(-self.omega_max, self.omega_max, N_GRID)
        R, d, m = self.r_min, self.clearance, self._margin
        self._geo = np.array([R, d, m, self._interp, self.reach])
        self._box = self.reach + 2 * R + d + 2 * m  # half-size (m) of the boundary look-up square
        self._near = 2 * self.reach + 4 * R + d + 2 * m + 2 * self._interp * self.omega_max
        self._seg = self._boundary_segments()
        self._tree = shapely.STRtree(shapely.linestrings(self._seg.reshape(-1, 2, 2)))
        self._cells = self._cell_lists()
        self._centres: np.ndarray | None = None  # committed centres, local coordinates
        self._sides: np.ndarray | None = None
        self.modified = np.zeros(0, dtype=bool)  # last choose(): the desired rate was changed
        self.fallback = np.zeros(0, dtype=bool)  # last choose(): the committed circle was flown

    # ---- geometry -------------------------------------------------------------------------
    def _boundary_segments(self) -> np.ndarray:
        """All boundary edges (M, 4) = (ax, ay, bx, by), local coordinates."""
        out = []
        for ring in [self.water.exterior, *self.water.interiors]:
            c = np.asarray(ring.coords, dtype=float) - self._origin
            keep = np.any(c[1:] != c[:-1], axis=1)
            out.append(np.column_stack([c[:-1][keep], c[1:][keep]]))
        return np.ascontiguousarray(np.concatenate(out))

    def _cell_lists(self) -> dict[tuple[int, int], np.ndarray]:
        """Per square cell of size _box: the edges whose bounding box meets the cell grown by _box.

        Built once with the STRtree; a look-up is then a dictionary access (cells without
        edges are left out).
        """
        h = self._box
        lo = np.minimum(self._seg[:, :2], self._seg[:, 2:]).min(axis=0) - 2 * h
        hi = np.maximum(self._seg[:, :2], self._seg[:, 2:]).max(axis=0) + 2 * h
        self._cell_lo = lo
        self._cell_n = tuple(int(k) for k in np.ceil((hi - lo) / h))
        if self._cell_n[0] * self._cell_n[1] > MAX_CELLS:
            self._cell_n = (0, 0)  # query the tree each time instead
            return {}
        i, j = (a.ravel() for a in np.meshgrid(*(np.arange(k) for k in self._cell_n), indexing="ij"))
        x0, y0 = lo[0] + h * i, lo[1] + h * j
        cell, edge = self._tree.query(shapely.box(x0 - h, y0 - h, x0 + 2 * h, y0 + 2 * h))
        order = np.lexsort((edge, cell))
        cell, edge = cell[order], edge[order]
        bounds = np.flatnonzero(np.diff(cell)) + 1
        return {
            (int(i[c[0]]), int(j[c[0]])): np.ascontiguousarray(self._seg[e])
            for c, e in zip(np.split(cell, bounds), np.split(edge, bounds))
            if len(c)
        }

    def _local_segments(self, z: np.ndarray) -> np.ndarray:
        """Boundary edges (M, 4) that can come within _box of z (Chebyshev); a superset is fine."""
        h = self._box
        key = (int((z[0] - self._cell_lo[0]) // h), int((z[1] - self._cell_lo[1]) // h))
        if 0 <= key[0] < self._cell_n[0] and 0 <= key[1] < self._cell_n[1]:
            return self._cells.get(key, self._seg[:0])
        idx = self._tree.query(shapely.box(z[0] - h, z[1] - h, z[0] + h, z[1] + h))
        return np.ascontiguousarray(self._seg[np.sort(idx)])

    def _local(self, x, y, theta) -> tuple[np.ndarray, np.ndarray]:
        x, y, theta = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, theta))
        if not (x.shape == y.shape == theta.shape and x.ndim == 1):
            raise ValueError("Avoidance: x, y, theta must be 1-D arrays of one length")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(theta))):
            raise ValueError("Avoidance: x, y, theta must be finite")
        return np.column_stack([x - self._origin[0], y - self._origin[1]]), theta

    # ---- public state ---------------------------------------------------------------------
    @property
    def centres(self) -> np.ndarray:
        """Committed escape-circle centres (n, 2), m."""
        if self._centres is None:
            raise RuntimeError("Avoidance: call start() first")
        return self._centres + self._origin

    @property
    def sides(self) -> np.ndarray:
        """Committed sides (n,): +1 left (omega = +omega_max), -1 right."""
        if self._sides is None:
            raise RuntimeError("Avoidance: call start() first")
        return self._sides.copy()

    # ---- start ----------------------------------------------------------------------------
    def start(self, x, y, theta) -> None:
        """Commit each agent (x, y in m, theta in rad) to a clear circle.

        Raises ValueError naming the agent if it is outside the water, if neither of its
        circles is clear of the boundary, or if no choice of left/right circles keeps all
        centres 2R + delta apart.
        """
        z, theta = self._local(x, y, theta)
        n = len(z)
        R, d, m = self.r_min, self.clearance, self._margin
        inside = shapely.contains_xy(self.water, z[:, 0] + self._origin[0], z[:, 1] + self._origin[1])
        # candidate centres (n, 2 sides, 2): index 0 = left (+1), 1 = right (-1)
        cand = z[:, None, :] + np.array([1.0, -1.0])[None, :, None] * R * _normal(theta)[:, None, :]
        dist = np.array([[min_distance(cx, cy, self._seg) for cx, cy in c] for c in cand]).reshape(n, 2)
        allowed = dist >= R + d + m
        for i in range(n):
            xi, yi = z[i] + self._origin
            at = f"agent {i} at ({xi:.9g}, {yi:.9g}) m"
            if not inside[i]:
                raise ValueError(f"{at} is not inside the water")
            if not allowed[i].any():
                raise ValueError(
                    f"{at}, heading {theta[i]:.6g} rad: neither escape circle is clear of the boundary: "
                    f"left centre {dist[i, 0]:.6g} m, right centre {dist[i, 1]:.6g} m from it, "
                    f"need >= r_min + clearance = {R + d:.6g} m"
                )
        sides = self._assign_sides(cand, allowed, dist)
        self._sides = np.where(sides == 0, 1, -1)
        self._centres = np.ascontiguousarray(cand[np.arange(n), sides])
        self.modified = np.zeros(n, dtype=bool)
        self.fallback = np.zeros(n, dtype=bool)

    def restore(self, centres, sides) -> None:
        """Re-commit saved circles (centres (n, 2) in m, sides (n,) of +-1, as `centres`/`sides` gave them).

        For resuming a run: the next choose() checks that each agent is on its circle.
        Raises ValueError if a circle is not clear (a corrupt or foreign state).
        """
        c = np.asarray(centres, dtype=float).reshape(-1, 2) - self._origin
        s = np.asarray(sides, dtype=float).ravel()
        if len(s) != len(c) or not np.all(np.isin(s, (-1.0, 1.0))):
            raise ValueError("Avoidance.restore: need one side of +1 or -1 per centre")
        R, d, m = self.r_min, self.clearance, self._margin
        for i, (cx, cy) in enumerate(c):
            inside = shapely.contains_xy(self.water, cx + self._origin[0], cy + self._origin[1])
            if not inside or min_distance(cx, cy, self._seg) < R + d - m:
                raise ValueError(f"Avoidance.restore: the circle of agent {i} is not clear of the boundary")
            sep = np.hypot(*(c[:i] - c[i]).T)
            if np.any(sep < 2 * R + d - m):
                raise ValueError(f"Avoidance.restore: the circles of agents {int(np.argmin(sep))} and {i} overlap")
        self._centres = np.ascontiguousarray(c)
        self._sides = s.astype(int)
        self.modified = np.zeros(len(c), dtype=bool)
        self.fallback = np.zeros(len(c), dtype=bool)

    def add(self, x: float, y: float, theta: float) -> None:
        """Commit one more agent (a take-off) at (x, y) m, heading theta rad, as the last one.

        Its circle (left or right, the one with more slack) must be clear of the boundary and
        2R + delta from every committed centre; raises ValueError otherwise (the invariant
        then holds for all agents, the new one included)."""
        if self._centres is None:
            self.start(np.zeros(0), np.zeros(0), np.zeros(0))
        z, th = self._local(x, y, theta)
        R, d, m = self.r_min, self.clearance, self._margin
        cand = z[0] + np.array([1.0, -1.0])[:, None] * R * _normal(th)[0]
        best, slack = -1, -np.inf
        for k, (cx, cy) in enumerate(cand):
            sb = min_distance(cx, cy, self._seg) - (R + d + m)
            sa = (np.min(np.hypot(*(self._centres - cand[k]).T)) - (2 * R + d + m)) if len(self._centres) else np.inf
            s = min(sb, sa)
            inside = shapely.contains_xy(self.water, cx + self._origin[0], cy + self._origin[1])
            if inside and s >= 0 and s > slack:
                best, slack = k, s
        if best < 0:
            raise ValueError(f"Avoidance.add: no clear escape circle for an agent at ({float(x):.9g}, {float(y):.9g}) m")
        self._centres = np.ascontiguousarray(np.vstack([self._centres, cand[best][None]]))
        self._sides = np.append(self._sides, 1 if best == 0 else -1).astype(int)
        self.modified = np.append(self.modified, False)
        self.fallback = np.append(self.fallback, False)

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the agents where mask (n,) is True (landings); the order is kept."""
        mask = np.asarray(mask, dtype=bool)
        if self._centres is None or len(mask) != len(self._centres):
            raise ValueError("Avoidance.keep: need one flag per committed agent")
        self._centres = np.ascontiguousarray(self._centres[mask])
        self._sides = self._sides[mask]
        self.modified, self.fallback = self.modified[mask], self.fallback[mask]

    def free_places(self, base_xy: tuple[float, float], k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Up to k launch states (x, y m, theta rad) near base_xy, nearest first, whose left circle
        is admissible and 2R + delta clear of every committed circle (for take-offs)."""
        n_up = 0 if self._centres is None else len(self._centres)
        x, y, th = self.launch_states(base_xy, 2 * (n_up + k) + 6)  # a few more: flown circles may block some
        if n_up:
            centre = np.column_stack([x, y]) + self.r_min * _normal(th) - self._origin
            ok = cKDTree(self._centres).query(centre)[0] >= 2 * self.r_min + self.clearance + 2 * self._margin
            x, y, th = x[ok], y[ok], th[ok]
        return x[:k], y[:k], th[:k]

    def _assign_sides(self, cand: np.ndarray, allowed: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """Side index (0 left, 1 right) per agent with all chosen centres 2R + delta apart (depth-first search)."""
        n = len(cand)
        need = 2 * self.r_min + self.clearance + self._margin
        chosen = np.zeros(n, dtype=int)
        worst = {"agent": -1, "with": []}
        visits = [0]

        def place(i: int) -> bool:
            if i == n:
                return True
            visits[0] += 1
            if visits[0] > MAX_SEARCH_NODES:
                return False
            conflicts: set[int] = set()
            for s in sorted((0, 1), key=lambda s: -dist[i, s]):
                if not allowed[i, s]:
                    continue
                sep = np.hypot(*(cand[np.arange(i), chosen[:i]] - cand[i, s]).T)
                bad = np.flatnonzero(sep < need)
                if len(bad) == 0:
                    chosen[i] = s
                    if place(i + 1):
                        return True
                conflicts.update(bad.tolist())
            if i >= worst["agent"] and conflicts:
                worst["agent"], worst["with"] = i, sorted(conflicts)
            return False

        if not place(0):
            i = worst["agent"]
            raise ValueError(
                f"agent {i}: its escape circles are within 2*r_min + clearance = {need - self._margin:.6g} m "
                f"of the circles of agents {worst['with']}: no choice of left/right circles keeps them apart"
            )
        return chosen

    # ---- control step ---------------------------------------------------------------------
    def choose(self, x, y, theta, omega_desired) -> np.ndarray:
        """Approved turn rates (n,) (rad/s) for the states (m, m, rad); commits the new circles.

        The state must be the one reached by flying the previously approved rates with
        agents.advance over dt (checked: ValueError if an agent left its committed circle).
        """
        if self._centres is None:
            raise RuntimeError("Avoidance: call start() first")
        z, theta = self._local(x, y, theta)
        n = len(z)
        if len(self._centres) != n:
            raise ValueError(f"Avoidance: started with {len(self._centres)} agents, got {n}")
        wd = np.broadcast_to(np.asarray(omega_desired, dtype=float), (n,))
        if not np.all(np.isfinite(wd)):
            raise ValueError("Avoidance: omega_desired must be finite")
        wd = np.clip(wd, -self.omega_max, self.omega_max)
        centres = np.ascontiguousarray(z + (self._sides * self.r_min)[:, None] * _normal(theta))
        dev = np.hypot(*(centres - self._centres).T)
        if np.any(dev > self._follow_tol):
            i = int(np.argmax(dev))
            raise ValueError(
                f"agent {i} is {dev[i]:.3g} m off its committed escape circle: fly the approved omega "
                "with agents.advance over dt, or call start() again after moving agents"
            )
        plan_w = self._sides * self.omega_max  # every agent's arc this step: the fallback until chosen
        plan = np.empty((self.n_sub + 1, n, 2))
        for j in range(n):
            sample_arc(z[j, 0], z[j, 1], theta[j], plan_w[j], self.v, self.dt, self.n_sub, plan[:, j])
        sides = self._sides.copy()
        out = plan_w.copy()
        self.fallback = np.ones(n, dtype=bool)
        near = self._neighbours(z)
        pts = np.empty((self.n_sub + 1, 2))
        cands = np.empty(N_GRID + 1)
        for i in range(n):
            cands[0] = wd[i]
            cands[1:] = self._grid[np.argsort(np.abs(self._grid - wd[i]), kind="stable")]
            k, side, cx, cy = first_admissible(
                cands, z[i, 0], z[i, 1], theta[i], self.v, self.dt, self.n_sub, self._geo,
                self._local_segments(z[i]), plan, plan_w, centres, near[i], pts)
            if k < 0:
                continue  # fly the committed circle (already planned)
            out[i] = plan_w[i] = cands[k]
            plan[:, i] = pts
            centres[i] = cx, cy
            sides[i] = side
            self.fallback[i] = False
        self.modified = out != wd
        self._centres, self._sides = centres, sides
        return out

    def _neighbours(self, z: np.ndarray) -> list[np.ndarray]:
        """For each agent, the sorted indices of the others within `_near` (m): by a k-d tree for
        a large swarm (O(n log n); a swarm has O(n) close pairs), by the n x n distances for a
        few agents (cheaper there: 10 us against 100 us for the tree at n = 3)."""
        n = len(z)
        if n <= DENSE_NEIGHBOURS:
            close = np.hypot(z[:, None, 0] - z[None, :, 0], z[:, None, 1] - z[None, :, 1]) < self._near
            np.fill_diagonal(close, False)
            return [np.flatnonzero(row) for row in close]
        near = cKDTree(z).query_ball_point(z, self._near, return_sorted=True)
        return [_others(idx, i) for i, idx in enumerate(near)]

    # ---- launch ---------------------------------------------------------------------------
    def launch_states(
        self,
        base_xy: tuple[float, float],
        n: int,
        heading: float | None = None,
        direction: float | None = None,
        spread: float = 1.05,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n start states (x, y in m, theta in rad) near base_xy (m) that satisfy the invariant.

        The agents sit on left circles whose centres are admissible (inside the water,
        spread*(R + delta) from the boundary) and spread*(2R + delta) apart: the points of a
        hexagonal lattice through base_xy nearest to it, or, with `direction` (rad), the
        points along the ray from base_xy in that direction. Headings: `heading` if given,
        else `direction`, else pointing away from the base. Raises ValueError when fewer
        than n places are found in the water.
        """
        if n < 0 or spread < 1.0:
            raise ValueError("launch_states: need n >= 0 and spread >= 1")
        R, d = self.r_min, self.clearance
        gap = spread * (2 * R + d)
        base = np.asarray(base_xy, dtype=float)
        x0, y0, x1, y1 = self.water.bounds
        size = np.hypot(x1 - x0, y1 - y0) + np.hypot(*(base - [0.5 * (x0 + x1), 0.5 * (y0 + y1)]))
        if direction is not None:
            k = np.arange(int(size / gap) + 2)
            pts = base + np.outer(k * gap, [np.cos(direction), np.sin(direction)])
            pts = pts[self._admissible(pts, spread)][:n]
        else:
            radius = gap * (np.sqrt(n) + 2)
            while True:
                pts = self._hex_lattice(base, gap, radius)
                pts = pts[self._admissible(pts, spread)]
                if len(pts) >= n or radius > size:
                    break
                radius *= 2
            pts = pts[np.argsort(np.hypot(*(pts - base).T), kind="stable")][:n]
        if len(pts) < n:
            raise ValueError(f"launch_states: only {len(pts)} of {n} launch places fit in the water near {tuple(base)}")
        if heading is not None:
            theta = np.full(n, float(heading))
        elif direction is not None:
            theta = np.full(n, float(direction))
        else:
            off = pts - base
            theta = np.where(np.hypot(*off.T) > 0, np.arctan2(off[:, 1], off[:, 0]), 0.0)
        z = pts - R * _normal(theta)  # on the left circle, moving counter-clockwise
        return z[:, 0].copy(), z[:, 1].copy(), theta

    def _admissible(self, pts: np.ndarray, spread: float) -> np.ndarray:
        """Centres (K, 2) (m) in the water and spread*(R + delta) from its boundary."""
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        inside = shapely.contains_xy(self.water, pts[:, 0], pts[:, 1])
        dist = shapely.distance(shapely.points(pts), self.water.boundary)
        return inside & (dist >= spread * (self.r_min + self.clearance) + self._margin)

    @staticmethod
    def _hex_lattice(base: np.ndarray, gap: float, radius: float) -> np.ndarray:
        """Points of the hexagonal lattice of spacing gap through base within radius of it."""
        m = int(np.ceil(radius / gap)) + 1
        i, j = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1))
        p = np.column_stack([(i + 0.5 * j).ravel(), (j * np.sqrt(3) / 2).ravel()]) * gap + base
        return p[np.hypot(*(p - base).T) <= radius]
