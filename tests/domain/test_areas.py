import numpy as np
import pytest
import shapely

from ergosearch.case.settings import validate
from ergosearch.case.templates import template_settings
from ergosearch.domain.areas import area_density, initial_density, sample_targets
from ergosearch.domain.geometry import rectangle_domain
from ergosearch.mesh.fvmesh import structured_mesh


@pytest.fixture(scope="module")
def setup():
    s = validate(template_settings("cavity"))
    dom = rectangle_domain(1.0, 1.0, s["domain"]["obstacles"])
    mesh = structured_mesh(dom, 0.005)
    return s["targets"]["areas"], dom, mesh


def test_m0_integrates_to_one_and_each_area_holds_its_weight(setup):
    areas, dom, mesh = setup
    xy, a = mesh.cell_centres[:, :2], mesh.cell_areas
    m0 = initial_density(areas, xy, a)
    assert abs(np.dot(m0, a) - 1.0) <= 1e-12
    assert m0.min() >= 0
    for area in areas:
        inside = area_density(area, xy) > 0
        assert np.dot(m0[inside], a[inside]) == pytest.approx(0.2, abs=1e-12)
    # the uniform areas are flat, the gaussian peaks at its centre
    uni = area_density(areas[2], xy) > 0
    assert np.ptp(m0[uni]) < 1e-9 * m0[uni].max()
    k = np.argmin(np.linalg.norm(xy - areas[0]["centre"], axis=1))
    assert m0[k] == pytest.approx(m0[area_density(areas[0], xy) > 0].max())


def test_area_outside_the_water_is_an_error(setup):
    _, dom, mesh = setup
    bad = [{"kind": "uniform", "weight": 1.0, "centre": [0.75, 0.4], "sigma": None, "radius": 0.01, "polygon": None}]
    with pytest.raises(ValueError, match=r"targets\.areas\.0: the area holds no water cell"):
        initial_density(bad, mesh.cell_centres[:, :2], mesh.cell_areas)


def test_targets_follow_the_weights_and_stay_in_their_areas(setup):
    areas, dom, mesh = setup
    rng = np.random.default_rng(7)
    pts = sample_targets(areas, 1000, dom.water, rng)
    assert pts.shape == (1000, 2)
    assert shapely.contains_xy(dom.water, pts[:, 0], pts[:, 1]).all()
    for k, area in enumerate(areas):
        chunk = pts[200 * k: 200 * (k + 1)]
        assert (area_density(area, chunk) > 0).all()
    g = pts[:200]  # the first gaussian: mean and spread match
    np.testing.assert_allclose(g.mean(axis=0), areas[0]["centre"], atol=0.012)
    assert g.std(axis=0) == pytest.approx([0.05, 0.05], rel=0.2)
    again = sample_targets(areas, 1000, dom.water, np.random.default_rng(7))
    np.testing.assert_array_equal(pts, again)
