# SPDX-License-Identifier: GPL-3.0-or-later
"""Quantities with units where people use them, to SI at the edge: `to_si("19.4 kn", "m/s")`.

Set-up values may be given as text with a unit — `20kn`, `0.1 nmi`, `2h`, `90 min`, `5 km`,
`3 m^2/s` — read by pint (a maintained units library: knots, nautical miles, hours, ...), or as
an ISO 8601 duration for times (`PT3H`, `PT1H30M`, `P1DT2H`; months and years are refused, having
no fixed length). A bare number is taken in the key's own SI unit. Everything inside ergosearch is
SI; the case file holds the SI value.
"""

from __future__ import annotations

import math
import re

__all__ = ["to_si", "iso_duration"]

_ISO = re.compile(r"^P(?:(?P<w>\d+(?:[.,]\d+)?)W)?(?:(?P<d>\d+(?:[.,]\d+)?)D)?"
                  r"(?:T(?:(?P<h>\d+(?:[.,]\d+)?)H)?(?:(?P<m>\d+(?:[.,]\d+)?)M)?(?:(?P<s>\d+(?:[.,]\d+)?)S)?)?$")
_SECONDS = {"w": 604800.0, "d": 86400.0, "h": 3600.0, "m": 60.0, "s": 1.0}
_registry = None


def iso_duration(text: str) -> float | None:
    """Seconds of an ISO 8601 duration (PnW, PnDTnHnMnS), None if the text is not one; ValueError
    for months or years (no fixed length)."""
    t = text.strip().upper()
    if not t.startswith("P"):
        return None
    if re.match(r"^P(\d+([.,]\d+)?Y)|^P[^T]*\d+([.,]\d+)?M", t):
        raise ValueError(f"{text!r}: an ISO 8601 duration in months or years has no fixed length; give days, "
                         "hours, minutes or seconds (e.g. P30D, PT3H)")
    m = _ISO.match(t)
    if m is None or t in ("P", "PT") or t.endswith("T"):
        return None
    return sum(float(v.replace(",", ".")) * _SECONDS[k] for k, v in m.groupdict().items() if v)


def _ureg():
    global _registry
    if _registry is None:
        import pint

        _registry = pint.UnitRegistry()
    return _registry


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_UNIT = r"[^\W\d][\w°]*(?:\s*(?:\^|\*\*)\s*[-+]?\d)?"
_QUANTITY = re.compile(rf"^\s*(?P<number>{_NUMBER})\s*(?P<unit>{_UNIT}(?:\s*[*/]?\s*{_UNIT})*)?\s*$")
MAX_TEXT = 64  # characters of a value with a unit


def to_si(text: str, unit: str) -> float:
    """The value of `text` (a number with a unit, or an ISO 8601 duration for unit "s") in the SI
    `unit` ("m", "s", "m/s", "m^2", "m^2/s", ...); ValueError saying what was expected.

    The text is one number and a unit made of unit names, `*`, `/` and one-digit powers: no
    arithmetic, no expressions (pint never sees anything else). A unit of another dimension,
    a dimensionless one included (`20 percent` for a speed), is refused; a bare number is in `unit`."""
    if len(text) > MAX_TEXT:
        raise ValueError(f"{text[:MAX_TEXT]!r}...: longer than {MAX_TEXT} characters; give a number and a unit, "
                         f"e.g. {_example(unit)}")
    if unit == "s":
        seconds = iso_duration(text)
        if seconds is not None:
            return seconds
    m = _QUANTITY.match(text)
    if m is None:
        raise ValueError(f"{text!r}: not a number with a unit; e.g. {_example(unit)}")
    if not m.group("unit"):
        value = float(m.group("number"))  # a bare number: in the key's own unit
        if not math.isfinite(value):
            raise ValueError(f"{text!r}: not a finite value")
        return value
    ureg = _ureg()
    import pint

    try:
        value = float(ureg.Quantity(text.strip()).to(unit).magnitude)
    except pint.errors.DimensionalityError:
        want = ureg.Quantity(1, unit)
        raise ValueError(f"{text!r} is not in units of {_kind(want)} ({unit}, e.g. {_example(unit)})") from None
    except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError, AttributeError, TypeError,
            ValueError, AssertionError, SyntaxError, ZeroDivisionError, OverflowError, _token_error()) as exc:
        raise ValueError(f"{text!r}: not a number with a unit ({type(exc).__name__}); e.g. {_example(unit)}") from None
    if not math.isfinite(value):
        raise ValueError(f"{text!r}: not a finite value")
    return value


def _token_error():  # pint's parser raises tokenize.TokenError on some garbage
    import tokenize

    return tokenize.TokenError


def _kind(q) -> str:
    return str(q.dimensionality).replace("[", "").replace("]", "")


def _example(unit: str) -> str:
    return {"m": "'0.027 nmi' or '50 m'", "s": "'3h', '90 min' or 'PT3H'", "m/s": "'19.4kn' or '10 m/s'",
            "m^2": "'1 km^2'", "m^2/s": "'5 m^2/s'"}.get(unit, f"'1 {unit}'")
