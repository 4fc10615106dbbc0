# SPDX-License-Identifier: GPL-3.0-or-later
"""What a search is made of, each built by one rule from the case and its set-up: the set-up with
the run's --set and --method, the HEDAC potential, the way m is held, and the targets at the start.
The search loop and the report both ask these (the report never re-derives a choice of the run).
"""

from __future__ import annotations

import numpy as np
import yaml

from ergosearch.case import settings as settings_mod
from ergosearch.case.folder import Case
from ergosearch.case.rules import areas_in_metres
from ergosearch.domain.geometry import Domain
from ergosearch.physics.particles import ParticleField
from ergosearch.physics.potential import Potential
from ergosearch.physics.probability import GridField, ProbabilityField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.transport import Transport
from ergosearch.search.targets import Targets

__all__ = ["effective_settings", "make_potential", "make_field", "initial_targets"]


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


def make_potential(case: Case, s: dict) -> Potential:
    """The HEDAC potential of a run (control.alpha, control.projection) on the case's FEM mesh."""
    ctl = s["control"]
    mesh = case.mesh
    return Potential(case.fem, float(ctl["alpha"]), mesh.cell_centres[:, :2], mesh.cell_areas, ctl["projection"])


def make_field(case: Case, s: dict, flux: np.ndarray, sampler: FlowSampler, D: float, open_sea: bool
               ) -> ProbabilityField:
    """How the run holds m: particles (transport.scheme particles, dynamic), or cell values moved by
    the finite-volume transport (dynamic) or not moved (static). `flux` (S, F) m^3/s already scaled
    by flow.scale; D m^2/s."""
    mesh = case.mesh
    sensor = dict(s["agents"]["sensor"])
    dynamic = s["control"]["method"] == "dynamic"
    tr = s["transport"]
    if dynamic and tr["scheme"] == "particles":
        return ParticleField(mesh, sampler, D, int(tr["particles_per_cell"]), open_sea=open_sea, sensor=sensor)
    transport = Transport(mesh, flux, case.flow_times(), D, tr["substeps"], scheme=tr["scheme"]) if dynamic else None
    return GridField(mesh.cell_centres[:, :2], mesh.cell_areas, sensor, transport)


def initial_targets(case: Case, s: dict, domain: Domain, rng: np.random.Generator) -> Targets:
    """The simulated targets at the start: targets.count drawn with `rng` from the OpenDrift particles
    (targets.source opendrift) or from the target areas."""
    n = int(s["targets"]["count"])
    outer = None if domain.outer_is_wall else domain.outer
    if s["targets"]["source"] == "opendrift":
        return Targets.at(case.target_positions(n, rng), domain.water, outer=outer)
    return Targets.draw(areas_in_metres(s, domain.projection), n, domain.water, rng, outer=outer)
