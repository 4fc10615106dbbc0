# SPDX-License-Identifier: GPL-3.0-or-later
"""Sea-surface currents from a CF-netCDF file (read here; put on the mesh by `physics.currents`).

What is read (with xarray, which decodes CF times, _FillValue and scale_factor/add_offset):

- the velocity pair, found by `standard_name` (`eastward_sea_water_velocity` /
  `northward_sea_water_velocity`, or their `surface_` forms) or else by the Copernicus Marine
  names `uo` / `vo`; each component must carry its units: a speed in the CF/UDUNITS forms (m s-1,
  m/s, m s**-1, cm s-1, cm/s, km h-1, knots, ...), converted to m/s; a velocity without units (a
  file of cm/s would be read as m/s) or with units that are not a speed is refused, naming the file
  and the variable (`speed_factor`);
- its lon/lat grid: 1-D coordinates named lon/lat or longitude/latitude, or carrying
  standard_name longitude/latitude, axis X/Y or units degrees_east/degrees_north (0..360
  longitudes are handled; descending axes are flipped);
- time, if the variable has it (without a time axis the current is steady); a depth axis (any
  of standard_name depth, axis Z, or the names depth/lev/z/deptht): the level nearest the
  surface (smallest |depth|) is taken; other axes must have length 1.

Refused, naming the file and the variable: velocities that are not numbers (strings), an empty
axis, a time axis with a time that is not set (NaT), repeated or out of order, or beyond what
datetime64[ns] holds (1678..2261), and a velocity pair without one finite value.

How `physics.currents.currents_on_mesh` puts it on the mesh: the cell centres (m, case frame) are unprojected
to lon/lat with the domain's Projection and the two components are interpolated bilinearly in
lon/lat. Land is NaN in such files. Where some of the four grid nodes around a cell are land,
the bilinear weights of the water nodes are renormalised to sum to 1 ("partial" cells); where
all four are land (a coast finer than the file's grid, e.g. a narrow channel) the cell takes the
value of the nearest water node ("nearest" cells); the counts are reported. The (east, north)
components are then turned into the case frame with the projection's Jacobian (grid convergence
and scale factor), giving cell velocities in m/s of the case frame. Every file time within the
mission becomes a flow snapshot at its time in seconds from the loss of the targets (the
`epoch`): from the last file time at or before t = 0 (replaced by a linear interpolation in
time at t = 0 if it is before) to the first at or after the end of the mission. The transport
interpolates linearly in time between snapshots.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ergosearch.domain.epoch import iso
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.netcdf import open_netcdf

__all__ = ["CurrentGrid", "read_currents", "sample_grid", "speed_factor", "EAST_NAMES", "NORTH_NAMES", "PAIR_NAMES",
           "TIME_TOL", "QUANTITIES", "SPEED_UNITS"]

EAST_NAMES = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity")
NORTH_NAMES = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity")
PAIR_NAMES = (("uo", "vo"),)
_LENGTHS = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0, "cm": 0.01, "centimeter": 0.01,
            "centimeters": 0.01, "centimetre": 0.01, "centimetres": 0.01, "mm": 0.001, "millimeter": 0.001,
            "millimeters": 0.001, "millimetre": 0.001, "millimetres": 0.001, "km": 1000.0, "kilometer": 1000.0,
            "kilometers": 1000.0, "kilometre": 1000.0, "kilometres": 1000.0}
_DURATIONS = {"s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "h": 3600.0, "hr": 3600.0, "hour": 3600.0,
              "hours": 3600.0}
_KNOT = 1852.0 / 3600.0  # the international knot, m/s
_WORDS = {"knot": _KNOT, "knots": _KNOT, "kn": _KNOT, "kt": _KNOT, "kts": _KNOT, "international_knot": _KNOT,
          "knot_international": _KNOT, "ms-1": 1.0, "mps": 1.0}
# "m s-1", "m.s-1", "m s^-1", "m s**-1", "meter second-1"; "m/s", "km / h"
_SPEED = re.compile(r"([a-z]+)\s*(?:/\s*([a-z]+)|(?:\s+|\.|\*)\s*([a-z]+)\s*(?:\^|\*\*)?\s*-\s*1)")
SPEED_UNITS = "m s-1, m/s, cm s-1, cm/s, km h-1, knots"  # some of the forms `speed_factor` takes, for messages
TIME_TOL = 1e-6  # s
# what a file of each quantity holds: (east standard names, north standard names, variable name pairs)
QUANTITIES = {"current": (EAST_NAMES, NORTH_NAMES, PAIR_NAMES),
              "wind": (("eastward_wind",), ("northward_wind",), (("u10", "v10"), ("eastward_wind", "northward_wind")))}


@dataclass
class CurrentGrid:
    """A current on a regular lon/lat grid: east, north (T, ny, nx) in m/s, NaN on land;
    lon (nx,), lat (ny,) ascending, deg; times (T,) datetime64[ns] UTC, or None (steady, T = 1)."""

    path: Path
    lon: np.ndarray
    lat: np.ndarray
    times: np.ndarray | None
    east: np.ndarray
    north: np.ndarray
    names: tuple[str, str]
    depth: float | None = None  # the level taken, m (None without a depth axis)
    filled: tuple = ()          # the file times without any valid value, filled in time from their neighbours


def _open(path: Path):
    return open_netcdf(path, "current file", "flow.file")


def _attr(var, name: str) -> str:
    return str(var.attrs.get(name, "")).strip()


def _is_lon(name: str, c) -> bool:
    return (name.lower() in ("lon", "longitude", "nav_lon") or _attr(c, "standard_name") == "longitude"
            or _attr(c, "axis").upper() == "X" or _attr(c, "units").lower() in ("degrees_east", "degree_east", "degrees_e"))


def _is_lat(name: str, c) -> bool:
    return (name.lower() in ("lat", "latitude", "nav_lat") or _attr(c, "standard_name") == "latitude"
            or _attr(c, "axis").upper() == "Y" or _attr(c, "units").lower() in ("degrees_north", "degree_north", "degrees_n"))


def _is_time(name: str, c) -> bool:
    return (np.issubdtype(c.dtype, np.datetime64) or _attr(c, "standard_name") == "time"
            or _attr(c, "axis").upper() == "T" or name.lower() in ("time", "t"))


def _is_depth(name: str, c) -> bool:
    return (_attr(c, "standard_name") in ("depth", "height", "altitude") or _attr(c, "axis").upper() == "Z"
            or name.lower() in ("depth", "lev", "level", "z", "deptht", "depthu", "depthv", "elevation")
            or _attr(c, "positive").lower() in ("up", "down"))


def _find_pair(ds, path: Path, quantity: str = "current") -> tuple[str, str]:
    east_names, north_names, pairs = QUANTITIES[quantity]
    by_sn = {_attr(ds[v], "standard_name"): v for v in ds.data_vars}
    for e, n in zip(east_names, north_names):
        if e in by_sn and n in by_sn:
            return by_sn[e], by_sn[n]
    for e, n in pairs:
        if e in ds.data_vars and n in ds.data_vars:
            return e, n
    looked = " / ".join(f"{e} + {n}" for e, n in zip(east_names, north_names))
    have = ", ".join(f"{v} ({_attr(ds[v], 'standard_name') or 'no standard_name'})" for v in ds.data_vars) or "none"
    raise CaseFileError(f"{path}: no recognisable {quantity} variables: looked for standard_name {looked}, or "
                        f"variables {' + '.join(pairs[0])}; the file has: {have}")


def _dim_coord(ds, dim: str):
    """The 1-D coordinate along a dimension: the dimension coordinate, or a coordinate on (dim,)."""
    if dim in ds.variables:
        return dim, ds[dim]
    for name, c in ds.variables.items():
        if c.dims == (dim,):
            return name, c
    return dim, None


def speed_factor(units: str) -> float | None:
    """The factor from a speed's units (a CF/UDUNITS string: m s-1, m/s, m s**-1, cm s-1, km h-1,
    knots, ...) to m/s; None if the string is not a speed of a length and a time unit known here."""
    u = " ".join(str(units).strip().lower().split())
    if u in _WORDS:
        return _WORDS[u]
    m = _SPEED.fullmatch(u)
    if m is None:
        return None
    length, duration = m.group(1), m.group(2) or m.group(3)
    if length in _LENGTHS and duration in _DURATIONS:
        return _LENGTHS[length] / _DURATIONS[duration]
    return None


def _units_factor(var, path: Path, name: str) -> float:
    """The factor to m/s of a velocity variable's units; a velocity without units, or with units that
    are not a speed, is refused (a file of cm/s is not to be read as m/s)."""
    u = _attr(var, "units")
    if not u:
        raise CaseFileError(f"{path}: variable {name} has no units attribute; a velocity in a file must say its units "
                            f"({SPEED_UNITS}, ...), else cm/s would be read as m/s: add them, e.g. "
                            f"ncatted -a units,{name},o,c,'m s-1' {path.name}")
    factor = speed_factor(u)
    if factor is None:
        raise CaseFileError(f"{path}: variable {name} has units {u!r}, not a speed; expected {SPEED_UNITS} "
                            "(converted to m/s)")
    return factor


NS_RANGE = (np.datetime64("1678-01-01T00:00:00", "s"), np.datetime64("2261-12-31T23:59:59", "s"))


def _decode_times(c, path: Path, name: str = "time") -> np.ndarray:
    """The times of a time axis as datetime64[ns]; refused if one is not set (NaT) or out of range."""
    vals = np.asarray(c.values)
    if vals.dtype == object:  # cftime dates of a non-standard calendar
        try:
            vals = np.array([np.datetime64(v.isoformat(), "s") for v in vals.ravel()])
        except Exception:
            pass
    if not np.issubdtype(vals.dtype, np.datetime64):
        units = _attr(c, "units")
        why = f"units {units!r}" if units else "no units attribute"
        raise CaseFileError(f"{path}: the time axis {name} could not be decoded as CF time ({why}); expected units "
                            "like 'seconds since 2026-07-14 00:00:00'")
    nat = np.flatnonzero(np.isnat(vals))
    if len(nat):
        raise CaseFileError(f"{path}: the time axis {name} has {len(nat)} time(s) that are not set (NaT, a fill value "
                            f"or NaN), the first at index {int(nat[0])}")
    lo, hi = NS_RANGE
    out = np.flatnonzero((vals < lo) | (vals > hi))
    if len(out):
        raise CaseFileError(f"{path}: the time axis {name} has {vals[out[0]]} at index {int(out[0])}, outside "
                            "1678..2261 (the dates datetime64[ns] holds)")
    return vals.astype("datetime64[ns]")


def read_currents(path: str | Path, quantity: str = "current") -> CurrentGrid:
    """Read a CF-netCDF current file into a CurrentGrid (see the module doc for what is recognised);
    quantity 'wind': a 10 m wind file the same way (eastward_wind / northward_wind, or u10 / v10)."""
    path = Path(path)
    ds = _open(path)
    try:
        return _read(ds, path, quantity)
    finally:
        ds.close()


def _check_pair(ve, vn, path: Path, ename: str, nname: str) -> None:
    """Refuse a velocity pair that is not numbers, not on the same axes, or with an empty axis."""
    for name, v in ((ename, ve), (nname, vn)):
        if v.dtype.kind not in "fiu":
            kind = "text" if v.dtype.kind in "SUO" else str(v.dtype)
            raise CaseFileError(f"{path}: variable {name} holds {kind} values, not numbers; a velocity must be a float "
                                "(or packed integer) variable")
    if ve.dims != vn.dims:
        raise CaseFileError(f"{path}: {ename} has dimensions {ve.dims} but {nname} has {vn.dims}")
    for dim in ve.dims:
        if ve.sizes[dim] == 0:
            raise CaseFileError(f"{path}: {ename} has no values along {dim!r} (an axis of length 0)")


def _axes(ds, ve, path: Path, ename: str) -> tuple[dict, dict, float | None]:
    """The roles of the velocity's dimensions: time, lon, lat (dim, coordinate); the index taken along
    the others (depth: the level nearest the surface; others of length 1); the depth taken."""
    roles: dict[str, tuple[str, object]] = {}
    sel: dict[str, int] = {}
    depth = None
    for dim in ve.dims:
        cname, c = _dim_coord(ds, dim)
        if c is not None and _is_time(cname, c) and "time" not in roles:
            roles["time"] = (dim, c)
        elif c is not None and _is_lon(cname, c) and "lon" not in roles:
            roles["lon"] = (dim, c)
        elif c is not None and _is_lat(cname, c) and "lat" not in roles:
            roles["lat"] = (dim, c)
        elif (c is not None and _is_depth(cname, c)) or ve.sizes[dim] == 1:
            k = 0
            if c is not None and ve.sizes[dim] > 1:
                if c.dtype.kind not in "fiu":
                    raise CaseFileError(f"{path}: the depth axis {cname} of {ename} holds {c.dtype} values, not numbers")
                z = np.abs(np.asarray(c.values, dtype=float))
                k = int(np.nanargmin(z)) if np.isfinite(z).any() else 0
                depth = float(np.asarray(c.values, dtype=float)[k])
            sel[dim] = k
        else:
            what = "" if c is not None else "; it has no coordinate variable"
            raise CaseFileError(f"{path}: {ename} has a dimension {dim!r} ({ve.sizes[dim]} values) that is neither "
                                f"time, longitude, latitude nor depth{what}")
    for role in ("lon", "lat"):
        if role not in roles:
            coords2d = [n for n, c in ds.variables.items() if c.ndim == 2 and (_is_lon(n, c) if role == "lon" else _is_lat(n, c))]
            extra = f" (2-D {coords2d[0]} found: curvilinear grids are not supported)" if coords2d else ""
            raise CaseFileError(f"{path}: {ename} has no 1-D {'longitude' if role == 'lon' else 'latitude'} axis "
                                f"(looked for lon/longitude, standard_name, axis, units){extra}; dims {ve.dims}")
    return roles, sel, depth


def _time_axis(roles: dict, path: Path) -> np.ndarray | None:
    """The file's times (T,) datetime64[ns], strictly increasing; None without a time axis."""
    if "time" not in roles:
        return None
    dim, c = roles["time"]
    times = _decode_times(c, path, dim)
    step = np.diff(times)
    same = np.flatnonzero(step == np.timedelta64(0, "ns"))
    if len(same):
        raise CaseFileError(f"{path}: the time axis {dim} has repeated times ({iso(times[same[0]])} at indices "
                            f"{int(same[0])} and {int(same[0]) + 1})")
    back = np.flatnonzero(step < np.timedelta64(0, "ns"))
    if len(back):
        k = int(back[0])
        raise CaseFileError(f"{path}: the time axis {dim} is not in increasing order ({iso(times[k + 1])} at index "
                            f"{k + 1} follows {iso(times[k])})")
    return times


