"""The search set-up of a case: one human-edited YAML file, validated against a schema.

The schema (`case.schema`) is the single description of every key (type, default, unit, allowed
values); it validates files and `--set` overrides, fills defaults, and writes the key table
of docs/case-format.md. Errors are `SettingsError`, whose message names the file, the key and
what is allowed.
"""

from __future__ import annotations

import copy
import datetime as _dt
import math
import re
from pathlib import Path
from typing import Any

from ergosearch.case import yamlstrict
from ergosearch.case.schema import SCHEMA, Items, Key, keys_table
from ergosearch.case.schema import describe as _describe
from ergosearch.domain.epoch import in_clock, parse_iso
from ergosearch.domain.terms import SettingsError
from ergosearch.domain.units import to_si
from ergosearch.physics.leeway import leeway_class

__all__ = ["SettingsError", "Key", "Items", "SCHEMA", "load", "read_raw", "validate", "apply_overrides", "dump",
           "keys_table", "run_warnings", "MAX_STEPS", "MAX_SNAPSHOTS"]

MAX_STEPS = 10_000_000   # control steps of a run: control.duration / control.dt
MAX_SNAPSHOTS = 1000     # channel flow snapshots: flow.duration / flow.snapshot_interval
_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_SEXAGESIMAL = re.compile(r"^[-+]?\d+(:[0-5]?\d)+(\.\d*)?$")  # YAML 1.1 read 1:30 as 90
_YAML11_BOOL = ("yes", "no", "on", "off", "y", "n")  # YAML 1.1 booleans; text in YAML 1.2


def _is_number(v: Any) -> bool:
    if isinstance(v, int) and not isinstance(v, bool):
        return abs(v) < 2 ** 63
    return isinstance(v, float) and math.isfinite(v)


SI_UNITS = ("m", "s", "m/s", "m^2", "m^2/s")  # keys in these units also take text with a unit (domain.units)


def _without_zone(value: Any) -> bool:
    """A date-time typed without a zone (text, or what YAML makes of an unquoted one)."""
    if isinstance(value, _dt.datetime):
        return value.tzinfo is None
    if isinstance(value, _dt.date):
        return True  # a day without a time or a zone
    if isinstance(value, str):
        t = value.strip()
        if t.endswith(("Z", "z")):
            return False
        try:
            d = _dt.datetime.fromisoformat(t)
        except ValueError:
            return False  # not a date-time at all: parse_iso says so
        return d.tzinfo is None
    return False


def _check_value(key: Key, value: Any, where: str) -> Any:
    if value is None:
        if key.nullable or key.default is None:
            return None
        raise SettingsError(f"{where}: must be {_describe(key)}, got null")
    k = key.kind
    ok = True
    if k in ("float", "int") and isinstance(value, str) and _SEXAGESIMAL.match(value.strip()):
        raise SettingsError(f"{where}: {value.strip()!r} is not a number (YAML 1.1 read it in base 60); write the "
                            f"value{' with a unit, e.g. 90 s, 1.5 min or PT1M30S' if key.unit == 's' else ''}")
    if k == "bool" and isinstance(value, str) and value.strip().lower() in _YAML11_BOOL:
        raise SettingsError(f"{where}: must be true or false, got {value!r} (yes/no/on/off are text in YAML 1.2)")
    if k == "float":
        if isinstance(value, str) and _FLOAT.match(value.strip()):
            value = float(value)  # YAML 1.1 reads 1e-6 (no dot) as a string
        elif isinstance(value, str) and key.unit in SI_UNITS:
            try:
                value = to_si(value, key.unit)  # "19.4kn", "0.027 nmi", "3h", "PT3H": to SI here, at the edge
            except ValueError as exc:
                raise SettingsError(f"{where}: {exc}") from None
        ok = _is_number(value)
        value = float(value) if ok else value
    elif k == "int":
        ok = isinstance(value, int) and not isinstance(value, bool) and abs(value) < 2 ** 63
    elif k == "str":
        ok = isinstance(value, str)
    elif k == "bool":
        ok = isinstance(value, bool)
    elif k == "point" or (k == "place" and not isinstance(value, str)):
        ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(_is_number(v) for v in value)
        value = [float(v) for v in value] if ok else value
    elif k == "place":
        ok = bool(value.strip())
    elif k == "time":
        if _without_zone(value):
            raise SettingsError(f"{where}: {value!s} has no time zone; give one, e.g. {str(value).strip()}Z for UTC "
                                "or +02:00 for CEST (a time without a zone would be taken as UTC silently)")
        try:
            value = parse_iso(value)
            in_clock(value)
        except ValueError as exc:
            raise SettingsError(f"{where}: {exc}") from None
    elif k == "polygon":
        ok = (isinstance(value, (list, tuple)) and len(value) >= 3 and
              all(isinstance(p, (list, tuple)) and len(p) == 2 and all(_is_number(v) for v in p) for p in value))
        value = [[float(v) for v in p] for p in value] if ok else value
    if not ok or (key.choices and value not in key.choices) or (k in ("float", "int") and (
            (key.min is not None and (value < key.min or (key.open_min and value == key.min)))
            or (key.max is not None and value > key.max))):
        raise SettingsError(f"{where}: must be {_describe(key)}, got {_short(value)}")
    return value


