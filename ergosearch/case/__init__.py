"""The case folder, the whole state of a search: its layout, the set-up, the builder (`init`), the
reader, what a run writes, the exports, and real OpenFOAM runs on it."""

from ergosearch.case.builder import BuildReport, build_case
from ergosearch.case.folder import Case
from ergosearch.case.layout import CaseLayout, time_name
from ergosearch.domain.terms import SettingsError

__all__ = ["Case", "CaseLayout", "build_case", "BuildReport", "SettingsError", "time_name"]
