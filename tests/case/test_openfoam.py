"""Every template's case is a real OpenFOAM case: checkMesh, scalarTransportFoam, blockMesh meshes."""

import re
import shutil

import numpy as np
import pytest

from ergosearch.case.folder import Case
from ergosearch.case.layout import time_name
from ergosearch.case.openfoam import copy_case, prepare_scalar_transport, read_T, run
from ergosearch.io.foamio import read_field, write_dict
from ergosearch.mesh.fvmesh import read_polymesh

pytestmark = pytest.mark.openfoam


@pytest.mark.parametrize("template", ["cavity", "unije"])
def test_checkmesh_accepts_the_template(template, request, openfoam):
    case = request.getfixturevalue(f"{template}_case")
    out = run(case, "checkMesh")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Mesh OK." in out.stdout, out.stdout[-3000:]
    cells = int(re.search(r"cells:\s+(\d+)", out.stdout).group(1))
    assert cells == Case(case).mesh.n_cells
    assert f"hexahedra:     {cells:d}" in out.stdout  # every cell a hexahedron, one cell thick


def _set_times(case, end, write):
    c = Case(case)
    d = c.settings["control"]["dt"] / (c.settings["transport"]["substeps"] or 10)
    write_dict(case / "system/controlDict", "controlDict", {
        "application": "scalarTransportFoam", "startFrom": "startTime", "startTime": 0, "stopAt": "endTime",
        "endTime": end, "deltaT": d, "writeControl": "timeStep", "writeInterval": write,
        "writeFormat": "binary", "writePrecision": 17, "timeFormat": "general", "timePrecision": 12,
        "runTimeModifiable": False}, location="system")
    return d


@pytest.mark.parametrize("template", ["cavity", "unije"])
def test_scalartransportfoam_runs_on_the_template_with_our_fluxes(template, request, openfoam, tmp_path):
    case = copy_case(request.getfixturevalue(f"{template}_case"), tmp_path / template)
    c = Case(case)
    flux = c.fluxes()[0][0]
    prepare_scalar_transport(case)
    d = _set_times(case, end=0, write=10)
    end = 10 * d  # one control period of the paper: 10 substeps
    _set_times(case, end=end, write=10)
    out = run(case, "scalarTransportFoam")
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    assert "End" in out.stdout
    t = read_T(case, end)
    m0 = c.m0
    a = c.mesh.cell_areas
    assert np.isfinite(t).all()
    # OpenFOAM used the fluxes we wrote (it writes phi back unchanged)
    phi, _ = read_field(case / time_name(end) / "phi", c.mesh.n_internal)
    np.testing.assert_allclose(phi, flux[: c.mesh.n_internal], rtol=0, atol=1e-14 * np.abs(flux).max())
    # the mass budget: cavity is closed and the fluxes divergence-free, so the integral is exact;
    # unije loses at most what its outflow can carry in one period
    if template == "cavity":
        assert abs(np.dot(t, a) - 1.0) < 1e-10
    else:
        assert 0.99 < np.dot(t, a) <= 1.0 + 1e-10
    assert np.abs(t - m0).sum() > 0  # it moved


def test_a_blockmesh_mesh_is_read_and_measured(openfoam, tmp_path):
    case = tmp_path / "bm"
    (case / "system").mkdir(parents=True)
    write_dict(case / "system/controlDict", "controlDict", {"application": "blockMesh", "startTime": 0,
               "endTime": 1, "deltaT": 1, "writeControl": "timeStep", "writeInterval": 1})
    (case / "system/blockMeshDict").write_text("""FoamFile { version 2.0; format ascii; class dictionary; object blockMeshDict; }
convertToMeters 1;
vertices ( (0 0 0) (2 0 0) (2.5 1 0) (0.3 1.2 0) (0 0 0.1) (2 0 0.1) (2.5 1 0.1) (0.3 1.2 0.1) );
blocks ( hex (0 1 2 3 4 5 6 7) (17 9 1) simpleGrading (3 0.5 1) );
edges ();
boundary ( walls { type wall; faces ( (3 7 6 2) (0 4 7 3) (2 6 5 1) (1 5 4 0) ); }
           frontAndBack { type empty; faces ( (0 3 2 1) (4 5 6 7) ); } );
""")
    out = run(case, "blockMesh")
    assert out.returncode == 0, out.stdout[-2000:]
    mesh = read_polymesh(case / "constant/polyMesh")
    assert mesh.n_cells == 17 * 9
    # the quadrilateral (0,0)-(2,0)-(2.5,1)-(0.3,1.2), 0.1 thick: shoelace area 2.35
    # (blockMesh writes its points with about 10 significant digits)
    assert mesh.cell_volumes.sum() == pytest.approx(0.1 * 2.35, rel=1e-9)
    assert mesh.cell_areas.sum() == pytest.approx(2.35, rel=1e-9)
    assert [p.name for p in mesh.patches] == ["walls", "frontAndBack"]
    shutil.rmtree(case)


def test_a_polymesh_that_openfoam_rewrote_in_binary_is_read(openfoam, small_cavity, tmp_path):
    """foamFormatConvert rewrites the mesh and the fields the way OpenFOAM's utilities write them
    (binary, label=32, faces as a faceCompactList, patches with inGroups): the same mesh and fields
    read back, and a run gives the same numbers."""
    from ergosearch.search.loop import Search
    from ergosearch.search.runsetup import effective_settings

    ascii_case = small_cavity
    binary = tmp_path / "binary"
    shutil.copytree(ascii_case, binary)
    out = run(binary, "foamFormatConvert -constant")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert b"faceCompactList" in (binary / "constant/polyMesh/faces").read_bytes()[:1500]
    assert b"inGroups" in (binary / "constant/polyMesh/boundary").read_bytes()
    assert b"format      binary" in (binary / "constant/polyMesh/owner").read_bytes()[:1500]
    a, b = read_polymesh(ascii_case / "constant/polyMesh"), read_polymesh(binary / "constant/polyMesh")
    for name in ("points", "face_offsets", "face_points", "owner", "neighbour"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert [(p.name, p.type, p.start, p.n) for p in a.patches] == [(p.name, p.type, p.start, p.n) for p in b.patches]
    rows = {}
    for case in (ascii_case, binary):
        c = Case(case)
        np.testing.assert_array_equal(c.m0, Case(ascii_case).m0)
        Search(c, effective_settings(c, None, ["control.duration=40"])).run(restart=True)
        rows[case] = np.loadtxt(c.layout.metrics, delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[binary], rows[ascii_case], rtol=0, atol=1e-12)
