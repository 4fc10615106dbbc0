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

import yaml

from ergosearch.case.schema import SCHEMA, Items, Key
from ergosearch.domain.epoch import parse_iso
from ergosearch.domain.terms import SettingsError
from ergosearch.domain.units import to_si
from ergosearch.physics.leeway import leeway_class

__all__ = ["SettingsError", "Key", "Items", "SCHEMA", "load", "validate", "apply_overrides", "dump", "keys_table"]


def _describe(key: Key) -> str:
    if key.choices:
        return "one of " + ", ".join(map(str, key.choices))
    base = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
            "point": "a pair [x, y] of numbers", "polygon": "a list of at least 3 [x, y] points",
            "time": "an ISO 8601 date-time", "place": "a pair [x, y] of numbers or a GeoJSON file",
            "any": "a value"}[key.kind]
    lims = []
    if key.min is not None:
        lims.append(("> " if key.open_min else ">= ") + f"{key.min:g}")
    if key.max is not None:
        lims.append(f"<= {key.max:g}")
    text = base + (" " + " and ".join(lims) if lims else "")
    return text + (" or null" if key.nullable else "")


_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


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
        ok = isinstance(value, int) and not isinstance(value, bool)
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
        except ValueError:
            ok = False
    elif k == "polygon":
        ok = (isinstance(value, (list, tuple)) and len(value) >= 3 and
              all(isinstance(p, (list, tuple)) and len(p) == 2 and all(_is_number(v) for v in p) for p in value))
        value = [[float(v) for v in p] for p in value] if ok else value
    if not ok:
        raise SettingsError(f"{where}: must be {_describe(key)}, got {value!r}")
    if key.choices and value not in key.choices:
        raise SettingsError(f"{where}: must be {_describe(key)}, got {value!r}")
    if k in ("float", "int"):
        if key.min is not None and (value < key.min or (key.open_min and value == key.min)):
            raise SettingsError(f"{where}: must be {_describe(key)}, got {value!r}")
        if key.max is not None and value > key.max:
            raise SettingsError(f"{where}: must be {_describe(key)}, got {value!r}")
    return value


def _validate(schema: dict, data: Any, prefix: str, source: str) -> dict:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        where = f"{source}: {prefix.rstrip('.')}" if prefix else source
        raise SettingsError(f"{where}: must be a mapping of keys, got {data!r}")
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
                raise SettingsError(f"{where}: must be a list of mappings, got {items!r}")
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


def _cross_check(s: dict, source: str, folder: Path | None = None) -> None:
    d = s["domain"]
    if d["kind"] == "geojson" and (not isinstance(d["bbox"], list) or len(d["bbox"]) != 4
                                   or not all(_is_number(v) for v in d["bbox"])
                                   or not (d["bbox"][0] < d["bbox"][2] and d["bbox"][1] < d["bbox"][3])):
        raise SettingsError(f"{source}: domain.bbox: must be [lon_min, lat_min, lon_max, lat_max] with min < max, "
                            f"got {d['bbox']!r}")
    if d["kind"] == "rectangle":
        if not (d["size"][0] > 0 and d["size"][1] > 0):
            raise SettingsError(f"{source}: domain.size: width and height must be > 0, got {d['size']!r}")
        obs = d["obstacles"]
        if not isinstance(obs, list):
            raise SettingsError(f"{source}: domain.obstacles: must be a list of polygons, got {obs!r}")
        for i, poly in enumerate(obs):
            _check_value(Key("polygon", None, ""), poly, f"{source}: domain.obstacles.{i}")
    t = s["transport"]
    de = t["drift_error"]
    if de is not None:
        if not (isinstance(de, dict) and set(de) == {"e", "t"} and _is_number(de["e"]) and _is_number(de["t"])
                and de["e"] >= 0 and de["t"] > 0):
            raise SettingsError(f"{source}: transport.drift_error: must be {{e: metres >= 0, t: seconds > 0}}, got {de!r}")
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
                                f"(one per agent), got {st!r}")
    c = s["control"]
    if c["duration"] < c["dt"]:
        raise SettingsError(f"{source}: control.duration: must be >= control.dt ({c['dt']:g} s), got {c['duration']:g}")
    m = s["mission"]
    if isinstance(m["base"], str):
        m["base"] = _resolve_base_file(m["base"], f"{source}: mission.base", folder)
    if m["flights"] > 1 and m["endurance"] <= 0:
        raise SettingsError(f"{source}: mission.endurance: must be > 0 s when mission.flights > 1")
    if m["schedule"] is not None:
        sch = m["schedule"]
        if not (isinstance(sch, list) and sch):
            raise SettingsError(f"{source}: mission.schedule: must be null or a list of [take-off, landing] times "
                                f"(s), got {sch!r}")
        previous = -math.inf
        for i, f in enumerate(sch):
            where = f"{source}: mission.schedule.{i}"
            if not (isinstance(f, list) and len(f) == 2 and all(_is_number(v) for v in f)):
                raise SettingsError(f"{where}: must be a pair [take-off, landing] of times (s), got {f!r}")
            if f[1] <= f[0]:
                raise SettingsError(f"{where}: the flight lands (t = {f[1]:g} s) before it takes off (t = {f[0]:g} s)")
            if f[0] < 0 or f[0] < previous:
                raise SettingsError(f"{where}: take-off at t = {f[0]:g} s must be >= 0 and not before the previous "
                                    f"landing (t = {previous:g} s)")
            previous = f[1]
        m["schedule"] = [[float(a), float(b)] for a, b in sch]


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


