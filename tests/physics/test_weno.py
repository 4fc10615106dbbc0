"""The weno5 scheme (ergosearch/weno.py) through `Transport(scheme="weno5")`: accuracy against exact
solutions (and against the linear scheme on the same mesh), positivity, conservation with walls,
obstacles, thin land and the open sea."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from test_transport import gaussian_averages, moving_sensor, open_square, rel_l1, rotation, stream_flux, zalesak  # noqa: F401

from ergosearch.case.folder import Case
from ergosearch.domain.geometry import Domain
from ergosearch.mesh.fvmesh import structured_mesh
from ergosearch.physics.budget import MassBudget
from ergosearch.physics.flow import uniform_flux
from ergosearch.physics.transport import Transport


def rotated_gaussian(mesh, omega: float, t: float, centre, s0: float) -> np.ndarray:
    """Cell values of a Gaussian (sigma s0) turned by omega t about (0.5, 0.5)."""
    x, y = mesh.cell_centres[:, 0] - 0.5, mesh.cell_centres[:, 1] - 0.5
    c, s = math.cos(-omega * t), math.sin(-omega * t)
    xr, yr = 0.5 + c * x - s * y, 0.5 + s * x + c * y
    return np.exp(-((xr - centre[0]) ** 2 + (yr - centre[1]) ** 2) / (2 * s0**2)) / (2 * np.pi * s0**2)


def test_a_gaussian_keeps_its_shape_round_a_vortex_where_linear_upwind_smears_it():
    # solid-body rotation, five turns at 0.8 s per cell of travel: the vortex of the cavity at small lambda
    mesh = open_square(1.0, 0.01)
    period = 40.0
    omega = 2 * np.pi / period
    flux = stream_flux(mesh, lambda x, y: -0.5 * omega * ((x - 0.5) ** 2 + (y - 0.5) ** 2))
    centre, s0 = (0.5, 0.75), 0.06
    m0 = rotated_gaussian(mesh, omega, 0.0, centre, s0)
    exact = rotated_gaussian(mesh, omega, 5 * period, centre, s0)
    err = {}
    for scheme in ("weno5", "linear"):
        tr = Transport(mesh, flux, None, 0.0, scheme=scheme)
        m = m0.copy()
        for k in range(round(5 * period / 0.5)):
            m, _ = tr.step(m, 0.5 * k, 0.5)
        err[scheme] = rel_l1(m, exact, mesh.cell_areas)
        assert m.min() >= 0.0
    assert err["weno5"] < 0.02, err
    assert err["linear"] > 10 * err["weno5"], err


def test_weno5_converges_at_high_order_in_uniform_flow():
    errs = []
    for n in (32, 64, 128):
        mesh = open_square(1.0, 1.0 / n)
        tr = Transport(mesh, uniform_flux(mesh, (0.02, 0.01)), None, 0.0, scheme="weno5")
        m = gaussian_averages(mesh, (0.3, 0.35), 0.06**2)
        dt = 6.4 / n  # Courant number 0.19 at every h: one substep per period
        for k in range(50 * n // 32):
            m, _ = tr.step(m, dt * k, dt)
            assert tr.last_substeps == 1
        errs.append(rel_l1(m, gaussian_averages(mesh, (0.5, 0.45), 0.06**2), mesh.cell_areas))
    order = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert min(order) >= 2.9, (errs, order)  # RK3 in time: at least third order
    assert errs[-1] < 1e-3


def test_a_discontinuous_field_stays_positive_and_bounded(request):
    mesh, flux, period = request.getfixturevalue("rotation")  # the module fixture imported from test_transport
    tr = Transport(mesh, flux, None, 0.0, scheme="weno5")
    m0 = zalesak(mesh)
    m, gone = m0.copy(), 0.0
    for k in range(50):
        m, out = tr.step(m, 2.0 * k, 2.0)  # one turn
        gone += out
    assert m.min() >= 0.0
    # essentially non-oscillatory, not bounded: the slotted disc overshoots by some 5 % (linear: exactly 1)
    assert m.max() <= 1.1
    assert tr.mass(m) + gone == pytest.approx(tr.mass(m0), rel=1e-12)  # the box's corners are open sea


def test_mass_budget_closes_on_the_cavity_with_sensing(cavity_case):
    c = Case(cavity_case)
    tr = Transport(c.mesh, c.fluxes()[0] * 50, None, 1e-6, scheme="weno5")
    assert tr.scheme == "weno5"
    m = c.m0.copy()
    budget = MassBudget(tr.mass(m))
    for k in range(100):
        gamma = moving_sensor(c.mesh, 0.2 * k, (0.2, 0.8), (0.003, -0.001), 0.015, 0.8)
        m, det = tr.sense(m, gamma, 0.2)
        m, out = tr.step(m, 0.2 * k, 0.2)
        budget.add(det, out, tr.mass(m))
        assert budget.error < 1e-12 and m.min() >= 0.0
    assert budget.outflow == 0.0 and budget.detected > 1e-3


def test_mass_budget_closes_on_unije_with_open_sea_and_transient_flow(unije_case):
    c = Case(unije_case)
    flux, times = c.fluxes()[0], c.velocity().times
    tr = Transport(c.mesh, flux, times, c.D, scheme="auto")
    assert tr.scheme == "weno5"
    m = np.full(c.mesh.n_cells, 1.0 / c.mesh.cell_areas.sum())
    budget = MassBudget(tr.mass(m))
    t0 = times[1] - 50 * 30.0
    for k in range(100):
        m, out = tr.step(m, t0 + 30.0 * k, 30.0)
        budget.add(0.0, out, tr.mass(m))
        assert budget.error < 1e-12 and m.min() >= 0.0
    assert budget.outflow > 0.01


def test_a_uniform_field_stays_uniform_in_the_cavity_with_its_obstacle(cavity_case):
    c = Case(cavity_case)
    tr = Transport(c.mesh, c.fluxes()[0] * 200, None, 1e-6, scheme="weno5")
    m = np.full(c.mesh.n_cells, 1.0)
    for k in range(5):
        m, out = tr.step(m, 0.2 * k, 0.2)
    assert np.abs(m - 1.0).max() < 1e-12 and out == 0.0


def test_nothing_crosses_a_land_strip_one_cell_wide():
    # two basins joined only at the top, split by a wall of land one cell wide; a still basin
    # (no flow, no diffusion) next to land must not see the other's m through the stencils
    h = 0.02
    water = shapely.box(0, 0, 1, 1).difference(shapely.box(0.5, 0.0, 0.5 + h, 0.8))
    dom = Domain(water=water, outer=shapely.box(0, 0, 1, 1), outer_patch="walls", outer_is_wall=True, solids=(),
                 crs=None)
    mesh = structured_mesh(dom, h)
    x, y = mesh.cell_centres[:, 0], mesh.cell_centres[:, 1]
    left = x < 0.5
    # a flow down the left basin, closed in it (a stream function vanishing on its walls)
    flux = stream_flux(mesh, lambda X, Y: 0.01 * np.sin(np.pi * np.clip(X / 0.5, 0, 1)) ** 2
                       * np.sin(np.pi * np.clip(Y / 0.8, 0, 1)) ** 2)
    tr = Transport(mesh, flux, None, 0.0, scheme="weno5")
    m = np.where(left, 1.0 + np.sin(7 * y) ** 2, 0.0)
    for k in range(20):
        m, _ = tr.step(m, 0.5 * k, 0.5)
    assert np.all(m[~left] == 0.0)
    assert tr.mass(m) == pytest.approx(tr.mass(np.where(left, 1.0 + np.sin(7 * y) ** 2, 0.0)), rel=1e-13)


def test_weno5_needs_a_lattice():
    mesh = open_square(1.0, 0.1)
    with pytest.raises(ValueError, match="scheme must be"):
        Transport(mesh, uniform_flux(mesh, (0.01, 0.0)), scheme="weno")
    tr = Transport(mesh, uniform_flux(mesh, (0.01, 0.0)), scheme="auto", kernel="generic")
    assert tr.scheme == "linear"  # auto falls back to linear upwind off the lattice
    with pytest.raises(ValueError, match="lattice"):
        Transport(mesh, uniform_flux(mesh, (0.01, 0.0)), scheme="weno5", kernel="generic")
