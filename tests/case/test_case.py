"""Case folders written by init and read back: files, sizes, fields, the user's own data."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.templates import template_dir
from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.io.foamio import read_dict, read_field, write_field
from ergosearch.physics.flow import cell_velocity

ROOT = Path(__file__).resolve().parents[2]


def _header_and_patches(path: Path, patches) -> None:
    text = path.read_bytes()
    assert text.startswith(b"FoamFile"), path
    for p in patches:
        assert p.name.encode() in text, (path, p.name)


@pytest.mark.parametrize("template", ["cavity", "unije"])
def test_the_template_case_is_complete(template, request):
    case = request.getfixturevalue(f"{template}_case")
    for rel in ["0/m", "0/U", "constant/polyMesh/points", "constant/polyMesh/faces", "constant/polyMesh/owner",
                "constant/polyMesh/neighbour", "constant/polyMesh/boundary", "constant/transportProperties",
                "constant/search.yaml", "constant/fem.msh", "system/controlDict", "system/fvSchemes",
                "system/fvSolution", f"{case.name}.foam"]:
        assert (case / rel).is_file(), rel
    assert not list(case.parent.glob(f".{case.name}.tmp-*")), "no temporary folder is left"
    c = Case(case)
    for rel in ["0/m", "0/U"]:
        _header_and_patches(case / rel, c.mesh.patches)
        _, bnd = read_field(case / rel, c.mesh.n_cells, components=3 if rel.endswith("U") else 1)
        assert set(bnd) == {p.name for p in c.mesh.patches}
    assert abs(np.dot(c.m0, c.mesh.cell_areas) - 1.0) <= 1e-12
    assert c.m0.min() >= 0
    assert read_dict(case / "system/controlDict")["deltaT"] == pytest.approx(c.settings["control"]["dt"] / 10)


def test_cavity_sizes_match_the_paper_scenario(cavity_case):
    c = Case(cavity_case)
    assert c.mesh.n_cells == 60_000
    assert 9_000 <= len(c.fem.points) <= 11_000
    assert {p.name for p in c.mesh.patches} == {"walls", "obstacle", "frontAndBack"}
    assert c.D == 0.0


def test_unije_sizes_area_and_diffusion_match_the_paper_scenario(unije_case):
    c = Case(unije_case)
    assert 55_000 <= c.mesh.n_cells <= 67_000          # paper: 61 340 FVM cells
    assert 8_900 <= len(c.fem.points) <= 9_900          # paper: 9 357 FEM nodes
    assert 17_400 <= len(c.fem.triangles) <= 19_200     # paper: 18 289 triangles
    area = c.mesh.cell_areas.sum()
    assert 96.0e6 <= area <= 97.6e6                     # water inside the box, islands removed: 96.8 km^2
    assert {p.name: p.type for p in c.mesh.patches} == {"openSea": "patch", "coast": "wall", "frontAndBack": "empty"}
    assert c.D == pytest.approx(330.0 ** 2 / (2 * 10800.0))  # D = e^2 / (2 t) = 5.04 m^2/s
    assert (unije_case / "constant/coastline.geojson").is_file()
    assert (unije_case / "constant/coastline.SOURCE.md").is_file()
    assert c.settings["domain"]["crs"] == "EPSG:32633"
    # m0 sits in the water, away from the open boundary, where the template's areas are
    m = c.m0 > 1e-3 * c.m0.max()
    assert m.sum() > 100


def test_a_users_own_U_and_m_are_used_and_the_cache_follows(small_cavity):
    c = Case(small_cavity)
    flux0, rep0 = c.fluxes()
    cache = small_cavity / "constant/cache/fluxes.npz"
    assert cache.is_file()
    stamp = cache.stat().st_mtime_ns
    again, _ = Case(small_cavity).fluxes()
    assert cache.stat().st_mtime_ns == stamp and np.array_equal(again, flux0), "the cache is reused"
    # the user writes their own flow: a vortex tangent to the walls (stream function
    # sin^2(pi x) sin^2(pi y)), which the obstacle blocks, so the fluxes need the projection
    x, y = c.mesh.cell_centres[:, 0], c.mesh.cell_centres[:, 1]
    px, py = np.pi * x, np.pi * y
    u = 1e-3 * np.column_stack([2 * np.pi * np.sin(px) ** 2 * np.sin(py) * np.cos(py),
                                -2 * np.pi * np.sin(px) * np.cos(px) * np.sin(py) ** 2, np.zeros(len(x))])
    write_field(small_cavity / "0/U", u, {p.name: {"type": "empty" if p.type == "empty" else "noSlip"}
                                         for p in c.mesh.patches}, [0, 1, -1, 0, 0, 0, 0])
    flux1, rep1 = Case(small_cavity).fluxes()
    assert cache.stat().st_mtime_ns != stamp, "a changed U rebuilds the cache"
    assert rep1.before > 1e-2 and rep1.after <= 1e-12
    v = cell_velocity(c.mesh, flux1[0])
    far = (x > 0.15) & (x < 0.45) & (y > 0.2) & (y < 0.8)  # away from the obstacle
    err = np.linalg.norm(v[far, :2] - u[far, :2], axis=1).max() / np.linalg.norm(u[:, :2], axis=1).max()
    assert err < 0.2  # the obstacle deflects the vortex a little even here
    assert np.abs(flux1 - flux0).max() > 0.5 * np.abs(flux1).max(), "the new flow replaced the template's"
    # and their own m0
    m = np.where(x < 0.5, 2.0, 0.0)
    write_field(small_cavity / "0/m", m, {p.name: {"type": "empty" if p.type == "empty" else "zeroGradient"}
                                         for p in c.mesh.patches}, [0, -2, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(Case(small_cavity).m0, m)


def test_init_refuses_an_existing_case_and_replaces_it_with_force(small_cavity):
    with pytest.raises(CaseFileError, match="exists already .use --force"):
        build_case("cavity", small_cavity, ["mesh.fvm_cell_size=0.02"])
    (small_cavity / "marker").write_text("old")  # a user's file: --force replaces only what ergosearch wrote
    with pytest.raises(CaseFileError, match="holds files ergosearch did not write .marker."):
        build_case("cavity", small_cavity, ["mesh.fvm_cell_size=0.05", "mesh.fem_size=0.1"], force=True)
    assert (small_cavity / "marker").read_text() == "old"
    (small_cavity / "marker").unlink()
    build_case("cavity", small_cavity, ["mesh.fvm_cell_size=0.05", "mesh.fem_size=0.1"], force=True)
    assert Case(small_cavity).mesh.n_cells == 20 * 20 - 2 * 8


def test_a_failed_init_leaves_nothing(tmp_path):
    dest = tmp_path / "c"
    with pytest.raises(ValueError, match=r"targets\.areas\.0"):
        build_case("cavity", dest, ["mesh.fvm_cell_size=0.05", "mesh.fem_size=0.1",
                                    "targets.areas.0.centre=[0.75, 0.4]", "targets.areas.0.radius=0.01"])
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(SettingsError, match="unknown template 'cavty'"):
        build_case("cavty", dest)


def test_drift_error_becomes_DT(tmp_path):
    case = build_case("cavity", tmp_path / "c", ["mesh.fvm_cell_size=0.05", "mesh.fem_size=0.1",
                                                 "transport.drift_error={e: 0.03, t: 900}"]).path
    assert Case(case).D == pytest.approx(0.03 ** 2 / 1800)


def test_init_works_from_an_installed_wheel(tmp_path):
    wheels = tmp_path / "wheels"
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(wheels), str(ROOT)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = wheels.glob("ergosearch-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for t in ("cavity/template.yaml", "cavity/simplefoam_U.npz", "cavity/simplefoam_U.SOURCE.md", "unije/template.yaml",
              "unije/coastline.geojson", "unije/coastline.SOURCE.md"):
        assert f"ergosearch/templates/{t}" in names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = dict(os.environ, PYTHONPATH=str(site))
    code = ("import ergosearch, sys; assert ergosearch.__file__.startswith(sys.argv[1]), ergosearch.__file__; "
            "from ergosearch.cli import app; sys.argv = ['ergosearch', 'init', 'cavity', 'w', "
            "'--set', 'mesh.fvm_cell_size=0.05', '--set', 'mesh.fem_size=0.1']; app()")
    run = subprocess.run([sys.executable, "-c", code, str(site)], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert (tmp_path / "w/constant/polyMesh/owner").is_file()
    assert template_dir("cavity").is_dir()
