# SPDX-License-Identifier: GPL-3.0-or-later
"""What the box loses through the open sea, and the figure the crew should read when it does.

eta = 1 - integral of m (the paper's survey accomplishment) counts the probability that left the
domain through the open sea as covered: nobody found it. Two things here keep that honest:

- `box_loss_before_takeoff`: an estimate, before the run, of the share of m that leaves the box
  between the targets' time and the first take-off, when nobody can find it yet. N_POINTS points
  (seeded: the estimate is reproducible) are drawn from m0 and moved as the simulated targets
  are (`Targets.advect`: RK4 in the run's mean drift, the same land and open-sea rules) plus a
  Brownian step sqrt(2 D dt) per axis of the run's D; the share that leaves the open-sea box is
  the estimate. Above BOX_LOSS_WARN, `box_loss_warning` says that the box is too small for the
  drift and what to do. The step is longer than control.dt (the estimate must take a fraction of
  a second, not a run's time): at most one cell of drift and one cell of Brownian spread per step
  (RK4 in a flow interpolated between cells and linear between snapshots is then accurate to far
  below a cell, and a step rejected on land moves a point by less than a cell), at least MIN_STEPS
  steps. Because a Brownian path can leave and come back within a long step, every step ending in
  the water also counts a crossing of the open sea with the Brownian bridge's probability
  exp(-2 d0 d1 / sigma^2) (d0, d1 the distances to the open sea before and after, sigma^2 = 2 D dt;
  exact for a straight edge, which the box's are): the first passage of the continuous process,
  which the run's transport takes out (m = 0 beyond the open sea), is then not missed between the
  steps (without it, some 7 % of what diffuses out would be missed with 100 s steps).
- `honest_line`: when more than OUTFLOW_SHOWN of m has left (outflow), POS, the share of the
  probability detected, is the crew's figure; eta stays beside it with the share it counts that
  left the box (eta - POS: the outflow since the targets' time).

Units: SI (m, s, m^2/s); shares of all the probability (dimensionless).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from ergosearch.case.folder import Case
from ergosearch.case.output import read_csv
from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import LEFT, WATER, CaseFileError, SettingsError
from ergosearch.physics.flow import cell_velocity
from ergosearch.physics.leeway import leeway_diffusion
from ergosearch.physics.sampler import FlowSampler
from ergosearch.search.assembly import start_budget
from ergosearch.search.mission import flights
from ergosearch.search.runsetup import RunSetup
from ergosearch.search.targets import Targets

__all__ = ["BOX_LOSS_WARN", "OUTFLOW_SHOWN", "N_POINTS", "BoxLoss", "first_takeoff", "estimate_steps",
           "box_loss_before_takeoff", "box_loss_warning", "measured_loss", "measured_line", "measured_loss_warning",
           "shows_pos", "honest_line", "eta_rows", "box_loss_lines", "init_box_loss_lines", "measured_loss_lines"]

BOX_LOSS_WARN = 0.10   # a box that loses more than this share of m before the first take-off is warned about
OUTFLOW_SHOWN = 0.001  # above this share out through the open sea, POS is shown as the crew's figure
N_POINTS = 4000        # points drawn from m0 (binomial error of the share <= 0.008)
SEED = 7               # their seed (fixed: the same case gives the same estimate)
MIN_STEPS = 50         # steps of the estimate at least (the flow's changes in time)
MAX_STEPS = 2000       # and at most (a very fast flow on a fine mesh: the time it may take)
BRIDGE_REACH = 6.0     # a step counts a bridge crossing only within this many sigma of the open sea
LINE_TOLERANCE = 0.02  # the open sea's line, simplified to this many sigma (a crossing's probability near the
#                        edge changes by < 4 % of itself, and the crossings are some 7 % of what diffuses out)


@dataclass(frozen=True)
class BoxLoss:
    """The estimated share of all the probability out through the open sea by the first take-off
    `until_s` (s from the loss; None: nobody flies), with the steps and step (s) it was moved in;
    `moved`: whether the run moves m (dynamic) or holds it still (static: only the targets leave)."""

    share: float
    until_s: float | None
    steps: int = 0
    dt: float = 0.0
    moved: bool = True


def first_takeoff(settings: Mapping) -> float | None:
    """The first flight's take-off, s from the loss (`mission.flights`), or None when nobody flies."""
    fl = flights(settings["mission"], float(settings["control"]["duration"]))
    return fl[0].takeoff if fl else None


def estimate_steps(horizon: float, cell: float, speed: float, D: float, dt: float) -> tuple[int, float]:
    """The steps of the estimate over `horizon` s: (number, step s) with at most one cell (m) of
    drift at the largest speed (m/s) and one cell of Brownian spread sqrt(2 D step) per step (D
    m^2/s), at least MIN_STEPS, at most MAX_STEPS, never shorter than the control step dt (s)
    unless the horizon needs it."""
    longest = min(cell / speed if speed > 0 else horizon, cell ** 2 / (2.0 * D) if D > 0 else horizon)
    step = min(max(longest, dt), horizon / MIN_STEPS)
    n = int(min(MAX_STEPS, max(1, math.ceil(horizon / step - 1e-9))))
    return n, horizon / n


