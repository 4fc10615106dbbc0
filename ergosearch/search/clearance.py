# SPDX-License-Identifier: GPL-3.0-or-later
"""The compiled geometry of the collision avoidance (`search.avoidance`): exact distances between
points and segments, an arc sampled at equal times, and the first admissible turn rate of one
agent against the boundary and the others' arcs and circles. Scalars in metres, seconds, radians.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["point_segment_distance", "segment_distance", "min_distance", "sample_arc", "first_admissible"]


# -- exact distances (compiled; scalars in metres) ---------------------------------------------

@njit(cache=True)
def point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance (m) from the point p to the segment [a, b] (a = b allowed)."""
    abx, aby = bx - ax, by - ay
    apx, apy = px - ax, py - ay
    den = abx * abx + aby * aby
    t = 0.0
    if den > 0.0:
        t = min(max((apx * abx + apy * aby) / den, 0.0), 1.0)
    return math.hypot(apx - t * abx, apy - t * aby)


@njit(cache=True)
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True)
def segment_distance(p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y) -> float:
    """Distance (m) between the segments [p0, p1] and [q0, q1]: 0 if they cross."""
    if (_orient(p0x, p0y, p1x, p1y, q0x, q0y) * _orient(p0x, p0y, p1x, p1y, q1x, q1y) < 0.0
            and _orient(q0x, q0y, q1x, q1y, p0x, p0y) * _orient(q0x, q0y, q1x, q1y, p1x, p1y) < 0.0):
        return 0.0
    return min(
        point_segment_distance(p0x, p0y, q0x, q0y, q1x, q1y),
        point_segment_distance(p1x, p1y, q0x, q0y, q1x, q1y),
        point_segment_distance(q0x, q0y, p0x, p0y, p1x, p1y),
        point_segment_distance(q1x, q1y, p0x, p0y, p1x, p1y),
    )


@njit(cache=True)
def min_distance(px, py, seg):
    """Distance (m) from p to the nearest of the edges seg (M, 4) = (ax, ay, bx, by); inf if M = 0."""
    best = np.inf
    for s in range(seg.shape[0]):
        best = min(best, point_segment_distance(px, py, seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3]))
    return best


@njit(cache=True)
def sample_arc(zx, zy, th, w, v, dt, n_sub, out):
    """Positions at t = dt*i/n_sub, i = 0..n_sub, of the arc from (zx, zy, th) at rate w, into out (n_sub+1, 2)."""
    for i in range(n_sub + 1):
        t = dt * (i / n_sub)
        half = 0.5 * w * t
        sinc = 1.0 if half == 0.0 else math.sin(half) / half
        chord = v * t * sinc
        mid = th + half
        out[i, 0] = zx + chord * math.cos(mid)
        out[i, 1] = zy + chord * math.sin(mid)


@njit(cache=True)
def first_admissible(cands, zx, zy, th, v, dt, n_sub, geo, seg, plan, plan_w, centres, others, pts):
    """First of the rates cands (K,) that passes every check of the module docstring.

    geo = (R, delta, margin, interp, reach); seg (M, 4): nearby boundary edges; plan
    (n_sub+1, n, 2), plan_w (n,): every agent's arc this step; centres (n, 2): every
    agent's committed centre; others: the agents near enough to matter; pts (n_sub+1, 2):
    work space, left holding the accepted arc. Returns (index, side, centre x, centre y),
    index -1 if none passes.
    """
    R, d, m, interp, reach = geo[0], geo[1], geo[2], geo[3], geo[4]
    nseg = seg.shape[0]
    dz = np.empty(nseg)  # edge distances from z: an arc point is within reach, an end centre within reach + R
    for s in range(nseg):
        dz[s] = point_segment_distance(zx, zy, seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3])
    arc_lim = reach + d + 2 * m + interp * np.max(np.abs(cands))
    circle_lim = reach + 2 * R + d + 2 * m
    for k in range(cands.shape[0]):
        w = cands[k]
        err = interp * abs(w)
        sample_arc(zx, zy, th, w, v, dt, n_sub, pts)
        ok = True
        for s in range(nseg):  # the arc vs the boundary
            if dz[s] >= arc_lim:
                continue
            for i in range(n_sub):
                if segment_distance(pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1],
                                    seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3]) < d + m + err:
                    ok = False
                    break
            if not ok:
                break
        for jj in range(others.shape[0]):  # the arc vs the other agents' arcs, at equal times
            if not ok:
                break
            j = others[jj]
            need = d + m + err + interp * abs(plan_w[j])
            for i in range(n_sub):
                if point_segment_distance(0.0, 0.0, pts[i, 0] - plan[i, j, 0], pts[i, 1] - plan[i, j, 1],
                                          pts[i + 1, 0] - plan[i + 1, j, 0],
                                          pts[i + 1, 1] - plan[i + 1, j, 1]) < need:
                    ok = False
                    break
        if not ok:
            continue
        th_end = th + w * dt
        nx, ny = -R * math.sin(th_end), R * math.cos(th_end)
        best, best_side, best_x, best_y = -1.0, 0, 0.0, 0.0
        for side in (1, -1):  # the two end circles
            cx, cy = pts[n_sub, 0] + side * nx, pts[n_sub, 1] + side * ny
            slack = np.inf
            for s in range(nseg):
                if dz[s] < circle_lim:
                    slack = min(slack, point_segment_distance(cx, cy, seg[s, 0], seg[s, 1], seg[s, 2], seg[s, 3])
                                - (R + d + m))
            for jj in range(others.shape[0]):
                j = others[jj]
                slack = min(slack, math.hypot(cx - centres[j, 0], cy - centres[j, 1]) - (2 * R + d + m))
            if slack >= 0.0 and (best_side == 0 or slack > best):
                best, best_side, best_x, best_y = slack, side, cx, cy
        if best_side != 0:
            return k, best_side, best_x, best_y
    return -1, 0, 0.0, 0.0
