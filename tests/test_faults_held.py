"""The trials of issue 21 that already pass, held so that they keep passing: signals at random
moments of `run`, a disk filled mid-run, read-only folders and file systems, and pickles, `!!python`
tags and pint expressions that are never executed.

- Signals: SIGTERM and SIGINT at seeded moments of `run` (in its start-up and set-up, and at a
  seeded metrics row of its loop plus a seeded few milliseconds), a second one during the resume,
  one during `run --restart`; `run` again resumes, and metrics.csv, agents.csv, targets.csv, the
  list of time directories and the last one's m are byte-identical to an uninterrupted run's.
- A full disk: the case on a tmpfs mounted with a size (`mount -t tmpfs -o size=...`, as root),
  filled at a part of what the run writes: exit 2 naming the case and the error; after the tmpfs
  is grown (`mount -o remount,size=...`, the space freed) `run` resumes to the uninterrupted result.
- Read-only: the case folder or its postProcessing/ made read-only with chmod, the commands run
  as root without the capabilities that let root ignore permission bits (CAP_DAC_OVERRIDE,
  CAP_DAC_READ_SEARCH, CAP_FOWNER dropped from the bounding set in preexec_fn: `nobody` cannot
  run the interpreter, which lives under /root), and a read-only file system (a tmpfs remounted
  `ro`): `run`, `report`, `export`, `init --force` exit 2 naming the path and why, and nothing
  changes in the case or beside it (a report of a case whose postProcessing/ alone is read-only
  is written: it writes into report/).
- Never executed: a state.npz or the flux cache holding a pickle (np.load does not unpickle:
  the time is passed over or the cache rebuilt, or the resume refused), `!!python/...` tags in the
  set-up or in --set, pint expressions with Python in them: the marker file the payload would
  create never appears; each refusal is exit 2 naming the key or file within 5 s (`check_refused`).
"""

from __future__ import annotations

import ctypes
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import test_bad_input
from test_bad_input import SMALL, check_refused, es, files_of

startup, unije = test_bad_input.startup, test_bad_input.unije  # the suite's fixtures, used here too

SETUP = [*SMALL[:2], "control.duration=4", "control.write_interval=1", "targets.count=100"]
N_STEPS = 20  # 4 s at dt = 0.2 s; a state every 5 steps
TABLES = ["postProcessing/metrics.csv", "postProcessing/agents.csv", "postProcessing/targets.csv"]


def _sets(pairs: list[str]) -> list[str]:
    return [a for kv in pairs for a in ("--set", kv)]


def _env() -> dict[str, str]:  # what es() gives the CLI
    return {"COLUMNS": "200", "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root")}


def _default_sigint() -> None:
    """In the child before it runs: SIGINT's default disposition (Python then turns it into KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "ergosearch.cli", *map(str, args)]


def _times(case: Path) -> list[str]:
    """The time directories' names, in time order (this case's times are plain decimals)."""
    return sorted((d.name for d in case.iterdir() if d.is_dir() and d.name.replace(".", "", 1).isdigit()), key=float)


def outputs(case: Path) -> dict[str, object]:
    """What an interrupted and resumed run must give byte for byte: the tables, the time
    directories and the last one's m."""
    out: dict[str, object] = {rel: (case / rel).read_bytes() if (case / rel).is_file() else None for rel in TABLES}
    times = _times(case)
    out["time directories"] = times
    out[f"{times[-1]}/m"] = (case / times[-1] / "m").read_bytes()
    return out


def assert_same(case: Path, ref: Ref) -> None:
    got = outputs(case)
    for key, want in ref.out.items():
        assert got.get(key) == want, f"{key} differs from the uninterrupted run's"


def rows(path: Path) -> int:
    """The whole data rows of a table (-1: not there)."""
    try:
        return path.read_bytes().count(b"\n") - 1
    except OSError:
        return -1


def stopped_at(case: Path, t: float) -> None:
    """Cut a finished copy back to a run stopped just after writing t (s)."""
    for name in _times(case):
        if float(name) > t + 1e-9:
            shutil.rmtree(case / name)
    for name in ("metrics.csv", "agents.csv", "timing.csv"):
        p = case / "postProcessing" / name
        lines = p.read_text().splitlines(keepends=True)
        p.write_text(lines[0] + "".join(ln for ln in lines[1:] if float(ln.split(",")[0]) <= t + 1e-9))
    (case / "postProcessing/targets.csv").unlink()


