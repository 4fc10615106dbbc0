"""Lambda sweeps on Dask: the points and their case folders, the runner, the results (CSV, figure)
and the checks of the paper's lambda pattern."""

from ergosearch.sweep.checks import Check, check_acceptance
from ergosearch.sweep.points import ERROR_FILE, LAMBDAS, MARKER, METHODS, Point, SweepError, make_points, point_name
from ergosearch.sweep.results import CSV_COLUMNS, read_csv
from ergosearch.sweep.runner import SweepResult, dask_client, run_point, run_sweep

__all__ = ["run_sweep", "run_point", "dask_client", "SweepResult", "Point", "SweepError", "make_points", "point_name",
           "read_csv", "check_acceptance", "Check", "CSV_COLUMNS", "LAMBDAS", "METHODS", "MARKER", "ERROR_FILE"]
