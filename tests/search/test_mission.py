"""The mission timeline on small Unije cases: flights, take-offs, landings, breaks, base checks."""

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.case.rules import domain_from_settings, resolve_base
from ergosearch.cli import app
from ergosearch.products import write_run_products
from ergosearch.search.loop import Search, effective_settings
from ergosearch.search.mission import Flight, flights

# a small Unije: 150 m cells, a 2-minute delay, 3 flights of 4 min with 1-minute breaks
SMALL = ["mesh.fvm_cell_size=150", "mesh.fem_size=300", "targets.count=300", "control.write_interval=60",
         "mission.delay=120", "mission.flights=3", "mission.endurance=240", "mission.break=60",
         "control.duration=1080", "flow.duration=1800"]


def _csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


@pytest.fixture(scope="module")
def case(tmp_path_factory) -> Path:
    return build_case("unije", tmp_path_factory.mktemp("mission") / "u", SMALL).path


def test_flights_from_the_set_up():
    m = {"delay": 10800.0, "flights": 6, "endurance": 1500.0, "break": 300.0, "schedule": None}
    f = flights(m, 21300.0)
    assert [x.takeoff for x in f] == [10800 + i * 1800 for i in range(6)]
    assert all(x.landing - x.takeoff == 1500 for x in f) and f[-1].landing == 21300
    assert flights(m, 12000.0) == [Flight(1, 10800.0, 12000.0)]  # cut at the end of the search
    assert flights({**m, "endurance": 0.0}, 900.0) == []  # the search ends before the delay is over
    assert flights({"delay": 0.0, "flights": 1, "endurance": 0.0, "break": 0.0, "schedule": None}, 900.0) == \
        [Flight(1, 0.0, 900.0)]
    sch = {**m, "schedule": [[100.0, 400.0], [500.0, 700.0]]}
    assert flights(sch, 600.0) == [Flight(1, 100.0, 400.0), Flight(2, 500.0, 600.0)]


def test_the_timeline_is_flown(case):
    c = Case(case)
    s = c.settings
    summary = Search(c, s).run(restart=True, products=write_run_products)
    m = _csv(case / "postProcessing/metrics.csv")
    a = _csv(case / "postProcessing/agents.csv")
    t, flying = m["time"], m["flying"]
    # nobody flies during the delay and the breaks; nothing is detected then
    ground = (t < 120) | ((t >= 360) & (t < 420)) | ((t >= 660) & (t < 720))
    assert np.all(flying[ground] == 0)
    assert np.all(flying[(t >= 132) & (t < 360)] == 5)
    for lo, hi in ((0, 120), (360, 420), (660, 720)):
        sel = (t >= lo) & (t <= hi)
        assert np.ptp(m["detected"][sel]) == 0 and np.ptp(m["kappa"][sel]) == 0
    assert m["detected"][-1] > 0 and summary.flights == 3  # the areas are 3 km off: little is found in 12 min
    np.testing.assert_allclose(m["detected"] + m["outflow"] + m["remaining"], 1.0, atol=1e-12)
    # one take-off per step, in agent order, at each flight's start
    for f, t0 in ((1, 120.0), (2, 420.0), (3, 720.0)):
        first = [a["time"][(a["flight"] == f) & (a["agent"] == i)].min() for i in range(5)]
        np.testing.assert_allclose(first, t0 + 3.0 * np.arange(5))
        last = a["time"][a["flight"] == f].max()
        assert t0 + 240 - 3 - 1e-9 <= last < t0 + 240
    # clearance from the first step: every pair of agents in the air at least delta apart
    delta = s["agents"]["clearance"]
    for tt in np.unique(a["time"]):
        sel = a["time"] == tt
        z = np.column_stack([a["x"][sel], a["y"][sel]])
        if len(z) > 1:
            d = np.hypot(*(z[:, None] - z[None]).transpose(2, 0, 1))
            assert d[np.triu_indices(len(z), 1)].min() >= delta
    # the agents stay in the water
    dom = domain_from_settings(s, case / "constant")
    import shapely
    assert shapely.contains_xy(dom.water, a["x"], a["y"]).all()


def test_return_to_base_lands_everyone_within_the_endurance(case):
    c = Case(case)
    s = effective_settings(c, None, ["mission.return_to_base=true", "mission.flights=2", "control.duration=720"])
    search = Search(c, s)
    summary = search.run(restart=True)
    a = _csv(case / "postProcessing/agents.csv")
    assert summary.landed_late == 0
    for f, (t0, t1) in ((1, (120, 360)), (2, (420, 660))):
        rows = a[a["flight"] == f]
        for i in range(5):
            r = rows[rows["agent"] == i]
            last = r[np.argmax(r["time"])]
            assert last["time"] < t1 - 1e-9  # landed before the flight's end
            assert (np.hypot(last["x"] - search.mission.base[0], last["y"] - search.mission.base[1])
                    <= search.mission.land_radius + 30.0)


def test_a_resume_across_a_break_gives_the_same_run(case):
    c = Case(case)
    s = c.settings
    Search(c, s).run(restart=True, products=write_run_products)
    ref = (case / "postProcessing/metrics.csv").read_text()
    Search(c, s).run(restart=True, stop_after=130, products=write_run_products)  # stops in the first flight
    Search(c, s).run(products=write_run_products)  # resumes from t = 360 (a write time): the break
    assert (case / "postProcessing/metrics.csv").read_text() == ref


