"""Case folders: build one from a template (atomically), and read one back.

A case is an OpenFOAM case and the whole state of a search (see docs/case-format.md):

    CASE/CASE.foam                 empty, so that ParaView opens the case
    CASE/0/m, 0/U                  m0 (1/m^2) and the flow at t = 0 (m/s)
    CASE/constant/polyMesh/        the finite-volume mesh (one cell thick, front/back 'empty')
    CASE/constant/transportProperties   DT, the diffusion D (m^2/s)
    CASE/constant/search.yaml      the search set-up (human-edited)
    CASE/constant/fem.msh          the FEM triangle mesh (gmsh) for the HEDAC potential
    CASE/constant/flow/<t>/U       flow snapshots of a transient current (if any)
    CASE/constant/coastline.geojson     the coastline of a geojson domain (lon/lat)
    CASE/constant/cache/           derived data (fluxes), rebuilt when its sources change
    CASE/system/controlDict, fvSchemes, fvSolution
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np
import yaml
from foamlib import FoamFile

from . import settings as settings_mod
from .areas import initial_density
from .cfcurrents import currents_on_mesh, read_currents
from .currents import Snapshots, cavity_flow, channel_flow
from .epoch import iso, seconds_since, to_datetime64
from .femmesh import FemMesh, read_msh, triangulate, write_msh
from .flow import FluxReport, imbalance, interpolate_to_faces, project
from .foamio import CaseFileError, read_dict, read_field, write_dict, write_field
from .fvmesh import FvMesh, read_polymesh, structured_mesh, write_polymesh
from .geometry import Domain, Projection, geojson_domain, rectangle_domain
from .mission import resolve_base
from .opendrift import Particles, first_time, in_water, kde_density, read_particles, silverman_bandwidth
from .settings import SettingsError

__all__ = ["TEMPLATES", "template_dir", "template_settings", "build_case", "Case", "time_name",
           "domain_from_settings", "SETUP_FILE", "FEM_FILE"]

TEMPLATES = ("cavity", "unije")
SETUP_FILE = "constant/search.yaml"
FEM_FILE = "constant/fem.msh"
FLOW_DIR = "constant/flow"
CACHE_DIR = "constant/cache"

DIM_M = [0, -2, 0, 0, 0, 0, 0]      # m is a 2-D probability density, 1/m^2
DIM_U = [0, 1, -1, 0, 0, 0, 0]
DIM_DT = [0, 2, -1, 0, 0, 0, 0]

SETUP_HEADER = """\
# ergosearch search set-up. Every key, its unit and default: docs/case-format.md.
# Lengths in metres (or lon/lat degrees where a key says so), times in seconds.
# domain, mesh, flow, transport and targets.areas are used by `ergosearch init`; a run takes
# m0, U and DT from the case files (0/m, 0/U or constant/flow, constant/transportProperties).
"""


def template_dir(name: str) -> Path:
    """The folder of a template, from the installed package or from the source checkout."""
    if name not in TEMPLATES:
        raise SettingsError(f"unknown template {name!r} (available: {', '.join(TEMPLATES)})")
    packaged = Path(str(resources.files("ergosearch"))) / "templates" / name
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[1] / "templates" / name


def template_settings(name: str) -> dict:
    """The raw (unvalidated) set-up mapping of a template."""
    path = template_dir(name) / "template.yaml"
    try:
        return yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise SettingsError(f"{path}: template cannot be read ({exc})") from None


def time_name(t: float) -> str:
    """OpenFOAM's 'general' time directory name of a time in seconds."""
    return f"{t:.10g}"


def domain_from_settings(s: dict, folder: Path, coastline: str | None = None) -> Domain:
    """The water domain the set-up describes; `folder` holds the coastline file of a geojson domain
    (`coastline`, default domain.coastline)."""
    d = s["domain"]
    if d["kind"] == "rectangle":
        return rectangle_domain(d["size"][0], d["size"][1], d["obstacles"], origin=tuple(d["origin"]))
    return geojson_domain(folder / (coastline or d["coastline"]), tuple(d["bbox"]), crs=d["crs"])


