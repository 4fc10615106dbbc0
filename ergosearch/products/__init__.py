# SPDX-License-Identifier: GPL-3.0-or-later
"""A run's products, for the tools a crew and an analyst use: the tracks (GeoJSON), m (CF-netCDF),
and the flight plans (QGroundControl .plan, MAVLink waypoints, KML, GPX). Each is made from the
case folder alone (what the run wrote into it). `check_products` checks, before any is written,
the options and that each file to be replaced is one ergosearch wrote."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ergosearch.case.folder import Case
from ergosearch.domain.terms import CaseFileError
from ergosearch.products.exports import is_geographic, write_m_netcdf, write_trajectories_geojson
from ergosearch.products.plans import check_eps, check_plans_folder, write_flight_plans

__all__ = ["write_run_products", "write_trajectories_geojson", "write_m_netcdf", "write_flight_plans",
           "check_products", "check_run_writes", "ours_geojson", "ours_netcdf", "is_geographic"]

MAX_READ = 2**30  # bytes of an existing product read to tell whether it is ergosearch's


def write_run_products(case: Path) -> None:
    """What a finished run on Earth (a geojson domain) writes beside its tables: the GeoJSON tracks,
    m.nc and the flight plans (real data out: GIS and SAR tools, an autopilot, Google Earth open
    them). A case without a position on Earth gets none."""
    if is_geographic(case):
        check_products(case, grid=False)  # the grid's size was checked before the run
        write_trajectories_geojson(case)
        write_m_netcdf(case)
        write_flight_plans(case)


def ours_geojson(path: Path) -> bool:
    """Whether a GeoJSON file is the agents' tracks ergosearch writes (a FeatureCollection named
    '<case name> agent trajectories', each feature with its agent, flight and times)."""
    try:
        if path.stat().st_size > MAX_READ:
            return False
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return False
    feats = doc.get("features") if isinstance(doc, dict) else None
    return (doc.get("type") == "FeatureCollection" and str(doc.get("name", "")).endswith(" agent trajectories")
            and isinstance(feats, list) and all(isinstance(f, dict) and isinstance(f.get("properties"), dict)
                                                and {"agent", "flight", "times"} <= set(f["properties"]) for f in feats))


def ours_netcdf(path: Path) -> bool:
    """Whether a netCDF file is an m.nc ergosearch wrote (its global `source` names ergosearch)."""
    import netCDF4

    try:
        with open(path, "rb") as f:
            if f.read(8) != b"\x89HDF\r\n\x1a\n":
                return False
        with netCDF4.Dataset(path) as ds:
            return str(getattr(ds, "source", "")).startswith("ergosearch ")
    except (OSError, RuntimeError, ValueError):
        return False


def _check_replace(path: Path, ours) -> None:
    if path.is_symlink() or (os.path.lexists(path) and not path.is_file()):
        raise CaseFileError(f"{path}: {'a link' if path.is_symlink() else 'not a file'}, where ergosearch writes "
                            f"its {path.name}: move it away")
    if path.is_file() and not ours(path):
        raise CaseFileError(f"{path}: not a {path.suffix[1:]} file ergosearch wrote; it replaces only its own: move it "
                            "away or give another --out")


def check_products(case: str | Path | Case, out: Path | None = None, spacing: float | None = None,
                   tolerance: float = 10.0, grid: bool = True) -> None:
    """Everything an export (or a run's end) could refuse, checked before any file is written: the
    options (the grid's size too), and that `out` (default CASE/postProcessing) is a folder whose
    trajectories.geojson, m.nc and plans/ are absent or ergosearch's. `case`: a folder or its Case;
    `grid`: check the size of m.nc's grid too (it reads the mesh)."""
    from ergosearch.case.output import written_times
    from ergosearch.products.exports import MAX_GRID_VALUES, check_export_paths, geographic_case, lonlat_grid

    if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"--spacing: the grid spacing of m.nc must be a number of metres > 0, got {spacing:g}")
    check_eps(tolerance)
    geographic = isinstance(case, Case) and case.settings["domain"]["kind"] == "geojson"
    c = case if geographic else geographic_case(case.path if isinstance(case, Case) else case)  # refused: no geojson
    folder = Path(out) if out is not None else c.layout.post
    if os.path.lexists(folder) and not folder.is_dir():
        raise CaseFileError(f"{folder}: not a folder (the exports are written into it): move it away or give another "
                            "--out")
    _check_replace(folder / "trajectories.geojson", ours_geojson)
    _check_replace(folder / "m.nc", ours_netcdf)
    check_plans_folder(folder / "plans")
    check_export_paths(c, None if out is None else folder)  # no planted link among them, nor a folder out
    if not grid:
        return
    h = spacing or float(np.sqrt(np.mean(c.mesh.cell_areas)))
    lon, lat = lonlat_grid(tuple(c.settings["domain"]["bbox"]), h)
    n_times = len(written_times(c.path, state=False))
    if lon.size * lat.size * max(1, n_times) > MAX_GRID_VALUES:
        raise ValueError(f"--spacing: {h:g} m gives {lon.size} x {lat.size} grid points x {n_times} times "
                         f"({8 * lon.size * lat.size * n_times / 1e9:.3g} GB of values); at most {MAX_GRID_VALUES:,}: "
                         "take a coarser spacing")


def check_run_writes(c: Case, steps, k0: int, restart: bool) -> None:
    """Refuse, before a run writes anything, a folder it would write a time into that holds what
    ergosearch did not write (`case.output.check_free`), and end products it could not replace.
    `steps`: the run's `search.runsetup.Steps`; `k0`: its first step."""
    from ergosearch.case.layout import time_name
    from ergosearch.case.output import check_free, latest_time

    start = 0.0 if restart else (latest_time(c.path) or 0.0)
    for d in c.path.iterdir():
        name = d.name[:-4] if d.name.endswith(".tmp") else d.name
        try:
            t = float(name)
        except ValueError:
            continue
        k = round(t / steps.dt) if math.isfinite(t) else -1
        if t > start + 1e-9 and k0 < k <= steps.n_steps and time_name(k * steps.dt) == name and (
                k % steps.write_every == 0 or k == steps.n_steps):
            check_free(c.path, [k * steps.dt])
    if c.settings["domain"]["kind"] == "geojson":
        check_products(c)
