# SPDX-License-Identifier: GPL-3.0-or-later
"""Targets and m0 from an OpenDrift / Leeway trajectory file.

OpenDrift writes CF trajectory files (featureType trajectory): dimensions (trajectory, time),
variables `lon`, `lat` (trajectory, time) in degrees, `status` (0 = active; its flag_meanings
name the others: stranded, ...), and fill values (NaN once xarray has decoded them) where an
element is not yet seeded or already deactivated. xarray decodes the CF time axis.

Refused, naming the file: a time variable without CF units, with a time not set (NaT) or beyond
what datetime64[ns] holds, or out of order; lon/lat that are not numbers, hold latitudes beyond
+-90 or longitudes beyond +-360 degrees (or are swapped: their units or standard names say the
other axis); a status outside its flag_values (or negative / not whole without them); no particle
with a position at the targets' time; and, placed in a domain, particles all outside it that
with lon and lat swapped would lie in it.

- `read_particles(path, when)`: the particles active at a date-time: the positions at that
  output time, or linearly interpolated between the two output times around it. A particle
  counts as active only where it has a position and is active at the output times used; the
  others that were seeded by then (stranded, or deactivated otherwise) are kept with their last
  position, so that their probability stays in the budget instead of being renormalised away.
- `place_particles(particles, domain)`: the positions of all seeded particles in the case frame (m) and
  where each is: in the water, outside the domain box, or ashore (on land, stranded).
- `kde_density(xy, cells, areas, bandwidth)`: m0 on the cells, a Gaussian kernel density
  estimate of the particles (product kernel, bandwidth per axis, truncated at 4 bandwidths),
  evaluated at the cell centres, restricted to the water cells and normalised to
  sum(m0 * A) = 1 (1/m^2, >= 0). `silverman_bandwidth` is the default bandwidth: Silverman's
  rule for two dimensions, h = sigma * n^(-1/6) per axis with the robust sigma
  min(std, IQR / 1.349), and never below one cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ergosearch.domain.epoch import iso, seconds_since
from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.netcdf import open_netcdf

__all__ = ["DriftParticles", "LEEWAY_VARIABLES", "read_particles", "first_time", "place_particles", "kde_density",
           "silverman_bandwidth", "KERNEL_CUTOFF", "IN_WATER", "OUTSIDE", "ASHORE"]

KERNEL_CUTOFF = 4.0  # the kernel is truncated at this many bandwidths
_TIME_TOL = 1e-3     # s: a requested time this close to an output time takes that time's positions


@dataclass
class DriftParticles:
    """Active particles at `time`: lon, lat (P,) deg; n_total trajectories in the file, n_inactive
    of them without an active position at that time. Of those, the ones seeded by then: gone_lon,
    gone_lat (G,) deg, their last position, and gone_stranded (G,) bool, True where the file's
    status says 'stranded' (else deactivated otherwise: missing data, ...). n_unseeded: not seeded
    yet at `time` (no position at or before it)."""

    path: Path
    lon: np.ndarray
    lat: np.ndarray
    time: np.datetime64
    n_total: int
    n_inactive: int
    gone_lon: np.ndarray
    gone_lat: np.ndarray
    gone_stranded: np.ndarray
    n_unseeded: int
    leeway: dict[str, np.ndarray] | None = None  # an OpenDrift Leeway file's own coefficients of the active ones


    @property
    def n_seeded(self) -> int:
        """Trajectories seeded by `time`: the ones whose probability the file describes then."""
        return self.n_total - self.n_unseeded


def _open(path: Path):
    return open_netcdf(path, "trajectory file", "targets.file")


def _find(ds, names: tuple[str, ...], standard_name: str):
    for n in names:
        if n in ds.variables:
            return ds[n]
    for n, v in ds.variables.items():
        if str(v.attrs.get("standard_name", "")) == standard_name and v.ndim == 2:
            return v
    return None


_NS_RANGE = (np.datetime64("1678-01-01T00:00:00", "s"), np.datetime64("2261-12-31T23:59:59", "s"))


def _times(ds, dim: str, path: Path) -> np.ndarray:
    if dim not in ds.variables:
        raise CaseFileError(f"{path}: no '{dim}' coordinate: the output times of the trajectories are unknown")
    vals = np.asarray(ds[dim].values)
    if not np.issubdtype(vals.dtype, np.datetime64):
        units = str(ds[dim].attrs.get("units", "")).strip()
        why = f"units {units!r}" if units else "no units attribute"
        raise CaseFileError(f"{path}: the time variable {dim} could not be decoded as CF time ({why}); an OpenDrift "
                            "file has units like 'seconds since 1970-01-01 00:00:00'")
    if len(vals) == 0:
        raise CaseFileError(f"{path}: the time axis {dim} is empty (no output time)")
    nat = np.flatnonzero(np.isnat(vals))
    if len(nat):
        raise CaseFileError(f"{path}: the time variable {dim} has {len(nat)} time(s) that are not set (NaT, a fill "
                            f"value or NaN), the first at index {int(nat[0])}")
    out = np.flatnonzero((vals < _NS_RANGE[0]) | (vals > _NS_RANGE[1]))
    if len(out):
        raise CaseFileError(f"{path}: the time variable {dim} has {vals[out[0]]} at index {int(out[0])}, outside "
                            "1678..2261 (the dates datetime64[ns] holds)")
    vals = vals.astype("datetime64[ns]")
    d = np.diff(vals).astype(np.int64)
    if len(d) and not (np.all(d > 0) or np.all(d < 0)):
        raise CaseFileError(f"{path}: the output times are neither increasing nor decreasing (repeated or "
                            "shuffled times); an OpenDrift file has them in order, forward or backward")
    return vals


def _layout(ds, path: Path):
    lon, lat = _find(ds, ("lon", "longitude"), "longitude"), _find(ds, ("lat", "latitude"), "latitude")
    if lon is None or lat is None:
        have = ", ".join(map(str, ds.data_vars)) or "none"
        raise CaseFileError(f"{path}: no lon/lat variables (looked for lon/longitude and lat/latitude, or standard_name "
                            f"longitude/latitude, by trajectory and time); the file has: {have}")
    if lon.ndim != 2 or lon.dims != lat.dims:
        raise CaseFileError(f"{path}: lon and lat must both be (trajectory, time), got {lon.dims} and {lat.dims}")
    tdim = "time" if "time" in lon.dims else next((d for d in lon.dims if d in ds.variables
                                                   and np.issubdtype(ds[d].dtype, np.datetime64)), None)
    if tdim is None:
        raise CaseFileError(f"{path}: lon/lat have no time dimension (dims {lon.dims})")
    pdim = next(d for d in lon.dims if d != tdim)
    for name, v in ((lon.name, lon), (lat.name, lat)):
        if v.dtype.kind not in "fiu":
            kind = "text" if v.dtype.kind in "SUO" else str(v.dtype)
            raise CaseFileError(f"{path}: {name} holds {kind} values, not degrees")
    for v, other in ((lon, "latitude"), (lat, "longitude")):
        says = {str(v.attrs.get("standard_name", "")).strip(), str(v.attrs.get("units", "")).strip().lower()}
        if says & ({"latitude", "degrees_north", "degree_north"} if other == "latitude"
                   else {"longitude", "degrees_east", "degree_east"}):
            raise CaseFileError(f"{path}: {v.name} is described as {other} (standard_name/units "
                                f"{', '.join(sorted(x for x in says if x))}): lon and lat look swapped")
    return lon, lat, tdim, pdim


def first_time(path: str | Path) -> np.datetime64:
    """The earliest output time of a trajectory file, datetime64 UTC: the seeding time of a forward
    OpenDrift run, the estimated loss of a backtracking one (its times run backwards)."""
    path = Path(path)
    ds = _open(path)
    try:
        _, _, tdim, _ = _layout(ds, path)
        return _times(ds, tdim, path).min()  # a backtracking run's earliest time is its estimate of the loss
    finally:
        ds.close()


LEEWAY_VARIABLES = (("dw_slope", ("downwind_slope", "downwindSlope")), ("dw_offset", ("downwind_offset", "downwindOffset")),
                    ("eps_d", ("downwind_eps", "downwindEps")), ("eps_c", ("crosswind_eps", "crosswindEps")),
                    ("cw_slope", ("crosswind_slope", "crosswindSlope")),
                    ("cw_offset", ("crosswind_offset", "crosswindOffset")), ("side", ("orientation",)))


OPTIONAL_VARIABLES = (("object_type", ("object_type", "objectType")), ("age", ("age_seconds",)))


def _leeway_arrays(ds, dims) -> dict[str, np.ndarray] | None:
    """The Leeway element properties (trajectory, time) an OpenDrift Leeway run writes, if all are there
    (and its object type and the elements' ages where it writes them)."""
    out = {}
    for ours, names in LEEWAY_VARIABLES:
        name = next((n for n in names if n in ds.variables and ds[n].dims == dims), None)
        if name is None:
            return None
        out[ours] = name
    for ours, names in OPTIONAL_VARIABLES:
        name = next((n for n in names if n in ds.variables and ds[n].dims == dims), None)
        if name is not None:
            out[ours] = name
    return out


def _check_positions(lon: np.ndarray, lat: np.ndarray, names: tuple[str, str], path: Path) -> None:
    """Refuse latitudes beyond +-90 or longitudes beyond +-360 degrees (NaN: no position)."""
    with np.errstate(invalid="ignore"):
        bad_lat = np.isfinite(lat) & (np.abs(lat) > 90)
        bad_lon = np.isfinite(lon) & (np.abs(lon) > 360)
    if bad_lat.any():
        v = float(lat[bad_lat].flat[0])
        small = np.abs(lon[np.isfinite(lon)]).max(initial=0.0) <= 90  # and most latitudes too large: swapped
        swapped = ("; lon holds values within +-90: lon and lat look swapped"
                   if small and 2 * bad_lat.sum() > np.isfinite(lat).sum() else "")
        raise CaseFileError(f"{path}: {names[1]} holds {int(bad_lat.sum())} value(s) beyond +-90 degrees "
                            f"(e.g. {v:g}): not latitudes{swapped}")
    if bad_lon.any():
        raise CaseFileError(f"{path}: {names[0]} holds {int(bad_lon.sum())} value(s) beyond +-360 degrees "
                            f"(e.g. {float(lon[bad_lon].flat[0]):g}): not longitudes")


def _status(status, pdim: str, tdim: str, path: Path) -> np.ndarray:
    """The status flags (trajectory, time) as floats (NaN: no record); refused if a value is not one of
    the flag_values (without them: negative or not a whole number)."""
    if status.dtype.kind not in "fiu":
        raise CaseFileError(f"{path}: status holds {status.dtype} values, not flag numbers")
    st = np.asarray(status.transpose(pdim, tdim).values, dtype=float)
    seen = np.unique(st[np.isfinite(st)])
    values = np.atleast_1d(status.attrs.get("flag_values", []))
    if len(values):
        allowed = np.asarray(values, dtype=float)
        odd = seen[~np.isin(seen, allowed)]
        what = f"its flag_values ({', '.join(f'{v:g}' for v in allowed)}: {status.attrs.get('flag_meanings', '')})"
    else:
        odd = seen[(seen < 0) | (seen != np.round(seen))]
        what = "whole numbers >= 0 (0 = active)"
    if len(odd):
        raise CaseFileError(f"{path}: status holds {', '.join(f'{v:g}' for v in odd[:5])}, not among {what}")
    return st


def _flag_value(status, meaning: str, default: float) -> float:
    meanings = str(status.attrs.get("flag_meanings", "")).split()
    values = np.atleast_1d(status.attrs.get("flag_values", []))
    if meaning in meanings and len(values) == len(meanings):
        return float(values[meanings.index(meaning)])
    return default


@dataclass
class _Tracks:
    """A trajectory file's arrays (trajectory, time) in time order (a backtracking run's reversed)."""

    times: np.ndarray
    lon: np.ndarray
    lat: np.ndarray
    placed: np.ndarray     # has a position
    active: np.ndarray     # has a position and the status 'active'
    stranded: np.ndarray   # the status 'stranded'
    coef: dict | None      # the Leeway properties (ours -> array), if the file has them all
    names: dict | None     # ours -> the file's variable name


def _read_tracks(path: Path) -> _Tracks:
    ds = _open(path)
    try:
        lon_v, lat_v, tdim, pdim = _layout(ds, path)
        times = _times(ds, tdim, path)
        lon = np.asarray(lon_v.transpose(pdim, tdim).values, dtype=float)
        lat = np.asarray(lat_v.transpose(pdim, tdim).values, dtype=float)
        _check_positions(lon, lat, (str(lon_v.name), str(lat_v.name)), path)
        status = ds["status"] if "status" in ds.variables and ds["status"].dims == lon_v.dims else None
        placed = np.isfinite(lon) & np.isfinite(lat)
        active = placed.copy()
        stranded = np.zeros_like(placed)
        if status is not None:
            st = _status(status, pdim, tdim, path)
            active &= st == _flag_value(status, "active", 0.0)
            stranded = st == _flag_value(status, "stranded", np.nan)
        names = _leeway_arrays(ds, lon_v.dims)
        coef = ({k: np.asarray(ds[n].transpose(pdim, tdim).values, dtype=float) for k, n in names.items()}
                if names is not None else None)
    finally:
        ds.close()
    if len(times) > 1 and times[-1] < times[0]:  # a backtracking run (time steps < 0): read in time order
        times, lon, lat = times[::-1], lon[:, ::-1], lat[:, ::-1]
        placed, active, stranded = placed[:, ::-1], active[:, ::-1], stranded[:, ::-1]
        coef = {k: v[:, ::-1] for k, v in coef.items()} if coef is not None else None
    return _Tracks(times, lon, lat, placed, active, stranded, coef, names)


def read_particles(path: str | Path, when: np.datetime64) -> DriftParticles:
    """The particles active at `when` (datetime64, UTC): positions at that output time, or linear in
    time between the two around it. CaseFileError if `when` is outside the file's times, or no
    particle has a position there."""
    path = Path(path)
    tr = _read_tracks(path)
    times, lon, lat, placed, active = tr.times, tr.lon, tr.lat, tr.placed, tr.active
    when = np.datetime64(when, "ns")
    t = seconds_since(times, when)  # output times relative to `when`, s
    if t[0] > _TIME_TOL or t[-1] < -_TIME_TOL:
        raise CaseFileError(f"{path}: the trajectories cover {iso(times[0])} to {iso(times[-1])}, but the targets "
                            f"are wanted at {iso(when)} (targets.time, or mission.loss_time + mission.delay)")
    near = int(np.argmin(np.abs(t)))
    if abs(t[near]) <= _TIME_TOL:
        used = [near]
        ok = active[:, near]
        plon, plat = lon[ok, near], lat[ok, near]
    else:
        k = int(np.searchsorted(t, 0.0))  # t[k-1] < 0 < t[k]
        used = [k - 1, k]
        w = -t[k - 1] / (t[k] - t[k - 1])
        ok = active[:, k - 1] & active[:, k]
        plon = (1 - w) * lon[ok, k - 1] + w * lon[ok, k]
        plat = (1 - w) * lat[ok, k - 1] + w * lat[ok, k]
    last = used[0]  # the output times at or before `when`: 0..last
    if not placed[:, used].any():
        raise CaseFileError(f"{path}: no particle has a position at {iso(when)} (lon/lat are all NaN or fill values "
                            f"at {' and '.join(iso(times[k]) for k in used)}): the targets' time (targets.time, or "
                            "mission.loss_time + mission.delay) must fall where the file has particles")
    # the others seeded by then: their last position at or before `when`, and whether they stranded
    seen = placed[:, :last + 1]
    seeded = seen.any(axis=1)
    gone = np.flatnonzero(seeded & ~ok)
    at = last - np.argmax(seen[gone, ::-1], axis=1)
    glon, glat = lon[gone, at], lat[gone, at]
    gstr = tr.stranded[gone, :last + 1].any(axis=1)
    # the Leeway coefficients of the active ones at the last output time at or before `when` (a jibe
    # between two output times is not known)
    lw = {k: v[ok, last] for k, v in tr.coef.items()} if tr.coef is not None else None
    for k, v in (lw or {}).items():
        if not np.all(np.isfinite(v)):
            raise CaseFileError(f"{path}: the Leeway property {tr.names[k]} has no value for "
                                f"{int(np.count_nonzero(~np.isfinite(v)))} active particles at {iso(times[last])}")
    return DriftParticles(path=path, lon=plon, lat=plat, time=when, n_total=len(lon), n_inactive=int(len(lon) - ok.sum()),
                          gone_lon=glon, gone_lat=glat, gone_stranded=gstr, n_unseeded=int(np.count_nonzero(~seeded)),
                          leeway=lw)


IN_WATER, OUTSIDE, ASHORE = 0, 1, 2  # where a seeded particle is at the targets' time


def place_particles(p: DriftParticles, domain: Domain) -> tuple[np.ndarray, np.ndarray]:
    """Every particle seeded by `p.time` in the case frame: positions (N,2) m (the active ones where
    they are, the others at their last position) and where each is (N,) int8: IN_WATER (active, in
    the water polygon), OUTSIDE (outside the domain box) or ASHORE (active on land inside the box,
    or stranded / deactivated inside it). Active particles come first, in the file's order."""
    lon = np.concatenate([p.lon, p.gone_lon])
    lat = np.concatenate([p.lat, p.gone_lat])
    x, y = domain.projection.to_xy(lon, lat)
    inside = shapely.contains_xy(domain.outer, x, y)
    if len(lon) and not inside.any():
        _refuse_swapped(p, domain, lon, lat)
    wet = inside & shapely.contains_xy(domain.water, x, y)
    wet[len(p.lon):] = False  # a stranded or deactivated particle is not searched for, wherever it lies
    place = np.where(wet, IN_WATER, np.where(inside, ASHORE, OUTSIDE)).astype(np.int8)
    return np.column_stack([x, y]), place


def _refuse_swapped(p: DriftParticles, domain: Domain, lon: np.ndarray, lat: np.ndarray) -> None:
    """Particles all outside the domain that would lie in it with lon and lat swapped: refused."""
    if np.abs(lon[np.isfinite(lon)]).max(initial=0.0) > 90:
        return
    with np.errstate(all="ignore"):
        x, y = domain.projection.to_xy(lat, lon)
        hits = int(np.count_nonzero(shapely.contains_xy(domain.outer, x, y)))
    if hits * 2 >= len(lon):
        raise CaseFileError(f"{p.path}: no particle lies in the domain at {iso(p.time)}, but with lon and lat swapped "
                            f"{hits} of {len(lon)} would: lon and lat look swapped in the file")


def silverman_bandwidth(xy: np.ndarray, floor: float) -> tuple[float, float]:
    """Per-axis bandwidth (m) of a 2-D Gaussian KDE: Silverman's rule sigma * n^(-1/6) with the robust
    sigma = min(std, IQR / 1.349) (std where the IQR is 0), at least `floor` m."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(xy)
    out = []
    for k in range(2):
        v = xy[:, k]
        sd = float(np.std(v, ddof=1)) if n > 1 else 0.0
        iqr = float(np.subtract(*np.percentile(v, [75, 25]))) / 1.349 if n > 1 else 0.0
        sigma = min(sd, iqr) if iqr > 0 else sd
        out.append(max(sigma * n ** (-1.0 / 6.0), floor))
    return out[0], out[1]


def kde_density(xy: np.ndarray, cells: np.ndarray, cell_areas: np.ndarray, bandwidth: tuple[float, float],
                where: str = "targets.file") -> np.ndarray:
    """m0 (C,) 1/m^2 at cell centres (C,2) m: Gaussian KDE of the points (P,2) m with bandwidth (hx, hy) m,
    truncated at KERNEL_CUTOFF bandwidths, normalised so that sum(m0 * cell_areas) = 1."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    hx, hy = (float(b) for b in bandwidth)
    scale = np.array([1.0 / hx, 1.0 / hy])
    tree = cKDTree(np.asarray(cells, dtype=float) * scale)
    per_point = np.pi * KERNEL_CUTOFF ** 2 * hx * hy / float(np.mean(cell_areas))  # cells within the cutoff
    chunk = max(1, int(2e6 // max(per_point, 1.0)))
    m = np.zeros(len(cells))
    for a in range(0, len(xy), chunk):
        part = cKDTree(xy[a:a + chunk] * scale)
        d = tree.sparse_distance_matrix(part, KERNEL_CUTOFF, output_type="ndarray")
        m += np.bincount(d["i"], weights=np.exp(-0.5 * d["v"] ** 2), minlength=len(cells))
    mass = float(np.dot(m, cell_areas))
    if not mass > 0:
        raise CaseFileError(f"{where}: no water cell lies within {KERNEL_CUTOFF:g} bandwidths of a particle")
    return m / mass
