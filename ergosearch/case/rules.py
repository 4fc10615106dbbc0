# SPDX-License-Identifier: GPL-3.0-or-later
"""Rules derived from the set-up, each in one place: the water domain, the target areas in metres,
the diffusion D of a set-up, and the mission's base.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely

from ergosearch.domain.geojson import area_from_mapping
from ergosearch.domain.geometry import Domain, Projection, geojson_domain, rectangle_domain

__all__ = ["domain_from_settings", "areas_in_metres", "diffusion", "resolve_base", "default_base",
           "mission_base", "takes_off_from_base"]


def domain_from_settings(s: dict, folder: Path, coastline: str | None = None) -> Domain:
    """The water domain the set-up describes; `folder` holds the coastline file of a geojson domain
    (`coastline`, default domain.coastline)."""
    d = s["domain"]
    if d["kind"] == "rectangle":
        return rectangle_domain(d["size"][0], d["size"][1], d["obstacles"], origin=tuple(d["origin"]))
    return geojson_domain(folder / (coastline or d["coastline"]), tuple(d["bbox"]), crs=d["crs"])


def areas_in_metres(s: dict, projection: Projection) -> list[dict]:
    """The target areas with their centres and polygons in metres (converted from lon/lat if so set).
    An area given as a GeoJSON geometry (lon/lat, whatever targets.coordinates says) gets its
    projected geometry under "shape"."""
    areas = [dict(a) for a in s["targets"]["areas"]]
    for i, a in enumerate(areas):
        if a.get("geojson") is not None:
            a["shape"] = projection.transform_geometry(area_from_mapping(a["geojson"], f"targets.areas.{i}.geojson"))
    if s["targets"]["coordinates"] == "lonlat":
        for a in areas:
            if a["centre"] is not None:
                x, y = projection.to_xy(np.array([a["centre"][0]]), np.array([a["centre"][1]]))
                a["centre"] = [float(x[0]), float(y[0])]
            if a["polygon"] is not None:
                p = np.asarray(a["polygon"])
                x, y = projection.to_xy(p[:, 0], p[:, 1])
                a["polygon"] = np.column_stack([x, y]).tolist()
    return areas


def diffusion(s: dict) -> float:
    """D (m^2/s) from the set-up: D if given, else e^2 / (2 t) from a drift error e after a time t, else 0."""
    if s["transport"]["D"] is not None:
        return float(s["transport"]["D"])
    de = s["transport"]["drift_error"]
    if de is not None:
        return float(de["e"]) ** 2 / (2.0 * float(de["t"]))
    return 0.0


def resolve_base(base: list[float] | None, domain: Domain, lonlat: bool, coast_tolerance: float,
                 where: str = "mission.base") -> tuple[float, float] | None:
    """The base in metres (case frame), checked: inside the domain box, and in the water or on the
    coast (on land within `coast_tolerance` m of the water). `lonlat`: the base is given in degrees.
    Raises ValueError naming `where` otherwise."""
    if base is None:
        return None
    bx, by = float(base[0]), float(base[1])
    if lonlat:
        x, y = domain.projection.to_xy(np.array([bx]), np.array([by]))
        xy = (float(x[0]), float(y[0]))
        shown = f"[{bx:g}, {by:g}] (lon, lat)"
    else:
        xy = (bx, by)
        shown = f"[{bx:g}, {by:g}] m"
    p = shapely.Point(xy)
    if not domain.outer.buffer(domain.tolerance).contains(p):
        x0, y0, x1, y1 = domain.outer.bounds
        raise ValueError(f"{where}: {shown} is outside the domain (x {x0:.0f}..{x1:.0f} m, y {y0:.0f}..{y1:.0f} m "
                         "in the case frame)")
    gap = float(domain.water.distance(p))
    if gap > coast_tolerance:
        raise ValueError(f"{where}: {shown} is on land, {gap:.0f} m from the water; a base must be in the water "
                         f"or on the coast (within {coast_tolerance:.0f} m of it)")
    return xy


def default_base(domain: Domain) -> tuple[float, float]:
    """The base where the set-up names none (m, case frame): mid-width, a tenth of the height up."""
    x0, y0, x1, y1 = domain.water.bounds
    return 0.5 * (x0 + x1), y0 + 0.1 * (y1 - y0)


def mission_base(s: dict, domain: Domain) -> tuple[float, float]:
    """The base of a set-up (m, case frame): mission.base checked by `resolve_base`, else `default_base`."""
    tol = 2 * float(s["agents"]["min_turn_radius"]) + float(s["agents"]["clearance"])
    base = resolve_base(s["mission"]["base"], domain, s["domain"]["kind"] == "geojson", tol)
    return base if base is not None else default_base(domain)


def takes_off_from_base(s: dict) -> bool:
    """Whether the agents use a base: one is set (mission.base), or they take off from the default one
    (no agents.start). With start states and no base, the default base is only the mission's fallback."""
    return s["mission"]["base"] is not None or s["agents"]["start"] is None
