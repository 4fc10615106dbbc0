"""POS as the crew's figure in the report and on the map once m has left the box: a current of
0.2 m/s carries m0, uniform over an open box, out of its east edge (some 0.014 in 10 min); its
report.json, table, figures and page give POS beside eta with the share eta counts that left.
A box walled all round keeps what it showed: eta alone."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from openbox import open_box_case
from typer.testing import CliRunner

from ergosearch.case.builder import build_case
from ergosearch.case.folder import Case
from ergosearch.cli import app
from ergosearch.report import figures
from ergosearch.report.run import Run
from ergosearch.search.boxloss import OUTFLOW_SHOWN, honest_line
from ergosearch.search.loop import Search, effective_settings

runner = CliRunner()


def _run(path: Path) -> Path:
    c = Case(path)
    Search(c, effective_settings(c, None, [])).run(restart=True)
    return path


@pytest.fixture(scope="module")
def drift(tmp_path_factory) -> Path:
    """The open box in a current east, searched from the loss for 10 min (m leaves from the start)."""
    root = tmp_path_factory.mktemp("pos")
    return _run(open_box_case(root, "drift", ["transport.D=0", "mission.delay=0", "control.duration=600",
                                              "control.write_interval=300", "targets.count=100", "agents.count=2"],
                              east=0.2))


@pytest.fixture(scope="module")
def walled(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("walled")
    return _run(build_case("cavity", root / "c", ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05",
                                                  "control.duration=4", "control.write_interval=2",
                                                  "targets.count=20"]).path)


def _page_data(page: Path) -> dict:
    s = page.read_text()
    i = s.index("const DATA = ") + len("const DATA = ")
    return json.loads(s[i:s.index(";\nconst TILES")])


def _words(text: str) -> str:
    """The words of a table's rows in order, without its lines and wrapping (one row's cells side by
    side stay side by side in a wide console; in a narrow one a cell wraps: compare the cells' words)."""
    import re

    return " ".join(re.sub(r"[│┃┌┐└┘├┤┬┴┼─━]", " ", text).split())


def _labels(fig) -> list[str]:
    return fig.axes[0].get_legend_handles_labels()[1]


def test_the_report_gives_pos_with_the_share_that_left(drift, monkeypatch):
    from ergosearch import cli

    monkeypatch.setattr(cli.console, "width", 200)  # the console was made at import, from that moment's COLUMNS
    out = runner.invoke(app, ["report", str(drift), "--html"], env={"COLUMNS": "200"})
    assert out.exit_code == 0, out.output
    run = Run(drift)
    m = run.metrics
    eta, pos, outflow = float(m["eta"][-1]), float(m["detected"][-1]), float(m["outflow"][-1])
    assert 0.01 < outflow < 0.02 and eta - pos == pytest.approx(outflow, abs=1e-12)  # what eta counts that left
    js = json.loads((drift / "report/report.json").read_text())
    assert js["crew_figure"] == "POS" and js["pos"] == pos and js["left_the_box"] == pytest.approx(outflow)
    assert js["crew_line"] == honest_line(eta, pos, outflow)
    assert js["crew_line"] == (f"POS {pos:.3f} (the share of the probability found); eta {eta:.3f} counts the "
                               f"{eta - pos:.3f} that left the box")
    assert js["outflow_at_first_takeoff"] == 0.0 and js["box_loss_line"] is None  # the search began at the loss
    # the table's words, whatever the console's width (a narrow one wraps a cell over several lines)
    table = _words(out.output)
    assert _words(f"POS (the crew's figure) {pos:.4f} (the share of the probability found)") in table
    assert _words(f"eta (survey accomplishment) {eta:.4f} (counts the {eta - pos:.4f} that left the box as covered)") in table


def test_the_figures_draw_pos_beside_eta(drift):
    run = Run(drift)
    m = run.metrics
    fig = figures.eta_kappa_figure(run)
    labels = _labels(fig)
    assert "POS: probability found (the crew's figure)" in labels and "probability detected" not in labels
    assert "η: survey accomplishment (1 − ∫m), counts what left the box" in labels
    ax = fig.axes[0]
    pos_line = next(ln for ln in ax.get_lines() if ln.get_label().startswith("POS"))
    np.testing.assert_array_equal(pos_line.get_ydata(), m["detected"])
    assert re.search(r"\nPOS = 0\.\d{3}, κ = 0\.\d{3}\nη = 0\.\d{3} counts the 0\.01\d that left the box$",
                     ax.get_title("left")), ax.get_title("left")
    figures.plt.close(fig)
    dom = figures.domain_figure(run, run.frame(600.0))
    assert "that left the box" in dom.axes[0].get_title("left") and "POS = " in dom.axes[0].get_title("left")
    figures.plt.close(dom)
    start = figures.domain_figure(run, run.frame(0.0))  # nothing has left yet: eta and kappa, as before
    assert start.axes[0].get_title("left").endswith("\nη = 0.000, κ = 0.000")
    figures.plt.close(start)


def test_the_map_gives_pos_where_something_has_left(drift):
    page = drift / "report/map.html"
    if not page.is_file():  # made by the report test; alone, this test makes it
        assert runner.invoke(app, ["report", str(drift), "--html"]).exit_code == 0
    d = _page_data(page)
    run = Run(drift)
    m = run.metrics
    assert d["pos_shown"] is True
    assert d["metrics"]["pos"] == m["detected"][::max(1, len(m["time"]) // 400)].tolist()
    first, last = d["frames"][0], d["frames"][-1]
    assert first["t"] == 0.0 and first["outflow"] < OUTFLOW_SHOWN and first["crew"] is None
    assert last["t"] == 600.0 and last["crew"] == honest_line(last["eta"], last["pos"], last["outflow"])
    assert last["pos"] == float(m["detected"][-1]) and last["outflow"] == float(m["outflow"][-1])
    text = page.read_text()
    assert "if (DATA.pos_shown) line(M.pos, '#2ca02c')" in text and "fr.crew ? fr.crew" in text


def test_a_walled_box_keeps_eta_alone(walled):
    out = runner.invoke(app, ["report", str(walled)], env={"COLUMNS": "200"})
    assert out.exit_code == 0, out.output
    js = json.loads((walled / "report/report.json").read_text())
    assert js["outflow"] == 0.0 and js["crew_figure"] == "eta" and js["crew_line"] is None
    assert "POS" not in out.output and "left the box" not in out.output
    run = Run(walled)
    fig = figures.eta_kappa_figure(run)
    assert "probability detected" in _labels(fig) and not any("POS" in x for x in _labels(fig))
    m = run.metrics
    assert fig.axes[0].get_title("left") == (f"cavity (dynamic): η = {m['eta'][-1]:.3f}, κ = {m['kappa'][-1]:.3f} "
                                             "at t = 4 s")
    figures.plt.close(fig)
