# SPDX-License-Identifier: GPL-3.0-or-later
"""What a run's targets and m drift with: the case's current, plus, with a Leeway object
(leeway.object), the leeway in the wind (`physics.leeway`).

- m, on the cells (weno5, linear), is held as the Leeway ensemble's members
  (`physics.leewaymembers`): each member moves with the current plus its own leeway, and its
  residual spread grows as the ensemble's does (`MemberDrift.variance`). With the particles
  scheme, or a static m, m moves with the current plus the ensemble-mean leeway and D grows by
  one isotropic D fitted to the spread at the run's end (`leeway_diffusion`). Without
  compensation (a run whose D is 0) m moves with the mean leeway alone, with no spread.
  The leeway's face fluxes are not projected: the wind pushes objects against a coast, where m
  gathers (zero flux through walls, the flux form keeps the mass), while a projection would take
  a uniform leeway in a closed basin away altogether.
- each target moves with the same field plus its own leeway minus the mean: its own coefficients
  (`LeewayEnsemble`) in the wind where it is.
The snapshots are at the union of the current's and the wind's times, each linear in time between
its own; flow.scale scales the current only.

The targets' coefficients: an OpenDrift Leeway file's own (its particles keep their coefficients and
jibe state: the spread keeps growing from the loss), else drawn at the targets' time (the spread of
the leeway then grows from that time; what came before is in m0). D and the mean crosswind slope
are measured from the same time as the targets' coefficients, so that m and the targets agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ergosearch.case.folder import Case
from ergosearch.case.rules import domain_from_settings
from ergosearch.domain.epoch import seconds_since
from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import SettingsError
from ergosearch.io.cfcurrents import read_currents
from ergosearch.io.opendrift import first_time
from ergosearch.physics.currents import currents_on_mesh
from ergosearch.physics.flow import interpolate_to_faces
from ergosearch.physics.leeway import (
    LeewayClass,
    LeewayEnsemble,
    jibe_rate,
    leeway_class,
    leeway_classes,
    leeway_diffusion,
    mean_leeway,
)
from ergosearch.physics.leewaymembers import LeewayMembers, displacement_factor, error_velocity, leeway_members
from ergosearch.physics.sampler import FlowSampler

__all__ = ["Forcing", "MemberDrift", "forcing_of_run", "file_coefficients", "coefficients_born"]

_TIME_TOL = 1e-6  # s


@dataclass(frozen=True)
class MemberDrift:
    """m as the Leeway ensemble's members: `members` (weights, coefficients, residual variance,
    jibe pairs), `flux` (K, S, F) m^3/s each member's face fluxes (current + its own leeway) at the
    forcing's times, and A(t) (`displacement_factor`) on `grid` (G,) s as `A` (G, 2) m per cm/s."""

    members: LeewayMembers
    flux: np.ndarray
    grid: np.ndarray
    A: np.ndarray

    def variance(self, k: int, t: float) -> float:
        """Member k's residual variance per axis (m^2) at t s from the loss."""
        a = np.array([np.interp(t, self.grid, self.A[:, 0]), np.interp(t, self.grid, self.A[:, 1])])
        return float(self.members.variance(k, a))

    def residual_D(self, t: float, dt: float) -> float:
        """The largest member's residual D (m^2/s) over [t, t + dt] (the run's table and docs)."""
        return max(max(0.0, self.variance(k, t + dt) - self.variance(k, t)) / (2 * dt) for k in range(len(self.members)))


@dataclass
class Forcing:
    """The run's drift: face fluxes (S, F) m^3/s at times (S,) s (current x flow.scale + mean leeway);
    with a Leeway object also the class, the wind sampler (m/s, case frame), the mean-leeway factor
    of the crosswind slopes, the D it adds (m^2/s) and the mean wind speed (m/s)."""

    flux: np.ndarray
    times: np.ndarray
    obj: LeewayClass | None = None
    wind: FlowSampler | None = None
    crosswind_factor: float = 1.0
    D: float = 0.0
    mean_wind: float = 0.0
    jibe_probability: float = 0.0
    members: MemberDrift | None = None

    def ensemble(self, n: int, rng: np.random.Generator, coef: dict | None, picked: np.ndarray | None
                 ) -> LeewayEnsemble | None:
        """The n targets' leeway coefficients: a drift model's own (coef, the particle each target is:
        picked), else drawn with rng; None without a Leeway object."""
        if self.obj is None:
            return None
        if coef is not None and picked is not None:
            return LeewayEnsemble.from_particles(self.obj, coef, picked, self.jibe_probability)
        return LeewayEnsemble.draw(self.obj, n, rng, self.jibe_probability)

    def deviation(self, ensemble, idx: np.ndarray, xy: np.ndarray, t: float) -> np.ndarray:
        """Each target's own leeway minus the mean (K,2) m/s at positions xy (K,2) m, time t s: what
        it drifts with beyond the field m moves with."""
        w = self.wind.velocity_c(xy[:, 0] + 1j * xy[:, 1], t)
        wind = np.column_stack([w.real, w.imag])
        return ensemble.velocity(idx, wind) - mean_leeway(self.obj, wind, self.crosswind_factor)