def areas_in_metres(s: dict, projection: Projection) -> list[dict]:
    """The target areas with their centres and polygons in metres (converted from lon/lat if so set).
    An area given as a GeoJSON geometry (lon/lat, whatever targets.coordinates says) gets its
    projected geometry under "shape"."""
    from .geojson import area_from_mapping

    areas = [dict(a) for a in s["targets"]["areas"]]
    for i, a in enumerate(areas):
        if a.get("geojson") is not None:
            a["shape"] = projection.transform_geometry(area_from_mapping(a["geojson"], f"targets.areas.{i}.geojson"))
    if s["targets"]["coordinates"] == "lonlat":
        for a in areas:
            if a["centre"] is not None:
                x, y = projection.to_xy(np.array([a["centre"][0]]), np.array([a["centre"][1]]))
                a["centre"] = [float(x[0]), float(y[0])]
            if a["polygon"] is not None:
                p = np.asarray(a["polygon"])
                x, y = projection.to_xy(p[:, 0], p[:, 1])
                a["polygon"] = np.column_stack([x, y]).tolist()
    return areas


def diffusion(s: dict) -> float:
    """D (m^2/s) from the set-up: D if given, else e^2 / (2 t) from a drift error e after a time t, else 0."""
    if s["transport"]["D"] is not None:
        return float(s["transport"]["D"])
    de = s["transport"]["drift_error"]
    if de is not None:
        return float(de["e"]) ** 2 / (2.0 * float(de["t"]))
    return 0.0


def run_diffusion(case_settings: dict, case_D: float, run_settings: dict) -> float:
    """The D (m^2/s) a run uses: the case's DT (transportProperties, `case_D`), unless the run's
    set-up (its --set) asks for another D or drift error than the case's own set-up."""
    d = diffusion(run_settings)
    return d if d != diffusion(case_settings) else case_D


def boundary_m(mesh: FvMesh) -> dict[str, dict]:
    """boundaryField of m: walls zeroGradient, open sea inletOutlet (inflow brings m = 0), empty."""
    out = {}
    for p in mesh.patches:
        if p.type == "empty":
            out[p.name] = {"type": "empty"}
        elif p.type == "wall":
            out[p.name] = {"type": "zeroGradient"}
        else:
            out[p.name] = {"type": "inletOutlet", "inletValue": 0.0, "value": 0.0}
    return out


def boundary_u(mesh: FvMesh) -> dict[str, dict]:
    """boundaryField of U: walls noSlip, open sea zeroGradient, empty."""
    out = {}
    for p in mesh.patches:
        if p.type == "empty":
            out[p.name] = {"type": "empty"}
        elif p.type == "wall":
            out[p.name] = {"type": "noSlip"}
        else:
            out[p.name] = {"type": "zeroGradient"}
    return out


def write_system(root: Path, s: dict) -> None:
    """Write system/controlDict, fvSchemes and fvSolution for the set-up s (scalarTransportFoam, as the paper)."""
    dt = s["control"]["dt"] / (s["transport"]["substeps"] or 10)
    write_dict(root / "system/controlDict", "controlDict", {
        "application": "scalarTransportFoam",
        "startFrom": "latestTime",
        "startTime": 0,
        "stopAt": "endTime",
        "endTime": s["control"]["duration"],
        "deltaT": dt,
        "writeControl": "adjustableRunTime",
        "writeInterval": s["control"]["write_interval"],
        "purgeWrite": 0,
        "writeFormat": "binary",
        "writePrecision": 17,
        "writeCompression": False,
        "timeFormat": "general",
        "timePrecision": 10,
        "runTimeModifiable": False,
    }, location="system")
    write_dict(root / "system/fvSchemes", "fvSchemes", {
        "ddtSchemes": {"default": "Euler"},
        "gradSchemes": {"default": ("Gauss", "linear")},
        "divSchemes": {"default": "none", "div(phi,m)": ("Gauss", "linearUpwind", "grad(m)"),
                       "div(phi,T)": ("Gauss", "linearUpwind", "grad(T)")},
        "laplacianSchemes": {"default": ("Gauss", "linear", "corrected")},
        "interpolationSchemes": {"default": "linear"},
        "snGradSchemes": {"default": "corrected"},
    }, location="system")
    write_dict(root / "system/fvSolution", "fvSolution", {
        "solvers": {'"(m|T)"': {"solver": "PBiCGStab", "preconditioner": "DILU", "tolerance": 1e-14, "relTol": 0}},
        "SIMPLE": {"nNonOrthogonalCorrectors": 0},
    }, location="system")


