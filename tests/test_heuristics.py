"""Heuristics: known values on hand-built tasks, admissibility against brute force, FD agreement."""

from __future__ import annotations

import heapq
import json
import math
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delta.errors import UnsupportedFeatureError
from delta.pddl.model import Atom
from delta.planning.heuristics import (
    HEURISTICS,
    BlindHeuristic,
    FFHeuristic,
    Heuristic,
    HMaxHeuristic,
    LMCutHeuristic,
)
from delta.planning.task import (
    GroundAxiom,
    GroundConditionalEffect,
    GroundOperator,
    GroundTask,
    mask_of,
)

# -- helpers -------------------------------------------------------------------------------


def op(
    name: str,
    pre: tuple[int, ...] = (),
    add: tuple[int, ...] = (),
    delete: tuple[int, ...] = (),
    cost: int = 1,
    pre_neg: tuple[int, ...] = (),
    cond: tuple[GroundConditionalEffect, ...] = (),
) -> GroundOperator:
    """A ground operator on fact ids."""
    return GroundOperator(name, (), pre, pre_neg, add, delete, cost, cond)


def task(
    n: int,
    init: tuple[int, ...],
    goal: tuple[int, ...],
    ops: tuple[GroundOperator, ...],
    axioms: tuple[GroundAxiom, ...] = (),
    derived: tuple[int, ...] = (),
    goal_neg: tuple[int, ...] = (),
) -> GroundTask:
    """A ground task over facts ``f0 .. f{n-1}``; the initial state is closed under axioms."""
    t = GroundTask(
        "t",
        "d",
        tuple(Atom(f"f{i}") for i in range(n)),
        mask_of(init),
        goal,
        goal_neg,
        ops,
        axioms,
        derived,
    )
    t.initial = t.close(t.initial)
    return t


def optimal_cost(t: GroundTask, state: int) -> float:
    """h*(state) by uniform-cost search over all reachable states (brute force)."""
    dist = {state: 0}
    queue = [(0, state)]
    while queue:
        g, s = heapq.heappop(queue)
        if g > dist[s]:
            continue
        if t.is_goal(s):
            return g
        for o in t.operators:
            if o.applicable(s):
                s2 = t.successor(s, o)
                g2 = g + o.cost
                if g2 < dist.get(s2, math.inf):
                    dist[s2] = g2
                    heapq.heappush(queue, (g2, s2))
    return math.inf


def reachable_states(t: GroundTask, limit: int = 40) -> list[int]:
    """Up to ``limit`` states reachable from the initial state (breadth first)."""
    seen = [t.initial]
    known = {t.initial}
    i = 0
    while i < len(seen) and len(seen) < limit:
        s = seen[i]
        i += 1
        for o in t.operators:
            if o.applicable(s):
                s2 = t.successor(s, o)
                if s2 not in known:
                    known.add(s2)
                    seen.append(s2)
    return seen[:limit]


ALL = ("lmcut", "hmax", "ff", "blind")
ADMISSIBLE = ("lmcut", "hmax", "blind")


def values(t: GroundTask, state: int | None = None) -> dict[str, float]:
    """Every registered heuristic's value on ``state`` (default: the initial state)."""
    s = t.initial if state is None else state
    return {name: HEURISTICS[name](t)(s) for name in ALL}


# -- the registry and protocol -------------------------------------------------------------


def test_registry_and_protocol() -> None:
    t = task(2, (0,), (1,), (op("a", (0,), (1,)),))
    assert set(HEURISTICS) == set(ALL)
    for name, factory in HEURISTICS.items():
        h = factory(t)
        assert isinstance(h, Heuristic)
        assert h.name == name
        assert h.admissible == (name != "ff")


# -- known values on tiny tasks -------------------------------------------------------------


def test_chain() -> None:
    # f0 -a-> f1 -b-> f2, goal f2
    t = task(3, (0,), (2,), (op("a", (0,), (1,), (0,)), op("b", (1,), (2,))))
    assert values(t) == {"lmcut": 2, "hmax": 2, "ff": 2, "blind": 1}


def test_independent_goals_lmcut_beats_hmax() -> None:
    t = task(3, (0,), (1, 2), (op("a", (0,), (1,)), op("b", (0,), (2,))))
    assert values(t) == {"lmcut": 2, "hmax": 1, "ff": 2, "blind": 1}


def test_action_costs_and_shared_operator() -> None:
    # one expensive op reaching both goals vs two cheap ones: h* = min(5, 2 + 2) = 4
    t = task(
        3,
        (0,),
        (1, 2),
        (
            op("both", (0,), (1, 2), cost=5),
            op("a", (0,), (1,), cost=2),
            op("b", (0,), (2,), cost=2),
        ),
    )
    v = values(t)
    assert v["lmcut"] == 4 == optimal_cost(t, t.initial)
    assert v["hmax"] == 2
    assert v["blind"] == 2
    assert v["ff"] >= 4


def test_non_integer_costs_are_refused_by_the_relaxation_heuristics() -> None:
    # Grounding only produces integer costs; a hand-built task with others gets
    # a typed error (compiled and pure-Python modules alike), not a wrong value.
    ops = (
        GroundOperator("a", (), (0,), (), (1,), (), 0.5),  # type: ignore[arg-type]
        GroundOperator("b", (), (0,), (), (2,), (), 1.25),  # type: ignore[arg-type]
    )
    t = task(3, (0,), (1, 2), ops)
    for cls in (LMCutHeuristic, HMaxHeuristic, FFHeuristic):
        with pytest.raises(UnsupportedFeatureError, match=r"\(a\): cost 0\.5 is not"):
            cls(t)
    assert BlindHeuristic(t)(t.initial) == pytest.approx(0.5)


