# SPDX-License-Identifier: GPL-3.0-or-later
"""`ergosearch init`: a case folder built from a template with `--set` overrides, atomically.

The case is built in a hidden folder beside the destination, `.es-<hash of the name>-<pid>`, and
renamed into place only if nothing is there (or, with --force, swapped with a case ergosearch wrote:
its constant/search.yaml begins with the header init writes, and every file in it is one ergosearch
writes; anything else is refused, naming it). A later init removes such hidden folders left by an
init that was killed (their pid dead), and puts back a case left aside by an interrupted swap.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
import yaml

from ergosearch.case import settings as settings_mod
from ergosearch.case.foamfiles import DIM_M, DIM_U, boundary_m, boundary_u, write_system, write_transport
from ergosearch.case.folder import Case
from ergosearch.case.layout import LOCK_FILE, CaseLayout, ours_by_name, ours_dir
from ergosearch.case.lock import CaseLock
from ergosearch.case.output import exchange, is_run_temporary, not_ours_in, rename_noreplace, run_time
from ergosearch.case.rules import areas_in_metres, diffusion, domain_from_settings, resolve_base
from ergosearch.case.templates import SHIPPED_FLOW_NOTE, shipped_flow, template_dir, template_settings
from ergosearch.case.trajectory import IN_WATER, drift_start, loss_epoch, target_bandwidth, target_epoch
from ergosearch.domain.areas import initial_density
from ergosearch.domain.epoch import iso, seconds_since
from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.io.cfcurrents import read_currents
from ergosearch.io.foamio import write_field
from ergosearch.io.opendrift import kde_density
from ergosearch.io.safewrite import process_alive
from ergosearch.mesh.femmesh import triangulate, write_msh
from ergosearch.mesh.fvmesh import structured_mesh, write_polymesh
from ergosearch.physics.currents import Snapshots, cavity_flow, channel_flow, currents_on_mesh, lattice_flow
from ergosearch.physics.flow import FluxReport

__all__ = ["SETUP_HEADER", "BuildReport", "build_case", "is_our_case", "not_ours", "check_replaceable"]


SETUP_HEADER = """\
# ergosearch search set-up. Every key, its unit and default: docs/case-format.md.
# Lengths in metres (or lon/lat degrees where a key says so), times in seconds.
# domain, mesh, flow, transport and targets.areas are used by `ergosearch init`; a run takes
# m0, U and DT from the case files (0/m, 0/U or constant/flow, constant/transportProperties).
"""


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
    then rename it into place (an existing `dest` is replaced only with `force`, and only if it is a
    case ergosearch wrote, holding nothing else: `check_replaceable`)."""
    dest = Path(dest)
    try:
        check_replaceable(dest, force)
    except CaseFileError:
        if force and dest.is_dir() and not dest.is_symlink() and is_our_case(dest):
            with CaseLock(dest, "init --force"):  # a run writing into it says so first: its temporaries are not foreign
                pass
        raise
    tdir = template_dir(template)
    raw = settings_mod.apply_overrides(template_settings(template), list(overrides))
    s = settings_mod.validate(raw, f"{template} template with --set")
    dest.parent.mkdir(parents=True, exist_ok=True)
    _clear_stale(dest)
    # replacing a case: hold its lock for the whole build, so that no run writes into it meanwhile
    with CaseLock(dest, "init --force") if dest.is_dir() else contextlib.nullcontext():
        return _build_into(s, tdir, dest, progress, force)


SETUP_FIRST_LINE = SETUP_HEADER.splitlines()[0]
_SWEEP_LINE = "# lambda sweep point "  # the first line of a sweep point's set-up, before SETUP_HEADER
_MAX_LISTED = 5


def is_our_case(path: Path) -> bool:
    """Whether `path` is a case folder written by ergosearch: its constant/search.yaml (a file, not a
    link) begins with the header init (or a sweep's point) writes."""
    setup = CaseLayout(path).setup
    try:
        if path.is_symlink() or setup.is_symlink() or not setup.is_file():
            return False
        with setup.open("rb") as f:
            lines = f.read(4096).decode("utf-8", "replace").splitlines()
    except OSError:
        return False
    lines = lines[1:] if lines and lines[0].startswith(_SWEEP_LINE) else lines
    return bool(lines) and lines[0] == SETUP_FIRST_LINE


