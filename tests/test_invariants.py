"""Mutex groups from lifted invariants and the operators grounding drops with them."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delta.pddl.model import Domain, Problem
from delta.pddl.parser import parse_domain, parse_problem
from delta.planning import grounding
from delta.planning._invariants import (
    Invariant,
    balanced_invariants,
    inapplicable_operators,
    mutex_groups,
    relaxed_reachable,
)
from delta.planning.grounding import clear_cache, ground
from delta.planning.normalize import normalize
from delta.planning.planner import NativePlanner, PlanStatus
from delta.planning.task import GroundTask

BLOCKS = """
(define (domain four-op-blocks)
  (:requirements :strips)
  (:predicates (on ?x ?y) (ontable ?x) (clear ?x) (handempty) (holding ?x))
  (:action pick-up :parameters (?x)
    :precondition (and (clear ?x) (ontable ?x) (handempty))
    :effect (and (not (ontable ?x)) (not (clear ?x)) (not (handempty)) (holding ?x)))
  (:action put-down :parameters (?x)
    :precondition (holding ?x)
    :effect (and (not (holding ?x)) (clear ?x) (handempty) (ontable ?x)))
  (:action stack :parameters (?x ?y)
    :precondition (and (holding ?x) (clear ?y))
    :effect (and (not (holding ?x)) (not (clear ?y)) (clear ?x) (handempty) (on ?x ?y)))
  (:action unstack :parameters (?x ?y)
    :precondition (and (on ?x ?y) (clear ?x) (handempty))
    :effect (and (holding ?x) (clear ?y) (not (clear ?x)) (not (handempty)) (not (on ?x ?y)))))
"""

BLOCKS_PROBLEM = """
(define (problem three) (:domain four-op-blocks)
  (:objects a b c)
  (:init (clear a) (on a b) (on b c) (ontable c) (handempty))
  (:goal (and (on c b) (on b a))))
"""

# One token moves between places; ``needs-two`` wants two tokens at once, which
# ``move`` alone never allows, so every ``needs-two`` operator is dropped.
TOKENS = """
(define (domain tokens)
  (:requirements :strips :equality :conditional-effects)
  (:predicates (at ?x) (marked ?x) (done))
  (:action move :parameters (?x ?y)
    :precondition (at ?x)
    :effect (and (not (at ?x)) (at ?y)))
  (:action needs-two :parameters (?x ?y)
    :precondition (and (at ?x) (at ?y) (not (= ?x ?y)))
    :effect (done))
  %s)
"""

TOKENS_PROBLEM = """
(define (problem p) (:domain tokens)
  (:objects a b c)
  (:init %s)
  (:goal (done)))
