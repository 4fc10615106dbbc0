"""The built-in finite-volume transport of m: advection, diffusion and the sensing sink.

`dm/dt = D lap(m) - div(w m) - Gamma m` on the cells of any one-cell-thick polyMesh, with the
face fluxes F (m^3/s, owner -> neighbour; out of the domain on boundary faces) of a
divergence-free flow (or, with `divergent`, of the current plus a leeway that need not be),
interpolated linearly in time between flow snapshots (clamped outside).

Two advection schemes (`scheme`): "linear", below, the scheme of OpenFOAM's linearUpwind (the
paper's) on any polyMesh; and "weno5" (`physics.weno`, the default of a run on lattices):
fifth-order WENO-Z with SSP-RK3, positive and conservative, which carries m round a vortex for many
turns without the smearing and phase error of any second-order scheme. Both share the boundaries,
the diffusion and the mass budget below.

Discretisation of "linear" (cell-centred and conservative: each face's flux is computed bit for bit the same
by its two cells, with opposite signs, so that what one cell loses the other gains):

- Advection: limited linear upwind (MUSCL). The upwind cell's Gauss-linear gradient (the one
  OpenFOAM's linearUpwind uses) is scaled by phi_C in [0, 1] so that no face value deviates from
  the cell value by more than s_C = min(max_C - m_C, m_C - min_C), the distance to the nearer
  bound of the cell and its face neighbours (on a uniform 1-D grid: the monotonised-central
  limiter). Each face value v then satisfies v - lo <= 2 (m_C - lo) and hi - v <= 2 (hi - m_C)
  for any lo <= min m, hi >= max m, so an explicit Euler stage is a convex combination of bounded
  values wherever 2 sum(outflux) h / V + sum(D c_f) h / V <= 1: no new extrema, m >= 0. Heun's
  SSP-RK2 (a convex combination of two such stages) integrates in time, second order.
- Diffusion: two-point flux D c_f (m_N - m_P), c_f = |Sf|^2 / (Sf.d); on non-orthogonal meshes
  plus the explicit correction D (Sf - c_f d).grad(m)_f, limited face by face by flux-corrected
  transport (with half of the stability budget reserved for it) so that it cannot make m < 0.
- Boundaries: walls carry nothing (zero gradient). Open sea, as OpenFOAM's inletOutlet with
  inletValue 0: an outflow face (F > 0) carries F m_P out; an inflow face (F < 0) brings m = 0,
  and m diffuses out through it with D c_b m_P (c_b = |Sf|^2 / (Sf.d_b), d_b from the cell centre
  to the face). What leaves is summed exactly as the kernel applies it: `outflow`.
- Sensing: `m <- m exp(-Gamma dt)` exactly (`sense`).

Integrals use the plan-view cell areas A = V / thickness (`FvMesh.cell_areas`); the mass flux of a
face is F m / thickness. detected + outflow + remaining equals the initial mass to round-off
(`MassBudget`). Values of m below 1e-200 / (domain area) are set to 0: subnormal numbers would
make the arithmetic some 50 times slower, and the mass this drops is below 1e-190.

Two compiled (numba) kernels compute the same numbers (to round-off: they differ only in the
order of additions and in the round-off of the mesh geometry):
- "generic", on any polyMesh: per cell, a gather over its "entries" (its internal faces and its
  open-sea faces, whose far side is a ghost cell holding the boundary value);
- "lattice", for meshes of equal axis-aligned square cells (the templates' meshes): the same
  scheme as stencils on the padded grid of the mesh's box, with one byte per cell telling its
  faces, which the compiler vectorises (some 5 times faster).
Both run their loops in parallel over cells without write conflicts, so the result does not
depend on the number of threads.
"""

from __future__ import annotations

import math

import numpy as np

from ergosearch.mesh.fvmesh import FvMesh
from ergosearch.physics.budget import checked_field, sense
from ergosearch.physics.flow import imbalance, open_faces, wall_faces
from ergosearch.physics.threads import ThreadChoice
from ergosearch.physics.upwind import gen_advance, lat_advance
from ergosearch.physics.weno import WenoLattice

