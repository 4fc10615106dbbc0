# SPDX-License-Identifier: GPL-3.0-or-later
"""What a run's targets and m drift with: the case's current, plus, with a Leeway object
(leeway.object), the leeway in the wind (`physics.leeway`).

- m moves with the current plus the ensemble-mean leeway, and D grows by the leeway's spread
  (`leeway_diffusion`). The leeway's face fluxes are not projected: the wind pushes objects
  against a coast, where m gathers (zero flux through walls, the flux form keeps the mass), while
  a projection would take a uniform leeway in a closed basin away altogether.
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
from ergosearch.io.cfcurrents import read_currents
from ergosearch.physics.currents import currents_on_mesh
from ergosearch.physics.flow import interpolate_to_faces
from ergosearch.physics.leeway import LeewayClass, jibe_rate, leeway_class, leeway_diffusion, mean_leeway
from ergosearch.physics.sampler import FlowSampler

__all__ = ["Drift", "drift_of_run"]

_TIME_TOL = 1e-6  # s


@dataclass
class Drift:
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


def _wind_cells(case: Case, s: dict) -> tuple[np.ndarray, np.ndarray]:
    """The wind on the cells (W, C, 2) m/s, case frame, at its times (W,) s from the loss."""
    lw, mesh = s["leeway"], case.mesh
    if lw["wind_file"] is not None:
        grid = read_currents(case.layout.constant / lw["wind_file"], quantity="wind")
        dom = domain_from_settings(s, case.layout.constant)
        snaps, _ = currents_on_mesh(grid, mesh, dom.projection, case.epoch, float(s["control"]["duration"]))
        return snaps.velocity[..., :2], snaps.times
    east, north = (float(v) for v in lw["wind"])
    if s["domain"]["kind"] == "geojson":  # east/north turned into the case frame cell by cell
        dom = domain_from_settings(s, case.layout.constant)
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


def drift_of_run(case: Case, s: dict, t0: float, born: float | None = None) -> Drift:
    """The drift of a run with set-up s (its --set) whose targets start at t0 s from the loss.
    born: when the targets' coefficients were drawn, s from the loss (a drift model's objects carry
    theirs from their seeding); None: at t0 (drawn by the run)."""
    flux, _ = case.fluxes()
    times = case.flow_times()
    scale = float(s["flow"]["scale"])
    flux = np.atleast_2d(flux)
    lw = s["leeway"]
    if lw["object"] is None:
        return Drift(flux if scale == 1.0 else flux * scale, times)
    obj = leeway_class(lw["object"])
    wind, wtimes = _wind_cells(case, s)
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
    D = leeway_diffusion(obj, speed, t0 - born, T - born, rate)
    return Drift(cur + np.stack(faces), union, obj, FlowSampler.from_cells(mesh, wind_u, union), factor, D, speed,
                 float(lw["jibe_probability"]))
