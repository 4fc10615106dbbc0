"""The `ergosearch` command line: init, run and report over OpenFOAM-style case folders."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from .foamio import CaseFileError
from .settings import SettingsError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode="rich",
    help=(
        "Plan and simulate maritime search-and-rescue searches by UAV swarms for targets that drift "
        "with the sea current (ergodic HEDAC control over an advected, diffused probability field).\n\n"
        "A case is an OpenFOAM case folder: [bold]init[/bold] writes one from a template, "
        "[bold]run[/bold] runs the search in it, [bold]report[/bold] draws and tabulates it."
    ),
)
console = Console(stderr=False)
err = Console(stderr=True)

SET_HELP = ("Override a set-up key, dotted into constant/search.yaml, e.g. --set agents.count=4 "
            "--set mesh.fvm_cell_size=0.01 (repeatable; values are YAML).")


def _fail(message: str) -> None:
    err.print(f"[bold red]error:[/bold red] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=2)


@app.command()
def init(
    template: str = typer.Argument(..., help="Template: 'cavity' (synthetic lid-driven cavity, paper scenario 1) "
                                             "or 'unije' (Unije Channel, Adriatic Sea, scenario 2)."),
    case: Path = typer.Argument(..., help="The case folder to write (must not exist, unless --force)."),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_HELP),
    force: bool = typer.Option(False, "--force", help="Replace an existing case folder."),
) -> None:
    """Write a case folder from a template: meshes (FVM polyMesh, FEM gmsh), m0, the flow, D and the set-up."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from .case import build_case

    try:
        with Progress(SpinnerColumn(), TextColumn("[progress.description]{task.description}"), TimeElapsedColumn(),
                      console=console, transient=True) as progress:
            task = progress.add_task(f"init {template}", total=None)
            report = build_case(template, case, set_ or [], force=force,
                                progress=lambda msg: progress.update(task, description=f"init {template}: {msg}"))
    except (SettingsError, CaseFileError, ValueError) as exc:
        _fail(str(exc))
        return
    table = Table(title=f"case {report.path}", show_header=False)
    table.add_row("finite-volume cells", f"{report.n_cells:,}")
    table.add_row("FEM nodes / triangles", f"{report.n_fem_nodes:,} / {report.n_fem_triangles:,}")
    table.add_row("water area (FVM / polygon)", f"{_area(report.water_area)} / {_area(report.domain_area)}")
    table.add_row("integral of m0", f"{report.m0_integral:.15f}")
    table.add_row("flow", f"{report.n_snapshots} snapshot(s), mean speed {report.mean_speed:.3g} m/s, "
                          f"max {report.max_speed:.3g} m/s")
    if report.flux is not None:
        table.add_row("flux imbalance", str(report.flux))
    table.add_row("D (DT)", f"{report.D:g} m^2/s")
    for what, text in report.notes:
        table.add_row(what, text)
    table.add_row("time", f"{report.seconds:.1f} s")
    console.print(table)


def _area(a: float) -> str:
    return f"{a / 1e6:.3f} km^2" if a > 1e5 else f"{a:.4g} m^2"


