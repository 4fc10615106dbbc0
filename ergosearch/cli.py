"""The `ergosearch` command line: init, run and report over OpenFOAM-style case folders."""

from __future__ import annotations

import os
import sys
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ergosearch.domain.terms import CaseFileError, SettingsError
from ergosearch.runtime import GuardedStdout, StdoutLost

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


@app.callback()
def _runtime() -> None:
    # process set-up for every command (BLAS threads, memory), not done by importing the library
    from ergosearch.runtime import configure

    configure()


console = Console(file=GuardedStdout())
err = Console(stderr=True)
_written = {"note": "nothing was written"}  # what a command has written so far, for a lost standard output

SET_HELP = ("Override a set-up key, dotted into constant/search.yaml, e.g. --set agents.count=4 "
            "--set mesh.fvm_cell_size=0.01 (repeatable; values are YAML).")


@contextmanager
def _bad_input(where: object) -> Iterator[None]:
    """Whatever bad input or the environment can raise inside a command becomes one line naming
    the file, key or case, and exit 2 (a traceback is left only for what is a fault of ours)."""
    try:
        yield
    except (typer.Exit, KeyboardInterrupt):
        raise
    except StdoutLost as exc:
        _stdout_lost(str(exc))
    except (SettingsError, CaseFileError) as exc:
        _fail(str(exc))
    except MemoryError:
        _fail(f"{where}: not enough memory for this case on this machine (a finer mesh or grid than it holds: "
              "coarsen it with --set)")
    except OSError as exc:
        _fail(f"{exc.filename or where}: {exc.strerror or exc}")
    except (zipfile.BadZipFile, EOFError) as exc:
        _fail(f"{where}: a file of the case is cut short or not what it claims to be ({exc})")
    except ValueError as exc:  # ours name the file or key; json's say where in the text
        _fail(str(exc))
    except Exception as exc:
        lib = type(exc).__module__.split(".")[0]
        if lib not in ("pyproj", "shapely", "numba", "netCDF4", "h5py", "h5netcdf", "foamlib", "yaml"):
            raise
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        _fail(f"{where}: {lib} could not take the input ({type(exc).__name__}: {first})")


