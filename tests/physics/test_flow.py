import numpy as np
import pytest

from ergosearch.domain.geometry import rectangle_domain
from ergosearch.mesh.fvmesh import FvMesh, structured_mesh
from ergosearch.physics.flow import (
    cell_velocity,
    divergence,
    imbalance,
    interpolate_to_faces,
    open_faces,
    project,
    uniform_flux,
    wall_faces,
)


@pytest.fixture(scope="module")
def cavity() -> FvMesh:
    dom = rectangle_domain(1.0, 1.0, [[(0.7, 0.2), (0.8, 0.2), (0.8, 0.6), (0.7, 0.6)]])
    return structured_mesh(dom, 0.01)


def swirl(mesh):
    x, y = mesh.cell_centres[:, 0], mesh.cell_centres[:, 1]
    u = np.zeros((mesh.n_cells, 3))
    u[:, 0] = np.sin(np.pi * x) * np.cos(np.pi * y) + 0.3
    u[:, 1] = -np.cos(np.pi * x) * np.sin(np.pi * y) + 0.2 * x
    return u


def test_projection_is_divergence_free_to_round_off(cavity):
    f0 = interpolate_to_faces(cavity, swirl(cavity))
    assert imbalance(cavity, f0) > 1e-2
    f, rep = project(cavity, f0)
    assert rep.after <= 1e-12 and rep.after == imbalance(cavity, f)
    assert rep.before == pytest.approx(imbalance(cavity, f0))
    assert np.all(f[wall_faces(cavity)] == 0) and np.all(f[cavity.empty_mask()] == 0)


def test_projection_is_idempotent_and_minimal(cavity):
    f, _ = project(cavity, interpolate_to_faces(cavity, swirl(cavity)))
    g, rep = project(cavity, f)
    assert np.abs(g - f).max() <= 1e-12 * np.abs(f).max()
    # an already divergence-free flux (interior of a uniform flow away from walls) is kept
    assert rep.before <= 1e-12


def test_uniform_flow_is_reconstructed_exactly_on_a_sheared_mesh(cavity):
    a = np.array([[1.2, 0.5, 0.0], [0.1, 0.8, 0.0], [0.0, 0.0, 1.0]])
    m = FvMesh(cavity.points @ a.T, cavity.face_offsets, cavity.face_points, cavity.owner, cavity.neighbour,
               cavity.patches)
    v = np.tile([0.3, -0.7, 0.0], (m.n_cells, 1))
    flux = m.face_areas @ v[0]
    np.testing.assert_allclose(cell_velocity(m, flux), v, atol=1e-13)
    np.testing.assert_allclose(interpolate_to_faces(m, v)[: m.n_internal], flux[: m.n_internal], atol=1e-15)


def open_box(h=0.05):
    # a channel with an island: water box with open edges, a square island in the middle
    import shapely

    from ergosearch.domain.geometry import Domain
    box = shapely.box(0, 0, 2, 1)
    island = shapely.box(0.8, 0.3, 1.2, 0.7)
    dom = Domain(water=box.difference(island), outer=box, outer_patch="openSea", outer_is_wall=False,
                 solids=(("coast", shapely.MultiPolygon([island])),), crs=None)
    return structured_mesh(dom, h)


@pytest.mark.parametrize("open_bc", ["flux", "potential"])
def test_open_sea_flow_past_an_island(open_bc):
    m = open_box()
    f, rep = project(m, uniform_flux(m, (1.0, 0.0)), open_bc=open_bc)
    assert rep.after <= 1e-12
    of = open_faces(m)
    inflow = -f[of][f[of] < 0].sum()
    outflow = f[of][f[of] > 0].sum()
    assert inflow == pytest.approx(outflow, rel=1e-12)
    # "flux" keeps the far-field inflow exactly; "potential" lets some water in and out at the sides
    assert inflow == pytest.approx(1.0 * 1.0 * m.thickness, rel=1e-12 if open_bc == "flux" else 0.25)
    assert np.all(f[wall_faces(m)] == 0)
    u = cell_velocity(m, f)
    # the flow goes around the island: faster beside it than far upstream
    x, y = m.cell_centres[:, 0], m.cell_centres[:, 1]
    beside = (np.abs(x - 1.0) < 0.05) & (y > 0.7) & (y < 0.8)
    upstream = (x < 0.1)
    assert u[beside, 0].mean() > 1.1 * u[upstream, 0].mean()
    if open_bc == "flux":
        np.testing.assert_allclose(f[of], uniform_flux(m, (1.0, 0.0))[of], atol=1e-12)


def test_divergence_sums_to_boundary_flux(cavity):
    f = interpolate_to_faces(cavity, swirl(cavity))
    assert divergence(cavity, f).sum() == pytest.approx(f[cavity.n_internal:].sum(), abs=1e-15)
