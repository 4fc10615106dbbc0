"""What a run shows: the run read back (`Run`), its figures, ParaView files and animation, and the
report command."""

from ergosearch.report.command import Report, make_report, overlay
from ergosearch.report.run import Frame, Run

__all__ = ["Run", "Frame", "Report", "make_report", "overlay"]