def _data_files(path: Path) -> set[str]:
    """The names of the inputs init copied into constant/, as the set-up names them."""
    try:
        s = yaml.safe_load(CaseLayout(path).setup.read_text(errors="replace")[:1_000_000])
    except (OSError, yaml.YAMLError, RecursionError):
        return set()
    names = set()
    for section, key in (("domain", "coastline"), ("flow", "file"), ("targets", "file"), ("leeway", "wind_file")):
        value = s.get(section, {}).get(key) if isinstance(s, dict) and isinstance(s.get(section), dict) else None
        if isinstance(value, str) and value:
            names.add(Path(value).name)
            if section == "domain":
                names.add(Path(value).stem + ".SOURCE.md")
    return names


def not_ours(path: Path, any_inputs: bool = False) -> list[str]:
    """The entries of the case folder `path` that ergosearch did not write (relative paths, a folder
    ending in '/'): files of other names, links, folders of others (time folders by their state).
    `any_inputs`: take any file directly in constant/ as an input init copied (a build cut short)."""
    data = _data_files(path)
    out: list[str] = []

    def walk(folder: Path, rel: PurePosixPath) -> None:
        for e in sorted(folder.iterdir()):
            r = rel / e.name
            if e.is_symlink():
                out.append(str(r))
            elif e.is_dir():
                if len(r.parts) == 1 and e.name != "0" and (run_time(e) is not None or is_run_temporary(e)):
                    out.extend(f"{r}/{x}" for x in not_ours_in(e))
                elif ours_dir(r):
                    walk(e, r)
                else:
                    out.append(f"{r}/")
            elif not (e.is_file() and (ours_by_name(r, data) or (any_inputs and r.parts[:-1] == ("constant",)))):
                out.append(str(r))

    walk(path, PurePosixPath())
    return out


def check_replaceable(dest: Path, force: bool) -> None:
    """Refuse (CaseFileError naming the path) a destination that init may not write: any existing
    one without `force`; with it, a link, a file, or a folder that is not a case ergosearch wrote or
    that holds files ergosearch did not write (they are named). An empty folder may be replaced."""
    if not os.path.lexists(dest):
        return
    if not force:
        raise CaseFileError(f"{dest}: exists already (use --force to replace it)")
    what = "a symbolic link" if dest.is_symlink() else None if dest.is_dir() else "a file"
    if what:
        raise CaseFileError(f"{dest}: {what}, not a case folder; init --force replaces only a case ergosearch wrote")
    if all(e.name == LOCK_FILE and e.is_file() and not e.is_symlink() for e in dest.iterdir()):
        return  # empty, but for the lock init itself holds on it
    if not is_our_case(dest):
        raise CaseFileError(f"{dest}: not a case ergosearch wrote (no {CaseLayout(dest).setup.relative_to(dest)} "
                            "with the header init writes); init --force replaces only its own cases: move it away")
    foreign = not_ours(dest)
    if foreign:
        more = f" and {len(foreign) - _MAX_LISTED} more" if len(foreign) > _MAX_LISTED else ""
        raise CaseFileError(f"{dest}: holds files ergosearch did not write ({', '.join(foreign[:_MAX_LISTED])}{more}); "
                            "init --force replaces only what it wrote: move them out of the case first")
    locked = _unremovable(dest)
    if locked is not None:
        raise CaseFileError(f"{locked}: cannot be emptied (Permission denied), so init --force could not remove the "
                            "old case: make it writable or move the case away")


def _unremovable(dest: Path) -> Path | None:
    """The first folder of the case `dest` (itself, its parent, or one inside) whose entries this
    process may not remove, or None: checked before a swap, so that the old case never stays behind.
    On a read-only file system the first write says so, naming the case."""
    if os.statvfs(dest).f_flag & os.ST_RDONLY:
        return None
    for folder in (dest.parent, dest):
        if not os.access(folder, os.W_OK | os.X_OK):
            return folder
    for root, dirs, _ in os.walk(dest):
        for d in dirs:
            sub = Path(root) / d
            if not sub.is_symlink() and not os.access(sub, os.W_OK | os.X_OK):
                return sub
    return None


def _temporary(dest: Path, old: bool = False) -> Path:
    """The hidden folder beside `dest` that this process builds it in (short: any legal name works)."""
    digest = hashlib.sha1(os.fsencode(dest.name)).hexdigest()[:8]
    return dest.parent / f".es-{digest}-{os.getpid()}{'.old' if old else ''}"