def _validate(schema: dict, data: Any, prefix: str, source: str) -> dict:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        where = f"{source}: {prefix.rstrip('.')}" if prefix else source
        raise SettingsError(f"{where}: must be a mapping of keys, got {_short(data)}")
    unknown = [k for k in data if k not in schema]
    if unknown:
        allowed = ", ".join(schema)
        raise SettingsError(f"{source}: unknown key {prefix}{unknown[0]} (allowed here: {allowed})")
    out: dict = {}
    for name, spec in schema.items():
        where = f"{source}: {prefix}{name}"
        if isinstance(spec, dict):
            out[name] = _validate(spec, data.get(name), f"{prefix}{name}.", source)
        elif isinstance(spec, Items):
            items = data.get(name, copy.deepcopy(spec.default))
            if not isinstance(items, list):
                raise SettingsError(f"{where}: must be a list of mappings, got {_short(items)}")
            out[name] = [_validate(spec.schema, it, f"{prefix}{name}.{i}.", source) for i, it in enumerate(items)]
        else:
            value = data.get(name, copy.deepcopy(spec.default))
            out[name] = _check_value(spec, value, where)
    return out


def _find_file(text: str, where: str, folder: Path | None) -> Path:
    """A file named in the set-up: absolute (~ expanded), or relative to the current folder, or to `folder`."""
    path = Path(text).expanduser()
    if not path.is_absolute() and not path.is_file() and folder is not None and (folder / path).is_file():
        path = folder / path
    if not path.is_file() and folder is not None and (folder / path).is_dir() and not path.is_absolute():
        path = folder / path
    if path.is_dir():
        raise SettingsError(f"{where}: {path}: is a folder, not a file ({where} names a file)")
    if not path.is_file():
        raise SettingsError(f"{where}: {path}: file is missing")
    return path


def _resolve_base_file(text: str, where: str, folder: Path | None) -> list[float]:
    """mission.base given as a GeoJSON Point file: its [lon, lat]."""
    from ergosearch.domain.geojson import read_geojson_point

    path = _find_file(text, where, folder)
    try:
        return list(read_geojson_point(path))
    except ValueError as exc:
        raise SettingsError(f"{where}: {exc}") from None