@app.command()
def run(
    case: Path = typer.Argument(..., help="The case folder (written by init)."),
    method: Optional[str] = typer.Option(None, "--method", help="'dynamic' (the paper's) or 'static' (baseline)."),
    set_: Optional[list[str]] = typer.Option(None, "--set", "-s", help=SET_HELP),
    restart: bool = typer.Option(False, "--restart", help="Start again from t = 0 instead of resuming."),
) -> None:
    """Run the search in a case: HEDAC motion with collision avoidance, sensing, transport of m, targets.
    Writes time directories and postProcessing/ as it goes; resumes an interrupted run."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from .case import Case
    from .search import Search, effective_settings

    try:
        c = Case(case)
        s = effective_settings(c, method, set_ or [])
        _ = c.mesh, c.m0, c.D
        flux, rep = c.fluxes()
        search = Search(c, s)
        console.print(f"case {case}: {c.mesh.n_cells:,} cells, {len(flux)} flow snapshot(s), D = {search.D:g} m^2/s"
                      f"{'' if search.D == c.D else f' (set for this run; the case has {c.D:g})'}, "
                      f"method {s['control']['method']}; fluxes: {rep}")
    except (SettingsError, CaseFileError, ValueError) as exc:
        _fail(str(exc))
        return
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
               TimeElapsedColumn(), TimeRemainingColumn())
    try:
        with Progress(*columns, console=console, transient=False) as progress:
            task = progress.add_task("search", total=search.n_steps, info="")

            def on_step(k: int, n: int, row: list) -> None:
                if k % 10 == 0 or k == n:
                    progress.update(task, completed=k, info=f"t={row[0]:.6g} s  eta={row[1]:.4f}  kappa={row[2]:.4f}")

            summary = search.run(restart=restart, on_step=on_step)
    except (SettingsError, CaseFileError, ValueError) as exc:
        _fail(str(exc))
        return
    table = Table(title=f"search {case}", show_header=False)
    if summary.resumed_from is not None:
        table.add_row("resumed from", f"t = {summary.resumed_from:g} s")
    table.add_row("time", f"{summary.time:g} s ({summary.steps} control steps)")
    table.add_row("eta (1 - integral of m)", f"{summary.eta:.4f}")
    table.add_row("kappa (targets detected)", f"{summary.kappa:.4f}")
    table.add_row("probability detected / out", f"{summary.detected:.4f} / {summary.outflow:.4f}")
    if summary.flights:
        table.add_row("flights", f"{summary.flights}" + (f" ({summary.landed_late} landings late)"
                                                         if summary.landed_late else ""))
    table.add_row("wall time", f"{summary.seconds:.1f} s (slowest step {1000 * summary.max_step_seconds:.1f} ms)")
    table.add_row("metrics", str(summary.metrics))
    console.print(table)


@app.command()
def report(
    cases: list[Path] = typer.Argument(..., help="One or more case folders (several: eta and kappa overlaid)."),
    time: Optional[float] = typer.Option(None, "--time", help="Time to draw, s: a written time directory "
                                                              "(default: the latest). Several cases: marked."),
    animate: bool = typer.Option(False, "--animate", help="Also an animation of the domain over every written "
                                                          "time (CASE/report/search.gif; search.mp4 where ffmpeg "
                                                          "is on PATH)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Several cases: the overlay PNG to write "
                                                           "(default: CASE_A/report/overlay.png)."),
) -> None:
    """Figures and tables of a finished or running case, into CASE/report/: the domain at a time
    (potential, coast, flow, agents, targets, base), eta and kappa over time, the time per step,
    VTK files of m and u for ParaView, report.json. Several cases: one overlay figure of eta and kappa."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .report import Run, make_report, overlay

    try:
        if len(cases) > 1:
            if animate:
                raise ValueError("--animate draws one case: give a single case folder")
            rep = overlay(cases, out, time)
        else:
            if out is not None:
                raise ValueError("--out is for several cases (the overlay figure); one case writes into CASE/report/")
            one = Run(cases[0])
            one.select_time(time)  # bad input fails here, before any progress display
            with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                          TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                          console=console, transient=True) as progress:
                task = progress.add_task(f"report {cases[0]}", total=None)

                def say(what: str, done: int, total: Optional[int]) -> None:
                    progress.update(task, description=f"report {cases[0]}: {what}", completed=done, total=total)

                rep = make_report(one, time, animate, progress=say)
    except (SettingsError, CaseFileError, ValueError) as exc:
        _fail(str(exc))
        return
    if len(cases) > 1:
        table = Table(title="overlay")
        for col in ("case", "method", "time (s)", "eta", "kappa", "detected", "outflow", "eta - kappa"):
            table.add_column(col, justify="left" if col in ("case", "method") else "right")
        for c in rep.summary["cases"]:
            table.add_row(c["case"], c["method"], f"{c['time']:g}", f"{c['eta']:.4f}", f"{c['kappa']:.4f}",
                          f"{c['detected']:.4f}", f"{c['outflow']:.4f}", f"{c['eta_minus_kappa']:+.4f}")
    else:
        s = rep.summary
        table = Table(title=f"report {cases[0]} ({s['name']}, {s['method']})", show_header=False)
        table.add_row("time", f"{s['time']:g} s of {s['duration']:g} s ({s['steps']} control steps"
                              f"{'' if s['finished'] else ', not finished'})")
        table.add_row("eta (1 - integral of m)", f"{s['eta']:.4f}")
        table.add_row("kappa (targets detected)", f"{s['kappa']:.4f} ({s['targets_detected']} of {s['targets']})")
        table.add_row("eta - kappa", f"{s['eta_minus_kappa']:+.4f}")
        table.add_row("probability detected / out", f"{s['detected']:.4f} / {s['outflow']:.4f}")
        if "max_step_seconds" in s:
            table.add_row("time per step (median / max)", f"{1000 * s['median_step_seconds']:.2f} / "
                          f"{1000 * s['max_step_seconds']:.2f} ms (dt = {1000 * s['dt']:g} ms)")
        table.add_row("drawn time", f"t = {rep.time:g} s")
    console.print(table)
    for f in rep.files:
        console.print(f"wrote {f}", highlight=False)


@app.command()
def export(
    case: Path = typer.Argument(..., help="A case folder with a run (a geojson domain: it has a position on Earth)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Folder for the files (default: CASE/postProcessing)."),
    spacing: Optional[float] = typer.Option(None, "--spacing", help="Grid spacing of m.nc, m (default: the cell size)."),
) -> None:
    """Real data out: the agents' tracks per flight as GeoJSON (lon/lat) and m as CF-netCDF on a lon/lat grid.
    A finished run writes both itself; this writes them for any run, also an unfinished one."""
    from .exports import write_m_netcdf, write_trajectories_geojson

    try:
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        tracks = write_trajectories_geojson(case, None if out is None else out / "trajectories.geojson")
        grid = write_m_netcdf(case, None if out is None else out / "m.nc", spacing=spacing)
    except (SettingsError, CaseFileError, ValueError, OSError) as exc:
        _fail(str(exc))
        return
    console.print(f"wrote {tracks}\nwrote {grid}")


def _mount_sweep() -> None:
    from .sweep import sweep

    app.command("sweep", help="Lambda sweeps of the cavity (or any template) on Dask: a case per point under "
                              "--root, finished points skipped; CSV, figure and the paper's checks.")(sweep)


_mount_sweep()


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
