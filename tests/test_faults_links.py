"""Faults of issue 21: planted links, and every product written whole or not at all.

A case that arrives by zip or git may hold links: `.ergosearch.lock -> ~/.bashrc`, a
`report/report.json` or `postProcessing/m.nc` that points out of the case. ergosearch never
follows one of them: the lock is never a link, a folder, a FIFO or a file it did not write, and a
product path that is a link (or a folder of the case that a link takes out of it) is refused,
named, before anything is written; the link's target is never touched. Every product (figures,
VTK, JSON, the page, the animation, the exports) is written to a temporary file and renamed over
the old one, so a SIGTERM or a full disk leaves the old file whole, and a clean rerun leaves no
temporary file behind. Case names are drawn and written as plain text (mathtext, HTML, KML, GPX).

Every command is the real CLI in a subprocess (`es`); the victims of the links live outside the
case, in tmp_path/outside."""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import signal
import stat
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from pathlib import Path

import meshio
import numpy as np
import pytest
import test_bad_input as bad
from PIL import Image
from test_bad_input import check_refused, es, files_of

from ergosearch.io.safewrite import TMP_MARK

cavity, unije, startup = bad.cavity, bad.unije, bad.startup  # the suite's fixtures, registered here

SECRET = b"export PATH=$HOME/bin:$PATH  # the user's own file: ergosearch must never touch it\n"


def _env() -> dict:
    return {"COLUMNS": "200", "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root")}


def _outside(tmp_path: Path) -> Path:
    """A folder outside the case with a victim file (the ~/.bashrc of the issue)."""
    out = tmp_path / "outside"
    out.mkdir(exist_ok=True)
    (out / "bashrc").write_bytes(SECRET)
    return out


def _state(p: Path):
    """What a path is, without following it: (kind, link target or bytes)."""
    if not os.path.lexists(p):
        return ("missing", None)
    st = os.lstat(p)
    if stat.S_ISLNK(st.st_mode):
        return ("link", os.readlink(p))
    if stat.S_ISDIR(st.st_mode):
        return ("folder", sorted(os.listdir(p)))
    if stat.S_ISFIFO(st.st_mode):
        return ("fifo", None)
    return ("file", p.read_bytes(), st.st_nlink)


def _copy(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest, symlinks=True)
    return dest


@pytest.fixture(scope="module")
def reported(cavity, tmp_path_factory) -> Path:
    """The small cavity case with its report written."""
    case = _copy(cavity, tmp_path_factory.mktemp("links") / "c")
    out = es("report", case)
    assert out.returncode == 0, out.stderr[-2000:]
    return case


# -- the lock -------------------------------------------------------------------------------------

def _lock_link_out(case: Path, outside: Path) -> None:
    (case / ".ergosearch.lock").symlink_to(outside / "bashrc")


def _lock_dangling(case: Path, outside: Path) -> None:
    (case / ".ergosearch.lock").symlink_to(outside / "not-there")


def _lock_link_inside(case: Path, outside: Path) -> None:
    (case / ".ergosearch.lock").symlink_to("constant/search.yaml")


def _lock_folder(case: Path, outside: Path) -> None:
    (case / ".ergosearch.lock").mkdir()
    (case / ".ergosearch.lock" / "notes.txt").write_bytes(SECRET)


def _lock_fifo(case: Path, outside: Path) -> None:
    os.mkfifo(case / ".ergosearch.lock")


def _lock_hard_link(case: Path, outside: Path) -> None:
    os.link(outside / "bashrc", case / ".ergosearch.lock")


def _lock_foreign(case: Path, outside: Path) -> None:
    (case / ".ergosearch.lock").write_bytes(SECRET)


LOCK = [  # (name, how the lock path is planted, the command, what the message names)
    ("lock a link to a file outside (run)", _lock_link_out, ["run"], [".ergosearch.lock", "link"]),
    ("lock a link to a file outside (run --restart)", _lock_link_out, ["run", "--restart"], [".ergosearch.lock", "link"]),
    ("lock a link to a file outside (export)", _lock_link_out, ["export"], [".ergosearch.lock", "link"]),
    ("lock a link to a file outside (init --force)", _lock_link_out, ["init --force"], [".ergosearch.lock"]),
    ("lock a dangling link", _lock_dangling, ["run"], [".ergosearch.lock", "link"]),
    ("lock a link inside the case", _lock_link_inside, ["run"], [".ergosearch.lock", "link"]),
    ("lock a folder", _lock_folder, ["run"], [".ergosearch.lock", "folder"]),
    ("lock a FIFO", _lock_fifo, ["run"], [".ergosearch.lock", "FIFO"]),
    ("lock a hard link to a file outside", _lock_hard_link, ["run"], [".ergosearch.lock", "hard links"]),
    ("lock a file ergosearch did not write", _lock_foreign, ["run"], [".ergosearch.lock", "not a lock file"]),
]


