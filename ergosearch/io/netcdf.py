# SPDX-License-Identifier: GPL-3.0-or-later
"""Opening netCDF inputs (currents, trajectories) with one clear message on failure."""

from __future__ import annotations

from pathlib import Path

from ergosearch.domain.terms import CaseFileError

__all__ = ["open_netcdf"]


def open_netcdf(path: Path, what: str, key: str):
    """The xarray Dataset of `path`; CaseFileError naming the file and the set-up `key` if it is
    missing or not netCDF (`what`: e.g. "current file")."""
    import xarray as xr

    if not path.is_file():
        raise CaseFileError(f"{path}: {what} is missing ({key})")
    try:
        return xr.open_dataset(path)
    except Exception as exc:  # netCDF4/h5netcdf/scipy raise many types on a bad file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CaseFileError(f"{path}: cannot be read as netCDF ({first})") from None