"""

# Each of these actions can put a second token down, so with it the invariant
# "at most one (at _)" does not hold and nothing may be dropped.
BREAKERS = {
    "spawn": "(:action spawn :parameters (?x ?y) :precondition (at ?x) :effect (at ?y))",
    "split": "(:action split :parameters (?x ?y ?z) :precondition (at ?x)"
    " :effect (and (not (at ?x)) (at ?y) (at ?z)))",
    "re-add": "(:action re-add :parameters (?x ?y) :precondition (at ?x)"
    " :effect (and (not (at ?x)) (at ?x) (at ?y)))",
    "conditional": "(:action maybe :parameters (?x ?y) :precondition (at ?x)"
    " :effect (when (marked ?x) (at ?y)))",
    "quantified": "(:action everywhere :parameters (?x) :precondition (at ?x)"
    " :effect (forall (?y) (at ?y)))",
}


def _task(domain_text: str, problem_text: str) -> tuple[GroundTask, Domain, Problem]:
    d = parse_domain(domain_text)
    p = parse_problem(problem_text, d)
    return ground(d, p), d, p


def _names(task: GroundTask) -> set[str]:
    return {op.name for op in task.operators}


def _unpruned(monkeypatch: pytest.MonkeyPatch, d: Domain, p: Problem) -> GroundTask:
    with monkeypatch.context() as m:
        m.setattr(grounding, "_without_mutex_preconditions", lambda norm, f, ops, ax, i: ops)
        clear_cache()
        task = ground(d, p)
    clear_cache()
    return task


def _reachable(task: GroundTask, limit: int = 50_000) -> list[int]:
    start = task.close(task.initial)
    seen = {start}
    queue = deque([start])
    while queue and len(seen) < limit:
        s = queue.popleft()
        for op in task.applicable_operators(s):
            t = task.successor(s, op)
            if t not in seen:
                seen.add(t)
                queue.append(t)
    return list(seen)


def _group_ids(task: GroundTask, groups: list[Invariant]) -> list[list[int]]:
    """For each group instance, the ids of its facts (only instances with 2+ facts)."""
    members: dict[tuple[int, tuple[str, ...]], list[int]] = {}
    for i, atom in enumerate(task.facts):
        for g, inv in enumerate(groups):
            for pred, pos in inv:
                if atom.predicate == pred:
                    members.setdefault((g, tuple(atom.args[j] for j in pos)), []).append(i)
    return [ids for ids in members.values() if len(ids) > 1]


def _check_sound(monkeypatch: pytest.MonkeyPatch, d: Domain, p: Problem) -> tuple[int, int]:
    """Every dropped operator is inapplicable and every group holds at most one
    fact in every reachable state (breadth-first over the full task).
    Returns (operators dropped, group instances checked)."""
    pruned_task = ground(d, p)
    full = _unpruned(monkeypatch, d, p)
    kept = _names(pruned_task)
    dropped = [op for op in full.operators if op.name not in kept]
    assert pruned_task.stats is not None
    assert pruned_task.stats.mutex_pruned_operators == len(dropped)
    norm = normalize(d, p)
    groups = mutex_groups(balanced_invariants(norm), norm.init)
    instances = _group_ids(full, groups)
    for s in _reachable(full):
        for op in dropped:
            assert not op.applicable(s), f"{op.name} was dropped but applies in a reachable state"
        for ids in instances:
            assert sum(s >> i & 1 for i in ids) <= 1, [str(full.facts[i]) for i in ids]
    return len(dropped), len(instances)


def test_blocks_invariants_are_found_and_self_stacking_is_dropped(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    d = parse_domain(BLOCKS)
    p = parse_problem(BLOCKS_PROBLEM, d)
    invs = set(balanced_invariants(normalize(d, p)))
    # a block is clear, held or under one block; it is on the table, held or on one block
    assert (("clear", (0,)), ("holding", (0,)), ("on", (1,))) in invs
    assert (("holding", (0,)), ("on", (0,)), ("ontable", (0,))) in invs
    assert (("handempty", ()), ("holding", ())) in invs
    task = ground(d, p)
    full = _unpruned(monkeypatch, d, p)
    dropped = _names(full) - _names(task)
    # stacking a block on itself has mutex preconditions; unstacking it from
    # itself needs (on x x), which then nothing adds
    assert dropped == {f"({a} {x} {x})" for a in ("stack", "unstack") for x in "abc"}
    assert _check_sound(monkeypatch, d, p)[0] == 6
    a = NativePlanner().solve(d, p)
    assert a.status is PlanStatus.SOLVED_OPTIMALLY and a.cost == 6


def test_operators_needing_two_tokens_are_dropped_and_the_goal_is_unreachable() -> None:
    task, d, p = _task(TOKENS % "", TOKENS_PROBLEM % "(at a)")
    assert not any(op.action == "needs-two" for op in task.operators)
    assert task.stats is not None and task.stats.mutex_pruned_operators == 6
    assert NativePlanner().solve(d, p).status is PlanStatus.UNSOLVABLE


@pytest.mark.parametrize("name", sorted(BREAKERS))
def test_an_action_that_can_add_a_second_token_keeps_every_operator(name: str) -> None:
    init = "(at a) (marked a)"
    task, d, p = _task(TOKENS % BREAKERS[name], TOKENS_PROBLEM % init)
    assert task.stats is not None and task.stats.mutex_pruned_operators == 0
    assert any(op.action == "needs-two" for op in task.operators)
    res = NativePlanner().solve(d, p)
    assert res.status is PlanStatus.SOLVED_OPTIMALLY and res.plan is not None


def test_an_initial_state_with_two_tokens_keeps_every_operator() -> None:
    task, d, p = _task(TOKENS % "", TOKENS_PROBLEM % "(at a) (at b)")
    assert task.stats is not None and task.stats.mutex_pruned_operators == 0
    res = NativePlanner().solve(d, p)
    assert res.status is PlanStatus.SOLVED_OPTIMALLY and res.cost == 1


def test_inequality_lets_two_adds_share_a_group_only_where_the_action_cannot_apply() -> None:
    # put ?x on ?y: both become "covered"; unless ?x = ?y the adds are two
    # different atoms of the group {covered(_)}, so that invariant is refused,
    # while {top(X), covered(X)} is balanced.
    dom = """
    (define (domain cover) (:requirements :strips :equality)
      (:predicates (top ?x) (covered ?x) (done))
      (:action cover :parameters (?x ?y) :precondition (and (top ?x) (top ?y) (not (= ?x ?y)))
        :effect (and (not (top ?x)) (not (top ?y)) (covered ?x) (covered ?y)))
      (:action finish :parameters (?x) :precondition (and (top ?x) (covered ?x)) :effect (done)))
    """
    d = parse_domain(dom)
    p = parse_problem(
        "(define (problem q) (:domain cover) (:objects a b) (:init (top a) (top b)) (:goal (done)))",
        d,
    )
    invs = set(balanced_invariants(normalize(d, p)))
    assert (("covered", ()),) not in invs
    assert (("covered", (0,)), ("top", (0,))) in invs
    task = ground(d, p)
    assert not any(op.action == "finish" for op in task.operators)


# A random "token" domain: movers that keep one token per kind, mixed with
# actions that may break that, and consumers that need two tokens at once.
_KINDS = [
    "(:action m{i} :parameters (?x ?y) :precondition (at ?x) :effect (and (not (at ?x)) (at ?y)))",
    "(:action h{i} :parameters (?x ?y) :precondition (and (at ?x) (free ?y))"
    " :effect (and (not (at ?x)) (not (free ?y)) (at ?y) (free ?x)))",
    "(:action g{i} :parameters (?x) :precondition (free ?x) :effect (and (not (free ?x)) (at ?x)))",
    "(:action s{i} :parameters (?x ?y) :precondition (at ?x) :effect (and (at ?y)))",
    "(:action r{i} :parameters (?x ?y) :precondition (at ?x)"
    " :effect (and (not (at ?x)) (at ?x) (at ?y)))",
    "(:action c{i} :parameters (?x ?y) :precondition (and (at ?x) (at ?y))"
    " :effect (and (done) (not (at ?x))))",
    "(:action w{i} :parameters (?x ?y) :precondition (and (at ?x) (not (= ?x ?y)))"
    " :effect (when (free ?y) (and (at ?y) (not (free ?y)))))",
    "(:action t{i} :parameters (?x ?y ?z) :precondition (and (at ?x) (free ?y) (free ?z))"
    " :effect (and (not (at ?x)) (at ?y) (at ?z) (not (free ?y)) (not (free ?z))))",
]


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    # movers (kinds 0-2) twice as likely as the actions that may break an invariant
    kinds=st.lists(st.sampled_from([0, 0, 1, 1, 2, 2, 3, 4, 6, 7]), min_size=1, max_size=3),
    init=st.tuples(
        st.sampled_from(["(at a)", "(at b)", "(at c)"]),
        st.lists(st.sampled_from(["(at b)", "(free a)", "(free b)", "(free c)"]), max_size=2),
    ).map(lambda t: [t[0], *t[1]]),
)
def test_property_dropped_operators_never_apply_and_groups_hold(
    kinds: list[int], init: list[str]
) -> None:
    # always a consumer of two tokens, so that there is something to drop
    actions = "\n".join(_KINDS[k].format(i=i) for i, k in enumerate([5, *kinds]))
    dom = f"""(define (domain rnd) (:requirements :strips :equality :conditional-effects)
      (:predicates (at ?x) (free ?x) (done)) {actions})"""
    prob = f"(define (problem q) (:domain rnd) (:objects a b c) (:init {' '.join(init)}) (:goal (done)))"
    d = parse_domain(dom)
    p = parse_problem(prob, d)
    with pytest.MonkeyPatch.context() as mp:
        _check_sound(mp, d, p)


def _shared(ipc_dir: Path, domain: str, problem: str) -> tuple[Domain, Problem]:
    folder = ipc_dir / domain
    dom = folder / "domain.pddl"
    if not dom.is_file():  # one domain file per problem (psr-small)
        dom = folder / f"{problem.split('-')[0]}-domain.pddl"
    if not (folder / problem).is_file() or not dom.is_file():
        pytest.skip(f"shared task not available: {domain}/{problem}")
    d = parse_domain(dom)
    return d, parse_problem(folder / problem, d)


@pytest.mark.parametrize(
    ("domain", "problem"),
    [("blocks", "probBLOCKS-4-0.pddl"), ("depot", "p01.pddl"), ("gripper", "prob01.pddl")],
)
def test_shared_tasks_drop_only_operators_that_never_apply(
    ipc_dir: Path, monkeypatch: pytest.MonkeyPatch, domain: str, problem: str
) -> None:
    d, p = _shared(ipc_dir, domain, problem)
    dropped, instances = _check_sound(monkeypatch, d, p)
    assert instances > 0
    if domain != "gripper":  # gripper has no operator with mutex preconditions
        assert dropped > 0


def test_depot_loses_the_operators_fast_downwards_translator_drops(ipc_dir: Path) -> None:
    # Fast Downward's translator keeps 336 of depot p03's operators: it drops
    # dropping a crate onto itself (its preconditions are mutex) and then
    # lifting a crate off itself (no longer reachable).
    d, p = _shared(ipc_dir, "depot", "p03.pddl")
    task = ground(d, p)
    assert len(task.operators) == 336
    assert not any(
        op.action in ("drop", "lift") and op.args[1] == op.args[2] for op in task.operators
    )


@pytest.mark.parametrize(
    ("domain", "problem"),
    [
        ("blocks", "probBLOCKS-5-0.pddl"),
        ("logistics00", "probLOGISTICS-4-0.pddl"),
        ("psr-small", "p01-s2-n1-l2-f50.pddl"),
        ("miconic-fulladl", "f1-0.pddl"),
    ],
)
def test_relaxed_reachable_agrees_with_grounding(
    ipc_dir: Path, monkeypatch: pytest.MonkeyPatch, domain: str, problem: str
) -> None:
    d, p = _shared(ipc_dir, domain, problem)
    full = _unpruned(monkeypatch, d, p)
    reach = relaxed_reachable(full.num_facts, _ids(full.initial), full.operators, full.axioms)
    assert all(reach)


def _ids(mask: int) -> list[int]:
    return [i for i in range(mask.bit_length()) if mask >> i & 1]


def test_inapplicable_operators_needs_two_facts_of_one_group() -> None:
    from delta.pddl.model import Atom

    facts = [Atom("at", ("a",)), Atom("at", ("b",)), Atom("free", ("a",))]
    groups = [(("at", ()),)]
    assert inapplicable_operators(groups, facts, [(0, 1), (0, 2), (1,), (0, 0)]) == [0]
    assert inapplicable_operators([], facts, [(0, 1)]) == []