@pytest.mark.parametrize("name, plant, command, named", LOCK, ids=[f[0] for f in LOCK])
def test_a_planted_lock_is_refused_and_left_as_it_is(cavity, tmp_path, startup, name, plant, command, named):
    outside = _outside(tmp_path)
    case = _copy(cavity, tmp_path / "c")
    (case / ".ergosearch.lock").unlink(missing_ok=True)
    plant(case, outside)
    lock, victim = _state(case / ".ergosearch.lock"), files_of(outside)
    before = files_of(case)
    args = ["init", "cavity", case, "--force"] if command == ["init --force"] else [command[0], case, *command[1:]]
    check_refused(es(*args), case, before, named, startup)
    assert _state(case / ".ergosearch.lock") == lock, "the lock path changed"
    assert files_of(outside) == victim, "a file outside the case changed"
    assert not (outside / "not-there").exists()


def test_the_lock_of_a_run_is_made_and_released_as_before(cavity, tmp_path):
    """The good path holds: no lock file yet, one of ours left empty by a finished run."""
    case = _copy(cavity, tmp_path / "c")
    (case / ".ergosearch.lock").unlink(missing_ok=True)
    assert es("run", case).returncode == 0
    assert (case / ".ergosearch.lock").read_bytes() == b""
    assert es("run", case).returncode == 0  # its own (empty) lock file is taken again


# -- planted links among the report's products ----------------------------------------------------

def _link_to_outside(rel: str):
    def plant(case: Path, outside: Path) -> None:
        p = case / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.unlink(missing_ok=True)
        p.symlink_to(outside / "bashrc")
    return plant


def _dangling(rel: str):
    def plant(case: Path, outside: Path) -> None:
        p = case / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.unlink(missing_ok=True)
        p.symlink_to(outside / "not-there")
    return plant


def _link_inside(rel: str, target: str):
    def plant(case: Path, outside: Path) -> None:
        p = case / rel
        p.unlink(missing_ok=True)
        p.symlink_to(os.path.relpath(case / target, p.parent))
    return plant


def _folder_out(rel: str):
    """The case's folder `rel` moved out of the case and a link left in its place."""
    def plant(case: Path, outside: Path) -> None:
        away = outside / Path(rel).name
        (case / rel).mkdir(parents=True, exist_ok=True)
        shutil.move(case / rel, away)
        (case / rel).symlink_to(away)
    return plant


def _a_folder(rel: str):
    def plant(case: Path, outside: Path) -> None:
        p = case / rel
        p.unlink(missing_ok=True)
        p.mkdir()
        (p / "mine.txt").write_bytes(SECRET)
    return plant


def _a_fifo(rel: str):
    def plant(case: Path, outside: Path) -> None:
        p = case / rel
        p.unlink(missing_ok=True)
        os.mkfifo(p)
    return plant


REPORT = [  # (name, plant, report options, what the message names)
    ("report.json a link out", _link_to_outside("report/report.json"), [], ["report/report.json", "link"]),
    ("eta_kappa.png a link out", _link_to_outside("report/eta_kappa.png"), [], ["report/eta_kappa.png", "link"]),
    ("timing.png a link out", _link_to_outside("report/timing.png"), [], ["report/timing.png", "link"]),
    ("domain PNG a link out", _link_to_outside("report/domain_2.png"), [], ["report/domain_2.png", "link"]),
    ("m VTU a link out", _link_to_outside("report/m_2.vtu"), [], ["report/m_2.vtu", "link"]),
    ("u VTU a link out", _link_to_outside("report/u_2.vtu"), [], ["report/u_2.vtu", "link"]),
    ("domain PNG of --time a link out", _link_to_outside("report/domain_1.png"), ["--time", "1"],
     ["report/domain_1.png", "link"]),
    ("GIF a link out", _link_to_outside("report/search.gif"), ["--animate"], ["report/search.gif", "link"]),
    ("overlay.png a link out", _link_to_outside("report/overlay.png"), ["overlay"], ["report/overlay.png", "link"]),
    ("overlay.json a link out", _link_to_outside("report/overlay.json"), ["overlay"], ["report/overlay.json", "link"]),
    ("report.json a dangling link", _dangling("report/report.json"), [], ["report/report.json", "link"]),
    ("report.json a link to the set-up", _link_inside("report/report.json", "constant/search.yaml"), [],
     ["report/report.json", "link"]),
    ("report.json a folder", _a_folder("report/report.json"), [], ["report/report.json", "folder"]),
    ("report.json a FIFO", _a_fifo("report/report.json"), [], ["report/report.json", "FIFO"]),
    ("report folder a link out", _folder_out("report"), [], ["report", "a link out of the case"]),
]