def _resolve_area_file(a: dict, where: str, folder: Path | None) -> None:
    """targets.areas[i].geojson: a file path is replaced by the geometry it holds (a GeoJSON mapping)."""
    from ergosearch.domain.geojson import area_from_mapping, geometry_mapping, read_geojson_area

    if a["kind"] != "uniform":
        raise SettingsError(f"{where}.geojson: only a uniform area takes a GeoJSON polygon (kind is {a['kind']})")
    if a["polygon"] is not None:
        raise SettingsError(f"{where}: give polygon or geojson, not both")
    g = a["geojson"]
    path = _find_file(g, f"{where}.geojson", folder) if isinstance(g, str) else None
    try:
        if path is not None:
            a["geojson"] = geometry_mapping(read_geojson_area(path))
        else:
            area_from_mapping(g, f"{where}.geojson")
    except ValueError as exc:
        raise SettingsError(str(exc) if path is None else f"{where}.geojson: {exc}") from None


def _short(value: Any, n: int = 100) -> str:
    """repr of a value, cut to n characters (a value may be large)."""
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."


def _check_bbox(d: dict, source: str) -> None:
    """domain.bbox: four numbers, lon/lat in range, min < max (null allowed for a rectangle)."""
    b = d["bbox"]
    if b is None and d["kind"] == "rectangle":
        return
    if not (isinstance(b, list) and len(b) == 4 and all(_is_number(v) for v in b)
            and -180 <= b[0] < b[2] <= 180 and -90 <= b[1] < b[3] <= 90):
        raise SettingsError(f"{source}: domain.bbox: must be [lon_min, lat_min, lon_max, lat_max] with min < max "
                            f"(degrees, lon within -180..180, lat within -90..90), got {_short(b)}")


def _check_sizes(s: dict, source: str) -> None:
    """The numbers of control steps and of flow snapshots, and the clock at the end, are bounded."""
    c, f, m = s["control"], s["flow"], s["mission"]
    steps = c["duration"] / c["dt"]
    if steps > MAX_STEPS:
        raise SettingsError(f"{source}: control.duration / control.dt = {c['duration']:g} s / {c['dt']:g} s = "
                            f"{steps:.3g} control steps; at most {MAX_STEPS:,} (a larger control.dt or a shorter "
                            "control.duration)")
    snaps = f["duration"] / f["snapshot_interval"]
    if f["kind"] == "channel" and snaps > MAX_SNAPSHOTS:
        raise SettingsError(f"{source}: flow.duration / flow.snapshot_interval = {snaps:.3g} flow snapshots; at most "
                            f"{MAX_SNAPSHOTS} (a larger flow.snapshot_interval or a shorter flow.duration)")
    if m["loss_time"] is not None:
        try:
            in_clock(m["loss_time"], c["duration"])
        except ValueError as exc:
            raise SettingsError(f"{source}: mission.loss_time + control.duration: {exc}") from None


