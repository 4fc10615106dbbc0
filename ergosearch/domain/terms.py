# SPDX-License-Identifier: GPL-3.0-or-later
"""The names several layers share, in one low place: the errors a bad input raises, the targets'
status codes, and the rows of the tables a run writes into postProcessing/ (their columns, in
order, and a named row for each). No module above writes a status as a literal or reads a table
row by position: it names the field here.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["CaseFileError", "SettingsError", "WATER", "DETECTED", "LEFT", "STRANDED", "STATUS_NAMES",
           "MetricsRow", "TimingRow", "AgentRow", "METRICS", "TIMING", "AGENTS", "TARGETS", "COMPONENTS"]


class CaseFileError(ValueError):
    """A case file is missing, malformed or inconsistent; the message names the file."""


class SettingsError(ValueError):
    """An invalid search set-up; the message names the file and the key."""


# a simulated target's status (an int8 array in the run's state and a column of targets.csv)
WATER, DETECTED, LEFT, STRANDED = 0, 1, 2, 3  # undetected in the water; detected; left the domain through the
# open sea; stranded before the search (an OpenDrift particle ashore)
STATUS_NAMES = {WATER: "in the water", DETECTED: "detected", LEFT: "left the domain", STRANDED: "stranded"}


class MetricsRow(NamedTuple):
    """A row of postProcessing/metrics.csv: at `time` (s), eta (1 - integral of m, of the initial
    probability), kappa (share of the targets detected), the shares of the probability detected,
    out through the open sea, stranded and remaining, the targets that left, the agents flying."""

    time: float
    eta: float
    kappa: float
    detected: float
    outflow: float
    stranded: float
    remaining: float
    targets_out: int
    flying: int


class TimingRow(NamedTuple):
    """A row of postProcessing/timing.csv: seconds per part of the control step ending at `time`
    (s): the planner (HEDAC: the potential and its gradient), the collision avoidance, the sensing,
    the transport of m, the simulated world (targets, flight), and the whole step."""

    time: float
    potential: float
    avoidance: float
    sensing: float
    transport: float
    targets: float
    total: float


class AgentRow(NamedTuple):
    """A row of postProcessing/agents.csv: an airborne agent at `time` (s): its position (m, case
    frame), heading (rad, counter-clockwise from +x), turn rate (rad/s) and flight number."""

    time: float
    agent: int
    x: float
    y: float
    theta: float
    omega: float
    flight: int


METRICS = list(MetricsRow._fields)
TIMING = list(TimingRow._fields)
AGENTS = list(AgentRow._fields)
TARGETS = ["id", "x", "y", "detected", "time", "agent", "status"]
COMPONENTS = TIMING[1:-1]  # the parts of a step, without its time and total