def _open_sea(domain: Domain) -> shapely.Geometry:
    """The open-sea part of the box's boundary (the box edges along the water)."""
    return shapely.intersection(domain.outer.exterior, domain.water.buffer(domain.tolerance))


class _Bridge:
    """Crossings of the open sea within a step of Brownian sigma (m per axis): a point within
    BRIDGE_REACH sigma of it crosses with probability exp(-2 d0 d1 / sigma^2)."""

    def __init__(self, domain: Domain, sigma: float):
        self.sigma = sigma
        self.line = _open_sea(domain).simplify(LINE_TOLERANCE * sigma)  # fewer segments, the same crossings
        self.inner = domain.outer.buffer(-BRIDGE_REACH * sigma)  # farther in: no crossing worth counting
        shapely.prepare(self.inner)

    def crossed(self, before: np.ndarray, after: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Which of the steps from `before` to `after` (K,2) m crossed the open sea and came back."""
        out = np.zeros(len(before), dtype=bool)
        if self.sigma <= 0 or len(before) == 0 or self.line.is_empty:
            return out
        near = np.flatnonzero(~(shapely.contains_xy(self.inner, before[:, 0], before[:, 1])
                                & shapely.contains_xy(self.inner, after[:, 0], after[:, 1])))
        if len(near):
            d0 = shapely.distance(shapely.points(before[near]), self.line)
            d1 = shapely.distance(shapely.points(after[near]), self.line)
            out[near] = rng.random(len(near)) < np.exp(-2.0 * d0 * d1 / self.sigma ** 2)
        return out


def _sampler(case: Case, setup: RunSetup) -> tuple[FlowSampler, float]:
    """The run's mean drift as the targets see it, and its largest cell speed (m/s)."""
    u = np.stack([cell_velocity(case.mesh, f)[:, :2] for f in np.atleast_2d(setup.forcing.flux)])
    return FlowSampler.from_cells(case.mesh, u, setup.forcing.times), float(np.hypot(u[..., 0], u[..., 1]).max())


def _members_D(setup: RunSetup, horizon: float) -> float:
    """With the Leeway members holding the spread: the isotropic D that gives the ensemble's variance
    growth by the take-off (`leeway_diffusion` over the horizon, s), for the estimate's points, which
    move with the mean drift; else 0 (the spread is in `diffusion.total` or there is none)."""
    f = setup.forcing
    if f.members is None:
        return 0.0
    born = float(f.members.grid[0])  # when the coefficients were drawn (an OpenDrift file's: before t0)
    return leeway_diffusion(f.obj, f.mean_wind, setup.t0 - born, setup.t0 + horizon - born, f.members.members.rate)


def box_loss_before_takeoff(case: Case, setup: RunSetup, n: int = N_POINTS, seed: int = SEED) -> BoxLoss:
    """The share of all the probability that has left the box through the open sea by the first
    take-off (see the module doc): m0's points moved from the targets' time to the take-off, plus,
    with an OpenDrift file, what was outside the box at the targets' time. 0 for a box walled all
    round, and when nobody flies."""
    until = first_takeoff(setup.settings)
    dom = setup.domain
    if until is None or dom.outer_is_wall:
        return BoxLoss(0.0, until)
    budget = start_budget(case, setup)
    before = budget.outflow / budget.initial
    horizon = until - setup.t0
    if horizon <= 0:
        return BoxLoss(before, until)
    sampler, speed = _sampler(case, setup)
    D = setup.diffusion.total + _members_D(setup, horizon)
    steps, dt = estimate_steps(horizon, float(np.sqrt(np.median(case.mesh.cell_areas))), speed, D, setup.steps.dt)
    rng = np.random.default_rng(seed)
    pts = Targets.from_density(case.mesh, case.m0, n, dom.water, rng, outer=dom.outer)
    sigma = math.sqrt(2.0 * D * dt)
    bridge = _Bridge(dom, sigma)
    for k in range(steps):
        wet = np.flatnonzero(pts.status == WATER)
        if len(wet) == 0:
            break
        start = pts.xy[wet].copy()
        pts.advect(sampler, setup.t0 + k * dt, dt, rng, sigma)
        still = pts.status[wet] == WATER
        gone = bridge.crossed(start[still], pts.xy[wet[still]], rng)
        pts.status[wet[still][gone]] = LEFT  # out and back within the step
    share = before + (budget.remaining / budget.initial) * pts.n_left / n
    return BoxLoss(float(share), until, steps, dt, moved=setup.method == "dynamic")


def box_loss_warning(loss: BoxLoss) -> str | None:
    """One line when the box loses more than BOX_LOSS_WARN of m before the first take-off, else None."""
    if loss.until_s is None or loss.share <= BOX_LOSS_WARN:
        return None
    counted = ("eta will count what left as covered" if loss.moved else
               "those targets cannot be found (the static method holds m still, so eta does not see it)")
    return (f"about {loss.share:.0%} of the probability m leaves the box through the open sea before the first "
            f"take-off at t = {_clock(loss.until_s)} (estimated from m0 in the run's drift and D; more than "
            f"{BOX_LOSS_WARN:.0%} is warned about): the box is too small for the drift, and {counted}; give a "
            "larger domain.bbox, or take off earlier (mission.delay or mission.schedule)")


def _clock(t: float) -> str:
    """A time in s, with hours and minutes beyond an hour: '10800 s (3 h 00 min)'."""
    if t < 3600:
        return f"{t:g} s"
    h, rest = divmod(int(round(t)), 3600)
    return f"{t:g} s ({h} h {rest // 60:02d} min)"


def measured_loss(metrics: Mapping[str, np.ndarray]) -> tuple[float, float] | None:
    """(outflow, time s) at the first row of a run's metrics (postProcessing/metrics.csv as columns)
    with an agent flying, or None when nobody has flown yet."""
    flying = np.flatnonzero(np.asarray(metrics["flying"]) > 0)
    if len(flying) == 0:
        return None
    k = int(flying[0])
    return float(metrics["outflow"][k]), float(metrics["time"][k])


def measured_line(metrics: Mapping[str, np.ndarray]) -> str | None:
    """'0.498 of m out through the open sea by the first take-off at t = ...' when the run's metrics
    show more than BOX_LOSS_WARN out at the first row with an agent flying, else None."""
    got = measured_loss(metrics)
    if got is None or got[0] <= BOX_LOSS_WARN:
        return None
    return f"{got[0]:.3f} of m out through the open sea by the first take-off at t = {_clock(got[1])}"


def measured_loss_warning(metrics: Mapping[str, np.ndarray], where: str, estimate: float | None = None) -> str | None:
    """One line when the run's metrics (read from `where`) show more than BOX_LOSS_WARN of m out
    through the open sea at the first take-off, with the estimate made before the run; else None."""
    line = measured_line(metrics)
    if line is None:
        return None
    est = "" if estimate is None else f" (estimated before the run: {estimate:.3f})"
    return (f"measured: {line}, in {where}{est}; more than {BOX_LOSS_WARN:.0%}: the box was too small for the "
            "drift, and POS, not eta, is the share of the probability found")


def shows_pos(outflow: float) -> bool:
    """Whether a run's outflow (share of m out through the open sea) makes POS the crew's figure."""
    return outflow > OUTFLOW_SHOWN


def honest_line(eta: float, pos: float, outflow: float) -> str | None:
    """'POS 0.513 (the share of the probability found); eta 0.607 counts the 0.094 that left the box'
    when more than OUTFLOW_SHOWN has left (outflow), else None (eta alone tells it)."""
    if not shows_pos(outflow):
        return None
    return (f"POS {pos:.3f} (the share of the probability found); eta {eta:.3f} counts the "
            f"{max(eta - pos, 0.0):.3f} that left the box")


def eta_rows(eta: float, pos: float, outflow: float) -> list[tuple[str, str]]:
    """The rows of a run's table for eta (4 decimals): eta alone; once more than OUTFLOW_SHOWN of m
    has left the box, POS first as the crew's figure, and eta with the share it counts that left."""
    if not shows_pos(outflow):
        return [("eta (survey accomplishment)", f"{eta:.4f}")]
    return [("POS (the crew's figure)", f"{pos:.4f} (the share of the probability found)"),
            ("eta (survey accomplishment)", f"{eta:.4f} (counts the {max(eta - pos, 0.0):.4f} that left the box "
                                            "as covered)")]


# -- the lines `init` and `run` print ----------------------------------------------------------------

def box_loss_lines(case: Case, setup: RunSetup) -> tuple[list[str], float]:
    """The warning about the box's loss before the first take-off (none or one line), and the
    estimated share."""
    loss = box_loss_before_takeoff(case, setup)
    line = box_loss_warning(loss)
    return ([line] if line else []), loss.share


def init_box_loss_lines(path: Path, s: dict) -> list[str]:
    """`box_loss_lines` of the case `init` has just written at path, with its set-up s. A set-up a
    run would refuse gives one line saying so instead (the run names the fault; the case is whole)."""
    case = Case(path)
    try:
        setup = RunSetup.build(case, s)
    except (SettingsError, CaseFileError, ValueError) as exc:
        return [f"no estimate of what the box loses through the open sea before the first take-off: {exc}"]
    return box_loss_lines(case, setup)[0]


def measured_loss_lines(metrics: Path, estimate: float | None = None) -> list[str]:
    """`measured_loss_warning` of a run's postProcessing/metrics.csv (none or one line)."""
    line = measured_loss_warning(read_csv(metrics), str(metrics), estimate)
    return [line] if line else []
