"""The package's plan kept by its imports: layers in data-flow order, imports only downward, no
circle among the modules, no module over 500 lines, and no side effect on import."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "ergosearch"
# rank of each layer: a module may import from a lower rank, or from its own subpackage
LAYERS = {"runtime": 0, "domain": 0, "io": 1, "mesh": 2, "physics": 3, "case": 4, "search": 5, "products": 6, "report": 7,
          "sweep": 7, "docs": 8, "cli": 8}
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path) -> set[str]:
    """Every ergosearch module `name` imports (at module level or inside functions)."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "ergosearch"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "ergosearch":
                continue
            mods = _modules()
            for a in node.names:  # `from ergosearch.case import settings` imports that module, not the face
                found.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod)
    mods = _modules()
    return {m for m in found if m in mods and m != name}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


MODULES = _modules()
GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_every_module_belongs_to_a_layer():
    unknown = sorted(m for m in MODULES if m != "ergosearch" and _layer(m) not in LAYERS)
    assert not unknown, f"modules outside the layers {sorted(LAYERS)}: {unknown}"


def test_imports_only_go_down():
    upward = []
    for name, deps in GRAPH.items():
        if name == "ergosearch":
            continue
        lay = _layer(name)
        for dep in deps:
            if dep == "ergosearch":
                continue
            other = _layer(dep)
            if other != lay and LAYERS[other] >= LAYERS[lay]:
                upward.append(f"{name} -> {dep}")
    assert not upward, "imports that do not go down a layer:\n" + "\n".join(sorted(upward))


def test_no_circle_among_the_modules():
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for d in sorted(GRAPH[n]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(GRAPH):
        if n not in state:
            visit(n)
    assert not cycles, "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_module_over_500_lines():
    long = {n: len(p.read_text().splitlines()) for n, p in MODULES.items()}
    over = {n: k for n, k in long.items() if k > MAX_LINES}
    assert not over, f"modules over {MAX_LINES} lines (doing two jobs): {over}"


def test_the_layering_check_sees_an_upward_import(tmp_path):
    """The check itself: a physics module that imports the search is reported."""
    bad = tmp_path / "bad.py"
    bad.write_text("from ergosearch.search.loop import Search\n")
    deps = _imports("ergosearch.physics.bad", bad)
    assert deps == {"ergosearch.search.loop"}
    assert LAYERS[_layer("ergosearch.search.loop")] >= LAYERS[_layer("ergosearch.physics.bad")]


@pytest.mark.parametrize("module", ["ergosearch", "ergosearch.physics", "ergosearch.search", "ergosearch.case"])
def test_importing_the_library_changes_nothing_in_the_process(module):
    code = ("import os, sys; before = dict(os.environ); import " + module + "; "
            "changed = {k for k in set(os.environ) | set(before) if os.environ.get(k) != before.get(k)}; "
            "print(sorted(changed))")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OPENBLAS_NUM", "OMP_", "MKL_", "NUMBA_"))}
    env["PYTHONPATH"] = str(PKG.parent)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]", f"import {module} changed the environment: {out.stdout}"


def test_the_loop_names_no_planner_and_no_world():
    """search/loop.py joins the roles through their bases: it imports no module of
    search/planners/ or search/worlds/ (a new planner or world is one new file it never sees)."""
    deps = GRAPH["ergosearch.search.loop"]
    named = sorted(d for d in deps if d.startswith(("ergosearch.search.planners", "ergosearch.search.worlds")))
    assert not named, f"search/loop.py imports {named}"
    assert {"ergosearch.search.planner", "ergosearch.search.world"} <= deps
    source = MODULES["ergosearch.search.loop"].read_text()
    for cls in ("Hedac", "Simulated"):
        assert cls not in source, f"search/loop.py names {cls}"


def test_every_planner_and_world_is_one_registered_module():
    """Each module of search/planners/ (search/worlds/) holds one registered Planner (World)."""
    import ergosearch.search.worlds  # noqa: F401
    from ergosearch.search.planner import PLANNERS
    from ergosearch.search.roles import make_world, planner_names  # noqa: F401  (imports the packages)
    from ergosearch.search.world import WORLDS

    planner_names()
    for folder, registry in (("planners", PLANNERS), ("worlds", WORLDS)):
        files = sorted(p.stem for p in (PKG / "search" / folder).glob("*.py") if p.stem != "__init__")
        owners = sorted(cls.__module__.rsplit(".", 1)[1] for cls in registry.values()
                        if cls.__module__.startswith(f"ergosearch.search.{folder}."))  # tests may add their own
        assert files == owners, f"search/{folder}: modules {files}, registered in {owners}"