def load(path: str | Path) -> dict:
    """Read and validate a set-up YAML file."""
    path = Path(path)
    if not path.is_file():
        raise SettingsError(f"{path}: file is missing")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark else ""
        raise SettingsError(f"{path}: not valid YAML{line} ({getattr(exc, 'problem', exc)})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SettingsError(f"{path}: cannot be read ({getattr(exc, 'strerror', None) or exc})") from None
    if data is None:
        raise SettingsError(f"{path}: the set-up file is empty (write the case with `ergosearch init`, or copy a "
                            "template's set-up)")
    return validate(data, str(path), path.parent)


def apply_overrides(data: dict, overrides: list[str], source: str = "--set") -> dict:
    """Apply `key.sub=value` overrides (value parsed as YAML) to a raw set-up mapping (a copy)."""
    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise SettingsError(f"{source} {item!r}: expected key=value, e.g. agents.count=4")
        key, text = item.split("=", 1)
        key = key.strip()
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        parts = key.split(".")
        node: Any = out
        spec: Any = SCHEMA
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if isinstance(spec, Items):
                if not part.isdigit() or not isinstance(node, list) or int(part) >= len(node):
                    raise SettingsError(f"{source} {key}: {'.'.join(parts[:i])} has {len(node) if isinstance(node, list) else 0} "
                                        f"entries; use an index 0..{max(0, len(node) - 1) if isinstance(node, list) else 0}")
                spec = spec.schema
                idx = int(part)
                if last:
                    raise SettingsError(f"{source} {key}: set a key inside the entry, e.g. {key}.weight=2")
                node = node[idx]
                continue
            if not isinstance(spec, dict) or part not in spec:
                allowed = ", ".join(spec) if isinstance(spec, dict) else "none"
                raise SettingsError(f"{source} {key}: unknown key {part!r} (allowed here: {allowed})")
            spec = spec[part]
            if last:
                if isinstance(spec, (dict, Items)) and not isinstance(value, (dict, list)):
                    raise SettingsError(f"{source} {key}: is a section; set one of its keys")
                node[part] = value
            else:
                if isinstance(spec, Items):
                    node = node.setdefault(part, [])
                else:
                    node = node.setdefault(part, {})
                    if not isinstance(node, dict):
                        raise SettingsError(f"{source} {key}: {part} is not a section")
    return out


def dump(settings: dict, header: str = "") -> str:
    """The set-up as commented YAML text."""
    text = yaml.safe_dump(settings, sort_keys=False, default_flow_style=None, width=100)
    return header + text


def keys_table() -> str:
    """A Markdown table of every key: name, type/allowed values, default, unit, meaning."""
    rows = ["| key | allowed | default | unit | meaning |", "|---|---|---|---|---|"]

    def walk(schema: dict, prefix: str) -> None:
        for name, spec in schema.items():
            if isinstance(spec, dict):
                walk(spec, f"{prefix}{name}.")
            elif isinstance(spec, Items):
                rows.append(f"| `{prefix}{name}` | a list of entries | `[]` | | {spec.doc} |")
                walk(spec.schema, f"{prefix}{name}[i].")
            else:
                dflt = "null" if spec.default is None else yaml.safe_dump(spec.default, default_flow_style=True).strip()
                dflt = dflt.removesuffix("...").strip()
                rows.append(f"| `{prefix}{name}` | {_describe(spec)} | `{dflt}` | {spec.unit} | {spec.doc} |")

    walk(SCHEMA, "")
    return "\n".join(rows)
