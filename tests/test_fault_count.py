"""The fault suite's size: every fault held by tests/test_bad_input.py and the tests/test_faults_*.py
files beside it (each file says how many distinct faults it holds, N_FAULTS, counted from its own
lists). The issue that asked for the second round of faults wants at least 200 held."""

from __future__ import annotations

import importlib
from pathlib import Path

HERE = Path(__file__).resolve().parent


def held() -> dict[str, int]:
    import test_bad_input as first

    counts = {"test_bad_input": len(first.RUN) + len(first.OTHER) + len(first.EXPORT) + 1}
    for p in sorted(HERE.glob("test_faults_*.py")):
        counts[p.stem] = int(importlib.import_module(p.stem).N_FAULTS)
    return counts


def test_the_suite_holds_at_least_two_hundred_faults():
    counts = held()
    assert sum(counts.values()) >= 200, counts


if __name__ == "__main__":  # python tests/test_fault_count.py -> bench/results/faults.json (the README's counts)
    import json
    import sys

    sys.path.insert(0, str(HERE))
    c = held()
    out = HERE.parent / "bench/results/faults.json"
    out.write_text(json.dumps({"command": "python tests/test_fault_count.py", "per_file": c,
                               "total": sum(c.values())}, indent=1) + "\n")
    print(c, sum(c.values()), "->", out)