@pytest.mark.parametrize("name, plant, options, named", REPORT, ids=[f[0] for f in REPORT])
def test_a_planted_report_product_is_refused_before_anything_is_written(reported, tmp_path, startup, name, plant,
                                                                          options, named):
    outside = _outside(tmp_path)
    case = _copy(reported, tmp_path / "c")
    plant(case, outside)
    before, victim = files_of(case), files_of(outside)
    states = {p: _state(p) for p in (case / "report").iterdir()}
    if options == ["overlay"]:
        other = _copy(reported, tmp_path / "d")
        out = es("report", case, other)
    else:
        out = es("report", case, *options)
    check_refused(out, case, before, named, startup)
    assert files_of(outside) == victim, "a file outside the case changed"
    assert {p: _state(p) for p in (case / "report").iterdir()} == states, "a report file changed"
    assert not (outside / "not-there").exists()


def test_a_planted_page_link_is_refused(unije, tmp_path, startup):
    outside = _outside(tmp_path)
    case = _copy(unije, tmp_path / "u")
    _link_to_outside("report/map.html")(case, outside)
    before, victim = files_of(case), files_of(outside)
    check_refused(es("report", case, "--html"), case, before, ["report/map.html", "link"], startup)
    assert files_of(outside) == victim


# -- planted links among the exports --------------------------------------------------------------

def _first(pattern: str):
    """A planted link in place of the first existing file of `pattern` under the case."""
    def plant(case: Path, outside: Path) -> None:
        p = sorted(case.glob(pattern))[0]
        p.unlink()
        p.symlink_to(outside / "bashrc")
    return plant


EXPORT = [  # (name, plant, export options (or "run": the run's own end products), what the message names)
    ("m.nc a link out", _link_to_outside("postProcessing/m.nc"), [], ["postProcessing/m.nc", "link"]),
    ("m.nc a dangling link", _dangling("postProcessing/m.nc"), [], ["postProcessing/m.nc", "link"]),
    ("m.nc a folder", _a_folder("postProcessing/m.nc"), [], ["postProcessing/m.nc"]),
    ("trajectories a link out", _link_to_outside("postProcessing/trajectories.geojson"), [],
     ["trajectories.geojson", "link"]),
    ("a .plan a link out", _first("postProcessing/plans/*.plan"), [], [".plan", "link"]),
    ("a .waypoints a link out", _first("postProcessing/plans/*.waypoints"), [], [".waypoints", "link"]),
    ("flights.kml a link out", _link_to_outside("postProcessing/plans/flights.kml"), [], ["flights.kml", "link"]),
    ("flights.gpx a link out", _link_to_outside("postProcessing/plans/flights.gpx"), [], ["flights.gpx", "link"]),
    ("plans folder a link out", _folder_out("postProcessing/plans"), [], ["postProcessing/plans", "link"]),
    ("m.nc a link out, on the run's end products", _link_to_outside("postProcessing/m.nc"), "run",
     ["postProcessing/m.nc", "link"]),
    ("a .plan a link out, on the run's end products", _first("postProcessing/plans/*.plan"), "run", [".plan", "link"]),
]


@pytest.mark.parametrize("name, plant, options, named", EXPORT, ids=[f[0] for f in EXPORT])
def test_a_planted_export_is_refused_before_anything_is_written(unije, tmp_path, startup, name, plant, options,
                                                                named):
    outside = _outside(tmp_path)
    case = _copy(unije, tmp_path / "u")
    plant(case, outside)
    before, victim = files_of(case), files_of(outside)
    if options == "run":  # a finished run killed before its end products: a rerun writes only them
        (case / "postProcessing/targets.csv").unlink()
        before = files_of(case)
        out = es("run", case)
    else:
        out = es("export", case, *options)
    check_refused(out, case, before, named, startup)
    assert files_of(outside) == victim, "a file outside the case changed"
    assert not (outside / "not-there").exists()


def test_export_out_into_a_folder_with_a_link_is_refused(unije, tmp_path, startup):
    outside = _outside(tmp_path)
    case = _copy(unije, tmp_path / "u")
    dest = tmp_path / "mine"
    dest.mkdir()
    (dest / "m.nc").symlink_to(outside / "bashrc")
    before, victim = files_of(case), files_of(outside)
    check_refused(es("export", case, "--out", dest), case, before, ["m.nc", "link"], startup)
    assert files_of(outside) == victim and os.listdir(dest) == ["m.nc"]


