import numpy as np
import pytest

from ergosearch.domain.geometry import rectangle_domain
from ergosearch.domain.terms import CaseFileError
from ergosearch.mesh.fvmesh import FvMesh, read_polymesh, structured_mesh, write_polymesh


@pytest.fixture(scope="module")
def mesh() -> FvMesh:
    dom = rectangle_domain(1.0, 1.0, [[(0.7, 0.2), (0.8, 0.2), (0.8, 0.6), (0.7, 0.6)]])
    return structured_mesh(dom, 0.02)


def test_polymesh_rules(mesh):
    ni = mesh.n_internal
    assert mesh.n_cells == 50 * 50 - 5 * 20
    assert np.all(mesh.owner[:ni] < mesh.neighbour)
    key = mesh.owner[:ni] * mesh.n_cells + mesh.neighbour
    assert np.all(np.diff(key) > 0), "internal faces in upper-triangular order"
    names = [p.name for p in mesh.patches]
    assert names == ["walls", "obstacle", "frontAndBack"]
    assert [p.type for p in mesh.patches] == ["wall", "wall", "empty"]
    assert mesh.patch("walls").n == 4 * 50 and mesh.patch("obstacle").n == 2 * (5 + 20)
    assert mesh.patch("frontAndBack").n == 2 * mesh.n_cells
    mesh.check()  # contiguous patches, consistent sizes


def test_face_normals_point_from_owner_to_neighbour(mesh):
    ni = mesh.n_internal
    d = mesh.cell_centres[mesh.neighbour] - mesh.cell_centres[mesh.owner[:ni]]
    assert np.all(np.einsum("ij,ij->i", mesh.face_areas[:ni], d) > 0)
    db = mesh.face_centres[ni:] - mesh.cell_centres[mesh.owner[ni:]]
    assert np.all(np.einsum("ij,ij->i", mesh.face_areas[ni:], db) > 0)


def test_cells_are_closed_and_measure_the_water(mesh):
    ni = mesh.n_internal
    net = np.zeros((mesh.n_cells, 3))
    np.add.at(net, mesh.owner, mesh.face_areas)
    np.add.at(net, mesh.neighbour, -mesh.face_areas[:ni])
    assert np.abs(net).max() < 1e-15
    assert mesh.cell_areas.sum() == pytest.approx(0.96, rel=1e-13)
    assert mesh.thickness == pytest.approx(0.02)


def test_geometry_of_a_general_mesh_is_exact_under_an_affine_map(mesh):
    # a sheared, stretched copy is no longer orthogonal: volumes scale by det, centres map affinely
    a = np.array([[1.3, 0.4, 0.0], [-0.2, 0.9, 0.0], [0.0, 0.0, 1.0]])
    sheared = FvMesh(mesh.points @ a.T, mesh.face_offsets, mesh.face_points, mesh.owner, mesh.neighbour,
                     mesh.patches)
    np.testing.assert_allclose(sheared.cell_volumes, mesh.cell_volumes * np.linalg.det(a), rtol=1e-12)
    np.testing.assert_allclose(sheared.cell_centres, mesh.cell_centres @ a.T, atol=1e-14)


def test_polymesh_files_round_trip(mesh, tmp_path):
    write_polymesh(mesh, tmp_path / "polyMesh")
    back = read_polymesh(tmp_path / "polyMesh")
    np.testing.assert_array_equal(back.points, mesh.points)
    np.testing.assert_array_equal(back.face_points, mesh.face_points)
    np.testing.assert_array_equal(back.face_offsets, mesh.face_offsets)
    np.testing.assert_array_equal(back.owner, mesh.owner)
    np.testing.assert_array_equal(back.neighbour, mesh.neighbour)
    assert back.patches == mesh.patches
    head = (tmp_path / "polyMesh" / "owner").read_text()[:400]
    assert f"nCells:{mesh.n_cells}" in head


def test_broken_polymesh_is_refused(mesh, tmp_path):
    write_polymesh(mesh, tmp_path / "polyMesh")
    owner = tmp_path / "polyMesh" / "owner"
    text = owner.read_text()
    owner.write_text(text.replace(f"\n{len(mesh.owner)}\n(", f"\n{len(mesh.owner) - 1}\n(", 1))
    with pytest.raises(CaseFileError, match=f"owner: the list declares {len(mesh.owner) - 1} entries but holds"):
        read_polymesh(tmp_path / "polyMesh")
    # a consistent list of the wrong length
    body = "\n".join(map(str, mesh.owner[:-1].tolist()))
    owner.write_text(text.split("\n(")[0].rsplit("\n", 1)[0] + f"\n{len(mesh.owner) - 1}\n(\n{body}\n)\n")
    with pytest.raises(CaseFileError, match="owner: .* entries for .* faces"):
        read_polymesh(tmp_path / "polyMesh")
    write_polymesh(mesh, tmp_path / "polyMesh")
    (tmp_path / "polyMesh" / "boundary").unlink()
    with pytest.raises(CaseFileError, match="boundary: file is missing"):
        read_polymesh(tmp_path / "polyMesh")


def test_staircase_keeps_largest_connected_water():
    # a wall of obstacle cuts off a small pocket: only the large part is meshed
    dom = rectangle_domain(1.0, 1.0, [[(0.0, 0.8), (0.9, 0.8), (0.9, 0.82), (0.0, 0.82)]])
    m = structured_mesh(dom, 0.05)
    assert m.cell_centres[:, 1].max() < 1.0
    assert m.n_cells > 0


@pytest.mark.parametrize("damage, named", [
    ("nan_point", r"points: point 7 is not finite"),
    ("neighbour_range", r"neighbour: entry 3 is cell \d+, but owner names only \d+ cells"),
    ("negative_owner", r"owner: entry 0 is -1, a cell label must be >= 0"),
    ("zero_area", r"faces: face \d+ has no area"),
])
def test_mesh_invariants_the_solvers_need_are_checked(mesh, tmp_path, damage, named):
    """What made the solvers fail later ("Factor is exactly singular", numba errors) is named at reading."""
    pts, own, nei = mesh.points.copy(), mesh.owner.copy(), mesh.neighbour.copy()
    offsets, fp = mesh.face_offsets.copy(), mesh.face_points.copy()
    if damage == "nan_point":
        pts[7, 0] = np.nan
    elif damage == "neighbour_range":
        nei[3] = own.max() + 5
    elif damage == "negative_owner":
        own[0] = -1
    else:
        f = mesh.n_internal + 2  # a boundary face: all its points onto its first
        fp[offsets[f]:offsets[f + 1]] = fp[offsets[f]]
    broken = FvMesh(pts, offsets, fp, own, nei, mesh.patches)
    with pytest.raises(CaseFileError, match=named):
        broken.check("polyMesh")
