# SPDX-License-Identifier: GPL-3.0-or-later
"""What a search is made of, each built by one rule from the case and its `RunSetup`: the HEDAC
potential, the way m is held, the targets at the start, the budget at the start, and the
planner, world and estimator of a run. The search loop and the report both ask these (the
report never re-derives a choice of the run).
"""

from __future__ import annotations

import numpy as np

from ergosearch.case.folder import Case
from ergosearch.case.rules import areas_in_metres
from ergosearch.case.trajectory import ASHORE, IN_WATER, OUTSIDE
from ergosearch.domain.terms import LEFT, STRANDED, WATER
from ergosearch.physics.budget import MassBudget
from ergosearch.physics.members import MemberField
from ergosearch.physics.particles import ParticleField
from ergosearch.physics.potential import Potential
from ergosearch.physics.probability import GridField, ProbabilityField
from ergosearch.physics.sampler import FlowSampler
from ergosearch.physics.transport import Transport
from ergosearch.search.runsetup import RunSetup, Steps
from ergosearch.search.targets import Targets

PLACE_STATUS = np.zeros(3, dtype=np.int8)  # an OpenDrift particle's place at the start -> its target's status
PLACE_STATUS[[IN_WATER, OUTSIDE, ASHORE]] = [WATER, LEFT, STRANDED]

__all__ = ["make_potential", "make_field", "initial_targets", "start_budget"]


def make_potential(case: Case, s) -> Potential:
    """The HEDAC potential of a run on the case's FEM mesh: control.alpha, control.projection, and with
    control.potential two_scale the far scale control.far_alpha (default: the water area, m^2)."""
    ctl = s["control"]
    mesh = case.mesh
    far = None
    if ctl["potential"] == "two_scale":
        far = float(ctl["far_alpha"]) if ctl["far_alpha"] is not None else float(mesh.cell_areas.sum())
    return Potential(case.fem, float(ctl["alpha"]), mesh.cell_centres[:, :2], mesh.cell_areas, ctl["projection"],
                     far_alpha=far)


def make_field(case: Case, setup: RunSetup, sampler: FlowSampler) -> ProbabilityField:
    """How the run holds m: particles (transport.scheme particles, dynamic), the Leeway ensemble's
    members (dynamic on cells, with a leeway and compensation), or cell values moved by
    the finite-volume transport (dynamic) or not moved (static), in the run's forcing (face fluxes
    m^3/s, already scaled by flow.scale; with a leeway not divergence-free) with the run's D."""
    mesh, s, f = case.mesh, setup.settings, setup.forcing
    dynamic = setup.method == "dynamic"
    tr = s["transport"]
    open_sea = not setup.domain.outer_is_wall
    if dynamic and tr["scheme"] == "particles":
        return ParticleField(mesh, sampler, setup.D, int(tr["particles_per_cell"]), open_sea=open_sea,
                             sensor=dict(setup.sensor))
    if dynamic and f.members is not None:
        mem = f.members
        # built without D: the members diffuse with the set-up's D plus their own, apart (`MemberField`)
        transports = [Transport(mesh, flux, f.times, 0.0, tr["substeps"], scheme=tr["scheme"], divergent=True)
                      for flux in mem.flux]
        return MemberField(mesh.cell_centres[:, :2], mesh.cell_areas, dict(setup.sensor), transports,
                           mem.members.weights, mem.variance, mem.members.pairs, mem.members.rate,
                           every=member_period(setup.steps), dt=setup.steps.dt, last=setup.steps.end, D=setup.D)
    transport = (Transport(mesh, f.flux, f.times, setup.D, tr["substeps"], scheme=tr["scheme"],
                           divergent=f.obj is not None) if dynamic else None)
    return GridField(mesh.cell_centres[:, :2], mesh.cell_areas, dict(setup.sensor), transport)


MEMBER_PERIOD = 60.0  # s: the members are moved every this long at most (`physics.members`)


def member_period(steps: Steps) -> int:
    """Every how many control periods the members are moved: as many as fit in MEMBER_PERIOD (at
    least 1), from dt alone, so that the written times (control.write_interval) change no number."""
    return max(1, int(MEMBER_PERIOD / steps.dt + 1e-9))


def start_budget(case: Case, setup: RunSetup) -> MassBudget:
    """The budget at the start: m0's integral in the domain; with OpenDrift particles also their
    share outside the domain (outflow) and ashore (stranded), lost before the search began."""
    mass = float(np.dot(case.m0, case.mesh.cell_areas))
    if setup.targets_from != "opendrift":
        return MassBudget(initial=mass)
    d = case.trajectory_start[0]
    out, ashore = d.share(OUTSIDE), d.share(ASHORE)
    # m0 is the density of the water's share (mass = share(IN_WATER) up to round-off)
    return MassBudget(initial=mass + out + ashore, outflow=out, stranded=ashore, remaining=mass, before=out + ashore)


def initial_targets(case: Case, setup: RunSetup, rng: np.random.Generator) -> tuple[Targets, np.ndarray | None]:
    """The simulated targets at the start: targets.count drawn with `rng` from where the run set-up
    says (`targets_from`: the target areas, the case's 0/m cell by cell, or the OpenDrift particles);
    and for the particles, which particle each target is (an index into `case.trajectory_start[0]`),
    else None."""
    s, domain = setup.settings, setup.domain
    n = int(s["targets"]["count"])
    outer = None if domain.outer_is_wall else domain.outer
    origin = setup.targets_from
    if origin == "opendrift":
        xy, place, pick = case.target_positions(n, rng)
        return Targets.at(xy, domain.water, outer=outer, status=PLACE_STATUS[place]), pick
    if origin == "m0":
        return Targets.from_density(case.mesh, case.m0, n, domain.water, rng, outer=outer), None
    return Targets.draw(areas_in_metres(s, domain.projection), n, domain.water, rng, outer=outer), None
