# SPDX-License-Identifier: GPL-3.0-or-later
"""A run's products, for the tools a crew and an analyst use: the tracks (GeoJSON), m (CF-netCDF),
and the flight plans (QGroundControl .plan, MAVLink waypoints, KML, GPX). Each is made from the
case folder alone (what the run wrote into it)."""

from __future__ import annotations

from pathlib import Path

from ergosearch.products.exports import is_geographic, write_m_netcdf, write_trajectories_geojson
from ergosearch.products.plans import write_flight_plans

__all__ = ["write_run_products", "write_trajectories_geojson", "write_m_netcdf", "write_flight_plans"]


def write_run_products(case: Path) -> None:
    """What a finished run on Earth (a geojson domain) writes beside its tables: the GeoJSON tracks,
    m.nc and the flight plans (real data out: GIS and SAR tools, an autopilot, Google Earth open
    them). A case without a position on Earth gets none."""
    if is_geographic(case):
        write_trajectories_geojson(case)
        write_m_netcdf(case)
        write_flight_plans(case)
