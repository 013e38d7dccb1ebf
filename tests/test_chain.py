"""Order search and plan improvement over chains of sub-problems (delta.planning.chain)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from delta.pddl.model import And, Atom, Not
from delta.pddl.parser import parse_domain, parse_problem
from delta.planning.chain import ChainTask, improve_plan, literals_of, search_order
from delta.planning.plan import Plan
from delta.planning.search import SearchStatus, astar
from delta.planning.validate import validate

MINI = Path(__file__).parent / "data" / "release_mini"


@pytest.fixture(scope="module")
def tidy() -> ChainTask:
    domain = parse_domain(MINI / "domains" / "tidy_domain.pddl")
    problem = parse_problem(MINI / "problems" / "corridor_tidy_problem.pddl", domain)
    return ChainTask(domain, problem)


WRAPPER = Atom("item_disposed", ("wrapper",))
CAN = Atom("item_disposed", ("can",))


def test_literals_of_conjunctions_only() -> None:
    a, b = Atom("p", ("x",)), Atom("q", ())
    assert literals_of(And((a, Not(b), And((a,))))) == ([a], [b])
    from delta.pddl.model import Or

    assert literals_of(Or((a, b))) is None


def test_cost_bound_stops_astar_when_no_cheaper_plan_exists(tidy: ChainTask) -> None:
    from dataclasses import replace

    from delta.planning.heuristics import HEURISTICS

    ids = tidy.goal_ids(And((WRAPPER, CAN)))
    assert ids is not None
    task = replace(tidy.task, goal=ids[0], goal_neg=ids[1])
    free = astar(task, HEURISTICS["lmcut"](task))
    assert free.status is SearchStatus.SOLVED and free.cost == 8
    bounded = astar(task, HEURISTICS["lmcut"](task), cost_bound=8)
    assert bounded.status is SearchStatus.BOUND and bounded.operators is None
    assert bounded.expanded <= free.expanded
    loose = astar(task, HEURISTICS["lmcut"](task), cost_bound=9)
    assert loose.status is SearchStatus.SOLVED and loose.cost == 8


def _chain(tidy: ChainTask, goals: list[Atom]) -> tuple[Plan, list[int]]:
    """Optimal sub-plans of accumulating goals, in the given order, and their seams."""
    state = tidy.task.initial
    steps = []
    seams = [0]
    for k in range(len(goals)):
        ids = tidy.goal_ids(And(tuple(goals[: k + 1])))
        assert ids is not None
        res = tidy.solve(state, ids, None)
        assert res.operators is not None
        state = tidy.states_along(res.operators, state)[-1]
        steps += list(res.operators)
        seams.append(len(steps))
    from delta.planning.plan import PlanStep

    return Plan(tuple(PlanStep(o.action, o.args) for o in steps)), seams


def test_improve_plan_replans_the_window_across_a_seam(tidy: ChainTask) -> None:
    plan, seams = _chain(tidy, [WRAPPER, CAN])
    assert len(plan) == 10 and seams == [0, 3, 10]
    imp = improve_plan(tidy, plan, seams)
    assert imp.applicable and imp.replaced == 1 and imp.saved == 2
    assert len(imp.plan) == 8 and imp.seams == [0, 8] and imp.groups == [(0, 1)]
    assert imp.window_goals[0] is not None
    assert validate(tidy.domain, tidy.problem, imp.plan).valid
    assert imp.expanded > 0 and imp.windows >= 1


def test_improve_plan_removes_a_detour_inside_one_plan(tidy: ChainTask) -> None:
    # a wasteful plan: walk to room_c and back before doing the optimal thing
    detour = [
        "(goto robot room_b room_c)",
        "(goto robot room_c room_b)",
        "(pick robot wrapper room_b)",
        "(goto robot room_b room_c)",
        "(goto robot room_c room_d)",
        "(dispose robot wrapper bin_2 room_d)",
        "(goto robot room_d room_e)",
        "(pick robot can room_e)",
        "(goto robot room_e room_d)",
        "(dispose robot can bin_2 room_d)",
    ]
    plan = Plan.from_strings(detour)
    assert validate(tidy.domain, tidy.problem, plan).valid
    imp = improve_plan(tidy, plan, [0, 2, 6, 10])
    assert len(imp.plan) == 8 and validate(tidy.domain, tidy.problem, imp.plan).valid
    # an optimal plan stays as it is
    again = improve_plan(tidy, imp.plan, imp.seams)
    assert again.replaced == 0 and again.plan.steps == imp.plan.steps


def test_improve_plan_refuses_plans_that_do_not_reach_the_goal(tidy: ChainTask) -> None:
    imp = improve_plan(tidy, Plan.from_strings(["(pick robot wrapper room_b)"]), [0, 1])
    assert not imp.applicable and "does not reach the goal" in imp.note
    imp = improve_plan(tidy, Plan.from_strings(["(pick robot can room_b)"]), [0, 1])
    assert not imp.applicable


def test_improve_plan_stays_within_its_budget(tidy: ChainTask) -> None:
    plan, seams = _chain(tidy, [WRAPPER, CAN])
    imp = improve_plan(tidy, plan, seams, budget=3, window_budget=3)
    assert imp.expanded <= 3 and imp.replaced == 0 and "budget" in imp.note


def test_search_order_beats_a_bound_only_when_it_can(tidy: ChainTask) -> None:
    # both orders chain to 10 or more: nothing beats 10
    found = search_order(tidy, [WRAPPER, CAN], bound=10)
    assert math.isinf(found.cost) and found.complete
    # without a bound the cheapest order is reported with its sub-plans
    found = search_order(tidy, [WRAPPER, CAN])
    assert found.cost == 10 and found.order == [0, 1]
    assert [len(p) for p in found.plans] == [3, 7]
    assert len(found.plan_expanded) == 2 and found.trials >= 2
    # reversed: the search still finds the cheaper order
    found = search_order(tidy, [CAN, WRAPPER])
    assert found.cost == 10 and found.order == [1, 0]


def test_search_order_respects_its_total_budget(tidy: ChainTask) -> None:
    found = search_order(tidy, [WRAPPER, CAN], budget=5, trial_budget=5)
    assert found.expanded <= 10 and not found.complete


def test_search_order_needs_conjunctions_of_literals(tidy: ChainTask) -> None:
    from delta.pddl.model import Or

    found = search_order(tidy, [Or((WRAPPER, CAN)), CAN])
    assert not found.applicable and "conjunction of literals" in found.note