# -- a SIGTERM during report: the old file whole or the new one whole -----------------------------

def _whole(p: Path) -> None:
    """The product opens in the tool that reads it (or the test fails)."""
    assert p.stat().st_size > 0, f"{p} is empty"
    if p.suffix == ".png":
        with Image.open(p) as im:
            im.load()
    elif p.suffix == ".vtu":
        meshio.read(p)
    elif p.suffix == ".json":
        json.loads(p.read_text())


def test_a_sigterm_during_report_leaves_every_product_whole(reported, tmp_path):
    case = _copy(reported, tmp_path / "c")
    folder = case / "report"
    old = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert {"report.json", "eta_kappa.png", "domain_2.png", "m_2.vtu", "u_2.vtu"} <= set(old)
    t0 = time.perf_counter()
    assert es("report", case).returncode == 0
    whole = time.perf_counter() - t0
    rng = np.random.default_rng(21)
    for moment in sorted(rng.uniform(0.35, 1.0, size=6) * whole):
        p = subprocess.Popen([sys.executable, "-m", "ergosearch.cli", "report", str(case)], env=_env(),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(moment)
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=60)
        for name, data in old.items():
            f = folder / name
            assert f.is_file() and not f.is_symlink(), f"{name} gone after a SIGTERM at {moment:.2f} s"
            if f.read_bytes() != data:
                _whole(f)  # a new one, whole
    assert es("report", case).returncode == 0  # a clean rerun
    left = [p.name for p in folder.iterdir() if TMP_MARK in p.name]
    assert not left, f"temporary files left: {left}"
    for p in folder.iterdir():
        _whole(p)


def test_a_stale_temporary_file_of_a_live_process_is_not_removed(reported, tmp_path):
    """Only the temporary files of writers that died are removed: one of a live process, and a
    user's file with a similar name, are left."""
    case = _copy(reported, tmp_path / "c")
    live = case / "report" / f".eta_kappa{TMP_MARK}{os.getpid()}-abcdefgh.png"
    dead = case / "report" / f".eta_kappa{TMP_MARK}999999999-abcdefgh.png"
    mine = case / "report" / "eta_kappa.es-tmp-notes.png"
    for p in (live, dead, mine):
        p.write_bytes(SECRET)
    assert es("report", case).returncode == 0
    assert live.read_bytes() == SECRET and mine.read_bytes() == SECRET and not dead.exists()


# -- a full disk: one message naming the file, the old file whole ---------------------------------

def _es_limited(limit: int, *args):
    """`es` with a file-size limit (RLIMIT_FSIZE; SIGXFSZ ignored: a write past it fails with EFBIG,
    as on a full disk)."""
    def limit_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "ergosearch.cli", *map(str, args)], capture_output=True, text=True,
                         env=_env(), timeout=300, preexec_fn=limit_files)
    out.seconds = time.perf_counter() - t0
    return out


def check_failed_whole(out, case: Path, before: dict, named: list[str]) -> None:
    """A write that fails part-way (a full disk): exit 2, one message naming the file, no traceback,
    every file of the case as it was (the old product whole), no temporary file left. (No time
    limit: the product is computed before its write fails.)"""
    text = out.stdout + out.stderr
    assert out.returncode == 2, text[-3000:]
    assert "Traceback" not in text and "HDF5-DIAG" not in text, text[-3000:]
    for part in named:
        assert part in text, f"{part!r} not in: {text[-2000:]}"
    assert files_of(case) == before, "a file of the case changed"
    _no_temporaries(case)


def _no_temporaries(case: Path) -> None:
    left = [str(p) for p in case.rglob(f"*{TMP_MARK}*")]
    assert not left, f"temporary files left: {left}"


def test_a_file_size_limit_during_export_names_m_nc_and_keeps_it(unije, tmp_path):
    case = _copy(unije, tmp_path / "u")
    before = files_of(case)
    sizes = {k: len(v) for k, v in before.items()}
    limit = sizes["postProcessing/m.nc"] // 2
    assert sizes["postProcessing/trajectories.geojson"] < limit, sizes  # the tracks fit, m.nc does not
    out = _es_limited(limit, "export", case)
    check_failed_whole(out, case, before, ["postProcessing/m.nc", "kept"])
    assert "File too large" in out.stderr or "ulimit -f" in out.stderr, out.stderr


