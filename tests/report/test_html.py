"""`report --html` in a real browser: Debian's Chromium (make browser) driven by Playwright opens the
page from the file, with the network closed to it: no console error, every layer there, the slider
moves the m overlay; and what the page shows is the run's (times, found targets, the overlay's place)."""

import base64
import io
import json
from pathlib import Path

import numpy as np
import pytest
from datafiles import SMALL_UNIJE
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.cli import app
from ergosearch.search.loop import Search, effective_settings

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run", "--disable-quic"]


@pytest.fixture(scope="module")
def page_file(tmp_path_factory):
    c = build_case("unije", tmp_path_factory.mktemp("html") / "c",
                   [*SMALL_UNIJE, "control.duration=2400", "targets.count=300", "mission.delay=0",
                    "name=Unije <!--</script><script>x", "mission.loss_time=2026-07-14T00:00:00Z"])
    case = Case(c.path)
    Search(case, effective_settings(case, None, [])).run(restart=True)
    r = CliRunner().invoke(app, ["report", str(c.path), "--html"])
    assert r.exit_code == 0, r.output
    out = c.path / "report/map.html"
    assert out.is_file() and "wrote" in r.output and "map.html" in r.output
    return out


def _data(path: Path) -> dict:
    s = path.read_text()
    i = s.index("const DATA = ") + len("const DATA = ")
    return json.loads(s[i:s.index(";\nconst TILES")])


def test_the_page_holds_the_run(page_file):
    from ergosearch.report.run import Run

    run = Run(page_file.parent.parent)
    d = _data(page_file)
    assert [f["t"] for f in d["frames"]] == run.times  # 9 written times: all of them (<= 60)
    assert d["frames"][0]["clock"] is None or d["frames"][0]["clock"].endswith("Z")
    last = d["frames"][-1]
    assert last["eta"] == pytest.approx(float(run.metrics["eta"][-1]))
    found = sum(1 for p in last["targets"] if p[2] == 1)
    assert found == round(last["kappa"] * 300)
    # the overlay covers the search box (lon/lat of its corners) and is not shared by the frames
    box = np.array(d["box"]["geometry"]["coordinates"])
    (s, w), (n, e) = d["bounds"]
    assert abs(box[:, 0].min() - w) < 1e-6 and abs(box[:, 0].max() - e) < 1e-6
    assert abs(box[:, 1].min() - s) < 1e-6 and abs(box[:, 1].max() - n) < 1e-6
    assert len({f["png"] for f in d["frames"]}) == len(d["frames"])
    assert d["name"] == "Unije <!--</script><script>x" and page_file.read_text().count("</script>") == 3
    assert [f["clock"] for f in d["frames"]][:2] == ["2026-07-14T00:00:00Z", "2026-07-14T00:05:00Z"]
    # the first image: the share of its pixels that show m is the share of the box where m0 > 1e-3 vmax
    # (area-weighted over the mesh's cells; pixels are equal areas in Web Mercator, which over this
    # box differ by < 0.3 %)
    from matplotlib.image import imread
    img = imread(io.BytesIO(base64.b64decode(d["frames"][0]["png"].split(",", 1)[1])), format="png")
    shown = float(np.mean(img[..., 3] > 0))
    c = run.case
    x0, y0, x1, y1 = run.domain.outer.bounds
    expect = float(np.dot(c.m0 > 10.0 ** -d["decades"] * d["vmax"], c.mesh.cell_areas)) / ((x1 - x0) * (y1 - y0))
    assert shown == pytest.approx(expect, rel=0.1)
    # where the image puts m's largest cell: its place computed here from the bounds (Web Mercator,
    # row 0 at the north), and the colour there the top of the scale (a flipped or shifted image fails)
    import pyproj
    from matplotlib import colormaps
    k = int(np.argmax(c.m0))
    lon, lat = run.domain.projection.to_lonlat(c.mesh.cell_centres[k:k + 1, 0], c.mesh.cell_centres[k:k + 1, 1])
    merc = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    (X0, X1), (Y0, Y1) = merc.transform([w, e], [s, n])
    px, py = merc.transform(lon[0], lat[0])
    col = int((px - X0) / (X1 - X0) * img.shape[1])
    row = int((Y1 - py) / (Y1 - Y0) * img.shape[0])
    np.testing.assert_allclose(img[row, col, :3], colormaps["viridis"](1.0)[:3], atol=0.02)


