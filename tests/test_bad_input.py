"""Bad input and faults, tried as a new user would: each gives exit 2, one clear line naming the
file or key, no traceback, no hang (each is refused within 5 s of the command starting, after
Python's start), and every file of the case exactly as it was.

Each fault is applied to a fresh copy of a small case; the command is the real CLI in a
subprocess. The faults are grouped by what the issue lists: set-up values (--set), case files
(set-up, fields, polyMesh, controlDict, transportProperties, run tables), paths and names, times,
exports, init and sweep options."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

SMALL = ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05", "control.duration=2", "control.write_interval=1",
         "targets.count=100"]
UNIJE_SMALL = ["mesh.fvm_cell_size=250", "mesh.fem_size=500", "control.duration=60", "control.write_interval=30",
               "mission.delay=0", "targets.count=100", "flow.duration=600"]
LIMIT_S = 5.0  # a refusal takes at most this long, after the interpreter and imports (measured apart)


def es(*args, cwd=None, timeout=120):
    env = {"COLUMNS": "200", "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root")}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "ergosearch.cli", *map(str, args)], capture_output=True, text=True,
                         cwd=cwd, env=env, timeout=timeout)
    out.seconds = time.perf_counter() - t0
    return out


@pytest.fixture(scope="session")
def startup() -> float:
    """The seconds the CLI takes to start and print its help (Python, numpy, scipy, numba): the part
    of every refusal that is not the refusal."""
    return min(es("--help").seconds for _ in range(2))


def files_of(root: Path) -> dict[str, bytes]:
    """Every file under root but the lock's own bookkeeping and constant/cache (derived from the
    inputs and keyed by their hash: a valid but hopeless flow is cached before the run refuses it)."""
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != ".ergosearch.lock" and "cache" not in p.relative_to(root).parts[:2]}


@pytest.fixture(scope="module")
def cavity(tmp_path_factory) -> Path:
    """A small cavity case that has run (time directories, tables, states)."""
    root = tmp_path_factory.mktemp("bad")
    assert es("init", "cavity", root / "c", *[a for kv in SMALL for a in ("--set", kv)]).returncode == 0
    assert es("run", root / "c").returncode == 0
    return root / "c"


@pytest.fixture(scope="module")
def unije(tmp_path_factory) -> Path:
    """A coarse Unije case (a position on Earth) that has run."""
    root = tmp_path_factory.mktemp("bad-unije")
    out = es("init", "unije", root / "u", *[a for kv in UNIJE_SMALL for a in ("--set", kv)])
    assert out.returncode == 0, out.stderr
    assert es("run", root / "u").returncode == 0
    return root / "u"


def check_refused(out, case: Path | None, before: dict, named: list[str], startup: float) -> None:
    text = out.stdout + out.stderr
    assert out.returncode == 2, text[-3000:]
    assert "Traceback" not in text, text[-3000:]
    for part in named:
        assert part in text, f"{part!r} not in: {text[-2000:]}"
    assert out.seconds - startup < LIMIT_S, f"refused after {out.seconds:.1f} s"
    if case is not None:
        assert files_of(case) == before, "a file of the case changed"


def _field(cls: str, kind: str, body: str, n: int, dims: str = "[0 -2 0 0 0 0 0]") -> str:
    return (f"FoamFile {{ version 2.0; format ascii; class {cls}; object x; }}\ndimensions {dims};\n"
            f"internalField {body if not kind else f'nonuniform List<{kind}> {n}({body})'};\n"
            "boundaryField { \".*\" { type zeroGradient; } frontAndBack { type empty; } }\n")


def n_cells(case: Path) -> int:
    text = (case / "constant/polyMesh/owner").read_text(errors="replace")
    return int(text.split("nCells:")[1].split()[0])


# -- the faults: (name, how to damage the copy (or None), command args after the case, what the message names)

def _write(rel: str, text: str | bytes):
    def damage(case: Path) -> None:
        p = case / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.is_dir():
            shutil.rmtree(p)
        (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return damage


def _edit(rel: str, old: str, new: str):
    def damage(case: Path) -> None:
        p = case / rel
        t = p.read_text(errors="replace")
        assert old in t, f"{old!r} not in {rel}"
        p.write_text(t.replace(old, new, 1))
    return damage


def _remove(rel: str):
    def damage(case: Path) -> None:
        p = case / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return damage


def _mkdir(rel: str):
    def damage(case: Path) -> None:
        p = case / rel
        if p.exists():
            p.unlink()
        p.mkdir()
    return damage


def _m_list(tokens_fn):
    def damage(case: Path) -> None:
        n = n_cells(case)
        (case / "0/m").write_text(_field("volScalarField", "scalar", tokens_fn(n), n))
    return damage


def _u_list(body_fn):
    def damage(case: Path) -> None:
        n = n_cells(case)
        (case / "0/U").write_text(_field("volVectorField", "vector", body_fn(n), n, "[0 1 -1 0 0 0 0]"))
    return damage


def _neighbour_out_of_range(case: Path) -> None:
    p = case / "constant/polyMesh/neighbour"
    lines = p.read_text().split("\n")
    first = next(i for i, ln in enumerate(lines) if ln.strip() == "(") + 1
    lines[first + 3] = "99999999"
    p.write_text("\n".join(lines))


def _points_nan(case: Path) -> None:
    p = case / "constant/polyMesh/points"
    from ergosearch.io.foamio import read_list, write_list

    pts = np.asarray(read_list(p), dtype=float)
    pts[5, 1] = np.nan
    write_list(p, pts, "vectorField", "points", binary=False, location="constant/polyMesh")


def _face_without_area(case: Path) -> None:
    from ergosearch.io.foamio import read_faces

    p = case / "constant/polyMesh/faces"
    off, fp = read_faces(p)
    f = len(off) - 3
    fp[off[f]:off[f + 1]] = fp[off[f]]
    rows = [f"{off[k + 1] - off[k]}({' '.join(map(str, fp[off[k]:off[k + 1]]))})" for k in range(len(off) - 1)]
    p.write_text("FoamFile { version 2.0; format ascii; class faceList; object faces; }\n"
                 f"{len(rows)}\n(\n" + "\n".join(rows) + "\n)\n")


def _state_npz_cut(case: Path) -> None:  # every written state broken: nothing left to resume from
    for d in case.iterdir():
        npz = d / "uniform/state.npz"
        if d.name != "0" and npz.is_file():
            npz.write_bytes(npz.read_bytes()[:100])


def _metrics_cut_to_header(case: Path) -> None:
    p = case / "postProcessing/metrics.csv"
    p.write_text(p.read_text().splitlines()[0] + "\n")


RUN = [
    # set-up values given with --set
    ("dt zero", None, ["--set", "control.dt=0"], ["control.dt"]),
    ("dt text", None, ["--set", "control.dt=abc"], ["control.dt", "abc"]),
    ("dt negative", None, ["--set", "control.dt=-0.2"], ["control.dt"]),
    ("duration below dt", None, ["--set", "control.duration=0.01"], ["control.duration"]),
    ("agents zero", None, ["--set", "agents.count=0"], ["agents.count"]),
    ("agents text", None, ["--set", "agents.count=many"], ["agents.count"]),
    ("speed inf", None, ["--set", "agents.speed=.inf"], ["agents.speed"]),
    ("turn radius tiny", None, ["--set", "agents.min_turn_radius=1e-300"], ["agents.min_turn_radius"]),
    ("clearance negative", None, ["--set", "agents.clearance=-1"], ["agents.clearance"]),
    ("no target areas", None, ["--set", "targets.areas=[]"], ["targets.areas"]),
    ("zero targets", None, ["--set", "targets.count=0"], ["targets.count"]),
    ("scheme unknown", None, ["--set", "transport.scheme=fast"], ["transport.scheme", "fast"]),
    ("potential unknown", None, ["--set", "control.potential=double"], ["control.potential"]),
    ("unknown key", None, ["--set", "agents.colour=red"], ["agents.colour"]),
    ("unknown section", None, ["--set", "weather.wind=3"], ["weather"]),
    ("set without =", None, ["--set", "agents.count"], ["expected key=value"]),
    ("method unknown", None, ["--method", "random"], ["random"]),
    ("alpha zero", None, ["--set", "control.alpha=0"], ["control.alpha"]),
    ("D negative", None, ["--set", "transport.D=-1"], ["transport.D"]),
    ("D huge", None, ["--set", "transport.D=1e300"], ["substeps", "diffusion D"]),
    ("flow scale huge", None, ["--set", "flow.scale=1e300"], ["flow.scale"]),
    ("sensor radius text", None, ["--set", "agents.sensor.radius=wide"], ["agents.sensor.radius"]),
    # the set-up file
    ("setup empty", _write("constant/search.yaml", ""), [], ["search.yaml", "empty"]),
    ("setup missing", _remove("constant/search.yaml"), [], ["search.yaml", "missing"]),
    ("setup random bytes", _write("constant/search.yaml", bytes(range(256)) * 4), [], ["search.yaml"]),
    ("setup not yaml", _write("constant/search.yaml", "agents: {count: 3\n"), [], ["search.yaml", "line"]),
    ("setup a folder", _mkdir("constant/search.yaml"), [], ["search.yaml"]),
    ("setup a list", _write("constant/search.yaml", "- 1\n- 2\n"), [], ["search.yaml"]),
    ("setup value text", _edit("constant/search.yaml", "count: 3", "count: three"), [], ["agents.count", "three"]),
    # fields
    ("m0 missing", _remove("0/m"), [], ["0/m", "missing"]),
    ("m0 uniform text", _write("0/m", _field("volScalarField", "", "uniform abc", 0)), [], ["0/m"]),
    ("m0 word in list", _m_list(lambda n: " ".join(["1"] * (n // 2) + ["abc"] + ["1"] * (n - n // 2 - 1))), [],
     ["0/m", "holds 'abc'"]),
    ("m0 short list", _m_list(lambda n: " ".join(["1"] * (n - 5))), [], ["0/m", "ends before"]),
    ("m0 zero", _write("0/m", _field("volScalarField", "", "uniform 0", 0)), [], ["0/m", "integral of m0"]),
    ("m0 overflow", _write("0/m", _field("volScalarField", "", "uniform 1e308", 0)), [], ["0/m", "normalise m0"]),
    ("m0 negative", _write("0/m", _field("volScalarField", "", "uniform -1", 0)), [], ["0/m", ">= 0"]),
    ("m0 include", _edit("0/m", "FoamFile", '#include "/etc/passwd"\nFoamFile'), [], ["0/m", "#include", "not supported"]),
    ("m0 codeStream", _edit("0/m", "FoamFile", "#codeStream { code #{ system(\"true\"); #}; }\nFoamFile"), [],
     ["0/m", "#codeStream"]),
    ("m0 a folder", _mkdir("0/m"), [], ["0/m"]),
    ("U missing", _remove("0/U"), [], ["0/U"]),
    ("U two components", _u_list(lambda n: " ".join(["(1 2)"] * n)), [], ["0/U", "group of 3"]),
    ("U text", _u_list(lambda n: " ".join(["(1 2 x)"] * n)), [], ["0/U", "holds 'x'"]),
    ("U macro", _write("0/U", _field("volVectorField", "", "uniform $speed", 0, "[0 1 -1 0 0 0 0]")), [],
     ["0/U", "$speed"]),
    ("U huge", _write("0/U", _field("volVectorField", "", "uniform (1e300 0 0)", 0, "[0 1 -1 0 0 0 0]")), [],
     ["substeps", "0/U"]),
    # transportProperties
    ("DT huge", _write("constant/transportProperties", "FoamFile { format ascii; class dictionary; object t; }\n"
                                                        "DT 1e300;\n"), [], ["substeps", "diffusion D"]),
    ("DT text", _write("constant/transportProperties", "FoamFile { format ascii; class dictionary; object t; }\n"
                                                        "DT abc;\n"), [], ["transportProperties", "DT"]),
    ("DT missing", _write("constant/transportProperties", "FoamFile { format ascii; class dictionary; object t; }\n"
                                                           "nu 1;\n"), [], ["transportProperties", "DT"]),
    ("DT negative", _write("constant/transportProperties", "FoamFile { format ascii; class dictionary; object t; "
                                                            "}\nDT -2;\n"), [], ["transportProperties", "DT"]),
    ("DT calc", _write("constant/transportProperties", "FoamFile { format ascii; class dictionary; object t; }\n"
                                                        "#calc \"2*3\";\nDT 1;\n"), [], ["transportProperties", "#calc"]),
    # polyMesh
    ("owner text", _edit("constant/polyMesh/owner", "\n(\n0\n", "\n(\nzero\n"), [], ["owner", "'zero'"]),
    ("owner missing", _remove("constant/polyMesh/owner"), [], ["owner", "missing"]),
    ("neighbour out of range", _neighbour_out_of_range, [], ["neighbour", "entry 3"]),
    ("point NaN", _points_nan, [], ["points", "point 5"]),
    ("face without area", _face_without_area, [], ["faces", "no area"]),
    ("boundary missing", _remove("constant/polyMesh/boundary"), [], ["boundary"]),
    ("faces garbage", _write("constant/polyMesh/faces", "FoamFile { format ascii; class faceList; object faces; }\n"
                                                         "3\n(\n4(0 1 2 3)\n4(a b c d)\n4(0 1 2 3)\n)\n"), [],
     ["faces"]),
    # controlDict: the one source of truth for times
    ("deltaT zero", _edit("system/controlDict", "deltaT 0.02;", "deltaT 0;"), [], ["controlDict", "deltaT"]),
    ("endTime text", _edit("system/controlDict", "endTime 2.0;", "endTime soon;"), [], ["controlDict", "endTime"]),
    ("endTime other", _edit("system/controlDict", "endTime 2.0;", "endTime 5;"), [], ["controlDict", "endTime 5",
                                                                                       "control.duration"]),
    ("writeInterval other", _edit("system/controlDict", "writeInterval 1.0;", "writeInterval 7;"), [],
     ["controlDict", "writeInterval"]),
    ("controlDict missing", _remove("system/controlDict"), [], ["controlDict", "missing"]),
    # the run's own files, on resume
    ("metrics a folder", _mkdir("postProcessing/metrics.csv"), [], ["metrics.csv"]),
    ("every state broken", _state_npz_cut, [], ["no written time can be resumed", "--restart"]),
    ("metrics without rows", _metrics_cut_to_header, [], ["metrics.csv", "--restart"]),
    ("changed dt on resume", None, ["--set", "control.dt=0.1"], ["control.dt: started with 0.2", "--restart"]),
    ("changed method on resume", None, ["--method", "static"], ["control.method: started with dynamic"]),
]


def _resumable(case: Path) -> None:
    """Cut the finished copy back to its first second (a run stopped part-way), before the damage."""
    for d in list(case.iterdir()):
        try:
            t = float(d.name)
        except ValueError:
            continue
        if t > 1.0 + 1e-9:
            shutil.rmtree(d)
    for name in ("metrics.csv", "agents.csv", "timing.csv"):
        p = case / "postProcessing" / name
        lines = p.read_text().splitlines(keepends=True)
        p.write_text(lines[0] + "".join(ln for ln in lines[1:] if float(ln.split(",")[0]) <= 1.0 + 1e-9))


@pytest.mark.parametrize("name, damage, args, named", RUN, ids=[r[0] for r in RUN])
def test_run_refuses(cavity, tmp_path, startup, name, damage, args, named):
    case = tmp_path / "c"
    shutil.copytree(cavity, case)
    _resumable(case)
    if damage is not None:
        damage(case)
    before = files_of(case)
    check_refused(es("run", case, *args), case, before, named, startup)


OTHER = [
    ("run no case", lambda root: (["run", root / "none"], None), ["none", "no such case folder"]),
    ("run a file", lambda root: (["run", root / "file.txt"], None), ["file.txt"]),
    ("report brackets in path", lambda root: (["report", root / "X[/b]"], None), ["X[/b]"]),
    ("report no case", lambda root: (["report", root / "none"], None), ["none"]),
    ("init unknown template", lambda root: (["init", "harbour", root / "n"], root / "n"), ["harbour"]),
    ("init exists", lambda root: (["init", "cavity", root / "file.txt"], None), ["exists", "--force"]),
    ("init cell size tiny", lambda root: (["init", "cavity", root / "n", "--set", "mesh.fvm_cell_size=1e-5"],
                                          root / "n"), ["mesh.fvm_cell_size", "cells"]),
    ("init set brackets", lambda root: (["init", "cavity", root / "n", "--set", "agents[0]=1"], root / "n"),
     ["agents[0]"]),
    ("init crs unknown", lambda root: (["init", "unije", root / "n", "--set", "domain.crs=EPSG:999999"], root / "n"),
     ["domain.crs", "EPSG:999999"]),
    ("init crs geographic", lambda root: (["init", "unije", root / "n", "--set", "domain.crs=EPSG:4326"], root / "n"),
     ["domain.crs", "not a projected CRS in metres"]),
    ("init coastline a folder", lambda root: (["init", "unije", root / "n", "--set", f"domain.coastline={root}"],
                                              root / "n"), ["coastline"]),
    ("init coastline NaN", lambda root: (["init", "unije", root / "n", "--set",
                                          f"domain.coastline={root / 'nan.geojson'}"], root / "n"), ["nan.geojson"]),
    ("sweep lambdas text", lambda root: (["sweep", "--root", root / "sw", "--lambdas", "a,b"], root / "sw"),
     ["--lambdas"]),
    ("sweep methods unknown", lambda root: (["sweep", "--root", root / "sw", "--methods", "fast"], root / "sw"),
     ["--methods"]),
]


@pytest.mark.parametrize("name, make, named", OTHER, ids=[o[0] for o in OTHER])
def test_commands_refuse(tmp_path, startup, name, make, named):
    (tmp_path / "file.txt").write_text("not a case\n")
    (tmp_path / "nan.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [
            [[14.2, 44.6], [14.3, float("nan")], [14.3, 44.7], [14.2, 44.6]]]}}]}).replace("NaN", "NaN"))
    args, dest = make(tmp_path)
    before = files_of(tmp_path)
    out = es(*args)
    check_refused(out, None, {}, named, startup)
    assert files_of(tmp_path) == before, "a file changed"
    if dest is not None:
        assert not Path(dest).exists() or files_of(Path(dest)) == {}


EXPORT = [
    ("spacing negative", ["--spacing", "-5"], ["--spacing"]),
    ("spacing zero", ["--spacing", "0"], ["--spacing"]),
    ("spacing tiny", ["--spacing", "0.001"], ["--spacing", "grid points"]),
]


@pytest.mark.parametrize("name, args, named", EXPORT, ids=[e[0] for e in EXPORT])
def test_export_refuses_and_keeps_the_good_files(unije, tmp_path, startup, name, args, named):
    case = tmp_path / "u"
    shutil.copytree(unije, case)
    before = files_of(case)
    assert "postProcessing/m.nc" in before
    check_refused(es("export", case, *args), case, before, named, startup)


def test_export_of_a_case_without_a_position_on_earth_is_refused(cavity, tmp_path, startup):
    case = tmp_path / "c"
    shutil.copytree(cavity, case)
    before = files_of(case)
    check_refused(es("export", case), case, before, ["geojson"], startup)


def test_a_truncated_flux_cache_is_rebuilt_not_fatal(cavity, tmp_path):
    """The docs promise a rebuild of constant/cache: a cut file is a cache miss, not an error."""
    case = tmp_path / "c"
    shutil.copytree(cavity, case)
    cache = case / "constant/cache/fluxes.npz"
    data = cache.read_bytes()
    cache.write_bytes(data[: len(data) // 3])
    out = es("run", case, "--restart")
    assert out.returncode == 0, out.stderr[-2000:]
    assert cache.read_bytes() == data  # rebuilt, the same


def test_the_suite_covers_at_least_sixty_faults():
    assert len(RUN) + len(OTHER) + len(EXPORT) + 1 >= 60
