"""Planning core: grounding, ground task, search, heuristics, validator, simulator."""

from delta.planning.grounding import ground
from delta.planning.task import GroundingStats

__all__ = ["GroundingStats", "ground"]

# Search, planners and why a task has no plan (``plan()`` lives in delta.planning.planner:
# the name ``delta.planning.plan`` is the Plan module).
from delta.planning.explain import (
    CauseKind,
    UnsolvableCause,
    UnsolvableExplanation,
    explain_unsolvable,
)
from delta.planning.fast_downward import FastDownwardPlanner
from delta.planning.planner import (
    NativePlanner,
    Planner,
    PlanResult,
    PlanStatus,
    PlanTimes,
    available_planners,
    check_planner,
    get_planner,
    register_planner,
)
from delta.planning.search import SearchResult, SearchStatus, astar, gbfs

__all__ += [
    "CauseKind",
    "FastDownwardPlanner",
    "NativePlanner",
    "PlanResult",
    "PlanStatus",
    "PlanTimes",
    "Planner",
    "SearchResult",
    "SearchStatus",
    "UnsolvableCause",
    "UnsolvableExplanation",
    "astar",
    "available_planners",
    "check_planner",
    "explain_unsolvable",
    "gbfs",
    "get_planner",
    "register_planner",
]
