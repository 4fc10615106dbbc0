"""The templates' currents, on the full-size template cases."""

import numpy as np
import pytest

from ergosearch.case.folder import Case
from ergosearch.physics.flow import cell_velocity, mean_speed, open_faces, wall_faces


def test_cavity_flow_is_a_divergence_free_lid_driven_vortex_at_the_paper_speed(cavity_case):
    c = Case(cavity_case)
    flux, rep = c.fluxes()
    assert flux.shape == (1, c.mesh.n_faces)
    assert rep.after <= 1e-12
    u = cell_velocity(c.mesh, flux[0])
    assert mean_speed(c.mesh, u) == pytest.approx(3e-4, rel=1e-9)  # lambda = 0.015 / 3e-4 = 50
    assert np.all(flux[0][wall_faces(c.mesh)] == 0)
    x, y = c.mesh.cell_centres[:, 0], c.mesh.cell_centres[:, 1]
    # dragged by the lid to +x at the top, back to -x below the vortex centre
    assert u[y > 0.97, 0].mean() > 3 * 3e-4 and u[(y > 0.4) & (y < 0.6) & (x < 0.6), 0].mean() < 0
    # no slip: the cells next to the bottom wall move much slower than the mean
    assert np.abs(u[y < 0.004]).max() < 0.5 * 3e-4


def test_unije_current_is_transient_turning_and_bounded(unije_case):
    c = Case(unije_case)
    vel = c.velocity()
    assert len(vel.times) == 13 and vel.times[-1] == 21600.0
    speed = np.linalg.norm(vel.velocity[..., :2], axis=2)
    assert speed.max() <= 0.4 + 1e-12 and speed.min() >= 0
    a = c.mesh.cell_areas
    means = speed @ a / a.sum()
    assert np.all((means > 0.08) & (means < 0.3))
    # the mean direction turns by more than 90 degrees over the 6 h
    mean_dir = [np.degrees(np.arctan2(*(v[:, :2] * a[:, None]).sum(0))) for v in vel.velocity[[0, -1]]]
    turn = (mean_dir[1] - mean_dir[0]) % 360
    assert 90 < turn < 270
    flux, rep = c.fluxes()
    assert flux.shape == (13, c.mesh.n_faces) and rep.after <= 1e-12
    of = open_faces(c.mesh)
    for f in flux:
        inflow, outflow = -f[of][f[of] < 0].sum(), f[of][f[of] > 0].sum()
        assert inflow > 0 and inflow == pytest.approx(outflow, rel=1e-10)
        assert np.all(f[wall_faces(c.mesh)] == 0)  # tangent to the coast