def test_goal_state_is_zero() -> None:
    t = task(2, (0, 1), (1,), (op("a", (0,), (1,), cost=3),))
    assert values(t) == dict.fromkeys(ALL, 0)


def test_dead_end_is_inf() -> None:
    t = task(3, (0,), (2,), (op("a", (1,), (2,)),))
    v = values(t)
    assert v["lmcut"] == v["hmax"] == v["ff"] == math.inf
    assert v["blind"] == 1
    assert BlindHeuristic(task(2, (0,), (1,), ()))(mask_of((0,))) == math.inf


def test_zero_cost_operators() -> None:
    # f0 -free-> f1 -paid(3)-> f2 -free-> f3
    t = task(
        4,
        (0,),
        (3,),
        (op("x", (0,), (1,), cost=0), op("y", (1,), (2,), cost=3), op("z", (2,), (3,), cost=0)),
    )
    assert values(t) == {"lmcut": 3, "hmax": 3, "ff": 3, "blind": 0}


def test_negative_conditions_use_complement_facts() -> None:
    # 'a' needs f1 false, but f1 is true and nothing deletes it: the complement
    # "f1 is false" has no achiever, so the relaxation sees the dead end.
    t = task(3, (0, 1), (2,), (op("a", (0,), (2,), pre_neg=(1,)),), goal_neg=(0,))
    assert optimal_cost(t, t.initial) == math.inf
    assert values(t) == {"lmcut": math.inf, "hmax": math.inf, "ff": math.inf, "blind": 1}
    # Now 'b' (cost 2) deletes f1 first: every estimate must count it, and
    # the negative goal (f0 false) needs 'c' (cost 3), which deletes f0.
    ops = (
        op("a", (0,), (2,), pre_neg=(1,)),
        op("b", (), (), delete=(1,), cost=2),
        op("c", (2,), (), delete=(0,), cost=3),
    )
    t = task(3, (0, 1), (2,), ops, goal_neg=(0,))
    assert optimal_cost(t, t.initial) == 6
    assert values(t) == {"lmcut": 6, "hmax": 6, "ff": 6, "blind": 1}


def test_negative_conditions_on_derived_facts_are_dropped() -> None:
    # f1 is derived from f0; 'a' needs f1 false.  No operator deletes a derived
    # fact, so its complement is not modelled and the relaxation ignores it.
    ax = GroundAxiom(1, (0,), (), 0)
    ops = (op("a", (), (2,), pre_neg=(1,)), op("d", (0,), (), delete=(0,), cost=2))
    t = task(3, (0,), (2,), ops, axioms=(ax,), derived=(1,))
    assert optimal_cost(t, t.initial) == 3
    v = values(t)
    assert v["lmcut"] == v["hmax"] == v["ff"] == 1


def test_conditional_effects_share_the_operator_cost() -> None:
    # One application of 'o' (cost 2) adds f1 unconditionally and f2 when f0 holds.
    ce = GroundConditionalEffect((0,), (), (2,), ())
    t = task(3, (0,), (1, 2), (op("o", (), (1,), cost=2, cond=(ce,)),))
    assert optimal_cost(t, t.initial) == 2
    # Counting the copies separately would give 4; the shared cost group gives 2.
    assert values(t) == {"lmcut": 2, "hmax": 2, "ff": 2, "blind": 2}


def test_conditional_effect_needs_its_condition() -> None:
    # 'o' adds f2 only if f1 holds; f1 costs 1 more ('p').
    ce = GroundConditionalEffect((1,), (), (2,), ())
    t = task(3, (0,), (2,), (op("o", (0,), (), cost=1, cond=(ce,)), op("p", (0,), (1,), cost=1)))
    assert optimal_cost(t, t.initial) == 2
    assert values(t) == {"lmcut": 2, "hmax": 2, "ff": 2, "blind": 1}


def test_operator_needed_twice_keeps_hmax() -> None:
    # 'o' (cost 3) adds f1, and adds the goal f0 only when f1 already holds: two
    # applications.  The group-wide cut reduction alone would give 3; the result is
    # max(LM-cut, h^max) = 6 = h*.
    ce = GroundConditionalEffect((1,), (), (0,), ())
    t = task(2, (), (0,), (op("o", (), (1,), cost=3, cond=(ce,)),))
    assert optimal_cost(t, t.initial) == 6
    assert LMCutHeuristic(t)(t.initial) == 6 == HMaxHeuristic(t)(t.initial)


def test_axioms_are_free_relaxed_operators() -> None:
    # derived f3 <- f1, f2; goal f3; f1 and f2 each cost 1
    ax = (GroundAxiom(3, (1, 2), ()),)
    t = task(4, (0,), (3,), (op("a", (0,), (1,)), op("b", (0,), (2,))), ax, (3,))
    assert optimal_cost(t, t.initial) == 2
    assert values(t) == {"lmcut": 2, "hmax": 1, "ff": 2, "blind": 1}
    # a state where the axiom already fired
    s = t.close(mask_of((0, 1, 2)))
    assert values(t, s) == dict.fromkeys(ALL, 0)


