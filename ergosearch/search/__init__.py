"""The search by role: what decides (`planner`, `planners/`), what happens (`world`, `worlds/`),
what we believe (`estimator`), the run's typed set-up (`runsetup`), its state (`state`) and the
loop that joins them (`loop`); Dubins agents, collision avoidance, the mission's timeline."""

from ergosearch.search.loop import RunSummary, Search
from ergosearch.search.mission import Flight, Mission
from ergosearch.search.runsetup import RunSetup, effective_settings
from ergosearch.search.targets import Targets

__all__ = ["Search", "RunSummary", "RunSetup", "Mission", "Flight", "Targets", "effective_settings"]
