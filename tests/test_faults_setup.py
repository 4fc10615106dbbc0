"""Faults of the set-up (issue 21, "misreading the set-up without a word"), held as tests.

The set-up (constant/search.yaml and every --set value) is read strictly: YAML 1.2 core-schema
scalars (`1:30`, `yes`, `on` are text; `0o100` is octal; an integer with a leading zero, `0100`,
is refused since YAML 1.1 and 1.2 read it differently), no duplicate keys at any depth, no tags,
aliases and depth bounded before anything is built; units must have the key's dimension; the
number of control steps and flow snapshots is bounded; date-times outside what datetime64[ns]
holds, and zone offsets that are no offset, are refused naming the key. A --set of a mapping
merges into its section. `run_warnings` names the set-ups that make a run pointless.

Refusals are tried with the real CLI (exit 2, the key or file named, no traceback, in <= 5 s after
start-up, every file of the case unchanged); what is handled is checked for the right result."""

from __future__ import annotations

import os
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import test_bad_input
import yaml
from test_bad_input import _resumable, check_refused, es, files_of

from ergosearch.case.settings import apply_overrides, load, read_raw, run_warnings, validate
from ergosearch.case.templates import template_settings
from ergosearch.domain.epoch import to_datetime64
from ergosearch.domain.terms import SettingsError

cavity = test_bad_input.cavity      # the fixtures of the first round (pytest registers them here too)
startup = test_bad_input.startup

MARKER = "PWNED-setup"  # a file the malicious inputs would create (in the test's folder) if they were run

DEEP_LIST = "[" * 5000 + "]" * 5000
DEEP_MAP = "{a: " * 5000 + "1" + "}" * 5000
LAUGHS = ("[&a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1], &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a], "
          "&c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b], &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c], "
          "&e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d], &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e], "
          "&g [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f], &h [*g, *g, *g, *g, *g, *g, *g, *g, *g, *g], "
          "&i [*h, *h, *h, *h, *h, *h, *h, *h, *h, *h]]")

# -- --set values refused by `run` on a resumable copy of a small cavity case: (name, --set values, named)
RUN_SET = [
    ("delay 1:30 base 60", ["mission.delay=1:30"], ["mission.delay", "'1:30'", "base 60"]),
    ("count 0100 octal", ["targets.count=0100"], ["targets.count", "0100", "leading zero"]),
    ("bool yes", ["flow.project=yes"], ["flow.project", "true or false"]),
    ("bool off", ["mission.return_to_base=off"], ["mission.return_to_base", "true or false"]),
    ("speed in percent", ["agents.speed=20 percent"], ["agents.speed", "(m/s"]),
    ("speed in kg", ["agents.speed=3 kg"], ["agents.speed", "(m/s"]),
    ("speed in seconds", ["agents.speed=5 s"], ["agents.speed", "(m/s"]),
    ("time in metres", ["mission.delay=10 m"], ["mission.delay", "(s,"]),
    ("length dimensionless", ["agents.clearance=5 dimensionless"], ["agents.clearance", "(m,"]),
    ("dt 1e-9 steps", ["control.dt=1e-9"], ["control.dt", "control.duration", "10,000,000"]),
    ("name nested 5000", [f"name={DEEP_LIST}"], ["--set name", "nested deeper than 50"]),
    ("map nested 5000", [f"agents.start={DEEP_MAP}"], ["--set agents.start", "nested deeper than 50"]),
    ("duplicate key in a value", ["agents={speed: 0.015, speed: 2}"], ["agents.speed", "duplicate"]),
    ("bbox billion laughs", [f"domain.bbox={LAUGHS}"], ["domain.bbox", "aliases expand"]),
    ("alias loop", ["agents.start=&a [*a]"], ["agents.start", "loop"]),
    ("aliases nest past the depth", ["agents.start=[&a " + "[" * 40 + "]" * 40 + ", " + "[" * 20 + "*a" + "]" * 20 + "]"],
     ["agents.start", "nested deeper than 50", "alias *a"]),
    ("loss time 1500", ["mission.loss_time=1500-01-01T00:00:00Z"], ["mission.loss_time", "1678"]),
    ("loss time 2300", ["mission.loss_time=2300-01-01T00:00:00Z"], ["mission.loss_time", "2261"]),
    ("loss time ends past the clock", ["mission.loss_time=2261-12-31T23:59:59Z"],
     ["mission.loss_time + control.duration", "2262-01-01"]),
    ("zone offset +25:00", ["mission.loss_time=2026-07-14T03:30:00+25:00"], ["mission.loss_time", "-23:59 and +23:59"]),
    ("integer of 5000 digits", ["targets.seed=" + "7" * 5000], ["targets.seed", "digits"]),
    ("rectangle bbox shape", ["domain.bbox=[1, 2]"], ["domain.bbox", "lon_min"]),
    ("int tag", ["targets.count=!!int 0100"], ["targets.count", "tag !!int"]),
]


