# SPDX-License-Identifier: GPL-3.0-or-later
"""Opening netCDF inputs (currents, winds, trajectories) with one clear message on failure."""

from __future__ import annotations

import warnings
from pathlib import Path

from ergosearch.domain.terms import CaseFileError

__all__ = ["open_netcdf"]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def open_netcdf(path: Path, what: str, key: str):
    """The xarray Dataset of `path`; CaseFileError naming the file and the set-up `key` if it is
    missing, a folder, not netCDF, or its CF times cannot be decoded (`what`: e.g. "current file")."""
    import xarray as xr

    if path.is_dir():
        raise CaseFileError(f"{path}: is a folder, not a {what} ({key} names a netCDF file)")
    if not path.is_file():
        raise CaseFileError(f"{path}: {what} is missing ({key})")
    try:
        with warnings.catch_warnings():  # dates beyond datetime64[ns] are refused by the readers, naming the time
            warnings.filterwarnings("ignore", message="Unable to decode time axis")
            return xr.open_dataset(path)
    except Exception as exc:  # netCDF4/h5netcdf/scipy raise many types on a bad file
        first = _first_line(exc)
    try:  # readable without decoding the times: say that the times are the trouble
        xr.open_dataset(path, decode_times=False).close()
    except Exception:
        raise CaseFileError(f"{path}: cannot be read as netCDF ({first})") from None
    raise CaseFileError(f"{path}: its CF times cannot be decoded ({first}); expected a time variable with units like "
                        "'seconds since 2026-07-14 00:00:00'")