@dataclass
class Ref:
    fresh: Path            # initialised, never run
    done: Path             # run to its end, uninterrupted
    out: dict[str, object]
    loop_start: float      # s from the command's start to its first metrics row


@pytest.fixture(scope="module")
def ref(tmp_path_factory) -> Ref:
    """One uninterrupted reference run of a small cavity (4 s, 20 steps, a state every second)."""
    root = tmp_path_factory.mktemp("held")
    out = es("init", "cavity", root / "fresh", *_sets(SETUP))
    assert out.returncode == 0, out.stderr[-2000:]
    shutil.copytree(root / "fresh", root / "done")
    metrics = root / "done/postProcessing/metrics.csv"
    t0 = time.perf_counter()
    proc = subprocess.Popen(_cli("run", root / "done"), env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    while proc.poll() is None and rows(metrics) < 1:
        time.sleep(0.005)
    loop_start = time.perf_counter() - t0
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    assert rows(metrics) == N_STEPS + 1
    return Ref(root / "fresh", root / "done", outputs(root / "done"), loop_start)


# -- signals ------------------------------------------------------------------------------------

def _moments() -> list[tuple[int, tuple[str, float, float]]]:
    """8 seeded moments per signal: 2 in the start-up and set-up (a fraction of the time to the
    first metrics row), 6 in the loop (after metrics row k, plus 0-20 ms)."""
    rng = np.random.default_rng(21)
    out = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        out += [(sig, ("setup", float(rng.uniform(0.15, 0.95)), 0.0)) for _ in range(2)]
        out += [(sig, ("loop", int(rng.integers(1, N_STEPS - 1)), float(rng.uniform(0, 0.02)))) for _ in range(6)]
    return out


MOMENTS = _moments()


def _id(sig: int, moment: tuple[str, float, float]) -> str:
    kind, v, extra = moment
    return f"{signal.Signals(sig).name}-{kind}-" + (f"{v:.2f}" if kind == "setup" else f"row{v}+{1000 * extra:.0f}ms")


def interrupt(case: Path, sig: int, moment: tuple[str, float, float], ref: Ref, *extra: str,
              after_reset: bool = False) -> None:
    """Start `run CASE *extra`, send `sig` at the moment, wait for it to end, check how it ended."""
    kind, v, delay = moment
    metrics = case / "postProcessing/metrics.csv"
    log = case.parent / f"interrupted-{time.monotonic_ns()}.log"
    t0 = time.perf_counter()
    with log.open("w") as f:
        # SIGINT as a terminal gives it: a shell's background job (CI's) starts its children with it ignored
        proc = subprocess.Popen(_cli("run", case, *extra), env=_env(), stdout=f, stderr=subprocess.STDOUT,
                                preexec_fn=_default_sigint)
        try:
            if kind == "setup":
                while proc.poll() is None and time.perf_counter() - t0 < v * ref.loop_start and rows(metrics) < 1:
                    time.sleep(0.005)  # (if this one is quicker than the reference, at its first row)
            else:
                while after_reset and proc.poll() is None and rows(metrics) > N_STEPS:
                    time.sleep(0.002)  # --restart: the old run's tables are cleared first
                while proc.poll() is None and (n := rows(metrics)) < v:
                    time.sleep(0.001 if n >= 0 else 0.005)  # finer once the loop has begun
                time.sleep(delay)
            assert proc.poll() is None, f"the run ended before the moment {moment}: {log.read_text()[-2000:]}"
            finished = rows(metrics) >= N_STEPS + 1  # its loop already done: only the exit was left to interrupt
            proc.send_signal(sig)
            proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    text = log.read_text()
    log.unlink()
    if sig == signal.SIGTERM:  # no handler: the kernel ends it
        assert proc.returncode == -signal.SIGTERM, text[-2000:]
    elif kind == "loop" and not finished:  # KeyboardInterrupt inside the command: typer's exit 130, no traceback
        assert proc.returncode == 130 and "Traceback" not in text, text[-2000:]
    elif kind == "loop":  # signalled as it exited (a fast machine): the run is whole, whatever its exit
        assert proc.returncode in (0, 130, -signal.SIGINT), text[-2000:]
    else:  # possibly still in Python's imports: KeyboardInterrupt's traceback there
        assert proc.returncode != 0, f"not interrupted: {text[-2000:]}"


def resume(case: Path) -> None:
    out = es("run", case)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]


