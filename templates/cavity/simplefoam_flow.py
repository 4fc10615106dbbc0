# SPDX-License-Identifier: GPL-3.0-or-later
"""Compute the paper's cavity flow with real OpenFOAM and keep it as template data.

    python templates/cavity/simplefoam_flow.py [--iterations 8000] [--work DIR]   (or: make cavity-flow)

The flow of scenario 1 (SPEC): steady lid-driven cavity flow round the obstacle, simpleFoam with
the k-omega SST model, lid (y = 1) at 2e-2 m/s in +x, nu = 1e-6 m^2/s (Re = 2e4), no slip on every
other wall and on the obstacle, zero-gradient pressure (pRefCell 0), wall functions as in
OpenFOAM's pitzDaily tutorial. It runs on the template's own finite-volume mesh (250 x 250 cells
minus the obstacle), with the y = 1 wall faces as a patch `lid`.

Written beside this script:
- `simplefoam_U.npz`: the converged cell velocities (m/s, unscaled) and the lattice they sit on
  (x0, y0, h, nx, ny, i, j of each cell), read by `init cavity` (flow.kind simplefoam), which
  interpolates them onto the case's own mesh and scales them to flow.mean_speed;
- `simplefoam_U.SOURCE.md`: the provenance (solver, version, settings, iterations, residuals).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import re
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))  # the source checkout

from ergosearch.case.openfoam import run  # noqa: E402
from ergosearch.case.rules import domain_from_settings  # noqa: E402
from ergosearch.case.settings import validate  # noqa: E402
from ergosearch.case.templates import template_settings  # noqa: E402
from ergosearch.io.foamio import read_field, write_dict, write_field  # noqa: E402
from ergosearch.mesh.fvmesh import FvMesh, Patch, infer_grid, structured_mesh, write_polymesh  # noqa: E402

LID_SPEED = 2e-2      # m/s
NU = 1e-6             # m^2/s
INTENSITY = 0.05      # turbulence intensity of the lid's scale, for the initial k and omega
MIXING_LENGTH = 0.07  # m, for the initial omega (0.07 L)
OUT_NPZ = HERE / "simplefoam_U.npz"
OUT_NOTE = HERE / "simplefoam_U.SOURCE.md"


def lid_mesh(mesh: FvMesh, y_lid: float) -> FvMesh:
    """The mesh with the faces of patch 'walls' at y = y_lid moved into a patch 'lid' (wall)."""
    walls = next(p for p in mesh.patches if p.name == "walls")
    off, fp = mesh.face_offsets, mesh.face_points
    idx = np.arange(walls.start, walls.start + walls.n)
    yc = np.array([mesh.points[fp[off[f]:off[f + 1]], 1].mean() for f in idx])
    on_lid = np.abs(yc - y_lid) < 1e-9 * max(1.0, abs(y_lid)) + 1e-12
    order = np.concatenate([idx[~on_lid], idx[on_lid]])
    perm = np.arange(mesh.n_faces)
    perm[walls.start:walls.start + walls.n] = order
    faces = [fp[off[f]:off[f + 1]] for f in perm]
    new_off = np.concatenate([[0], np.cumsum([len(f) for f in faces])])
    patches = []
    for p in mesh.patches:
        if p.name == "walls":
            n_lid = int(on_lid.sum())
            patches += [Patch("walls", "wall", p.start, p.n - n_lid), Patch("lid", "wall", p.start + p.n - n_lid, n_lid)]
        else:
            patches.append(p)
    return FvMesh(points=mesh.points, face_offsets=new_off, face_points=np.concatenate(faces), owner=mesh.owner[perm],
                  neighbour=mesh.neighbour, patches=patches)


def write_case(root: Path, mesh: FvMesh, iterations: int) -> None:
    """A simpleFoam case (kOmegaSST) on `mesh` in `root`."""
    write_polymesh(mesh, root / "constant/polyMesh")
    k0 = 1.5 * (INTENSITY * LID_SPEED) ** 2
    w0 = np.sqrt(k0) / (0.09 ** 0.25 * MIXING_LENGTH)
    n = mesh.n_cells

    def bc(wall: dict, lid: dict) -> dict:
        return {p.name: {"type": "empty"} if p.type == "empty" else lid if p.name == "lid" else wall
                for p in mesh.patches}

    write_field(root / "0/U", np.zeros((n, 3)), bc({"type": "noSlip"},
                {"type": "fixedValue", "value": np.array([LID_SPEED, 0.0, 0.0])}), [0, 1, -1, 0, 0, 0, 0], location="0")
    write_field(root / "0/p", np.zeros(n), bc({"type": "zeroGradient"}, {"type": "zeroGradient"}),
                [0, 2, -2, 0, 0, 0, 0], location="0")
    write_field(root / "0/k", np.full(n, k0), bc({"type": "kqRWallFunction", "value": k0},
                {"type": "kqRWallFunction", "value": k0}), [0, 2, -2, 0, 0, 0, 0], location="0")
    write_field(root / "0/omega", np.full(n, w0), bc({"type": "omegaWallFunction", "value": w0},
                {"type": "omegaWallFunction", "value": w0}), [0, 0, -1, 0, 0, 0, 0], location="0")
    write_field(root / "0/nut", np.zeros(n), bc({"type": "nutkWallFunction", "value": 0.0},
                {"type": "nutkWallFunction", "value": 0.0}), [0, 2, -1, 0, 0, 0, 0], location="0")
    write_dict(root / "constant/transportProperties", "transportProperties",
               {"transportModel": "Newtonian", "nu": NU}, location="constant")
    write_dict(root / "constant/turbulenceProperties", "turbulenceProperties",
               {"simulationType": "RAS", "RAS": {"RASModel": "kOmegaSST", "turbulence": True, "printCoeffs": True}},
               location="constant")
    write_dict(root / "system/controlDict", "controlDict", {
        "application": "simpleFoam", "startFrom": "latestTime", "startTime": 0, "stopAt": "endTime",
        "endTime": iterations, "deltaT": 1, "writeControl": "timeStep", "writeInterval": min(500, iterations), "purgeWrite": 2,
        "writeFormat": "ascii", "writePrecision": 12, "writeCompression": False, "timeFormat": "general",
        "timePrecision": 8, "runTimeModifiable": False}, location="system")
    write_dict(root / "system/fvSchemes", "fvSchemes", {
        "ddtSchemes": {"default": "steadyState"},
        "gradSchemes": {"default": ("Gauss", "linear")},
        "divSchemes": {"default": "none", "div(phi,U)": ("bounded", "Gauss", "linearUpwind", "grad(U)"),
                       "div(phi,k)": ("bounded", "Gauss", "limitedLinear", 1),
                       "div(phi,omega)": ("bounded", "Gauss", "limitedLinear", 1),
                       "div((nuEff*dev2(T(grad(U)))))": ("Gauss", "linear")},
        "laplacianSchemes": {"default": ("Gauss", "linear", "corrected")},
        "interpolationSchemes": {"default": "linear"},
        "snGradSchemes": {"default": "corrected"},
        "wallDist": {"method": "meshWave"}}, location="system")
    write_dict(root / "system/fvSolution", "fvSolution", {
        "solvers": {"p": {"solver": "GAMG", "tolerance": 1e-7, "relTol": 0.1, "smoother": "GaussSeidel"},
                    '"(U|k|omega)"': {"solver": "smoothSolver", "smoother": "symGaussSeidel", "tolerance": 1e-8,
                                      "relTol": 0.1}},
        "SIMPLE": {"nNonOrthogonalCorrectors": 0, "consistent": True, "pRefCell": 0, "pRefValue": 0,
                   "residualControl": {"p": 1e-5, "U": 1e-6, '"(k|omega)"': 1e-5}},
        "relaxationFactors": {"equations": {"U": 0.9, '".*"': 0.9}}}, location="system")


def residuals(log: str) -> dict[str, tuple[float, float]]:
    """(first, last) initial residual of each solved field in a simpleFoam log."""
    out: dict[str, list[float]] = {}
    for name, val in re.findall(r"Solving for (\w+), Initial residual = ([0-9.eE+-]+)", log):
        out.setdefault(name, []).append(float(val))
    return {k: (v[0], v[-1]) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=8000)
    ap.add_argument("--work", type=Path, default=None, help="folder of the OpenFOAM case (default: a temporary one)")
    ap.add_argument("--reuse", action="store_true", help="do not run simpleFoam: read the finished case in --work")
    args = ap.parse_args(argv)
    s = validate(template_settings("cavity"), "cavity template")
    domain = domain_from_settings(s, HERE)
    mesh = structured_mesh(domain, float(s["mesh"]["fvm_cell_size"]))
    grid = infer_grid(mesh)
    y_lid = float(domain.outer.bounds[3])
    work = args.work or Path(tempfile.mkdtemp(prefix="cavity-simplefoam-"))
    t0 = _dt.datetime.now(_dt.UTC)
    if not args.reuse:
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
        write_case(work, lid_mesh(mesh, y_lid), args.iterations)
        print(f"simpleFoam on {mesh.n_cells} cells in {work} (up to {args.iterations} iterations)", flush=True)
        run(work, "simpleFoam > log.simpleFoam 2>&1", timeout=4 * 3600)
    log = (work / "log.simpleFoam").read_text()
    if "End" not in log.splitlines()[-5:] and "End\n" not in log[-200:]:
        print(log[-3000:])
        raise SystemExit("simpleFoam did not finish")
    clock = re.findall(r"ClockTime = ([0-9.]+) s", log)
    seconds = float(clock[-1]) if clock else (_dt.datetime.now(_dt.UTC) - t0).total_seconds()
    times = sorted(float(d.name) for d in work.iterdir() if re.fullmatch(r"[0-9.]+", d.name) and float(d.name) > 0)
    last = times[-1]
    tname = f"{last:g}"
    u, _ = read_field(work / tname / "U", mesh.n_cells, components=3)
    change = ""
    if len(times) > 1:  # how much the field still moves between the last two written iterations
        u_prev, _ = read_field(work / f"{times[-2]:g}" / "U", mesh.n_cells, components=3)
        d = np.linalg.norm(u[:, :2] - u_prev[:, :2], axis=1)
        sp = np.linalg.norm(u[:, :2], axis=1)
        change = (f"- change of U from iteration {times[-2]:g} to {tname}: max {d.max():.2e} m/s "
                  f"({d.max() / sp.max():.1e} of the largest speed), "
                  f"area mean {float(d @ mesh.cell_areas) / float(sp @ mesh.cell_areas):.1e} of the mean speed\n")
    converged = "SIMPLE solution converged" in log
    version = re.search(r"OPENFOAM=(\d+)", log)
    version = f"v{version.group(1)}" if version else "(version not in the log)"
    build = re.search(r"Build\s*:\s*(.+)", log)
    r = residuals(log)
    np.savez_compressed(OUT_NPZ, u=u[:, :2], x0=grid["x0"], y0=grid["y0"], h=grid["h"], nx=grid["nx"], ny=grid["ny"],
                        i=grid["i"], j=grid["j"], lid_speed=LID_SPEED, nu=NU)
    speed = np.linalg.norm(u[:, :2], axis=1)
    ending = ("converged to the residual control (p 1e-5, U 1e-6, k/omega 1e-5)" if converged
              else "stopped at the iteration limit (residual control not reached)")
    mean_speed = float(speed @ mesh.cell_areas / mesh.cell_areas.sum())
    OUT_NOTE.write_text(f"""# simplefoam_U.npz — the cavity flow of scenario 1, computed by real OpenFOAM