def _copy(cavity: Path, tmp_path: Path) -> Path:
    case = tmp_path / "c"
    shutil.copytree(cavity, case)
    _resumable(case)
    return case


@pytest.mark.parametrize("name, sets, named", RUN_SET, ids=[r[0] for r in RUN_SET])
def test_set_values_are_read_strictly(cavity, tmp_path, startup, name, sets, named):
    case = _copy(cavity, tmp_path)
    before = files_of(case)
    check_refused(es("run", case, *[a for kv in sets for a in ("--set", kv)]), case, before, named, startup)


# -- constant/search.yaml damaged, then `run`: (name, how, named)

def _key_line(section: str, key: str, value: str):
    """Set `section.key` of the set-up to the raw YAML text `value` (the rest written back as it reads)."""
    def damage(case: Path) -> None:
        p = case / "constant/search.yaml"
        raw = read_raw(p)
        raw[section][key] = "@@VALUE@@"
        text = yaml.safe_dump(raw, sort_keys=False)
        assert "'@@VALUE@@'" in text
        p.write_text(text.replace("'@@VALUE@@'", value))
    return damage


def _text(fn):
    def damage(case: Path) -> None:
        p = case / "constant/search.yaml"
        p.write_text(fn(p.read_text()))
    return damage


FILE = [
    ("second agents block", _text(lambda t: t + "agents:\n  count: 3\n"), ["search.yaml", "duplicate key agents",
                                                                           "lines"]),
    ("duplicate nested key", _text(lambda t: t.replace("\nagents:\n", "\nagents:\n  speed: 2.0\n", 1)),
     ["search.yaml", "duplicate key agents.speed", "lines"]),
    ("bbox billion laughs", _key_line("domain", "bbox", LAUGHS), ["search.yaml", "aliases expand"]),
    ("name nested 5000", _text(lambda t: re.sub(r"^name: .*$", "name: " + DEEP_LIST, t, count=1, flags=re.M)),
     ["search.yaml", "nested deeper than 50"]),
    ("map nested 5000", _key_line("agents", "start", DEEP_MAP), ["search.yaml", "nested deeper than 50"]),
    ("count 0100", _key_line("targets", "count", "0100"), ["search.yaml", "targets.count", "leading zero"]),
    ("delay 1:30", _key_line("mission", "delay", "1:30"), ["search.yaml", "mission.delay", "'1:30'"]),
    ("return yes", _key_line("mission", "return_to_base", "yes"), ["search.yaml", "mission.return_to_base",
                                                                   "true or false"]),
    ("project on", _key_line("flow", "project", "on"), ["search.yaml", "flow.project", "true or false"]),
    ("loss time 1500", _key_line("mission", "loss_time", "1500-01-01T00:00:00Z"), ["search.yaml", "mission.loss_time",
                                                                                   "1678"]),
    ("zone offset +25:00 unquoted", _key_line("mission", "loss_time", "2026-07-14T03:30:00+25:00"),
     ["search.yaml", "mission.loss_time", "-23:59 and +23:59"]),
    ("speed 20 percent", _key_line("agents", "speed", "20 percent"), ["search.yaml", "agents.speed", "(m/s"]),
    ("file of 9 MB", _text(lambda t: t + "#" * (9 * 1024 * 1024) + "\n"), ["search.yaml", "at most"]),
    ("merge key", _text(lambda t: t.replace("\nagents:\n", "\nagents:\n  <<: {speed: 2.0}\n", 1)),
     ["search.yaml", "agents.<<"]),
    ("two documents", _text(lambda t: t + "---\nagents: {count: 2}\n"), ["search.yaml", "not valid YAML"]),
]


@pytest.mark.parametrize("name, damage, named", FILE, ids=[f[0] for f in FILE])
def test_the_set_up_file_is_read_strictly(cavity, tmp_path, startup, name, damage, named):
    case = _copy(cavity, tmp_path)
    damage(case)
    before = files_of(case)
    check_refused(es("run", case), case, before, named, startup)


# -- what could run code never does: (name, how the copy is damaged (or None), --set values, refused?)

class _Touch:
    """Pickles to a call of os.system that would create the marker."""

    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return (os.system, (f"touch {self.path}",))