def test_repeated_evaluation_is_stable() -> None:
    chain = [op(f"o{i}", (i,), (i + 1,), cost=i % 3) for i in range(6)]
    ops = (*chain, op("skip", (0,), (4,), cost=2))
    t = task(7, (0,), (6,), ops)
    h = LMCutHeuristic(t)
    first = [h(s) for s in reachable_states(t)]
    assert first == [h(s) for s in reachable_states(t)]
    assert first[0] == optimal_cost(t, t.initial)


def test_tie_breaking_switch_keeps_admissibility() -> None:
    ops = (
        op("a", (0,), (1,), cost=0),
        op("b", (1,), (2,)),
        op("c", (0,), (2,), cost=2),
        op("d", (1, 2), (3,), cost=0),
    )
    t = task(4, (0,), (3,), ops)
    for tb in (True, False):
        assert LMCutHeuristic(t, tie_breaking=tb)(t.initial) == 1 == optimal_cost(t, t.initial)


# -- admissibility on random tasks ---------------------------------------------------------


@st.composite
def random_tasks(draw: st.DrawFn) -> GroundTask:
    """Small random tasks: negative preconditions, conditional effects, zero costs, axioms."""
    n_basic = draw(st.integers(2, 5))
    n_derived = draw(st.integers(0, 2))
    n = n_basic + n_derived
    basic = list(range(n_basic))
    every = list(range(n))
    facts = st.lists(st.sampled_from(basic), max_size=3, unique=True).map(tuple)
    conds = st.lists(st.sampled_from(every), max_size=2, unique=True).map(tuple)
    ops = []
    for i in range(draw(st.integers(1, 6))):
        ces = tuple(
            GroundConditionalEffect(
                draw(conds), draw(conds.filter(lambda c: len(c) < 2)), draw(facts), draw(facts)
            )
            for _ in range(draw(st.integers(0, 2)))
        )
        ops.append(
            GroundOperator(
                f"o{i}",
                (),
                draw(conds),
                draw(st.lists(st.sampled_from(every), max_size=1).map(tuple)),
                draw(facts),
                draw(facts),
                draw(st.integers(0, 3)),
                ces,
            )
        )
    axioms = tuple(
        GroundAxiom(
            n_basic + j, draw(facts), draw(st.lists(st.sampled_from(basic), max_size=1).map(tuple))
        )
        for j in range(n_derived)
        for _ in range(draw(st.integers(1, 2)))
    )
    init = tuple(draw(st.lists(st.sampled_from(basic), max_size=n_basic, unique=True)))
    goal = tuple(draw(st.lists(st.sampled_from(every), min_size=1, max_size=3, unique=True)))
    goal_neg = tuple(draw(st.lists(st.sampled_from(basic), max_size=1)))
    return task(n, init, goal, tuple(ops), axioms, tuple(range(n_basic, n)), goal_neg)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks())
def test_admissible_on_random_tasks(t: GroundTask) -> None:
    hs = {name: HEURISTICS[name](t) for name in ALL}
    for s in reachable_states(t, 12):
        star = optimal_cost(t, s)
        v = {name: h(s) for name, h in hs.items()}
        for name in ADMISSIBLE:
            assert v[name] <= star, (name, v, star)
        assert v["hmax"] <= v["lmcut"]
        # the three relaxation heuristics agree on relaxed reachability
        assert (v["lmcut"] == math.inf) == (v["hmax"] == math.inf) == (v["ff"] == math.inf)
        if t.is_goal(s):
            assert v == dict.fromkeys(ALL, 0)
        for name in ALL:
            assert v[name] == math.inf or isinstance(v[name], int)


@st.composite
def conditional_effect_tasks(draw: st.DrawFn) -> GroundTask:
    """One operator whose conditional effects achieve several goals at once, plus rivals.

    This is where counting an operator once per relaxed copy would overestimate.
    """
    n_goals = draw(st.integers(2, 4))
    n_conds = draw(st.integers(1, 2))
    goals = list(range(n_goals))
    conds = list(range(n_goals, n_goals + n_conds))
    ces = tuple(
        GroundConditionalEffect(
            tuple(draw(st.lists(st.sampled_from(conds), max_size=1))), (), (g,), ()
        )
        for g in goals
    )
    ops = [op("big", (), (), cost=draw(st.integers(1, 4)), cond=ces)]
    for g in goals:
        if draw(st.booleans()):
            ops.append(op(f"small{g}", (), (g,), cost=draw(st.integers(1, 4))))
    for c in conds:
        ops.append(op(f"enable{c}", (), (c,), cost=draw(st.integers(0, 2))))
    init = tuple(draw(st.lists(st.sampled_from(conds), unique=True)))
    return task(n_goals + n_conds, init, tuple(goals), tuple(ops))


@settings(max_examples=150, deadline=None)
@given(conditional_effect_tasks())
def test_admissible_with_multi_goal_conditional_effects(t: GroundTask) -> None:
    star = optimal_cost(t, t.initial)
    assert LMCutHeuristic(t)(t.initial) <= star
    assert HMaxHeuristic(t)(t.initial) <= star


@settings(max_examples=60, deadline=None)
@given(random_tasks(), st.booleans())
def test_lmcut_without_tie_breaking_is_admissible(t: GroundTask, tb: bool) -> None:
    h = LMCutHeuristic(t, tie_breaking=tb)
    assert h(t.initial) <= optimal_cost(t, t.initial)


