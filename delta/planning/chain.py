"""Chains of sub-problems on one ground task: order search and plan improvement.

DELTA plans a long goal as a chain of sub-goals, each sub-problem starting in
the state where the previous sub-plan ended.  Chaining optimal sub-plans is
not optimal for the whole goal: the order of the sub-goals matters (which
item to fetch first), and a sub-plan cannot use the steps of the next one (a
detour that would pick up the next item on the way).  This module grounds the
full task once and answers both, with budgets counted in expanded nodes so
that the outcome never depends on the speed of the machine:

* :func:`search_order` finds the cheapest order of the sub-goals.  It is an
  A* over *chain states* (the sub-goals done so far and the state the chain
  reached), whose edges are optimal sub-plans for one more sub-goal (together
  with the ones done, which must stay true), with LM-cut of the full goal as
  the estimate of the rest.  Every trial sub-plan has its own node budget and
  the search has one in total; the given order's cost is the bound to beat.
* :func:`improve_plan` shortens a concatenated plan by optimal re-planning of
  windows around the seams between sub-plans: a window from step ``i`` to
  step ``j`` is replaced by an optimal plan from the state at ``i`` to any
  state that satisfies the *regression* of the rest of the plan (exactly what
  the steps after ``j`` and the goal need), when that is cheaper.

Both work on tasks whose sub-goals are conjunctions of literals and whose
operators have no conditional effects (regression is exact there); on other
tasks they report that they did not apply (:attr:`OrderSearch.applicable`,
:attr:`Improvement.applicable`).  Every plan they return is checked on the
ground task; callers validate the final plan against the lifted problem.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from delta.pddl.model import And, Atom, Domain, Formula, Not, Problem
from delta.planning.plan import Plan, PlanStep
from delta.planning.task import GroundOperator, GroundTask

__all__ = [
    "ChainTask",
    "Improvement",
    "OrderSearch",
    "improve_plan",
    "literals_of",
    "search_order",
]

#: Default total node budget of :func:`search_order` (all trial sub-plans together).
ORDER_BUDGET = 200_000
#: Default node budget of one trial sub-plan in :func:`search_order` (the planning
#: stage raises it to four times the largest sub-problem of the given chain).
TRIAL_BUDGET = 100
#: Default total node budget of :func:`improve_plan`.
IMPROVE_BUDGET = 100_000
#: Default node budget of one window of :func:`improve_plan` (raised like
#: :data:`TRIAL_BUDGET`).
WINDOW_BUDGET = 500


def literals_of(goal: Formula) -> tuple[list[Atom], list[Atom]] | None:
    """The positive and negative atoms of a conjunction of literals (``None`` otherwise)."""
    pos: list[Atom] = []
    neg: list[Atom] = []
    stack: list[Formula] = [goal]
    while stack:
        f = stack.pop()
        if isinstance(f, And):
            stack.extend(reversed(f.parts))
        elif isinstance(f, Atom):
            if f not in pos:
                pos.append(f)
        elif isinstance(f, Not) and isinstance(f.arg, Atom):
            if f.arg not in neg:
                neg.append(f.arg)
        else:
            return None
    return pos, neg


@dataclass(frozen=True)
class SubResult:
    """An optimal sub-plan on the ground task (``operators`` is ``None`` when none was found)."""

    operators: tuple[GroundOperator, ...] | None
    cost: float
    expanded: int
    status: str


class ChainTask:
    """The full task grounded once; sub-problems are (state, goal) pairs on it.

    States are the ground task's bitsets.  Goals are given as conjunctions of
    literals; a positive goal atom the task does not know is unreachable, a
    negative one always holds.  Mutex pruning and the reachable facts of the
    full task's grounding hold in every state reachable from its initial
    state, so one grounding serves every sub-problem of a chain.
    """

    def __init__(self, domain: Domain, problem: Problem, task: GroundTask | None = None) -> None:
        from delta.planning.grounding import ground

        self.domain = domain
        self.problem = problem
        self.task = task if task is not None else ground(domain, problem)
        self._ops = {(op.action, op.args): op for op in self.task.operators}
        self.applicable = not self.task.axioms and not any(
            op.cond_effects for op in self.task.operators
        )
        self._h_full: Callable[[int], float] | None = None

    # -- goals and states -------------------------------------------------

    def goal_ids(self, goal: Formula) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
        """Fact ids of the goal's literals; ``None`` if not a conjunction or unreachable."""
        lits = literals_of(goal)
        if lits is None:
            return None
        pos, neg = lits
        ids = self.task.fact_ids
        if any(a not in ids for a in pos):
            return None
        return tuple(ids[a] for a in pos), tuple(ids[a] for a in neg if a in ids)

    def holds(self, state: int, goal: tuple[tuple[int, ...], tuple[int, ...]]) -> bool:
        """True if the literals hold in ``state``."""
        pos, neg = goal
        return all(state >> f & 1 for f in pos) and not any(state >> f & 1 for f in neg)

    def formula(self, goal: tuple[tuple[int, ...], tuple[int, ...]]) -> Formula:
        """The conjunction of literals of fact ids (positive, negative)."""
        facts = self.task.facts
        parts: list[Formula] = [facts[f] for f in goal[0]]
        parts += [Not(facts[f]) for f in goal[1]]
        return parts[0] if len(parts) == 1 else And(tuple(parts))

    def operators_of(self, plan: Plan) -> list[GroundOperator] | None:
        """The ground operators of a plan's steps (``None`` if a step is not one)."""
        out = []
        for step in plan:
            op = self._ops.get((step.action, step.args))
            if op is None:
                return None
            out.append(op)
        return out

    def states_along(self, ops: Sequence[GroundOperator], start: int | None = None) -> list[int]:
        """The states before and after every operator (raises if one is inapplicable)."""
        state = self.task.initial if start is None else start
        states = [state]
        for op in ops:
            if not op.applicable(state):
                raise ValueError(f"{op.name} is not applicable")
            state = self.task.successor(state, op)
            states.append(state)
        return states

    def estimate(self, state: int) -> float:
        """LM-cut of the full goal from ``state`` (admissible; ``inf`` for dead ends)."""
        from delta.planning.heuristics import HEURISTICS

        if self._h_full is None:
            self._h_full = HEURISTICS["lmcut"](self.task)
        return float(self._h_full(state))

    # -- solving ----------------------------------------------------------

    def solve(
        self,
        state: int,
        goal: tuple[tuple[int, ...], tuple[int, ...]],
        node_limit: int | None,
        cost_bound: float | None = None,
    ) -> SubResult:
        """An optimal plan from ``state`` to ``goal`` (A* with LM-cut, at most ``node_limit``).

        With ``cost_bound`` only a plan cheaper than the bound counts; the
        search stops once none can exist (status ``"bound"``).
        """
        from delta.planning.heuristics import HEURISTICS
        from delta.planning.search import SearchStatus, astar

        pos, neg = goal
        sub = replace(self.task, initial=state, goal=pos, goal_neg=neg, stats=None)
        if sub.is_goal(state):
            return SubResult((), 0.0, 0, "solved")
        res = astar(sub, HEURISTICS["lmcut"](sub), node_limit=node_limit, cost_bound=cost_bound)
        if res.status is not SearchStatus.SOLVED or res.operators is None:
            return SubResult(None, math.inf, res.expanded, res.status.value)
        ops = tuple(op for op in res.operators if not op.action.startswith("__"))
        return SubResult(ops, float(sum(op.cost for op in ops)), res.expanded, "solved")


