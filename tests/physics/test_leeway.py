"""The Leeway model: the table, the equations OpenDrift's Leeway applies, the ensemble moments."""

import math

import numpy as np
import pytest
from scipy.stats import truncnorm

from ergosearch.physics.leeway import LeewayEnsemble, jibe_rate, leeway_class, leeway_classes, mean_leeway


def test_the_table_holds_the_published_classes():
    t = leeway_classes()
    assert len(t) == 85 and list(t)[0] == "PIW-1" and list(t)[-1] == "MED-WASTE-7"
    p = t["PIW-1"]  # Allen & Plourde (1999): person in water, unknown state
    assert (p.dw_slope, p.dw_offset, p.dw_std) == (0.96, 0.0, 12.0)
    assert p.cw_slope == (0.54, -0.54) and p.cw_std == (9.4, 9.4)
    r = t["LIFE-RAFT-DB-10"]
    assert (r.dw_slope, r.dw_offset, r.dw_std) == (3.52, -2.50, 6.10)
    assert r.cw_slope == (0.62, -0.45) and r.cw_offset == (-3.00, -0.20) and r.cw_std == (3.50, 3.60)
    with pytest.raises(ValueError, match="unknown Leeway object class 'PIW-9'.*PIW-1, PIW-2"):
        leeway_class("PIW-9")


def test_one_object_moves_as_the_leeway_equations_say():
    """No error terms, wind 10 m/s toward the east: downwind a_d W + b_d, crosswind a_c W + b_c (cm/s),
    the crosswind term on the side OpenDrift's update puts it (+ to the left of downwind: north here)."""
    obj = leeway_class("LIFE-RAFT-DB-10")
    ens = LeewayEnsemble(obj, np.array([0, 1], np.int8), np.zeros(2), np.zeros(2), np.array([0.62, -0.45]),
                         np.array([-3.00, -0.20]), jibe_rate(0.04))
    v = ens.velocity(np.array([0, 1]), np.array([[10.0, 0.0], [10.0, 0.0]]))
    down = (3.52 * 10 - 2.50) / 100
    np.testing.assert_allclose(v[:, 0], [down, down], rtol=0, atol=1e-15)
    np.testing.assert_allclose(v[:, 1], [(0.62 * 10 - 3.00) / 100, (-0.45 * 10 - 0.20) / 100], rtol=0, atol=1e-15)
    # the same in a frame turned by 30 degrees: the formula is frame-free
    a = math.radians(30)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    w = (rot @ np.array([10.0, 0.0]))[None].repeat(2, 0)
    np.testing.assert_allclose(ens.velocity(np.array([0, 1]), w), v @ rot.T, rtol=0, atol=1e-15)


def test_the_drawn_coefficients_have_the_tables_spread():
    """eps_d: N(0, s_d) without upwind slopes (a truncated normal), eps_c: N(0, s_side); sides alternate."""
    obj = leeway_class("PIW-1")
    ens = LeewayEnsemble.draw(obj, 200_000, np.random.default_rng(5), 0.04)
    tn = truncnorm(-20 * 0.96 / 12.0, np.inf, loc=0, scale=12.0)  # eps_d >= -20 a_d
    assert ens.eps_d.min() >= -20 * 0.96
    assert abs(ens.eps_d.mean() - tn.mean()) < 4 * tn.std() / math.sqrt(2e5)
    assert abs(ens.eps_d.var() / tn.var() - 1) < 0.015
    assert abs(obj.dw_eps_mean() - tn.mean()) < 1e-12 and abs(obj.dw_eps_var() - tn.var()) < 1e-9
    assert abs(ens.eps_c.std() / 9.4 - 1) < 0.01
    np.testing.assert_array_equal(ens.side[:6], [0, 1, 0, 1, 0, 1])
    np.testing.assert_array_equal(ens.cw_slope[:2], [0.54, -0.54])


def test_jibes_flip_the_crosswind_slope_at_the_hourly_probability():
    obj = leeway_class("PIW-1")
    ens = LeewayEnsemble.draw(obj, 100_000, np.random.default_rng(2), 0.04)
    before = ens.cw_slope.copy()
    rng = np.random.default_rng(3)
    for _ in range(60):  # one hour in 60 s steps
        ens.jibe(60.0, rng)
    flipped = np.mean(ens.cw_slope != before)
    # an odd number of jibes in one hour at rate r: (1 - exp(-2 r h)) / 2, about 0.04 for p = 0.04
    r = -math.log(1 - 0.04) / 3600
    expect = (1 - math.exp(-2 * r * 3600)) / 2
    assert abs(flipped - expect) < 4 * math.sqrt(expect / 1e5)
    assert np.all(np.abs(ens.cw_slope) == 0.54) and np.all(ens.cw_offset == 0.0)


def test_the_mean_leeway_is_the_ensembles():
    obj = leeway_class("LIFE-RAFT-DB-10")
    ens = LeewayEnsemble.draw(obj, 400_000, np.random.default_rng(9), 0.04)
    wind = np.array([3.0, -7.0])
    v = ens.velocity(np.arange(400_000), np.tile(wind, (400_000, 1)))
    m = mean_leeway(obj, wind[None])[0]
    assert np.linalg.norm(v.mean(axis=0) - m) < 4 * v.std(axis=0).max() / math.sqrt(4e5)