def _stdout_lost(reason: str) -> None:
    """One line on stderr about standard output, exit 2; what is still buffered for it goes nowhere
    (so that the exit does not fail on it again)."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    except (OSError, AttributeError, ValueError):
        pass
    _fail(f"standard output: cannot be written ({reason}); {_written['note']}")


def _fail(message: str) -> None:
    """One line on stderr, exit 2. The message is text, never markup: paths and keys with square
    brackets are printed as they are."""
    err.print(Text.assemble(("error:", "bold red"), " ", message), highlight=False, soft_wrap=True)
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

    from ergosearch.case import settings as settings_mod
    from ergosearch.case.builder import build_case
    from ergosearch.case.layout import CaseLayout
    from ergosearch.search.boxloss import init_box_loss_lines

    with _bad_input(case):
        with Progress(SpinnerColumn(), TextColumn("[progress.description]{task.description}"), TimeElapsedColumn(),
                      console=console, transient=True) as progress:
            task = progress.add_task(f"init {template}", total=None)
            report = build_case(template, case, set_ or [], force=force,
                                progress=lambda msg: progress.update(task, description=f"init {template}: {msg}"))
            _written["note"] = f"the case {report.path} was written whole"
    with _bad_input(case):
        _print_init(report)
        s = settings_mod.load(CaseLayout(report.path).setup)
        _warn(settings_mod.run_warnings(s))
        _warn(init_box_loss_lines(report.path, s))


def _warn(lines: list[str]) -> None:
    """Warnings about a set-up that makes a run pointless or other than it reads (on stderr, as text)."""
    for line in lines:
        err.print(Text.assemble(("warning:", "bold yellow"), " ", line), highlight=False, soft_wrap=True)


def _print_init(report) -> None:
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


def _leeway_note(forcing) -> str:
    if forcing.obj is None:
        return ""
    return (f"; leeway {forcing.obj.key} ({forcing.obj.description.lstrip('>')}), mean wind "
            f"{forcing.mean_wind:.3g} m/s, {len(forcing.times)} drift snapshot(s)")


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

    from ergosearch.case.folder import Case
    from ergosearch.case.settings import run_warnings
    from ergosearch.products import check_run_writes, write_run_products
    from ergosearch.search.boxloss import box_loss_lines, measured_loss_lines
    from ergosearch.search.loop import Search, effective_settings

    with _bad_input(case):
        c = Case(case)
        s = effective_settings(c, method, set_ or [])
        _ = c.mesh, c.m0, c.D
        flux, rep = c.fluxes()
        search = Search(c, s)
        su = search.setup
        check_run_writes(c, su.steps, su.k0, restart)
        _warn(run_warnings(s))
        box_warning, box_share = box_loss_lines(c, su)
        _warn(box_warning)
        console.print(f"case {case}: {c.mesh.n_cells:,} cells, {len(flux)} flow snapshot(s), "
                      f"{su.diffusion.describe()}, method {su.method}; fluxes: {rep}; targets: {su.targets_note}"
                      f"{_leeway_note(su.forcing)}", markup=False)
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
               TimeElapsedColumn(), TimeRemainingColumn())
    with _bad_input(case):
        with Progress(*columns, console=console, transient=False) as progress:
            task = progress.add_task("search", total=search.n_steps, info="")

            def on_step(k: int, n: int, row: list) -> None:
                _written["note"] = (f"the run stopped at t = {row.time:g} s; its tables and time folders up to then "
                                    f"are whole (`ergosearch run {case}` resumes it)")
                if k % 10 == 0 or k == n:
                    progress.update(task, completed=k, info=f"t={row.time:.6g} s  eta={row.eta:.4f}  "
                                                                f"kappa={row.kappa:.4f}")

            summary = search.run(restart=restart, on_step=on_step, products=write_run_products)
            _written["note"] = (f"the run finished at t = {summary.time:g} s; its tables ({summary.metrics.parent}) "
                                "and time folders are whole")
        _print_run(case, summary)
        _warn(measured_loss_lines(summary.metrics, box_share))


def _add_eta_rows(table: Table, eta: float, pos: float, outflow: float) -> None:
    """eta's row; once m has left the box, POS first as the crew's figure (`search.boxloss.eta_rows`)."""
    from ergosearch.search.boxloss import eta_rows

    for row in eta_rows(eta, pos, outflow):
        table.add_row(*row)


def _print_run(case: Path, summary) -> None:
    table = Table(title=f"search {case}", show_header=False)
    if summary.resumed_from is not None:
        table.add_row("resumed from", f"t = {summary.resumed_from:g} s")
    for note in summary.notes:
        console.print(Text(f"note: {note}"))
    table.add_row("time", f"{summary.time:g} s ({summary.steps} control steps)")
    _add_eta_rows(table, summary.eta, summary.detected, summary.outflow)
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
    html: bool = typer.Option(False, "--html", help="Also one self-contained web page of the run "
                                                    "(CASE/report/map.html: land, m over time with a slider, "
                                                    "flights, targets, base, eta/kappa; opens with no network)."),
    tiles: Optional[str] = typer.Option(None, "--tiles", help="--html: an XYZ tile URL for a background map "
                                                              "(e.g. https://tile.openstreetmap.org/{z}/{x}/{y}.png); "
                                                              "the page then needs the network for it."),
) -> None:
    """Figures and tables of a finished or running case, into CASE/report/: the domain at a time
    (potential, coast, flow, agents, targets, base), eta and kappa over time, the time per step,
    VTK files of m and u for ParaView, report.json. Several cases: one overlay figure of eta and kappa."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with _bad_input(", ".join(map(str, cases))):
        if len(cases) > 1:
            if animate or html:
                raise ValueError("--animate and --html draw one case: give a single case folder")
            _check_overlay_out(out if out is not None else Path(cases[0]) / "report" / "overlay.png")
        from ergosearch.report.command import make_report, overlay  # after the checks: matplotlib takes seconds
        from ergosearch.report.run import Run

        if len(cases) > 1:
            rep = overlay(cases, out, time)
        else:
            if out is not None:
                raise ValueError("--out is for several cases (the overlay figure); one case writes into CASE/report/")
            one = Run(cases[0])
            one.select_time(time)  # bad input fails here, before any progress display
            if html:
                from ergosearch.products.exports import geographic_case

                geographic_case(cases[0])  # a page on a map needs a position on Earth
            with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                          TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                          console=console, transient=True) as progress:
                task = progress.add_task(f"report {cases[0]}", total=None)

                def say(what: str, done: int, total: Optional[int]) -> None:
                    progress.update(task, description=f"report {cases[0]}: {what}", completed=done, total=total)

                rep = make_report(one, time, animate, progress=say)
                if html:
                    from ergosearch.report.html import write_html

                    page = write_html(cases[0], tiles=tiles, progress=say)
                    rep.files.append(page)
                _written["note"] = f"the report's files were written whole ({len(rep.files)} files)"
        _written["note"] = f"the report's files were written whole ({len(rep.files)} files)"
        _print_report(cases, rep)


