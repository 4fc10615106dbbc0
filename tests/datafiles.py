"""Small data files in the layouts that SAR and ocean tools write, for the import/export tests.

- `cmems_currents`: Copernicus Marine style, uo/vo (time, depth, latitude, longitude), float32 with
  _FillValue, NaN on land (the unije coastline), time in hours since 1950-01-01.
- `cf_currents`: a CF file found by standard_name (surface_eastward/northward_sea_water_velocity)
  with lon/lat names, (time, lat, lon), latitude descending, seconds since 1970-01-01.
- `opendrift_trajectories`: an OpenDrift/Leeway CF trajectory file, (trajectory, time), lon/lat with
  NaN once a particle is deactivated, status with flag_values/flag_meanings.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import shapely
import xarray as xr
from shapely.geometry import shape

ROOT = Path(__file__).resolve().parents[1]
COAST = ROOT / "templates/unije/coastline.geojson"
T0 = np.datetime64("2026-07-14T00:00:00", "ns")
SMALL_UNIJE = ["mesh.fvm_cell_size=200", "mesh.fem_size=400"]


def land_lonlat() -> shapely.Geometry:
    data = json.loads(COAST.read_text())
    return shapely.union_all([shape(f["geometry"]) for f in data["features"]])


def cmems_currents(path: Path, east, north, hours=range(8), t0=T0, lon=None, lat=None, land=True) -> Path:
    """uo/vo (time, depth=2, latitude, longitude); east/north: numbers, or functions (t_hours, LON, LAT) -> m/s."""
    lon = np.arange(14.20, 14.451, 1 / 24) if lon is None else np.asarray(lon)
    lat = np.arange(44.50, 44.76, 1 / 24) if lat is None else np.asarray(lat)
    hours = np.asarray(list(hours), dtype=float)
    times = t0 + (hours * 3600e9).astype("timedelta64[ns]")
    LON, LAT = np.meshgrid(lon, lat)
    shp = (len(times), 2, len(lat), len(lon))
    u, v = np.empty(shp), np.empty(shp)
    for k, h in enumerate(hours):
        u[k] = east(h, LON, LAT) if callable(east) else east
        v[k] = north(h, LON, LAT) if callable(north) else north
    if land:
        dry = shapely.contains_xy(land_lonlat(), LON, LAT)
        u[:, :, dry] = np.nan
        v[:, :, dry] = np.nan
    ds = xr.Dataset(
        {"uo": (("time", "depth", "latitude", "longitude"), u,
                {"standard_name": "eastward_sea_water_velocity", "units": "m s-1", "long_name": "Eastward velocity"}),
         "vo": (("time", "depth", "latitude", "longitude"), v,
                {"standard_name": "northward_sea_water_velocity", "units": "m s-1", "long_name": "Northward velocity"})},
        coords={"time": ("time", times, {"standard_name": "time", "axis": "T"}),
                "depth": ("depth", np.array([0.494, 1.541]), {"standard_name": "depth", "positive": "down",
                                                                "units": "m", "axis": "Z"}),
                "latitude": ("latitude", lat, {"standard_name": "latitude", "units": "degrees_north", "axis": "Y"}),
                "longitude": ("longitude", lon, {"standard_name": "longitude", "units": "degrees_east", "axis": "X"})},
        attrs={"Conventions": "CF-1.6", "title": "test currents in the layout of Copernicus Marine"})
    enc = {k: {"_FillValue": 1e20, "dtype": "float64"} for k in ("uo", "vo")}
    enc["time"] = {"units": "hours since 1950-01-01", "calendar": "standard", "dtype": "float64"}
    ds.to_netcdf(path, encoding=enc)
    return path


def cf_currents(path: Path, east, north, seconds=(0.0, 21600.0), t0=T0, dtype="float64") -> Path:
    """u/v (time, lat, lon) found by standard_name surface_*_sea_water_velocity; latitude descending;
    east/north: functions (t_s, LON, LAT) -> m/s. dtype int16: packed with scale_factor 0.001."""
    lon = np.linspace(14.25, 14.40, 16)
    lat = np.linspace(44.72, 44.55, 18)  # descending, as some models write it
    times = t0 + (np.asarray(seconds) * 1e9).astype("timedelta64[ns]")
    LON, LAT = np.meshgrid(lon, lat)
    u = np.stack([east(t, LON, LAT) for t in seconds])
    v = np.stack([north(t, LON, LAT) for t in seconds])
    ds = xr.Dataset(
        {"u": (("time", "lat", "lon"), u, {"standard_name": "surface_eastward_sea_water_velocity", "units": "m/s"}),
         "v": (("time", "lat", "lon"), v, {"standard_name": "surface_northward_sea_water_velocity", "units": "m/s"})},
        coords={"time": ("time", times), "lat": ("lat", lat, {"units": "degrees_north"}),
                "lon": ("lon", lon, {"units": "degrees_east"})},
        attrs={"Conventions": "CF-1.8"})
    enc = {"time": {"units": "seconds since 1970-01-01 00:00:00"}}
    if dtype == "int16":
        for k in ("u", "v"):
            enc[k] = {"dtype": "int16", "scale_factor": 0.001, "add_offset": 0.0, "_FillValue": -32768}
    ds.to_netcdf(path, encoding=enc)
    return path


def _leeway_properties(leeway, lon) -> dict:
    if leeway is None:
        return {}
    a_d, b_d, eps_d, eps_c, cw_slope, cw_offset = leeway
    n, k = lon.shape
    gone = ~np.isfinite(lon)

    def var(values, units):
        v = np.repeat(np.broadcast_to(np.asarray(values, dtype=float), (n,))[:, None], k, axis=1).astype(np.float32)
        v[gone] = np.nan
        return (("trajectory", "time"), v, {"units": units})

    side = np.where(np.asarray(cw_slope) >= 0, 0, 1)
    return {"downwind_slope": var(a_d, "%"), "downwind_offset": var(b_d, "cm/s"), "downwind_eps": var(eps_d, "cm/s"),
            "crosswind_eps": var(eps_c, "cm/s"), "crosswind_slope": var(cw_slope, "1"),
            "crosswind_offset": var(cw_offset, "cm/s"), "orientation": var(side, "1")}


def opendrift_trajectories(path: Path, lon0, lat0, velocity_deg_per_h=(0.002, -0.001), hours=range(7),
                           t0=T0, deactivate=None, leeway=None) -> Path:
    """An OpenDrift-like file: P particles starting at lon0/lat0 (P,), moving linearly by
    velocity_deg_per_h (dlon, dlat per hour); deactivate: {particle index: output index at which
    it strands (status 1 there, NaN after)}; leeway: (downwind slope %, offset cm/s, eps_d (P,),
    eps_c (P,), crosswind slope (P,), crosswind offset (P,)) written as the element properties an
    OpenDrift Leeway run writes (downwind_slope, ..., orientation by trajectory and time)."""
    lon0, lat0 = np.asarray(lon0, dtype=float), np.asarray(lat0, dtype=float)
    hours = np.asarray(list(hours), dtype=float)
    times = t0 + (hours * 3600e9).astype("timedelta64[ns]")
    lon = lon0[:, None] + velocity_deg_per_h[0] * hours[None]
    lat = lat0[:, None] + velocity_deg_per_h[1] * hours[None]
    status = np.zeros(lon.shape)
    for i, k in (deactivate or {}).items():
        status[i, k] = 1
        status[i, k + 1:] = np.nan
        lon[i, k + 1:] = np.nan
        lat[i, k + 1:] = np.nan
    n = len(lon0)
    ds = xr.Dataset(
        {"lon": (("trajectory", "time"), lon.astype(np.float32),
                 {"standard_name": "longitude", "units": "degrees_east", "long_name": "longitude"}),
         "lat": (("trajectory", "time"), lat.astype(np.float32),
                 {"standard_name": "latitude", "units": "degrees_north", "long_name": "latitude"}),
         "status": (("trajectory", "time"), status,
                    {"flag_values": np.array([0, 1], dtype=np.int32), "flag_meanings": "active stranded",
                     "long_name": "status of particle"}),
         "z": (("trajectory", "time"), np.zeros(lon.shape, dtype=np.float32), {"units": "m"}),
         **_leeway_properties(leeway, lon)},
        coords={"trajectory": ("trajectory", np.arange(n, dtype=np.int32), {"cf_role": "trajectory_id"}),
                "time": ("time", times, {"standard_name": "time", "long_name": "time"})},
        attrs={"Conventions": "CF-1.11, ACDD-1.3", "featureType": "trajectory", "title": "OpenDrift Leeway test",
               "opendrift_class": "Leeway"})
    enc = {"lon": {"_FillValue": np.float32(np.nan)}, "lat": {"_FillValue": np.float32(np.nan)},
           "status": {"dtype": "int32", "_FillValue": -2147483647},
           "time": {"units": "seconds since 1970-01-01 00:00:00", "dtype": "float64"}}
    ds.to_netcdf(path, encoding=enc)
    return path


def era5_wind(path: Path, east, north, hours=range(0, 13, 3), t0=T0) -> Path:
    """u10/v10 (valid_time, latitude, longitude) as the Copernicus Climate Data Store writes ERA5 single
    levels (0.25 deg grid, latitude descending, units m s**-1, no standard_name); east/north: numbers or
    functions (t_hours, LON, LAT) -> m/s."""
    lon = np.arange(14.0, 14.76, 0.25)
    lat = np.arange(45.0, 44.24, -0.25)
    hours = np.asarray(list(hours), dtype=float)
    times = t0 + (hours * 3600e9).astype("timedelta64[ns]")
    LON, LAT = np.meshgrid(lon, lat)
    u = np.stack([np.broadcast_to(east(h, LON, LAT) if callable(east) else float(east), LON.shape) for h in hours])
    v = np.stack([np.broadcast_to(north(h, LON, LAT) if callable(north) else float(north), LON.shape) for h in hours])
    ds = xr.Dataset(
        {"u10": (("valid_time", "latitude", "longitude"), u.astype(np.float32),
                 {"units": "m s**-1", "long_name": "10 metre U wind component", "GRIB_shortName": "10u"}),
         "v10": (("valid_time", "latitude", "longitude"), v.astype(np.float32),
                 {"units": "m s**-1", "long_name": "10 metre V wind component", "GRIB_shortName": "10v"})},
        coords={"valid_time": ("valid_time", times, {"standard_name": "time", "long_name": "time"}),
                "latitude": ("latitude", lat, {"units": "degrees_north", "standard_name": "latitude"}),
                "longitude": ("longitude", lon, {"units": "degrees_east", "standard_name": "longitude"})},
        attrs={"Conventions": "CF-1.7", "institution": "European Centre for Medium-Range Weather Forecasts"})
    ds.to_netcdf(path, encoding={"valid_time": {"units": "seconds since 1970-01-01", "dtype": "int64"}})
    return path
