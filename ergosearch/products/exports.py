# SPDX-License-Identifier: GPL-3.0-or-later
"""A run's results in the formats GIS and SAR tools open (cases with a geographic domain).

- `write_trajectories_geojson(case, out)`: the agents' tracks as GeoJSON (RFC 7946, WGS84
  lon/lat): a FeatureCollection with one LineString Feature per agent and flight, read from
  postProcessing/agents.csv (a `flight` column of 1-based flight numbers while airborne, 0 on
  the ground; without that column every row is flight 1). Properties: `agent`, `flight`,
  `start`/`end` (s from the loss of the targets), `start_time`/`end_time` (ISO 8601 UTC, or null
  when the case has no mission.loss_time), `times` (s, one per vertex) and `loss_time`.
- `write_m_netcdf(case, out)`: the remaining probability m of every written time directory
  (0/ included) as CF-1.8 netCDF on a regular lon/lat grid over domain.bbox, with spacing about
  one FVM cell. Each grid point takes the value of the FVM cell that contains it (the nearest
  cell centre within half a cell in both axes: the FVM mesh is a square grid in the case's
  projection); NaN on land and outside the mesh. Values are densities per square metre of the
  projected area (domain.crs), so the integral is sum(m * cell_area) with `cell_area` the
  projected area of each grid cell (m2), also in the file; `remaining(time)` is the integral of
  m on the FVM mesh itself, for comparison.

Both raise ValueError for a case whose domain has no geographic position (a `rectangle`
domain); `is_geographic(case)` tells beforehand. Each file is written whole or not at all (a full
disk or an HDF error is one CaseFileError naming it, the old file kept), and never through a link
planted in the case: `check_export_paths` refuses one among all the exports (the flight plans'
too) before the first is written.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ergosearch import __version__
from ergosearch.case.folder import Case
from ergosearch.case.output import read_csv, written_times
from ergosearch.case.rules import domain_from_settings
from ergosearch.domain.epoch import iso
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.foamio import read_field
from ergosearch.io.safewrite import atomic_write, check_file, check_folder

__all__ = ["is_geographic", "geographic_case", "read_agents", "flights_of", "clock_text", "atomic_write",
           "check_export_paths", "trajectories", "write_trajectories_geojson", "write_m_netcdf", "lonlat_grid", "COORD_DECIMALS"]

COORD_DECIMALS = 7  # GeoJSON lon/lat decimals: 1e-7 deg is about 1 cm
_WGS84_A, _WGS84_F = 6378137.0, 1.0 / 298.257223563


def is_geographic(case_path: str | Path) -> bool:
    """Whether the case's domain has a geographic position (a geojson domain with a CRS)."""
    return Case(case_path).settings["domain"]["kind"] == "geojson"


def geographic_case(case_path: str | Path) -> Case:
    """The case, if its domain has a position on Earth; ValueError naming it otherwise."""
    c = Case(case_path)
    if c.settings["domain"]["kind"] != "geojson":
        raise ValueError(f"{c.path}: a {c.settings['domain']['kind']} domain has no geographic position; "
                         "GeoJSON and CF-netCDF exports need a geojson domain (lon/lat)")
    return c


PRODUCT_SUFFIXES = (".plan", ".waypoints", ".kml", ".gpx")  # what the flight plans' folder holds of ours


def check_export_paths(c: Case, folder: Path | None = None) -> None:
    """Refuse, before any export is written, a planted link among them: trajectories.geojson, m.nc,
    the plans folder and the plan files in it (in `folder`, default CASE/postProcessing), or a
    folder a link takes out of the case (CaseFileError naming it)."""
    if folder is None:
        files, plans = [c.layout.trajectories, c.layout.m_netcdf], c.layout.post / "plans"
    else:
        files, plans = [folder / "trajectories.geojson", folder / "m.nc"], folder / "plans"
    for p in files:
        check_file(p, c.path)
    check_folder(plans, c.path)
    if plans.is_dir():
        for p in sorted(plans.iterdir()):
            if p.suffix in PRODUCT_SUFFIXES:
                check_file(p, c.path)


