# SPDX-License-Identifier: GPL-3.0-or-later
"""The small runs whose tables are held as data (tests/search/test_golden_tables.py): the two
templates at a small size (cavity with m on the grid, static and as particles; Unije with two
flights and the return to base) and a Unije run with a PIW-1 leeway in a 7.2 m/s wind.

`python tests/data/golden/cases.py [ROOT [NAME ...]]` runs them (or those named) and writes their
metrics.csv, agents.csv and targets.csv beside this file. The tables of the four runs without a
leeway were made so on commit de16012 (the main before the search was parted by role) and have not
changed since: m held as members (issue "An honest eta in the wind") leaves a run without a leeway
one field, byte for byte. The leeway run's tables were made again when m became the Leeway
ensemble's members (its m, and so its flights, changed by design); the test checks that today's
code writes all of them byte for byte."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")  # the kernels the tables were made with (tests/conftest.py)

HERE = Path(__file__).resolve().parent
TABLES = ("metrics.csv", "agents.csv", "targets.csv")

_CAVITY = ["mesh.fvm_cell_size=0.02", "mesh.fem_size=0.05", "control.duration=40", "control.write_interval=10",
           "targets.count=200"]
_UNIJE = ["mesh.fvm_cell_size=200", "mesh.fem_size=400", "control.duration=2400", "control.write_interval=300",
          "mission.delay=300", "mission.flights=2", "mission.endurance=1000", "mission.break=60",
          "mission.return_to_base=true", "targets.count=300", "agents.count=3"]

CASES: dict[str, tuple[str, list[str]]] = {
    "cavity": ("cavity", _CAVITY),
    "cavity-static": ("cavity", [*_CAVITY, "control.method=static"]),
    "cavity-particles": ("cavity", [*_CAVITY, "transport.scheme=particles", "transport.particles_per_cell=4"]),
    "unije": ("unije", _UNIJE),
    "unije-leeway": ("unije", [*_UNIJE, "leeway.object=PIW-1", "leeway.wind=[6.0, -4.0]"]),
}


def run_case(name: str, root: Path) -> Path:
    """Build and run one of CASES under root; returns its postProcessing folder."""
    from ergosearch.case.builder import build_case
    from ergosearch.case.folder import Case
    from ergosearch.search.loop import Search, effective_settings

    template, sets = CASES[name]
    path = build_case(template, root / name, sets).path
    case = Case(path)
    Search(case, effective_settings(case, None, [])).run(restart=True)
    return path / "postProcessing"


def main(root: str, names: list[str] | None = None) -> None:
    from ergosearch.runtime import configure

    configure()
    for name in names or list(CASES):
        post = run_case(name, Path(root))
        out = HERE / name
        out.mkdir(exist_ok=True)
        for t in TABLES:
            shutil.copyfile(post / t, out / t)
        print(name, "written")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/ergosearch-golden", sys.argv[2:])