def test_hmax_and_ff_on_a_longer_chain() -> None:
    n = 30
    ops = tuple(op(f"o{i}", (i,), (i + 1,), cost=2) for i in range(n - 1))
    t = task(n, (0,), (n - 1,), ops)
    assert HMaxHeuristic(t)(t.initial) == 2 * (n - 1)
    assert FFHeuristic(t)(t.initial) == 2 * (n - 1)
    assert LMCutHeuristic(t)(t.initial) == 2 * (n - 1)


# -- agreement with Fast Downward's initial LM-cut values -----------------------------------

# Differences with this relaxation's precondition order (the causal order of the
# predicates, see ``_precondition_keys``).  All are tie-breaking effects: LM-cut's value
# depends on which maximal precondition becomes an operator's supporter and on the order
# of queue operations; FD orders facts by its SAS+ variables (a causal-graph order over
# variables found by its invariant synthesis), which a predicate-level order only
# approximates.  Every value stays <= the optimal cost.
KNOWN_DIFFERENCES = {
    "depot/p02.pddl": (13, 12),
    "depot/p03.pddl": (18, 17),
    "elevators-opt08-strips/p02.pddl": (20, 19),
    "elevators-opt08-strips/p05.pddl": (25, 31),
    "rovers/p05.pddl": (16, 18),
    "transport-opt08-strips/p03.pddl": (142, 131),
    "transport-opt08-strips/p04.pddl": (153, 138),
    "transport-opt08-strips/p05.pddl": (158, 172),
}
"""problem -> (ours, FD's) initial LM-cut value."""

_SLOW = ("settlers-opt18-adl", "transport-opt08-strips/p05", "psr-large/p03")


def test_initial_lmcut_agrees_with_fast_downward(ipc_dir: Path) -> None:
    from delta.pddl import parse_domain, parse_problem
    from delta.planning import ground

    manifest = json.loads((ipc_dir / "manifest.fd.json").read_text())
    same = compared = 0
    unexpected = []
    for entry in manifest:
        if entry["problem"].startswith(_SLOW):
            continue
        domain = parse_domain(ipc_dir / entry["domain"])
        t = ground(domain, parse_problem(ipc_dir / entry["problem"], domain))
        value = LMCutHeuristic(t)(t.initial)
        assert HMaxHeuristic(t)(t.initial) <= value
        if entry.get("cost") is not None:
            assert value <= entry["cost"], entry["problem"]
        fd = entry.get("initial_h")
        if fd is None:  # FD's LM-cut refused the task (conditional effects / axioms)
            continue
        compared += 1
        if value == fd:
            same += 1
        elif KNOWN_DIFFERENCES.get(entry["problem"]) != (value, fd):
            unexpected.append((entry["problem"], value, fd))
    assert compared >= 90
    assert same >= 0.9 * compared, (same, compared, unexpected)


# -- the fast paths: unit costs, many cut rounds, early-stopped h^max updates ---------------


@st.composite
def strips_tasks(draw: st.DrawFn, unit: bool) -> GroundTask:
    """Larger STRIPS tasks (up to 8 facts, 10 operators): many LM-cut rounds per state.

    With ``unit`` every cost is 0 or 1 (LM-cut's unit-cost path), else 0..4.
    """
    n = draw(st.integers(4, 8))
    every = list(range(n))
    facts = st.lists(st.sampled_from(every), max_size=3, unique=True).map(tuple)
    costs = st.integers(0, 1) if unit else st.integers(0, 4)
    ops = tuple(
        op(
            f"o{i}",
            draw(facts),
            draw(st.lists(st.sampled_from(every), min_size=1, max_size=2, unique=True).map(tuple)),
            draw(facts),
            draw(costs),
        )
        for i in range(draw(st.integers(3, 10)))
    )
    init = tuple(draw(st.lists(st.sampled_from(every), min_size=1, max_size=3, unique=True)))
    goal = tuple(draw(st.lists(st.sampled_from(every), min_size=1, max_size=4, unique=True)))
    return task(n, init, goal, ops)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.booleans().flatmap(lambda unit: strips_tasks(unit).map(lambda t: (t, unit))))
def test_lmcut_admissible_on_larger_strips_tasks(case: tuple[GroundTask, bool]) -> None:
    from delta.planning.heuristics._relaxed import RelaxedTask

    t, unit = case
    assert RelaxedTask(t).unit_cost or not unit
    lm = LMCutHeuristic(t)
    plain = LMCutHeuristic(t, tie_breaking=False)
    hmax = HMaxHeuristic(t)
    for s in reachable_states(t, 8):
        star = optimal_cost(t, s)
        v, w, hm = lm(s), plain(s), hmax(s)
        assert hm <= v <= star
        assert hm <= w <= star
        # relaxed dead ends agree (and are real dead ends)
        assert (v == math.inf) == (w == math.inf) == (hm == math.inf)
        assert v < math.inf or star == math.inf
        assert v == math.inf or isinstance(v, int)


def test_unit_cost_flag() -> None:
    from delta.planning.heuristics._relaxed import RelaxedTask

    unit = task(3, (0,), (2,), (op("a", (0,), (1,)), op("b", (1,), (2,), cost=0)))
    costly = task(3, (0,), (2,), (op("a", (0,), (1,), cost=2), op("b", (1,), (2,))))
    assert RelaxedTask(unit).unit_cost
    assert not RelaxedTask(costly).unit_cost
    assert LMCutHeuristic(unit)(unit.initial) == 1 == optimal_cost(unit, unit.initial)
    assert LMCutHeuristic(costly)(costly.initial) == 3 == optimal_cost(costly, costly.initial)