def read_agents(path: Path) -> dict[str, np.ndarray]:
    """The columns of postProcessing/agents.csv (a flight column of 1 added where it is missing)."""
    if not path.is_file():
        raise CaseFileError(f"{path}: no agent trajectories (run the search first)")
    cols = read_csv(path)
    missing = [k for k in ("time", "agent", "x", "y") if k not in cols]
    if missing:
        raise CaseFileError(f"{path}: missing column(s) {', '.join(missing)} (have {', '.join(cols)})")
    if "flight" not in cols:
        cols["flight"] = np.ones(len(cols["time"]))
    return cols


def flights_of(a: dict[str, np.ndarray]):
    """(agent, flight, row indices in time order) of every flight with two rows or more in the
    columns of agents.csv (`read_agents`)."""
    agent, flight = a["agent"].astype(np.int64), a["flight"].astype(np.int64)
    for ag in np.unique(agent):
        for fl in np.unique(flight[(agent == ag) & (flight > 0)]):
            idx = np.flatnonzero((agent == ag) & (flight == fl))
            idx = idx[np.argsort(a["time"][idx], kind="stable")]
            if len(idx) >= 2:
                yield int(ag), int(fl), idx


def clock_text(t: float, epoch: np.datetime64 | None) -> str | None:
    """ISO 8601 UTC text of t s after `epoch` (the loss of the targets), or None without one."""
    if epoch is None:
        return None
    return iso(np.datetime64(epoch, "ns") + np.timedelta64(int(round(t * 1e9)), "ns"))


def trajectories(c: Case) -> dict:
    """The agents' tracks of a geographic case per flight: a GeoJSON FeatureCollection (lon/lat WGS84)
    of LineStrings with their agent, flight, times (s from the loss) and clock times."""
    a = read_agents(c.layout.agents)
    proj = domain_from_settings(c.settings, c.layout.constant).projection
    lon, lat = proj.to_lonlat(a["x"], a["y"])
    epoch = c.epoch
    features = []
    for ag, fl, idx in flights_of(a):
        t = a["time"][idx]
        coords = np.round(np.column_stack([lon[idx], lat[idx]]), COORD_DECIMALS).tolist()
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {"agent": int(ag), "flight": int(fl), "start": float(t[0]), "end": float(t[-1]),
                           "start_time": clock_text(float(t[0]), epoch), "end_time": clock_text(float(t[-1]), epoch),
                           "loss_time": iso(epoch) if epoch is not None else None,
                           "times": [float(v) for v in t]},
        })
    return {"type": "FeatureCollection", "name": f"{c.settings['name']} agent trajectories", "features": features}


def write_trajectories_geojson(case_path: str | Path, out: str | Path | None = None) -> Path:
    """Write the agents' tracks per flight as a GeoJSON FeatureCollection (lon/lat WGS84); default
    `out`: CASE/postProcessing/trajectories.geojson. Returns the path written."""
    c = geographic_case(case_path)
    check_export_paths(c, None if out is None else Path(out).parent)  # the first export checks them all
    out = Path(out) if out is not None else c.layout.trajectories
    text = json.dumps(trajectories(c), separators=(",", ":"))
    return atomic_write(out, lambda p: p.write_text(text), c.path)