def write_transport(root: Path, d: float) -> None:
    """constant/transportProperties with DT = d (m^2/s)."""
    write_dict(root / "constant/transportProperties", "transportProperties",
               {"DT": FoamFile.Dimensioned(float(d), DIM_DT, "DT")}, location="constant")


@dataclass
class BuildReport:
    """What `build_case` made: sizes, checks and timings."""

    path: Path
    n_cells: int
    n_fem_nodes: int
    n_fem_triangles: int
    water_area: float          # m^2, FVM
    domain_area: float         # m^2, polygon
    m0_integral: float
    flux: FluxReport | None
    mean_speed: float          # m/s, area mean over snapshots
    max_speed: float           # m/s
    n_snapshots: int
    D: float
    seconds: float
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[tuple[str, str]] = field(default_factory=list)  # (what, text) rows about imported data


def build_case(template: str, dest: str | Path, overrides: list[str] = (), force: bool = False,
               progress: Callable[[str], None] | None = None) -> BuildReport:
    """Write a case from a template with `--set` overrides, into a temporary folder beside `dest`,
    then rename it into place (an existing `dest` is replaced only with `force`)."""
    dest = Path(dest)
    if dest.exists() and not force:
        raise CaseFileError(f"{dest}: exists already (use --force to replace it)")
    tdir = template_dir(template)
    raw = settings_mod.apply_overrides(template_settings(template), list(overrides))
    s = settings_mod.validate(raw, f"{template} template with --set")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.parent / f".{dest.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        report = _build(s, tdir, tmp, dest, progress or (lambda msg: None))
        if dest.exists():
            old = dest.parent / f".{dest.name}.old-{os.getpid()}"
            dest.rename(old)
            tmp.rename(dest)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(dest)
        (dest / f"{dest.name}.foam").touch()
        (dest / f"{tmp.name}.foam").unlink(missing_ok=True)
        report.path = dest
        return report
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _build(s: dict, tdir: Path, root: Path, dest: Path, say: Callable[[str], None]) -> BuildReport:
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str, t0: float) -> float:
        t1 = time.perf_counter()
        timings[name] = t1 - t0
        return t1

    t = t_start
    (root / "constant").mkdir(parents=True)
    say("domain")
    if s["domain"]["kind"] == "geojson":
        given = Path(s["domain"]["coastline"]).expanduser()
        src = given if given.is_absolute() or given.is_file() else tdir / given
        if not src.is_file():
            raise CaseFileError(f"{src}: coastline file is missing (domain.coastline)")
        domain = domain_from_settings(s, src.parent, src.name)  # errors name the user's file
        shutil.copyfile(src, root / "constant" / src.name)
        note = src.with_name(src.stem + ".SOURCE.md")
        if note.is_file():
            shutil.copyfile(note, root / "constant" / note.name)
        s["domain"]["coastline"] = src.name
    else:
        domain = domain_from_settings(s, root / "constant")
    ag = s["agents"]  # a base on land or outside is refused now, not first at run time
    resolve_base(s["mission"]["base"], domain, s["domain"]["kind"] == "geojson",
                 2 * ag["min_turn_radius"] + ag["clearance"])
    notes: list[tuple[str, str]] = []
    flow_src = _copy_input(s, "flow", "file", tdir, root) if s["flow"]["kind"] == "netcdf" else None
    track_src = _copy_input(s, "targets", "file", tdir, root) if s["targets"]["source"] == "opendrift" else None
    grid = read_currents(flow_src) if flow_src is not None else None
    epoch = _loss_epoch(s, track_src, grid)
    if epoch is not None:
        notes.append(("loss of the targets (t = 0)", iso(epoch)))
    t = lap("domain", t)
    say("finite-volume mesh")
    fvm = structured_mesh(domain, s["mesh"]["fvm_cell_size"])
    write_polymesh(fvm, root / "constant/polyMesh")
    t = lap("fvm mesh", t)
    say("FEM mesh (gmsh)")
    fem = triangulate(domain, s["mesh"]["fem_size"])
    write_msh(fem, root / FEM_FILE)
    t = lap("fem mesh", t)

    say("flow")
    kind = s["flow"]["kind"]
    snaps: Snapshots | None = None
    if kind == "cavity":
        u0 = cavity_flow(fvm, fem, s["flow"]["mean_speed"], walls=domain.outer_patch)
        snaps = Snapshots(np.array([0.0]), u0[None])
    elif kind == "channel":
        f = s["flow"]
        snaps = channel_flow(fvm, f["speed"], f["max_speed"], f["heading_start"], f["heading_end"], f["speed_variation"],
                             f["duration"], f["snapshot_interval"])
    elif kind == "netcdf":
        snaps, crep = currents_on_mesh(grid, fvm, domain.projection, epoch, float(s["control"]["duration"]))
        notes.append(("currents", str(crep)))
    else:
        snaps = Snapshots(np.array([0.0]), np.zeros((1, fvm.n_cells, 3)))
    bu = boundary_u(fvm)
    write_field(root / "0/U", snaps.velocity[0], bu, DIM_U, location="0")
    if len(snaps.times) > 1:
        for tk, uk in zip(snaps.times, snaps.velocity):
            write_field(root / FLOW_DIR / time_name(tk) / "U", uk, bu, DIM_U, location=f"{FLOW_DIR}/{time_name(tk)}")
    t = lap("flow", t)

    say("initial probability m0")
    cell_xy = fvm.cell_centres[:, :2]
    if track_src is not None:
        when = target_epoch(s, epoch)
        xy, p, n_land, n_out = particles_in_water(track_src, when, domain)
        h = target_bandwidth(s, xy, fvm)
        m0 = kde_density(xy, cell_xy, fvm.cell_areas, h, where=str(track_src))
        notes.append(("targets", f"{len(xy)} of {p.n_total} particles of {track_src.name} at {iso(when)} "
                                 f"(t = {seconds_since(when, epoch):g} s); dropped: {p.n_inactive} inactive, "
                                 f"{n_land} on land, {n_out} outside the domain"))
        notes.append(("m0", f"kernel density of the particles, bandwidth {h[0]:.4g} x {h[1]:.4g} m"))
    else:
        areas = areas_in_metres(s, domain.projection)
        m0 = initial_density(areas, cell_xy, fvm.cell_areas,
                             where=f"{s['name']} set-up (template and --set): targets.areas")
    write_field(root / "0/m", m0, boundary_m(fvm), DIM_M, location="0")
    d = diffusion(s)
    write_transport(root, d)
    write_system(root, s)
    (root / SETUP_FILE).write_text(settings_mod.dump(s, SETUP_HEADER))
    t = lap("fields", t)

    say("fluxes")
    case = Case(root)
    fluxes, rep = case.fluxes()
    lap("fluxes", t)
    speeds = np.linalg.norm(snaps.velocity[..., :2], axis=2)
    a = fvm.cell_areas
    return BuildReport(path=dest, n_cells=fvm.n_cells, n_fem_nodes=len(fem.points), n_fem_triangles=len(fem.triangles),
                       water_area=float(a.sum()), domain_area=float(domain.water.area),
                       m0_integral=float(np.dot(m0, a)), flux=rep, mean_speed=float((speeds @ a).mean() / a.sum()),
                       max_speed=float(speeds.max()), n_snapshots=len(snaps.times), D=d,
                       seconds=time.perf_counter() - t_start, timings=timings, notes=notes)


