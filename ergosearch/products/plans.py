# SPDX-License-Identifier: GPL-3.0-or-later
"""Flight plans out of a run, per UAV and flight (cases with a geographic domain), beside the GeoJSON:

- `<agent>-<flight>.plan`: a QGroundControl plan (JSON, fileType Plan, version 1; mission version 2):
  MAV_CMD_NAV_TAKEOFF at the flight's first point, then MAV_CMD_NAV_WAYPOINT items, in frame
  MAV_FRAME_GLOBAL_RELATIVE_ALT at `mission.altitude` m above the take-off point, home at the first point;
- `<agent>-<flight>.waypoints`: the same mission as a MAVLink plain-text waypoint file (QGC WPL 110,
  tab-separated; item 0 is home), the format QGroundControl, Mission Planner and pymavlink load;
- `flights.kml`: a KML 2.2 document with, per flight, the flown track as a timestamped gx:Track (every
  control step, UTC) and the waypoints as a LineString;
- `flights.gpx`: GPX 1.1 with, per flight, a track (timestamped points) and a route (the waypoints).

Waypoints are the flown track thinned by Douglas-Peucker in the case's projected metres with
tolerance `eps` (m): every recorded position (one per control step) lies within eps of the
waypoint polyline, and between two recorded positions the flown arc strays at most its sagitta
r (1 - cos(omega dt / 2)) from their chord, so the whole flown path lies within eps + that sagitta
(the `cross_track_bound_m` of each plan, written into it) of the waypoints.

Each run's plans replace the last run's wholly: they are written into a new hidden folder beside
`plans/` and swapped in, so that no plan of an earlier run (an agent or a flight the new run does
not have) is left to be flown. A file of someone else's in `plans/` (any name that is not a plan's)
is kept: then the new plans are moved in one by one and the earlier run's plan files removed.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from ergosearch.case.layout import is_plan_file, is_temporary
from ergosearch.case.output import exchange
from ergosearch.case.rules import domain_from_settings
from ergosearch.domain.epoch import iso
from ergosearch.domain.terms import CaseFileError
from ergosearch.products.exports import clock_text, flights_of, geographic_case, read_agents

__all__ = ["FlightPlan", "flight_plans", "write_flight_plans", "thin", "check_eps", "check_plans_folder"]

MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF = 16, 22
MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT = 0, 3
FIRMWARE_GENERIC, VEHICLE_FIXED_WING = 0, 1
DEFAULT_EPS = 10.0  # m: the thinning tolerance


@dataclass
class FlightPlan:
    """One flight of one UAV: its flown track (every control step) and its waypoints."""

    agent: int
    flight: int
    t: np.ndarray            # (K,) s from the loss of the targets
    lon: np.ndarray          # (K,) deg
    lat: np.ndarray
    keep: np.ndarray         # (W,) indices of the waypoints into the track
    altitude: float          # m above the take-off point
    speed: float             # m/s
    bound: float             # m: the whole flown path lies within this of the waypoint polyline
    epoch: np.datetime64 | None

    @property
    def name(self) -> str:
        return f"agent{self.agent}-flight{self.flight}"

    def when(self, k: int) -> str | None:
        return clock_text(float(self.t[k]), self.epoch)


def thin(xy: np.ndarray, eps: float) -> np.ndarray:
    """Indices (sorted, first and last included) of the points of the polyline xy (K, 2) that
    Douglas-Peucker keeps with tolerance eps: every point lies within eps of the kept polyline."""
    n = len(xy)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        seg = xy[j] - xy[i]
        pts = xy[i + 1:j] - xy[i]
        L2 = float(seg @ seg)
        if L2 == 0.0:
            d = np.hypot(pts[:, 0], pts[:, 1])
        else:
            s = np.clip(pts @ seg / L2, 0.0, 1.0)
            d = np.hypot(*(pts - s[:, None] * seg).T)
        k = int(np.argmax(d))
        if d[k] > eps:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep)


def flight_plans(case_path: str | Path, eps: float = DEFAULT_EPS) -> list[FlightPlan]:
    """The flight plans of a run, from postProcessing/agents.csv."""
    check_eps(eps)
    c = geographic_case(case_path)
    s = c.settings
    a = read_agents(c.layout.agents)
    proj = domain_from_settings(s, c.layout.constant).projection
    v, r, dt = float(s["agents"]["speed"]), float(s["agents"]["min_turn_radius"]), float(s["control"]["dt"])
    omega = np.abs(a["omega"]) if "omega" in a else np.full(len(a["time"]), v / r)
    out = []
    for ag, fl, idx in flights_of(a):
        xy = np.column_stack([a["x"][idx], a["y"][idx]])
        keep = thin(xy, eps)
        w = np.minimum(omega[idx], v / r)
        sagitta = float(np.max(np.where(w > 0, (v / np.maximum(w, 1e-300)) * (1 - np.cos(0.5 * w * dt)), 0.0)))
        lon, lat = proj.to_lonlat(xy[:, 0], xy[:, 1])
        out.append(FlightPlan(int(ag), int(fl), a["time"][idx], lon, lat, keep, float(s["mission"]["altitude"]),
                              v, eps + sagitta, c.epoch))
    return out


def _qgc_plan(p: FlightPlan) -> dict:
    alt = p.altitude
    items = []
    for n, k in enumerate(p.keep):
        cmd = MAV_CMD_NAV_TAKEOFF if n == 0 else MAV_CMD_NAV_WAYPOINT
        items.append({"type": "SimpleItem", "autoContinue": True, "command": cmd, "doJumpId": n + 1,
                      "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "Altitude": alt, "AltitudeMode": 1,
                      "AMSLAltAboveTerrain": None,
                      "params": [0, 0, 0, None, float(p.lat[k]), float(p.lon[k]), alt]})
    return {
        "fileType": "Plan", "version": 1, "groundStation": "ergosearch",
        "mission": {"version": 2, "firmwareType": FIRMWARE_GENERIC, "vehicleType": VEHICLE_FIXED_WING,
                    "cruiseSpeed": p.speed, "hoverSpeed": p.speed, "globalPlanAltitudeMode": 1,
                    "plannedHomePosition": [float(p.lat[0]), float(p.lon[0]), 0], "items": items},
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "ergosearch": {"agent": p.agent, "flight": p.flight, "start_time": p.when(0), "end_time": p.when(-1),
                       "start_s": float(p.t[0]), "end_s": float(p.t[-1]), "cross_track_bound_m": p.bound},
    }


def _waypoints(p: FlightPlan) -> str:
    rows = ["QGC WPL 110"]
    home = [0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, float(p.lat[0]), float(p.lon[0]), 0.0, 1]
    rows.append("\t".join(map(_num, home)))
    for n, k in enumerate(p.keep):
        cmd = MAV_CMD_NAV_TAKEOFF if n == 0 else MAV_CMD_NAV_WAYPOINT
        item = [n + 1, 0, MAV_FRAME_GLOBAL_RELATIVE_ALT, cmd, 0, 0, 0, 0, float(p.lat[k]), float(p.lon[k]),
                p.altitude, 1]
        rows.append("\t".join(map(_num, item)))
    return "\n".join(rows) + "\n"


def _num(v) -> str:
    return repr(float(v)) if isinstance(v, float) else str(v)


def _kml(plans: list[FlightPlan], title: str) -> str:
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:gx="http://www.google.com/kml/ext/2.2">',
           f"<Document><name>{escape(title)}</name>"]
    for p in plans:
        if p.epoch is not None:  # a timestamped track: Google Earth's time slider plays it
            out.append(f"<Placemark><name>{p.name} flown</name><description>flown track, every control step (UTC)"
                       "</description><gx:Track><altitudeMode>relativeToGround</altitudeMode>")
            out += [f"<when>{p.when(k)}</when>" for k in range(len(p.t))]
            out += [f"<gx:coord>{p.lon[k]:.7f} {p.lat[k]:.7f} {p.altitude:g}</gx:coord>" for k in range(len(p.t))]
            out.append("</gx:Track></Placemark>")
        else:  # no loss time (mission.loss_time): no clock to stamp the track with
            coords = " ".join(f"{p.lon[k]:.7f},{p.lat[k]:.7f},{p.altitude:g}" for k in range(len(p.t)))
            out.append(f"<Placemark><name>{p.name} flown</name><description>flown track, every control step, "
                       f"t = {p.t[0]:g} .. {p.t[-1]:g} s from the loss (no mission.loss_time: no clock times)"
                       f"</description><LineString><altitudeMode>relativeToGround</altitudeMode><coordinates>"
                       f"{coords}</coordinates></LineString></Placemark>")
        coords = " ".join(f"{p.lon[k]:.7f},{p.lat[k]:.7f},{p.altitude:g}" for k in p.keep)
        out.append(f"<Placemark><name>{p.name} waypoints</name><description>waypoints within {p.bound:.1f} m of the "
                   f"flown path</description><LineString><altitudeMode>relativeToGround</altitudeMode>"
                   f"<coordinates>{coords}</coordinates></LineString></Placemark>")
    out.append("</Document></kml>")
    return "\n".join(out) + "\n"


def _gpx(plans: list[FlightPlan], title: str) -> str:
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<gpx version="1.1" creator="ergosearch" xmlns="http://www.topografix.com/GPX/1/1">',
           f"<metadata><name>{escape(title)}</name></metadata>"]
    for p in plans:
        out.append(f"<rte><name>{p.name} waypoints</name>")
        out += [f'<rtept lat="{p.lat[k]:.7f}" lon="{p.lon[k]:.7f}"><ele>{p.altitude:g}</ele></rtept>' for k in p.keep]
        out.append(f"</rte><trk><name>{p.name} flown</name><trkseg>")
        for k in range(len(p.t)):
            w = p.when(k)
            out.append(f'<trkpt lat="{p.lat[k]:.7f}" lon="{p.lon[k]:.7f}"><ele>{p.altitude:g}</ele>'
                       + (f"<time>{w}</time>" if w is not None else "") + "</trkpt>")
        out.append("</trkseg></trk>")
    out.append("</gpx>")
    return "\n".join(out) + "\n"


def check_eps(eps: float) -> float:
    """The waypoint tolerance (m), if it is a number > 0 (ValueError naming --tolerance otherwise)."""
    if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
        raise ValueError(f"--tolerance: the waypoint tolerance must be a number of metres > 0, got {eps:g}")
    return float(eps)


def check_plans_folder(folder: Path) -> None:
    """Refuse (CaseFileError naming it) a plans folder ergosearch may not write into: a link, a file."""
    if folder.is_symlink() or (os.path.lexists(folder) and not folder.is_dir()):
        raise CaseFileError(f"{folder}: {'a link' if folder.is_symlink() else 'a file'}, not the folder of flight "
                            "plans ergosearch writes: move it away")


def write_flight_plans(case_path: str | Path, out: str | Path | None = None, eps: float = DEFAULT_EPS) -> list[Path]:
    """Write the flight plans of a run into `out` (default CASE/postProcessing/plans), replacing the
    plan files of an earlier run there; returns the paths."""
    check_eps(eps)
    c = geographic_case(case_path)
    plans = flight_plans(case_path, eps)
    folder = Path(out) if out is not None else c.layout.plans
    check_plans_folder(folder)
    title = f"{c.settings['name']}: flights" + (f" (loss of the targets {iso(c.epoch)})" if c.epoch is not None else "")
    texts = {}
    for p in plans:
        texts[f"{p.name}.plan"] = json.dumps(_qgc_plan(p), indent=1)
        texts[f"{p.name}.waypoints"] = _waypoints(p)
    texts["flights.kml"] = _kml(plans, title)
    texts["flights.gpx"] = _gpx(plans, title)
    folder.parent.mkdir(parents=True, exist_ok=True)
    stage = folder.parent / f".{folder.name}.tmp-{os.getpid()}"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    try:
        for name, text in texts.items():
            with open(stage / name, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        _swap_in(stage, folder, set(texts))
    except OSError as exc:
        raise CaseFileError(f"{folder}: the flight plans cannot be written ({exc.strerror or exc}); the earlier "
                            "ones are kept") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return [folder / name for name in texts]


def _swap_in(stage: Path, folder: Path, names: set[str]) -> None:
    """Put the staged plans in place of the earlier ones: the folders swapped when `folder` holds
    only ergosearch's plan files, else file by file, the other files kept."""
    if not os.path.lexists(folder):
        os.rename(stage, folder)
        return
    entries = list(folder.iterdir())
    if all(e.is_file() and not e.is_symlink() and (is_plan_file(e.name) or is_temporary(e.name)) for e in entries):
        exchange(stage, folder)  # the earlier plans are now in `stage`, removed by the caller
        return
    for name in sorted(names):
        os.replace(stage / name, folder / name)
    for e in entries:
        if e.name not in names and is_plan_file(e.name) and e.is_file() and not e.is_symlink():
            e.unlink()
