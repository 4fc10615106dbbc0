# SPDX-License-Identifier: GPL-3.0-or-later
"""Date-times at the edges: ISO 8601 text in the set-up, numpy datetime64 (UTC) for data files,
seconds relative to the loss of the targets (t = 0) inside.

The set-up holds date-times as ISO 8601 text in UTC, `YYYY-MM-DDTHH:MM:SSZ` (fractions of a
second kept). Text with an offset is converted to UTC; text without one is taken as UTC, as
CF files without a time zone are.
"""

from __future__ import annotations

import datetime as _dt

import numpy as np

__all__ = ["parse_iso", "to_datetime64", "iso", "seconds_since"]


def parse_iso(value: object) -> str:
    """ISO 8601 text (or a datetime / date, as YAML reads unquoted dates) as normalised UTC text
    `YYYY-MM-DDTHH:MM:SS[.ffffff]Z`; ValueError if it is not a date-time."""
    if isinstance(value, _dt.datetime):
        d = value
    elif isinstance(value, _dt.date):
        d = _dt.datetime(value.year, value.month, value.day)
    elif isinstance(value, str):
        text = value.strip()
        try:
            d = _dt.datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith(("Z", "z")) else text)
        except ValueError:
            raise ValueError(f"not an ISO 8601 date-time: {value!r} (e.g. 2026-07-14T03:30:00Z)") from None
    else:
        raise ValueError(f"not an ISO 8601 date-time: {value!r} (e.g. 2026-07-14T03:30:00Z)")
    if d.tzinfo is not None:
        d = d.astimezone(_dt.UTC).replace(tzinfo=None)
    text = d.isoformat(timespec="microseconds" if d.microsecond else "seconds")
    return text + "Z"


def to_datetime64(value: object) -> np.datetime64:
    """A date-time (ISO text, datetime or datetime64) as numpy datetime64[ns] in UTC."""
    if isinstance(value, np.datetime64):
        return value.astype("datetime64[ns]")
    return np.datetime64(parse_iso(value)[:-1], "ns")


def iso(t: np.datetime64) -> str:
    """A datetime64 (UTC) as ISO 8601 text `YYYY-MM-DDTHH:MM:SS[.fff]Z`."""
    text = str(np.datetime_as_string(np.datetime64(t, "ms"), unit="ms"))
    return (text[:-4] if text.endswith(".000") else text) + "Z"


def seconds_since(t, epoch: np.datetime64) -> np.ndarray:
    """Seconds (float) from `epoch` to datetime64 value(s) `t`."""
    return (np.asarray(t, dtype="datetime64[ns]") - np.datetime64(epoch, "ns")) / np.timedelta64(1, "s")