def _pickled_state(marker: Path):
    def damage(case: Path) -> None:
        npz = sorted((d for d in case.iterdir() if (d / "uniform/state.npz").is_file() and d.name != "0"),
                     key=lambda d: float(d.name))[-1] / "uniform/state.npz"
        npz.write_bytes(pickle.dumps(_Touch(marker)))
    return damage


def _pickled_cache(marker: Path):
    def damage(case: Path) -> None:
        np.savez(case / "constant/cache/fluxes.npz", key=np.array([_Touch(marker)], dtype=object))
    return damage


NEVER_RUN = [
    ("pint python call", None, ["agents.speed=__import__('os').system('touch {marker}')"], True),
    ("pint eval", None, ["agents.speed=1 m/s * eval"], True),
    ("pint eval call", None, ["agents.speed=1 m/s * eval('__import__(\"os\").system(\"touch {marker}\")')"], True),
    ("python tag in --set", None, ['agents.speed=!!python/object/apply:os.system ["touch {marker}"]'], True),
    ("python tag in the file", lambda m: _key_line("agents", "speed", f'!!python/object/apply:os.system ["touch {m}"]'),
     [], True),
    ("pickled state", _pickled_state, [], False),
    ("pickled flux cache", _pickled_cache, [], False),
]


@pytest.mark.parametrize("name, make, sets, refused", NEVER_RUN, ids=[n[0] for n in NEVER_RUN])
def test_code_in_the_set_up_is_never_run(cavity, tmp_path, startup, name, make, sets, refused):
    case = _copy(cavity, tmp_path)
    marker = tmp_path / MARKER
    if make is not None:
        make(marker)(case)
    before = files_of(case)
    out = es("run", case, *[a for kv in sets for a in ("--set", kv.format(marker=marker))], cwd=tmp_path)
    assert not marker.exists(), "the input ran code"
    assert "Traceback" not in out.stdout + out.stderr, out.stderr[-2000:]
    if refused:
        check_refused(out, case, before, ["search.yaml" if not sets else "agents.speed"], startup)
    else:
        assert out.returncode in (0, 2), out.stderr[-2000:]


# -- init refuses before writing anything: (name, template, --set values, named)
INIT = [
    ("channel snapshots", "unije", ["flow.snapshot_interval=1e-6"], ["flow.snapshot_interval", "at most 1000"]),
    ("steps", "cavity", ["control.duration=1e9"], ["control.duration", "control.dt", "10,000,000"]),
]


@pytest.mark.parametrize("name, template, sets, named", INIT, ids=[i[0] for i in INIT])
def test_init_refuses_a_set_up_too_large_to_run(tmp_path, startup, name, template, sets, named):
    dest = tmp_path / "n"
    out = es("init", template, dest, *[a for kv in sets for a in ("--set", kv)])
    check_refused(out, None, {}, named, startup)
    assert not dest.exists() or files_of(dest) == {}


# -- handled: YAML 1.2 core-schema values, in --set and in the file: (name, --set, key path, value)
YAML12 = [
    ("octal 0o100", "targets.count=0o100", ("targets", "count"), 64),
    ("yes is text", "name=yes", ("name",), "yes"),
    ("on is text", "name=on", ("name",), "on"),
    ("1:30 is text", "name=1:30", ("name",), "1:30"),
    ("1e-1 without a dot is a number", "control.dt=1e-1", ("control", "dt"), 0.1),
    ("date-time with an offset is text, to UTC", "mission.loss_time=2026-07-14T03:30:00+02:00",
     ("mission", "loss_time"), "2026-07-14T01:30:00Z"),
    ("1:30 as a duration with a unit", "mission.delay=PT1M30S", ("mission", "delay"), 90.0),
]


@pytest.mark.parametrize("name, item, path, value", YAML12, ids=[y[0] for y in YAML12])
def test_yaml_1_2_values(tmp_path, name, item, path, value):
    s = validate(apply_overrides(template_settings("cavity"), [item]), "--set")
    got = s
    for p in path:
        got = got[p]
    assert got == value and type(got) is type(value)
    # the same in a file: written by dump, read back by load
    from ergosearch.case.settings import dump

    f = tmp_path / "search.yaml"
    f.write_text(dump(s))
    back = load(f)
    for p in path:
        back = back[p]
    assert back == value


