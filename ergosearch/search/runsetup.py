# SPDX-License-Identifier: GPL-3.0-or-later
"""A run's set-up, typed and frozen, built once from the case and the run's set-up (its --set and
--method): the steps, the domain and base, the agents and their sensor, what m and the targets
drift with, D and where each part of it comes from, where the targets come from. The loop, the
report, the sweep and the CLI read these values here instead of deriving them again.

Units: SI (m, s, m/s, rad/s, m^2/s), positions in the case frame.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np

from ergosearch.case import settings as settings_mod
from ergosearch.case.folder import Case
from ergosearch.case.rules import areas_in_metres, diffusion, domain_from_settings, mission_base
from ergosearch.case.trajectory import target_bandwidth
from ergosearch.domain.areas import initial_density
from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import SettingsError
from ergosearch.io.opendrift import kde_density
from ergosearch.search.forcing import Forcing, coefficients_born, file_coefficients, forcing_of_run

__all__ = ["Steps", "Diffusion", "RunSetup", "D_KEY", "effective_settings", "target_origin", "pinned_setup",
           "pin_changes", "UNPINNED"]

# set-up keys a resumed run may change: they change what is written or how far it runs, not the numbers
UNPINNED = ("name", "control.duration", "control.write_interval", "mission.altitude")
D_KEY = "diffusion D (m^2/s)"  # the run's D in its pinned set-up
INPUTS_KEY = "input files (mesh, 0/m, flow, transportProperties)"


@dataclass(frozen=True)
class Steps:
    """The control steps of a run: dt (s), T = control.duration (s), the number of steps, and every
    how many steps a time directory is written."""

    dt: float
    duration: float
    n_steps: int
    write_every: int

    @classmethod
    def of(cls, s: Mapping) -> Steps:
        """The steps of a set-up's `control` section."""
        ctl = s["control"]
        dt = float(ctl["dt"])
        return cls(dt, float(ctl["duration"]), int(round(float(ctl["duration"]) / dt)),
                   max(1, int(round(float(ctl["write_interval"]) / dt))))

    def step_of(self, t: float) -> int:
        """The step at time t (s)."""
        return int(round(t / self.dt))

    @property
    def end(self) -> float:
        """The time of the last step, s (T rounded to a whole number of steps)."""
        return self.n_steps * self.dt

    def finished(self, last: float | None) -> bool:
        """Whether a run whose last written row is at `last` s (None: no row) has reached its last
        step (within half a step, for the round-off of the times)."""
        return last is not None and last >= self.end - 0.5 * self.dt


@dataclass(frozen=True)
class Diffusion:
    """The D a run transports m with (m^2/s) and where it comes from: the set-up's part (`setup`,
    from `source`), the Leeway coefficients' spread as one D (`leeway`: particles or static m), or
    as members (`members`: their description, and `residual` their largest residual D at the end,
    which grows with time). D = 0 from the set-up turns all compensation off."""

    setup: float
    source: str
    leeway: float = 0.0
    members: str = ""
    residual: float = 0.0
    wind: bool = False  # a Leeway object drifts in a wind (what "no compensation" also turns off)

    @property
    def total(self) -> float:
        """The D every cell of m diffuses with at least (m^2/s; members add their own growing part)."""
        return self.setup + self.leeway

    @property
    def compensated(self) -> bool:
        return self.setup > 0

    def describe(self) -> str:
        """One line: D and its parts, for the CLI and the report."""
        parts = f"{self.setup:g} m^2/s from {self.source}"
        if not self.compensated:
            also = ", the leeway's spread included" if self.wind else ""
            return f"D = 0 m^2/s ({parts}: no compensation{also})"
        if self.leeway:
            parts += f" + {self.leeway:.4g} m^2/s from the leeway's spread"
        if self.members:
            parts += (f"; the leeway's spread held by {self.members}, each with a residual D growing to "
                      f"{self.residual:.4g} m^2/s by the end")
        return f"D = {self.total:g} m^2/s ({parts})"


def run_diffusion(case: Case, s: Mapping) -> tuple[float, str]:
    """The set-up's part of a run's D (m^2/s) and its source: the case's DT (transportProperties),
    unless the run's set-up (its --set) asks for another D or drift error than the case's own."""
    d = diffusion(s)
    if d != diffusion(case.settings):
        key = "transport.D" if s["transport"]["D"] is not None else "transport.drift_error"
        return d, f"{key} (set for this run)"
    return case.D, f"DT ({case.layout.transport_properties.relative_to(case.path)})"


