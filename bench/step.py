"""A whole control step of the search (potential, avoidance, sensing, transport, targets) on
the unije template (9.5k FEM nodes, 60k FVM cells, 5 agents, 1000 targets), and the whole
cavity scenario of the paper (4500 steps)."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from benchcases import case_in

from ergosearch.case.folder import Case
from ergosearch.search.loop import Search, effective_settings

COMPONENTS = ["potential", "avoidance", "sensing", "transport", "targets", "total"]


def bench_step(repeat: int, work: Path) -> list[dict]:
    c = Case(case_in(work, "init-unije"))
    # steps of a flight (the template's first 3 h nobody flies): the mission from t = 0
    search = Search(c, effective_settings(c, None, ["mission.delay=0"]))
    search.reset()
    for _ in range(20):  # warm-up: compiled kernels, caches; all 5 agents take off meanwhile
        search.step()
    assert int(search.mission.flight.astype(bool).sum()) == search.setup.n_agents
    per = {k: [] for k in COMPONENTS}
    for _ in range(max(50, 20 * repeat)):
        for k, v in zip(COMPONENTS, search.step()[1:]):
            per[k].append(v)
    rows = [{"name": f"control step on unije: {k}", "seconds": per[k],
             "target_s": 0.020 if k == "total" else None} for k in COMPONENTS]
    rows[-1]["realtime_factor"] = search.setup.steps.dt / statistics.median(per["total"])
    ch = search.estimator.field.transport.choice  # how often the transport ran in numba's threads
    rows[-1]["transport_parallel_share"] = ch.parallel_calls / max(1, ch.parallel_calls + ch.serial_calls)
    return rows


def _whole_run(work: Path, template: str) -> tuple[float, object]:
    """Wall time (s) and summary of a whole run of the template at its default size."""
    c = Case(case_in(work, f"{template}-scenario", template))
    t0 = time.perf_counter()
    summary = Search(c, c.settings).run(restart=True)
    return time.perf_counter() - t0, summary


def bench_cavity_scenario(repeat: int, work: Path) -> list[dict]:
    wall, _ = _whole_run(work, "cavity")
    return [{"name": "whole cavity scenario (T = 900 s, 4500 steps, dynamic)", "seconds": [wall], "target_s": 120.0}]


def bench_unije_mission(repeat: int, work: Path) -> list[dict]:
    """The whole Unije mission by the CLI's own code (3 h of drift, 6 flights, 5 breaks; 7100 steps),
    with compensation; the slowest step against dt = 3 s. One run (about a minute and a half)."""
    wall, summary = _whole_run(work, "unije")
    return [{"name": f"whole unije mission (T = 21300 s, 7100 steps, 6 flights): eta {summary.eta:.3f}, "
                     f"kappa {summary.kappa:.3f}; slowest step {1000 * summary.max_step_seconds:.0f} ms "
                     f"(dt = 3000 ms)",
             "seconds": [wall], "target_s": 180.0, "max_step_s": summary.max_step_seconds}]