@pytest.mark.parametrize("sig, moment", MOMENTS, ids=[_id(*m) for m in MOMENTS])
def test_an_interrupted_run_resumes_to_the_uninterrupted_result(ref, tmp_path, sig, moment):
    case = tmp_path / "c"
    shutil.copytree(ref.fresh, case)
    interrupt(case, sig, moment, ref)
    resume(case)
    assert_same(case, ref)


SIGNALS = [signal.SIGTERM, signal.SIGINT]


@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_a_second_interruption_during_the_resume(ref, tmp_path, sig):
    case = tmp_path / "c"
    shutil.copytree(ref.fresh, case)
    interrupt(case, sig, ("loop", 7, 0.003), ref)
    interrupt(case, sig, ("loop", 14, 0.003), ref)
    resume(case)
    assert_same(case, ref)


@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
def test_an_interrupted_restart_resumes_to_the_uninterrupted_result(ref, tmp_path, sig):
    case = tmp_path / "c"
    shutil.copytree(ref.done, case)
    interrupt(case, sig, ("loop", 12, 0.004), ref, "--restart", after_reset=True)
    assert rows(case / "postProcessing/metrics.csv") < N_STEPS + 1, "the restart did not start again"
    resume(case)
    assert_same(case, ref)


# -- a full disk ----------------------------------------------------------------------------------

def _mount(*args: str) -> None:
    subprocess.run(["mount", *args], check=True, capture_output=True)