def _plan_of(ops: Sequence[GroundOperator]) -> Plan:
    return Plan(tuple(PlanStep(op.action, op.args) for op in ops), sum(op.cost for op in ops))


# ---------------------------------------------------------------------- order search


@dataclass
class OrderSearch:
    """What :func:`search_order` found.

    ``order`` is the best order found (indices into the given goals);
    ``cost`` its chain cost (``inf`` when no order was found); ``plans`` the
    sub-plans of that chain, one per goal, in ``order``.  ``expanded`` and
    ``trials`` count every trial sub-plan; ``complete`` is true when the
    search finished within its budget (then no order of chained optimal
    sub-plans is cheaper than ``cost``); ``skipped`` counts the trials that
    ran out of their own budget.
    """

    order: list[int]
    cost: float
    plans: list[Plan] = field(default_factory=list)
    plan_expanded: list[int] = field(default_factory=list)
    """The expansions of each sub-plan of :attr:`plans` (its trial)."""
    expanded: int = 0
    trials: int = 0
    skipped: int = 0
    pruned: int = 0
    """Chain states ruled out because one remaining sub-goal alone cannot be reached
    below the bound from them."""
    complete: bool = False
    applicable: bool = True
    note: str = ""


def search_order(
    chain: ChainTask,
    goals: Sequence[Formula],
    *,
    bound: float = math.inf,
    budget: int = ORDER_BUDGET,
    trial_budget: int = TRIAL_BUDGET,
) -> OrderSearch:
    """The cheapest order of ``goals`` as a chain of optimal, accumulating sub-plans.

    Sub-problem ``k`` of an order plans the ``k``-th goal of the order
    together with every goal before it (they must stay true), from the state
    where the previous sub-plan ended.  ``bound`` is the cost to beat (the
    given order's); chain states whose cost plus LM-cut of the full goal
    reach it are not expanded, so a result with ``cost < bound`` is an
    improvement and ``cost == inf`` means none was found.  Ties go to the
    order closest to the given one.
    """
    ids: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
    for goal in goals:
        gi = chain.goal_ids(goal)
        if gi is None:
            return OrderSearch(
                list(range(len(goals))),
                math.inf,
                applicable=False,
                note="a sub-goal is not a reachable conjunction of literals",
            )
        ids.append(gi)
    n = len(goals)
    out = OrderSearch([], math.inf)
    if n < 2:
        out.note = "fewer than two sub-goals"
        out.complete = True
        return out

    def union(done: frozenset[int]) -> tuple[tuple[int, ...], tuple[int, ...]]:
        pos: dict[int, None] = {}
        neg: dict[int, None] = {}
        for k in sorted(done):
            pos.update(dict.fromkeys(ids[k][0]))
            neg.update(dict.fromkeys(ids[k][1]))
        return tuple(pos), tuple(neg)

    full = chain.goal_ids(chain.problem.goal)
    tie = itertools.count()
    start = chain.task.initial
    h0 = chain.estimate(start)
    # (f, -depth, order rank, tie, g, done, state, order, plans)
    open_list: list[tuple[float, int, tuple[int, ...], int, float, frozenset[int], int]] = []
    paths: dict[tuple[frozenset[int], int], tuple[list[int], list[Plan], list[int]]] = {}
    best_g: dict[tuple[frozenset[int], int], float] = {}
    root = (frozenset[int](), start)
    paths[root] = ([], [], [])
    best_g[root] = 0.0
    heapq.heappush(open_list, (h0, 0, (), next(tie), 0.0, root[0], start))
    spent = 0
    while open_list:
        f, _, _, _, g, done, state = heapq.heappop(open_list)
        key = (done, state)
        if best_g.get(key, math.inf) < g:
            continue
        if f >= bound or f >= out.cost:
            continue
        order, plans, plan_exp = paths[key]
        if len(done) == n:
            total, tail, tail_exp = g, plans, plan_exp
            if full is not None and not chain.holds(state, full):
                if spent >= budget:
                    break
                res = chain.solve(
                    state,
                    full,
                    min(trial_budget, budget - spent),
                    cost_bound=min(bound, out.cost) - g,
                )
                spent += res.expanded
                out.trials += 1
                if res.operators is None:
                    continue
                total = g + res.cost
                last = Plan(
                    plans[-1].steps + _plan_of(res.operators).steps,
                    (plans[-1].cost or 0) + res.cost,
                )
                tail = [*plans[:-1], last]
                tail_exp = [*plan_exp[:-1], plan_exp[-1] + res.expanded]
            if total < out.cost and total < bound:
                out.order, out.cost, out.plans = list(order), total, list(tail)
                out.plan_expanded = list(tail_exp)
            continue
        # Every remaining sub-goal must be reached from here with the done ones kept, so
        # its own optimal cost bounds the rest of the chain from below: one trial that
        # cannot stay under the bound (or cannot be planned at all) rules this state out.
        children: list[tuple[int, SubResult]] = []
        dead = False
        for j in range(n):
            if j in done:
                continue
            if spent >= budget:
                out.note = f"node budget of {budget} spent"
                out.expanded = spent
                return out
            res = chain.solve(
                state,
                union(done | {j}),
                min(trial_budget, budget - spent),
                cost_bound=min(bound, out.cost) - g,
            )
            spent += res.expanded
            out.trials += 1
            if res.operators is None:
                if res.status == "memory_limit":
                    out.skipped += 1
                    continue
                dead = True  # "bound" or "unsolvable"
                break
            children.append((j, res))
        if dead:
            out.pruned += 1
            continue
        for j, res in children:
            assert res.operators is not None
            nxt = chain.states_along(res.operators, state)[-1]
            g2 = g + res.cost
            nkey = (done | {j}, nxt)
            if best_g.get(nkey, math.inf) <= g2:
                continue
            h = chain.estimate(nxt)
            if h == math.inf:
                continue
            best_g[nkey] = g2
            norder = [*order, j]
            paths[nkey] = (norder, [*plans, _plan_of(res.operators)], [*plan_exp, res.expanded])
            heapq.heappush(
                open_list, (g2 + h, -len(norder), tuple(norder), next(tie), g2, nkey[0], nxt)
            )
    out.expanded = spent
    out.complete = out.skipped == 0
    if not out.order:
        out.order = list(range(n))
    return out