__all__ = ["Transport", "CFL_LIMIT", "DIVERGENCE_TOLERANCE"]

WENO_COURANT = 0.8          # Courant number (sum of outflow) of a weno5 substep; its linear limit is about 1.4
MAX_SUBSTEPS = 100_000      # per control period: beyond it D or the flow is out of reach of the mesh
CFL_LIMIT = 0.99             # fraction of the proven stability bound that a substep may use
DIVERGENCE_TOLERANCE = 1e-9  # largest cell imbalance of the fluxes, relative to the largest face flux
NONORTH_TOLERANCE = 1e-6     # |Sf - c_f d| / |Sf| above which a mesh gets the non-orthogonal correction
NONORTH_BUDGET = 0.5         # share of the stability budget reserved for the limited correction
TINY = 1e-200                # m < TINY / (domain area) is set to 0
PARALLEL_MIN_CELLS = 20000   # smaller meshes run on one thread (a parallel region costs more than it saves)


def _substeps_needed(dt: float, rate: float) -> float:
    """Substeps a control period of dt s needs at the stability rate (1/s); ValueError past MAX_SUBSTEPS."""
    need = dt * rate / CFL_LIMIT
    if not need <= MAX_SUBSTEPS:
        raise ValueError(f"the transport's stability bound needs {need:.3g} substeps per control period of {dt:g} s "
                         f"(at most {MAX_SUBSTEPS:,}): the diffusion D or the flow speed (flow.scale, 0/U) is far "
                         "beyond what this mesh and control.dt resolve")
    return need


