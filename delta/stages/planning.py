"""Stage 5: autoregressive planning (Algorithm 1 of the DELTA paper).

The sub-goals are solved in order by an optimal planner; each sub-problem
starts in the state where the previous sub-plan ended (the simulator writes
that state back as the sub-problem's ``:init``).  The sub-plans are
concatenated and the whole plan is validated against the *original* problem.

When a sub-goal cannot be planned (proven unsolvable, or a planner limit),
``on_failure`` decides:

* ``"merge"`` (default): merge it into the next sub-goal and go on (the last
  one is merged into the remaining full goal);
* ``"remaining"``: plan the whole remaining goal at once from here;
* ``"fail"``: stop with a :class:`~delta.errors.StageError`.

If, after the last sub-goal, the full goal does not hold (a later sub-plan
undid an earlier sub-goal, or the decomposition missed a goal atom), a final
sub-problem for the full goal is solved from there.  Every such decision is
written to the trace.

Two optional steps make the chained plan shorter (both bounded by node
budgets, so their outcome does not depend on the machine's speed; see
:mod:`delta.planning.chain`):

* ``order="search"``: the sub-goals may be planned in another order; an A*
  over chains of accumulating sub-goals finds the cheapest order, with the
  given order's cost as the bound to beat (``decomposition`` becomes
  ``"reordered"`` when it wins);
* ``improve=True``: windows of two or three consecutive sub-plans are
  re-planned optimally towards what the rest of the plan needs
  (``"improved"`` when one got shorter).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

from delta.errors import PipelineError, StageError
from delta.outcomes import Outcome
from delta.pddl.model import And, Atom, Domain, Formula, Problem
from delta.pddl.writer import formula_to_pddl
from delta.planning.chain import (
    IMPROVE_BUDGET,
    ORDER_BUDGET,
    TRIAL_BUDGET,
    WINDOW_BUDGET,
    ChainTask,
    improve_plan,
    search_order,
)
from delta.planning.explain import UnsolvableExplanation, explain_unsolvable
from delta.planning.plan import Plan
from delta.planning.planner import NativePlanner, Planner, PlanResult, PlanStatus
from delta.planning.simulate import problem_from_state, simulate
from delta.planning.validate import ValidationReport, validate
from delta.stages.base import Stage, StageContext
from delta.subgoals import SubGoalSequence

__all__ = ["AutoregressivePlanning", "PlanningOutput", "SubPlanRecord"]


@dataclass
class SubPlanRecord:
    """What happened to one sub-problem of the chain."""

    index: int
    goal: str
    status: str
    length: int | None
    cost: float | None
    expanded: int | None
    seconds: float
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dict(self.__dict__)


@dataclass
class PlanningOutput:
    """Outputs of :class:`AutoregressivePlanning`."""

    plan: Plan
    validation: ValidationReport
    subplans: list[Plan] = field(default_factory=list)
    subproblems: list[Problem] = field(default_factory=list)
    planning_records: list[SubPlanRecord] = field(default_factory=list)
    planning_time: float = 0.0
    """Seconds spent in the planner (parse + ground + search), summed over sub-problems,
    with the order search and plan improvement when they ran."""
    expanded: int = 0
    """Expanded nodes of every search the stage ran: the chain's sub-problems, and the
    trials of the order search and of the plan improvement when they ran."""
    chain_expanded: int = 0
    """Expanded nodes of the sub-problems of the final chain alone."""
    decomposition: str = "given"
    """``"given"`` (the sub-goals in their order), ``"reordered"`` (another order was
    cheaper) or ``"improved"`` (plan improvement shortened the chained plan)."""
    order: list[int] = field(default_factory=list)
    """The order the sub-goals were planned in (indices into the given sequence;
    a sub-goal repeating an earlier one is folded into it when reordering)."""
    given_cost: float | None = None
    """Cost of the plan of the sub-goals in their given order (``None`` when not planned)."""
    search_expanded: int = 0
    """Expanded nodes of the order search's trial sub-plans."""
    improve_expanded: int = 0
    """Expanded nodes of the plan improvement's windows."""
    search_complete: bool | None = None
    """Whether the order search tried every order (``None``: it did not run); when false,
    :attr:`search_skipped` trial sub-plans stopped at their node budget."""
    search_skipped: int = 0
    optimise_seconds: float = 0.0
    """Seconds of the order search and the plan improvement (part of :attr:`planning_time`)."""
    notes: list[str] = field(default_factory=list)
    """What the order search and the improvement did, one sentence each."""
    chain_goals: list[Formula] = field(default_factory=list)
    """The goal of each sub-problem of the final chain (one per entry of :attr:`subplans`)."""
    chain_records: list[SubPlanRecord] = field(default_factory=list)
    """The records of the sub-problems of the final chain (failed attempts left out)."""
    unsolvable: UnsolvableExplanation | None = None
    """Why the sub-problem the stage failed on has no plan (set only when the stage fails
    because that sub-problem is proven unsolvable; see :mod:`delta.planning.explain`)."""


