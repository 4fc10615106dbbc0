# SPDX-License-Identifier: GPL-3.0-or-later
"""Sea-surface currents from a CF-netCDF file (read here; put on the mesh by `physics.currents`).

What is read (with xarray, which decodes CF times, _FillValue and scale_factor/add_offset):

- the velocity pair, found by `standard_name` (`eastward_sea_water_velocity` /
  `northward_sea_water_velocity`, or their `surface_` forms) or else by the Copernicus Marine
  names `uo` / `vo`; units m s-1 (cm s-1 is converted);
- its lon/lat grid: 1-D coordinates named lon/lat or longitude/latitude, or carrying
  standard_name longitude/latitude, axis X/Y or units degrees_east/degrees_north (0..360
  longitudes are handled; descending axes are flipped);
- time, if the variable has it (without a time axis the current is steady); a depth axis (any
  of standard_name depth, axis Z, or the names depth/lev/z/deptht): the level nearest the
  surface (smallest |depth|) is taken; other axes must have length 1.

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

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ergosearch.domain.epoch import iso
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.netcdf import open_netcdf

__all__ = ["CurrentGrid", "read_currents", "sample_grid", "EAST_NAMES", "NORTH_NAMES", "PAIR_NAMES", "TIME_TOL",
           "QUANTITIES"]

EAST_NAMES = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity")
NORTH_NAMES = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity")
PAIR_NAMES = (("uo", "vo"),)
_MPS = {"m s-1", "m/s", "m.s-1", "m s^-1", "meter second-1", "meters second-1", "metre second-1",
        "metres second-1", "meter/second", "meters/second", "m sec-1", "ms-1", "m s**-1"}
_CMPS = {"cm s-1", "cm/s", "cm.s-1", "cm s^-1", "centimeter second-1", "centimeters second-1", "cm s**-1"}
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


def _units_factor(var, path: Path, name: str) -> float:
    u = _attr(var, "units")
    if not u or u.lower() in _MPS:
        return 1.0
    if u.lower() in _CMPS:
        return 0.01
    raise CaseFileError(f"{path}: variable {name} has units {u!r}; expected m s-1 (or cm s-1)")


def _decode_times(c, path: Path) -> np.ndarray:
    vals = np.asarray(c.values)
    if np.issubdtype(vals.dtype, np.datetime64):
        return vals.astype("datetime64[ns]")
    if vals.dtype == object:  # cftime dates of a non-standard calendar
        try:
            return np.array([np.datetime64(v.isoformat(), "ns") for v in vals.ravel()])
        except Exception:
            pass
    units = _attr(c, "units") or "no units"
    raise CaseFileError(f"{path}: the time axis could not be decoded as CF time ({units!r}); expected units like "
                        "'seconds since 2026-07-14 00:00:00'")


def read_currents(path: str | Path, quantity: str = "current") -> CurrentGrid:
    """Read a CF-netCDF current file into a CurrentGrid (see the module doc for what is recognised);
    quantity 'wind': a 10 m wind file the same way (eastward_wind / northward_wind, or u10 / v10)."""
    path = Path(path)
    ds = _open(path)
    try:
        return _read(ds, path, quantity)
    finally:
        ds.close()


def _read(ds, path: Path, quantity: str = "current") -> CurrentGrid:
    ename, nname = _find_pair(ds, path, quantity)
    ve, vn = ds[ename], ds[nname]
    if ve.dims != vn.dims:
        raise CaseFileError(f"{path}: {ename} has dimensions {ve.dims} but {nname} has {vn.dims}")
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
            if c is not None and ve.sizes[dim] > 1:
                z = np.abs(np.asarray(c.values, dtype=float))
                k = int(np.nanargmin(z)) if np.isfinite(z).any() else 0
                depth = float(np.asarray(c.values, dtype=float)[k])
            else:
                k = 0
            sel[dim] = k
        else:
            raise CaseFileError(f"{path}: {ename} has a dimension {dim!r} ({ve.sizes[dim]} values) that is neither "
                                "time, longitude, latitude nor depth")
    for role in ("lon", "lat"):
        if role not in roles:
            coords2d = [n for n, c in ds.variables.items() if c.ndim == 2 and (_is_lon(n, c) if role == "lon" else _is_lat(n, c))]
            extra = f" (2-D {coords2d[0]} found: curvilinear grids are not supported)" if coords2d else ""
            raise CaseFileError(f"{path}: {ename} has no 1-D {'longitude' if role == 'lon' else 'latitude'} axis "
                                f"(looked for lon/longitude, standard_name, axis, units){extra}; dims {ve.dims}")
    order = [d for d in (roles.get("time", (None,))[0], roles["lat"][0], roles["lon"][0]) if d is not None]
    factor_e, factor_n = _units_factor(ve, path, ename), _units_factor(vn, path, nname)
    east = np.asarray(ve.isel(sel).transpose(*order).values, dtype=float) * factor_e
    north = np.asarray(vn.isel(sel).transpose(*order).values, dtype=float) * factor_n
    if "time" in roles:
        times = _decode_times(roles["time"][1], path)
        keep = np.argsort(times, kind="stable")
        times, east, north = times[keep], east[keep], north[keep]
        if np.any(np.diff(times) <= np.timedelta64(0, "ns")):
            raise CaseFileError(f"{path}: the time axis has repeated times")
    else:
        times, east, north = None, east[None], north[None]
    lon = np.asarray(roles["lon"][1].values, dtype=float)
    lat = np.asarray(roles["lat"][1].values, dtype=float)
    for name, ax in (("longitude", lon), ("latitude", lat)):
        if len(ax) < 2 or not np.all(np.isfinite(ax)):
            raise CaseFileError(f"{path}: the {name} axis needs at least 2 finite values, got {len(ax)}")
    if lon[0] > lon[-1]:
        lon, east, north = lon[::-1], east[..., ::-1], north[..., ::-1]
    if lat[0] > lat[-1]:
        lat, east, north = lat[::-1], east[..., ::-1, :], north[..., ::-1, :]
    if np.any(np.diff(lon) <= 0) or np.any(np.diff(lat) <= 0):
        raise CaseFileError(f"{path}: the longitude and latitude axes must be strictly monotonic")
    bad = ~np.isfinite(east) | ~np.isfinite(north) | (np.abs(east) > 100) | (np.abs(north) > 100)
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