def _cross_check(s: dict, source: str, folder: Path | None = None) -> None:
    d = s["domain"]
    _check_bbox(d, source)
    _check_sizes(s, source)
    if d["kind"] == "rectangle":
        if not (d["size"][0] > 0 and d["size"][1] > 0):
            raise SettingsError(f"{source}: domain.size: width and height must be > 0, got {d['size']!r}")
        obs = d["obstacles"]
        if not isinstance(obs, list):
            raise SettingsError(f"{source}: domain.obstacles: must be a list of polygons, got {_short(obs)}")
        for i, poly in enumerate(obs):
            _check_value(Key("polygon", None, ""), poly, f"{source}: domain.obstacles.{i}")
    t = s["transport"]
    de = t["drift_error"]
    if de is not None:
        if not (isinstance(de, dict) and set(de) == {"e", "t"} and _is_number(de["e"]) and _is_number(de["t"])
                and de["e"] >= 0 and de["t"] > 0):
            raise SettingsError(f"{source}: transport.drift_error: must be {{e: metres >= 0, t: seconds > 0}}, got {_short(de)}")
    f = s["flow"]
    if f["kind"] == "netcdf" and not f["file"]:
        raise SettingsError(f"{source}: flow.file: flow.kind netcdf needs the path of a CF-netCDF current file")
    tg = s["targets"]
    lw = s["leeway"]
    if lw["object"] is not None:
        try:
            leeway_class(lw["object"])
        except ValueError as exc:
            raise SettingsError(f"{source}: leeway.object: {exc}") from None
        if (lw["wind"] is None) == (lw["wind_file"] is None):
            raise SettingsError(f"{source}: leeway: a leeway object needs a wind: leeway.wind [east, north] m/s or "
                                "leeway.wind_file (one of them)")
        if lw["wind_file"] is not None and s["domain"]["kind"] != "geojson":
            raise SettingsError(f"{source}: leeway.wind_file: a wind file on a lon/lat grid needs a geographic "
                                "domain (domain.kind geojson); use leeway.wind for a rectangle")
    if tg["source"] == "opendrift" and not tg["file"]:
        raise SettingsError(f"{source}: targets.file: targets.source opendrift needs the path of an OpenDrift "
                            "trajectory file")
    for i, a in enumerate(s["targets"]["areas"]):
        where = f"{source}: targets.areas.{i}"
        if a["geojson"] is not None:
            _resolve_area_file(a, where, folder)
        if a["kind"] == "gaussian" and (a["centre"] is None or a["sigma"] is None):
            raise SettingsError(f"{where}: a gaussian area needs centre and sigma")
        if a["kind"] == "gaussian" and min(a["sigma"]) <= 0:
            raise SettingsError(f"{where}.sigma: must be > 0, got {a['sigma']!r}")
        if a["kind"] == "uniform" and a["polygon"] is None and a["geojson"] is None \
                and (a["centre"] is None or a["radius"] <= 0):
            raise SettingsError(f"{where}: a uniform area needs a polygon, a geojson file, or a centre and radius > 0")
    ag = s["agents"]
    turn = ag["speed"] * s["control"]["dt"] / (2 * math.pi)
    if ag["min_turn_radius"] < turn:
        raise SettingsError(f"{source}: agents.min_turn_radius: {ag['min_turn_radius']:g} m would turn a UAV more than "
                            f"a full circle in one control period; it must be >= agents.speed * control.dt / (2 pi) "
                            f"= {turn:g} m")
    if ag["start"] is not None:
        st = ag["start"]
        if not (isinstance(st, list) and len(st) == ag["count"] and all(
                isinstance(p, list) and len(p) == 3 and all(_is_number(v) for v in p) for p in st)):
            raise SettingsError(f"{source}: agents.start: must be null or {ag['count']} triples [x, y, heading_deg] "
                                f"(one per agent), got {_short(st)}")
    c = s["control"]
    if c["duration"] < c["dt"]:
        raise SettingsError(f"{source}: control.duration: must be >= control.dt ({c['dt']:g} s), got {c['duration']:g}")
    _check_mission(s, source, folder)


def _check_mission(s: dict, source: str, folder: Path | None) -> None:
    """mission: the base file read into its point, endurance, the schedule's flights in order."""
    m = s["mission"]
    if isinstance(m["base"], str):
        m["base"] = _resolve_base_file(m["base"], f"{source}: mission.base", folder)
    if m["flights"] > 1 and m["endurance"] <= 0:
        raise SettingsError(f"{source}: mission.endurance: must be > 0 s when mission.flights > 1")
    if m["schedule"] is not None:
        sch = m["schedule"]
        if not (isinstance(sch, list) and sch):
            raise SettingsError(f"{source}: mission.schedule: must be null or a list of [take-off, landing] times "
                                f"(s), got {_short(sch)}")
        previous = -math.inf
        for i, f in enumerate(sch):
            where = f"{source}: mission.schedule.{i}"
            if not (isinstance(f, list) and len(f) == 2 and all(_is_number(v) for v in f)):
                raise SettingsError(f"{where}: must be a pair [take-off, landing] of times (s), got {_short(f)}")
            if f[1] <= f[0]:
                raise SettingsError(f"{where}: the flight lands (t = {f[1]:g} s) before it takes off (t = {f[0]:g} s)")
            if f[0] < 0 or f[0] < previous:
                raise SettingsError(f"{where}: take-off at t = {f[0]:g} s must be >= 0 and not before the previous "
                                    f"landing (t = {previous:g} s)")
            previous = f[1]
        m["schedule"] = [[float(a), float(b)] for a, b in sch]