def _interp(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Values (S, ...) at times (S,) linearly at `at` (U,), held beyond the ends."""
    if len(times) == 1:
        return np.repeat(values[:1], len(at), axis=0)
    k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    w = np.clip((at - times[k]) / (times[k + 1] - times[k]), 0.0, 1.0)
    shape = (-1,) + (1,) * (values.ndim - 1)
    return (1 - w).reshape(shape) * values[k] + w.reshape(shape) * values[k + 1]


def _wind_cells(case: Case, s: dict, dom: Domain) -> tuple[np.ndarray, np.ndarray]:
    """The wind on the cells (W, C, 2) m/s, case frame, at its times (W,) s from the loss."""
    lw, mesh = s["leeway"], case.mesh
    if lw["wind_file"] is not None:
        grid = read_currents(case.layout.constant / lw["wind_file"], quantity="wind")
        snaps, _ = currents_on_mesh(grid, mesh, dom.projection, case.epoch, float(s["control"]["duration"]))
        return snaps.velocity[..., :2], snaps.times
    east, north = (float(v) for v in lw["wind"])
    if s["domain"]["kind"] == "geojson":  # east/north turned into the case frame cell by cell
        xy = mesh.cell_centres[:, :2]
        lon, lat = dom.projection.to_lonlat(xy[:, 0], xy[:, 1])
        ex, ey = dom.projection.vectors_to_xy(lon, lat, np.full(len(lon), east), np.full(len(lon), north))
        return np.column_stack([ex, ey])[None], np.array([0.0])
    return np.tile([east, north], (mesh.n_cells, 1))[None].astype(float), np.array([0.0])


def _mean_speed(wind: np.ndarray, times: np.ndarray, areas: np.ndarray, t0: float, t1: float) -> float:
    """Time-mean over [t0, t1] s of the area-mean wind speed (m/s), trapezoids between the snapshots."""
    speed = np.array([np.dot(np.hypot(w[:, 0], w[:, 1]), areas) / areas.sum() for w in wind])
    if len(times) == 1 or t1 <= t0:
        return float(np.interp(t0, times, speed))
    at = np.unique(np.concatenate([[t0, t1], times[(times > t0) & (times < t1)]]))
    v = np.interp(at, times, speed)
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(at)) / (t1 - t0))


def _members(case: Case, s: dict, obj: LeewayClass, cur: np.ndarray, wind_u: np.ndarray, union: np.ndarray,
             t0: float, born: float, rate: float) -> MemberDrift:
    """The Leeway members of a run: their weights at t0 (the share flipped by jibes since `born`),
    their face fluxes and the displacement factor A(t) of their residual spread (area-mean wind)."""
    flipped = 0.5 * -np.expm1(-2.0 * rate * (t0 - born))
    members = leeway_members(obj, rate, int(s["leeway"]["classes"]), flipped)
    mesh = case.mesh
    flux = np.empty((len(members),) + cur.shape)
    for k in range(len(members)):
        lee = members.velocity(k, wind_u)  # (U, C, 2)
        flux[k] = cur + np.stack([interpolate_to_faces(mesh, np.column_stack([u, np.zeros(len(u))])) for u in lee])
    a = mesh.cell_areas / mesh.cell_areas.sum()
    f = np.einsum("uci,c->ui", error_velocity(wind_u), a)
    T = float(s["control"]["duration"]) + float(s["control"]["dt"])
    grid = np.linspace(born, max(T, born), max(2, int(np.ceil((max(T, born) - born) / 30.0)) + 1))
    return MemberDrift(members, flux, grid, displacement_factor(union, f, born, grid))


def forcing_of_run(case: Case, s: dict, t0: float, born: float | None = None,
                   domain: Domain | None = None, compensate: bool = True) -> Forcing:
    """The drift of a run with set-up s (its --set) whose targets start at t0 s from the loss.
    born: when the targets' coefficients were drawn, s from the loss (a drift model's objects carry
    theirs from their seeding); None: at t0 (drawn by the run). domain: the run's (default: the set-up's).
    compensate: m holds the leeway's spread (members or D); False: m moves with the mean leeway alone."""
    flux, _ = case.fluxes()
    times = case.flow_times()
    scale = float(s["flow"]["scale"])
    flux = np.atleast_2d(flux)
    lw = s["leeway"]
    if lw["object"] is None:
        return Forcing(flux if scale == 1.0 else flux * scale, times)
    obj = leeway_class(lw["object"])
    wind, wtimes = _wind_cells(case, s, domain or domain_from_settings(s, case.layout.constant))
    union = np.unique(np.concatenate([times, wtimes]))
    union = union[np.concatenate([[True], np.diff(union) > _TIME_TOL])]
    cur = _interp(times, flux, union) * scale
    wind_u = _interp(wtimes, wind, union)
    rate = jibe_rate(float(lw["jibe_probability"]))
    T = float(s["control"]["duration"])
    k = 2.0 * rate
    born = t0 if born is None else min(float(born), t0)  # when the coefficients (and slope signs) were drawn
    # the mean sign of the crosswind slopes, e^{-k (t - born)}, averaged over the run (t0..T)
    factor = (float(np.exp(-k * (t0 - born)) - np.exp(-k * (T - born))) / (k * (T - t0))
              if (k > 0 and T > t0) else 1.0)
    mesh = case.mesh
    lee = mean_leeway(obj, wind_u, factor)  # (U, C, 2)
    faces = [interpolate_to_faces(mesh, np.column_stack([u, np.zeros(len(u))])) for u in lee]
    speed = _mean_speed(wind_u, union, mesh.cell_areas, t0, T)
    held = compensate and s["control"]["method"] == "dynamic" and s["transport"]["scheme"] != "particles"
    D = leeway_diffusion(obj, speed, t0 - born, T - born, rate) if compensate and not held else 0.0
    members = _members(case, s, obj, cur, wind_u, union, t0, born, rate) if held else None
    return Forcing(cur + np.stack(faces), union, obj, FlowSampler.from_cells(mesh, wind_u, union), factor, D, speed,
                   float(lw["jibe_probability"]), members)


