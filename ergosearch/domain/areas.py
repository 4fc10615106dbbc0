"""Target areas: where the targets were lost. m0 is their mixture density; targets are drawn from it.

Each area is a mapping of the set-up (`targets.areas[i]`): a truncated normal ('gaussian':
centre, sigma per axis, truncation radius) or a uniform density ('uniform': polygon, or disc of
centre and radius; or a shapely geometry under "shape", from a GeoJSON file). Coordinates here
are metres in the case frame; lon/lat are converted by the caller. Every area is restricted to
the water, and carries the share `weight` of the total.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely import affinity

__all__ = ["area_density", "initial_density", "sample_targets"]


def _support(area: dict) -> shapely.Geometry:
    """The region where an area's density is non-zero (m)."""
    if area["kind"] == "gaussian":
        cx, cy = area["centre"]
        sx, sy = area["sigma"]
        r = area["radius"] if area["radius"] > 0 else None
        ell = affinity.scale(shapely.Point(0, 0).buffer(1.0, quad_segs=64), 3 * sx, 3 * sy)
        ell = affinity.translate(ell, cx, cy)
        return ell if r is None else ell.intersection(shapely.Point(cx, cy).buffer(r, quad_segs=64))
    if area.get("shape") is not None:  # a GeoJSON area, projected (case.areas_in_metres)
        return area["shape"]
    if area["polygon"] is not None:
        return shapely.Polygon(area["polygon"]).buffer(0)
    cx, cy = area["centre"]
    return shapely.Point(cx, cy).buffer(area["radius"], quad_segs=64)


def area_density(area: dict, xy: np.ndarray) -> np.ndarray:
    """Un-normalised density of one area at points (N,2) m: a Gaussian or 1 inside the support, 0 outside."""
    xy = np.asarray(xy, dtype=float)
    inside = shapely.contains_xy(_support(area), xy[:, 0], xy[:, 1])
    if area["kind"] == "gaussian":
        cx, cy = area["centre"]
        sx, sy = area["sigma"]
        val = np.exp(-0.5 * (((xy[:, 0] - cx) / sx) ** 2 + ((xy[:, 1] - cy) / sy) ** 2))
    else:
        val = np.ones(len(xy))
    return np.where(inside, val, 0.0)


def initial_density(areas: list[dict], xy: np.ndarray, cell_areas: np.ndarray,
                    where: str = "targets.areas") -> np.ndarray:
    """m0 at cell centres (N,2) m, 1/m^2, with sum(m0 * cell_areas) = 1 and each area holding its weight."""
    if not areas:
        raise ValueError(f"{where}: no target area is given; m0 needs at least one")
    weights = np.array([a["weight"] for a in areas], dtype=float)
    weights /= weights.sum()
    m0 = np.zeros(len(xy))
    for k, (area, w) in enumerate(zip(areas, weights)):
        rho = area_density(area, xy)
        mass = float(np.dot(rho, cell_areas))
        if mass <= 0:
            raise ValueError(f"{where}.{k}: the area holds no water cell (centre or polygon outside the water?)")
        m0 += w * rho / mass
    m0 /= float(np.dot(m0, cell_areas))  # remove the last round-off of the weights
    return m0


def sample_targets(areas: list[dict], n: int, water: shapely.Geometry, rng: np.random.Generator) -> np.ndarray:
    """Draw n target positions (n,2) m from the areas' mixture, restricted to the water.

    The counts per area follow the weights exactly (largest remainders), then each area is
    sampled by rejection from its own density."""
    weights = np.array([a["weight"] for a in areas], dtype=float)
    weights /= weights.sum()
    raw = weights * n
    counts = np.floor(raw).astype(int)
    rest = n - counts.sum()
    counts[np.argsort(-(raw - counts), kind="stable")[:rest]] += 1
    shapely.prepare(water)
    out = []
    for area, k in zip(areas, counts):
        got = np.zeros((0, 2))
        sup = _support(area)
        x0, y0, x1, y1 = sup.bounds
        tries = 0
        while len(got) < k:
            m = max(64, 4 * (k - len(got)))
            if area["kind"] == "gaussian":
                pts = rng.normal(area["centre"], area["sigma"], size=(m, 2))
            else:
                pts = rng.uniform((x0, y0), (x1, y1), size=(m, 2))
            ok = shapely.contains_xy(sup, pts[:, 0], pts[:, 1]) & shapely.contains_xy(water, pts[:, 0], pts[:, 1])
            got = np.vstack([got, pts[ok]])
            tries += 1
            if tries > 1000:
                raise ValueError("a target area has (almost) no water: no targets can be drawn from it")
        out.append(got[:k])
    return np.vstack(out) if out else np.zeros((0, 2))
