# SPDX-License-Identifier: GPL-3.0-or-later
"""Targets from a drift model's trajectory file (OpenDrift/Leeway): the loss time, when the
particles are taken, which are in the water, and the bandwidth of their density.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ergosearch.case.settings import SettingsError
from ergosearch.domain.epoch import iso, to_datetime64
from ergosearch.domain.geometry import Domain
from ergosearch.io.foamio import CaseFileError
from ergosearch.io.opendrift import DriftParticles, first_time, in_water, read_particles, silverman_bandwidth
from ergosearch.mesh.fvmesh import FvMesh

__all__ = ["loss_epoch", "target_epoch", "particles_in_water", "target_bandwidth"]


def loss_epoch(s: dict, track: Path | None, grid) -> np.datetime64 | None:
    """The loss of the targets: mission.loss_time, else the first time of the trajectory file, else of
    the current file; written back into the set-up. None when nothing gives one."""
    m = s["mission"]
    if m["loss_time"] is not None:
        return to_datetime64(m["loss_time"])
    epoch = None
    if track is not None:
        epoch = first_time(track)
    elif grid is not None and grid.times is not None:
        epoch = grid.times[0]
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


def particles_in_water(path: Path, when: np.datetime64, domain: Domain) -> tuple[np.ndarray, DriftParticles, int, int]:
    """The particles of a trajectory file at `when` in the water (K,2) m; the file's particles; numbers
    dropped on land and outside the box. CaseFileError if none is left."""
    p = read_particles(path, when)
    xy, n_land, n_out = in_water(p, domain)
    if len(xy) == 0:
        raise CaseFileError(f"{path}: no particle in the water at {iso(when)}: of {p.n_total}, {p.n_inactive} inactive, "
                            f"{n_land} on land, {n_out} outside the domain")
    return xy, p, n_land, n_out


def target_bandwidth(s: dict, xy: np.ndarray, mesh: FvMesh) -> tuple[float, float]:
    """The KDE bandwidth (m, per axis): targets.bandwidth, or Silverman's rule, at least one cell."""
    if s["targets"]["bandwidth"] is not None:
        b = float(s["targets"]["bandwidth"])
        return b, b
    return silverman_bandwidth(xy, float(np.sqrt(np.mean(mesh.cell_areas))))