def test_many_rounds_with_shared_preconditions() -> None:
    # Two goals behind a shared, expensive enabler plus cheap private steps: the cuts
    # reduce the private steps first, so the h^max updates run many rounds, re-deriving
    # supporters of operators with several preconditions.
    ops = (
        op("enable", (0,), (1,), cost=3),
        op("left", (1, 0), (2,), cost=1),
        op("right", (1, 0), (3,), cost=2),
        op("shortcut", (0,), (3,), cost=4),
        op("both", (2, 3), (4,), cost=1),
    )
    t = task(5, (0,), (4,), ops)
    star = optimal_cost(t, t.initial)
    assert star == 7
    assert HMaxHeuristic(t)(t.initial) <= LMCutHeuristic(t)(t.initial) <= star
    assert LMCutHeuristic(t)(t.initial) == 7


def test_lmcut_admissible_on_ipc_states(ipc_dir: Path) -> None:
    """Sampled reachable states of small IPC tasks: h^max <= LM-cut <= h* (brute force)."""
    from delta.pddl import parse_domain, parse_problem
    from delta.planning import ground

    for dom, prob in (
        ("blocks/domain.pddl", "blocks/probBLOCKS-4-0.pddl"),
        ("gripper/domain.pddl", "gripper/prob01.pddl"),
    ):
        domain = parse_domain(ipc_dir / dom)
        t = ground(domain, parse_problem(ipc_dir / prob, domain))
        lm = LMCutHeuristic(t)
        hmax = HMaxHeuristic(t)
        states = reachable_states(t, 60)
        assert len(states) == 60
        for s in states[::3]:
            assert hmax(s) <= lm(s) <= optimal_cost(t, s)


_CHECKED = [HealthCheck.too_slow]


@settings(max_examples=60, deadline=None, suppress_health_check=_CHECKED)
@given(st.booleans().flatmap(strips_tasks))
def test_every_round_matches_a_from_scratch_computation(
    t: GroundTask,
) -> None:
    for tb in (True, False):
        h = LMCutHeuristic(t, tie_breaking=tb, verify=True)
        plain = LMCutHeuristic(t, tie_breaking=tb)
        for s in reachable_states(t, 8):
            assert h(s) == plain(s)


@settings(max_examples=40, deadline=None, suppress_health_check=_CHECKED)
@given(random_tasks())
def test_every_round_is_checked_with_axioms_and_conditional_effects(
    t: GroundTask,
) -> None:
    h = LMCutHeuristic(t, verify=True)
    for s in reachable_states(t, 8):
        h(s)


def test_every_round_is_checked_on_ipc_states(ipc_dir: Path) -> None:
    from delta.pddl import parse_domain, parse_problem
    from delta.planning import ground

    for dom, prob in (
        ("blocks/domain.pddl", "blocks/probBLOCKS-5-0.pddl"),
        ("logistics00/domain.pddl", "logistics00/probLOGISTICS-4-0.pddl"),
        ("depot/domain.pddl", "depot/p01.pddl"),
        ("gripper/domain.pddl", "gripper/prob01.pddl"),
    ):
        domain = parse_domain(ipc_dir / dom)
        t = ground(domain, parse_problem(ipc_dir / prob, domain))
        h = LMCutHeuristic(t, verify=True)
        for s in reachable_states(t, 40):
            h(s)
        assert h.rounds_verified > 40


def test_round_verification_catches_a_wrong_cut() -> None:
    from delta.planning.heuristics._relaxed import RelaxedTask
    from delta.planning.heuristics.lmcut import _check_round

    t = task(3, (0,), (2,), (op("a", (0,), (1,)), op("b", (1,), (2,))))
    h = LMCutHeuristic(t, verify=True)
    assert h(t.initial) == 2 and h.rounds_verified == 2
    rt = RelaxedTask(t)
    with pytest.raises(AssertionError, match="h\\^max"):
        # nothing computed yet: every value is wrong
        n = rt.num_facts
        _check_round(
            rt,
            [0, rt.artificial_pre],
            rt.base_cost[:],
            [0] * n,
            [-1] * rt.num_ops,
            [[] for _ in range(n)],
            [0] * n,
            1,
            [],
        )


def test_long_chains_keep_the_round_marks_apart() -> None:
    # 300 rounds in one evaluation and several evaluations on one heuristic:
    # the zone marks of old rounds never count as marks of the current one;
    # every round is verified and values stay exact.
    n = 301
    ops = tuple(op(f"s{i}", (i,), (i + 1,)) for i in range(n - 1))
    t = task(n, (0,), (n - 1,), ops)
    h = LMCutHeuristic(t, verify=True)
    assert h(t.initial) == n - 1
    assert h(t.initial) == n - 1
    assert h.rounds_verified == 2 * (n - 1)
    assert h(mask_of((150,))) == n - 1 - 150