def lonlat_grid(bbox: tuple[float, float, float, float], spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre longitudes and latitudes (deg) of a regular grid over the lon/lat box with a
    spacing of about `spacing` metres on the WGS84 ellipsoid at the box's middle latitude."""
    lon0, lat0, lon1, lat1 = (float(v) for v in bbox)
    phi = math.radians(0.5 * (lat0 + lat1))
    e2 = _WGS84_F * (2 - _WGS84_F)
    w = 1 - e2 * math.sin(phi) ** 2
    m_per_deg_lat = math.radians(1) * _WGS84_A * (1 - e2) / w ** 1.5
    m_per_deg_lon = math.radians(1) * _WGS84_A / math.sqrt(w) * math.cos(phi)
    nlon = max(1, math.ceil((lon1 - lon0) * m_per_deg_lon / spacing - 1e-9))
    nlat = max(1, math.ceil((lat1 - lat0) * m_per_deg_lat / spacing - 1e-9))
    lon = lon0 + (np.arange(nlon) + 0.5) * (lon1 - lon0) / nlon
    lat = lat0 + (np.arange(nlat) + 0.5) * (lat1 - lat0) / nlat
    return lon, lat


def _cell_areas(proj, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """Projected area (m^2) of each lon/lat grid cell (nlat, nlon), corners projected (shoelace)."""
    def edges(c):
        d = np.diff(c) if len(c) > 1 else np.array([1.0])
        return np.concatenate([[c[0] - 0.5 * d[0]], 0.5 * (c[1:] + c[:-1]), [c[-1] + 0.5 * d[-1]]])

    elon, elat = np.meshgrid(edges(lon), edges(lat))
    x, y = proj.to_xy(elon, elat)
    x, y = x.reshape(elon.shape), y.reshape(elon.shape)
    px = [x[:-1, :-1], x[:-1, 1:], x[1:, 1:], x[1:, :-1]]
    py = [y[:-1, :-1], y[:-1, 1:], y[1:, 1:], y[1:, :-1]]
    s = sum(px[k] * py[(k + 1) % 4] - px[(k + 1) % 4] * py[k] for k in range(4))
    return 0.5 * np.abs(s)


MAX_GRID_VALUES = 500_000_000  # values of m.nc (4 GB of doubles)


def write_m_netcdf(case_path: str | Path, out: str | Path | None = None, spacing: float | None = None) -> Path:
    """Write m of every written time as CF-1.8 netCDF on a regular lon/lat grid; default `out`:
    CASE/postProcessing/m.nc, default `spacing` (m): the FVM cell size. Returns the path written."""
    c = geographic_case(case_path)
    out = check_file(Path(out) if out is not None else c.layout.m_netcdf, c.path)
    ds = _m_dataset(c, *_m_on_grid(c, spacing))
    enc = {"m": {"_FillValue": np.nan, "zlib": True, "complevel": 4, "shuffle": True}, "cell_area": {"_FillValue": None},
           "remaining": {"_FillValue": None},
           "time": {"_FillValue": None, "dtype": "float64"}, "lat": {"_FillValue": None},
           "lon": {"_FillValue": None}}
    return atomic_write(out, lambda p: ds.to_netcdf(p, format="NETCDF4", encoding=enc), c.path)


def _m_on_grid(c: Case, spacing: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """m of every written time on the lon/lat grid of m.nc: lon (deg), lat (deg), times (s),
    m (times, lat, lon) 1/m^2 (NaN off the mesh) and the integral of m on the FVM mesh per time."""
    s = c.settings
    mesh = c.mesh
    proj = domain_from_settings(s, c.layout.constant).projection
    h = float(np.sqrt(np.mean(mesh.cell_areas)))
    if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"--spacing: the grid spacing of m.nc must be a number of metres > 0, got {spacing:g}")
    lon, lat = lonlat_grid(tuple(s["domain"]["bbox"]), spacing or h)
    n_times = len(written_times(c.path, state=False))
    if lon.size * lat.size * max(1, n_times) > MAX_GRID_VALUES:
        raise ValueError(f"--spacing: {spacing or h:g} m gives {lon.size} x {lat.size} grid points x {n_times} times "
                         f"({8 * lon.size * lat.size * n_times / 1e9:.3g} GB of values); at most {MAX_GRID_VALUES:,}: "
                         "take a coarser spacing")
    glon, glat = np.meshgrid(lon, lat)
    gx, gy = proj.to_xy(glon.ravel(), glat.ravel())
    tree = cKDTree(mesh.cell_centres[:, :2])
    dist, cell = tree.query(np.column_stack([gx, gy]), p=np.inf, distance_upper_bound=0.5 * h * (1 + 1e-9))
    inside = np.isfinite(dist)
    times = [(tw, d / "m") for tw, d in written_times(c.path, state=False)]
    t_start = c.targets_time
    if t_start > 0:  # OpenDrift: 0/m is the density at the targets' time, which the run wrote as its own time
        times = [(tw, d) for tw, d in times if tw >= t_start - 1e-9] or [(t_start, times[0][1])]
    if not times:
        raise CaseFileError(f"{c.path}: no time directory holds an m")
    m = np.full((len(times), glon.size), np.nan)
    remaining = np.empty(len(times))
    for k, (_, path) in enumerate(times):
        mk, _ = read_field(path, mesh.n_cells, nonnegative=True)
        m[k, inside] = mk[cell[inside]]
        remaining[k] = float(np.dot(mk, mesh.cell_areas))
    m = m.reshape(len(times), len(lat), len(lon))
    return lon, lat, np.array([t for t, _ in times]), m, remaining


def _m_dataset(c: Case, lon: np.ndarray, lat: np.ndarray, times: np.ndarray, m: np.ndarray, remaining: np.ndarray):
    """The CF-1.8 dataset of m.nc (xarray)."""
    import xarray as xr
    from pyproj import CRS

    s = c.settings
    proj = domain_from_settings(s, c.layout.constant).projection
    epoch = c.epoch
    if epoch is not None:
        t_units = f"seconds since {iso(epoch)[:-1].replace('T', ' ')}"
        t_note = "time from the loss of the targets (mission.loss_time)"
    else:
        t_units = "seconds since 1970-01-01 00:00:00"
        t_note = ("the case has no mission.loss_time: times are seconds from the loss of the targets, "
                  "which is put at 1970-01-01 00:00:00 UTC")
    crs_name = s["domain"]["crs"]
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return xr.Dataset(
        {
            "m": (("time", "lat", "lon"), m, {
                "long_name": "probability density of undetected target presence",
                "units": "m-2", "grid_mapping": "crs", "cell_measures": "area: cell_area",
                "comment": (f"density per square metre of the projected area ({crs_name}); its integral is "
                            "sum(m * cell_area). Each grid point takes the value of the finite-volume cell that "
                            "contains it; NaN on land and outside the mesh.")}),
            "cell_area": (("lat", "lon"), _cell_areas(proj, lon, lat), {
                "long_name": f"area of the grid cell projected to {crs_name}", "standard_name": "cell_area",
                "units": "m2", "grid_mapping": "crs"}),
            "remaining": (("time",), remaining, {
                "long_name": "integral of m over the water on the finite-volume mesh "
                             "(1 - eta, less what was lost before the search)",
                "units": "1"}),
            "crs": ((), np.int32(0), {
                "grid_mapping_name": "latitude_longitude", "longitude_of_prime_meridian": 0.0,
                "semi_major_axis": _WGS84_A, "inverse_flattening": 1.0 / _WGS84_F,
                "crs_wkt": CRS("EPSG:4326").to_wkt(), "epsg_code": "EPSG:4326"}),
        },
        coords={
            "time": ("time", times, {
                "standard_name": "time", "long_name": "time", "axis": "T", "units": t_units,
                "calendar": "standard", "comment": t_note}),
            "lat": ("lat", lat, {"standard_name": "latitude", "long_name": "latitude", "units": "degrees_north",
                                 "axis": "Y"}),
            "lon": ("lon", lon, {"standard_name": "longitude", "long_name": "longitude", "units": "degrees_east",
                                 "axis": "X"}),
        },
        attrs={
            "Conventions": "CF-1.8",
            "title": f"{s['name']}: remaining probability of undetected target presence",
            "history": f"{now}: written by ergosearch {__version__} from the case {c.path.name}",
            "source": f"ergosearch {__version__}: ergodic (HEDAC) UAV search over an advected, diffused "
                      f"probability field (transport.scheme {s['transport']['scheme']} on the case's mesh)",
            "references": "Lanca, Jakac, Calinon, Ivic: Ergodic exploration of dynamic distribution",
            "case_crs": crs_name,
        },
    )
