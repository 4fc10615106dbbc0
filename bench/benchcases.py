"""The cases the benchmarks share: built once per benchmark run in its work folder."""

from __future__ import annotations

from pathlib import Path

from ergosearch.case.builder import build_case


def case_in(work: Path, name: str, template: str = "unije", overrides: list[str] = ()) -> Path:
    """work/name, built from `template` with `overrides` if it is not there yet."""
    path = work / name
    if not path.exists():
        build_case(template, path, list(overrides), force=True)
    return path