@dataclass(frozen=True)
class RunSetup:
    """Everything a run's numbers are derived from, derived once (see the module doc).

    `settings` is the validated set-up (read only); `forcing` what m and the targets drift with;
    `file_leeway` an OpenDrift Leeway file's own coefficients (or None); `targets_from` 'areas',
    'm0' or 'opendrift' and `targets_note` why; `inputs` the digest of the case's input files."""

    settings: Mapping[str, Any]
    steps: Steps
    method: str
    domain: Domain
    base: tuple[float, float]
    n_agents: int
    speed: float
    turn_radius: float
    clearance: float
    sensor: Mapping[str, Any]
    sigma: float
    seed: int
    t0: float
    forcing: Forcing
    file_leeway: dict | None
    diffusion: Diffusion
    targets_from: str
    targets_note: str
    inputs: str
    planner: str = "hedac"

    @classmethod
    def build(cls, case: Case, s: dict) -> RunSetup:
        """The set-up of a run of `case` with set-up s (`assembly.effective_settings`)."""
        domain = domain_from_settings(s, case.layout.constant)
        ag = s["agents"]
        coef = file_coefficients(case, s)
        t0 = case.targets_time
        d, source = run_diffusion(case, s)
        forcing = forcing_of_run(case, s, t0, born=coefficients_born(case, s, coef), domain=domain, compensate=d > 0)
        mem = forcing.members
        steps = Steps.of(s)
        diff = Diffusion(d, source, forcing.D, mem.members.describe() if mem else "",
                         mem.residual_D(steps.end - steps.dt, steps.dt) if mem else 0.0, forcing.obj is not None)
        origin, note = target_origin(case, s, domain)
        return cls(settings=MappingProxyType(s), steps=steps, method=s["control"]["method"], domain=domain,
                   base=mission_base(s, domain), n_agents=int(ag["count"]), speed=float(ag["speed"]),
                   turn_radius=float(ag["min_turn_radius"]), clearance=float(ag["clearance"]),
                   sensor=MappingProxyType(dict(ag["sensor"], speed=float(ag["speed"]))),
                   sigma=float(s["targets"]["sigma"]), seed=int(s["targets"]["seed"]), t0=t0, forcing=forcing,
                   file_leeway=coef, diffusion=diff, targets_from=origin,
                   targets_note=note, inputs=case.inputs_digest(s))

    @property
    def D(self) -> float:
        """The D every cell of m is transported with, m^2/s: the set-up's, plus the leeway's where m is one
        field (particles, static); the Leeway members add their own growing D (`forcing.members`)."""
        return self.diffusion.total

    @property
    def omega_max(self) -> float:
        """The agents' largest turn rate, rad/s."""
        return self.speed / self.turn_radius

    @property
    def k0(self) -> int:
        """The step the run starts at (the targets' time: the loss, or an OpenDrift file's time)."""
        return self.steps.step_of(self.t0)

    @cached_property
    def pinned(self) -> dict:
        """The set-up this run's numbers depend on, kept in every state (`pinned_setup`)."""
        return pinned_setup(self.settings, self.D, self.inputs)


def effective_settings(case: Case, method: str | None, overrides: list[str]) -> dict:
    """The case's set-up with --method and --set applied, validated."""
    s = case.settings  # validates the file itself first (a clear message naming it)
    if not overrides and method is None:
        return s
    path = case.layout.setup
    raw = settings_mod.apply_overrides(settings_mod.read_raw(path) or {}, overrides, "--set")
    if method is not None:
        raw.setdefault("control", {})["method"] = method
    return settings_mod.validate(raw, f"{path} with --set/--method")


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
        pts = case.trajectory_start[0].water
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


def pinned_setup(s: Mapping, D: float, inputs: str) -> dict:
    """Everything that changes a run's numbers, flat ("control.dt": 0.2, ...), with the diffusion
    it runs with (m^2/s) and `inputs` (`Case.inputs_digest`); JSON values, kept in the run's state."""
    flat: dict = {}

    def walk(d: Mapping, prefix: str) -> None:
        for k, v in d.items():
            key = f"{prefix}{k}"
            if isinstance(v, Mapping):
                walk(v, key + ".")
            elif key not in UNPINNED:
                flat[key] = v

    walk(s, "")
    flat[D_KEY] = float(D)
    flat[INPUTS_KEY] = inputs
    return json.loads(json.dumps(flat, default=str))


def _default_of(flat_key: str):
    """The schema's default of a flat set-up key ("leeway.classes"), or a marker when it has none."""
    node: Any = settings_mod.SCHEMA
    for part in flat_key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _NO_DEFAULT
        node = node[part]
    return getattr(node, "default", _NO_DEFAULT)


_NO_DEFAULT = object()


def pin_changes(started: dict, now: dict) -> list[str]:
    """What differs between the set-up a run started with and the one it is resumed with (a key
    the start did not know, at its default now, is no change: a run started before the key existed)."""
    out = []
    for k in sorted(set(started) | set(now)):
        a, b = started.get(k, "(not set)"), now.get(k, "(not set)")
        if k not in started and k in now and b == _default_of(k):
            continue
        if a != b:
            out.append(f"{k}: started with {_short(a)}, now {_short(b)}")
    return out


def _short(v) -> str:
    text = json.dumps(v) if not isinstance(v, str) else v
    return text if len(text) <= 60 else text[:28] + "..." + text[-28:]