def _lonlat(roles: dict, east: np.ndarray, north: np.ndarray, path: Path):
    """The ascending lon/lat axes and the velocities on them (descending axes flipped)."""
    lon = np.asarray(roles["lon"][1].values)
    lat = np.asarray(roles["lat"][1].values)
    for name, ax in (("longitude", lon), ("latitude", lat)):
        if ax.dtype.kind not in "fiu":
            kind = "text" if ax.dtype.kind in "SUO" else str(ax.dtype)
            raise CaseFileError(f"{path}: the {name} axis {roles[name[:3]][0]} holds {kind} values, not degrees")
    lon, lat = lon.astype(float), lat.astype(float)
    for name, ax in (("longitude", lon), ("latitude", lat)):
        if len(ax) < 2 or not np.all(np.isfinite(ax)):
            raise CaseFileError(f"{path}: the {name} axis needs at least 2 finite values, got {len(ax)}")
    if lon[0] > lon[-1]:
        lon, east, north = lon[::-1], east[..., ::-1], north[..., ::-1]
    if lat[0] > lat[-1]:
        lat, east, north = lat[::-1], east[..., ::-1, :], north[..., ::-1, :]
    if np.any(np.diff(lon) <= 0) or np.any(np.diff(lat) <= 0):
        raise CaseFileError(f"{path}: the longitude and latitude axes must be strictly monotonic")
    return lon, lat, east, north


