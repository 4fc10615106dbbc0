# SPDX-License-Identifier: GPL-3.0-or-later
"""Scenario domains: 2-D water polygons in metres with named boundary patches.

Two constructors are provided: :func:`rectangle_domain` (a plain metric box
with polygonal obstacles, e.g. the ``cavity`` case) and :func:`geojson_domain`
(a lon/lat box cut out of a coastline file and projected, e.g. ``unije``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyproj
import shapely
from shapely.geometry.polygon import orient

from ergosearch.domain.geojson import polygons_of, read_land

LONLAT_CRS = "EPSG:4326"
BOX_EDGE_POINTS = 200  # points per bbox edge when densifying in lon/lat
LAND_MARGIN = 0.02  # solids are kept this fraction of the box size beyond the box


@dataclass(frozen=True)
class Domain:
    """A 2-D water domain in metres."""

    water: shapely.Polygon  # the water, metres (holes = islands/obstacles)
    outer: shapely.Polygon  # the outer box (its boundary is `outer_patch`)
    outer_patch: str  # "walls" (cavity) or "openSea" (unije)
    outer_is_wall: bool  # True for cavity walls, False for open sea
    solids: tuple[tuple[str, shapely.MultiPolygon], ...]  # named solid regions
    crs: str | None  # e.g. "EPSG:32633"; None for a plain metric domain

    @property
    def tolerance(self) -> float:
        """Distance (m) below which a point counts as lying on the outer box boundary."""
        x0, y0, x1, y1 = self.outer.bounds
        scale = max(x1 - x0, y1 - y0, abs(x0), abs(x1), abs(y0), abs(y1))
        return 1e-9 * scale

    @property
    def patch_names(self) -> tuple[str, ...]:
        """All patch names: the outer patch first, then the solids in order."""
        return (self.outer_patch,) + tuple(name for name, _ in self.solids)

    @property
    def projection(self) -> Projection:
        """The lon/lat <-> metres projection of this domain (identity if crs is None)."""
        return Projection(self.crs)

    def classify_outside(self, xy: np.ndarray) -> np.ndarray:
        """Patch names (object array, shape (N,)) for points (N,2) in metres outside the water.

        A point inside (or on the boundary of) a solid takes that solid's name; a
        point outside the outer box takes `outer_patch`; a point inside the box but
        in neither (e.g. a small water pocket cut off from the main water) takes
        the name of the nearest solid.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x, y = xy[:, 0], xy[:, 1]
        names = np.full(len(xy), self.outer_patch, dtype=object)
        done = np.zeros(len(xy), dtype=bool)
        for name, geom in self.solids:
            hit = ~done & shapely.intersects_xy(geom, x, y)
            names[hit] = name
            done |= hit
        inside = ~done & shapely.contains_xy(self.outer, x, y)
        solids = [(n, g) for n, g in self.solids if not g.is_empty]
        if inside.any() and solids:
            pts = shapely.points(xy[inside])
            dist = np.stack([shapely.distance(pts, g) for _, g in solids])
            names[inside] = np.array([n for n, _ in solids], dtype=object)[dist.argmin(axis=0)]
        return names

    def boundary_rings(self) -> list[list[tuple[str, np.ndarray]]]:
        """The water boundary ring by ring (exterior first), each as named polylines.

        Polylines of one ring follow each other (last point of one = first point of
        the next) with the water on the left; a ring with a single name is one
        closed polyline (first point = last point).
        """
        rings = [self.water.exterior, *self.water.interiors]
        return [self._ring_pieces(np.asarray(r.coords)) for r in rings]

    def boundary_segments(self) -> list[tuple[str, np.ndarray]]:
        """The water boundary as named polylines [(patch_name, (K,2) array in m), ...].

        A piece lying on the outer box boundary (within `tolerance`) is
        `outer_patch`; other pieces take the name of the nearest solid.
        """
        return [piece for ring in self.boundary_rings() for piece in ring]

    def _edge_labels(self, coords: np.ndarray) -> np.ndarray:
        """Patch name of each edge of a closed ring (K+1,2) -> (K,) object array."""
        a, b = coords[:-1], coords[1:]
        box = self.outer.boundary
        tol = self.tolerance
        on_box = np.ones(len(a), dtype=bool)
        for p in (a, b, 0.5 * (a + b)):
            on_box &= shapely.distance(shapely.points(p), box) <= tol
        labels = np.full(len(a), self.outer_patch, dtype=object)
        solids = [(n, g) for n, g in self.solids if not g.is_empty]
        off = ~on_box
        if off.any() and solids:
            mid = shapely.points(0.5 * (a[off] + b[off]))
            dist = np.stack([shapely.distance(mid, g) for _, g in solids])
            labels[off] = np.array([n for n, _ in solids], dtype=object)[dist.argmin(axis=0)]
        return labels

    def _ring_pieces(self, coords: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """Split one closed ring (K+1,2) into runs of edges with the same patch name."""
        labels = self._edge_labels(coords)
        k = len(labels)
        change = np.flatnonzero(labels != np.roll(labels, 1))
        if len(change) == 0:
            return [(str(labels[0]), coords.copy())]
        start = int(change[0])
        order = (np.arange(k + 1) + start) % k  # vertex indices, closed
        verts, labels = coords[:-1][order], labels[order[:-1]]
        cuts = np.flatnonzero(labels[1:] != labels[:-1]) + 1
        bounds = [0, *cuts.tolist(), k]
        return [
            (str(labels[i0]), verts[i0 : i1 + 1].copy()) for i0, i1 in zip(bounds[:-1], bounds[1:])
        ]


class Projection:
    """Lon/lat (degrees, WGS84) <-> x/y (metres) in `crs`; identity when crs is None."""

    def __init__(self, crs: str | None):
        self.crs = crs
        if crs is None:
            self._fwd = self._inv = None
        else:
            try:
                ref = pyproj.CRS.from_user_input(crs)
            except pyproj.exceptions.CRSError as exc:
                raise ValueError(f"domain.crs: {crs!r} is not a coordinate reference system pyproj knows "
                                 f"({str(exc).splitlines()[0]})") from None
            if not ref.is_projected or any(a.unit_name not in ("metre", "meter") for a in ref.axis_info):
                raise ValueError(f"domain.crs: {crs!r} ({ref.name}) is not a projected CRS in metres; the domain "
                                 "needs one, e.g. its UTM zone (EPSG:32633 for 12-18 deg E, north)")
            self._fwd = pyproj.Transformer.from_crs(LONLAT_CRS, ref, always_xy=True)
            self._inv = pyproj.Transformer.from_crs(ref, LONLAT_CRS, always_xy=True)

    def to_xy(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        """Project lon/lat (deg) to x/y (m)."""
        if self._fwd is None:
            return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)
        x, y = self._fwd.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_lonlat(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Unproject x/y (m) to lon/lat (deg)."""
        if self._inv is None:
            return np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        lon, lat = self._inv.transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)

    def vectors_to_xy(self, lon, lat, east, north) -> tuple[np.ndarray, np.ndarray]:
        """Vectors given by their eastward and northward components at lon/lat (deg), e.g. a current
        in m/s over the ground, as x/y components in the case frame: the projection's Jacobian
        applied to them, so they turn with the grid convergence and stretch with the scale factor
        (a velocity in m/s of the case frame). Identity when crs is None. The Jacobian is a
        central difference over +-1e-4 deg with the WGS84 ellipsoid's radii of curvature
        (relative error ~1e-11)."""
        east, north = np.asarray(east, dtype=float), np.asarray(north, dtype=float)
        if self._fwd is None:
            return east.copy(), north.copy()
        lon, lat = np.broadcast_arrays(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        d = 1e-4
        a, f = 6378137.0, 1.0 / 298.257223563
        e2 = f * (2.0 - f)
        s2 = np.sin(np.radians(lat)) ** 2
        n_rad = a / np.sqrt(1.0 - e2 * s2)                 # prime vertical radius of curvature, m
        m_rad = a * (1.0 - e2) / (1.0 - e2 * s2) ** 1.5     # meridional radius of curvature, m
        step = np.radians(2.0 * d)
        xe1, ye1 = self.to_xy(lon + d, lat)
        xe0, ye0 = self.to_xy(lon - d, lat)
        xn1, yn1 = self.to_xy(lon, lat + d)
        xn0, yn0 = self.to_xy(lon, lat - d)
        ge = n_rad * np.cos(np.radians(lat)) * step         # ground metres of the east step
        gn = m_rad * step                                   # ground metres of the north step
        vx = (xe1 - xe0) / ge * east + (xn1 - xn0) / gn * north
        vy = (ye1 - ye0) / ge * east + (yn1 - yn0) / gn * north
        return vx, vy

    def transform_geometry(self, geom, inverse: bool = False):
        """Apply the projection (or its inverse) to every vertex of a shapely geometry."""

        def func(c: np.ndarray) -> np.ndarray:
            f = self.to_lonlat if inverse else self.to_xy
            return np.column_stack(f(c[:, 0], c[:, 1]))

        return shapely.transform(geom, func)


def _multipolygon(geom) -> shapely.MultiPolygon:
    """Any polygonal geometry as a MultiPolygon (possibly empty)."""
    return shapely.MultiPolygon(polygons_of(geom))


def rectangle_domain(
    width: float,
    height: float,
    obstacles: Sequence[Sequence[tuple[float, float]]] = (),
    origin: tuple[float, float] = (0.0, 0.0),
) -> Domain:
    """A width x height (m) box at `origin` with wall boundary "walls" minus polygonal obstacles."""
    if not (np.isfinite(width) and np.isfinite(height) and width > 0 and height > 0):
        raise ValueError(f"rectangle_domain: width and height must be positive, got {width}, {height}")
    x0, y0 = float(origin[0]), float(origin[1])
    outer = orient(shapely.box(x0, y0, x0 + width, y0 + height), 1.0)
    polys = []
    for i, pts in enumerate(obstacles):
        pts = np.asarray(pts, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError(f"obstacle {i}: needs at least 3 (x, y) vertices")
        poly = shapely.Polygon(pts)
        if not poly.is_valid or poly.area <= 0:
            raise ValueError(f"obstacle {i}: not a valid polygon ({shapely.is_valid_reason(poly)})")
        if not outer.covers(poly):
            raise ValueError(f"obstacle {i}: lies (partly) outside the {width} x {height} rectangle")
        polys.append(poly)
    land = shapely.union_all(polys) if polys else shapely.MultiPolygon()
    water = polygons_of(outer.difference(land))
    if not water:
        raise ValueError("rectangle_domain: the obstacles cover the whole rectangle")
    if len(water) > 1:
        raise ValueError("rectangle_domain: the obstacles split the water into disconnected parts")
    solids = (("obstacle", _multipolygon(land)),) if polys else ()
    return Domain(
        water=orient(water[0], 1.0),
        outer=outer,
        outer_patch="walls",
        outer_is_wall=True,
        solids=solids,
        crs=None,
    )


def lonlat_box(bbox_lonlat: tuple[float, float, float, float], n: int = BOX_EDGE_POINTS) -> np.ndarray:
    """Counter-clockwise ring (4n,2) of the lon/lat box (lon0, lat0, lon1, lat1), n points per edge."""
    lon0, lat0, lon1, lat1 = bbox_lonlat
    t = np.linspace(0.0, 1.0, n, endpoint=False)
    lon = np.concatenate([lon0 + (lon1 - lon0) * t, np.full(n, lon1), lon1 - (lon1 - lon0) * t, np.full(n, lon0)])
    lat = np.concatenate([np.full(n, lat0), lat0 + (lat1 - lat0) * t, np.full(n, lat1), lat1 - (lat1 - lat0) * t])
    return np.column_stack([lon, lat])


def geojson_domain(
    path: str | Path,
    bbox_lonlat: tuple[float, float, float, float],
    crs: str = "EPSG:32633",
) -> Domain:
    """The sea inside the lon/lat box (lon0, lat0, lon1, lat1), deg, projected to `crs` (m).

    Land polygons come from a GeoJSON file; water = box minus land, largest
    connected part. Box edges are patch "openSea", the coastline "coast".
    """
    path = Path(path)
    lon0, lat0, lon1, lat1 = (float(v) for v in bbox_lonlat)
    if not (-180 <= lon0 < lon1 <= 180 and -90 <= lat0 < lat1 <= 90):
        raise ValueError(f"{path}: bad lon/lat box {bbox_lonlat}: need lon0 < lon1, lat0 < lat1")
    land_ll = read_land(path)
    proj = Projection(crs)
    outer = orient(shapely.Polygon(np.column_stack(proj.to_xy(*lonlat_box(bbox_lonlat).T))), 1.0)
    dlon, dlat = max(0.1 * (lon1 - lon0), 0.01), max(0.1 * (lat1 - lat0), 0.01)
    near = [shapely.clip_by_rect(p, lon0 - dlon, lat0 - dlat, lon1 + dlon, lat1 + dlat) for p in land_ll]
    near = [p for p in near if not p.is_empty]
    land = shapely.union_all([proj.transform_geometry(p) for p in near]) if near else shapely.MultiPolygon()
    x0, y0, x1, y1 = outer.bounds
    grown = outer.buffer(LAND_MARGIN * max(x1 - x0, y1 - y0), join_style="mitre")
    parts = polygons_of(outer.difference(land))
    if not parts:
        raise ValueError(f"{path}: the box lon [{lon0}, {lon1}] lat [{lat0}, {lat1}] holds no water")
    water = max(parts, key=lambda p: p.area)
    return Domain(
        water=orient(water, 1.0),
        outer=outer,
        outer_patch="openSea",
        outer_is_wall=False,
        solids=(("coast", _multipolygon(land.intersection(grown))),),
        crs=crs,
    )
