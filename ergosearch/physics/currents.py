"""The templates' currents on the finite-volume mesh.

- `lattice_flow`: a flow computed elsewhere on a lattice (the paper's cavity flow, simpleFoam
  k-omega SST, shipped with the cavity template), put on any mesh of the domain and scaled.
- `cavity_flow`: a steady lid-driven Stokes flow around the obstacles (scikit-fem Taylor-Hood
  on the FEM mesh), sampled at the cell centres and scaled so that the flow the transport
  uses (projected fluxes) has the requested area-mean speed.
- `channel_flow`: a transient potential (irrotational) current through the open sea, tangent
  to the coast: a far-field stream whose direction turns and whose speed swings like a tide,
  as time snapshots. Potential flow is linear in the far field, so two basis solutions (far
  field east and north), each one projection on the FVM mesh, give every snapshot.
- `currents_on_mesh`: a current read from a CF-netCDF file (`io.cfcurrents`) on the cells: see
  that module's doc for how it is sampled, and `currents_on_mesh` for the times taken.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ergosearch.domain.epoch import iso, seconds_since
from ergosearch.domain.geometry import Projection
from ergosearch.domain.terms import CaseFileError
from ergosearch.io.cfcurrents import TIME_TOL, CurrentGrid, sample_grid
from ergosearch.mesh.femmesh import FemMesh
from ergosearch.mesh.fvmesh import FvMesh
from ergosearch.physics.flow import Projector, cell_velocity, interpolate_to_faces, mean_speed, project, uniform_flux
from ergosearch.physics.stokes import lid_driven_stokes

__all__ = ["Snapshots", "cavity_flow", "lattice_flow", "channel_flow", "currents_on_mesh", "CurrentsReport", "M2_PERIOD"]

M2_PERIOD = 44712.0  # principal lunar semi-diurnal tide, s


@dataclass
class Snapshots:
    """Cell velocities (S, C, 3) m/s at times (S,) s."""

    times: np.ndarray
    velocity: np.ndarray


def _scaled(fvm: FvMesh, u: np.ndarray, mean: float) -> np.ndarray:
    """Cell velocities u (C,3) m/s scaled so that the projected fluxes' reconstructed velocity has
    area-mean speed `mean` m/s (the flow the transport uses)."""
    flux, _ = project(fvm, interpolate_to_faces(fvm, u))
    s = mean_speed(fvm, cell_velocity(fvm, flux))
    return u * (mean / s) if s > 0 else u


def cavity_flow(fvm: FvMesh, fem: FemMesh, mean: float, walls: str = "walls") -> np.ndarray:
    """Cell velocities (C,3) m/s of the lid-driven Stokes flow (lid: the top edge of `walls`, +x),
    scaled so that the projected fluxes' reconstructed velocity has area-mean speed `mean` m/s."""
    edges = fem.boundary_edges[walls]
    ytop = fem.points[:, 1].max()
    tol = 1e-9 * max(1.0, abs(ytop))
    on_top = np.all(np.abs(fem.points[edges, 1] - ytop) <= tol, axis=1)
    flow = lid_driven_stokes(fem.points, fem.triangles, edges[on_top], (1.0, 0.0))
    u = np.zeros((fvm.n_cells, 3))
    u[:, :2] = flow.velocity(fvm.cell_centres[:, :2])
    return _scaled(fvm, u, mean)


def lattice_flow(fvm: FvMesh, field: dict, mean: float) -> np.ndarray:
    """Cell velocities (C,3) m/s of a flow given on a lattice of square cells (`field`: u (K,2) m/s at
    cells i, j (K,) of the lattice x0, y0, h, nx, ny, m), bilinear at the cell centres of `fvm`
    (lattice cells without a value, and beyond the lattice, count as still water: walls and
    obstacles), scaled so that the projected fluxes' reconstructed velocity has area-mean speed
    `mean` m/s. On the lattice's own mesh it returns the field itself, scaled."""
    from scipy.ndimage import map_coordinates

    x0, y0, h = float(field["x0"]), float(field["y0"]), float(field["h"])
    nx, ny = int(field["nx"]), int(field["ny"])
    grid = np.zeros((2, ny, nx))
    grid[:, field["j"], field["i"]] = np.asarray(field["u"], dtype=float).T
    xy = fvm.cell_centres[:, :2]
    coords = np.stack([(xy[:, 1] - y0) / h - 0.5, (xy[:, 0] - x0) / h - 0.5])
    u = np.zeros((fvm.n_cells, 3))
    for k in range(2):
        u[:, k] = map_coordinates(grid[k], coords, order=1, mode="constant", cval=0.0)
    return _scaled(fvm, u, mean)


def far_field(times: np.ndarray, heading_start: float, heading_end: float, variation: float,
              duration: float) -> np.ndarray:
    """Far-field velocity directions times relative speed (S,2): heading (deg clockwise from grid
    north, the direction the water flows toward) turning linearly, speed 1 + variation*sin(2 pi t / M2)."""
    frac = np.clip(times / duration, 0.0, 1.0)
    h = np.radians(heading_start + (heading_end - heading_start) * frac)
    s = 1.0 + variation * np.sin(2 * np.pi * times / M2_PERIOD)
    return np.column_stack([s * np.sin(h), s * np.cos(h)])