def _read(ds, path: Path, quantity: str = "current") -> CurrentGrid:
    ename, nname = _find_pair(ds, path, quantity)
    ve, vn = ds[ename], ds[nname]
    _check_pair(ve, vn, path, ename, nname)
    factor_e, factor_n = _units_factor(ve, path, ename), _units_factor(vn, path, nname)
    roles, sel, depth = _axes(ds, ve, path, ename)
    times = _time_axis(roles, path)
    order = [d for d in (roles.get("time", (None,))[0], roles["lat"][0], roles["lon"][0]) if d is not None]
    east = np.asarray(ve.isel(sel).transpose(*order).values, dtype=float) * factor_e
    north = np.asarray(vn.isel(sel).transpose(*order).values, dtype=float) * factor_n
    if times is None:
        east, north = east[None], north[None]
    lon, lat, east, north = _lonlat(roles, east, north, path)
    bad = ~np.isfinite(east) | ~np.isfinite(north) | (np.abs(east) > 100) | (np.abs(north) > 100)
    if bad.all():
        raise CaseFileError(f"{path}: {ename}/{nname} hold no valid value (every one is NaN, a fill value or beyond "
                            "100 m/s)")
    east[bad] = np.nan
    north[bad] = np.nan
    filled = _fill_gaps(east, north, times, path, (ename, nname)) if times is not None else ()
    return CurrentGrid(path=path, lon=lon, lat=lat, times=times, east=np.ascontiguousarray(east),
                       north=np.ascontiguousarray(north), names=(ename, nname), depth=depth, filled=filled)