def _check_overlay_out(out: Path) -> None:
    """Refuse an overlay figure (or its .json beside) that would replace a file ergosearch did not write:
    a link, a folder, a .json that is not an overlay's numbers, a .png without such a .json beside it."""
    import json

    js = out.with_suffix(".json")
    for p in (out, js):
        if p.is_symlink() or (os.path.lexists(p) and not p.is_file()):
            raise CaseFileError(f"{p}: {'a link' if p.is_symlink() else 'not a file'}, where the overlay writes its "
                                f"{p.suffix[1:]}: move it away or give another --out")
    try:
        ours = js.is_file() and isinstance(json.loads(js.read_text()).get("cases"), list)
    except (OSError, ValueError, RecursionError, AttributeError):
        ours = False
    if (js.is_file() or out.is_file()) and not ours:
        why = (f"{js}: not the numbers of an overlay ergosearch drew" if js.is_file() else
               f"{out}: not an overlay ergosearch drew (no overlay numbers {js.name} beside it)")
        raise CaseFileError(f"{why}; it replaces only its own: move it away or give another --out")


def _print_report(cases: list[Path], rep) -> None:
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
        _add_eta_rows(table, s["eta"], s["detected"], s["outflow"])
        table.add_row("kappa (targets detected)", f"{s['kappa']:.4f} ({s['targets_detected']} of {s['targets']})")
        table.add_row("eta - kappa", f"{s['eta_minus_kappa']:+.4f}")
        table.add_row("probability detected / out", f"{s['detected']:.4f} / {s['outflow']:.4f}")
        if s.get("box_loss_line"):
            table.add_row("box too small for the drift", s["box_loss_line"])
        if "max_step_seconds" in s:
            table.add_row("time per step (median / max)", f"{1000 * s['median_step_seconds']:.2f} / "
                          f"{1000 * s['max_step_seconds']:.2f} ms (dt = {1000 * s['dt']:g} ms)")
        table.add_row("drawn time", f"t = {rep.time:g} s" + (f" ({s['drawn_clock_time']})" if s.get("drawn_clock_time")
                                                              else ""))
        if s.get("loss_time"):
            table.add_row("loss of the targets", s["loss_time"])
    console.print(table)
    for f in rep.files:
        console.print(f"wrote {f}", highlight=False, markup=False)


