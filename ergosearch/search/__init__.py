"""The search: Dubins agents, collision avoidance, the simulated targets, the mission's timeline and
the loop of Algorithm 1."""

from ergosearch.search.loop import RunSummary, Search
from ergosearch.search.mission import Flight, Mission
from ergosearch.search.setup import effective_settings
from ergosearch.search.targets import Targets

__all__ = ["Search", "RunSummary", "Mission", "Flight", "Targets", "effective_settings"]