def _spans(m: dict, end: float) -> list[tuple[float, float]]:
    """The [take-off, landing] times of the set-up's flights, as search.mission makes them."""
    if m["schedule"]:
        return [(float(a), float(b)) for a, b in m["schedule"]]
    if m["endurance"] <= 0:
        return [(m["delay"], end)]
    e, b, d0 = m["endurance"], m["break"], m["delay"]
    return [(d0 + i * (e + b), d0 + i * (e + b) + e) for i in range(m["flights"])]


def run_warnings(s: dict) -> list[str]:
    """One line for each thing of a validated set-up that makes its run pointless or is not what it
    seems to say: nobody flies, flights left out, flights shorter than a control step, T or the write
    interval not a whole number of dt, keys that are not used. `run` and `init` print them."""
    c, m, out = s["control"], s["mission"], []
    dt, T = c["dt"], c["duration"]
    n = int(round(T / dt))
    end = n * dt
    if abs(end - T) > 1e-9 * max(1.0, T):
        out.append(f"control.duration {T:g} s is not a whole number of control.dt {dt:g} s: the run ends at "
                   f"t = {end:g} s ({n} steps)")
    every = max(1, int(round(c["write_interval"] / dt))) * dt
    if abs(every - c["write_interval"]) > 1e-9 * max(1.0, every):
        out.append(f"control.write_interval {c['write_interval']:g} s is not a whole number of control.dt {dt:g} s: "
                   f"time directories are written every {every:g} s")
    spans = _spans(m, T)
    flown = [(a, min(b, end)) for a, b in spans if a < end - 1e-9]
    what = "mission.schedule" if m["schedule"] else "mission.delay"
    if not flown:
        out.append(f"nobody flies: the first flight takes off at t = {spans[0][0]:g} s ({what}), at or after the end "
                   f"of the run (t = {end:g} s, control.duration); nothing is searched and kappa stays 0")
    elif len(flown) < len(spans):
        out.append(f"{len(spans) - len(flown)} of the {len(spans)} flights take off at or after the end of the run "
                   f"(t = {end:g} s, control.duration) and are not flown")
    if flown and all(b - a < dt for a, b in flown):
        out.append(f"every flight is shorter than one control step (control.dt = {dt:g} s): nobody searches")
    if m["schedule"] and (m["delay"], m["flights"], m["endurance"], m["break"]) != (0.0, 1, 0.0, 0.0):
        out.append("mission.schedule is given, so mission.delay, mission.flights, mission.endurance and "
                   "mission.break are not used")
    lw = s["leeway"]
    if lw["object"] is None and (lw["wind"] is not None or lw["wind_file"] is not None):
        out.append("leeway.wind / leeway.wind_file is given but leeway.object is null: the wind is not used")
    return out


def require_areas(s: dict, source: str) -> None:
    """Targets drawn from targets.areas need at least one area (checked where they are drawn: a
    set-up may leave them out when m0 and the targets come from elsewhere)."""
    tg = s["targets"]
    if tg["source"] == "areas" and not tg["areas"]:
        raise SettingsError(f"{source}: targets.areas: empty, but targets.source is 'areas': give at least one area "
                            "where the targets were lost (or targets.source m0 to take m0 from the case's 0/m)")