def channel_flow(fvm: FvMesh, speed: float, max_speed: float, heading_start: float, heading_end: float,
                 variation: float, duration: float, interval: float) -> Snapshots:
    """Transient potential flow through the open sea, snapshots every `interval` s over `duration` s.

    `speed` (m/s) is the mean far-field speed; cell speeds are capped at `max_speed` m/s, which
    touches only the few cells where potential flow is singular (convex coast corners, one-cell
    passages); the transport's projection then makes the capped field divergence-free again."""
    n = int(np.ceil(duration / interval - 1e-9))
    times = np.arange(n + 1) * interval
    projector = Projector(fvm, open_bc="potential")  # one factorisation for both directions
    basis = [cell_velocity(fvm, projector(uniform_flux(fvm, direction))[0]) for direction in ((1.0, 0.0), (0.0, 1.0))]
    ff = speed * far_field(times, heading_start, heading_end, variation, duration)
    vel = ff[:, 0, None, None] * basis[0][None] + ff[:, 1, None, None] * basis[1][None]
    mag = np.linalg.norm(vel[..., :2], axis=2)
    vel *= np.minimum(1.0, max_speed / np.maximum(mag, 1e-300))[..., None]
    return Snapshots(times=times, velocity=vel)


@dataclass
class CurrentsReport:
    """How a current file was put on the mesh."""

    path: Path
    names: tuple[str, str]
    n_file_times: int
    times: np.ndarray          # snapshot times, s from the epoch
    epoch: np.datetime64 | None
    n_cells: int
    n_partial: int             # cells with some land nodes in their stencil (weights renormalised)
    n_nearest: int             # cells with only land nodes around (nearest water node)
    grid_extent: tuple[float, float, float, float]  # lon0, lat0, lon1, lat1
    filled: tuple = ()         # file times without a valid value, filled from their neighbours

    def __str__(self) -> str:
        t = f"{len(self.times)} snapshot(s) from {self.n_file_times} file time(s)"
        if self.epoch is not None:
            t += f", t = 0 at {iso(self.epoch)}"
        gaps = (f"; {len(self.filled)} empty file time(s) filled in time from their neighbours "
                f"({', '.join(self.filled[:3])}{', ...' if len(self.filled) > 3 else ''})") if self.filled else ""
        return (f"{self.path.name}: {self.names[0]}/{self.names[1]}, {t}; {self.n_partial} of {self.n_cells} cells "
                f"next to land in the file (water nodes only), {self.n_nearest} from the nearest water node{gaps}")


def _snapshot_steps(grid: CurrentGrid, epoch: np.datetime64, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the file times the mission [0, duration] s needs, and their times in s from epoch."""
    t = seconds_since(grid.times, epoch)
    if len(t) == 0 or not np.all(np.isfinite(t)):  # read_currents refuses these; a grid made otherwise may not
        raise CaseFileError(f"{grid.path}: the current's times are empty or not set (NaT)")
    if t[0] > TIME_TOL or t[-1] < duration - TIME_TOL:
        raise CaseFileError(
            f"{grid.path}: the current covers {iso(grid.times[0])} to {iso(grid.times[-1])}, but the mission needs "
            f"{iso(epoch)} (the loss of the targets) to {iso(epoch + np.timedelta64(int(round(duration * 1e9)), 'ns'))} "
            f"(+ control.duration = {duration:g} s); set mission.loss_time or use a file that spans the mission")
    i0 = int(np.flatnonzero(t <= TIME_TOL)[-1])
    i1 = int(np.flatnonzero(t >= duration - TIME_TOL)[0])
    return np.arange(i0, i1 + 1), t[i0:i1 + 1]


def currents_on_mesh(grid: CurrentGrid, mesh: FvMesh, projection: Projection, epoch: np.datetime64 | None,
                     duration: float) -> tuple[Snapshots, CurrentsReport]:
    """Flow snapshots (cell velocities, m/s, case frame) of a current file over the mission [0, duration] s
    from `epoch` (the loss of the targets; default the file's first time). See the module doc."""
    xy = mesh.cell_centres[:, :2]
    lon, lat = projection.to_lonlat(xy[:, 0], xy[:, 1])
    if grid.times is None:
        steps, times = np.array([0]), np.array([0.0])
    else:
        epoch = grid.times[0] if epoch is None else np.datetime64(epoch, "ns")
        steps, times = _snapshot_steps(grid, epoch, duration)
    east, north, n_partial, n_nearest = sample_grid(grid, lon, lat, steps)
    if times[0] < -TIME_TOL:  # the loss falls between two file times: interpolate at t = 0
        w = -times[0] / (times[1] - times[0])
        east[0] = (1 - w) * east[0] + w * east[1]
        north[0] = (1 - w) * north[0] + w * north[1]
        times = times.copy()
        times[0] = 0.0
    times = np.where(np.abs(times) <= TIME_TOL, 0.0, times)
    ex, ey = projection.vectors_to_xy(lon, lat, np.ones(len(lon)), np.zeros(len(lon)))
    nx, ny = projection.vectors_to_xy(lon, lat, np.zeros(len(lon)), np.ones(len(lon)))
    vel = np.zeros((len(times), mesh.n_cells, 3))
    vel[..., 0] = east * ex + north * nx
    vel[..., 1] = east * ey + north * ny
    rep = CurrentsReport(path=grid.path, names=grid.names, n_file_times=len(grid.east), times=times,
                         epoch=epoch if grid.times is not None else None, n_cells=mesh.n_cells, n_partial=n_partial,
                         n_nearest=n_nearest, grid_extent=(float(grid.lon[0]), float(grid.lat[0]),
                                                           float(grid.lon[-1]), float(grid.lat[-1])),
                         filled=grid.filled)
    return Snapshots(times=times, velocity=vel), rep