def _fill_gaps(east: np.ndarray, north: np.ndarray, times: np.ndarray, path: Path, names) -> tuple:
    """File times with no valid value at all (an HF-radar hour that failed) are filled in place by
    linear interpolation in time between the nearest valid times before and after, node by node
    (where both have a value); returns the times filled. A gap at either end has no neighbour: left
    empty (a mission that needs it is refused there, naming the time)."""
    empty = [k for k in range(len(times)) if not (np.isfinite(east[k]) & np.isfinite(north[k])).any()]
    valid = [k for k in range(len(times)) if k not in set(empty)]
    filled = []
    for k in empty:
        before = [v for v in valid if v < k]
        after = [v for v in valid if v > k]
        if not before or not after:
            continue
        a, b = before[-1], after[0]
        w = float((times[k] - times[a]) / (times[b] - times[a]))
        for arr in (east, north):
            arr[k] = (1 - w) * arr[a] + w * arr[b]  # NaN where either neighbour is land or missing
        filled.append(iso(times[k]))
    return tuple(filled)


def _grid_lon(grid: CurrentGrid, lon: np.ndarray) -> np.ndarray:
    """Query longitudes in the file's convention (-180..180 or 0..360)."""
    lon = np.asarray(lon, dtype=float)
    if grid.lon[-1] > 180.0:
        return np.where(lon < grid.lon[0], lon + 360.0, lon)
    return np.where(lon > 180.0, lon - 360.0, lon)


