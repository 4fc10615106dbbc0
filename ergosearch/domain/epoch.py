# SPDX-License-Identifier: GPL-3.0-or-later
"""Date-times at the edges: ISO 8601 text in the set-up, numpy datetime64 (UTC) for data files,
seconds relative to the loss of the targets (t = 0) inside.

The set-up holds date-times as ISO 8601 text in UTC, `YYYY-MM-DDTHH:MM:SSZ` (fractions of a
second kept). Text with an offset is converted to UTC; text without one is taken as UTC, as
CF files without a time zone are. A zone offset is between -23:59 and +23:59.

The clock of the data files and products is numpy datetime64[ns], which holds only the years
1678 to 2261 (`CLOCK_MIN`, `CLOCK_MAX`); beyond them it wraps round silently, so a date-time
outside them is refused (`in_clock`), as is a conversion that would wrap (`to_datetime64`).
"""

from __future__ import annotations

import datetime as _dt
import re

import numpy as np

__all__ = ["parse_iso", "to_datetime64", "iso", "seconds_since", "in_clock", "CLOCK_MIN", "CLOCK_MAX"]

CLOCK_MIN = _dt.datetime(1678, 1, 1)   # datetime64[ns] holds 1677-09-21 .. 2262-04-11: whole years inside
CLOCK_MAX = _dt.datetime(2262, 1, 1)
_OFFSET = re.compile(r"[T ]\d{2}(?::?\d{2}(?::?\d{2}(?:[.,]\d+)?)?)?\s*([+-])(\d{2}):?(\d{2})?$")
_EXAMPLE = "(e.g. 2026-07-14T03:30:00Z)"


def _check_offset(text: str) -> None:
    """ValueError for a zone offset that is no offset (hours >= 24 or minutes >= 60)."""
    m = _OFFSET.search(text)
    if m is not None and (int(m.group(2)) >= 24 or int(m.group(3) or 0) >= 60):
        raise ValueError(f"{text!r}: the zone offset {m.group(1)}{m.group(2)}:{m.group(3) or '00'} is out of "
                         "range; it must be between -23:59 and +23:59 (e.g. +02:00 for CEST, Z for UTC)")


def parse_iso(value: object) -> str:
    """ISO 8601 text (or a datetime / date, as YAML reads unquoted dates) as normalised UTC text
    `YYYY-MM-DDTHH:MM:SS[.ffffff]Z`; ValueError if it is not a date-time."""
    if isinstance(value, _dt.datetime):
        d = value
    elif isinstance(value, _dt.date):
        d = _dt.datetime(value.year, value.month, value.day)
    elif isinstance(value, str):
        text = value.strip()
        _check_offset(text)
        try:
            d = _dt.datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith(("Z", "z")) else text)
        except ValueError:
            raise ValueError(f"not an ISO 8601 date-time: {value!r} {_EXAMPLE}") from None
    else:
        raise ValueError(f"not an ISO 8601 date-time: {value!r} {_EXAMPLE}")
    if d.tzinfo is not None:
        try:
            d = d.astimezone(_dt.UTC).replace(tzinfo=None)
        except OverflowError:
            raise ValueError(f"{value!s}: in UTC, outside the years 1 to 9999 a date-time can have") from None
    text = d.isoformat(timespec="microseconds" if d.microsecond else "seconds")
    return text + "Z"


def in_clock(text: str, plus_seconds: float = 0.0) -> None:
    """ValueError unless the UTC date-time `text` (as `parse_iso` writes it), and it plus
    `plus_seconds`, are within what the clock (datetime64[ns]) holds."""
    d = _dt.datetime.fromisoformat(text.removesuffix("Z"))
    try:
        end = d + _dt.timedelta(seconds=float(plus_seconds))
    except OverflowError:
        end = _dt.datetime.max
    if not (CLOCK_MIN <= d < CLOCK_MAX):
        raise ValueError(f"{text} is outside the years {CLOCK_MIN.year} to {CLOCK_MAX.year - 1} that the clock of "
                         "the data files, plans, KML and GPX (numpy datetime64[ns]) holds")
    if not (CLOCK_MIN <= end < CLOCK_MAX):
        raise ValueError(f"{text} plus {plus_seconds:g} s ends after {CLOCK_MAX.date()}, beyond what the clock "
                         f"of the data files, plans, KML and GPX (numpy datetime64[ns]) holds")


def to_datetime64(value: object) -> np.datetime64:
    """A date-time (ISO text, datetime or datetime64) as numpy datetime64[ns] in UTC; ValueError for
    one outside what datetime64[ns] holds (it would wrap round)."""
    if isinstance(value, np.datetime64):
        if np.isnat(value):
            raise ValueError("not a date-time: NaT")
        lo, hi = np.datetime64(CLOCK_MIN, "s"), np.datetime64(CLOCK_MAX, "s")
        if not (lo <= value.astype("datetime64[s]") < hi):
            raise ValueError(f"{value} is outside the years {CLOCK_MIN.year} to {CLOCK_MAX.year - 1} that "
                             "datetime64[ns] holds")
        return value.astype("datetime64[ns]")
    text = parse_iso(value)
    in_clock(text)
    return np.datetime64(text[:-1], "ns")


def iso(t: np.datetime64) -> str:
    """A datetime64 (UTC) as ISO 8601 text `YYYY-MM-DDTHH:MM:SS[.fff]Z`."""
    text = str(np.datetime_as_string(np.datetime64(t, "ms"), unit="ms"))
    return (text[:-4] if text.endswith(".000") else text) + "Z"


def seconds_since(t, epoch: np.datetime64) -> np.ndarray:
    """Seconds (float) from `epoch` to datetime64 value(s) `t`."""
    return (np.asarray(t, dtype="datetime64[ns]") - np.datetime64(epoch, "ns")) / np.timedelta64(1, "s")
