# SPDX-License-Identifier: GPL-3.0-or-later
"""The compiled (numba) kernels of the "linear" scheme of `physics.transport`: limited linear
upwind with Heun's SSP-RK2, diffusion with its limited non-orthogonal correction, the open sea as
inletOutlet; "generic" on any polyMesh (a gather over each cell's entries), "lattice" on a padded
grid of equal square cells. The scheme and its bounds are described in `physics.transport`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ergosearch.physics.weno import weights_at

__all__ = ["gen_advance", "lat_advance"]

_FLOOR = 1e-300              # keeps the limiter's division defined where s = 0 and the gradient is 0


# -- the compiled kernels --------------------------------------------------------------------------



# generic kernel ---------------------------------------------------------------------------------

@njit(cache=True)
def _gen_ghosts(m, nc, bown, b0, b1, a, D, cb):
    """Set the ghost values of the open faces (m_P where the flow leaves or stands, 0 where it
    enters) and return the outflow rate, sum of F m_P (outflow) and D c_b m_P (inflow faces)."""
    q = 0.0
    for j in range(len(bown)):
        f = (1.0 - a) * b0[j] + a * b1[j]
        mo = m[bown[j]]
        m[nc + j] = 0.0 if f < 0.0 else mo
        if f > 0.0:
            q += f * mo
        elif f < 0.0:
            q += D * cb[j] * mo
    return q


@njit(cache=True, parallel=True)
def _gen_gradient(m, phi, gu, nc, off, nb, ga, r):
    """Gauss-linear gradient `gu` and limiter factor `phi` of every cell: no face value
    m_C + phi g.r_f leaves [m_C - s_C, m_C + s_C]."""
    for c in prange(nc):
        mc = m[c]
        gx = 0.0
        gy = 0.0
        lo = mc
        hi = mc
        for j in range(off[c], off[c + 1]):
            v = m[nb[j]]
            d = v - mc
            gx += ga[0, j] * d
            gy += ga[1, j] * d
            lo = min(lo, v)
            hi = max(hi, v)
        s = min(hi - mc, mc - lo)
        dmax = 0.0
        for j in range(off[c], off[c + 1]):
            dmax = max(dmax, abs(gx * r[0, j] + gy * r[1, j]))
        gu[0, c] = gx
        gu[1, c] = gy
        phi[c] = s / max(max(dmax, s), _FLOOR)


@njit(cache=True, parallel=True)
def _gen_update(m, phi, gu, out, c0, c1, h, f0, f1, a, D, tiny, nc, off, nb, r, ro, cf, inv_v, corr, q, fct, sign):
    """out_C = c0 out_C + c1 (m_C + h L(m)_C): upwind fluxes of the limited reconstruction,
    two-point diffusion and (if `corr`) the limited non-orthogonal correction."""
    for c in prange(nc):
        mc = m[c]
        pc = phi[c]
        gx = gu[0, c]
        gy = gu[1, c]
        res = 0.0
        for j in range(off[c], off[c + 1]):
            n = nb[j]
            F = (1.0 - a) * f0[j] + a * f1[j]
            mn = m[n]
            if F >= 0.0:
                v = mc + pc * (gx * r[0, j] + gy * r[1, j])
            else:
                v = mn + phi[n] * (gu[0, n] * ro[0, j] + gu[1, n] * ro[1, j])
            res += D * cf[j] * (mn - mc) - F * v
            if corr and q[j] != 0.0:
                qo = q[j]  # into the owner, scaled by the smaller factor of the cell it fills and the one it drains
                if sign[j] > 0.0:
                    lim = min(fct[0, c], fct[1, n]) if qo > 0.0 else min(fct[1, c], fct[0, n])
                else:
                    lim = min(fct[0, n], fct[1, c]) if qo > 0.0 else min(fct[1, n], fct[0, c])
                res += sign[j] * (qo * lim)
        v = mc + h * res * inv_v[c]
        v = v if v >= tiny else 0.0
        out[c] = c1 * v if c0 == 0.0 else c0 * out[c] + c1 * v


@njit(cache=True, parallel=True)
def _gen_correction(m, gu, h, D, nc, off, nb, sign, w, k, inv_v, beta, q, fct):
    """Non-orthogonal diffusion correction D k_f . grad_f of every entry (into the face's owner,
    in q) and each cell's flux-corrected-transport factors (fct[0] for what flows in, fct[1] for
    what flows out) that keep the corrections within `beta` of the distance to [0, max m]."""
    hi = 0.0
    for c in range(nc):
        hi = max(hi, m[c])
    for c in prange(nc):
        pin = 0.0
        pout = 0.0
        for j in range(off[c], off[c + 1]):
            n = nb[j]
            if n >= nc:
                q[j] = 0.0
                continue
            o = np.int64(c) if sign[j] > 0.0 else n
            e = n if sign[j] > 0.0 else np.int64(c)
            qo = D * (k[0, j] * (w[j] * gu[0, o] + (1.0 - w[j]) * gu[0, e])
                      + k[1, j] * (w[j] * gu[1, o] + (1.0 - w[j]) * gu[1, e]))
            q[j] = qo
            into = sign[j] * qo
            if into > 0.0:
                pin += into
            else:
                pout -= into
        up = beta * (hi - m[c])
        down = beta * m[c]
        a_in = h * pin * inv_v[c]
        a_out = h * pout * inv_v[c]
        fct[0, c] = 1.0 if a_in <= up else up / a_in
        fct[1, c] = 1.0 if a_out <= down else down / a_out


@njit(cache=True)
def gen_advance(mm, phi, gu, t, h, nsub, times, flux, bflux, D, tiny, off, nb, bown, ga, r, ro, cf, cb, inv_v,
                 nonorth, sign, w, k, fct, q, beta):
    """`nsub` Heun substeps of h s from t, in place on mm[0] (mm[1] holds the first stage);
    returns the time integral of the open-sea outflow rate (m^3 * 1/m^2)."""
    nc = len(inv_v)
    m = mm[0]
    m1 = mm[1]
    corr = nonorth and D > 0.0
    outflow = 0.0
    for i in range(nsub):
        for stage in range(2):
            k0, k1, a = weights_at(times, t + (i + stage) * h)
            src = m if stage == 0 else m1
            outflow += 0.5 * h * _gen_ghosts(src, nc, bown, bflux[k0], bflux[k1], a, D, cb)
            _gen_gradient(src, phi, gu, nc, off, nb, ga, r)
            if corr:
                _gen_correction(src, gu, h, D, nc, off, nb, sign, w, k, inv_v, beta, q, fct)
            if stage == 0:
                _gen_update(m, phi, gu, m1, 0.0, 1.0, h, flux[k0], flux[k1], a, D, tiny, nc, off, nb, r, ro, cf,
                            inv_v, corr, q, fct, sign)
            else:
                _gen_update(m1, phi, gu, m, 0.5, 0.5, h, flux[k0], flux[k1], a, D, tiny, nc, off, nb, r, ro, cf,
                            inv_v, corr, q, fct, sign)
    return outflow


# lattice kernel ---------------------------------------------------------------------------------

@njit(cache=True)
def _lat_open(m, z, oq, obit, oslot, osign, f0, f1, a, D, dz):
    """Mark the open faces that take inflow this stage (boundary value 0) in z and return the
    outflow rate, sum of F m_P (outflow) and D c_b m_P (inflow; c_b = 2 dz on a lattice)."""
    q = 0.0
    dd = D * dz
    for j in range(len(oq)):
        r, p = oslot[0, j], oslot[1, j]
        f = osign[j] * ((1.0 - a) * f0[r, p] + a * f1[r, p])
        c = oq[j]
        z[c] = (z[c] | obit[j]) if f < 0.0 else (z[c] & ~obit[j])
        if f > 0.0:
            q += f * m[c]
        elif f < 0.0:
            q += dd * (2.0 * m[c])
    return q


@njit(cache=True, parallel=True)
def _lat_gradient(mc, mE, mW, mN, mS, fl, z, gx_, gy_, hh, ih):
    """Limited Gauss-linear gradients on a lattice (as `_gen_gradient`, with w = 1/2, r = h/2).
    The arrays are views of the grid shifted by one cell east, west, north, south."""
    for k in prange(len(mc)):
        x = mc[k]
        f = fl[k]
        zz = z[k]
        e, w, n, s_ = mE[k], mW[k], mN[k], mS[k]  # loaded unconditionally, so that the selects vectorise
        nE = e if f & 1 else (0.0 if zz & 1 else x)   # neighbour or boundary value (x on walls)
        nW = w if f & 2 else (0.0 if zz & 2 else x)
        nN = n if f & 4 else (0.0 if zz & 4 else x)
        nS = s_ if f & 8 else (0.0 if zz & 8 else x)
        gx = ((0.5 * (x + nE) if f & 1 else nE) - (0.5 * (x + nW) if f & 2 else nW)) * ih
        gy = ((0.5 * (x + nN) if f & 4 else nN) - (0.5 * (x + nS) if f & 8 else nS)) * ih
        sl = min(max(max(nE, nW), max(max(nN, nS), x)) - x, x - min(min(nE, nW), min(min(nN, nS), x)))
        ax = abs(gx) if f & 3 else 0.0                # only internal faces are reconstructed
        ay = abs(gy) if f & 12 else 0.0
        phi = sl / max(max(max(ax, ay) * hh, sl), _FLOOR)
        gx_[k] = phi * gx
        gy_[k] = phi * gy


@njit(cache=True, parallel=True)
def _lat_update(mc, mE, mW, mN, mS, fl, gx, gxE, gxW, gy, gyN, gyS, fE0, fE1, fW0, fW1, fN0, fN1, fS0, fS1, out,
                c0, c1, a, ht, hh, dd, inv_v, tiny):
    """out = c0 out + c1 (m + ht L(m)) on a lattice (as `_gen_update`; c = dz inside, 2 dz to the
    value 0 of an inflow face; inv_v per cell). Fluxes fE/fN are kept at the west/south cell of their face."""
    b = 1.0 - a
    for k in prange(len(mc)):
        x = mc[k]
        f = fl[k]
        FE = b * fE0[k] + a * fE1[k]
        FW = -(b * fW0[k] + a * fW1[k])
        FN = b * fN0[k] + a * fN1[k]
        FS = -(b * fS0[k] + a * fS1[k])
        e, w, n, s_ = mE[k], mW[k], mN[k], mS[k]
        gxk, gyk, ge, gw, gn, gs = gx[k], gy[k], gxE[k], gxW[k], gyN[k], gyS[k]
        # upwind face values: this cell's reconstruction, the neighbour's, or 0 from the open sea
        vE = (x + gxk * hh if f & 1 else x) if FE >= 0.0 else (e - ge * hh if f & 1 else 0.0)
        vW = (x - gxk * hh if f & 2 else x) if FW >= 0.0 else (w + gw * hh if f & 2 else 0.0)
        vN = (x + gyk * hh if f & 4 else x) if FN >= 0.0 else (n - gn * hh if f & 4 else 0.0)
        vS = (x - gyk * hh if f & 8 else x) if FS >= 0.0 else (s_ + gs * hh if f & 8 else 0.0)
        x2 = -(2.0 * x)
        dE = (e - x) if f & 1 else (x2 if ((f & 16) != 0) & (FE < 0.0) else 0.0)
        dW = (w - x) if f & 2 else (x2 if ((f & 32) != 0) & (FW < 0.0) else 0.0)
        dN = (n - x) if f & 4 else (x2 if ((f & 64) != 0) & (FN < 0.0) else 0.0)
        dS = (s_ - x) if f & 8 else (x2 if ((f & 128) != 0) & (FS < 0.0) else 0.0)
        res = (dd * dE - FE * vE) + (dd * dW - FW * vW) + (dd * dN - FN * vN) + (dd * dS - FS * vS)
        v = x + ht * res * inv_v[k]
        v = v if v >= tiny else 0.0
        out[k] = c0 * out[k] + c1 * v  # out is finite: with c0 = 0 this is exactly c1 v


@njit(cache=True)
def lat_advance(mm, g, z, t, ht, nsub, times, flux, fl, P, h, dz, inv_v, oq, obit, oslot, osign, D, tiny):
    """`_gen_advance` on the padded grid of a lattice (mm, g, z: grid arrays; the ring rows are 0)."""
    m = mm[0]
    m1 = mm[1]
    gx = g[0]
    gy = g[1]
    lo = P
    hi = len(m) - P
    hh = 0.5 * h
    ih = 1.0 / h
    dd = D * dz
    flc = fl[lo:hi]
    zc = z[lo:hi]
    outflow = 0.0
    for i in range(nsub):
        for stage in range(2):
            k0, k1, a = weights_at(times, t + (i + stage) * ht)
            src = m if stage == 0 else m1
            dst = m1 if stage == 0 else m
            f0 = flux[k0]
            f1 = flux[k1]
            outflow += 0.5 * ht * _lat_open(src, z, oq, obit, oslot, osign, f0, f1, a, D, dz)
            mc, mE, mW = src[lo:hi], src[lo + 1:hi + 1], src[lo - 1:hi - 1]
            mN, mS = src[lo + P:hi + P], src[lo - P:hi - P]
            _lat_gradient(mc, mE, mW, mN, mS, flc, zc, gx[lo:hi], gy[lo:hi], hh, ih)
            _lat_update(mc, mE, mW, mN, mS, flc, gx[lo:hi], gx[lo + 1:hi + 1], gx[lo - 1:hi - 1], gy[lo:hi],
                        gy[lo + P:hi + P], gy[lo - P:hi - P], f0[0, lo:hi], f1[0, lo:hi], f0[0, lo - 1:hi - 1],
                        f1[0, lo - 1:hi - 1], f0[1, lo:hi], f1[1, lo:hi], f0[1, lo - P:hi - P], f1[1, lo - P:hi - P],
                        dst[lo:hi], 0.0 if stage == 0 else 0.5, 1.0 if stage == 0 else 0.5, a, ht, hh, dd,
                        inv_v[lo:hi], tiny)
    return outflow