def sample_grid(grid: CurrentGrid, lon: np.ndarray, lat: np.ndarray, steps: np.ndarray | None = None,
                where: str = "the domain") -> tuple[np.ndarray, np.ndarray, int, int]:
    """East and north (S, N) m/s of the grid's time steps `steps` (default all) at points lon/lat (N,)
    deg: bilinear, over the water nodes only (renormalised), nearest water node where all four are
    land. Returns east, north, the number of points with some and with only land nodes around
    (worst over the steps). Points up to half a grid cell outside the outer nodes take the edge's
    values; raises CaseFileError if a point is further outside the grid."""
    qlon, qlat = _grid_lon(grid, lon), np.asarray(lat, dtype=float)
    gl, gp = grid.lon, grid.lat
    # half a grid cell beyond the outer nodes is taken from the edge (a file subset exactly to the
    # box, as `copernicusmarine subset` returns it, has its last nodes on the box's edges)
    tx, ty = 0.5 * (gl[1] - gl[0]) + 1e-9, 0.5 * (gp[1] - gp[0]) + 1e-9
    if (qlon.min() < gl[0] - tx or qlon.max() > gl[-1] + tx or qlat.min() < gp[0] - ty or qlat.max() > gp[-1] + ty):
        raise CaseFileError(f"{grid.path}: the current grid does not cover {where}: the file covers lon "
                            f"[{gl[0]:.4f}, {gl[-1]:.4f}] lat [{gp[0]:.4f}, {gp[-1]:.4f}], the domain's cells lie "
                            f"in lon [{qlon.min():.4f}, {qlon.max():.4f}] lat [{qlat.min():.4f}, {qlat.max():.4f}]")
    i = np.clip(np.searchsorted(gl, qlon, side="right") - 1, 0, len(gl) - 2)
    j = np.clip(np.searchsorted(gp, qlat, side="right") - 1, 0, len(gp) - 2)
    fx = np.clip((qlon - gl[i]) / (gl[i + 1] - gl[i]), 0.0, 1.0)
    fy = np.clip((qlat - gp[j]) / (gp[j + 1] - gp[j]), 0.0, 1.0)
    corners = [(j, i, (1 - fx) * (1 - fy)), (j, i + 1, fx * (1 - fy)), (j + 1, i, (1 - fx) * fy), (j + 1, i + 1, fx * fy)]
    steps = np.arange(len(grid.east)) if steps is None else np.asarray(steps)
    kx = np.cos(np.radians(0.5 * (gp[0] + gp[-1])))  # local metric for the nearest water node
    gx, gy = np.meshgrid(gl * kx, gp)
    out_e = np.empty((len(steps), len(qlon)))
    out_n = np.empty_like(out_e)
    n_partial = n_nearest = 0
    for s, k in enumerate(steps):
        e, n = grid.east[k], grid.north[k]
        valid = np.isfinite(e) & np.isfinite(n)
        if not valid.any():
            when = iso(grid.times[k]) if grid.times is not None else "the file"
            raise CaseFileError(f"{grid.path}: {grid.names[0]}/{grid.names[1]} at {when} has no valid (water) value")
        ez, nz = np.where(valid, e, 0.0), np.where(valid, n, 0.0)
        wsum = np.zeros(len(qlon))
        se = np.zeros(len(qlon))
        sn = np.zeros(len(qlon))
        full = np.ones(len(qlon), dtype=bool)
        for jj, ii, w in corners:
            ok = valid[jj, ii]
            wk = np.where(ok, w, 0.0)
            full &= ok | (w == 0.0)
            wsum += wk
            se += wk * ez[jj, ii]
            sn += wk * nz[jj, ii]
        have = wsum > 0
        out_e[s] = np.where(have, se / np.where(have, wsum, 1.0), 0.0)
        out_n[s] = np.where(have, sn / np.where(have, wsum, 1.0), 0.0)
        if (~have).any():
            tree = cKDTree(np.column_stack([gx[valid], gy[valid]]))
            _, idx = tree.query(np.column_stack([qlon[~have] * kx, qlat[~have]]))
            out_e[s, ~have] = e[valid][idx]
            out_n[s, ~have] = n[valid][idx]
        n_partial = max(n_partial, int(np.count_nonzero(have & ~full)))
        n_nearest = max(n_nearest, int(np.count_nonzero(~have)))
    return out_e, out_n, n_partial, n_nearest
