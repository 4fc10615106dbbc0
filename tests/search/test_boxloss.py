"""What the box loses through the open sea before the first take-off (`search.boxloss`), against
numbers worked out by hand: a uniform current out of an open box (the strip it sweeps out), a
diffusion in still water (the survival of a uniform density in a rectangle with absorbing edges),
a box walled all round (nothing), the Unije template's own layout (not warned about, fast at full
size) and the scenario suite's `boundary` layout (half of it gone before anyone flies)."""

import time

import numpy as np
import pytest
import shapely
from conftest import SMALL_CAVITY
from openbox import boundary_areas, open_box_case

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.mesh.fvmesh import infer_grid
from ergosearch.physics.sampler import FlowSampler
from ergosearch.search.boxloss import (
    BOX_LOSS_WARN,
    OUTFLOW_SHOWN,
    BoxLoss,
    box_loss_before_takeoff,
    box_loss_warning,
    estimate_steps,
    honest_line,
    measured_line,
    measured_loss,
)
from ergosearch.search.runsetup import RunSetup, effective_settings

TAU = 10800.0  # the template's mission.delay: 3 h from the loss to the first take-off
FLY = ["mission.delay=10800", "control.duration=10803", "agents.count=1"]
N = 20000  # points for the comparisons with the exact numbers: binomial sd <= 0.0035


def setup_of(path) -> tuple[Case, RunSetup]:
    case = Case(path)
    return case, RunSetup.build(case, case.settings)


def binomial_sd(p: float, n: int) -> float:
    return float(np.sqrt(p * (1 - p) / n))


def test_the_steps_of_the_estimate():
    # Unije: 40 m cells, 0.4 m/s at most, D = 5.04 m^2/s, 3 h: a cell of drift per step (100 s)
    assert estimate_steps(TAU, 40.0, 0.4, 5.04, 3.0) == (108, 100.0)
    # a Brownian spread of more than a cell per step is cut: 100 m cells, D = 50: 100 s
    assert estimate_steps(TAU, 100.0, 0.0, 50.0, 3.0) == (108, 100.0)
    # still water without D: the fewest steps, never fewer than 50
    assert estimate_steps(TAU, 100.0, 0.0, 0.0, 3.0) == (50, 216.0)
    # never shorter than the control step, unless the time to the take-off is shorter
    assert estimate_steps(TAU, 1.0, 10.0, 0.0, 3.0) == (2000, 5.4)  # and at most 2000 steps
    assert estimate_steps(30.0, 100.0, 0.1, 0.0, 3.0) == (50, 0.6)


def test_a_uniform_current_takes_out_the_strip_it_sweeps(tmp_path):
    """0.2 m/s east for 3 h, D = 0: what leaves is m0 on the strip 2160 m wide along the east edge
    (each cell's part that the current carries beyond the box: some 24.5 % of the box)."""
    case, su = setup_of(open_box_case(tmp_path, "drift", [*FLY, "transport.D=0"], east=0.2))
    xy = case.mesh.cell_centres[:, :2]
    u = FlowSampler(case.mesh, su.forcing.flux, su.forcing.times).velocity(xy, 0.0)
    np.testing.assert_allclose(u, np.tile([0.2, 0.0], (len(u), 1)), atol=1e-3)
    h = infer_grid(case.mesh)["h"]
    shift = u.mean(axis=0) * TAU
    stays = shapely.affinity.translate(su.domain.outer, -shift[0], -shift[1])  # where a point stays in the box
    cells = shapely.box(xy[:, 0] - h / 2, xy[:, 1] - h / 2, xy[:, 0] + h / 2, xy[:, 1] + h / 2)
    w = case.m0 * case.mesh.cell_areas
    expect = float(np.dot(w, shapely.area(shapely.difference(cells, stays)) / h ** 2) / w.sum())
    assert 0.23 < expect < 0.26
    loss = box_loss_before_takeoff(case, su, n=N)
    assert loss.until_s == TAU and loss.steps >= 50
    assert abs(loss.share - expect) < 4 * binomial_sd(expect, N), (loss.share, expect)
    # the estimate of the CLI: its own 4000 points, the same each time
    one, two = box_loss_before_takeoff(case, su), box_loss_before_takeoff(case, su)
    assert one == two and abs(one.share - expect) < 4 * binomial_sd(expect, 4000)
    assert box_loss_warning(one).startswith(f"about {one.share:.0%} of the probability m leaves the box")


def survival(a: np.ndarray, b: np.ndarray, lo: float, hi: float, Dt: float) -> np.ndarray:
    """The share of a density uniform on [a, b] (K,) m still in [lo, hi] m with absorbing ends after
    a diffusion of D t m^2: the sine series of the heat equation (a part outside [lo, hi] is out at once)."""
    n = np.arange(1, 400)
    frac = (np.minimum(b, hi) - np.maximum(a, lo)) / (b - a)
    a, b = np.maximum(a, lo)[:, None], np.minimum(b, hi)[:, None]
    L = hi - lo
    k = n * np.pi / L
    c = (2 / L) * (np.cos(k * (a - lo)) - np.cos(k * (b - lo))) / (k * (b - a))
    return frac * np.sum(c * (1 - np.cos(n * np.pi)) / k * np.exp(-k ** 2 * Dt), axis=1)