@contextmanager
def tmpfs(where: Path, size: str = "64m"):
    where.mkdir()
    _mount("-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where))
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def used(where: Path) -> int:
    st = os.statvfs(where)
    return (st.f_blocks - st.f_bfree) * st.f_frsize  # bytes in use on that file system


FILL = [0.15, 0.5, 0.9]


@pytest.mark.parametrize("fill", FILL, ids=[f"{f:.0%}" for f in FILL])
def test_a_disk_filled_mid_run_fails_clearly_and_resumes_identically(ref, tmp_path, fill):
    """tmpfs with a size (mount -t tmpfs -o size=...): the run gets ENOSPC part-way."""
    with tmpfs(tmp_path / "fs") as fs:
        shutil.copytree(ref.done, fs / "done")
        finished = used(fs)
        shutil.rmtree(fs / "done")
        case = fs / "c"
        shutil.copytree(ref.fresh, case)
        start = used(fs)
        size_kb = -(-int(start + fill * (finished - start)) // 4096) * 4
        _mount("-o", f"remount,size={size_kb}k", str(fs))
        out = es("run", case)
        text = out.stdout + out.stderr
        assert out.returncode == 2, text[-3000:]
        assert "Traceback" not in text and "No space left on device" in text and str(case) in text, text[-3000:]
        _mount("-o", "remount,size=64m", str(fs))
        resume(case)
        assert_same(case, ref)


# -- read-only ------------------------------------------------------------------------------------

PR_CAPBSET_DROP, DAC_CAPS = 24, (1, 2, 3)  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER


def _without_dac() -> None:
    """preexec_fn: root as a user, bound by permission bits (the capabilities to ignore them are
    dropped from the bounding set, so the interpreter exec'd has none of them)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in DAC_CAPS:
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def es_user(*args, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    """es(), but bound by permission bits like any user."""
    t0 = time.perf_counter()
    out = subprocess.run(_cli(*args), capture_output=True, text=True, cwd=cwd, env=_env(), timeout=timeout,
                         preexec_fn=_without_dac)
    out.seconds = time.perf_counter() - t0
    return out


def _chmod_tree(root: Path, write: bool) -> None:
    for p in [root, *root.rglob("*")]:
        if not p.is_symlink():
            mode = p.stat().st_mode
            p.chmod(mode | 0o200 if write else mode & ~0o222)


@contextmanager
def read_only(kind: str, source: Path, tmp: Path):
    """A copy of `source` in `tmp` made read-only: the case folder (chmod -R a-w), its
    postProcessing/ (chmod -R a-w) or the file system it is on (a tmpfs remounted ro)."""
    if kind == "file system":
        with tmpfs(tmp / "fs", "512m") as fs:
            shutil.copytree(source, fs / "c")
            _mount("-o", "remount,ro", str(fs))
            yield fs / "c"
        return
    case = tmp / "c"
    shutil.copytree(source, case)
    target = case if kind == "case folder" else case / "postProcessing"
    _chmod_tree(target, write=False)
    try:
        yield case
    finally:
        _chmod_tree(target, write=True)


def test_the_read_only_trials_are_bound_by_permission_bits(tmp_path):
    """The premise of the chmod trials: a subprocess of es_user cannot write a chmod a-w folder."""
    (tmp_path / "ro").mkdir(mode=0o555)
    out = subprocess.run([sys.executable, "-c", "open('x', 'w')"], cwd=tmp_path / "ro", capture_output=True,
                         text=True, preexec_fn=_without_dac)
    assert out.returncode != 0 and "Permission denied" in out.stderr


def _source(what: str, ref: Ref, unije: Path, tmp: Path) -> Path:
    """What the command is tried on: a geographic case for export, a stopped run for run."""
    if what in ("export", "report", "init --force"):
        return unije if what == "export" else ref.done
    shutil.copytree(ref.done, tmp / "stopped")
    stopped_at(tmp / "stopped", 2.0)
    return tmp / "stopped"


def _command(what: str, case: Path) -> list:
    return {"run": ["run", case], "report": ["report", case], "export": ["export", case],
            "init --force": ["init", "cavity", case, "--force", *_sets(SETUP)]}[what]


READ_ONLY = [(kind, what) for kind in ("case folder", "postProcessing", "file system")
             for what in ("run", "report", "export", "init --force")]
WHY = {"case folder": "Permission denied", "postProcessing": "Permission denied", "file system": "Read-only file system"}


@pytest.mark.parametrize("kind, what", READ_ONLY, ids=[f"{k}-{w}" for k, w in READ_ONLY])
def test_a_read_only_case_is_refused_naming_the_path(ref, unije, tmp_path, startup, kind, what):
    """Refused, naming the path and why, with nothing changed in the case or beside it; but a
    report of a case whose postProcessing/ alone is read-only is written (it writes into report/)."""
    src = _source(what, ref, unije, tmp_path / "src")
    trial = tmp_path / "trial"
    trial.mkdir()
    with read_only(kind, src, trial) as case:
        before, around = files_of(case), sorted(os.listdir(case.parent))
        out = es_user(*_command(what, case))
        if (kind, what) == ("postProcessing", "report"):
            assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
            assert (case / "report/report.json").is_file()
            post = {k: v for k, v in before.items() if k.startswith("postProcessing/")}
            assert {k: v for k, v in files_of(case).items() if k.startswith("postProcessing/")} == post
        else:
            named = [str(case), WHY[kind]] + (["postProcessing"] if kind == "postProcessing" else [])
            check_refused(out, case, before, named, startup)
        assert sorted(os.listdir(case.parent)) == around, "something was written beside the case"


# -- never executed -------------------------------------------------------------------------------

class Payload:
    """Unpickled, it runs `touch MARKER` (what a planted pickle would do)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_the_payloads_are_real(tmp_path):
    """The premise: the pickles and the tag below do run `touch` when loaded unsafely."""
    import yaml

    marker = tmp_path / "MARKER"
    np.savez(tmp_path / "s.npz", xy=np.array([Payload(marker), 1], dtype=object))
    with np.load(tmp_path / "s.npz", allow_pickle=True) as z:
        z["xy"]
    assert marker.exists()
    marker.unlink()
    yaml.unsafe_load(f'!!python/object/apply:os.system ["touch {marker}"]')
    assert marker.exists()


def _poison_state(t: str, how: str):
    def damage(case: Path, marker: Path) -> None:
        npz = case / t / "uniform/state.npz"
        if how == "bare pickle":
            npz.write_bytes(pickle.dumps(Payload(marker)))
            return
        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["xy"] = np.array([Payload(marker), 1], dtype=object)
        np.savez(npz, **arrays)
    return damage


def _poison_cache(case: Path, marker: Path) -> None:
    cache = case / "constant/cache/fluxes.npz"
    with np.load(cache) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["key"] = np.array([Payload(marker), 1], dtype=object)
    np.savez(cache, **arrays)


# (name, stopped at (s) or None: finished, damage(case, marker), args after the case, time passed over)
HANDLED = [
    ("state.npz object array at the latest time", 3.0, _poison_state("3", "object array"), [], "3"),
    ("state.npz a bare pickle at the latest time", 3.0, _poison_state("3", "bare pickle"), [], "3"),
    ("state.npz object array at the finished time", None, _poison_state("4", "object array"), [], "4"),
    ("flux cache holding a pickle", None, _poison_cache, ["--restart"], None),
]


@pytest.mark.parametrize("name, t, damage, args, passed", HANDLED, ids=[h[0] for h in HANDLED])
def test_a_planted_pickle_is_passed_over_not_loaded(ref, tmp_path, name, t, damage, args, passed):
    """The time is passed over (a note names it) or the cache rebuilt: the uninterrupted result."""
    case, marker = tmp_path / "c", tmp_path / "MARKER"
    shutil.copytree(ref.done, case)
    if t is not None:
        stopped_at(case, t)
    damage(case, marker)
    out = es("run", case, *args, cwd=tmp_path)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    assert passed is None or f"{case / passed}: passed over" in out.stdout, out.stdout[-3000:]
    assert not marker.exists(), "the pickle was loaded"
    assert_same(case, ref)


def _yaml(new: str, old: str | None = None):
    """Damage: the set-up's `old` text replaced by `new` (None: the whole file)."""
    def damage(case: Path, marker: Path) -> None:
        p, new_text = case / "constant/search.yaml", new.replace("MARKER", str(marker))
        text = p.read_text()
        assert old is None or old in text
        p.write_text(new_text if old is None else text.replace(old, new_text, 1))
    return damage


TAG = '!!python/object/apply:os.system ["touch MARKER"]'
PY = "__import__('os').system('touch MARKER')"

# (name, command, damage(case, marker) or None, args after the case ("MARKER" replaced), what is named)
REFUSED = [
    ("state.npz object array, the only state", "run", _poison_state("1", "object array"), [],
     ["no written time can be resumed", "/1:", "--restart"]),
    ("state.npz bare pickle, the only state", "run", _poison_state("1", "bare pickle"), [],
     ["no written time can be resumed", "/1:", "--restart"]),
    ("setup value a python tag", "run", _yaml(f"count: {TAG}", "count: 3"), [], ["search.yaml"]),
    ("setup a python tag", "run", _yaml(TAG + "\n"), [], ["search.yaml"]),
    ("setup python/name tag", "run", _yaml("speed: !!python/name:os.system", "speed: 0.015"), [],
     ["search.yaml"]),
    ("setup speed python text", "run", _yaml(f'speed: "{PY}"', "speed: 0.015"), [], ["agents.speed"]),
    ("run --set python tag", "run", None, ["--set", f"agents.count={TAG}"], ["agents.count"]),
    ("run --set python/object/new tag", "run", None,
     ["--set", 'agents.count=!!python/object/new:os.system ["touch MARKER"]'], ["agents.count"]),
    ("run --set speed python", "run", None, ["--set", f"agents.speed={PY}"], ["agents.speed"]),
    ("run --set speed plus eval", "run", None, ["--set", "agents.speed=1 m/s + eval"], ["agents.speed"]),
    ("run --set speed eval call", "run", None,
     ["--set", "agents.speed=1 m/s + eval(\"__import__('os').system('touch MARKER')\")"], ["agents.speed"]),
    ("run --set delay python", "run", None, ["--set", f"mission.delay={PY} s"], ["mission.delay"]),
    ("init --set python tag", "init", None, ["--set", f"agents.count={TAG}"], ["agents.count"]),
    ("init --set cell size python", "init", None, ["--set", f"mesh.fvm_cell_size={PY}"], ["mesh.fvm_cell_size"]),
    ("init --set speed python", "init", None, ["--set", f"agents.speed={PY} m/s"], ["agents.speed"]),
]


@pytest.mark.parametrize("name, command, damage, args, named", REFUSED, ids=[r[0] for r in REFUSED])
def test_a_planted_payload_is_refused_not_executed(ref, tmp_path, startup, name, command, damage, args, named):
    case, marker = tmp_path / "c", tmp_path / "MARKER"
    args = [a.replace("MARKER", str(marker)) for a in args]
    if command == "init":
        out = es("init", "cavity", case, *_sets(SMALL), *args, cwd=tmp_path)
        check_refused(out, None, {}, named, startup)
        assert not case.exists() and sorted(os.listdir(tmp_path)) == []
    else:
        shutil.copytree(ref.done, case)
        stopped_at(case, 1.0)
        if damage is not None:
            damage(case, marker)
        before = files_of(case)
        check_refused(es("run", case, *args, cwd=tmp_path), case, before, named, startup)
    assert not marker.exists(), "the payload ran"


# the two premises (permission bits bind, the payloads are real) check the trials: not faults
N_FAULTS = len(MOMENTS) + 2 * len(SIGNALS) + len(FILL) + len(READ_ONLY) + len(HANDLED) + len(REFUSED)