class Transport:
    """Transport of m on `mesh` by face fluxes `fluxes` (S, F) m^3/s at snapshot `times` (S,) s
    (or one steady flux (F,)), with diffusion `D` m^2/s and at least `substeps` substeps per control
    period (more where the stability bound needs them; None: 10 for scheme "linear", as the paper, and
    1 for "weno5"). `scheme`: "linear" (limited linear upwind + Heun, the scheme of OpenFOAM's
    linearUpwind, any polyMesh), "weno5" (`weno.WenoLattice`: fifth-order WENO-Z + SSP-RK3, lattices
    only) or "auto" (weno5 where the mesh is a lattice). `kernel`: "auto" (the lattice
    kernel where the mesh allows it), "generic" or "lattice". `threads`: numba threads to use
    (default `physics.threads.threads()`; one below PARALLEL_MIN_CELLS cells). With more than one,
    each period runs in numba's threads or in this one, whichever has been faster lately
    (`physics.threads.ThreadChoice`: on a busy machine threads wait on each other); the results are
    the same bit for bit either way.

    `step(m, t, dt)` advances m (C,) 1/m^2 from t to t + dt s and returns (m_new, outflow), the
    probability that left through the open sea meanwhile. All that does not change between steps
    (geometry, gradient and limiter stencils, fluxes per cell face, stability bounds) is set up here.
    """

    def __init__(self, mesh: FvMesh, fluxes: np.ndarray, times: np.ndarray | None = None, D: float = 0.0,
                 substeps: int | None = None, kernel: str = "auto", threads: int | None = None,
                 scheme: str = "linear", divergent: bool = False):
        # divergent: the fluxes may converge or diverge (a leeway in the wind piles objects up at a
        # coast); the schemes are in flux form, so the mass budget still closes
        self.divergent = bool(divergent)
        if not (np.isfinite(D) and D >= 0):
            raise ValueError(f"diffusion D must be finite and >= 0 m^2/s, got {D}")
        if substeps is not None and (int(substeps) != substeps or substeps < 1):
            raise ValueError(f"substeps must be an integer >= 1 (or None: the scheme's own), got {substeps}")
        if kernel not in ("auto", "generic", "lattice"):
            raise ValueError(f"kernel must be 'auto', 'generic' or 'lattice', got {kernel!r}")
        if scheme not in ("auto", "linear", "weno5"):
            raise ValueError(f"scheme must be 'auto', 'linear' or 'weno5', got {scheme!r}")
        fl = np.asarray(fluxes, dtype=float)
        fl = fl[None] if fl.ndim == 1 else fl
        t = np.zeros(1) if times is None else np.atleast_1d(np.asarray(times, dtype=float))
        self.mesh = mesh
        self.threads = threads
        self.choice = ThreadChoice(1 if mesh.n_cells < PARALLEL_MIN_CELLS and threads is None else threads)
        self.D = float(D)
        self.n_cells = mesh.n_cells
        self.thickness = mesh.thickness
        self.areas = mesh.cell_areas
        self._tiny = TINY / float(self.areas.sum())
        self._init_entries(mesh)
        lat = None if kernel == "generic" or self.nonorthogonal else _lattice(mesh, self)
        self._init_fluxes(fl, t, lat)
        if kernel == "lattice" and lat is None:
            raise ValueError("the mesh is not a lattice of equal axis-aligned square cells: use kernel='generic'")
        self.kernel = "lattice" if lat is not None else "generic"
        if scheme == "weno5" and lat is None:
            raise ValueError("the weno5 scheme needs a lattice of equal axis-aligned square cells: use scheme "
                             "'linear' (or 'auto')")
        self.scheme = "weno5" if scheme in ("weno5", "auto") and lat is not None else "linear"
        # at least this many substeps per control period: the paper's 10 for linear upwind; weno5 (third
        # order in time, little error per step) takes only what its Courant limit needs
        self.substeps = int(substeps) if substeps is not None else (10 if self.scheme == "linear" else 1)
        if self.scheme == "weno5":
            self._rates = self._rates_weno
        self._weno = None
        nc, ng = self.n_cells, self._n_ghost
        if self.scheme == "weno5":
            self._weno = WenoLattice(lat["cell"], lat["P"], lat["flags"], lat["flux"], lat["oq"], lat["oslot"],
                                     lat["osign"], self._inv_v, lat["dz"])
            self._lat = None
            self._drop_generic()
        elif lat is not None:
            for name in ("frow", "facecell", "sgn"):
                del lat[name]  # only needed to fill lat["flux"]
            self._lat = lat
            self._drop_generic()
            self._lat_m = np.zeros((2, lat["size"]))   # the field and the first Heun stage on the grid
            self._lat_g = np.zeros((2, lat["size"]))   # limited gradients
            self._lat_z = np.zeros(lat["size"], dtype=np.uint8)  # open faces taking inflow this stage (bits)
        else:
            self._m = np.zeros((2, nc + ng))         # the field and the first Heun stage, with ghosts
            self._phi = np.zeros(nc + ng)            # limiter factors (ghosts: 0)
            self._gu = np.zeros((2, nc + ng))        # unlimited gradients (ghosts: 0)
            self._fct = np.zeros((2, nc)) if self.nonorthogonal else np.zeros((2, 1))
            self._q = np.zeros(len(self._nb)) if self.nonorthogonal else np.zeros(1)
        self.last_substeps = 0

    # -- set-up ------------------------------------------------------------------------------
    def _drop_generic(self) -> None:
        """Let go of the generic kernel's arrays (a lattice kernel runs instead)."""
        for name in ("_flux", "_bflux", "_ga", "_r", "_ro", "_c", "_nb", "_sign", "_k", "_w", "_order",
                     "_entry_out", "_entry_cell", "_off"):
            setattr(self, name, None)

    def _init_entries(self, mesh: FvMesh) -> None:
        ni, nc = mesh.n_internal, mesh.n_cells
        empty = mesh.empty_mask()
        sf = mesh.face_areas
        side = np.flatnonzero(~empty)
        if not empty.any() or np.any(np.abs(sf[side, 2]) > 1e-9 * np.linalg.norm(sf[side], axis=1)):
            raise ValueError("the transport kernel is 2-D: the mesh must be one cell thick, its front and back "
                             "'empty' and its other faces parallel to z")
        xc = mesh.cell_centres[:, :2]
        xf = mesh.face_centres[:, :2]
        own, nei = mesh.owner[:ni], mesh.neighbour
        inv_v = 1.0 / mesh.cell_volumes
        s = sf[:ni, :2]
        d = xc[nei] - xc[own]
        dp = np.abs(np.einsum("ij,ij->i", s, xf[:ni] - xc[own]))
        dn = np.abs(np.einsum("ij,ij->i", s, xc[nei] - xf[:ni]))
        w = dn / (dp + dn)                                  # OpenFOAM's linear weight of the owner
        sd = np.einsum("ij,ij->i", s, d)
        if np.any(~(sd > 0)):
            raise ValueError("a face's two cell centres are not on its two sides (Sf.d <= 0): the mesh is inverted")
        c = np.einsum("ij,ij->i", s, s) / sd                # |Sf|^2 / (Sf.d), m
        k = s - c[:, None] * d                              # non-orthogonal part of Sf, m^2
        self.nonorthogonal = bool(np.any(np.linalg.norm(k, axis=1) > NONORTH_TOLERANCE * np.linalg.norm(s, axis=1)))
        of = open_faces(mesh)
        nb = len(of)
        bown = mesh.owner[of]
        sb = sf[of, :2]
        cb = np.einsum("ij,ij->i", sb, sb) / np.einsum("ij,ij->i", sb, xf[of] - xc[bown]) if nb else np.zeros(0)
        # entries: each internal face twice (owner side, neighbour side), each open face once; a
        # cell's entries in the order of the direction of their outward Sf (east, north, west, south)
        cell = np.concatenate([own, nei, bown])
        other = np.concatenate([nei, own, nc + np.arange(nb)])
        sout = np.concatenate([s, -s, sb])
        angle = np.mod(np.arctan2(sout[:, 1], sout[:, 0]), 2 * np.pi)
        order = np.lexsort((angle, cell))
        self._order = order
        self._entry_cell = cell[order]
        self._entry_out = sout[order]
        self._off = np.concatenate([[0], np.cumsum(np.bincount(cell, minlength=nc))]).astype(np.int64)
        self._nb = other[order].astype(np.int64)
        self._n_ghost = nb
        self._bown = bown.astype(np.int64)
        zero2 = np.zeros((nb, 2))
        # Gauss-linear gradient: g_C = sum over entries of Sf_out (1 - w_C) / V_C (m_other - m_C)
        ga = np.concatenate([s * ((1 - w) * inv_v[own])[:, None], -s * (w * inv_v[nei])[:, None],
                             sb * inv_v[bown][:, None]])
        self._ga = np.ascontiguousarray(ga[order].T)
        # face minus centre of this cell, and of the other cell (0 on open faces: outflow takes m_P)
        r = np.concatenate([xf[:ni] - xc[own], xf[:ni] - xc[nei], zero2])
        ro = np.concatenate([xf[:ni] - xc[nei], xf[:ni] - xc[own], zero2])
        for a in (r, ro):  # components at round-off level of the centroids (1e-9 of |r|) are 0
            a[np.abs(a) <= 1e-9 * np.linalg.norm(a, axis=1, keepdims=True)] = 0.0
        self._r = np.ascontiguousarray(r[order].T)
        self._ro = np.ascontiguousarray(ro[order].T)
        self._c = np.concatenate([c, c, cb])[order]
        self._csum = np.bincount(cell, np.concatenate([c, c, cb]), nc) * inv_v  # 1/m^2
        self._inv_v = inv_v
        self._cb = cb
        self._sign = np.concatenate([np.ones(ni), -np.ones(ni), np.ones(nb)])[order]  # +1: this cell owns the face
        if self.nonorthogonal:
            self._k = np.ascontiguousarray(np.concatenate([k, k, zero2])[order].T)  # owner-oriented; none on the boundary
            self._w = np.concatenate([w, w, np.zeros(nb)])[order]
        else:
            self._k = np.zeros((2, 1))
            self._w = np.zeros(1)

    def _init_fluxes(self, fl: np.ndarray, t: np.ndarray, lat: dict | None = None) -> None:
        mesh = self.mesh
        nf, ni, nc = mesh.n_faces, mesh.n_internal, mesh.n_cells
        if fl.ndim != 2 or fl.shape[1] != nf:
            raise ValueError(f"fluxes have shape {fl.shape}, expected (snapshots, {nf}) for the mesh's {nf} faces")
        if t.shape != (fl.shape[0],):
            raise ValueError(f"{len(t)} snapshot times for {fl.shape[0]} flux snapshots")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("snapshot times must be finite and strictly increasing")
        bad = ~np.isfinite(fl)
        if bad.any():
            s, f = np.argwhere(bad)[0]
            raise ValueError(f"fluxes contain NaN or inf ({int(bad.sum())} values; first: snapshot {s}, face {f})")
        closed = np.concatenate([wall_faces(mesh), np.flatnonzero(mesh.empty_mask())])
        for k, f in enumerate(fl):
            scale = float(np.abs(f).max(initial=0.0))
            if scale and np.abs(f[closed]).max(initial=0.0) > 1e-12 * scale:
                raise ValueError(f"flux snapshot {k} is not zero on the wall and empty faces")
            imb = imbalance(mesh, f)
            if imb > DIVERGENCE_TOLERANCE and not self.divergent:
                raise ValueError(f"flux snapshot {k} is not divergence-free (largest cell imbalance {imb:.2e} of the "
                                 "largest face flux): project it with ergosearch.flow.project")
        of = open_faces(mesh)
        self.times = t
        # outward flux of every entry (the neighbour side is the exact negative of the owner side),
        # a snapshot at a time (no whole-history temporaries: memory); the lattice kernel keeps them
        # on its grid instead
        if lat is None:
            self._flux = np.empty((len(fl), 2 * ni + len(of)))
        else:
            lat["flux"] = np.zeros((len(fl), 2, lat["size"]))
        self._bflux = np.ascontiguousarray(fl[:, of])
        # stability: 2 outflux + D sum(c) <= budget V / h in every cell; between two snapshots the
        # outflux is at most the larger of the two (it is convex in the interpolation weight)
        outs = []
        for k, f in enumerate(fl):
            e = np.concatenate([f[:ni], -f[:ni], f[of]])[self._order]
            if lat is None:
                self._flux[k] = e
            else:
                lat["flux"][k, lat["frow"], lat["facecell"]] = e * lat["sgn"]
            outs.append(np.bincount(self._entry_cell, np.maximum(e, 0.0), nc))
        budget = 1.0 - (NONORTH_BUDGET if self.nonorthogonal else 0.0)
        diff = self.D * self._csum
        # a period's own D above the built one (`step(..., D=)`) adds at most csum_max D to the rates
        self._csum_max, self._budget = float(self._csum.max(initial=0.0)), budget
        pairs = [(k, k + 1) for k in range(len(outs) - 1)] or [(0, 0)]
        self._rates = np.array([float(np.max(2 * np.maximum(outs[a], outs[b]) * self._inv_v + diff)) / budget
                                for a, b in pairs])
        # weno5 with SSP-RK3: Courant number sum(outflux) h / V (+ the diffusion number) up to WENO_COURANT
        self._rates_weno = np.array([float(np.max(np.maximum(outs[a], outs[b]) * self._inv_v + diff)) / WENO_COURANT
                                     for a, b in pairs])

    # -- stepping ----------------------------------------------------------------------------
    def _interval(self, t: float) -> int:
        if len(self._rates) == 1:
            return 0
        return int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self._rates) - 1))

    def max_stable_dt(self, t0: float, t1: float, D: float | None = None) -> float:
        """The longest substep (s) that the stability bound allows for the fluxes over [t0, t1] s
        (with diffusion D m^2/s; None: the D this transport was built with)."""
        rate = float(self._rates[self._interval(t0): self._interval(t1) + 1].max())
        if D is not None and D > self.D:
            rate += (D - self.D) * self._csum_max / (WENO_COURANT if self.scheme == "weno5" else self._budget)
        return math.inf if rate == 0 else 1.0 / rate

    def n_substeps(self, t: float, dt: float, D: float | None = None) -> int:
        """Substeps for the control period [t, t + dt]: `substeps`, or more where stability needs them."""
        rate = 1.0 / self.max_stable_dt(t, t + dt, D)
        return max(self.substeps, math.ceil(_substeps_needed(dt, rate)) if rate > 0 else 1)

    def check_period(self, dt: float) -> None:
        """Raise ValueError if a control period of dt s would need more than MAX_SUBSTEPS substeps
        anywhere in the flow's time span (checked before a run writes anything)."""
        _substeps_needed(dt, float(self._rates.max(initial=0.0)))

    def step(self, m: np.ndarray, t: float, dt: float, D: float | None = None) -> tuple[np.ndarray, float]:
        """Advance m (C,) 1/m^2 from t to t + dt (s), with diffusion D m^2/s over this period (None:
        the D this transport was built with). Returns (m_new, probability that flowed out)."""
        m = checked_field(m, self.n_cells, "m")
        if not (np.isfinite(t) and np.isfinite(dt) and dt >= 0):
            raise ValueError(f"time {t} s and control period {dt} s must be finite, with dt >= 0")
        if D is not None and not (np.isfinite(D) and D >= 0):
            raise ValueError(f"diffusion D must be finite and >= 0 m^2/s, got {D}")
        if dt == 0:
            self.last_substeps = 0
            return m.copy(), 0.0
        n = self.n_substeps(t, dt, D)
        self.last_substeps = n
        with self.choice.timed(n):
            return self._advance(m, t, dt / n, n, self.D if D is None else float(D))

    @property
    def splits(self) -> bool:
        """Whether `diffuse` can take the diffusion apart from the advection (the weno5 lattice)."""
        return self._weno is not None

    def diffuse(self, m: np.ndarray, t: float, dt: float, D: float) -> tuple[np.ndarray, float]:
        """The diffusion alone over [t, t + dt] s with D m^2/s (weno5 lattices: `splits`), in explicit
        Euler substeps within the positivity bound dt D sum(c) / V <= CFL_LIMIT; returns (m_new, the
        probability that diffused out through the open sea where the flow enters)."""
        if not self.splits:
            raise ValueError("the diffusion alone needs the weno5 lattice kernel")
        if not (np.isfinite(D) and D >= 0):
            raise ValueError(f"diffusion D must be finite and >= 0 m^2/s, got {D}")
        if D == 0 or dt <= 0:
            return np.asarray(m, dtype=float).copy(), 0.0
        n = max(1, math.ceil(_substeps_needed(dt, D * self._csum_max)))
        with self.choice.timed(n):  # the same thread rule as the advection (and its measure of the time)
            mm, out = self._weno.diffuse(np.asarray(m, dtype=float), float(t), dt / n, n, self.times, float(D),
                                         self._tiny)
        return mm, out / self.thickness

    def _advance(self, m: np.ndarray, t: float, h: float, n: int, D: float) -> tuple[np.ndarray, float]:
        if self._weno is not None:
            mm, outflow = self._weno.advance(m, float(t), h, n, self.times, D, self._tiny)
            return mm, outflow / self.thickness
        if self.kernel == "lattice":
            L = self._lat
            mm = self._lat_m
            mm[0, L["cell"]] = m
            outflow = lat_advance(mm, self._lat_g, self._lat_z, float(t), h, n, self.times, L["flux"], L["flags"], L["P"],
                                  L["h"], L["dz"], L["inv_v"], L["oq"], L["obit"], L["oslot"], L["osign"], D,
                                  self._tiny)
            return mm[0, L["cell"]], outflow / self.thickness
        nc = self.n_cells
        mm = self._m
        mm[0, :nc] = m
        outflow = gen_advance(mm, self._phi, self._gu, float(t), h, n, self.times, self._flux, self._bflux, D,
                              self._tiny, self._off, self._nb, self._bown, self._ga, self._r, self._ro, self._c, self._cb,
                              self._inv_v, self.nonorthogonal, self._sign, self._w, self._k, self._fct, self._q,
                              NONORTH_BUDGET)
        return mm[0, :nc].copy(), outflow / self.thickness

    def mass(self, m: np.ndarray) -> float:
        """The integral of m over the domain, sum(m A)."""
        return float(np.dot(m, self.areas))

    def sense(self, m: np.ndarray, gamma: np.ndarray, dt: float) -> tuple[np.ndarray, float]:
        """`sense` with this mesh's cell areas."""
        return sense(m, gamma, dt, self.areas)

    def nbytes(self) -> int:
        """Memory held by the kernel's own arrays, bytes."""
        arrays = [v for v in vars(self).values() if isinstance(v, np.ndarray)]
        if self._weno is not None:
            return sum(a.nbytes for a in arrays) + self._weno.nbytes()
        if self.kernel == "lattice":
            arrays += [v for v in self._lat.values() if isinstance(v, np.ndarray)]
        return sum(a.nbytes for a in arrays)


