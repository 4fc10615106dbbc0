"""The templates' currents, on the full-size template cases."""

import numpy as np
import pytest

from ergosearch.case.folder import Case
from ergosearch.physics.flow import cell_velocity, mean_speed, open_faces, wall_faces


def test_cavity_flow_is_a_divergence_free_lid_driven_vortex_at_the_paper_speed(cavity_case):
    """The template's flow, the paper's (simpleFoam k-omega SST, shipped): scaled to 3e-4 m/s,
    divergence-free, dragged by the lid, turning back below the vortex centre, no slip at the walls."""
    c = Case(cavity_case)
    assert c.settings["flow"]["kind"] == "simplefoam"
    flux, rep = c.fluxes()
    assert flux.shape == (1, c.mesh.n_faces)
    assert rep.after <= 1e-12
    u = cell_velocity(c.mesh, flux[0])
    assert mean_speed(c.mesh, u) == pytest.approx(3e-4, rel=1e-9)  # lambda = 0.015 / 3e-4 = 50
    assert np.all(flux[0][wall_faces(c.mesh)] == 0)
    x, y = c.mesh.cell_centres[:, 0], c.mesh.cell_centres[:, 1]
    # dragged by the lid to +x at the top, back to -x below the vortex centre
    assert u[y > 0.97, 0].mean() > 2 * 3e-4 and u[(y > 0.4) & (y < 0.6) & (x < 0.6), 0].mean() < 0
    # the turbulent flow runs round the walls as a jet; no slip: the wall cells move slower than the jet
    speed = np.linalg.norm(u[:, :2], axis=1)
    assert speed[y < 0.004].max() < 0.5 * speed[(y > 0.004) & (y < 0.02)].max()


def test_stokes_cavity_flow_concentrates_under_the_lid(tmp_path):
    """flow.kind cavity: the lid-driven Stokes flow (scikit-fem Taylor-Hood), its speed under the lid."""
    from ergosearch.case.builder import build_case

    c = Case(build_case("cavity", tmp_path / "stokes", ["flow.kind=cavity", "mesh.fvm_cell_size=0.01",
                                                        "mesh.fem_size=0.02"]).path)
    flux, rep = c.fluxes()
    assert rep.after <= 1e-12
    u = cell_velocity(c.mesh, flux[0])
    assert mean_speed(c.mesh, u) == pytest.approx(3e-4, rel=1e-9)
    x, y = c.mesh.cell_centres[:, 0], c.mesh.cell_centres[:, 1]
    assert u[y > 0.97, 0].mean() > 3 * 3e-4 and u[(y > 0.4) & (y < 0.6) & (x < 0.6), 0].mean() < 0
    # no slip: the cells next to the bottom wall move much slower than the mean
    assert np.abs(u[y < 0.01]).max() < 0.5 * 3e-4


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


def test_the_shipped_simplefoam_flow_is_put_on_any_cavity_mesh(tmp_path):
    """The paper's cavity flow (simpleFoam k-omega SST, shipped): on the template's own mesh it is the
    field itself, scaled; on a coarser mesh (--set mesh.fvm_cell_size) the same flow, interpolated;
    both scaled to flow.mean_speed; another domain is refused."""
    from ergosearch.case.builder import build_case
    from ergosearch.case.templates import shipped_flow, template_dir
    from ergosearch.domain.terms import SettingsError
    from ergosearch.io.foamio import read_field

    field = shipped_flow(template_dir("cavity"))
    coarse = build_case("cavity", tmp_path / "coarse", ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05"]).path
    c = Case(coarse)
    u, _ = read_field(c.layout.u0, c.mesh.n_cells, components=3)
    # the shipped field averaged over each coarse cell (5 x 5 fine cells) against what init wrote
    h = float(field["h"])
    fine = np.zeros((int(field["ny"]), int(field["nx"]), 2))
    fine[field["j"], field["i"]] = field["u"]
    block = fine.reshape(50, 5, 50, 5, 2).mean(axis=(1, 3))
    ij = np.rint((c.mesh.cell_centres[:, :2] - 0.01) / 0.02).astype(int)
    ref = block[ij[:, 1], ij[:, 0]]
    corr = np.sum(ref * u[:, :2]) / np.sqrt(np.sum(ref ** 2) * np.sum(u[:, :2] ** 2))
    assert corr > 0.98 and h == 0.004
    flux, _ = c.fluxes()
    assert mean_speed(c.mesh, cell_velocity(c.mesh, flux[0])) == pytest.approx(3e-4, rel=1e-9)
    with pytest.raises(SettingsError, match="simplefoam"):
        build_case("cavity", tmp_path / "wide", ["domain.size=[2.0, 1.0]", "mesh.fvm_cell_size=0.05",
                                                 "mesh.fem_size=0.1"])