def validate(data: Any, source: str = "search set-up", folder: str | Path | None = None) -> dict:
    """Validate a set-up mapping, fill defaults; raise SettingsError naming source and key.

    The file forms are read here: a `mission.base` that is a GeoJSON file becomes its [lon, lat]
    point, a `targets.areas[i].geojson` file becomes the geometry mapping it holds. Their paths
    are absolute, or relative to the current folder, or else to `folder`."""
    out = _validate(SCHEMA, data, "", source)
    _cross_check(out, source, Path(folder) if folder is not None else None)
    return out


def read_raw(path: str | Path) -> Any:
    """The raw (unvalidated) mapping of a set-up YAML file, read strictly (`case.yamlstrict`:
    YAML 1.2 numbers, no duplicate keys, bounded aliases and depth); SettingsError naming the file."""
    return yamlstrict.load_file(path)


def load(path: str | Path) -> dict:
    """Read and validate a set-up YAML file."""
    path = Path(path)
    data = read_raw(path)
    if data is None:
        raise SettingsError(f"{path}: the set-up file is empty (write the case with `ergosearch init`, or copy a "
                            "template's set-up)")
    return validate(data, str(path), path.parent)


def _merge(node: dict, name: str, value: Any, spec: Any) -> None:
    """node[name] = value; for a section of the schema (`spec` a dict), a mapping is merged key by
    key into the one already there (values, lists and entries are replaced whole)."""
    old = node.get(name)
    if isinstance(spec, dict) and isinstance(value, dict) and isinstance(old, dict):
        for k, v in value.items():
            _merge(old, k, v, spec.get(k))
    else:
        node[name] = value


def _descend(node: Any, spec: Any, part: str, parts: list[str], i: int, key: str, source: str) -> tuple[Any, Any]:
    """One step of a dotted --set key below the last: the node and the schema there."""
    if isinstance(spec, Items):
        n = len(node) if isinstance(node, list) else 0
        if not part.isdigit() or not isinstance(node, list) or int(part) >= n:
            raise SettingsError(f"{source} {key}: {'.'.join(parts[:i])} has {n} entries; use an index "
                                f"0..{max(0, n - 1)}")
        if i == len(parts) - 1:
            raise SettingsError(f"{source} {key}: set a key inside the entry, e.g. {key}.weight=2")
        return node[int(part)], spec.schema
    if not isinstance(spec, dict) or part not in spec:
        allowed = ", ".join(spec) if isinstance(spec, dict) else "none"
        raise SettingsError(f"{source} {key}: unknown key {part!r} (allowed here: {allowed})")
    if not isinstance(node, dict):
        raise SettingsError(f"{source} {key}: {'.'.join(parts[:i]) or 'the set-up'} is not a section")
    return node, spec[part]


def apply_overrides(data: dict, overrides: list[str], source: str = "--set") -> dict:
    """Apply `key.sub=value` overrides (value parsed as YAML, strictly) to a raw set-up mapping (a
    copy). A mapping given for a section is merged into it: only the keys it names change."""
    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise SettingsError(f"{source} {item!r}: expected key=value, e.g. agents.count=4")
        key, text = item.split("=", 1)
        key = key.strip()
        value = yamlstrict.parse_value(text, f"{source} {key}", key)
        parts = key.split(".")
        node: Any = out
        spec: Any = SCHEMA
        for i, part in enumerate(parts):
            entry = isinstance(spec, Items)
            node, spec = _descend(node, spec, part, parts, i, key, source)
            if entry:
                continue
            if i == len(parts) - 1:
                if isinstance(spec, (dict, Items)) and not isinstance(value, (dict, list)):
                    raise SettingsError(f"{source} {key}: is a section; set one of its keys")
                _merge(node, part, value, spec)
            else:
                node = node.setdefault(part, [] if isinstance(spec, Items) else {})
                if not isinstance(node, (dict, list)):
                    raise SettingsError(f"{source} {key}: {part} is not a section")
    return out


def dump(settings: dict, header: str = "") -> str:
    """The set-up as commented YAML text."""
    return header + yamlstrict.dump_text(settings)