# -- handled: a --set of a mapping merges into its section: (template, --set, {key path: value that must hold})
MERGE = [
    ("unije agents count", "unije", "agents={count: 2}", {("agents", "count"): 2, ("agents", "speed"): 10.0,
                                                         ("agents", "sensor", "kind"): "camera"}),
    ("cavity sensor mu", "cavity", "agents={sensor: {mu: 0.5}}", {("agents", "sensor", "mu"): 0.5,
                                                                  ("agents", "sensor", "radius"): 0.015,
                                                                  ("agents", "count"): 3}),
    ("unije control dt", "unije", "control={dt: 1.0}", {("control", "dt"): 1.0, ("control", "duration"): 21300.0,
                                                       ("control", "alpha"): 1e5}),
    ("unije mission delay", "unije", "mission={delay: 0}", {("mission", "delay"): 0.0, ("mission", "flights"): 6,
                                                           ("mission", "endurance"): 1500.0}),
]


@pytest.mark.parametrize("name, template, item, holds", MERGE, ids=[m[0] for m in MERGE])
def test_a_mapping_merges_into_its_section(name, template, item, holds):
    raw = template_settings(template)
    s = validate(apply_overrides(raw, [item]), "--set")
    for path, value in holds.items():
        got = s
        for p in path:
            got = got[p]
        assert got == value, (path, got)


# -- run_warnings: (name, --set values on the cavity template, what the warning says)
WARNINGS = [
    ("nobody flies", ["mission.delay=PT1H", "control.duration=120"], "nobody flies"),
    ("T not a multiple of dt", ["control.duration=4.3", "control.dt=0.2"], "the run ends at t = 4.2 s"),
    ("flights after the end", ["control.duration=65", "mission.flights=3", "mission.endurance=60",
                               "mission.break=10"], "2 of the 3 flights"),
    ("every flight shorter than dt", ["mission.schedule=[[0, 0.1], [10, 10.05]]"],
     "every flight is shorter than one control step"),
    ("write interval not a multiple of dt", ["control.write_interval=0.5"], "written every 0.4 s"),
    ("schedule with delay", ["mission.schedule=[[10, 100]]", "mission.delay=5"], "mission.delay, mission.flights"),
    ("wind without an object", ["leeway.wind=[3, 0]"], "the wind is not used"),
]


@pytest.mark.parametrize("name, sets, says", WARNINGS, ids=[w[0] for w in WARNINGS])
def test_pointless_set_ups_are_warned_of(name, sets, says):
    s = validate(apply_overrides(template_settings("cavity"), sets), "--set")
    lines = run_warnings(s)
    assert any(says in ln for ln in lines), lines


CLI_WARNINGS = [("run", "nobody flies"), ("init", "the run ends at t = 4.2 s")]


@pytest.mark.parametrize("command, says", CLI_WARNINGS, ids=[c for c, _ in CLI_WARNINGS])
def test_the_cli_prints_the_warnings(tmp_path, command, says):
    """Handled: the command goes on (exit 0) and says so on stderr, a line starting 'warning:'."""
    sets = [*test_bad_input.SMALL, "control.duration=4.3", "mission.delay=PT1H"]
    out = es("init", "cavity", tmp_path / "c", *[a for kv in sets for a in ("--set", kv)])
    if command == "run":
        out = es("run", tmp_path / "c")
    assert out.returncode == 0, out.stderr[-2000:]
    assert any(ln.startswith("warning:") and says in ln for ln in out.stderr.splitlines()), out.stderr[-2000:]


@pytest.mark.parametrize("template", ["cavity", "unije"])
def test_the_templates_warn_of_nothing(template):
    assert run_warnings(validate(template_settings(template), template)) == []


# -- the clock types: a conversion that would wrap round is refused, not made
CLOCK = ["1500-01-01T00:00:00Z", "2300-06-01T00:00:00Z", np.datetime64("1500-01-01T00:00:00", "s")]


@pytest.mark.parametrize("value", CLOCK, ids=["1500 text", "2300 text", "1500 datetime64[s]"])
def test_datetimes_outside_datetime64_ns_are_refused_not_wrapped(value):
    with pytest.raises(ValueError, match="1678 to 2261"):
        to_datetime64(value)


def test_a_set_up_refusal_names_the_key_in_process():
    with pytest.raises(SettingsError, match=r"--set: mission\.loss_time: .*\+25:00 is out of range"):
        validate(apply_overrides({}, ["mission.loss_time=2026-07-14T03:30:00+25:00"]), "--set")


def test_the_count_of_faults_is_right():
    assert N_FAULTS == (len(RUN_SET) + len(FILE) + len(NEVER_RUN) + len(INIT) + len(YAML12) + len(MERGE)
                        + len(WARNINGS) + len(CLI_WARNINGS) + len(CLOCK))


N_FAULTS = 70
