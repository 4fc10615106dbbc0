"""A box of open sea with no land in it, for numbers one can work out by hand: the Unije template's
box, on a transverse Mercator projection centred on it (its edges are then straight to within
10 m), the only land a small island far outside it, m0 uniform over the whole box."""

from __future__ import annotations

import json
from pathlib import Path

from datafiles import cmems_currents

from ergosearch.case.builder import build_case

CRS = "+proj=tmerc +lat_0=44.635 +lon_0=14.325 +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"
BOX = "[[14.27, 44.57], [14.38, 44.57], [14.38, 44.70], [14.27, 44.70]]"  # the template's domain.bbox


def far_island(path: Path) -> Path:
    """A GeoJSON whose only land is a small island 1.5 degrees from the box."""
    ring = [[13.0, 43.0], [13.01, 43.0], [13.01, 43.01], [13.0, 43.0]]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    return path


def open_box_case(root: Path, name: str, sets: list[str], east: float | None = None, cell: float = 200.0) -> Path:
    """A case of the open box under root/name: a uniform current `east` m/s toward the east (a
    Copernicus-layout file; None: still water), m0 uniform over the box, `cell` m cells, then `sets`."""
    root.mkdir(parents=True, exist_ok=True)
    coast = far_island(root / "island.geojson")
    flow = (["flow.kind=none"] if east is None else
            ["flow.kind=netcdf", f"flow.file={cmems_currents(root / f'east-{east:g}.nc', east, 0.0, land=False)}"])
    return build_case("unije", root / name, [
        f"domain.coastline={coast}", f"domain.crs={CRS}", f"mesh.fvm_cell_size={cell:g}", "mesh.fem_size=1000",
        f"targets.areas=[{{kind: uniform, weight: 1, polygon: {BOX}}}]", "transport.drift_error=null",
        "mission.loss_time=2026-07-14T00:00:00Z", *flow, *sets], force=True).path


def boundary_areas() -> str:
    """The scenario suite's `boundary` layout (bench/scenarios.py) as a --set value of targets.areas."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "bench" / "scenarios.py"
    spec = importlib.util.spec_from_file_location("bench_scenarios", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.areas_value(mod.LAYOUTS["boundary"][1])
