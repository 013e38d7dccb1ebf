"""The h^max heuristic (Bonet & Geffner 2001): admissible, on the delete relaxation.

``h^max(s)`` is the cost of the most expensive goal fact, where a fact costs
the cheapest achiever's cost plus the most expensive of its preconditions.
It is computed by a generalised Dijkstra exploration with precondition
counters over :class:`~delta.planning.heuristics._relaxed.RelaxedTask`.

Admissibility: h^max <= h^+ <= h*.  Conditional effects become relaxed copies
(precondition + condition -> adds) with the operator's full cost, which is
fine for h^max: a single copy is never cheaper than the real operator that
contains it.  Axioms are zero-cost operators and negative conditions are
ignored, both of which only weaken the relaxation.
"""

from __future__ import annotations

import math
from heapq import heappop, heappush

from delta.planning.heuristics._relaxed import INF, RelaxedTask
from delta.planning.task import GroundTask

__all__ = ["HMaxHeuristic"]


def explore(
    rt: RelaxedTask, init: list[int], cost: list[int]
) -> tuple[list[int], list[int], list[int]]:
    """Compute h^max from the facts ``init`` with operator costs ``cost``.

    Returns ``(hm, sup, supc)``: the h^max value of every fact (``INF`` when
    unreached), every relaxed operator's *supporter* (the precondition that
    was reached last, -1 when the operator is unreached) and the supporter's
    cost.  Facts are processed in cost order; within one cost the most
    recently queued fact comes first (a LIFO bucket queue), so an operator's
    supporter is the precondition of maximal cost that was dequeued last.
    """
    hm = [INF] * rt.num_facts
    unsat = rt.num_pre[:]
    nops = rt.num_ops
    sup = [-1] * nops
    supc = [INF] * nops
    pre_of = rt.pre_of
    effects = rt.effects
    bucket0 = init[:]
    bucket0.append(rt.artificial_pre)
    for f in bucket0:
        hm[f] = 0
    buckets: dict[int, list[int]] = {0: bucket0}
    keys = [0]
    while keys:
        c = heappop(keys)
        bucket = buckets[c]
        while bucket:
            f = bucket.pop()
            if hm[f] != c:
                continue
            for o in pre_of[f]:
                u = unsat[o] - 1
                unsat[o] = u
                if u:
                    continue
                sup[o] = f
                supc[o] = c
                nc = c + cost[o]
                for e in effects[o]:
                    if nc < hm[e]:
                        hm[e] = nc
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
    return hm, sup, supc


class HMaxHeuristic:
    """h^max: ``h = HMaxHeuristic(task); h(state)`` -> int, or ``math.inf`` for a dead end."""

    name = "hmax"
    admissible = True
    #: The value depends on the necessary facts only (see :func:`delta.planning.search.astar`).
    reads_necessary_only = True

    def __init__(self, task: GroundTask) -> None:
        self._rt = RelaxedTask(task)
        self._rt.check_cost_range(task, "hmax")
        self._goal = self._rt.artificial_goal

    def __call__(self, state: int) -> int | float:
        """The h^max value of ``state`` (an int for integer costs)."""
        rt = self._rt
        hm = explore(rt, rt.facts(state), rt.base_cost)[0]
        value = hm[self._goal]
        return math.inf if value >= INF else value
