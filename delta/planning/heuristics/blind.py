"""The blind heuristic: 0 in goal states, else the cheapest action cost (admissible)."""

from __future__ import annotations

import math

from delta.planning.task import GroundTask

__all__ = ["BlindHeuristic"]


class BlindHeuristic:
    """``h(s) = 0`` if ``s`` is a goal state, else the minimum operator cost.

    Any non-goal state needs at least one more action, so this never
    overestimates.  A task without operators makes every non-goal state a
    dead end (``math.inf``).
    """

    name = "blind"
    admissible = True
    #: The value depends on the necessary facts only (see :func:`delta.planning.search.astar`).
    reads_necessary_only = True

    def __init__(self, task: GroundTask) -> None:
        self._goal_mask: int = task.goal_mask
        self._goal_neg_mask: int = task.goal_neg_mask
        self._min_cost: int | float = min((op.cost for op in task.operators), default=math.inf)

    def __call__(self, state: int) -> int | float:
        """0 for goal states, else the minimum action cost."""
        g = self._goal_mask
        if (state & g) == g and not state & self._goal_neg_mask:
            return 0
        return self._min_cost