def test_relaxed_task_vectors_match_its_lists() -> None:
    """The flat native-int rows LM-cut reads are the list rows, in the same order."""
    from delta.planning.heuristics._relaxed import RelaxedTask

    ce = GroundConditionalEffect(cond=(1,), cond_neg=(), add=(3,), delete=())
    ops = (
        op("a", (0,), (1, 2), delete=(0,)),
        op("b", (1,), (3,), pre_neg=(2,)),
        GroundOperator("c", (), (0,), (), (2,), (), 2, (ce,)),
        op("d", (2, 3), (4,)),
    )
    rt = RelaxedTask(task(5, (0,), (4,), ops))
    assert rt.has_groups

    def rows(start: object, ids: object, n: int) -> list[list[int]]:
        s = list(start)  # type: ignore[call-overload]
        v = list(ids)  # type: ignore[call-overload]
        assert len(s) == n + 1 and s[0] == 0 and s[-1] == len(v)
        return [v[s[r] : s[r + 1]] for r in range(n)]

    n, m = rt.num_facts, rt.num_ops
    assert rows(rt.pre_start, rt.pre_ids, m) == [list(p) for p in rt.preconditions]
    assert rows(rt.eff_start, rt.eff_ids, m) == [list(e) for e in rt.effects]
    assert rows(rt.pre_of_start, rt.pre_of_ids, n) == [list(p) for p in rt.pre_of]
    assert rows(rt.ach_start, rt.ach_ids, n) == [list(a) for a in rt.achievers]
    assert rows(rt.grp_start, rt.grp_ids, m) == [list(g) for g in rt.group]
    assert list(rt.cost_vec) == rt.base_cost and list(rt.num_pre_vec) == rt.num_pre
    assert [bool(z) for z in rt.zero_achieved_vec] == rt.zero_achieved


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks())
def test_lmcut_scales_with_huge_costs(t: GroundTask) -> None:
    """Costs too large for the dense bucket array (sparse queue) give scaled values."""
    from dataclasses import replace

    k = 100_003
    big = replace(t, operators=tuple(replace(o, cost=o.cost * k) for o in t.operators))
    small_h = LMCutHeuristic(t)
    big_h = LMCutHeuristic(big, verify=True)
    # any relevant positive-cost operator puts the sum past the dense limit
    assert big_h._queue._dense == (sum(big_h._rt.base_cost) < (1 << 16))
    assert big_h._queue._dense == (sum(small_h._rt.base_cost) == 0)
    s = t.initial
    for _ in range(6):
        hs = small_h(s)
        assert big_h(s) == (hs if hs == math.inf else hs * k)
        app = [o for o in t.operators if o.applicable(s)]
        if not app:
            break
        s = t.successor(s, app[0])


def _reference_relaxation(t: GroundTask) -> dict[str, object]:
    """The delete relaxation built the plain way (sets and lists), for comparison.

    Follows the definition in ``delta.planning.heuristics._relaxed``: complements
    ``n + f`` for facts occurring negatively, one relaxed copy per conditional
    effect, operators visited in ``(action, args)`` order, precondition rows in
    the order of ``_precondition_keys`` (checked on its own below), the goal
    row in decreasing fact ids, axioms as zero-cost operators, the goal
    operator last, irrelevant operators dropped.
    """
    from delta.planning.heuristics._relaxed import _precondition_keys

    keys = _precondition_keys(t)
    n = t.num_facts
    negated = set(t.goal_neg)
    for o in t.operators:
        negated.update(o.pre_neg)
        for c in o.cond_effects:
            negated.update(c.cond_neg)
    for ax in t.axioms:
        negated.update(ax.body_neg)
    negated -= set(t.derived)
    top = 2 * n if negated else n

    def comp(fs: object) -> list[int]:
        return [n + f for f in fs if f in negated]  # type: ignore[attr-defined]

    def unique(xs: list[int]) -> list[int]:
        return list(dict.fromkeys(xs))

    rows: list[tuple[list[int], list[int], int, int, int]] = []  # pre, eff, cost, owner, group id

    def add(pre: list[int], eff: list[int], cost: int, own: int, group: int) -> bool:
        eff_u = [e for e in unique(eff) if e not in set(pre)]
        if eff_u:
            rows.append((sorted(pre, key=keys.__getitem__) or [top], eff_u, cost, own, group))
        return bool(eff_u)

    order = sorted(
        range(len(t.operators)), key=lambda i: (t.operators[i].action, t.operators[i].args)
    )
    for index in order:
        o = t.operators[index]
        pre = unique([*o.pre, *comp(o.pre_neg)])
        uncond = [*o.add, *comp(set(o.delete).difference(o.add))]
        conditional = []
        for c in o.cond_effects:
            c_adds = [*c.add, *comp(set(c.delete).difference(c.add))]
            if not c_adds:
                continue
            cond = [x for x in unique([*c.cond, *comp(c.cond_neg)]) if x not in pre]
            if cond:
                conditional.append((pre + cond, c_adds))
            else:
                uncond += c_adds
        add(pre, uncond, o.cost, index, index)
        for cpre, cadd in conditional:
            add(cpre, cadd, o.cost, index, index)
    for ax in t.axioms:
        add(unique([*ax.body, *comp(ax.body_neg)]), [ax.head], 0, -1, -1 - len(rows))
    rows.append(
        (
            sorted(unique([*t.goal, *comp(t.goal_neg)]), reverse=True) or [top],
            [top + 1],
            0,
            -1,
            -2 - len(rows),
        )
    )
    relevant_facts = {top + 1}
    relevant: set[int] = set()
    changed = True
    while changed:
        changed = False
        for r, (pre, eff, *_rest) in enumerate(rows):
            if r not in relevant and relevant_facts.intersection(eff):
                relevant.add(r)
                relevant_facts.update(pre)
                changed = True
    kept = [rows[r] for r in sorted(relevant)]
    members: dict[int, list[int]] = {}
    for i, row in enumerate(kept):
        members.setdefault(row[4], []).append(i)
    nf = top + 2
    return {
        "preconditions": [tuple(r[0]) for r in kept],
        "effects": [tuple(r[1]) for r in kept],
        "base_cost": [r[2] for r in kept],
        "owner": [r[3] for r in kept],
        "group": [tuple(members[r[4]]) for r in kept],
        "pre_of": [tuple(i for i, r in enumerate(kept) if f in r[0]) for f in range(nf)],
        "achievers": [tuple(i for i, r in enumerate(kept) if f in r[1]) for f in range(nf)],
        "zero_achieved": [any(r[2] == 0 and f in r[1] for r in kept) for f in range(nf)],
        "complement_mask": mask_of(negated),
    }


