"""The command line as a user meets it: help, and one clear line for every bad input (exit 2)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from ergosearch.case.folder import Case
from ergosearch.io.foamio import write_field

SMALL = ["--set", "mesh.fvm_cell_size=0.02", "--set", "mesh.fem_size=0.05"]


def es(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ergosearch.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env={"COLUMNS": "200", "PATH": "/usr/bin:/bin"})


def assert_clean_error(out, *parts):
    assert out.returncode == 2, out.stdout + out.stderr
    text = out.stdout + out.stderr
    assert "Traceback" not in text
    for p in parts:
        assert p in text, text


def test_help_is_useful():
    out = es("--help")
    assert out.returncode == 0
    for word in ("init", "run", "report", "search-and-rescue"):
        assert word in out.stdout
    out = es("init", "--help")
    assert out.returncode == 0 and "cavity" in out.stdout and "unije" in out.stdout and "--set" in out.stdout


def test_init_prints_what_it_made(tmp_path):
    out = es("init", "cavity", tmp_path / "c", *SMALL)
    assert out.returncode == 0, out.stderr
    assert "2,400" in out.stdout and "integral of m0" in out.stdout and "flux imbalance" in out.stdout


def test_bad_init_inputs(tmp_path):
    assert_clean_error(es("init", "nowhere", tmp_path / "x"), "unknown template 'nowhere'", "cavity, unije")
    assert_clean_error(es("init", "cavity", tmp_path / "x", "--set", "agents.cout=4"), "agents.cout", "allowed here")
    assert_clean_error(es("init", "cavity", tmp_path / "x", "--set", "agents.count=-1"), "agents.count",
                       "an integer >= 1")
    (tmp_path / "exists").mkdir()
    assert_clean_error(es("init", "cavity", tmp_path / "exists"), "exists already", "--force")
    points = tmp_path / "points.geojson"
    points.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [14.3, 44.6]}}]}))
    assert_clean_error(es("init", "unije", tmp_path / "u", "--set", f"domain.coastline={points}"),
                       str(points), "no Polygon")
    assert_clean_error(es("init", "unije", tmp_path / "u", "--set", f"domain.coastline={tmp_path / 'no.geojson'}"),
                       "no.geojson", "missing")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists", "points.geojson"], "nothing half-written"


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    out = es("init", "cavity", root / "c", *SMALL)
    assert out.returncode == 0
    return root / "c"


def _broken_copy(case, tmp_path):
    import shutil
    dst = tmp_path / "b"
    shutil.copytree(case, dst)
    return dst


def test_run_refuses_bad_case_files(case, tmp_path):
    assert_clean_error(es("run", tmp_path / "none"), "no such case folder")
    b = _broken_copy(case, tmp_path)
    (b / "constant/search.yaml").write_text("agents: {count: 3\n")
    assert_clean_error(es("run", b), "search.yaml", "not valid YAML at line")
    (b / "constant/search.yaml").write_text((case / "constant/search.yaml").read_text().replace("count: 3", "count: three"))
    assert_clean_error(es("run", b), "search.yaml", "agents.count", "got 'three'")
    (b / "constant/search.yaml").write_text((case / "constant/search.yaml").read_text())
    mesh = Case(case).mesh
    bnd = {p.name: {"type": "empty" if p.type == "empty" else "zeroGradient"} for p in mesh.patches}
    dim = [0, -2, 0, 0, 0, 0, 0]
    write_field(b / "0/m", np.ones(mesh.n_cells - 1), bnd, dim)
    assert_clean_error(es("run", b), "0/m", "shape (2399,)", "(2400,)")
    bad = np.ones(mesh.n_cells)
    bad[10] = np.nan
    write_field(b / "0/m", bad, bnd, dim)
    assert_clean_error(es("run", b), "0/m", "NaN")
    bad[10] = -1.0
    write_field(b / "0/m", bad, bnd, dim)
    assert_clean_error(es("run", b), "0/m", ">= 0", "cell 10")
    (b / "0/m").unlink()
    assert_clean_error(es("run", b), "0/m", "missing")
    (b / "0/m").write_bytes((case / "0/m").read_bytes())
    (b / "constant/transportProperties").write_text("FoamFile { format ascii; class dictionary; object t; }\nDT -1;\n")
    assert_clean_error(es("run", b), "transportProperties", "DT must be >= 0")
    (b / "constant/transportProperties").write_text((case / "constant/transportProperties").read_text())
    u = np.ones((mesh.n_cells, 3))
    u[3, 1] = np.inf
    write_field(b / "0/U", u, {p.name: {"type": "empty" if p.type == "empty" else "noSlip"} for p in mesh.patches},
                [0, 1, -1, 0, 0, 0, 0])
    assert_clean_error(es("run", b), "0/U", "NaN or inf")
    (b / "constant/polyMesh/neighbour").write_text("garbage")
    assert_clean_error(es("run", b), "polyMesh/neighbour")
