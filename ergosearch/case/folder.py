# SPDX-License-Identifier: GPL-3.0-or-later
"""A case folder read back: its set-up, meshes, m0, flow, D and the derived fluxes (see `case.layout`)."""

from __future__ import annotations

import hashlib
import math
import re
import zipfile
from functools import cached_property
from pathlib import Path

import numpy as np

from ergosearch.case import settings as settings_mod
from ergosearch.case.layout import CaseLayout
from ergosearch.case.rules import domain_from_settings
from ergosearch.case.trajectory import DriftStart, drift_start, target_epoch
from ergosearch.domain.epoch import seconds_since, to_datetime64
from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.io.foamio import read_dict, read_field
from ergosearch.io.opendrift import first_time
from ergosearch.mesh.femmesh import FemMesh, read_msh
from ergosearch.mesh.fvmesh import FvMesh, read_polymesh
from ergosearch.physics.currents import Snapshots
from ergosearch.physics.flow import FluxReport, Projector, imbalance, interpolate_to_faces

__all__ = ["Case"]


M0_MAX = 1e100  # 1/m^2: beyond it the WENO smoothness indicators (squares of m) overflow


_TIME_NAME = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _snapshot_time(folder: Path) -> float:
    """The time in s a flow snapshot folder is named by (as OpenFOAM names times: 1800, 0.5, 1e+06)."""
    t = float(folder.name) if _TIME_NAME.fullmatch(folder.name) else math.nan
    if not math.isfinite(t):
        raise CaseFileError(f"{folder}: a flow snapshot folder must be named by its time in s, a finite number like "
                            f"1800 or 0.5 (got {folder.name!r})")
    return t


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
        self.layout = CaseLayout(self.path)
        if not self.path.is_dir():
            raise CaseFileError(f"{self.path}: no such case folder")

    @cached_property
    def settings(self) -> dict:
        return settings_mod.load(self.layout.setup)

    @cached_property
    def mesh(self) -> FvMesh:
        return read_polymesh(self.layout.polymesh)

    @cached_property
    def fem(self) -> FemMesh:
        return read_msh(self.layout.fem)

    @cached_property
    def m0(self) -> np.ndarray:
        """m at t = 0 (C,), 1/m^2; nonnegative and finite."""
        m, _ = read_field(self.layout.m0, self.mesh.n_cells, nonnegative=True)
        with np.errstate(over="ignore"):
            total = float(np.dot(m, self.mesh.cell_areas))
        if float(m.max(initial=0.0)) > M0_MAX:
            raise CaseFileError(f"{self.layout.m0}: m0 reaches {float(m.max()):g} 1/m^2; values beyond {M0_MAX:g} make the "
                                "transport's squares overflow: normalise m0 (its integral is the probability, 1)")
        if not (math.isfinite(total) and total > 0):
            raise CaseFileError(f"{self.layout.m0}: the integral of m0 over the water is {total:g}; it must be finite "
                                "and > 0 (the search needs probability somewhere, and m0 is normalised by it)")
        return m

    def inputs_digest(self, s: dict | None = None) -> str:
        """A hash of the files a run's numbers come from besides its set-up s (default the case's): the
        polyMesh, the FEM mesh, 0/m, constant/transportProperties, the flow sources, the OpenDrift file
        and the wind file the set-up names (a resumed run checks it)."""
        s = self.settings if s is None else s
        lay = self.layout
        files = list(lay.polymesh_files)
        files += [lay.fem, lay.m0, lay.transport_properties] + [p for _, p in self.flow_sources()]
        for section, key in (("targets", "file"), ("leeway", "wind_file")):
            name = s[section][key]
            if name is not None and (section != "targets" or s["targets"]["source"] == "opendrift"):
                files.append(lay.constant / name)
        try:
            return _digest(files)
        except OSError as exc:
            raise CaseFileError(f"{exc.filename}: cannot be read ({exc.strerror})") from None

    @cached_property
    def D(self) -> float:
        """Diffusion DT from constant/transportProperties, m^2/s."""
        path = self.layout.transport_properties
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
        return bool(self.settings["flow"]["project"]) if (self.layout.setup).is_file() else True

    @cached_property
    def epoch(self) -> np.datetime64 | None:
        """The loss of the targets (t = 0) as datetime64 UTC, from mission.loss_time; None if unknown."""
        lt = self.settings["mission"]["loss_time"]
        return to_datetime64(lt) if lt is not None else None

    @cached_property
    def trajectory_start(self) -> tuple[DriftStart, float]:
        """Where the OpenDrift particles are at the targets' time (targets.source opendrift), and that
        time in s from the loss. m0 (0/m) is the density of those in the water; the search's targets
        are drawn from all of them (`target_positions`)."""
        s = self.settings
        if s["targets"]["source"] != "opendrift":
            raise SettingsError(f"{self.layout.setup}: targets.source is {s['targets']['source']}, not opendrift")
        path = self.layout.constant / s["targets"]["file"]
        epoch = self.epoch if self.epoch is not None else first_time(path)
        when = target_epoch(s, epoch)
        start = drift_start(path, when, domain_from_settings(s, self.layout.constant))
        return start, float(seconds_since(when, epoch))

    @property
    def targets_time(self) -> float:
        """When m0 and the targets hold, s from the loss: 0 for target areas; for an OpenDrift file the
        time its particles are taken at (targets.time, else mission.delay: the search start)."""
        return self.trajectory_start[1] if self.settings["targets"]["source"] == "opendrift" else 0.0

    def target_positions(self, n: int | None = None, rng: np.random.Generator | None = None
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Start positions (n,2) m of the simulated targets from the OpenDrift particles seeded at
        `targets_time`, where each is (n,) (case.trajectory.IN_WATER, OUTSIDE or ASHORE) and which particle
        it is (n,) (an index into `trajectory_start[0]`): all of them when n is None; else n of them, drawn with
        `rng` (default seeded by targets.seed) without replacement, or every particle and the rest with
        replacement when n exceeds their number."""
        d = self.trajectory_start[0]
        k = len(d.xy)
        if n is None:
            pick = np.arange(k)
        else:
            rng = rng if rng is not None else np.random.default_rng(int(self.settings["targets"]["seed"]))
            pick = (rng.choice(k, size=n, replace=False) if n <= k
                    else np.concatenate([np.arange(k), rng.choice(k, size=n - k, replace=True)]))
        return d.xy[pick], d.place[pick], pick

    def flow_sources(self) -> list[tuple[float, Path]]:
        """(time, U file) of the flow: the snapshots of constant/flow, or 0/U alone. Every folder of
        constant/flow (but hidden ones) is a snapshot: named by its finite time in s, holding a U file;
        two folders of the same time (1800 and 1800.0) are refused, naming both."""
        fdir = self.layout.flow_dir
        if not fdir.is_dir():
            return [(0.0, self.layout.u0)]
        items: dict[float, Path] = {}
        for sub in sorted(fdir.iterdir()):
            if sub.name.startswith(".") or not sub.is_dir():
                continue
            t = _snapshot_time(sub)
            if not (sub / "U").is_file():
                what = "a folder" if (sub / "U").is_dir() else "missing"
                raise CaseFileError(f"{sub / 'U'}: the flow snapshot's U file is {what} (each folder of constant/flow "
                                    "holds the flow at its time)")
            if t in items:
                raise CaseFileError(f"{fdir}: the flow snapshot folders {items[t].parent.name} and {sub.name} are the "
                                    f"same time ({t:g} s); keep one")
            items[t] = sub / "U"
        return sorted(items.items()) if items else [(0.0, self.layout.u0)]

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
        mesh_files = [self.layout.polymesh / n for n in ("points", "faces", "owner", "neighbour", "boundary")]
        projected = self.projects_flow
        key = _digest(mesh_files + [p for _, p in srcs]) + ("" if projected else "-unprojected")
        cache = self.layout.flux_cache
        if cache.is_file():
            try:
                with np.load(cache) as z:
                    if str(z["key"]) == key:
                        return z["flux"], FluxReport(float(z["before"]), float(z["after"]), float(z["max_flux"]))
            except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
                pass  # a broken cache is rebuilt
        vel = self.velocity()
        out, reps = [], []
        projector = Projector(self.mesh) if projected else None  # one factorisation for every snapshot
        for u in vel.velocity:
            if projector is not None:
                f, rep = projector(interpolate_to_faces(self.mesh, u))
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
