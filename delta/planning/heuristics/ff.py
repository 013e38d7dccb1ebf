"""The FF heuristic (Hoffmann & Nebel 2001): a relaxed plan's cost; inadmissible, for GBFS.

``h^FF(s)`` extracts a relaxed plan backwards from the goal using the
best supporters of an h^add exploration (each fact's cheapest achiever, where
an operator costs its cost plus the *sum* of its preconditions' h^add
values) and returns the summed cost of the distinct real operators in it.
Relaxed copies of one operator with conditional effects are counted once;
axioms cost nothing.  Dead ends (goal relaxed unreachable) give ``math.inf``.
"""

from __future__ import annotations

import math
from heapq import heappop, heappush

from delta.planning.heuristics._relaxed import RelaxedTask
from delta.planning.task import GroundTask

__all__ = ["FFHeuristic"]


class FFHeuristic:
    """h^FF: ``h = FFHeuristic(task); h(state)`` -> int, or ``math.inf`` for a dead end."""

    name = "ff"
    admissible = False
    #: The value depends on the necessary facts only (see :func:`delta.planning.search.astar`).
    reads_necessary_only = True

    def __init__(self, task: GroundTask) -> None:
        self._rt = RelaxedTask(task)
        self._marks = [0] * self._rt.num_facts
        self._op_marks = [0] * max(1, len(task.operators))
        self._stamp = 0

    def __call__(self, state: int) -> int | float:
        """The cost of a relaxed plan for ``state``."""
        rt = self._rt
        init = rt.facts(state)
        # h^add values are exact Python ints of any size; -1 marks a fact not reached.
        ha = [-1] * rt.num_facts
        unsat = rt.num_pre[:]
        acc = [0] * rt.num_ops
        best = [-1] * rt.num_facts
        pre_of = rt.pre_of
        effects = rt.effects
        cost = rt.base_cost
        bucket0 = init[:]
        bucket0.append(rt.artificial_pre)
        for f in bucket0:
            ha[f] = 0
        buckets: dict[int, list[int]] = {0: bucket0}
        keys = [0]
        while keys:
            c = heappop(keys)
            bucket = buckets[c]
            while bucket:
                f = bucket.pop()
                if ha[f] != c:
                    continue
                for o in pre_of[f]:
                    acc[o] += c
                    u = unsat[o] - 1
                    unsat[o] = u
                    if u:
                        continue
                    nc = acc[o] + cost[o]
                    for e in effects[o]:
                        he = ha[e]
                        if he < 0 or nc < he:
                            ha[e] = nc
                            best[e] = o
                            if nc == c:
                                bucket.append(e)
                            else:
                                b = buckets.get(nc)
                                if b is None:
                                    buckets[nc] = [e]
                                    heappush(keys, nc)
                                else:
                                    b.append(e)
            del buckets[c]
        goal = rt.artificial_goal
        if ha[goal] < 0:
            return math.inf
        self._stamp += 1
        stamp = self._stamp
        marks = self._marks
        op_marks = self._op_marks
        owner = rt.owner
        preconditions = rt.preconditions
        total = 0
        for f in init:
            marks[f] = stamp
        marks[rt.artificial_pre] = stamp
        todo = [goal]
        marks[goal] = stamp
        while todo:
            f = todo.pop()
            o = best[f]
            own = owner[o]
            if own >= 0 and op_marks[own] != stamp:
                op_marks[own] = stamp
                total += cost[o]
            for p in preconditions[o]:
                if marks[p] != stamp:
                    marks[p] = stamp
                    todo.append(p)
        return total
