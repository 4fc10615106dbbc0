"""Issue 21, "deleting what is not ours": ergosearch replaces, clears or rewrites only what it wrote.

- `init --force` over a folder that is not an ergosearch case, a file, a link, or a case holding
  files ergosearch did not write: refused naming the path, nothing changed. An empty folder and
  a case holding only what ergosearch wrote are replaced. Two concurrent inits of one path: one
  wins, the other is refused. A killed `init --force` leaves hidden temporaries that the next
  init removes (only its own). A 250- or 255-character case name works.
- A run clears only its own time folders: `inf/`, `1_000/`, `nan/`, a `0.2/` holding OpenFOAM's m,
  `notes.tmp/`, ... survive `run --restart` and a resume byte for byte and are not the run's times;
  a folder of someone else's where the run must write a time is refused before anything is written.
- Products: every option of `export` is checked before anything is written; a user's file where
  an export, the overlay figure or the sweep's table would go is refused; each run's flight plans
  replace the last run's wholly.
- `sweep`: a ROOT/base (or a point's folder) that is not ergosearch's is refused, never rebuilt
  over; `--report-only` creates and deletes nothing.
- A standard output that cannot be written is one message about standard output, exit 2.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import test_bad_input
from test_bad_input import SMALL, _resumable, check_refused, es, files_of

startup, cavity, unije = test_bad_input.startup, test_bad_input.cavity, test_bad_input.unije  # the suite's fixtures


def _sets(pairs: list[str]) -> list[str]:
    return [a for kv in pairs for a in ("--set", kv)]


def snapshot(root: Path) -> dict[str, object]:
    """Every entry under root: a file's bytes, a link's target, a folder (links not followed)."""
    out: dict[str, object] = {}
    if not os.path.lexists(root):
        return out
    for dirpath, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = "dir"
            elif name != ".ergosearch.lock":
                out[rel] = p.read_bytes()
    return out


def _case_copy(source: Path, dest: Path) -> Path:
    shutil.copytree(source, dest, symlinks=True)
    for p in dest.rglob("*"):
        if p.name.startswith(".") and ".tmp" in p.name:  # nothing of the source's own run left over
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    return dest


# -- init --force over what is not an ergosearch case -----------------------------------------------

def _user_folder(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    (root / "T").mkdir()
    (root / "T" / "thesis.tex").write_text("\\chapter{Results}\n")
    return root / "T", ["T"]


def _plain_file(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    (root / "notes.txt").write_text("my notes\n")
    return root / "notes.txt", ["notes.txt", "a file"]


def _link_to_folder(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    (root / "data").mkdir()
    (root / "data" / "keep.csv").write_text("1,2\n")
    (root / "T").symlink_to(root / "data")
    return root / "T", ["T", "link"]


def _link_to_case(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    _case_copy(cavity, root / "real")
    (root / "T").symlink_to(root / "real")
    return root / "T", ["T", "link"]


def _case_with(named: str, *rel_texts: tuple[str, str]):
    def make(root: Path, cavity: Path) -> tuple[Path, list[str]]:
        case = _case_copy(cavity, root / "T")
        for rel, text in rel_texts:
            (case / rel).parent.mkdir(parents=True, exist_ok=True)
            (case / rel).write_text(text)
        return case, ["T", named]
    return make


def _case_own_setup(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    case = _case_copy(cavity, root / "T")
    setup = case / "constant/search.yaml"
    setup.write_text("# my own set-up, written by hand\n" + setup.read_text().split("\n", 4)[-1])
    return case, ["T", "not a case ergosearch wrote"]


def _case_with_link(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    case = _case_copy(cavity, root / "T")
    (root / "outside.txt").write_text("outside\n")
    (case / "postProcessing" / "extra.csv").symlink_to(root / "outside.txt")
    return case, ["T", "postProcessing/extra.csv"]


def _hidden_git(root: Path, cavity: Path) -> tuple[Path, list[str]]:
    (root / "T" / ".git").mkdir(parents=True)
    (root / "T" / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    return root / "T", ["T"]


INIT_FORCE_REFUSED = [
    ("a folder holding thesis.tex", _user_folder),
    ("a plain file", _plain_file),
    ("a link to a folder", _link_to_folder),
    ("a link to a case", _link_to_case),
    ("a case with thesis.tex inside", _case_with("thesis.tex", ("thesis.tex", "\\chapter{x}\n"))),
    ("a case with 0/T and 0/phi for a cross-check",
     _case_with("0/T", ("0/T", "FoamFile {}\n"), ("0/phi", "FoamFile {}\n"))),
    ("a case with OpenFOAM's 0.2/T", _case_with("0.2/", ("0.2/T", "FoamFile {}\n"))),
    ("a case with postProcessing/notes.md", _case_with("postProcessing/notes.md", ("postProcessing/notes.md", "#\n"))),
    ("a case with report/notes.txt", _case_with("report/notes.txt", ("report/notes.txt", "notes\n"))),
    ("a case with a user's file in its time folder", _case_with("1/T", ("1/T", "FoamFile {}\n"))),
    ("a case whose set-up is the user's own", _case_own_setup),
    ("a case with a link inside", _case_with_link),
    ("a folder holding only .git", _hidden_git),
]


@pytest.mark.parametrize("name, make", INIT_FORCE_REFUSED, ids=[f[0] for f in INIT_FORCE_REFUSED])
def test_init_force_refuses_what_is_not_its_own(cavity, tmp_path, startup, name, make):
    dest, named = make(tmp_path, cavity)
    before = snapshot(tmp_path)
    out = es("init", "cavity", dest, "--force", *_sets(SMALL))
    check_refused(out, None, {}, named, startup)
    assert snapshot(tmp_path) == before, "a file changed"


def test_init_without_force_refuses_an_empty_folder(tmp_path, startup):
    (tmp_path / "T").mkdir()
    check_refused(es("init", "cavity", tmp_path / "T", *_sets(SMALL)), None, {}, ["T", "exists", "--force"], startup)
    assert snapshot(tmp_path) == {"T": "dir"}


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_init_force_replaces_an_empty_folder(tmp_path):
    (tmp_path / "T").mkdir()
    out = es("init", "cavity", tmp_path / "T", "--force", *_sets(SMALL))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "T/constant/search.yaml").is_file() and (tmp_path / "T/T.foam").is_file()
    assert _hidden(tmp_path) == []


def test_init_force_replaces_its_own_case_wholly(cavity, tmp_path):
    case = _case_copy(cavity, tmp_path / "T")
    assert (case / "2/uniform/state.json").is_file()
    out = es("init", "cavity", case, "--force", *_sets(SMALL))
    assert out.returncode == 0, out.stderr
    assert not (case / "2").exists() and not (case / "postProcessing").exists()
    assert _hidden(tmp_path) == []


# -- two inits at once, killed inits, long names ---------------------------------------------------------

def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "ergosearch.cli", *map(str, args)]


def test_two_concurrent_inits_of_one_path_one_is_refused(tmp_path):
    procs = [subprocess.Popen(_cli("init", "cavity", tmp_path / "T", *_sets(SMALL)), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [(p.wait(timeout=180), *p.communicate()) for p in procs]
    codes = sorted(o[0] for o in outs)
    assert codes == [0, 2], outs
    loser = next(o for o in outs if o[0] == 2)
    assert "T" in loser[2] and "exists" in loser[2] and "Traceback" not in loser[2]
    assert (tmp_path / "T/constant/search.yaml").is_file() and _hidden(tmp_path) == []


def _kill_during_init(tmp_path: Path, *extra: str) -> None:
    p = subprocess.Popen(_cli("init", "cavity", tmp_path / "T", *extra, *_sets(SMALL)), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and not any((tmp_path / h / "constant").is_dir() for h in _hidden(tmp_path)):
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()


@pytest.mark.parametrize("force", [False, True], ids=["init", "init --force"])
def test_a_killed_init_leaves_temporaries_the_next_init_removes(cavity, tmp_path, force):
    if force:
        _case_copy(cavity, tmp_path / "T")
    (tmp_path / ".notes.tmp-1").write_text("a user's hidden file\n")  # not of init's pattern: kept
    (tmp_path / ".other.tmp-999999").mkdir()
    _kill_during_init(tmp_path, *(["--force"] if force else []))
    left = set(_hidden(tmp_path)) - {".notes.tmp-1", ".other.tmp-999999"}
    assert left, "the kill came too late: no temporary to clean"
    out = es("init", "cavity", tmp_path / "T", "--force", *_sets(SMALL))
    assert out.returncode == 0, out.stderr
    assert _hidden(tmp_path) == [".notes.tmp-1", ".other.tmp-999999"]
    assert (tmp_path / ".notes.tmp-1").read_text() == "a user's hidden file\n"


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def _legacy_partial(folder: Path, cavity: Path) -> None:
    (folder / "constant").mkdir(parents=True)
    shutil.copy(cavity / "constant/search.yaml", folder / "constant/search.yaml")


def _legacy_users(folder: Path, cavity: Path) -> None:
    folder.mkdir()
    (folder / "thesis.tex").write_text("\\chapter{x}\n")


LEGACY = [("a partial build: removed", _legacy_partial, False), ("a user's folder: kept", _legacy_users, True)]


@pytest.mark.parametrize("name, make, kept", LEGACY, ids=[g[0] for g in LEGACY])
def test_an_earlier_versions_init_temporary_of_a_dead_pid(cavity, tmp_path, name, make, kept):
    tmp = tmp_path / f".T.tmp-{_dead_pid()}"
    make(tmp, cavity)
    before = snapshot(tmp)
    out = es("init", "cavity", tmp_path / "T", *_sets(SMALL))
    assert out.returncode == 0, out.stderr
    assert (snapshot(tmp) == before) if kept else not os.path.lexists(tmp)


@pytest.mark.parametrize("length", [250, 255])
def test_a_long_legal_case_name_works(tmp_path, length):
    name = "c" * length
    out = es("init", "cavity", tmp_path / name, *_sets(SMALL))
    assert out.returncode == 0, out.stderr
    foams = [p.name for p in (tmp_path / name).glob("*.foam")]
    assert len(foams) == 1 and len(foams[0]) <= 255 and foams[0].startswith("c" * 250)
    assert _hidden(tmp_path) == []
    out = es("run", tmp_path / name)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / name / "2/uniform/state.json").is_file()


# -- a run clears only its own time folders --------------------------------------------------------------

def _m_only(case: Path, rel: str) -> None:
    (case / rel).mkdir()
    shutil.copy(case / "0/m", case / rel / "m")


def _plant(rel: str, how: str = "m"):
    def plant(case: Path) -> None:
        if how == "m":
            _m_only(case, rel)
        elif how == "notes":
            (case / rel).mkdir()
            (case / rel / "notes.txt").write_text("mine\n")
        elif how == "T":
            (case / rel).mkdir(exist_ok=True)
            (case / rel / "T").write_text("FoamFile { object T; }\n")
    return plant


KEPT = [
    ("inf", _plant("inf")),
    ("nan", _plant("nan")),
    ("1_000", _plant("1_000")),
    ("1e3", _plant("1e3")),
    ("0.2 with OpenFOAM's m", _plant("0.2")),
    ("3 with OpenFOAM's m, past the end", _plant("3")),
    ("notes.tmp", _plant("notes.tmp", "notes")),
    ("1.5.tmp of the user's", _plant("1.5.tmp", "notes")),
    ("OpenFOAM's T beside the run's 2/m", _plant("2", "T")),
]


def _planted(case: Path) -> dict[str, object]:
    return {k: v for k, v in snapshot(case).items()
            if k.split("/")[0] in ("inf", "nan", "1_000", "1e3", "0.2", "3", "notes.tmp", "1.5.tmp") or k == "2/T"}


@pytest.mark.parametrize("name, plant", KEPT, ids=[k[0] for k in KEPT])
def test_a_folder_not_of_the_run_survives_restart_and_resume(cavity, tmp_path, name, plant):
    from ergosearch.case.output import written_times

    case = _case_copy(cavity, tmp_path / "c")
    plant(case)
    mine = _planted(case)
    assert mine
    out = es("run", case, "--restart")
    assert out.returncode == 0, out.stderr[-2000:]
    assert _planted(case) == mine
    assert [d.name for _, d in written_times(case)] == ["0", "1", "2"]
    metrics = (case / "postProcessing/metrics.csv").read_bytes()
    assert metrics == (cavity / "postProcessing/metrics.csv").read_bytes()
    _resumable(case)  # stopped part-way; the planted folders it cut are planted again
    for rel, data in mine.items():
        if isinstance(data, bytes) and not (case / rel).exists():
            (case / rel).parent.mkdir(parents=True, exist_ok=True)
            (case / rel).write_bytes(data)
    out = es("run", case)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "resumed from" in out.stdout
    assert _planted(case) == mine
    assert (case / "postProcessing/metrics.csv").read_bytes() == metrics


def _foreign_time_one(case: Path) -> None:
    shutil.rmtree(case / "1/uniform")  # 1/ holds an m only: not the run's


def _foreign_tmp_one(case: Path) -> None:
    shutil.rmtree(case / "1")
    _plant("1.tmp", "notes")(case)


RUN_REFUSED = [
    ("OpenFOAM's m where the run writes 1", _foreign_time_one, ["1", "did not write"]),
    ("the user's 1.tmp where the run writes 1", _foreign_tmp_one, ["1.tmp", "not a folder ergosearch wrote"]),
]


@pytest.mark.parametrize("name, damage, named", RUN_REFUSED, ids=[r[0] for r in RUN_REFUSED])
def test_a_run_refuses_a_time_folder_of_someone_else(cavity, tmp_path, startup, name, damage, named):
    case = _case_copy(cavity, tmp_path / "c")
    damage(case)
    before = files_of(case)
    check_refused(es("run", case, "--restart"), case, before, named, startup)


# -- products ---------------------------------------------------------------------------------------------

EXPORT_FIRST_THEN_BAD = [
    ("tolerance 0", ["--tolerance", "0"], ["--tolerance"]),
    ("tolerance nan", ["--tolerance", "nan"], ["--tolerance"]),
    ("tolerance negative", ["--tolerance", "-1"], ["--tolerance"]),
    ("spacing inf", ["--spacing", "inf"], ["--spacing"]),
    ("spacing tiny with a good tolerance", ["--spacing", "0.001", "--tolerance", "5"], ["--spacing", "grid points"]),
]


@pytest.mark.parametrize("name, args, named", EXPORT_FIRST_THEN_BAD, ids=[e[0] for e in EXPORT_FIRST_THEN_BAD])
def test_export_checks_every_option_before_writing(unije, tmp_path, startup, name, args, named):
    case = _case_copy(unije, tmp_path / "u")
    assert es("export", case, "--spacing", "100").returncode == 0
    before = files_of(case)
    check_refused(es("export", case, *args), case, before, named, startup)


def _out_user_file(case: Path, root: Path) -> Path:
    (root / "notes.txt").write_text("mine\n")
    return root / "notes.txt"


def _out_with(name: str, text: str):
    def make(case: Path, root: Path) -> Path:
        (root / "out").mkdir()
        (root / "out" / name).write_text(text)
        return root / "out"
    return make


EXPORT_OUT_REFUSED = [
    ("--out a user's file", _out_user_file, ["notes.txt", "not a folder"]),
    ("--out holding the user's m.nc", _out_with("m.nc", "not netcdf\n"), ["m.nc", "not a nc file ergosearch wrote"]),
    ("--out holding the user's trajectories.geojson",
     _out_with("trajectories.geojson", json.dumps({"type": "FeatureCollection", "features": []})),
     ["trajectories.geojson", "ergosearch wrote"]),
    ("--out whose plans is the user's file", _out_with("plans", "my plans\n"), ["plans", "a file"]),
]


@pytest.mark.parametrize("name, make, named", EXPORT_OUT_REFUSED, ids=[e[0] for e in EXPORT_OUT_REFUSED])
def test_export_out_refuses_a_users_file(unije, tmp_path, startup, name, make, named):
    case = _case_copy(unije, tmp_path / "u")
    out_dir = make(case, tmp_path)
    before, outside = files_of(case), snapshot(tmp_path)
    check_refused(es("export", case, "--out", out_dir), case, before, named, startup)
    assert snapshot(tmp_path) == outside


def test_export_out_keeps_a_users_file_among_the_plans(unije, tmp_path):
    case = _case_copy(unije, tmp_path / "u")
    (tmp_path / "out/plans").mkdir(parents=True)
    (tmp_path / "out/plans/briefing.txt").write_text("brief the crew\n")
    out = es("export", case, "--out", tmp_path / "out")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "out/plans/briefing.txt").read_text() == "brief the crew\n"
    assert (tmp_path / "out/plans/flights.kml").is_file()


def test_each_runs_plans_replace_the_last_runs_wholly(unije, tmp_path):
    case = _case_copy(unije, tmp_path / "u")
    plans = case / "postProcessing/plans"
    assert any(p.name.startswith("agent3-") for p in plans.iterdir())
    out = es("run", case, "--restart", "--set", "agents.count=2")
    assert out.returncode == 0, out.stderr[-2000:]
    agents = {p.name.split("-")[0] for p in plans.iterdir() if p.suffix in (".plan", ".waypoints")}
    assert agents == {"agent0", "agent1"}, sorted(p.name for p in plans.iterdir())
    assert not [p for p in (case / "postProcessing").iterdir() if p.name.startswith(".")]


def _overlay_user_png(case: Path, root: Path) -> tuple[Path, list[str]]:
    (root / "fig.png").write_bytes(b"\x89PNG\r\n\x1a\nmy figure")
    return root / "fig.png", ["fig.png", "not an overlay ergosearch drew"]


def _overlay_user_json(case: Path, root: Path) -> tuple[Path, list[str]]:
    (root / "fig.json").write_text('{"my": "numbers"}\n')
    return root / "fig.png", ["fig.json", "not the numbers of an overlay"]


REPORT_REFUSED = [
    ("overlay --out a user's png", _overlay_user_png),
    ("overlay --out beside a user's json", _overlay_user_json),
]


@pytest.mark.parametrize("name, make", REPORT_REFUSED, ids=[r[0] for r in REPORT_REFUSED])
def test_report_overlay_refuses_to_replace_a_users_file(cavity, tmp_path, startup, name, make):
    a = _case_copy(cavity, tmp_path / "a")
    b = _case_copy(cavity, tmp_path / "b")
    out, named = make(a, tmp_path)
    before = snapshot(tmp_path)
    check_refused(es("report", a, b, "--out", out), None, {}, named, startup)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("html", [False, True], ids=["report", "report --html"])
def test_report_of_a_folder_that_is_not_a_case(tmp_path, startup, html):
    (tmp_path / "T").mkdir()
    (tmp_path / "T/thesis.tex").write_text("\\chapter{x}\n")
    before = snapshot(tmp_path)
    check_refused(es("report", tmp_path / "T", *(["--html"] if html else [])), None, {}, ["T"], startup)
    assert snapshot(tmp_path) == before


# -- sweep --------------------------------------------------------------------------------------------------

POINT = ["--lambdas", "50", "--methods", "dynamic", "--duration", "0.4"]


def _base_user(root: Path, cavity: Path) -> None:
    (root / "base").mkdir(parents=True)
    (root / "base/thesis.tex").write_text("\\chapter{x}\n")


def _base_file(root: Path, cavity: Path) -> None:
    root.mkdir()
    (root / "base").write_text("not a case\n")


def _base_case_with_notes(root: Path, cavity: Path) -> None:
    _case_copy(cavity, root / "base")
    (root / "base/notes.txt").write_text("mine\n")


def _point_user(root: Path, cavity: Path) -> None:
    (root / "lam0050-dynamic").mkdir(parents=True)
    (root / "lam0050-dynamic/thesis.tex").write_text("\\chapter{x}\n")


def _point_case_with_notes(root: Path, cavity: Path) -> None:
    _case_copy(cavity, root / "lam0050-dynamic")
    (root / "lam0050-dynamic/notes.txt").write_text("mine\n")


def _sweep_csv_user(root: Path, cavity: Path) -> None:
    root.mkdir()
    (root / "sweep.csv").write_text("my,own,table\n")


def _sweep_png_user(root: Path, cavity: Path) -> None:
    root.mkdir()
    (root / "sweep.png").write_bytes(b"\x89PNG\r\n\x1a\nmine")


def _root_file(root: Path, cavity: Path) -> None:
    root.write_text("not a folder\n")


def _nothing(root: Path, cavity: Path) -> None:
    pass


def _empty_root(root: Path, cavity: Path) -> None:
    root.mkdir()


SWEEP_REFUSED = [
    ("base a user's folder", _base_user, [], ["base", "not a case ergosearch wrote"]),
    ("base a user's folder, --report-only", _base_user, ["--report-only"], ["base", "--report-only"]),
    ("base a user's folder, --force", _base_user, ["--force"], ["base", "not a case ergosearch wrote"]),
    ("base a file", _base_file, [], ["base"]),
    ("base a case holding the user's notes, --force", _base_case_with_notes, ["--force"], ["base", "notes.txt"]),
    ("a point's folder the user's", _point_user, [], ["lam0050-dynamic", "not a case ergosearch wrote"]),
    ("a point holding the user's notes, --force", _point_case_with_notes, ["--force"],
     ["lam0050-dynamic", "notes.txt"]),
    ("sweep.csv the user's", _sweep_csv_user, [], ["sweep.csv"]),
    ("sweep.png the user's", _sweep_png_user, [], ["sweep.png"]),
    ("--root a file", _root_file, [], ["sw", "not a folder"]),
    ("--report-only, no root", _nothing, ["--report-only"], ["sw", "--report-only"]),
    ("--report-only, an empty root", _empty_root, ["--report-only"], ["base", "--report-only"]),
]


@pytest.mark.parametrize("name, make, args, named", SWEEP_REFUSED, ids=[s[0] for s in SWEEP_REFUSED])
def test_sweep_refuses_a_folder_not_its_own(cavity, tmp_path, startup, name, make, args, named):
    root = tmp_path / "sw"
    make(root, cavity)
    before = snapshot(tmp_path)
    out = es("sweep", "--root", root, *POINT, *args, *_sets(SMALL))
    check_refused(out, None, {}, named, startup)
    assert snapshot(tmp_path) == before, "a file changed"


# -- standard output that cannot be written ----------------------------------------------------------

def _to_dev_full(*args) -> subprocess.CompletedProcess:
    env = {"COLUMNS": "200", "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root")}
    with open("/dev/full", "w") as full:
        return subprocess.run(_cli(*args), stdout=full, stderr=subprocess.PIPE, text=True, env=env, timeout=300)


def test_run_to_a_full_stdout_blames_standard_output_not_the_case(cavity, tmp_path):
    case = _case_copy(cavity, tmp_path / "c")
    _resumable(case)
    before = files_of(case)
    out = _to_dev_full("run", case)
    assert out.returncode == 2, out.stderr
    assert "standard output" in out.stderr and "Traceback" not in out.stderr and "Exception" not in out.stderr
    assert out.stderr.count("error:") == 1
    assert files_of(case) == before


@pytest.mark.parametrize("what", ["init", "leeway", "export"])
def test_other_commands_to_a_full_stdout_say_what_was_written(unije, tmp_path, what):
    if what == "init":
        args = ["init", "cavity", tmp_path / "n", *_sets(SMALL)]
    elif what == "leeway":
        args = ["leeway", "PIW"]
    else:
        args = ["export", _case_copy(unije, tmp_path / "u")]
    out = _to_dev_full(*args)
    assert out.returncode == 2, out.stderr
    assert "standard output" in out.stderr and "Traceback" not in out.stderr and "Exception" not in out.stderr
    assert out.stderr.count("error:") == 1
    if what == "init":  # the message says which: nothing (the progress display failed first), or the whole case
        made = (tmp_path / "n/constant/search.yaml").is_file()
        assert ("written whole" if made else "nothing was written") in out.stderr
        assert made or not (tmp_path / "n").exists() and _hidden(tmp_path) == []
    if what == "export":
        assert "written whole" in out.stderr or "nothing was written" in out.stderr


N_FAULTS = (len(INIT_FORCE_REFUSED) + 3  # refused; an empty folder without --force; replaced: an empty one, its own
            + 1 + 2 + len(LEGACY) + 2  # concurrent inits; killed inits; an earlier version's temporaries; long names
            + len(KEPT) + len(RUN_REFUSED)
            + len(EXPORT_FIRST_THEN_BAD) + len(EXPORT_OUT_REFUSED) + 1 + 1  # + plans beside a user's file; stale plans
            + len(REPORT_REFUSED) + 2 + len(SWEEP_REFUSED) + 1 + 3)  # report; sweep; standard output