def _lattice(mesh: FvMesh, tr: Transport) -> dict | None:
    """The padded-grid description of a mesh of equal axis-aligned square cells, or None.

    Cell (i, j) of the mesh's box sits at q = (j + 1) P + (i + 1) of a grid with a ring of empty
    cells (P = nx + 2). One byte per cell tells its faces: bits 0-3 internal east, west, north,
    south; bits 4-7 open. A face's flux is kept at its west or south cell."""
    nc = mesh.n_cells
    vol = mesh.cell_volumes
    # equal cells up to the round-off of their geometry (which grows with |x| / h: 2e-12 for 10 m cells
    # in UTM); the kernel divides by each cell's own volume, so conservation stays exact
    if np.ptp(vol) > 1e-9 * vol.max():
        return None
    dz = mesh.thickness
    h = math.sqrt(float(vol[0]) / dz)
    out = tr._entry_out
    mag = np.linalg.norm(out, axis=1)
    direction = np.full(len(out), -1)
    for code, (ax, sgn) in enumerate(((0, 1), (0, -1), (1, 1), (1, -1))):  # east, west, north, south
        direction[(sgn * out[:, ax] > 0) & (out[:, 1 - ax] == 0)] = code
    if np.any(direction < 0) or np.any(np.abs(mag - h * dz) > 1e-9 * mag):
        return None
    xc = mesh.cell_centres[:, :2]
    ij = (xc - (xc.min(axis=0) - h / 2)) / h - 0.5
    iij = np.rint(ij).astype(np.int64)
    if np.abs(ij - iij).max() > 1e-6:
        return None
    nx, ny = int(iij[:, 0].max()) + 1, int(iij[:, 1].max()) + 1
    P = nx + 2
    q = (iij[:, 1] + 1) * P + iij[:, 0] + 1
    if len(np.unique(q)) != nc:
        return None
    ec = tr._entry_cell
    qc = q[ec]
    qe = qc + np.array([1, -1, P, -P])[direction]
    ghost = tr._nb >= nc
    if np.any(q[tr._nb[~ghost]] != qe[~ghost]) or np.bincount(ec * 4 + direction, minlength=4 * nc).max() > 1:
        return None
    size = (ny + 2) * P
    flags = np.zeros(size, dtype=np.uint8)
    np.bitwise_or.at(flags, qc, np.where(ghost, 16, 1).astype(np.uint8) << direction.astype(np.uint8))
    facecell = np.where(direction % 2 == 0, qc, qe)      # east / north faces: this cell; west / south: the other
    frow = direction // 2                                # 0: east-west faces, 1: north-south faces
    slot = frow * size + facecell
    if len(np.unique(slot[ghost])) != ghost.sum() or np.isin(slot[ghost], slot[~ghost]).any():
        return None                                      # two faces in one place (a baffle)
    sgn = np.where(direction % 2 == 0, 1.0, -1.0)
    gent = np.flatnonzero(ghost)
    gent = gent[np.argsort(tr._nb[gent])]                # in open-face order
    # "flux" (snapshots, 2, size) is filled by _init_fluxes from the entries' fluxes: frow/facecell/sgn
    return {"size": size, "P": P, "cell": q, "flags": flags, "frow": frow, "facecell": facecell, "sgn": sgn,
            "h": h, "dz": dz, "inv_v": _on_grid(q, 1.0 / vol, size), "oq": qc[gent],
            "obit": (1 << direction[gent]).astype(np.uint8),
            "oslot": np.stack([frow[gent], facecell[gent]]).astype(np.int64), "osign": sgn[gent]}


def _on_grid(q: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """Cell values placed on the padded grid (0 elsewhere)."""
    out = np.zeros(size)
    out[q] = values
    return out