@pytest.mark.skipif(not CHROMIUM.is_file(), reason="Debian's chromium is not installed: `make browser` installs it")
def test_the_page_in_a_real_browser(page_file, tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 760})
            console, errors, requests = [], [], []
            page.on("console", lambda m: console.append((m.type, m.text)))
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(page_file.as_uri())
            page.wait_for_function("window.ergosearch !== undefined", timeout=15000)
            layers = page.evaluate("Object.keys(window.ergosearch.layers)")
            assert layers == ["land", "search box", "m (probability)", "flights", "targets", "base"]
            labels = page.eval_on_selector_all(".leaflet-control-layers-overlays label",
                                               "els => els.map(e => e.textContent.trim())")
            assert labels == layers, "every layer is in the layer control"
            on_map = page.evaluate("Object.values(window.ergosearch.layers).every(l => window.ergosearch.map.hasLayer(l))")
            assert on_map
            n_tracks = page.evaluate("window.ergosearch.layers['flights'].getLayers().length")
            n_targets = page.evaluate("window.ergosearch.layers['targets'].getLayers().length")
            assert n_tracks == 0 and n_targets == 300, "at t = 0 nobody has flown yet"
            src0 = page.evaluate("document.querySelector('img.leaflet-image-layer').src")
            clock0 = page.text_content("#es-clock")
            # move the slider as a user does: its value, then the input event
            n = page.evaluate("window.ergosearch.frames.length")
            page.eval_on_selector("#es-time", f"(el) => {{ el.value = '{n - 1}'; el.dispatchEvent(new Event('input')); }}")
            src1 = page.evaluate("document.querySelector('img.leaflet-image-layer').src")
            assert src1 != src0 and src1.startswith("data:image/png;base64,")
            assert page.text_content("#es-clock") != clock0 and "t = 2400 s" in page.text_content("#es-clock")
            n_tracks = page.evaluate("window.ergosearch.layers['flights'].getLayers().length")
            assert n_tracks == len(_data(page_file)["tracks"]["features"]) > 0, "at the end every flight is drawn"
            found = page.evaluate("window.ergosearch.layers['targets'].getLayers()"
                                  ".filter(m => m.options.color === '#2ca02c').length")
            last = _data(page_file)["frames"][-1]
            assert found == sum(1 for p in last["targets"] if p[2] == 1)
            page.keyboard.press("Home")  # the page still answers
            page.screenshot(path=str(tmp_path / "map.png"))
            assert not errors, errors
            assert not [m for m in console if m[0] in ("error", "warning")], console
            assert all(u.startswith(("file:", "data:")) for u in requests), "the page needs no network"
        finally:
            browser.close()


def test_a_background_map_is_optional_and_a_rectangle_has_no_map(page_file, tmp_path):
    from ergosearch.report.html import write_html

    url = "https://tile.openstreetmap.org/{z}/{x}/{y}.png"
    page = write_html(page_file.parent.parent, out=tmp_path / "tiles.html", tiles=url)
    assert f'const TILES = "{url}";' in page.read_text()
    assert "const TILES = null;" in page_file.read_text()
    c = build_case("cavity", tmp_path / "cav", ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.04", "control.duration=2",
                                                "targets.count=10"])
    case = Case(c.path)
    Search(case, effective_settings(case, None, [])).run(restart=True)
    r = CliRunner().invoke(app, ["report", str(c.path), "--html"])
    assert r.exit_code == 2 and "has no geographic position" in r.output and "Traceback" not in r.output
    assert not (c.path / "report").exists(), "refused before anything is drawn"


def test_an_opendrift_cases_page_starts_at_the_targets_time(tmp_path):
    """0/m of an OpenDrift case holds m at the targets' time: the page's first frame is stamped then."""
    from datafiles import opendrift_trajectories

    from ergosearch.report.html import page_data

    rng = np.random.default_rng(3)
    f = opendrift_trajectories(tmp_path / "lw.nc", rng.normal(14.318, 0.004, 200), rng.normal(44.655, 0.003, 200))
    c = build_case("unije", tmp_path / "c", [*SMALL_UNIJE, "targets.source=opendrift", f"targets.file={f}",
                                              "targets.count=50", "mission.delay=3600", "control.duration=3900"])
    case = Case(c.path)
    Search(case, effective_settings(case, None, [])).run(restart=True)
    d = page_data(c.path)
    assert d["frames"][0]["t"] == 3600.0 and d["frames"][0]["clock"] == "2026-07-14T01:00:00Z"
    assert len(d["frames"][0]["targets"]) == 50