@app.command()
def export(
    case: Path = typer.Argument(..., help="A case folder with a run (a geojson domain: it has a position on Earth)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Folder for the files (default: CASE/postProcessing)."),
    spacing: Optional[float] = typer.Option(None, "--spacing", help="Grid spacing of m.nc, m (default: the cell size)."),
    tolerance: float = typer.Option(10.0, "--tolerance", help="Waypoint thinning tolerance of the flight plans, m "
                                                              "(the flown path stays within it plus the arcs' sagitta)."),
) -> None:
    """Real data out: the agents' tracks per flight as GeoJSON (lon/lat), m as CF-netCDF on a lon/lat grid, and
    flight plans per UAV and flight (QGroundControl .plan, MAVLink waypoints, KML with times, GPX).
    A finished run writes both itself; this writes them for any run, also an unfinished one."""
    from ergosearch.case.lock import CaseLock
    from ergosearch.products import check_products, write_flight_plans, write_m_netcdf, write_trajectories_geojson

    with _bad_input(case):
        with CaseLock(case, "export"):
            check_products(case, out, spacing, tolerance)  # every option and file, before anything is written
            if out is not None:
                out.mkdir(parents=True, exist_ok=True)
            tracks = write_trajectories_geojson(case, None if out is None else out / "trajectories.geojson")
            grid = write_m_netcdf(case, None if out is None else out / "m.nc", spacing=spacing)
            plans = write_flight_plans(case, None if out is None else out / "plans", eps=tolerance)
        _written["note"] = f"the exports were written whole ({tracks}, {grid}, {plans[-1].parent})"
        console.print(f"wrote {tracks}\nwrote {grid}\nwrote {len(plans)} flight plan files into {plans[-1].parent} "
                      "(QGroundControl .plan, MAVLink .waypoints per UAV and flight; flights.kml, flights.gpx)",
                      markup=False)


def _parse_list(text: str | None, kind, what: str) -> list:
    if text is None:
        return []
    items = text.split(",") if isinstance(text, str) else list(text)
    try:
        return [kind(str(x).strip()) if isinstance(x, str) else kind(x) for x in items if str(x).strip()]
    except ValueError:
        raise ValueError(f"{what}: expected a comma-separated list, got {text!r}") from None


def _print_checks(checks: list, console: Console) -> bool:
    """A table of the checks; True when none failed."""
    table = Table(title="acceptance: the paper's lambda pattern")
    table.add_column("statement")
    table.add_column("result")
    table.add_column("numbers")
    mark = {"pass": "[green]PASS[/green]", "fail": "[bold red]FAIL[/bold red]", "n/a": "[yellow]n/a[/yellow]"}
    for c in checks:
        table.add_row(c.statement, mark[c.status], c.detail)
    console.print(table)
    return all(c.status != "fail" for c in checks)


def _print_sweep(result, console: Console) -> None:
    T = max((r["T"] for r in result.rows), default=None)
    table = Table(title=f"sweep {result.root} at T = {T:g} s" if T is not None else f"sweep {result.root}")
    for col in ("lambda", "method", "seed", "kappa", "eta", "eta - kappa", "outflow", "wall s"):
        table.add_column(col, justify="right")
    for r in result.rows:
        if r["T"] == T:
            table.add_row(f"{r['lambda']:g}", r["method"], str(r["seed"]), f"{r['kappa']:.4f}", f"{r['eta']:.4f}",
                          f"{r['eta'] - r['kappa']:+.4f}", f"{r['outflow']:.4f}", f"{r['wall_seconds']:.1f}")
    console.print(table)


@app.command("leeway")
def leeway(
    find: Optional[str] = typer.Argument(None, help="Show only the classes whose name or description holds this."),
) -> None:
    """The Leeway object classes (leeway.object): downwind and crosswind slopes (% of the 10 m wind), offsets and
    standard errors (cm/s), from Allen & Plourde (1999) and Allen (2005) as OpenDrift tabulates them."""
    from ergosearch.physics.leeway import leeway_classes

    table = Table("key", "description", "downwind % / cm/s / sd", "right % / cm/s / sd", "left % / cm/s / sd")
    for o in leeway_classes().values():
        if find and find.lower() not in (o.key + " " + o.description).lower():
            continue
        table.add_row(o.key, o.description, f"{o.dw_slope:g} / {o.dw_offset:g} / {o.dw_std:g}",
                      f"{o.cw_slope[0]:g} / {o.cw_offset[0]:g} / {o.cw_std[0]:g}",
                      f"{o.cw_slope[1]:g} / {o.cw_offset[1]:g} / {o.cw_std[1]:g}")
    with _bad_input("leeway"):
        console.print(table)


