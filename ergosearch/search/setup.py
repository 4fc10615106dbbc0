# SPDX-License-Identifier: GPL-3.0-or-later
"""What a search is made of, each built by one rule from the case and its set-up: the set-up with
the run's --set and --method, the HEDAC potential, the way m is held, and the targets at the start.
The search loop and the report both ask these (the report never re-derives a choice of the run).
"""

from __future__ import annotations

import json

import numpy as np
import yaml

from ergosearch.case import settings as settings_mod
from ergosearch.case.folder import Case
from ergosearch.case.drift import ASHORE, IN_WATER, OUTSIDE, target_bandwidth
from ergosearch.case.rules import areas_in_metres
from ergosearch.case.settings import SettingsError
from ergosearch.domain.areas import initial_density
from ergosearch.domain.geometry import Domain
from ergosearch.io.opendrift import kde_density
from ergosearch.physics.particles import ParticleField
from ergosearch.physics.potential import Potential
from ergosearch.physics.probability import GridField, ProbabilityField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.transport import Transport
from ergosearch.search.targets import LEFT, STRANDED, WATER, Targets

PLACE_STATUS = np.zeros(3, dtype=np.int8)  # an OpenDrift particle's place at the start -> its target's status
PLACE_STATUS[[IN_WATER, OUTSIDE, ASHORE]] = [WATER, LEFT, STRANDED]

__all__ = ["effective_settings", "pinned_setup", "pin_changes", "sensor_of", "make_potential", "make_field", "target_origin", "initial_targets"]


# set-up keys a resumed run may change: they change what is written or how far it runs, not the numbers
UNPINNED = ("name", "control.duration", "control.write_interval", "mission.altitude")


def pinned_setup(s: dict, D: float, inputs: str) -> dict:
    """Everything that changes a run's numbers, flat ("control.dt": 0.2, ...), with the diffusion
    it runs with (m^2/s) and `inputs` (`Case.inputs_digest`); JSON values, kept in the run's state."""
    flat: dict = {}

    def walk(d: dict, prefix: str) -> None:
        for k, v in d.items():
            key = f"{prefix}{k}"
            if isinstance(v, dict):
                walk(v, key + ".")
            elif key not in UNPINNED:
                flat[key] = v

    walk(s, "")
    flat["diffusion D (m^2/s)"] = float(D)
    flat["input files (mesh, 0/m, flow, transportProperties)"] = inputs
    return json.loads(json.dumps(flat, default=str))


def pin_changes(started: dict, now: dict) -> list[str]:
    """What differs between the set-up a run started with and the one it is resumed with."""
    out = []
    for k in sorted(set(started) | set(now)):
        a, b = started.get(k, "(not set)"), now.get(k, "(not set)")
        if a != b:
            out.append(f"{k}: started with {_short(a)}, now {_short(b)}")
    return out


def _short(v) -> str:
    text = json.dumps(v) if not isinstance(v, str) else v
    return text if len(text) <= 60 else text[:28] + "..." + text[-28:]


def effective_settings(case: Case, method: str | None, overrides: list[str]) -> dict:
    """The case's set-up with --method and --set applied, validated."""
    s = case.settings  # validates the file itself first (a clear message naming it)
    if not overrides and method is None:
        return s
    path = case.layout.setup
    raw = settings_mod.apply_overrides(yaml.safe_load(path.read_text()) or {}, overrides, "--set")
    if method is not None:
        raw.setdefault("control", {})["method"] = method
    return settings_mod.validate(raw, f"{path} with --set/--method")


def sensor_of(s: dict) -> dict:
    """The agents' sensor (agents.sensor) with their speed (m/s), which sets its rate per crossing."""
    return dict(s["agents"]["sensor"], speed=float(s["agents"]["speed"]))


def make_potential(case: Case, s: dict) -> Potential:
    """The HEDAC potential of a run on the case's FEM mesh: control.alpha, control.projection, and with
    control.potential two_scale the far scale control.far_alpha (default: the water area, m^2)."""
    ctl = s["control"]
    mesh = case.mesh
    far = None
    if ctl["potential"] == "two_scale":
        far = float(ctl["far_alpha"]) if ctl["far_alpha"] is not None else float(mesh.cell_areas.sum())
    return Potential(case.fem, float(ctl["alpha"]), mesh.cell_centres[:, :2], mesh.cell_areas, ctl["projection"],
                     far_alpha=far)


