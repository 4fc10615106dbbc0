"""Units and times where people use them: values with units (pint) and ISO 8601 durations go to SI
at the edge, the case file holds SI, and a time without a zone is refused."""

from __future__ import annotations

import pytest
import yaml

from ergosearch.case.settings import apply_overrides, validate
from ergosearch.domain.terms import SettingsError
from ergosearch.domain.units import iso_duration, to_si


@pytest.mark.parametrize("text, unit, si", [
    ("19.4kn", "m/s", 19.4 * 1852 / 3600), ("19.4 knot", "m/s", 19.4 * 1852 / 3600), ("36 km/h", "m/s", 10.0),
    ("0.027 nmi", "m", 0.027 * 1852), ("2 km", "m", 2000.0), ("50", "m", 50.0),
    ("3h", "s", 10800.0), ("90 min", "s", 5400.0), ("PT3H", "s", 10800.0), ("PT1H30M", "s", 5400.0),
    ("P1DT2H", "s", 93600.0), ("P2W", "s", 1209600.0), ("PT0.5S", "s", 0.5),
    ("1 km^2", "m^2", 1e6), ("5 m^2/s", "m^2/s", 5.0), ("18000 cm^2/s", "m^2/s", 1.8),
])
def test_quantities_go_to_si(text, unit, si):
    assert to_si(text, unit) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("text, unit, says", [
    ("3 kg", "m", "not in units of length"), ("20 kn", "s", "not in units of time"),
    ("fast", "m/s", "not a number with a unit"), ("P2M", "s", "months or years"), ("P1Y", "s", "months or years"),
    ("1e400 m", "m", "not a finite value"), ("(( m", "m", "not a number with a unit"),
])
def test_bad_quantities_say_what_is_expected(text, unit, says):
    with pytest.raises(ValueError, match=says):
        to_si(text, unit)


def test_iso_durations():
    assert iso_duration("pt15m") == 900.0
    assert iso_duration("3h") is None and iso_duration("P") is None and iso_duration("PT") is None


def test_set_up_values_with_units_are_stored_in_si():
    raw = apply_overrides({}, ["agents.speed=19.4kn", "agents.clearance=0.027 nmi", "mission.delay=3h",
                               "mission.break=PT20M", "agents.min_turn_radius=0.054 nmi", "control.dt=3 s",
                               "mission.loss_time=2026-07-14T03:30:00+02:00", "targets.areas=[{kind: uniform, "
                               "centre: [0.5, 0.5], radius: 0.1}]"])
    s = validate(raw, "--set")
    assert s["agents"]["speed"] == pytest.approx(9.98022222)
    assert s["agents"]["clearance"] == pytest.approx(50.004)
    assert s["mission"]["delay"] == 10800.0 and s["mission"]["break"] == 1200.0
    assert s["mission"]["loss_time"] == "2026-07-14T01:30:00Z"   # normalised to UTC
    dumped = yaml.safe_load(yaml.safe_dump(s))
    assert isinstance(dumped["agents"]["speed"], float)          # the case file holds SI numbers


@pytest.mark.parametrize("value", ["2026-07-14T03:30:00", "2026-07-14 03:30", "2026-07-14"])
def test_a_time_without_a_zone_is_refused(value):
    with pytest.raises(SettingsError, match=r"mission.loss_time: .* has no time zone; give one"):
        validate(apply_overrides({}, [f"mission.loss_time={value}"]), "--set")


def test_a_unit_of_the_wrong_kind_names_the_key():
    with pytest.raises(SettingsError, match=r"--set: agents.speed: '3 nmi' is not in units of length / time"):
        validate(apply_overrides({}, ["agents.speed=3 nmi"]), "--set")
