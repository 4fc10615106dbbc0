import re

import numpy as np
import pytest

from ergosearch.domain.terms import CaseFileError
from ergosearch.io.foamio import read_dict, read_field, read_list, write_dict, write_field, write_list

BND = {"walls": {"type": "zeroGradient"}, "frontAndBack": {"type": "empty"}}
DIM = [0, -2, 0, 0, 0, 0, 0]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 9, 10, 61_000])
@pytest.mark.parametrize("binary", [True, False])
def test_scalar_field_round_trip_every_length(tmp_path, n, binary):
    # lengths 3, 6 and 9 are the ones foamlib alone would write as a vector or tensor
    rng = np.random.default_rng(n)
    values = rng.random(n) * 1e3
    path = tmp_path / "0" / "m"
    write_field(path, values, BND, DIM, binary=binary)
    back, bnd = read_field(path, n)
    assert back.shape == (n,)
    np.testing.assert_array_equal(back, values)
    assert bnd["walls"]["type"] == "zeroGradient"
    text = path.read_bytes()
    assert b"volScalarField" in text
    if n in (3, 6, 9):
        assert b"List<scalar>" in text


@pytest.mark.parametrize("binary", [True, False])
def test_vector_field_round_trip(tmp_path, binary):
    u = np.random.default_rng(0).normal(size=(1000, 3))
    write_field(tmp_path / "U", u, BND, [0, 1, -1, 0, 0, 0, 0], binary=binary)
    back, _ = read_field(tmp_path / "U", 1000, components=3)
    np.testing.assert_array_equal(back, u)
    assert b"volVectorField" in (tmp_path / "U").read_bytes()


def test_uniform_field_is_expanded(tmp_path):
    path = tmp_path / "m"
    path.write_text("FoamFile { version 2.0; format ascii; class volScalarField; object m; }\n"
                    "dimensions [0 -2 0 0 0 0 0];\ninternalField uniform 0.25;\n"
                    "boundaryField { walls { type zeroGradient; } }\n")
    m, _ = read_field(path, 7)
    np.testing.assert_array_equal(m, np.full(7, 0.25))
    path.write_text(path.read_text().replace("uniform 0.25", "uniform (1 2 0)").replace("volScalarField", "volVectorField"))
    u, _ = read_field(path, 5, components=3)
    np.testing.assert_array_equal(u, np.tile([1.0, 2.0, 0.0], (5, 1)))


def test_bad_fields_are_named(tmp_path):
    path = tmp_path / "m"
    write_field(path, np.ones(10), BND, DIM)
    with pytest.raises(CaseFileError, match=r"m: internalField has shape \(10,\), the mesh needs \(12,\)"):
        read_field(path, 12)
    values = np.ones(10)
    values[4] = np.nan
    write_field(path, values, BND, DIM)
    with pytest.raises(CaseFileError, match="NaN or inf .first at cell 4"):
        read_field(path, 10)
    values[4] = -1e-3
    write_field(path, values, BND, DIM)
    read_field(path, 10)  # negative values are fine unless asked
    with pytest.raises(CaseFileError, match="must be >= 0, cell 4"):
        read_field(path, 10, nonnegative=True)
    path.write_text("FoamFile { format ascii; class volScalarField; object m; }\ninternalField nonuniform List<scalar> 3(1 2;\n")
    with pytest.raises(CaseFileError, match="m: the list declares 3 entries but ends before them"):
        read_field(path, 3)
    with pytest.raises(CaseFileError, match="file is missing"):
        read_field(tmp_path / "nothing", 3)


def test_dictionary_round_trip(tmp_path):
    entries = {"DT": 5.0, "solvers": {'"(m|T)"': {"solver": "PBiCGStab", "tolerance": 1e-14}},
               "divSchemes": {"default": "none", "div(phi,m)": ("Gauss", "linearUpwind", "grad(m)")}}
    write_dict(tmp_path / "d", "d", entries)
    back = read_dict(tmp_path / "d")
    assert back["DT"] == 5.0
    assert back["solvers"]['"(m|T)"']["tolerance"] == 1e-14
    assert tuple(back["divSchemes"]["div(phi,m)"]) == ("Gauss", "linearUpwind", "grad(m)")
    (tmp_path / "bad").write_text("FoamFile { format ascii; }\nDT [0 2 -1 0 0 0 0 5;\n")
    with pytest.raises(CaseFileError, match="bad: not a readable OpenFOAM dictionary"):
        read_dict(tmp_path / "bad")