def make_field(case: Case, s: dict, flux: np.ndarray, times: np.ndarray, sampler: FlowSampler, D: float,
               open_sea: bool, divergent: bool = False) -> ProbabilityField:
    """How the run holds m: particles (transport.scheme particles, dynamic), or cell values moved by
    the finite-volume transport (dynamic) or not moved (static). `flux` (S, F) m^3/s at times (S,) s,
    already scaled by flow.scale; D m^2/s; divergent: the flux need not be divergence-free (leeway)."""
    mesh = case.mesh
    sensor = sensor_of(s)
    dynamic = s["control"]["method"] == "dynamic"
    tr = s["transport"]
    if dynamic and tr["scheme"] == "particles":
        return ParticleField(mesh, sampler, D, int(tr["particles_per_cell"]), open_sea=open_sea, sensor=sensor)
    transport = (Transport(mesh, flux, times, D, tr["substeps"], scheme=tr["scheme"], divergent=divergent)
                 if dynamic else None)
    return GridField(mesh.cell_centres[:, :2], mesh.cell_areas, sensor, transport)


MATCH_TOLERANCE = 1e-6  # L1 distance of two normalised densities below which m0 is "the one made from" a source


def _l1(a: np.ndarray, b: np.ndarray, areas: np.ndarray) -> float:
    """L1 distance of two cell fields, each normalised to integral 1."""
    ia, ib = float(np.dot(a, areas)), float(np.dot(b, areas))
    if not (ia > 0 and ib > 0):
        return np.inf
    return float(np.dot(np.abs(a / ia - b / ib), areas))


def target_origin(case: Case, s: dict, domain: Domain) -> tuple[str, str]:
    """Where the run's targets come from, so that they are drawn from the case's m0 (the paper: the
    targets at t = 0 match m0): ('areas' | 'm0' | 'opendrift', a line saying why).

    targets.source 'areas': the target areas when 0/m is their density, else 0/m itself;
    'm0': 0/m; 'opendrift': the file's particles, which must be what 0/m is the density of
    (SettingsError otherwise: those targets cannot match the case's m0)."""
    mesh, m0 = case.mesh, case.m0
    xy, a = mesh.cell_centres[:, :2], mesh.cell_areas
    src = s["targets"]["source"]
    settings_mod.require_areas(s, f"{case.layout.setup} (with this run's --set)")
    if src == "m0":
        return "m0", "drawn from 0/m (targets.source m0)"
    if src == "opendrift":
        pts = case.drift[0].water
        kde = kde_density(pts, xy, a, target_bandwidth(s, pts, mesh), where=str(case.layout.m0))
        d = _l1(m0, kde, a)
        if d > MATCH_TOLERANCE:
            raise SettingsError(f"{case.layout.m0}: not the density of the OpenDrift particles of targets.file (L1 "
                                f"distance {d:.3g}), so targets drawn from them cannot match m0; set targets.source "
                                "m0 to draw the targets from 0/m, or init the case again")
        return "opendrift", "the OpenDrift particles (0/m is their density)"
    try:
        dens = initial_density(areas_in_metres(s, domain.projection), xy, a, where="targets.areas")
        d = _l1(m0, dens, a)
    except ValueError:
        d = np.inf
    if d <= MATCH_TOLERANCE:
        return "areas", "drawn from targets.areas (0/m is their density)"
    return "m0", f"drawn from 0/m, which is not the density of targets.areas (L1 distance {d:.3g})"


def initial_targets(case: Case, s: dict, domain: Domain, rng: np.random.Generator, origin: str | None = None
                    ) -> tuple[Targets, np.ndarray | None]:
    """The simulated targets at the start: targets.count drawn with `rng` from where `target_origin`
    says (the target areas, the case's 0/m cell by cell, or the OpenDrift particles); and for the
    particles, which particle each target is (an index into `case.drift[0]`), else None."""
    n = int(s["targets"]["count"])
    outer = None if domain.outer_is_wall else domain.outer
    origin = origin or target_origin(case, s, domain)[0]
    if origin == "opendrift":
        xy, place, pick = case.target_positions(n, rng)
        return Targets.at(xy, domain.water, outer=outer, status=PLACE_STATUS[place]), pick
    if origin == "m0":
        return Targets.from_density(case.mesh, case.m0, n, domain.water, rng, outer=outer), None
    return Targets.draw(areas_in_metres(s, domain.projection), n, domain.water, rng, outer=outer), None