def _check_against_reference(t: GroundTask) -> None:
    from delta.planning.heuristics._relaxed import RelaxedTask

    rt = RelaxedTask(t)
    ref = _reference_relaxation(t)
    for name, expected in ref.items():
        assert getattr(rt, name) == expected, name
    assert rt.has_groups == any(len(g) > 1 for g in rt.group)
    assert rt.num_ops == len(rt.preconditions) and rt.goal_op == rt.num_ops - 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks(), st.randoms(use_true_random=False))
def test_relaxed_task_matches_the_plain_construction(t: GroundTask, rnd: object) -> None:
    """The fast construction (stamps, CSR transposes) gives the rows of the plain one,
    also when the operators are not in name order (shuffled and renamed)."""
    from dataclasses import replace

    _check_against_reference(t)
    ops = list(t.operators)
    rnd.shuffle(ops)  # type: ignore[attr-defined]
    shuffled = replace(
        t, operators=tuple(replace(o, action=f"a{len(ops) - i}") for i, o in enumerate(ops))
    )
    _check_against_reference(shuffled)


def test_relaxed_task_matches_the_plain_construction_on_ipc(ipc_dir: Path) -> None:
    """The same on one task of every IPC domain (negative preconditions, ADL, axioms)."""
    from delta.pddl.parser import parse_domain, parse_problem
    from delta.planning.grounding import ground

    manifest = json.loads((ipc_dir / "manifest.fd.json").read_text())
    seen: set[str] = set()
    for entry in manifest:
        dom = entry["domain"].split("/")[0]
        if dom in seen:
            continue
        seen.add(dom)
        d = parse_domain(ipc_dir / entry["domain"])
        t = ground(d, parse_problem(ipc_dir / entry["problem"], d))
        if len(t.operators) <= 3000:
            _check_against_reference(t)
    assert len(seen) >= 20


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks(), st.lists(st.integers(0, 2**8 - 1), min_size=1, max_size=6))
def test_necessary_facts_and_filed_operators(t: GroundTask, states: list[int]) -> None:
    """The search's backward relevance equals the plain fixpoint, and a successor
    generator restricted to those operators finds exactly the applicable ones among them."""
    from delta.planning.search import SuccessorGenerator, _mask_of_flags, _necessary

    ops = t.operators
    needed: set[int] = set(t.goal) | set(t.goal_neg)
    chosen: set[int] = set()
    changed = True
    while changed:
        changed = False
        for ax in t.axioms:
            if ax.head in needed and not needed.issuperset((*ax.body, *ax.body_neg)):
                needed.update((*ax.body, *ax.body_neg))
                changed = True
        for i, o in enumerate(ops):
            touched = {*o.add, *o.delete}
            for c in o.cond_effects:
                touched.update((*c.add, *c.delete))
            if i not in chosen and needed & touched:
                chosen.add(i)
                needed.update((*o.pre, *o.pre_neg))
                for c in o.cond_effects:
                    needed.update((*c.cond, *c.cond_neg))
                changed = True
    mask, useful = _necessary(t)
    assert mask == mask_of(needed)
    assert useful == sorted(chosen)
    gen = SuccessorGenerator(ops, useful)
    for s in states:
        assert sorted(gen.applicable(s)) == [i for i in useful if ops[i].applicable(s)]
    flags = [int(f in needed) for f in range(t.num_facts + 70)]
    assert _mask_of_flags(flags) == mask_of(needed)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks(), st.lists(st.integers(0, 2**8 - 1), min_size=1, max_size=6))
def test_search_transition_is_the_task_successor(t: GroundTask, states: list[int]) -> None:
    """The searches' compiled transition (conditional effects, axioms) is ``successor``."""
    from delta.planning.search import _flat

    _app, _costs, keeps, adds, init, _rel, transition, _close = _flat(t, True)
    assert init == t.close(t.initial)
    for s in states:
        s = t.close(s)
        for i, o in enumerate(t.operators):
            expected = t.successor(s, o)
            if transition is None:
                assert not t.axioms and not o.cond_effects
                assert (s & keeps[i]) | adds[i] == expected
            else:
                assert transition(s, i) == expected


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks())
def test_precondition_order_follows_the_causal_graph(t: GroundTask) -> None:
    """Row order keys: predicates by strongly connected component of the causal
    graph, in topological order (sources first), then fact id; complements right
    after their fact."""
    _check_causal_order(t)


def test_precondition_order_with_many_predicates() -> None:
    """More predicates than a native int has bits (the predicate sets are Python
    ints): a chain of 150 one-fact predicates, with cycles every 10 links, against
    networkx's components."""
    n = 150
    ops = [op(f"step{i}", (i,), (i + 1,), (i,)) for i in range(n - 1)]
    ops += [op(f"back{i}", (i + 9,), (i,)) for i in range(0, n - 9, 10)]
    t = task(n, (0,), (n - 1,), tuple(ops))
    assert len({a.predicate for a in t.facts}) == n
    _check_causal_order(t)


