# SPDX-License-Identifier: GPL-3.0-or-later
"""Targets from a drift model's trajectory file (OpenDrift/Leeway): the loss time, when the
particles are taken, where each is then (in the water, outside the box, ashore), and the
bandwidth of their density.

Every particle seeded by the targets' time carries 1/N of the probability. m0 is the density of
those in the water, with mass K/N; the share outside the box and the share ashore (on land or
stranded) stay in the run's budget as outflow and stranded, and the simulated targets are drawn
from all N particles, so that neither eta nor kappa counts the lost share as covered.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ergosearch.domain.epoch import iso, to_datetime64
from ergosearch.domain.geometry import Domain
from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.io.opendrift import (
    ASHORE,
    IN_WATER,
    OUTSIDE,
    DriftParticles,
    first_time,
    place_particles,
    read_particles,
    silverman_bandwidth,
)
from ergosearch.mesh.fvmesh import FvMesh

__all__ = ["DriftStart", "loss_epoch", "target_epoch", "drift_start", "target_bandwidth", "IN_WATER", "OUTSIDE", "ASHORE"]


def loss_epoch(s: dict, track: Path | None, grid, wind=None) -> np.datetime64 | None:
    """The loss of the targets: mission.loss_time, else the first time of the trajectory file, else of
    the current file, else of the wind file; written back into the set-up. None when nothing gives one."""
    m = s["mission"]
    if m["loss_time"] is not None:
        return to_datetime64(m["loss_time"])
    epoch = None
    if track is not None:
        epoch = first_time(track)
    elif grid is not None and grid.times is not None:
        epoch = grid.times[0]
    elif wind is not None and wind.times is not None:
        epoch = wind.times[0]
    if epoch is not None:
        m["loss_time"] = iso(epoch)
    return epoch


def target_epoch(s: dict, epoch: np.datetime64 | None) -> np.datetime64:
    """When the targets of an OpenDrift file are taken: targets.time, else the loss + mission.delay."""
    if s["targets"]["time"] is not None:
        return to_datetime64(s["targets"]["time"])
    if epoch is None:
        raise SettingsError("mission.loss_time: unknown; set it (or targets.time) for the trajectory file")
    return np.datetime64(epoch, "ns") + np.timedelta64(int(round(float(s["mission"]["delay"]) * 1e9)), "ns")


@dataclass
class DriftStart:
    """The particles of a trajectory file at the targets' time: xy (N,2) m of every particle seeded
    by then, place (N,) int8 (IN_WATER, OUTSIDE, ASHORE), and the file's counts (`particles`)."""

    xy: np.ndarray
    place: np.ndarray
    particles: DriftParticles

    @property
    def water(self) -> np.ndarray:
        """Positions (K,2) m of the particles in the water: what m0 is the density of."""
        return self.xy[self.place == IN_WATER]

    def share(self, where: int) -> float:
        """The probability at a place (IN_WATER, OUTSIDE, ASHORE): its particles / all seeded."""
        return float(np.count_nonzero(self.place == where)) / len(self.place)

    def summary(self) -> str:
        """One line on where the particles are, for init's notes."""
        p, n = self.particles, len(self.place)
        gone = self.place[len(p.lon):] == ASHORE  # the file's inactive particles inside the box
        n_str = int(np.count_nonzero(gone & p.gone_stranded))
        n_off = int(np.count_nonzero(gone & ~p.gone_stranded))
        kinds = [f"{np.count_nonzero(self.place == IN_WATER)} in the water ({100 * self.share(IN_WATER):.1f} %, m0)",
                 f"{np.count_nonzero(self.place == OUTSIDE)} outside the domain ({100 * self.share(OUTSIDE):.1f} %, "
                 "booked as outflow)",
                 f"{np.count_nonzero(self.place == ASHORE)} ashore ({100 * self.share(ASHORE):.1f} %, booked as "
                 f"stranded; of them the drift model stranded {n_str} and deactivated {n_off})"]
        line = f"{n} of {p.n_total} particles seeded: " + ", ".join(kinds)
        return line + (f"; {p.n_unseeded} not seeded yet" if p.n_unseeded else "")


def drift_start(path: Path, when: np.datetime64, domain: Domain) -> DriftStart:
    """Where the particles of a trajectory file are at `when`. CaseFileError if none is in the water."""
    p = read_particles(path, when)
    xy, place = place_particles(p, domain)
    if not np.any(place == IN_WATER):
        raise CaseFileError(f"{path}: no particle in the water at {iso(when)}: of {p.n_total}, {p.n_inactive} inactive "
                            f"({p.n_unseeded} not seeded yet), {np.count_nonzero(place == ASHORE)} ashore, "
                            f"{np.count_nonzero(place == OUTSIDE)} outside the domain")
    return DriftStart(xy, place, p)


def target_bandwidth(s: dict, xy: np.ndarray, mesh: FvMesh) -> tuple[float, float]:
    """The KDE bandwidth (m, per axis): targets.bandwidth, or Silverman's rule, at least one cell."""
    if s["targets"]["bandwidth"] is not None:
        b = float(s["targets"]["bandwidth"])
        return b, b
    return silverman_bandwidth(xy, float(np.sqrt(np.mean(mesh.cell_areas))))