def test_base_on_land_or_outside_is_refused(case):
    s = Case(case).settings
    dom = domain_from_settings(s, case / "constant")
    with pytest.raises(ValueError, match="outside the domain"):
        resolve_base([14.20, 44.64], dom, True, 250.0)
    with pytest.raises(ValueError, match="on land"):
        resolve_base([14.375, 44.64], dom, True, 250.0)  # inland on Losinj
    assert resolve_base([14.3585, 44.640], dom, True, 250.0) is not None
    runner = CliRunner()
    r = runner.invoke(app, ["run", str(case), "--set", "mission.base=[14.375, 44.64]"])
    assert r.exit_code == 2 and "mission.base" in r.output and "on land" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["run", str(case), "--set", "mission.schedule=[[300, 200]]"])
    assert r.exit_code == 2 and "mission.schedule.0" in r.output and "before it takes off" in r.output


def test_a_mission_from_opendrift_particles_starts_at_the_search_start_and_exports(tmp_path):
    import json
    import sys

    import xarray as xr
    sys.path.insert(0, str(Path(__file__).parents[1]))
    from datafiles import opendrift_trajectories

    rng = np.random.default_rng(5)
    lon, lat = rng.normal(14.318, 0.004, 300), rng.normal(44.655, 0.003, 300)
    track = opendrift_trajectories(tmp_path / "leeway.nc", lon, lat)
    args = ["mesh.fvm_cell_size=200", "mesh.fem_size=400", "targets.source=opendrift", f"targets.file={track}",
            "targets.count=100", "mission.delay=3600", "mission.flights=1", "mission.endurance=120",
            "control.duration=3720", "control.write_interval=60"]
    path = build_case("unije", tmp_path / "od", args).path
    c = Case(path)
    assert c.targets_time == 3600.0
    search = Search(c, c.settings)
    search.reset()
    assert search.t == 3600.0 and search.k == 1200
    with xr.open_dataset(track) as ds:  # the targets start on the file's particles at 1 h
        k = int(np.argmin(np.abs((ds.time.values - ds.time.values[0]) / np.timedelta64(1, "s") - 3600)))
        plon, plat = ds.lon.values[:, k], ds.lat.values[:, k]
    px, py = search.setup.domain.projection.to_xy(plon, plat)
    d = np.hypot(search.world.targets.xy[:, None, 0] - px[None], search.world.targets.xy[:, None, 1] - py[None]).min(axis=1)
    assert d.max() < 1e-6
    summary = search.run(restart=True, products=write_run_products)
    m = _csv(path / "postProcessing/metrics.csv")
    assert m["time"][0] == 3600.0 and m["time"][-1] == 3720.0 and summary.steps == 1240
    tracks = json.loads((path / "postProcessing/trajectories.geojson").read_text())
    assert {f["properties"]["agent"] for f in tracks["features"]} == set(range(5))
    with xr.open_dataset(path / "postProcessing/m.nc") as ds:
        assert "m" in ds and ds.sizes["time"] >= 2
    r = CliRunner().invoke(app, ["export", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "out/trajectories.geojson").is_file() and (tmp_path / "out/m.nc").is_file()


def test_run_set_transport_D_overrides_the_case_for_that_run(case):
    c = Case(case)
    assert c.D == pytest.approx(330.0 ** 2 / (2 * 10800.0))
    assert Search(c, c.settings).D == c.D
    assert Search(c, effective_settings(c, None, ["transport.D=0"])).D == 0.0


@pytest.mark.slow
def test_unije_mission_acceptance_compensation_against_none(unije_case, tmp_path):
    """Issue 5's acceptance, by the CLI on the template at the paper's size: the whole mission (3 h of
    drift, 6 flights of 25 min, 5 breaks) with D = e^2/(2t) = 5.04 m^2/s against D = 0, the same
    targets (with their Brownian error) both times."""
    import shutil
    import subprocess
    import sys

    without = tmp_path / "unije-D0"
    shutil.copytree(unije_case, without)
    results = {}
    for name, path, extra in (("with", unije_case, []), ("without", without, ["--set", "transport.D=0"])):
        out = subprocess.run([sys.executable, "-m", "ergosearch.cli", "run", str(path), "--restart", *extra],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        m = _csv(path / "postProcessing/metrics.csv")
        results[name] = (m["eta"][-1], m["kappa"][-1], m["time"][-1], m["flying"])
    eta_w, kappa_w, t_w, fly = results["with"]
    eta_0, kappa_0, t_0, _ = results["without"]
    print(f"with D: eta {eta_w:.4f} kappa {kappa_w:.4f}; D = 0: eta {eta_0:.4f} kappa {kappa_0:.4f}")
    assert t_w == t_0 == 21300.0 and fly.max() == 5 and (fly == 0).sum() == 3600 + 5 * 100
    assert kappa_w > kappa_0
    assert abs(eta_w - kappa_w) <= 0.03
    assert eta_0 - kappa_0 >= 0.04
    assert (unije_case / "postProcessing/trajectories.geojson").is_file()
    assert (unije_case / "postProcessing/m.nc").is_file()


def test_init_refuses_a_base_on_land(tmp_path):
    r = CliRunner().invoke(app, ["init", "unije", str(tmp_path / "u"), "--set", "mesh.fvm_cell_size=200",
                                 "--set", "mesh.fem_size=400", "--set", "mission.base=[14.375, 44.64]"])
    assert r.exit_code == 2 and "mission.base" in r.output and "on land" in r.output
    assert not (tmp_path / "u").exists() and list(tmp_path.iterdir()) == []