def _copy_input(s: dict, section: str, key: str, tdir: Path, root: Path) -> Path:
    """Copy the data file of `section.key` into constant/ (under its own name, made unique) and record
    the bare name in the set-up; the source path is absolute, relative to the current folder, or a
    template file. Returns the source path."""
    given = Path(s[section][key]).expanduser()
    src = given if given.is_absolute() or given.is_file() else tdir / given
    if not src.is_file():
        raise CaseFileError(f"{src}: file is missing ({section}.{key})")
    name = src.name
    if (root / "constant" / name).exists():
        name = f"{section}-{name}"
    shutil.copyfile(src, root / "constant" / name)
    s[section][key] = name
    return src


def _loss_epoch(s: dict, track: Path | None, grid) -> np.datetime64 | None:
    """The loss of the targets: mission.loss_time, else the first time of the trajectory file, else of
    the current file; written back into the set-up. None when nothing gives one."""
    m = s["mission"]
    if m["loss_time"] is not None:
        return to_datetime64(m["loss_time"])
    epoch = None
    if track is not None:
        epoch = first_time(track)
    elif grid is not None and grid.times is not None:
        epoch = grid.times[0]
    if epoch is not None:
        m["loss_time"] = iso(epoch)
    return epoch


def target_epoch(s: dict, epoch: np.datetime64 | None) -> np.datetime64:
    """When the targets of an OpenDrift file are taken: targets.time, else the loss + mission.delay."""
    if s["targets"]["time"] is not None:
        return to_datetime64(s["targets"]["time"])
    if epoch is None:
        raise SettingsError("mission.loss_time: unknown; set it (or targets.time) for the trajectory file")
    return np.datetime64(epoch, "ns") + np.timedelta64(int(round(float(s["mission"]["delay"]) * 1e9)), "ns")


