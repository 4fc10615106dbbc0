# SPDX-License-Identifier: GPL-3.0-or-later
"""Tests of ergosearch.femmesh: gmsh triangle meshes of the cavity and unije domains."""

import time
from pathlib import Path

import numpy as np
import pytest

from ergosearch.domain.geometry import geojson_domain, rectangle_domain
from ergosearch.mesh.femmesh import FemMesh, read_msh, triangle_areas, triangulate, write_msh

CAVITY_SIZE = 0.0105  # m, default cavity resolution (~10k nodes)
UNIJE_SIZE = 113.0  # m, default unije resolution (~9.4k nodes, ~18.3k triangles)
UNIJE_BBOX = (14.27, 44.57, 14.38, 44.70)


def coastline_path() -> Path:
    """The Unije/Losinj coastline GeoJSON (templates copy if present, else the shared data)."""
    local = Path(__file__).resolve().parents[2] / "templates/unije/coastline.geojson"
    return local if local.exists() else Path("/work/shared/data/unije_islands.geojson")


@pytest.fixture(scope="module")
def cavity():
    return rectangle_domain(1.0, 1.0, [[(0.7, 0.2), (0.8, 0.2), (0.8, 0.6), (0.7, 0.6)]])


@pytest.fixture(scope="module")
def unije():
    return geojson_domain(coastline_path(), UNIJE_BBOX)


@pytest.fixture(scope="module")
def cavity_mesh(cavity):
    return triangulate(cavity, CAVITY_SIZE)


@pytest.fixture(scope="module")
def unije_timed(unije):
    start = time.perf_counter()
    mesh = triangulate(unije, UNIJE_SIZE)
    return mesh, time.perf_counter() - start


@pytest.fixture(scope="module")
def unije_mesh(unije_timed):
    return unije_timed[0]


def _check_mesh(mesh: FemMesh, names: set[str]) -> None:
    """Positive CCW triangles, no unused nodes, named boundary = triangle edges used once, rings close."""
    n = len(mesh.points)
    assert mesh.points.shape == (n, 2) and mesh.triangles.shape[1] == 3
    assert triangle_areas(mesh.points, mesh.triangles).min() > 0
    assert np.array_equal(np.unique(mesh.triangles), np.arange(n))
    assert set(mesh.boundary_edges) == names
    assert all(len(e) > 0 for e in mesh.boundary_edges.values())
    t = mesh.triangles
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    undirected, count = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    bnd = np.concatenate(list(mesh.boundary_edges.values()))
    assert np.array_equal(np.unique(np.sort(bnd, axis=1), axis=0), undirected[count == 1])
    assert len(np.unique(np.sort(bnd, axis=1), axis=0)) == len(bnd)
    # each boundary node starts exactly one and ends exactly one edge: the edges close into rings
    assert np.array_equal(np.sort(bnd[:, 0]), np.sort(bnd[:, 1]))
    assert len(np.unique(bnd[:, 0])) == len(bnd)
    # the water lies on the left of each boundary edge
    assert set(map(tuple, bnd.tolist())) <= set(map(tuple, directed.tolist()))


def _same(a: FemMesh, b: FemMesh) -> bool:
    return (
        np.array_equal(a.points, b.points)
        and np.array_equal(a.triangles, b.triangles)
        and list(a.boundary_edges) == list(b.boundary_edges)
        and all(np.array_equal(a.boundary_edges[k], b.boundary_edges[k]) for k in a.boundary_edges)
    )


# ---------------------------------------------------------------- cavity


def test_cavity_mesh_properties(cavity, cavity_mesh):
    _check_mesh(cavity_mesh, {"walls", "obstacle"})
    assert cavity_mesh.area == pytest.approx(cavity.water.area, rel=1e-9)
    assert 9_000 <= len(cavity_mesh.points) <= 11_000
    assert np.all(cavity_mesh.points >= 0.0) and np.all(cavity_mesh.points <= 1.0)


def test_cavity_mesh_deterministic(cavity, cavity_mesh):
    assert _same(triangulate(cavity, CAVITY_SIZE), cavity_mesh)


def test_cavity_boundary_nodes_on_patches(cavity_mesh):
    walls = cavity_mesh.points[np.unique(cavity_mesh.boundary_edges["walls"])]
    on_square = np.isclose(walls, 0.0, atol=1e-12) | np.isclose(walls, 1.0, atol=1e-12)
    assert on_square.any(axis=1).all()
    obst = cavity_mesh.points[np.unique(cavity_mesh.boundary_edges["obstacle"])]
    assert np.all((obst[:, 0] > 0.7 - 1e-12) & (obst[:, 0] < 0.8 + 1e-12))
    assert np.all((obst[:, 1] > 0.2 - 1e-12) & (obst[:, 1] < 0.6 + 1e-12))


def test_msh_round_trip(cavity_mesh, tmp_path):
    path = tmp_path / "cavity.msh"
    write_msh(cavity_mesh, path)
    assert _same(read_msh(path), cavity_mesh)


def test_read_msh_malformed(tmp_path):
    path = tmp_path / "bad.msh"
    path.write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n3\n1 0 0\n$EndNodes\n")
    with pytest.raises(ValueError, match="bad.msh"):
        read_msh(path)


def test_bad_size(cavity):
    with pytest.raises(ValueError, match="size"):
        triangulate(cavity, 0.0)


# ---------------------------------------------------------------- unije


def test_unije_mesh_properties(unije, unije_timed):
    unije_mesh, seconds = unije_timed
    _check_mesh(unije_mesh, {"coast", "openSea"})
    assert unije_mesh.area == pytest.approx(unije.water.area, rel=0.01)
    assert 8_900 <= len(unije_mesh.points) <= 9_900
    assert 17_400 <= len(unije_mesh.triangles) <= 19_200
    assert seconds < 10.0


def test_unije_mesh_deterministic(unije, unije_mesh):
    assert _same(triangulate(unije, UNIJE_SIZE), unije_mesh)


def test_unije_msh_round_trip(unije_mesh, tmp_path):
    path = tmp_path / "unije.msh"
    write_msh(unije_mesh, path)
    assert _same(read_msh(path), unije_mesh)


def test_unije_unsimplified_area_exact(unije):
    mesh = triangulate(unije, 2 * UNIJE_SIZE, simplify=0.0)
    assert mesh.area == pytest.approx(unije.water.area, rel=1e-9)