def _clear_stale(dest: Path) -> None:
    """Remove the temporaries an init of `dest` left when it was killed (its pid dead, the name its
    own pattern, the contents a case's); a case left aside by an interrupted swap goes back in place."""
    digest = hashlib.sha1(os.fsencode(dest.name)).hexdigest()[:8]
    ours = re.compile(rf"\.es-{digest}-(\d+)(\.old)?|{re.escape('.' + dest.name)}\.(?:tmp|old)-(\d+)")
    for e in dest.parent.iterdir():
        m = ours.fullmatch(e.name)
        if m is None or e.is_symlink() or not e.is_dir() or process_alive(int(m.group(1) or m.group(3))):
            continue
        aside = m.group(2) is not None or e.name.startswith(f".{dest.name}.old-")
        if aside and not os.path.lexists(dest) and is_our_case(e):
            rename_noreplace(e, dest)
        elif not not_ours(e, any_inputs=True):
            shutil.rmtree(e, ignore_errors=True)


def _build_into(s: dict, tdir: Path, dest: Path, progress: Callable[[str], None] | None, force: bool) -> BuildReport:
    tmp = _temporary(dest)
    shutil.rmtree(tmp, ignore_errors=True)  # a dead process's of the same pid
    try:
        report = _build(s, tdir, tmp, dest, progress or (lambda msg: None))
        (tmp / CaseLayout(dest).foam_file.name).touch()
        if force and os.path.lexists(dest):
            check_replaceable(dest, force=True)  # again, under the lock: nothing of anyone else's went in
            exchange(tmp, dest)  # the old case is now at tmp, removed below
        else:
            try:
                rename_noreplace(tmp, dest)
            except FileExistsError:
                raise CaseFileError(f"{dest}: exists already: another process wrote it meanwhile (use --force to "
                                    "replace it)") from None
        report.path = dest
        return report
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


MAX_CELLS = 20_000_000  # a finer mesh than 2-core, 24 GB machines hold through a run (1M cells peak at 3.3 GB)


def _check_cells(domain, h: float) -> None:
    """Refuse a cell size whose grid over the domain's box would not fit: the count and memory it needs."""
    x0, y0, x1, y1 = domain.outer.bounds
    n = math.ceil((x1 - x0) / h) * math.ceil((y1 - y0) / h)
    if n > MAX_CELLS:
        raise SettingsError(f"mesh.fvm_cell_size: {h:g} m gives a grid of {n:.3g} cells over the domain's box (about "
                            f"{3.4 * n / 1e6:.3g} GB to build, by the 1M-cell case's 3.3 GB); at most "
                            f"{MAX_CELLS:,} cells: take a cell size >= {math.sqrt((x1 - x0) * (y1 - y0) / MAX_CELLS):.3g} m")


