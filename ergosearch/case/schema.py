# SPDX-License-Identifier: GPL-3.0-or-later
"""The schema of the search set-up (`constant/search.yaml`): every key with its kind, default, unit,
range and documentation (docs/case-format.md's key table is made from it by `make docs`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

__all__ = ["Key", "Items", "SCHEMA", "describe", "keys_table"]


@dataclass(frozen=True)
class Key:
    """One set-up key. `kind`: 'float', 'int', 'str', 'bool', 'point' (two numbers),
    'polygon' (list of points), 'time' (ISO 8601 date-time, kept as UTC text), 'place' (a point,
    or the path of a GeoJSON file holding a Point), 'any'."""

    kind: str
    default: Any
    doc: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    open_min: bool = False  # min excluded
    choices: tuple | None = None
    nullable: bool = False


@dataclass(frozen=True)
class Items:
    """A list of sub-sections, each validated against `schema`."""

    schema: dict
    default: list
    doc: str


def _num(doc, default, unit="", **kw):
    return Key("float", default, doc, unit, **kw)


SCHEMA: dict[str, Any] = {
    "name": Key("str", "case", "A name for the scenario (shown in reports)."),
    "domain": {
        "kind": Key("str", "rectangle", "How the water is described.", choices=("rectangle", "geojson")),
        "size": Key("point", [1.0, 1.0], "rectangle: width and height.", "m"),
        "origin": Key("point", [0.0, 0.0], "rectangle: lower-left corner.", "m"),
        "obstacles": Key("any", [], "rectangle: obstacle polygons, each a list of [x, y] corners.", "m"),
        "coastline": Key("str", "coastline.geojson",
                         "geojson: land polygons (WGS84 lon/lat): a template file, or the path of your own GeoJSON; "
                         "init copies it into constant/."),
        "bbox": Key("any", None, "geojson: the search box [lon_min, lat_min, lon_max, lat_max]; its edges are open sea.",
                    "deg", nullable=True),
        "crs": Key("str", "EPSG:32633", "geojson: the metric projection the case works in (pyproj CRS string)."),
    },
    "mesh": {
        "fvm_cell_size": _num("Edge of the square finite-volume cells (transport of m).", 0.004, "m", min=0, open_min=True),
        "fem_size": _num("Target edge length of the FEM triangles (HEDAC potential).", 0.0105, "m", min=0, open_min=True),
    },
    "flow": {
        "kind": Key("str", "cavity", "How init makes the flow: 'simplefoam' (the paper's cavity flow: simpleFoam, "
                    "k-omega SST, lid 2e-2 m/s, Re 2e4, computed by real OpenFOAM and shipped with the cavity "
                    "template, interpolated onto the case's mesh), 'cavity' (lid-driven Stokes flow around the "
                    "obstacles), 'channel' (transient potential flow through the open sea), 'netcdf' (the current "
                    "of a CF-netCDF file, flow.file), 'none' (still water).",
                    choices=("simplefoam", "cavity", "channel", "netcdf", "none")),
        "file": Key("str", None, "netcdf: CF-netCDF file of the surface current (eastward/northward_sea_water_velocity "
                    "or Copernicus uo/vo on a lon/lat grid); init copies it into constant/ and writes its times as "
                    "flow snapshots.", nullable=True),
        "project": Key("bool", True, "Project the face fluxes of the flow to be discretely divergence-free (the "
                       "cell imbalance before and after is reported); false uses the interpolated fluxes as they are."),
        "mean_speed": _num("simplefoam, cavity: area-mean speed the flow is scaled to.", 3e-4, "m/s", min=0),
        "speed": _num("channel: mean far-field speed of the current.", 0.15, "m/s", min=0),
        "max_speed": _num("channel: cap on the cell speeds (potential flow is singular at convex corners).", 0.4,
                          "m/s", min=0),
        "heading_start": _num("channel: far-field direction the current flows toward at t = 0 (clockwise from grid north).",
                              150.0, "deg", min=-360, max=360),
        "heading_end": _num("channel: far-field direction at the last snapshot.", 270.0, "deg", min=-360, max=360),
        "speed_variation": _num("channel: relative tidal modulation of the far-field speed (0 = steady speed).",
                                0.3, "", min=0, max=0.95),
        "duration": _num("channel: time covered by the flow snapshots.", 21600.0, "s", min=0, open_min=True),
        "snapshot_interval": _num("channel: time between flow snapshots.", 1800.0, "s", min=0, open_min=True),
        "scale": _num("Run-time multiplier of the case's flow (lambda sweeps scale w by it).", 1.0, "", min=0),
    },
    "leeway": {
        "object": Key("str", None, "Leeway object class (the Leeway table of Allen & Plourde 1999 / Allen 2005, as "
                      "OpenDrift tabulates it: PIW-1 person in the water, LIFE-RAFT-DB-10 life raft, ...; "
                      "`ergosearch leeway` lists them): the targets drift with the current plus their own leeway "
                      "in the wind, and m as the ensemble's members (each with its own leeway; leeway.classes), "
                      "whose spread grows as the ensemble's. null: the current alone (the paper).", nullable=True),
        "wind": Key("point", None, "A steady 10 m wind [east, north] (the velocity it blows toward; case frame x, y "
                    "for a rectangle domain).", "m/s", nullable=True),
        "wind_file": Key("str", None, "Instead of wind: a CF-netCDF file of the 10 m wind (eastward_wind / "
                         "northward_wind, or ERA5's u10 / v10, on a lon/lat grid, with or without time); init "
                         "copies it into constant/.", nullable=True),
        "jibe_probability": _num("Probability per hour that an object changes the side of the wind it drifts to.",
                                 0.04, "1/h", min=0, max=0.999),
        "classes": Key("int", 3, "m holds the objects' spread as members: by crosswind slope (the two sides, with "
                       "the jibes between them) and by this many classes of equal probability of the downwind and of "
                       "the crosswind error (classes x classes per slope); what the classes do not hold is a D that "
                       "grows as the spread does. 1: the slopes alone (D holds the rest, the mean of both axes). "
                       "Members cost one transport each.", min=1, max=6),
    },
    "transport": {
        "D": _num("Diffusion of m (drift uncertainty). init writes it to constant/transportProperties as DT, which "
                  "a run reads; `run --set transport.D=...` overrides it for that run. 0 (here or as DT): no compensation "
                  "at all, the leeway's spread included (m moves with the mean drift alone, the paper's 'without "
                  "compensation'). null: from drift_error.", None, "m^2/s", min=0, nullable=True),
        "drift_error": Key("any", None, "Used when D is null: {e: drift error per axis (m), t: after this time (s)}; "
                           "DT = e^2 / (2 t). Neither: D = 0.", nullable=True),
        "substeps": Key("int", None, "Transport substeps per control period, at least (more are taken where stability "
                        "needs them); null: the scheme's own, 10 for linear (the paper's) and 1 for weno5.",
                        min=1, max=10000, nullable=True),
        "scheme": Key("str", "auto", "Transport scheme of m: 'weno5' (finite volumes, fifth-order WENO-Z, SSP-RK3, "
                      "positive; needs a lattice of square cells, as the templates'), 'linear' (finite volumes, limited "
                      "linear upwind, Heun: OpenFOAM's linearUpwind, any polyMesh), 'particles' (weighted particles "
                      "along the flow, the method of characteristics: no numerical diffusion; lattices), 'auto' (weno5 "
                      "where the mesh allows it, else linear).",
                      choices=("auto", "weno5", "linear", "particles")),
        "particles_per_cell": Key("int", 4, "particles: particles per cell of m0 > 0 (a square number: k x k per cell).",
                                  min=1, max=10000),
    },
    "targets": {
        "count": Key("int", 1000, "Number of simulated targets.", min=1, max=10_000_000),
        "seed": Key("int", 1, "Seed of the targets' draws (positions, drift errors, detections).", min=0),
        "sigma": _num("Brownian drift error of each target per control step (standard deviation per axis).", 0.0, "m", min=0),
        "coordinates": Key("str", "xy", "Units of area centres and polygons: 'xy' (metres, case frame) or 'lonlat' "
                           "(WGS84 degrees, projected with domain.crs).", choices=("xy", "lonlat")),
        "source": Key("str", "areas", "Where m0 and the targets come from: 'areas' (targets.areas; a run draws the "
                      "targets from 0/m instead when the case's 0/m is not their density), 'm0' (the targets from the "
                      "case's 0/m, cell by cell) or 'opendrift' (the particles of an OpenDrift/Leeway trajectory "
                      "file, targets.file, at targets.time).", choices=("areas", "m0", "opendrift")),
        "file": Key("str", None, "opendrift: CF trajectory file (lon, lat by trajectory and time); init copies it "
                    "into constant/.", nullable=True),
        "time": Key("time", None, "opendrift: the time whose particles become the targets and m0 (ISO 8601, UTC); "
                    "null: mission.loss_time + mission.delay (the search start).", nullable=True),
        "bandwidth": _num("opendrift: kernel bandwidth of m0 (Gaussian, per axis); null: Silverman's rule per axis, "
                          "at least one FVM cell.", None, "m", min=0, open_min=True, nullable=True),
        "areas": Items({
            "kind": Key("str", "uniform", "'gaussian' (normal around centre) or 'uniform' (polygon, or disc).",
                        choices=("gaussian", "uniform")),
            "weight": _num("Share of m0 and of the targets in this area (weights are normalised).", 1.0, "", min=0,
                           open_min=True),
            "centre": Key("point", None, "gaussian / disc: centre.", "m or deg", nullable=True),
            "sigma": Key("point", None, "gaussian: standard deviations along x and y.", "m", nullable=True),
            "radius": _num("gaussian: truncation radius (0 = 3 sigma); uniform disc: radius.", 0.0, "m", min=0),
            "polygon": Key("polygon", None, "uniform: corners of the area.", "m or deg", nullable=True),
            "geojson": Key("any", None, "uniform: instead of polygon, the path of a GeoJSON file with a Polygon or "
                           "MultiPolygon (lon/lat); init stores the geometry it read here.", "deg", nullable=True),
        }, [], "The areas where the targets were lost: m0 is their mixture density, the targets are drawn from it."),
    },
    "agents": {
        "count": Key("int", 3, "Number of UAVs.", min=1, max=1000),
        "speed": _num("Constant flight speed v.", 0.015, "m/s", min=0, open_min=True),
        "min_turn_radius": _num("Minimal turning radius R_min (omega_max = v / R_min).", 0.01, "m", min=0, open_min=True),
        "clearance": _num("Clearance delta kept from coast, obstacles and other agents.", 0.01, "m", min=0),
        "start": Key("any", None, "Start states [[x, y, heading_deg], ...] (case frame, heading counter-clockwise from +x); "
                     "null: spread along the base or the domain's lower edge.", nullable=True),
        "sensor": {
            "kind": Key("str", "gaussian", "'gaussian' (circular, cavity) or 'camera' (rectangular footprint, Unije).",
                        choices=("gaussian", "camera")),
            "mu": _num("Detection probability in one flyover.", 0.8, "", min=0, max=1, open_min=True),
            "rate": Key("str", "paper", "How mu sets the sensing rate: 'paper' (-ln(1-mu)/t_c * mu, t_c the time the "
                        "agent needs to cross its footprint at agents.speed) or 'per_pass' (one straight pass "
                        "through the centre detects with probability exactly mu).", choices=("paper", "per_pass")),
            "sigma": _num("gaussian: standard deviation of the sensing rate.", 0.015, "m", min=0, open_min=True),
            "radius": _num("gaussian: detection radius (rate is zero beyond).", 0.015, "m", min=0, open_min=True),
            "width": _num("camera: footprint width (across the heading).", 160.0, "m", min=0, open_min=True),
            "length": _num("camera: footprint length (along the heading).", 90.0, "m", min=0, open_min=True),
        },
    },
    "control": {
        "dt": _num("Control period (sensing, potential, motion).", 0.2, "s", min=0, open_min=True),
        "alpha": _num("HEDAC alpha: global (large) versus local (small) exploration.", 0.05, "m^2", min=0, open_min=True),
        "potential": Key("str", "two_scale", "'two_scale': the HEDAC potential of control.alpha combined with a far "
                         "scale (control.far_alpha), so that probability beyond a few sqrt(alpha) still pulls the "
                         "agents; 'single': the paper's potential of control.alpha alone (see docs/case-format.md).",
                         choices=("two_scale", "single")),
        "far_alpha": _num("two_scale: the far scale of the potential; null: the water area of the domain (its "
                          "kernel then reaches across the whole domain).", None, "m^2", min=0, open_min=True,
                          nullable=True),
        "duration": _num("Search end time T (from the loss of the targets, t = 0).", 900.0, "s", min=0, open_min=True),
        "method": Key("str", "dynamic", "'dynamic' (m advected and diffused, the paper's) or 'static' (baseline).",
                      choices=("dynamic", "static")),
        "projection": Key("str", "nearest", "FVM cells to FEM nodes for the potential.",
                          choices=("nearest", "linear", "conservative")),
        "write_interval": _num("Time between written time directories (controlDict writeInterval).", 100.0, "s",
                               min=0, open_min=True),
    },
    "mission": {
        "delay": _num("Time from the loss of the targets to the start of the search.", 0.0, "s", min=0),
        "flights": Key("int", 1, "Number of flights (one battery each).", min=1, max=1000),
        "endurance": _num("Flight time of one battery; 0 = the whole search is one flight.", 0.0, "s", min=0),
        "break": _num("Time between flights (return, battery change).", 0.0, "s", min=0),
        "base": Key("place", None, "Take-off and landing point (domain coordinates: m, or lon/lat for geojson), "
                    "or the path of a GeoJSON file with a Point (lon/lat), which init reads into the point.",
                    "m or deg", nullable=True),
        "loss_time": Key("time", None, "When the targets were lost (t = 0), ISO 8601, UTC; null: the first time of "
                         "targets.file or flow.file (init writes it here) or, without files, unknown.", nullable=True),
        "altitude": _num("Flight altitude above the take-off point, for the flight plans (QGroundControl .plan, "
                         "MAVLink waypoints, KML, GPX); the search itself is planar.", 60.0, "m", min=0, open_min=True),
        "return_to_base": Key("bool", False, "Fly back so as to land within the endurance (searching on the way)."),
        "schedule": Key("any", None, "Instead of delay/flights/endurance/break: the flights as a list of "
                        "[take-off, landing] times from the loss of the targets.", "s"),
    },
}


def describe(key: Key) -> str:
    """What a key allows, in words (the messages and the key table say it)."""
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
                rows.append(f"| `{prefix}{name}` | {describe(spec)} | `{dflt}` | {spec.unit} | {spec.doc} |")

    walk(SCHEMA, "")
    return "\n".join(rows)