@contextmanager
def _tmpfs(where: Path, size: str):
    where.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], check=True,
                   capture_output=True)
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def test_a_full_disk_during_export_names_m_nc_and_keeps_it(unije, tmp_path):
    """A real full disk: the case on a tmpfs with a size (as root), filled up to less than m.nc."""
    with _tmpfs(tmp_path / "fs", "256m") as fs:
        case = _copy(unije, fs / "u")
        before = files_of(case)
        m_nc, tracks = len(before["postProcessing/m.nc"]), len(before["postProcessing/trajectories.geojson"])
        st = os.statvfs(fs)
        free = st.f_bavail * st.f_frsize - (3 * 4096 + m_nc // 2)  # the tracks (and the lock) fit, m.nc does not
        assert tracks < 4096 < m_nc // 2, (tracks, m_nc)
        with open(fs / "filler", "wb") as f:
            f.truncate(0)
            for _ in range(free // (1 << 20)):
                f.write(b"\0" * (1 << 20))
            f.write(b"\0" * (free % (1 << 20)))
        out = es("export", case)
        (fs / "filler").unlink()
        check_failed_whole(out, case, before, ["postProcessing/m.nc", "kept"])
        assert "No space left" in out.stderr or "disk is full" in out.stderr, out.stderr


def test_a_full_disk_during_report_names_the_figure_and_keeps_it(reported, tmp_path):
    case = _copy(reported, tmp_path / "c")
    before = files_of(case)
    out = _es_limited(4096, "report", case)
    check_failed_whole(out, case, before, ["report/eta_kappa.png", "File too large", "kept"])


# -- markup in a name: plain text in the figures, escaped in the page, the KML and the GPX -------

def _rename(case: Path, name: str) -> None:
    """Give the case (its set-up and the set-up its run used) another name."""
    for rel in ("constant/search.yaml", "postProcessing/search.yaml"):
        p = case / rel
        if p.is_file():
            text, n = re.subn(r"(?m)^name:.*$", lambda _: f"name: {json.dumps(name)}", p.read_text())
            assert n == 1, f"no name: line in {rel}"
            p.write_text(text)


MATH = r"$\notacommand$ and $x^$"
MARKUP = "<script>alert('x')</script> & <b>bold</b> $\\notacommand$"


def test_mathtext_in_a_name_is_drawn_as_plain_text(reported, tmp_path):
    case = _copy(reported, tmp_path / "c")
    _rename(case, MATH)
    out = es("report", case, "--animate")
    text = out.stdout + out.stderr
    assert out.returncode == 0 and "Traceback" not in text and "ParseException" not in out.stderr, text[-3000:]
    assert json.loads((case / "report/report.json").read_text())["name"] == MATH
    for p in (case / "report").glob("*.png"):
        _whole(p)


def test_mathtext_in_a_folder_name_is_drawn_as_plain_text_in_the_overlay(reported, tmp_path):
    a = _copy(reported, tmp_path / "a$\\notacommand$")
    b = _copy(reported, tmp_path / "b$x^$")
    out = es("report", a, b)
    text = out.stdout + out.stderr
    assert out.returncode == 0 and "Traceback" not in text, text[-3000:]
    _whole(a / "report/overlay.png")
    assert [c["label"].split(" (")[0] for c in json.loads((a / "report/overlay.json").read_text())["cases"]] == \
        [a.name, b.name]


def test_markup_in_a_name_is_escaped_in_the_page(unije, tmp_path):
    case = _copy(unije, tmp_path / "u")
    _rename(case, MARKUP)
    out = es("report", case, "--html")
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    page = (case / "report/map.html").read_text()
    assert "<script>alert" not in page and "<b>bold" not in page
    assert "&lt;script&gt;alert" in page.split("</title>")[0]


@pytest.mark.parametrize("kind", ["kml", "gpx"])
def test_markup_in_a_name_is_escaped_in_the_kml_and_gpx(unije, tmp_path, kind):
    case = _copy(unije, tmp_path / "u")
    _rename(case, MARKUP)
    out = es("export", case)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    p = case / f"postProcessing/plans/flights.{kind}"
    text = p.read_text()
    assert "<script>" not in text and "<b>" not in text
    names = [e.text for e in ET.parse(p).iter() if e.tag.endswith("}name") and e.text]
    assert any(MARKUP in n for n in names), names[:5]


def test_the_file_counts_its_faults():
    assert N_FAULTS == (len(LOCK) + len(REPORT) + 1 + len(EXPORT) + 1  # planted links
                        + 2  # SIGTERM trials; a live process's temporary file kept
                        + 3  # full disk (a tmpfs, a file-size limit): export, report
                        + 2 + 1 + 2)  # markup: the figures, the overlay, the page, the KML and the GPX


N_FAULTS = 48