# ---------------------------------------------------------------------- improvement


@dataclass
class Improvement:
    """What :func:`improve_plan` did.

    ``plan`` is the (possibly) shortened plan and ``seams`` its sub-plan
    boundaries (step indices, first 0, last ``len(plan)``); ``replaced``
    counts the windows that were replaced, ``windows`` those tried,
    ``expanded`` their nodes.
    """

    plan: Plan
    seams: list[int]
    groups: list[tuple[int, int]] = field(default_factory=list)
    """For each sub-plan of the result, the range ``(first, last)`` of the given
    sub-plans it replaces (equal when it is one of them unchanged)."""
    window_expanded: list[int] = field(default_factory=list)
    """For each sub-plan of the result, the expansions of the window that made it (0: unchanged)."""
    window_goals: list[tuple[tuple[int, ...], tuple[int, ...]] | None] = field(default_factory=list)
    """For each sub-plan of the result, the goal its window was planned for (fact ids,
    positive and negative: the regression of the rest of the plan), ``None`` when unchanged."""
    expanded: int = 0
    windows: int = 0
    replaced: int = 0
    saved: float = 0.0
    applicable: bool = True
    note: str = ""


def _regress(
    ops: Sequence[GroundOperator], goal: tuple[tuple[int, ...], tuple[int, ...]]
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The literals that must hold before ``ops`` so that they apply and reach ``goal``."""
    pos = set(goal[0])
    neg = set(goal[1])
    for op in reversed(ops):
        add, dele = set(op.add), set(op.delete)
        pos -= add
        neg -= dele - add
        pos.update(op.pre)
        neg.update(op.pre_neg)
    return tuple(sorted(pos)), tuple(sorted(neg))


def improve_plan(
    chain: ChainTask,
    plan: Plan,
    seams: Sequence[int],
    *,
    budget: int = IMPROVE_BUDGET,
    window_budget: int = WINDOW_BUDGET,
    widths: Sequence[int] = (2, 3),
) -> Improvement:
    """Shorten ``plan`` by optimal re-planning of windows around its seams.

    ``seams`` are the step indices where sub-plans meet (with 0 and
    ``len(plan)``).  For each width ``w`` in ``widths``, every window of
    ``w`` consecutive sub-plans is re-planned optimally from the state at its
    start to the regression of the rest of the plan; a cheaper window plan
    replaces it (the window's sub-plans become one).  Repeats until no window
    improves or the node budget is spent.  The plan must reach the problem's
    goal on the ground task; the result does too.
    """
    ops = chain.operators_of(plan)
    full = chain.goal_ids(chain.problem.goal)
    bounds0 = sorted(set(seams) | {0, len(plan)})
    out = Improvement(
        plan,
        bounds0,
        [(k, k) for k in range(len(bounds0) - 1)],
        [0] * (len(bounds0) - 1),
        [None] * (len(bounds0) - 1),
    )
    if not chain.applicable or ops is None or full is None:
        out.applicable = False
        out.note = (
            "the task has conditional effects or derived predicates"
            if not chain.applicable
            else "the goal is not a conjunction of literals"
            if full is None
            else "a plan step is not an operator of the ground task"
        )
        return out
    try:
        states = chain.states_along(ops)
    except ValueError as e:
        out.applicable = False
        out.note = f"the plan does not apply: {e}"
        return out
    if not chain.holds(states[-1], full):
        out.applicable = False
        out.note = "the plan does not reach the goal"
        return out
    bounds = list(out.seams)
    groups = list(out.groups)
    wexp = list(out.window_expanded)
    wgoals = list(out.window_goals)
    spent = 0
    changed = True
    tried: set[tuple[int, tuple[tuple[str, tuple[str, ...]], ...], int]] = set()
    while changed and spent < budget:
        changed = False
        for w in widths:
            k = 0
            while k + w < len(bounds) and spent < budget:
                i, j = bounds[k], bounds[k + w]
                if j - i < 2:
                    k += 1
                    continue
                sig = (states[i], tuple(op_id(o) for o in ops[i:j]), j)
                if sig in tried:
                    k += 1
                    continue
                tried.add(sig)
                need = _regress(ops[j:], full)
                old_cost = float(sum(o.cost for o in ops[i:j]))
                res = chain.solve(
                    states[i], need, min(window_budget, budget - spent), cost_bound=old_cost
                )
                spent += res.expanded
                out.windows += 1
                if res.operators is not None and res.cost < old_cost:
                    new_ops = [*ops[:i], *res.operators, *ops[j:]]
                    new_states = chain.states_along(new_ops)
                    if chain.holds(new_states[-1], full):
                        delta = (j - i) - len(res.operators)
                        ops, states = new_ops, new_states
                        bounds = [*bounds[: k + 1], *(b - delta for b in bounds[k + w :])]
                        groups[k : k + w] = [(groups[k][0], groups[k + w - 1][1])]
                        wexp[k : k + w] = [res.expanded]
                        wgoals[k : k + w] = [need]
                        out.replaced += 1
                        out.saved += old_cost - res.cost
                        changed = True
                        continue
                k += 1
    out.expanded = spent
    out.plan = _plan_of(ops)
    out.seams = bounds
    out.groups = groups
    out.window_expanded = wexp
    out.window_goals = wgoals
    if spent >= budget:
        out.note = f"node budget of {budget} spent"
    return out


def op_id(op: GroundOperator) -> tuple[str, tuple[str, ...]]:
    """A hashable key of a ground operator."""
    return (op.action, op.args)