def test_a_diffusion_in_still_water_leaves_as_the_exact_survival_says(tmp_path):
    """D = 50 m^2/s for 3 h in still water, m0 uniform over the box: each cell's share still in is
    Sx Sy, the survival of a uniform density on its side in the box's width and height with
    absorbing ends (the open sea takes what reaches it; the box's edges are straight to within 10 m
    here, taken at their mean places). Counting only where the steps end would miss the paths that
    cross and come back within a step: some 0.02 less with the estimate's 100 s steps."""
    case, su = setup_of(open_box_case(tmp_path, "diff", [*FLY, "transport.D=50"], east=None, cell=100.0))
    assert su.diffusion.total == 50.0
    to_xy, lon, lat = su.domain.projection.to_xy, np.linspace(14.27, 14.38, 101), np.linspace(44.57, 44.70, 101)
    west, east = (float(to_xy(np.full(101, x), lat)[0].mean()) for x in (14.27, 14.38))
    south, north = (float(to_xy(lon, np.full(101, y))[1].mean()) for y in (44.57, 44.70))
    h = infer_grid(case.mesh)["h"]
    x, y = case.mesh.cell_centres[:, 0], case.mesh.cell_centres[:, 1]
    still = (survival(x - h / 2, x + h / 2, west, east, 50.0 * TAU)
             * survival(y - h / 2, y + h / 2, south, north, 50.0 * TAU))
    w = case.m0 * case.mesh.cell_areas
    expect = 1 - float(np.dot(w, still) / w.sum())
    assert 0.27 < expect < 0.29
    loss = box_loss_before_takeoff(case, su, n=N)
    assert abs(loss.share - expect) < 4 * binomial_sd(expect, N), (loss.share, expect)


def test_a_box_walled_all_round_loses_nothing(tmp_path):
    case, su = setup_of(build_case("cavity", tmp_path / "c", [*SMALL_CAVITY, "control.duration=2"]).path)
    assert su.domain.outer_is_wall
    loss = box_loss_before_takeoff(case, su)
    assert loss == BoxLoss(0.0, 0.0) and box_loss_warning(loss) is None


def test_the_boundary_layout_loses_half_before_anyone_flies(tmp_path):
    """The scenario suite's `boundary` layout (two groups 900 m inside the open edges, 3 h before
    the first take-off): its runs lose half of their targets before the first take-off."""
    case, su = setup_of(build_case("unije", tmp_path / "b", [
        "mesh.fvm_cell_size=200", "mesh.fem_size=400", f"targets.areas={boundary_areas()}"]).path)
    loss = box_loss_before_takeoff(case, su)
    assert loss.until_s == TAU and 0.40 < loss.share < 0.60, loss
    line = box_loss_warning(loss)
    assert line is not None and "too small for the drift" in line and "domain.bbox" in line
    assert "mission.delay" in line and "t = 10800 s (3 h 00 min)" in line and "eta will count what left" in line
    static = box_loss_before_takeoff(case, RunSetup.build(case, effective_settings(case, "static", [])))
    assert static.share == loss.share and not static.moved  # the targets drift out all the same
    assert "the static method holds m still" in box_loss_warning(static)


@pytest.mark.slow
def test_the_templates_layout_is_not_warned_about_and_the_estimate_is_fast(unije_case):
    case, su = setup_of(unije_case)
    _ = case.mesh, case.m0
    t0 = time.perf_counter()
    loss = box_loss_before_takeoff(case, su)
    seconds = time.perf_counter() - t0
    assert seconds < 2.0, f"{seconds:.2f} s on the Unije template at full size"
    assert loss.until_s == TAU and loss.share < BOX_LOSS_WARN and box_loss_warning(loss) is None


def test_the_measured_loss_and_the_crews_line():
    metrics = {"time": np.array([0.0, 3.0, 6.0, 9.0]), "outflow": np.array([0.0, 0.2, 0.3, 0.4]),
               "flying": np.array([0, 0, 1, 1])}
    assert measured_loss(metrics) == (0.3, 6.0)
    assert measured_line(metrics) == "0.300 of m out through the open sea by the first take-off at t = 6 s"
    assert measured_line(dict(metrics, outflow=metrics["outflow"] / 4)) is None  # 0.075: below 10 %
    assert measured_loss(dict(metrics, flying=np.zeros(4))) is None
    assert honest_line(0.607, 0.513, 0.094) == ("POS 0.513 (the share of the probability found); eta 0.607 counts "
                                                "the 0.094 that left the box")
    assert honest_line(0.6, 0.6, OUTFLOW_SHOWN) is None
