"""The fifth-order WENO-Z advection of m on a lattice of square cells, positive and conservative.

The same equation and boundaries as `transport` (advection by face fluxes F, m^3/s, two-point
diffusion D, walls closed, open sea as inletOutlet with inflow value 0), for meshes of equal
axis-aligned square cells, with much less numerical diffusion and dispersion than limited linear
upwind: a Gaussian carried ten times round a vortex keeps its shape (tests/test_weno.py), where
second-order schemes smear it along and across the streamlines.

- Face values: WENO-Z (Borges et al. 2008) from the five cells upwind of each internal face along
  its grid line, clipped at 0. At a wall the line is mirrored (m has zero gradient there); at the
  open sea it is extended with its last value. A face value of a constant field is that constant.
- Face mass flux G = F v - D dz (m_right - m_left) (dz: cell thickness; c_f = dz on a lattice);
  open faces: F m_P out where the flow leaves, and D 2 dz m_P out by diffusion where it enters
  (boundary value 0), as in `transport`.
- Positivity: a cell whose outgoing fluxes in a stage would take more than it holds has them all
  scaled down to exactly what it holds (each flux is scaled by its donor cell only, so the update
  stays conservative). Every stage is then an Euler step with m >= 0; SSP-RK3 (Shu-Osher) is a
  convex combination of such steps: m >= 0 always, third order in time.
- The outflow through the open sea is summed with the stage weights (1/6, 1/6, 2/3), exactly as
  the update applies it, so that the mass budget closes to round-off.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["WenoLattice", "weights_at"]

_EPS = 1e-40    # WENO-Z's epsilon, relative to the square of the field's scale (its largest value)
_FLUSH = 1e-100  # differences of m below this, relative to the scale, are 0 in the smoothness indicators


class WenoLattice:
    """WENO-Z transport on the grid of a lattice (`transport._lattice`: cell k at index q[k] of a grid
    of row length P with one ring of empty cells; flags bits 0-3 internal east, west, north, south,
    bits 4-7 open; flux_grid (S, 2, size) each face's flux at its west/south cell, rows east-west
    and north-south, positive east / north; oq, oslot, osign: the open faces' cells, flux slots and
    outward signs). It re-grids them with a ring of three cells, so that every stencil is a fixed
    offset: the loops are over contiguous memory and vectorise.

    Wall and open-sea values beyond the end of a grid line's run of connected cells are held as
    differences to the grid (a cell can lie beyond the end of the runs on both of its sides),
    refilled before every stage; elsewhere the differences stay 0."""

    def __init__(self, q: np.ndarray, P: int, flags: np.ndarray, flux_grid: np.ndarray, oq: np.ndarray,
                 oslot: np.ndarray, osign: np.ndarray, inv_v: np.ndarray, dz: float):
        size = len(flags)
        ny2 = size // P
        nx, ny = P - 2, ny2 - 2
        R = nx + 6
        self.R = R
        self.size = (ny + 6) * R

        def regrid(g):  # grid index with a ring of 1 -> with a ring of 3
            g = np.asarray(g, dtype=np.int64)
            return (g // P + 2) * R + (g % P + 2)

        all_q = regrid(np.arange(size))
        self.cells = regrid(q)
        self.flags = np.zeros(self.size, dtype=np.uint8)
        self.flags[all_q] = flags
        self.water = np.zeros(self.size, dtype=np.uint8)
        self.water[self.cells] = 1
        S = flux_grid.shape[0]
        self.flux = np.zeros((S, 2, self.size))
        self.flux[:, :, all_q] = flux_grid
        self.inv_v = np.zeros(self.size)
        self.inv_v[self.cells] = inv_v
        self.open_cell = regrid(oq)
        self.open_row = np.asarray(oslot[0], dtype=np.int64)
        self.open_slot = regrid(oslot[1])
        self.open_sign = np.asarray(osign, dtype=float)
        # ghost lists, per direction (0: x, 1: y) and side (0: before the run, read by faces after
        # it; 1: after the run): the grid index of the ghost and of the cell whose value it takes
        self.ghost_dst, self.ghost_src = [], []
        fl = self.flags.astype(np.int64)
        for step, conn, open_lo, open_hi in ((1, 1, 32, 16), (R, 4, 128, 64)):
            for side in (0, 1):
                d, s_ = _ghosts(self.cells, fl, step, conn, open_lo, open_hi, side)
                self.ghost_dst.append(d)
                self.ghost_src.append(s_)
        self.diff = np.zeros((4, self.size))   # ghost value minus grid value: x before, x after, y before, y after
        self.G = np.zeros((2, self.size))      # face mass fluxes, at the west / south cell
        self.theta = np.ones(self.size)
        self.grid = np.zeros((3, self.size))   # m and the two RK stages
        self.dz = float(dz)

    def advance(self, m: np.ndarray, t: float, ht: float, nsub: int, times: np.ndarray, D: float,
                tiny: float) -> tuple[np.ndarray, float]:
        """m (C,) after nsub SSP-RK3 substeps of ht s from t, and the outflow through the open sea
        (sum of ht F m: probability times the cell thickness)."""
        g = self.grid
        g[0, self.cells] = m
        scale = float(m.max(initial=0.0)) or 1.0
        ieps = 1.0 / (_EPS * scale * scale)
        gd, gs = self.ghost_dst, self.ghost_src
        out = _advance(g, self.diff, self.G, self.theta, t, ht, nsub, times, self.flux, self.flags, self.water,
                       self.inv_v, self.R, gd[0], gs[0], gd[1], gs[1], gd[2], gs[2], gd[3], gs[3],
                       self.open_cell, self.open_row, self.open_slot, self.open_sign, D * self.dz, ieps,
                       _FLUSH * scale, tiny)
        return g[0, self.cells].copy(), out

    def diffuse(self, m: np.ndarray, t: float, ht: float, nsub: int, times: np.ndarray, D: float,
                tiny: float) -> tuple[np.ndarray, float]:
        """m (C,) after nsub explicit Euler substeps of ht s of the diffusion alone (the same two-point
        fluxes and open-sea rule as `advance`: m diffuses out where the flow enters, at the flow's
        time t), and the outflow (sum of ht G on the open faces: probability times the thickness).
        Positive and conservative while ht D sum(c) / V <= 1 (each substep a convex combination)."""
        g = self.grid
        g[0, self.cells] = m
        out = _diffuse(g[0], self.G, t, ht, nsub, times, self.flux, self.flags, self.water, self.inv_v, self.R,
                       self.open_cell, self.open_row, self.open_slot, self.open_sign, D * self.dz, tiny)
        return g[0, self.cells].copy(), out

    def share(self, other: WenoLattice) -> None:
        """Take `other`'s geometry and scratch arrays (the same mesh; only the fluxes differ): members
        moved one after the other then read one set of them, which stays in the cache."""
        if other.size != self.size or not np.array_equal(other.cells, self.cells):
            raise ValueError("a weno5 lattice can share the arrays of one on the same mesh only")
        for name in ("cells", "flags", "water", "inv_v", "open_cell", "open_row", "open_slot", "open_sign",
                     "ghost_dst", "ghost_src", "diff", "G", "theta", "grid"):
            setattr(self, name, getattr(other, name))

    def nbytes(self) -> int:
        arrays = [v for v in vars(self).values() if isinstance(v, np.ndarray)]
        arrays += [a for lst in (self.ghost_dst, self.ghost_src) for a in lst]
        return sum(a.nbytes for a in arrays)


def _ghosts(cells, fl, step, conn, open_lo, open_hi, side):
    """The ghosts beyond one end of every run of connected cells along a grid direction (step 1: x,
    row length: y): the two cells before the run's first cell (side 0) or after its last (side 1),
    valued by the mirror image across a wall (zero gradient) or the end cell at the open sea,
    within the run."""
    if side == 0:
        end = cells[(fl[cells - step] & conn) == 0]      # no internal face towards the previous cell
        is_open = (fl[end] & open_lo) != 0
        sgn = -1
    else:
        end = cells[(fl[cells] & conn) == 0]
        is_open = (fl[end] & open_hi) != 0
        sgn = 1
    # the run's length from this end (up to 2 cells), to keep mirror images inside the run
    second = end - sgn * step
    long_ = np.isin(second, cells) & ((fl[np.minimum(end, second)] & conn) != 0)
    dst = np.concatenate([end + sgn * step, end + 2 * sgn * step])
    src = np.concatenate([end, np.where(is_open | ~long_, end, second)])
    return dst.astype(np.int64), src.astype(np.int64)


@njit(cache=True, inline="always")
def _wenoz(a, b, c, d, e, ieps, thr):
    """WENO-Z value at the face between c and d, upwind cell c (cells a, b, c, d, e in order), >= 0.
    ieps = 1 / epsilon; differences below thr count as 0 (their squares would be subnormal numbers,
    which the processor handles some 100 times slower)."""
    p0 = (2.0 * a - 7.0 * b + 11.0 * c) * (1.0 / 6.0)
    p1 = (-b + 5.0 * c + 2.0 * d) * (1.0 / 6.0)
    p2 = (2.0 * c + 5.0 * d - e) * (1.0 / 6.0)
    s0 = a - 2.0 * b + c
    s1 = b - 2.0 * c + d
    s2 = c - 2.0 * d + e
    t0 = a - 4.0 * b + 3.0 * c
    t1 = b - d
    t2 = 3.0 * c - 4.0 * d + e
    s0 = s0 if abs(s0) > thr else 0.0
    s1 = s1 if abs(s1) > thr else 0.0
    s2 = s2 if abs(s2) > thr else 0.0
    t0 = t0 if abs(t0) > thr else 0.0
    t1 = t1 if abs(t1) > thr else 0.0
    t2 = t2 if abs(t2) > thr else 0.0
    # smoothness indicators over epsilon, plus 1 (>= 1: the weights below cannot underflow)
    b0 = ((13.0 / 12.0) * s0 * s0 + 0.25 * t0 * t0) * ieps + 1.0
    b1 = ((13.0 / 12.0) * s1 * s1 + 0.25 * t1 * t1) * ieps + 1.0
    b2 = ((13.0 / 12.0) * s2 * s2 + 0.25 * t2 * t2) * ieps + 1.0
    # w_k = d_k (1 + tau / b_k), normalised; multiplied through by b0 b1 b2: one division
    tau = abs(b0 - b2)
    w0 = 0.1 * (b0 + tau) * (b1 * b2)
    w1 = 0.6 * (b1 + tau) * (b0 * b2)
    w2 = 0.3 * (b2 + tau) * (b0 * b1)
    v = (w0 * p0 + w1 * p1 + w2 * p2) / (w0 + w1 + w2)
    return v if v > 0.0 else 0.0


@njit(cache=True)
def _fill_ghosts(m, diff, dst, src):
    for k in range(len(dst)):
        diff[dst[k]] = m[src[k]] - m[dst[k]]


@njit(cache=True, parallel=True)
def _faces(mb2, mb1, m0, ma1, ma2, ma3, db2, db1, da2, da3, f0, f1, a, fl, bit, dd, ieps, thr, G):
    """Mass flux G (m^3/s * 1/m^2, positive east / north) of the faces after the cells m0 along one
    direction (0 where there is none). The arrays are views of the grid shifted by -2 .. 3 cells
    along it (so that the loop vectorises); db, da: the ghosts before and after the runs."""
    b = 1.0 - a
    for k in prange(len(m0)):
        F = b * f0[k] + a * f1[k]
        c0 = mb2[k] + db2[k]
        c1 = mb1[k] + db1[k]
        c2 = m0[k]
        c3 = ma1[k]
        c4 = ma2[k] + da2[k]
        c5 = ma3[k] + da3[k]
        pos = F >= 0.0
        v = _wenoz(c0 if pos else c5, c1 if pos else c4, c2 if pos else c3, c3 if pos else c2,
                   c4 if pos else c1, ieps, thr)
        G[k] = (F * v - dd * (c3 - c2)) if (fl[k] & bit) != 0 else 0.0


@njit(cache=True)
def _direction(m, db, da, G, f0, f1, a, fl, bit, st, dd, ieps, thr, lo, hi):
    _faces(m[lo - 2 * st:hi - 2 * st], m[lo - st:hi - st], m[lo:hi], m[lo + st:hi + st], m[lo + 2 * st:hi + 2 * st],
           m[lo + 3 * st:hi + 3 * st], db[lo - 2 * st:hi - 2 * st], db[lo - st:hi - st], da[lo + 2 * st:hi + 2 * st],
           da[lo + 3 * st:hi + 3 * st], f0[lo:hi], f1[lo:hi], a, fl[lo:hi], bit, dd, ieps, thr, G[lo:hi])


@njit(cache=True)
def _open_faces(m, G, oc, orow, oslot, osign, f0, f1, a, dd):
    """G on the open faces: F m_P where the flow leaves, diffusion 2 D dz m_P out where it enters."""
    b = 1.0 - a
    for j in range(len(oc)):
        r, p = orow[j], oslot[j]
        F = osign[j] * (b * f0[r, p] + a * f1[r, p])
        mp = m[oc[j]]
        g = F * mp if F > 0.0 else (2.0 * dd * mp if F < 0.0 else 0.0)
        G[r, p] = osign[j] * g


@njit(cache=True, parallel=True)
def _limits(m, GX, GY, theta, ht, inv_v, R, lo, hi):
    """theta: the factor (<= 1) on each cell's outgoing fluxes that keeps it >= 0 after the stage.
    Returns the number of cells with theta < 1."""
    n = 0
    for q in prange(lo, hi):
        out = max(GX[q], 0.0) + max(-GX[q - 1], 0.0) + max(GY[q], 0.0) + max(-GY[q - R], 0.0)
        need = ht * out * inv_v[q]
        ok = need <= m[q]
        theta[q] = 1.0 if ok else m[q] / need
        n += 0 if ok else 1
    return n


@njit(cache=True, parallel=True)
def _update(u0, src, dst, GX, GY, theta, ht, inv_v, water, R, c0, c1, tiny, lo, hi):
    """dst = c0 u0 + c1 (src + ht L(src)) on the water cells, each face's G scaled by its donor's theta."""
    for q in prange(lo, hi):
        ge, gw, gn, gs = GX[q], GX[q - 1], GY[q], GY[q - R]
        fe = ge * (theta[q] if ge >= 0.0 else theta[q + 1])
        fw = gw * (theta[q - 1] if gw >= 0.0 else theta[q])
        fn = gn * (theta[q] if gn >= 0.0 else theta[q + R])
        fs = gs * (theta[q - R] if gs >= 0.0 else theta[q])
        v = src[q] - ht * ((fe - fw) + (fn - fs)) * inv_v[q]
        v = c0 * u0[q] + c1 * v
        dst[q] = v if (v >= tiny) & (water[q] != 0) else 0.0


@njit(cache=True, parallel=True)
def _update_unlimited(u0, src, dst, GX, GY, ht, inv_v, water, R, c0, c1, tiny, lo, hi):
    """`_update` where no cell is limited (theta = 1 everywhere)."""
    for q in prange(lo, hi):
        v = src[q] - ht * ((GX[q] - GX[q - 1]) + (GY[q] - GY[q - R])) * inv_v[q]
        v = c0 * u0[q] + c1 * v
        dst[q] = v if (v >= tiny) & (water[q] != 0) else 0.0


@njit(cache=True)
def _open_outflow(G, theta, oc, orow, oslot, osign):
    q = 0.0
    for j in range(len(oc)):
        q += osign[j] * G[orow[j], oslot[j]] * theta[oc[j]]
    return q


@njit(cache=True)
def weights_at(times, t):
    """Snapshot pair (k0, k1) and weight a of k1 at time t: linear in time, clamped outside."""
    s = len(times)
    if s == 1 or t <= times[0]:
        return 0, 0, 0.0
    if t >= times[s - 1]:
        return s - 1, s - 1, 0.0
    k = np.searchsorted(times, t, side="right") - 1
    return k, k + 1, (t - times[k]) / (times[k + 1] - times[k])


@njit(cache=True)
def _advance(g, diff, G, theta, t, ht, nsub, times, flux, fl, water, inv_v, R, d0, s0, d1, s1, d2, s2, d3, s3,
             oc, orow, oslot, osign, dd, ieps, thr, tiny):
    m, u1, u2 = g[0], g[1], g[2]
    GX, GY = G[0], G[1]
    lo, hi = 3 * R, len(m) - 3 * R   # the rows of the lattice
    outflow = 0.0
    # SSP-RK3: u1 = u0 + h L(u0); u2 = 3/4 u0 + 1/4 (u1 + h L(u1)); u0 <- 1/3 u0 + 2/3 (u2 + h L(u2))
    for i in range(nsub):
        for stage in range(3):
            tt = t + i * ht + (0.0, 1.0, 0.5)[stage] * ht
            k0, k1, a = weights_at(times, tt)
            src = m if stage == 0 else (u1 if stage == 1 else u2)
            _fill_ghosts(src, diff[0], d0, s0)
            _fill_ghosts(src, diff[1], d1, s1)
            _fill_ghosts(src, diff[2], d2, s2)
            _fill_ghosts(src, diff[3], d3, s3)
            _direction(src, diff[0], diff[1], GX, flux[k0, 0], flux[k1, 0], a, fl, 1, 1, dd, ieps, thr, lo, hi)
            _direction(src, diff[2], diff[3], GY, flux[k0, 1], flux[k1, 1], a, fl, 4, R, dd, ieps, thr, lo, hi)
            _open_faces(src, G, oc, orow, oslot, osign, flux[k0], flux[k1], a, dd)
            limited = _limits(src, GX, GY, theta, ht, inv_v, R, lo, hi)
            outflow += (1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0)[stage] * ht * _open_outflow(G, theta, oc, orow, oslot, osign)
            dst = u1 if stage == 0 else (u2 if stage == 1 else m)
            c0 = (0.0, 0.75, 1.0 / 3.0)[stage]
            c1 = (1.0, 0.25, 2.0 / 3.0)[stage]
            if limited:
                _update(m, src, dst, GX, GY, theta, ht, inv_v, water, R, c0, c1, tiny, lo, hi)
            else:
                _update_unlimited(m, src, dst, GX, GY, ht, inv_v, water, R, c0, c1, tiny, lo, hi)
    return outflow


@njit(cache=True, parallel=True)
def _diffusion_faces(m, GX, GY, fl, dd, R, lo, hi):
    """G = -D dz (m_right - m_left) on the internal faces after each cell (0 where there is none)."""
    for q in prange(lo, hi):
        GX[q] = -dd * (m[q + 1] - m[q]) if (fl[q] & 1) != 0 else 0.0
        GY[q] = -dd * (m[q + R] - m[q]) if (fl[q] & 4) != 0 else 0.0


@njit(cache=True)
def _open_diffusion(m, G, oc, orow, oslot, osign, f0, f1, a, dd):
    """G on the open faces for the diffusion alone: 2 D dz m_P out where the flow enters, 0 where it
    leaves (there the advection carries F m_P out and the boundary value is m_P: no gradient)."""
    b = 1.0 - a
    out = 0.0
    for j in range(len(oc)):
        r, p = orow[j], oslot[j]
        F = osign[j] * (b * f0[r, p] + a * f1[r, p])
        g = 2.0 * dd * m[oc[j]] if F < 0.0 else 0.0
        G[r, p] = osign[j] * g
        out += g
    return out


@njit(cache=True, parallel=True)
def _diffusion_update(m, GX, GY, ht, inv_v, water, R, tiny, lo, hi, new):
    for q in prange(lo, hi):
        v = m[q] - ht * ((GX[q] - GX[q - 1]) + (GY[q] - GY[q - R])) * inv_v[q]
        new[q] = v if (v >= tiny) & (water[q] != 0) else 0.0


@njit(cache=True)
def _diffuse(m, G, t, ht, nsub, times, flux, fl, water, inv_v, R, oc, orow, oslot, osign, dd, tiny):
    GX, GY = G[0], G[1]
    lo, hi = 3 * R, len(m) - 3 * R
    new = np.zeros_like(m)
    outflow = 0.0
    for i in range(nsub):
        k0, k1, a = weights_at(times, t + (i + 0.5) * ht)
        _diffusion_faces(m, GX, GY, fl, dd, R, lo - R, hi)
        outflow += ht * _open_diffusion(m, G, oc, orow, oslot, osign, flux[k0], flux[k1], a, dd)
        _diffusion_update(m, GX, GY, ht, inv_v, water, R, tiny, lo, hi, new)
        m[lo:hi] = new[lo:hi]
    return outflow