def _conj(parts: list[Formula]) -> Formula:
    flat: list[Formula] = []
    for p in parts:
        if isinstance(p, And):
            flat.extend(q for q in p.parts if q not in flat)
        elif p not in flat:
            flat.append(p)
    return flat[0] if len(flat) == 1 else And(tuple(flat))


def _parts(g: Formula) -> frozenset[Formula]:
    return frozenset(g.parts) if isinstance(g, And) else frozenset((g,))


def _goal_text(g: Formula) -> str:
    return formula_to_pddl(g)


class AutoregressivePlanning(Stage[PlanningOutput]):
    """Solve the sub-goals one after the other from where the last plan ended.

    ``planner`` defaults to the pipeline's planner, else the native A* with
    LM-cut.  ``time_limit`` is per sub-problem (seconds).  ``accumulate``
    makes each sub-problem's goal the conjunction of all sub-goals so far
    (``None`` follows the :class:`~delta.subgoals.SubGoalSequence`).
    ``order`` (``"given"`` or ``"search"``) and ``improve`` turn on the order
    search and the plan improvement of the module docstring, with node
    budgets ``order_budget`` (all trials), ``trial_budget`` (one trial),
    ``improve_budget`` and ``window_budget`` (one window); ``None`` for the
    last two means the defaults of :mod:`delta.planning.chain`, raised to
    four times the largest sub-problem of the given chain.  They use the
    native planner on the full task, grounded once; the order search always
    accumulates.  ``anytime`` is what happens when the native optimal search
    of a sub-problem runs out of time: anytime search (a first plan fast,
    improved until a second ``time_limit``; see
    :class:`~delta.planning.planner.NativePlanner`) returns a plan, not
    proven optimal.  ``None`` (the default) does so for a chain of one
    sub-goal, i.e. the undecomposed baseline.
    """

    name = "autoregressive_planning"

    def __init__(
        self,
        planner: Planner | None = None,
        time_limit: float | None = 60.0,
        on_failure: Literal["merge", "remaining", "fail"] = "merge",
        accumulate: bool | None = None,
        complete_goal: bool = True,
        order: Literal["given", "search"] = "given",
        improve: bool = False,
        order_budget: int = ORDER_BUDGET,
        trial_budget: int | None = None,
        improve_budget: int = IMPROVE_BUDGET,
        window_budget: int | None = None,
        anytime: bool | None = None,
    ) -> None:
        self.planner = planner
        self.anytime = anytime
        self.time_limit = time_limit
        self.on_failure = on_failure
        self.accumulate = accumulate
        self.complete_goal = complete_goal
        if order not in ("given", "search"):
            raise PipelineError(f"unknown order {order!r}; expected 'given' or 'search'")
        self.order = order
        self.improve = improve
        self.order_budget = order_budget
        self.trial_budget = trial_budget
        self.improve_budget = improve_budget
        self.window_budget = window_budget

    def run(
        self, ctx: StageContext, *, domain: Domain, problem: Problem, subgoals: SubGoalSequence
    ) -> PlanningOutput:
        """Plan the chain, concatenate, validate."""
        planner: Planner = self.planner or ctx.planner or NativePlanner()
        accumulate = subgoals.accumulate if self.accumulate is None else self.accumulate
        goals: list[Formula] = [sg.goal for sg in subgoals]
        self._anytime_now = len(goals) == 1 if self.anytime is None else self.anytime
        labels: list[str] = [sg.nl or _goal_text(sg.goal) for sg in subgoals]
        states: list[frozenset[Atom]] = [frozenset(problem.init)]
        out = PlanningOutput(plan=Plan((), 0), validation=_not_run())
        achieved: list[Formula] = []
        i = 0
        while i < len(goals):
            goal = _conj([*achieved, goals[i]]) if accumulate else goals[i]
            result, state_after = self._solve(
                ctx, planner, domain, problem, states[-1], goal, out, labels[i]
            )
            if result.solved and state_after is not None:
                states.append(state_after)
                achieved.append(goals[i])
                i += 1
                continue
            why = f"sub-goal {i + 1} ({labels[i]}) {result.status.value}"
            if self.on_failure == "fail":
                raise self._failure(result, why, out, domain)
            if result.status is PlanStatus.UNSOLVABLE and achieved:
                # A dead end the previous sub-plan led into: take it back and plan both together.
                ctx.note(f"{why}: backtracking, merged with sub-goal {i}")
                achieved.pop()
                states.pop()
                out.subplans.pop()
                out.chain_goals.pop()
                out.chain_records.pop()
                goals[i - 1 : i + 1] = [_conj([goals[i - 1], goals[i]])]
                labels[i - 1 : i + 1] = [f"{labels[i - 1]}; {labels[i]}"]
                i -= 1
                continue
            if self.on_failure == "merge" and i + 1 < len(goals):
                ctx.note(f"{why}: merged into sub-goal {i + 2}")
                goals[i : i + 2] = [_conj([goals[i], goals[i + 1]])]
                labels[i : i + 2] = [f"{labels[i]}; {labels[i + 1]}"]
                continue
            remaining = _conj([*goals[i:], problem.goal])
            if _parts(remaining) == _parts(goal):
                # the remaining goal is the one that just failed: do not pay for it twice
                raise self._failure(result, why, out, domain)
            ctx.note(f"{why}: planning the remaining goal at once")
            result, state_after = self._solve(
                ctx, planner, domain, problem, states[-1], remaining, out, "remaining goal"
            )
            if result.solved and state_after is not None:
                states.append(state_after)
                achieved.extend(goals[i:])
                break
            raise self._failure(result, why, out, domain)
        state = states[-1]
        if self.complete_goal and not _holds(domain, problem, state):
            ctx.note("the full goal does not hold after the last sub-goal: planning it from there")
            result, state_after = self._solve(
                ctx, planner, domain, problem, state, problem.goal, out, "full goal"
            )
            if not (result.solved and state_after is not None):
                raise self._failure(result, "the completion sub-problem failed", out, domain)
            state = state_after
        out.plan = Plan.concatenate(out.subplans)
        out.chain_expanded = out.expanded
        out.order = list(range(len(subgoals)))
        out.given_cost = _cost(out.plan)
        if self.order == "search" or self.improve:
            self._optimise(ctx, domain, problem, subgoals, out)
        out.validation = validate(domain, problem, out.plan)
        if not out.validation.valid:
            raise StageError(
                f"the concatenated plan does not validate: {out.validation.message}",
                stage=self.name,
                check=Outcome.INVALID_PLAN.value,
                partial=out,
            )
        return out

    def _solve(
        self,
        ctx: StageContext,
        planner: Planner,
        domain: Domain,
        problem: Problem,
        state: frozenset[Atom],
        goal: Formula,
        out: PlanningOutput,
        label: str,
    ) -> tuple[PlanResult, frozenset[Atom] | None]:
        index = len(out.subproblems) + 1
        sub = problem_from_state(problem, state, goal=goal, name=f"{problem.name}-sub{index}")
        t0 = time.perf_counter()
        result = planner.solve(domain, sub, time_limit=self.time_limit)
        if (
            result.status is PlanStatus.TIMEOUT
            and getattr(self, "_anytime_now", False)
            and isinstance(planner, NativePlanner)
            and not planner.anytime
        ):
            ctx.note(f"sub-problem {index}: optimal search ran out of time; anytime search")
            anytime = NativePlanner(
                planner.search, planner.heuristic, node_limit=planner.node_limit, anytime=True
            )
            result = anytime.solve(domain, sub, time_limit=self.time_limit)
        seconds = time.perf_counter() - t0
        out.subproblems.append(sub)
        out.planning_time += result.times.total or seconds
        out.expanded += result.expanded or 0
        state_after: frozenset[Atom] | None = None
        note = result.message
        if result.solved and result.plan is not None:
            sim = simulate(domain, sub, result.plan)
            if sim.ok:
                state_after = sim.final_state
                out.subplans.append(result.plan)
                out.chain_goals.append(goal)
            else:
                note = f"the planner's sub-plan does not simulate: {sim.message}"
        record = SubPlanRecord(
            index=index,
            goal=label,
            status=result.status.value,
            length=len(result.plan) if result.plan is not None else None,
            cost=float(result.cost) if result.cost is not None else None,
            expanded=result.expanded,
            seconds=seconds,
            note=note,
        )
        out.planning_records.append(record)
        if state_after is not None:
            out.chain_records.append(record)
        ctx.note(
            f"sub-problem {index} ({label}): {result.status.value}"
            + (f", {len(result.plan)} steps" if result.plan is not None else "")
            + (f", {result.expanded} expanded" if result.expanded is not None else "")
        )
        return result, state_after

    def _optimise(
        self,
        ctx: StageContext,
        domain: Domain,
        problem: Problem,
        subgoals: SubGoalSequence,
        out: PlanningOutput,
    ) -> None:
        """Order search and plan improvement on the chained plan (in place)."""
        t0 = time.perf_counter()
        try:
            self._optimise_chain(ctx, domain, problem, subgoals, out)
        finally:
            out.optimise_seconds = time.perf_counter() - t0
            out.planning_time += out.optimise_seconds

    def _optimise_chain(
        self,
        ctx: StageContext,
        domain: Domain,
        problem: Problem,
        subgoals: SubGoalSequence,
        out: PlanningOutput,
    ) -> None:
        chain = ChainTask(domain, problem)
        if not chain.applicable:
            out.notes.append(
                "order search and improvement skipped: the task has conditional effects "
                "or derived predicates"
            )
            ctx.note(out.notes[-1])
            return
        # One entry per sub-plan of the chain: (plan, sub-problem goal, label, expanded).
        segments = [
            (p, g, r.goal, r.expanded or 0)
            for p, g, r in zip(out.subplans, out.chain_goals, out.chain_records)
        ]
        incumbent = _cost(out.plan)
        largest = 4 * max((seg[3] for seg in segments), default=0)
        trial_budget = self.trial_budget or max(TRIAL_BUDGET, largest)
        window_budget = self.window_budget or max(WINDOW_BUDGET, largest)
        if self.order == "search":
            distinct: list[int] = []
            seen: list[Formula] = []
            for k, sg in enumerate(subgoals):
                if sg.goal not in seen:
                    seen.append(sg.goal)
                    distinct.append(k)
            found = search_order(
                chain,
                [subgoals[k].goal for k in distinct],
                bound=incumbent,
                budget=self.order_budget,
                trial_budget=trial_budget,
            )
            out.search_expanded = found.expanded
            out.expanded += found.expanded
            out.search_complete = found.complete
            out.search_skipped = found.skipped
            cut = (
                ""
                if found.complete
                else f"; {found.skipped} trial sub-plans stopped at their budget of "
                f"{trial_budget} nodes, so not every order was tried"
            )
            if found.note and "node budget" in found.note:
                cut += f"; {found.note}"
            if found.cost < incumbent:
                order = [distinct[j] for j in found.order]
                out.notes.append(
                    f"order search: cost {_num(found.cost)} instead of {_num(incumbent)}, "
                    f"sub-goals in the order {', '.join(str(k + 1) for k in order)} "
                    f"({found.trials} trial sub-plans, {found.expanded} expanded{cut})"
                )
                segments = []
                kept: list[Formula] = []
                for n, (k, p, exp) in enumerate(zip(order, found.plans, found.plan_expanded)):
                    kept.append(subgoals[k].goal)
                    goal = _conj(kept if n + 1 < len(order) else [*kept, problem.goal])
                    label = subgoals[k].nl or _goal_text(subgoals[k].goal)
                    segments.append((p, goal, label, exp))
                incumbent = found.cost
                out.order = order
                out.decomposition = "reordered"
            else:
                out.notes.append(
                    "order search: no order is cheaper"
                    + f" ({found.trials} trial sub-plans, {found.expanded} expanded{cut}"
                    + (f"; {found.note}" if found.note and "node budget" not in found.note else "")
                    + ")"
                )
            ctx.note(out.notes[-1])
        if self.improve:
            plan = Plan.concatenate([seg[0] for seg in segments])
            seams = [0]
            for seg in segments:
                seams.append(seams[-1] + len(seg[0]))
            imp = improve_plan(
                chain, plan, seams, budget=self.improve_budget, window_budget=window_budget
            )
            out.improve_expanded = imp.expanded
            out.expanded += imp.expanded
            if imp.applicable and imp.replaced:
                out.notes.append(
                    f"plan improvement: {imp.replaced} window(s) re-planned, cost "
                    f"{_num(incumbent)} -> {_num(incumbent - imp.saved)} ({imp.windows} windows "
                    f"tried, {imp.expanded} expanded)"
                )
                merged = []
                bounds = list(zip(imp.seams, imp.seams[1:]))
                for (lo, hi), (a, b), need, wx in zip(
                    imp.groups, bounds, imp.window_goals, imp.window_expanded
                ):
                    steps = Plan(imp.plan.steps[a:b])
                    if lo == hi:
                        merged.append((steps, segments[lo][1], segments[lo][2], segments[lo][3]))
                    else:
                        label = "; ".join(seg[2] for seg in segments[lo : hi + 1])
                        goal = chain.formula(need) if need is not None else segments[hi][1]
                        merged.append((steps, goal, f"re-planned window: {label}", wx))
                segments = merged
                out.decomposition = "improved"
            else:
                out.notes.append(
                    "plan improvement: no window got shorter"
                    + (f" ({imp.note})" if imp.note else "")
                    + f" ({imp.windows} windows tried, {imp.expanded} expanded)"
                )
            ctx.note(out.notes[-1])
        if out.decomposition == "given":
            return
        # Rebuild the chain from the final segments (states by the lifted simulator).
        plan = Plan.concatenate([seg[0] for seg in segments])
        sim = simulate(domain, problem, plan)
        if not sim.ok:  # pragma: no cover - the chain checks every plan on the ground task
            out.notes.append(f"the optimised plan does not simulate ({sim.message}): not used")
            out.decomposition = "given"
            return
        out.subplans, out.subproblems, out.planning_records, out.chain_goals = [], [], [], []
        position = 0
        for k, (p, goal, label, exp) in enumerate(segments, start=1):
            out.subproblems.append(
                problem_from_state(
                    problem, sim.states[position], goal=goal, name=f"{problem.name}-sub{k}"
                )
            )
            out.subplans.append(Plan(p.steps, _cost(p)))
            out.chain_goals.append(goal)
            out.planning_records.append(
                SubPlanRecord(
                    index=k,
                    goal=label,
                    status=PlanStatus.SOLVED_OPTIMALLY.value,
                    length=len(p),
                    cost=_cost(p),
                    expanded=exp,
                    seconds=0.0,
                    note=out.decomposition,
                )
            )
            position += len(p)
        out.chain_records = list(out.planning_records)
        out.plan = Plan.concatenate(out.subplans)
        out.chain_expanded = sum(seg[3] for seg in segments)

    def _failure(
        self, result: PlanResult, why: str, out: PlanningOutput, domain: Domain | None = None
    ) -> StageError:
        check = (
            Outcome.PLANNER_TIMEOUT
            if result.status in (PlanStatus.TIMEOUT, PlanStatus.MEMORY_LIMIT)
            else Outcome.UNSOLVABLE
        )
        out.plan = Plan.concatenate(out.subplans)
        parts = [why, result.message]
        if result.status is PlanStatus.UNSOLVABLE and domain is not None and out.subproblems:
            # The cause, from the sub-problem that failed (the last one solved).
            out.unsolvable = explain_unsolvable(
                domain, out.subproblems[-1], expanded=result.expanded
            )
            parts.append(f"because {out.unsolvable.summary()}")
        return StageError(
            "; ".join(p for p in parts if p),
            stage=self.name,
            check=check.value,
            partial=out,
        )


def _cost(plan: Plan) -> float:
    return float(plan.cost) if plan.cost is not None else float(len(plan))


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _holds(domain: Domain, problem: Problem, state: frozenset[Atom]) -> bool:
    return validate(domain, problem_from_state(problem, state), Plan(())).valid


def _not_run() -> ValidationReport:
    from delta.planning.simulate import Reason

    return ValidationReport(
        valid=False, steps_applied=0, cost=0, reason=Reason.GOAL_NOT_REACHED, message="not run"
    )