def _build(s: dict, tdir: Path, root: Path, dest: Path, say: Callable[[str], None]) -> BuildReport:
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str, t0: float) -> float:
        t1 = time.perf_counter()
        timings[name] = t1 - t0
        return t1

    t = t_start
    lay = CaseLayout(root)
    lay.constant.mkdir(parents=True)
    say("domain")
    if s["domain"]["kind"] == "geojson":
        given = Path(s["domain"]["coastline"]).expanduser()
        src = given if given.is_absolute() or given.is_file() else tdir / given
        if not src.is_file():
            raise CaseFileError(f"{src}: coastline file is missing (domain.coastline)")
        domain = domain_from_settings(s, src.parent, src.name)  # errors name the user's file
        shutil.copyfile(src, lay.constant / src.name)
        note = src.with_name(src.stem + ".SOURCE.md")
        if note.is_file():
            shutil.copyfile(note, lay.constant / note.name)
        s["domain"]["coastline"] = src.name
    else:
        domain = domain_from_settings(s, lay.constant)
    ag = s["agents"]  # a base on land or outside is refused now, not first at run time
    resolve_base(s["mission"]["base"], domain, s["domain"]["kind"] == "geojson",
                 2 * ag["min_turn_radius"] + ag["clearance"])
    notes: list[tuple[str, str]] = []
    flow_src = _copy_input(s, "flow", "file", tdir, root) if s["flow"]["kind"] == "netcdf" else None
    track_src = _copy_input(s, "targets", "file", tdir, root) if s["targets"]["source"] == "opendrift" else None
    grid = read_currents(flow_src) if flow_src is not None else None
    wind = None
    if s["leeway"]["wind_file"] is not None:  # read now: a bad wind file is refused at init, not at run time
        wind = read_currents(_copy_input(s, "leeway", "wind_file", tdir, root), quantity="wind")
        notes.append(("wind", f"{wind.path.name}: {wind.names[0]}/{wind.names[1]}, {len(wind.east)} time(s), "
                              f"{len(wind.lon)} x {len(wind.lat)} lon/lat nodes"))
    epoch = loss_epoch(s, track_src, grid, wind)
    if epoch is not None:
        notes.append(("loss of the targets (t = 0)", iso(epoch)))
    t = lap("domain", t)
    say("finite-volume mesh")
    _check_cells(domain, s["mesh"]["fvm_cell_size"])
    fvm = structured_mesh(domain, s["mesh"]["fvm_cell_size"])
    write_polymesh(fvm, lay.polymesh)
    t = lap("fvm mesh", t)
    say("FEM mesh (gmsh)")
    fem = triangulate(domain, s["mesh"]["fem_size"])
    write_msh(fem, lay.fem)
    t = lap("fem mesh", t)

    say("flow")
    kind = s["flow"]["kind"]
    snaps: Snapshots | None = None
    if kind == "simplefoam":
        field = shipped_flow(tdir)
        bx = (float(field["x0"]), float(field["y0"]), float(field["x0"] + field["nx"] * field["h"]),
              float(field["y0"] + field["ny"] * field["h"]))
        if max(abs(a - c) for a, c in zip(bx, domain.outer.bounds)) > 0.5 * float(field["h"]):
            raise SettingsError(f"flow.kind simplefoam: the shipped flow of {tdir.name} covers the box {bx} m, not this "
                                f"domain's {tuple(round(v, 9) for v in domain.outer.bounds)}; use flow.kind cavity "
                                "(Stokes) or your own 0/U for another domain")
        snaps = Snapshots(np.array([0.0]), lattice_flow(fvm, field, s["flow"]["mean_speed"])[None])
        notes.append(("flow source", f"simpleFoam k-omega SST field of {tdir.name} ({len(field['u'])} cells), put on this "
                              f"mesh and scaled to {s['flow']['mean_speed']:g} m/s (provenance: {SHIPPED_FLOW_NOTE})"))
    elif kind == "cavity":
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
    write_field(lay.u0, snaps.velocity[0], bu, DIM_U, location="0")
    if len(snaps.times) > 1:
        for tk, uk in zip(snaps.times, snaps.velocity):
            snap = lay.flow_snapshot(tk)
            write_field(snap, uk, bu, DIM_U, location=str(snap.parent.relative_to(root)))
    t = lap("flow", t)

    say("initial probability m0")
    cell_xy = fvm.cell_centres[:, :2]
    if track_src is not None:
        when = target_epoch(s, epoch)
        start = drift_start(track_src, when, domain)
        xy = start.water
        h = target_bandwidth(s, xy, fvm)
        # each seeded particle carries 1/N: m0 holds the water's share, the rest stays in the budget
        m0 = start.share(IN_WATER) * kde_density(xy, cell_xy, fvm.cell_areas, h, where=str(track_src))
        notes.append(("targets", f"{track_src.name} at {iso(when)} (t = {seconds_since(when, epoch):g} s): "
                                 f"{start.summary()}"))
        notes.append(("m0", f"kernel density of the particles in the water, bandwidth {h[0]:.4g} x {h[1]:.4g} m, "
                            f"mass {start.share(IN_WATER):.4g} (their share of the probability)"))
    else:
        settings_mod.require_areas(s, "the template with --set")
        areas = areas_in_metres(s, domain.projection)
        m0 = initial_density(areas, cell_xy, fvm.cell_areas,
                             where=f"{s['name']} set-up (template and --set): targets.areas")
    write_field(lay.m0, m0, boundary_m(fvm), DIM_M, location="0")
    d = diffusion(s)
    write_transport(root, d)
    write_system(root, s)
    lay.setup.write_text(settings_mod.dump(s, SETUP_HEADER))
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
    src = given if given.is_absolute() or given.exists() else tdir / given
    if src.is_dir():
        raise CaseFileError(f"{src}: is a folder, not a file ({section}.{key} names a file)")
    if not src.is_file():
        raise CaseFileError(f"{src}: file is missing ({section}.{key})")
    name = src.name
    if (CaseLayout(root).constant / name).exists():
        name = f"{section}-{name}"
    shutil.copyfile(src, CaseLayout(root).constant / name)
    s[section][key] = name
    return src