def _check_causal_order(t: GroundTask) -> None:
    import networkx as nx

    from delta.planning.heuristics._relaxed import _precondition_keys

    keys = _precondition_keys(t)
    n = t.num_facts
    assert len(keys) == 2 * n and len(set(keys)) == 2 * n
    assert all(keys[n + f] == keys[f] + 1 for f in range(n))
    pred = [a.predicate for a in t.facts]
    g = nx.DiGraph()
    g.add_nodes_from(pred)
    first: dict[str, GroundOperator] = {}
    for o in t.operators:
        first.setdefault(o.action, o)
    for o in first.values():
        reads = {pred[f] for f in (*o.pre, *o.pre_neg)}
        writes = {pred[f] for f in (*o.add, *o.delete)}
        for c in o.cond_effects:
            reads |= {pred[f] for f in (*c.cond, *c.cond_neg)}
            writes |= {pred[f] for f in (*c.add, *c.delete)}
        g.add_edges_from((a, b) for a in reads | writes for b in writes if a != b)
    scc = {p: i for i, comp in enumerate(nx.strongly_connected_components(g)) for p in comp}
    # facts of one component are contiguous and in id order ...
    for f in range(n):
        for h in range(n):
            if scc[pred[f]] == scc[pred[h]]:
                assert (keys[f] < keys[h]) == (f < h)
    # ... and components come in topological order
    for a, b in g.edges:
        if scc[a] != scc[b]:
            fa = [f for f in range(n) if pred[f] == a]
            fb = [f for f in range(n) if pred[f] == b]
            assert max(keys[f] for f in fa) < min(keys[f] for f in fb)


@settings(max_examples=300, deadline=None)
@given(
    st.booleans(),
    st.lists(
        st.one_of(
            st.tuples(st.just("push"), st.integers(0, 12), st.integers(0, 50)),
            st.tuples(st.just("step"), st.integers(0, 4), st.integers(0, 3)),
            st.tuples(st.just("clear"), st.just(0), st.just(0)),
        ),
        max_size=60,
    ),
)
def test_bucket_queue_pops_like_a_dict_of_stacks(
    dense: bool, ops: list[tuple[str, int, int]]
) -> None:
    """LM-cut's h^max queue (dense scan or sparse heap) against a dict of Python lists
    used as stacks, under the explorations' contract: ``next_key`` gives the smallest
    non-empty key, the caller takes from that bucket (pushing at or above its key)
    until it is empty, or stops and clears the queue."""
    from delta.planning.heuristics.lmcut import _BucketQueue

    q = _BucketQueue(20 if dense else 1 << 20)
    assert q._dense == dense
    ref: dict[int, list[int]] = {}
    current = 0  # pushes must not go below the key being processed
    for kind, a, b in ops:
        if kind == "push":
            key = min(current + a, 20)  # keys stay within the bound
            q.push(key, b)
            ref.setdefault(key, []).append(b)
        elif kind == "clear":
            q.clear()
            ref.clear()
            current = 0
        else:  # take up to ``a`` facts from the next bucket, pushing ``b`` into it
            live = [k for k, v in ref.items() if v]
            assert q.next_key() == bool(live)
            if not live:
                continue
            current = min(live)
            assert q.key == current
            for i in range(a):
                if i < b:
                    q.push(current, 100 + i)
                    ref[current].append(100 + i)
                assert q.pop(current) == (ref[current].pop() if ref[current] else -1)
            if ref[current]:  # stopped early: the explorations clear the queue then
                q.clear()
                ref.clear()
                current = 0
            else:
                assert q.pop(current) == -1
    drained = []
    expected = [(k, f) for k in sorted(ref) for f in reversed(ref[k])]
    while q.next_key():
        k = q.key
        while (f := q.pop(k)) >= 0:
            drained.append((k, f))
    assert drained == expected


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**700), st.integers(0, 700))
def test_state_facts_lists_the_set_bits(state: int, shift: int) -> None:
    from delta.planning.heuristics._relaxed import state_facts

    for s in (state, state >> shift, 1 << shift, (1 << shift) - 1):
        assert state_facts(s) == [i for i in range(s.bit_length()) if s >> i & 1]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 40), unique=True, max_size=20), st.randoms(use_true_random=False))
def test_rows_sort_by_their_keys(items: list[int], rng: object) -> None:
    from librt.vecs import vec
    from mypy_extensions import i64

    from delta.planning.heuristics._relaxed import _sort_by_key

    keys = list(range(41))
    rng.shuffle(keys)  # type: ignore[attr-defined]
    row = list(items)
    _sort_by_key(row, vec[i64](keys))
    assert row == sorted(items, key=keys.__getitem__)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tasks())
def test_astar_closes_axioms_when_a_state_is_popped(t: GroundTask) -> None:
    """With axioms, A* evaluates them when a state is popped, not when it is
    generated, and tells states apart on their non-derived facts: the search is
    the one that closes every generated state (forced here by an identity
    ``canonical``, which closes at generation)."""
    from delta.planning.search import astar

    h = LMCutHeuristic(t)
    popped = astar(t, h)
    generated = astar(t, h, canonical=lambda k: k)
    # every field (status, plan, counts, message) but the clock
    assert replace(popped, search_time=0.0) == replace(generated, search_time=0.0)
    if popped.solved:
        s = t.close(t.initial)
        for o in popped.operators or ():
            assert o.applicable(s)
            s = t.successor(s, o)
        assert t.is_goal(s)