Made by `templates/cavity/simplefoam_flow.py` (`make cavity-flow`) on {t0:%Y-%m-%d} in {seconds / 60:.1f} min.

- solver: simpleFoam, OpenFOAM {version} (Debian package `openfoam`{f", build {build.group(1).strip()}" if build else ""}),
  RAS kOmegaSST, steady (SIMPLEC: `consistent yes`, relaxation 0.9)
- mesh: the cavity template's finite-volume mesh, {mesh.n_cells} cells (250 x 250 of 4 mm minus the
  obstacle 0.7..0.8 x 0.2..0.6 m), one cell thick; the y = 1 m wall faces form the patch `lid`
- boundary conditions: lid U = ({LID_SPEED:g}, 0, 0) m/s, every other wall and the obstacle noSlip;
  p zeroGradient (pRefCell 0, pRefValue 0); k kqRWallFunction, omega omegaWallFunction, nut
  nutkWallFunction (as OpenFOAM's pitzDaily); initial k = 1.5 (0.05 U_lid)^2, omega from a
  mixing length of 0.07 m
- nu = {NU:g} m^2/s: Re = U_lid L / nu = {LID_SPEED / NU:.0f}
- schemes: div(phi,U) bounded Gauss linearUpwind, k and omega bounded Gauss limitedLinear 1,
  Gauss linear corrected Laplacians; p GAMG, U/k/omega smoothSolver symGaussSeidel
- iterations: {tname} of at most {args.iterations}; {ending}
- initial residuals (first -> last): {"; ".join(f"{k} {a:.2e} -> {b:.2e}" for k, (a, b) in sorted(r.items()))}
{change}- the field: cell velocities (x, y) in m/s, unscaled; mean speed {mean_speed:.4g} m/s,
  max {float(speed.max()):.4g} m/s. `init cavity` interpolates it onto the case's mesh and scales it
  to flow.mean_speed (the paper: 3e-4 m/s).

Licence: data made by this project, GPL-3.0-or-later like the code.
""")
    print(f"wrote {OUT_NPZ} and {OUT_NOTE}: {tname} iterations, converged {converged}; residuals {r}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
