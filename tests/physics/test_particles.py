"""The particles scheme (ergosearch/particles.py): exact transport along the flow, the mass budget,
diffusion by random walk, the same paths as the targets."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from test_transport import gaussian_averages, open_square, stream_flux

from ergosearch.domain.geometry import Domain
from ergosearch.mesh.fvmesh import structured_mesh
from ergosearch.physics.flow import uniform_flux
from ergosearch.physics.particles import ParticleField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.transport import Transport
from ergosearch.search.targets import Targets


def boxes(mesh, m, n=20):
    xy = mesh.cell_centres[:, :2]
    b = np.linspace(0, 1, n + 1)
    return np.histogram2d(xy[:, 0], xy[:, 1], bins=[b, b], weights=m * mesh.cell_areas)[0]


def mesh_h(mesh) -> float:
    return float(np.sqrt(mesh.cell_areas[0]))


def test_seeding_reproduces_m0_exactly():
    mesh = open_square(1.0, 0.02)
    m0 = gaussian_averages(mesh, (0.4, 0.6), 0.05**2)
    p = ParticleField(mesh, FlowSampler(mesh, uniform_flux(mesh, (0.0, 0.0)), [0.0]), per_cell=9)
    p.start(m0)
    assert len(p.w) == 9 * np.count_nonzero(m0 > 0)
    np.testing.assert_allclose(p.field(), m0, rtol=1e-12, atol=0)
    assert p.mass() == pytest.approx(float(m0 @ mesh.cell_areas), rel=1e-14)
    with pytest.raises(ValueError, match="square number"):
        ParticleField(mesh, p.sampler, per_cell=5)


def test_a_gaussian_round_a_sheared_vortex_stays_on_its_streamlines():
    # differential rotation (a Lamb-Oseen-like vortex): the grid schemes smear m across the streamlines,
    # the particles keep each streamline's probability: radial distribution after 60 s (3 turns at the blob, 8 at the core)
    # against exact
    mesh = open_square(1.0, 0.01)
    a, W = 0.15, 0.8
    from scipy.special import expi

    def psi(x, y):
        s = ((x - 0.5) ** 2 + (y - 0.5) ** 2 + 1e-300) / a**2
        return -W * a**2 * 0.5 * (math.log(s) - float(expi(-s)))

    flux = stream_flux(mesh, psi)
    m0 = gaussian_averages(mesh, (0.5, 0.72), 0.05**2)
    r = np.hypot(*(mesh.cell_centres[:, :2] - 0.5).T)
    bins = np.linspace(0, 0.45, 11)  # 4.5 cells wide: the cells' own radial spread is small against it

    def radial(m):
        return np.histogram(r, bins, weights=m * mesh.cell_areas)[0]

    # exact: the radius of every point is kept; the reference is m0's own radial distribution, sampled
    # finely (16 particles per cell) at t = 0
    p = ParticleField(mesh, FlowSampler(mesh, flux, [0.0]), per_cell=16)
    p.start(m0)
    exact = radial(p.field())
    err = {}
    for scheme in ("particles", "weno5", "linear"):
        if scheme == "particles":
            q = ParticleField(mesh, FlowSampler(mesh, flux, [0.0]), per_cell=16)
            q.start(m0)
            for k in range(300):
                q.advance(0.2 * k, 0.2, None)
            m = q.field()
            r0 = np.hypot(*(p.xy - 0.5).T)
            r1 = np.hypot(*(q.xy - 0.5).T)
            drift = float(np.average(np.abs(r1 - r0), weights=q.w))  # each particle's own streamline
        else:
            tr = Transport(mesh, flux, None, 0.0, scheme=scheme)
            m = m0.copy()
            for k in range(300):
                m, _ = tr.step(m, 0.2 * k, 0.2)
        err[scheme] = 0.5 * np.abs(radial(m) - exact).sum()
    assert drift < 0.05 * mesh_h(mesh), drift  # the particles stay on their streamlines
    assert err["particles"] < 0.5 * err["weno5"] and err["weno5"] < 0.6 * err["linear"], err


def test_particles_follow_the_targets_paths():
    mesh = open_square(1.0, 0.02)
    flux = stream_flux(mesh, lambda x, y: -0.05 * ((x - 0.5) ** 2 + (y - 0.5) ** 2))
    sampler = FlowSampler(mesh, flux, [0.0])
    p = ParticleField(mesh, sampler, per_cell=1)
    m0 = np.zeros(mesh.n_cells)
    for pt in ((0.3, 0.5), (0.62, 0.71)):  # inside the box for the whole turn
        m0[np.argmin(np.hypot(*(mesh.cell_centres[:, :2] - pt).T))] = 1.0
    p.start(m0)
    box = shapely.box(0, 0, 1, 1)
    tg = Targets.at(p.xy.copy(), box, outer=box)
    for k in range(100):
        p.advance(0.3 * k, 0.3, None)
        tg.advect(sampler, 0.3 * k, 0.3, np.random.default_rng(0))
    np.testing.assert_allclose(p.xy, tg.xy, rtol=0, atol=1e-12)


def test_the_budget_is_exact_with_the_open_sea_and_diffusion():
    mesh = open_square(1.0, 0.02)
    sampler = FlowSampler(mesh, uniform_flux(mesh, (0.01, 0.004)), [0.0])
    p = ParticleField(mesh, sampler, D=2e-5, per_cell=4, open_sea=True)
    p.start(gaussian_averages(mesh, (0.7, 0.5), 0.08**2))
    rng = np.random.default_rng(3)
    initial = p.mass()
    detected = outflow = 0.0
    p.sensor = {"kind": "gaussian", "mu": 0.5, "sigma": 0.03, "radius": 0.1, "speed": 0.1}  # crossing 2 s
    for k in range(200):
        detected += p.sense([0.6], [0.5], [0.0], [0.5], [0.01], 0.5)
        outflow += p.advance(0.5 * k, 0.5, rng)
        assert detected + outflow + p.mass() == pytest.approx(initial, rel=0, abs=1e-14)
    assert outflow > 0.05 and detected > 0.01
    assert p.field() @ mesh.cell_areas == pytest.approx(p.mass(), rel=1e-12)


def test_random_walk_spreads_as_diffusion_and_stays_in_a_closed_box():
    h, D, T = 0.01, 1e-4, 50.0
    box = shapely.box(0, 0, 1, 1)
    dom = Domain(water=box, outer=box, outer_patch="walls", outer_is_wall=True, solids=(), crs=None)
    mesh = structured_mesh(dom, h)
    p = ParticleField(mesh, FlowSampler(mesh, np.zeros(mesh.n_faces), [0.0]), D=D, per_cell=4)
    m0 = np.zeros(mesh.n_cells)
    m0[np.argmin(np.hypot(*(mesh.cell_centres[:, :2] - 0.5).T))] = 1.0 / h**2
    rng = np.random.default_rng(1)
    many = ParticleField(mesh, p.sampler, D=D, per_cell=2500)
    many.start(m0)
    start = many.xy.copy()
    for k in range(100):
        many.advance(0.5 * k, 0.5, rng)
    msd = ((many.xy - start) ** 2).sum(axis=1).mean() / 2
    assert msd == pytest.approx(2 * D * T, rel=0.05)
    assert np.all(many.alive) and many.mass() == pytest.approx(1.0, rel=1e-12)
    # a walk next to a wall: nobody crosses it
    wall = ParticleField(mesh, p.sampler, D=1e-3, per_cell=100)
    m1 = np.zeros(mesh.n_cells)
    m1[0] = 1.0 / h**2
    wall.start(m1)
    for k in range(20):
        wall.advance(0.5 * k, 0.5, rng)
    assert wall.xy.min() >= 0.0 and np.all(wall.alive)
