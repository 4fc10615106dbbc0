"""The search parted by role computes what the search before it did: the metrics, agents and
targets tables of small template runs, byte for byte against the tables that commit de16012 wrote
(held in tests/data/golden/, made by tests/data/golden/cases.py there, with the numpy, scipy and
numba pyproject.toml pins: another build may sum in another order and move last digits), and of a
leeway run against those made when m became the Leeway ensemble's members (the runs without a
leeway are one member: their tables did not change).

A refactoring that changes one operation's order in a float sum fails here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"
_spec = importlib.util.spec_from_file_location("golden_cases", GOLDEN / "cases.py")
cases = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cases)


@pytest.mark.parametrize("name", list(cases.CASES))
def test_tables_are_those_of_the_search_before_the_parting(name, tmp_path):
    post = cases.run_case(name, tmp_path)
    for table in cases.TABLES:
        held = (GOLDEN / name / table).read_bytes()
        now = (post / table).read_bytes()
        if now != held:
            a, b = held.decode().splitlines(), now.decode().splitlines()
            first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            pytest.fail(f"{name}/{table} differs from the held table at line {first + 1} "
                        f"(held {len(a)} lines, now {len(b)}):\n  held: {a[first] if first < len(a) else '(end)'}\n"
                        f"  now:  {b[first] if first < len(b) else '(end)'}")