@app.command("sweep")
def sweep(
    lambdas: Annotated[Optional[str], typer.Option("--lambdas", help="Comma-separated lambda = v / mean|w| values "
                       "(default: the paper's 0.25, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000).")] =
        None,
    methods: Annotated[str, typer.Option("--methods", help="Comma-separated: dynamic, static.")] = "dynamic,static",
    duration: Annotated[Optional[float], typer.Option("--duration", help="T, s (default: the template's "
                                                      "control.duration, 900 s for the cavity).")] = None,
    seeds: Annotated[str, typer.Option("--seeds", help="Comma-separated targets.seed values; several make "
                                       "ensembles (case names end in -s<seed>).")] = "1",
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Address (tcp://host:8786) or "
                         "scheduler JSON file of a Dask scheduler; default: a LocalCluster of one single-threaded "
                         "worker process per core.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Worker processes of the LocalCluster "
                                                   "(default: one per core).")] = None,
    root: Annotated[Path, typer.Option("--root", help="Folder of the base case, the point cases, sweep.csv and "
                                       "sweep.png.")] = Path("cases/sweep"),
    template: Annotated[str, typer.Option("--template", help="Template of the base case.")] = "cavity",
    set_: Annotated[Optional[list[str]], typer.Option("--set", "-s", help="Override a set-up key of the base case "
                    "at init (repeatable), e.g. --set mesh.fvm_cell_size=0.01.")] = None,
    only: Annotated[Optional[list[str]], typer.Option("--only", help="Run only these points (case names, "
                    "repeatable or comma-separated), e.g. --only lam0050-dynamic.")] = None,
    times: Annotated[Optional[str], typer.Option("--times", help="Comma-separated T values of the CSV and the "
                     "figure, s (default: T/3, 2T/3, T).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Run the points again from t = 0 (and, without --only, "
                                        "rebuild the base case).")] = False,
    report_only: Annotated[bool, typer.Option("--report-only", help="Run nothing: the CSV, the figure and the "
                                              "checks of what is finished.")] = False,
    strict: Annotated[bool, typer.Option("--strict", help="Exit with 3 when an acceptance statement fails.")] = False,
) -> None:
    """Run the lambda sweep: a case per (lambda, method, seed) under ROOT, on Dask; a rerun skips the
    finished points. Writes ROOT/sweep.csv and ROOT/sweep.png and checks the paper's lambda pattern."""
    from ergosearch.sweep.checks import check_acceptance
    from ergosearch.sweep.points import ERROR_FILE, LAMBDAS
    from ergosearch.sweep.runner import run_sweep

    _written["note"] = ("the sweep stopped; its finished points and the runs of the others up to their last written "
                        "time are whole (a rerun goes on)")
    with _bad_input(root):
        only_list = [n.strip() for item in (only or []) for n in item.split(",") if n.strip()]
        result = run_sweep(lambdas=_parse_list(lambdas, float, "--lambdas") if lambdas else LAMBDAS,
                           methods=_parse_list(methods, str, "--methods"), seeds=_parse_list(seeds, int, "--seeds"),
                           duration=duration, root=root, template=template, overrides=set_ or [],
                           scheduler=scheduler, workers=workers, force=force, only=only_list,
                           times=_parse_list(times, float, "--times") if times else None, console=console,
                           report_only=report_only)
        _print_sweep(result, console)
        console.print(f"ran {len(result.ran)}, skipped {len(result.skipped)} finished, failed {len(result.failed)}; "
                      f"{result.seconds:.1f} s. CSV {result.csv}" + (f", figure {result.png}" if result.png else ""),
                      highlight=False, markup=False)
        ok = _print_checks(check_acceptance(result.rows), console)
    if result.failed:
        for name, error in result.failed.items():
            err.print(Text.assemble(("failed:", "bold red"), f" {name}: {error}\n  see {result.root / name / ERROR_FILE}; "
                                    f"rerun it alone with --only {name}"), highlight=False, soft_wrap=True)
        raise typer.Exit(code=1)
    if strict and not ok:
        raise typer.Exit(code=3)


def main() -> None:  # pragma: no cover
    try:
        app()
    except KeyboardInterrupt:  # a SIGINT after the command's own handling, as it exits: 130, no traceback
        sys.exit(130)


if __name__ == "__main__":  # pragma: no cover
    main()