def file_coefficients(case: Case, s: dict) -> dict | None:
    """The Leeway coefficients of an OpenDrift file's particles, when the run has a leeway object and
    the file carries them (an OpenDrift Leeway run); SettingsError if they are of another class."""
    if s["leeway"]["object"] is None or s["targets"]["source"] != "opendrift":
        return None
    coef = case.trajectory_start[0].particles.leeway
    if coef is None:
        return None
    obj = leeway_class(s["leeway"]["object"])
    where = case.layout.constant / s["targets"]["file"]
    keys = list(leeway_classes())
    if "object_type" in coef:  # OpenDrift numbers the classes of the same table from 1
        kinds = {int(round(v)) for v in coef["object_type"]}
        names = sorted(keys[k - 1] if 1 <= k <= len(keys) else f"number {k}" for k in kinds)
        if names != [obj.key]:
            raise SettingsError(f"{where}: its particles are Leeway objects of class {', '.join(names)}, not "
                                f"{obj.key} (leeway.object); set leeway.object to the file's class")
    tol = 1e-3  # the file stores float32
    ok = (np.allclose(coef["dw_slope"], obj.dw_slope, atol=tol) and np.allclose(coef["dw_offset"], obj.dw_offset, atol=tol)
          and np.all(np.isclose(np.abs(coef["cw_slope"]), abs(obj.cw_slope[0]), atol=tol)
                     | np.isclose(np.abs(coef["cw_slope"]), abs(obj.cw_slope[1]), atol=tol)))
    if not ok:
        got = float(np.median(coef["dw_slope"]))
        raise SettingsError(f"{where}: its particles are Leeway objects with a downwind slope of {got:g} % "
                            f"(median), not all those of leeway.object {obj.key} ({obj.dw_slope:g} %); set "
                            "leeway.object to the file's object class")
    return coef


def coefficients_born(case: Case, s: dict, coef: dict | None) -> float | None:
    """When the targets' coefficients were drawn, s from the loss: an OpenDrift file's objects at
    their seeding (the time minus their mean age, else the file's first time); None: at the targets'
    time (drawn by the run)."""
    if coef is None:
        return None
    t0 = case.targets_time
    if "age" in coef:
        return t0 - float(np.mean(coef["age"]))
    return float(seconds_since(first_time(case.layout.constant / s["targets"]["file"]), case.epoch))