def particles_in_water(path: Path, when: np.datetime64, domain: Domain) -> tuple[np.ndarray, Particles, int, int]:
    """The particles of a trajectory file at `when` in the water (K,2) m; the file's particles; numbers
    dropped on land and outside the box. CaseFileError if none is left."""
    p = read_particles(path, when)
    xy, n_land, n_out = in_water(p, domain)
    if len(xy) == 0:
        raise CaseFileError(f"{path}: no particle in the water at {iso(when)}: of {p.n_total}, {p.n_inactive} inactive, "
                            f"{n_land} on land, {n_out} outside the domain")
    return xy, p, n_land, n_out


def target_bandwidth(s: dict, xy: np.ndarray, mesh: FvMesh) -> tuple[float, float]:
    """The KDE bandwidth (m, per axis): targets.bandwidth, or Silverman's rule, at least one cell."""
    if s["targets"]["bandwidth"] is not None:
        b = float(s["targets"]["bandwidth"])
        return b, b
    return silverman_bandwidth(xy, float(np.sqrt(np.mean(mesh.cell_areas))))


def _digest(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(str(p.name).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


class Case:
    """A case folder read back: set-up, meshes, m0, flow, D and the derived fluxes (cached)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise CaseFileError(f"{self.path}: no such case folder")

    @cached_property
    def settings(self) -> dict:
        return settings_mod.load(self.path / SETUP_FILE)

    @cached_property
    def mesh(self) -> FvMesh:
        return read_polymesh(self.path / "constant/polyMesh")

    @cached_property
    def fem(self) -> FemMesh:
        return read_msh(self.path / FEM_FILE)

    @cached_property
    def m0(self) -> np.ndarray:
        """m at t = 0 (C,), 1/m^2; nonnegative and finite."""
        m, _ = read_field(self.path / "0/m", self.mesh.n_cells, nonnegative=True)
        return m

    @cached_property
    def D(self) -> float:
        """Diffusion DT from constant/transportProperties, m^2/s."""
        path = self.path / "constant/transportProperties"
        data = read_dict(path)
        if "DT" not in data:
            raise CaseFileError(f"{path}: no DT entry (the diffusion of m, m^2/s)")
        dt = data["DT"]
        value = getattr(dt, "value", dt)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise CaseFileError(f"{path}: DT must be a number (m^2/s), got {dt!r}") from None
        if not np.isfinite(value) or value < 0:
            raise CaseFileError(f"{path}: DT must be >= 0 m^2/s, got {value}")
        return value

    @property
    def projects_flow(self) -> bool:
        """flow.project of the set-up (True when the case has no set-up file)."""
        return bool(self.settings["flow"]["project"]) if (self.path / SETUP_FILE).is_file() else True

    @cached_property
    def epoch(self) -> np.datetime64 | None:
        """The loss of the targets (t = 0) as datetime64 UTC, from mission.loss_time; None if unknown."""
        lt = self.settings["mission"]["loss_time"]
        return to_datetime64(lt) if lt is not None else None

    @cached_property
    def particles(self) -> tuple[np.ndarray, float]:
        """The OpenDrift particles in the water (K,2) m at the targets' time (targets.source opendrift)
        and that time in s from the loss. m0 (0/m) is their density; the search's targets are drawn
        from them (`target_positions`)."""
        s = self.settings
        if s["targets"]["source"] != "opendrift":
            raise SettingsError(f"{self.path / SETUP_FILE}: targets.source is {s['targets']['source']}, not opendrift")
        path = self.path / "constant" / s["targets"]["file"]
        epoch = self.epoch if self.epoch is not None else first_time(path)
        when = target_epoch(s, epoch)
        xy, _, _, _ = particles_in_water(path, when, domain_from_settings(s, self.path / "constant"))
        return xy, float(seconds_since(when, epoch))

    @property
    def targets_time(self) -> float:
        """When m0 and the targets hold, s from the loss: 0 for target areas; for an OpenDrift file the
        time its particles are taken at (targets.time, else mission.delay: the search start)."""
        return self.particles[1] if self.settings["targets"]["source"] == "opendrift" else 0.0

    def target_positions(self, n: int | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
        """Start positions (n,2) m of the simulated targets from the OpenDrift particles in the water at
        `targets_time`: all of them when n is None; else n of them, drawn with `rng` (default seeded
        by targets.seed) without replacement, or every particle and the rest with replacement when n
        exceeds their number."""
        xy = self.particles[0]
        if n is None:
            return xy.copy()
        rng = rng if rng is not None else np.random.default_rng(int(self.settings["targets"]["seed"]))
        if n <= len(xy):
            return xy[rng.choice(len(xy), size=n, replace=False)]
        return np.vstack([xy, xy[rng.choice(len(xy), size=n - len(xy), replace=True)]])

    def flow_sources(self) -> list[tuple[float, Path]]:
        """(time, U file) of the flow: the snapshots of constant/flow, or 0/U alone."""
        fdir = self.path / FLOW_DIR
        if fdir.is_dir():
            items = []
            for sub in fdir.iterdir():
                if (sub / "U").is_file():
                    try:
                        items.append((float(sub.name), sub / "U"))
                    except ValueError:
                        raise CaseFileError(f"{sub}: a flow snapshot folder must be named by its time in s") from None
            if items:
                return sorted(items)
        return [(0.0, self.path / "0/U")]

    def flow_times(self) -> np.ndarray:
        """Times (S,) s of the flow snapshots (without reading their fields)."""
        return np.array([t for t, _ in self.flow_sources()], dtype=float)

    def velocity(self) -> Snapshots:
        """Cell velocities of every flow source, m/s."""
        srcs = self.flow_sources()
        vel = np.stack([read_field(p, self.mesh.n_cells, components=3)[0] for _, p in srcs])
        return Snapshots(np.array([t for t, _ in srcs]), vel)

    def fluxes(self) -> tuple[np.ndarray, FluxReport]:
        """Divergence-free face fluxes (S, F) m^3/s of every flow source, from U interpolated to the
        faces and projected on the mesh; cached in constant/cache, rebuilt when a source changes.
        The report is the worst snapshot's."""
        srcs = self.flow_sources()
        mesh_files = [self.path / "constant/polyMesh" / n for n in ("points", "faces", "owner", "neighbour", "boundary")]
        projected = self.projects_flow
        key = _digest(mesh_files + [p for _, p in srcs]) + ("" if projected else "-unprojected")
        cache = self.path / CACHE_DIR / "fluxes.npz"
        if cache.is_file():
            try:
                with np.load(cache) as z:
                    if str(z["key"]) == key:
                        return z["flux"], FluxReport(float(z["before"]), float(z["after"]), float(z["max_flux"]))
            except (OSError, KeyError, ValueError):
                pass  # a broken cache is rebuilt
        vel = self.velocity()
        out, reps = [], []
        for u in vel.velocity:
            if projected:
                f, rep = project(self.mesh, interpolate_to_faces(self.mesh, u))
            else:
                f = interpolate_to_faces(self.mesh, u)
                b = imbalance(self.mesh, f)
                rep = FluxReport(b, b, float(np.abs(f).max(initial=0.0)))
            out.append(f)
            reps.append(rep)
        flux = np.stack(out)
        worst = FluxReport(max(r.before for r in reps), max(r.after for r in reps), max(r.max_flux for r in reps))
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, key=key, flux=flux, before=worst.before, after=worst.after, max_flux=worst.max_flux)
        tmp.replace(cache)
        return flux, worst