def test_lists_round_trip(tmp_path):
    pts = np.random.default_rng(1).random((50, 3))
    write_list(tmp_path / "points", pts, "vectorField", "points", binary=True)
    np.testing.assert_array_equal(read_list(tmp_path / "points"), pts)
    write_list(tmp_path / "points_a", pts, "vectorField", "points", binary=False)
    np.testing.assert_allclose(read_list(tmp_path / "points_a"), pts, rtol=1e-15)


def _ascii_field(path, cls, kind, body, n):
    path.write_text(f"FoamFile {{ version 2.0; format ascii; class {cls}; object {path.name}; }}\n"
                    f"dimensions [0 0 0 0 0 0 0];\ninternalField nonuniform List<{kind}> {n}({body});\n"
                    "boundaryField { walls { type zeroGradient; } }\n")


@pytest.mark.parametrize("cls, kind, body, n, named", [
    ("volScalarField", "scalar", " ".join(["1.5"] * 1200 + ["abc"] + ["2"] * 800), 2001, "entry 1200 holds 'abc'"),
    ("volVectorField", "vector", " ".join(["(1 2)"] * 2000), 2000, r"entry 0 is not a \(x y z\) group of 3"),
    ("volVectorField", "vector", " ".join(["(1 2 3)"] * 500 + ["(1 2 x)"] + ["(0 0 0)"] * 500), 1001,
     "entry 500 holds 'x'"),
])
def test_bad_ascii_entries_are_refused_at_once(tmp_path, cls, kind, body, n, named):
    """Tokens that make foamlib's parser backtrack for minutes are refused in well under a second."""
    import time

    path = tmp_path / "f"
    _ascii_field(path, cls, kind, body, n)
    t0 = time.perf_counter()
    with pytest.raises(CaseFileError, match=named):
        read_field(path, n, components=1 if kind == "scalar" else 3)
    assert time.perf_counter() - t0 < 5.0


def test_text_in_a_label_list_is_refused_at_once(tmp_path):
    import time

    path = tmp_path / "owner"
    labels = " ".join(["3"] * 3000 + ["three"] + ["1"] * 100)
    path.write_text("FoamFile { version 2.0; format ascii; class labelList; object owner; }\n"
                    f"3101\n(\n{labels}\n)\n")
    t0 = time.perf_counter()
    with pytest.raises(CaseFileError, match="owner: entry 3000 holds 'three', not a label"):
        read_list(path)
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("line, word", [('#include "/etc/passwd"', "#include"), ("#codeStream { }", "#codeStream"),
                                        ("#calc \"1+2\";", "#calc"), ("x $internalField;", "$internalField")])
def test_foam_directives_are_refused_not_skipped(tmp_path, line, word):
    path = tmp_path / "m"
    write_field(path, np.ones(4), BND, DIM, binary=False)
    text = path.read_text()
    path.write_text(line + "\n" + text)
    with pytest.raises(CaseFileError, match=rf"m: line 1: '{re.escape(word)}' .*not supported"):
        read_field(path, 4)
    d = tmp_path / "transportProperties"
    d.write_text(f"FoamFile {{ format ascii; class dictionary; object t; }}\n{line}\nDT 1;\n")
    with pytest.raises(CaseFileError, match=rf"transportProperties: line 2: '{re.escape(word)}'"):
        read_dict(d)


def test_binary_fields_are_not_mistaken_for_directives(tmp_path):
    """Binary data may hold '#' or '$' after a newline: only the text is checked."""
    path = tmp_path / "m"
    values = np.frombuffer(b"\n#include$x" * 8, dtype=np.float64).copy()  # 88 bytes: 11 doubles
    values = np.abs(np.nan_to_num(values, nan=1.0, posinf=1.0, neginf=1.0))
    write_field(path, values, BND, DIM)
    got, _ = read_field(path, len(values))
    np.testing.assert_array_equal(got, values)
