"""The grounding caches (schemas, rules, join plans, operators) never change a result."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from strategies import domain_problem_pairs

import delta.planning._datalog as datalog
import delta.planning.grounding as grounding
import delta.planning.normalize as normalize_mod
from delta.pddl.model import And, Atom, Domain, Not, Or, Problem
from delta.pddl.parser import parse_domain, parse_problem
from delta.planning.grounding import clear_cache, ground
from delta.planning.normalize import PASSES, _effect_predicates, normalize
from delta.planning.task import GroundTask

FEATURES = frozenset(
    {"not", "notc", "or", "imply", "exists", "forall", "=", "either", "when", "forall_effect"}
    | {"costs", "constants", "derived"}
)

DOMAIN = """
(define (domain rooms)
  (:requirements :strips :typing :negative-preconditions)
  (:types robot room item)
  (:constants hall - room)
  (:predicates (at ?r - robot ?l - room) (item-at ?i - item ?l - room)
               (holding ?r - robot ?i - item) (free ?r - robot) (door ?a - room ?b - room))
  (:action go :parameters (?r - robot ?a - room ?b - room)
    :precondition (and (at ?r ?a) (door ?a ?b))
    :effect (and (not (at ?r ?a)) (at ?r ?b)))
  (:action pick :parameters (?r - robot ?i - item ?l - room)
    :precondition (and (at ?r ?l) (item-at ?i ?l) (free ?r))
    :effect (and (holding ?r ?i) (not (item-at ?i ?l)) (not (free ?r))))
  (:action drop :parameters (?r - robot ?i - item ?l - room)
    :precondition (and (at ?r ?l) (holding ?r ?i))
    :effect (and (item-at ?i ?l) (free ?r) (not (holding ?r ?i))))
  (:action rest :parameters (?r - robot)
    :precondition (and (at ?r hall) (door hall hall) (not (free ?r)))
    :effect (free ?r)))
"""

PROBLEM = """
(define (problem p) (:domain rooms)
  (:objects bot - robot a b c - room cup box - item)
  (:init (at bot {start}) (free bot) (item-at cup a) (item-at box c)
         (door a b) (door b a) (door b c) (door c b) (door a hall) (door hall a))
  (:goal {goal}))
"""


def signature(task: GroundTask) -> tuple[object, ...]:
    """Everything observable of a ground task (operator masks included)."""
    ops = tuple(
        (
            o.action,
            o.args,
            o.pre,
            o.pre_neg,
            o.add,
            o.delete,
            o.cost,
            o.cond_effects,
            o.pre_mask,
            o.pre_neg_mask,
            o.add_mask,
            o.del_mask,
        )
        for o in task.operators
    )
    stats = task.stats
    assert stats is not None
    return (
        task.name,
        task.facts,
        task.initial,
        task.goal,
        task.goal_neg,
        ops,
        task.axioms,
        task.derived,
        task.has_action_costs,
        (stats.facts, stats.operators, stats.axioms, stats.relaxed_reachable_actions),
    )


def outcome(domain: Domain, problem: Problem) -> object:
    try:
        return signature(ground(domain, problem))
    except Exception as exc:  # the same error with and without caches
        return (type(exc).__name__, str(exc))


def cold(domain: Domain, problem: Problem) -> object:
    clear_cache()
    got = outcome(domain, problem)
    clear_cache()
    return got


def chain() -> list[Problem]:
    d = parse_domain(DOMAIN)
    texts = [
        PROBLEM.format(start="a", goal="(holding bot cup)"),
        PROBLEM.format(start="b", goal="(item-at cup c)"),  # same reachable facts
        PROBLEM.format(start="c", goal="(and (item-at box a) (not (holding bot cup)))"),
        PROBLEM.format(start="a", goal="(or (item-at cup b) (item-at box b))"),  # __goal
    ]
    problems = [parse_problem(t, d) for t in texts]
    # Fewer reachable facts (nothing can be picked), same objects and static facts.
    stuck = replace(problems[1], init=tuple(a for a in problems[1].init if a.predicate != "free"))
    return [problems[0], problems[1], stuck, *problems[2:]]


def test_chain_of_sub_problems_grounds_as_without_caches() -> None:
    d = parse_domain(DOMAIN)
    problems = chain()
    expected = [cold(d, p) for p in problems]
    clear_cache()
    for _ in range(2):
        # A fresh parse of the domain: equal, not identical.
        warm = [outcome(parse_domain(DOMAIN), p) for p in problems]
        assert warm == expected
    assert normalize_mod._schema_cache  # the chain did use the caches
    assert grounding._rules_cache and datalog._plan_cache and grounding._ops_cache


def test_cached_normalize_equals_running_every_pass() -> None:
    d = parse_domain(DOMAIN)
    for order in (chain(), chain()[::-1]):  # reversed: a __goal problem comes first
        clear_cache()
        for p in order * 2:
            assert normalize(d, p) == normalize(d, p, passes=list(PASSES))


def test_changed_static_facts_or_objects_miss_the_schema_cache() -> None:
    d = parse_domain(DOMAIN)
    p = chain()[0]
    clear_cache()
    ground(d, p)
    fewer_doors = replace(p, init=tuple(a for a in p.init if a != Atom("door", ("b", "c"))))
    assert outcome(d, fewer_doors) == cold(d, fewer_doors)
    ground(d, p)
    # A ground static atom of a schema now holds: the schema `rest` is kept.
    loop = replace(p, init=(*p.init, Atom("door", ("hall", "hall"))))
    assert outcome(d, loop) == cold(d, loop)
    assert "rest" in {o.action for o in ground(d, loop).operators}
    ground(d, p)
    more_objects = replace(p, objects=(*p.objects, replace(p.objects[0], name="bot2")))
    assert outcome(d, more_objects) == cold(d, more_objects)
    assert len(normalize_mod._schema_cache) == 0  # cold() cleared it last


def test_caches_are_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(normalize_mod, "CACHE_SIZE", 2)
    monkeypatch.setattr(grounding, "RULES_CACHE_SIZE", 2)
    monkeypatch.setattr(grounding, "OPS_CACHE_SIZE", 3)
    monkeypatch.setattr(grounding, "PLAN_CACHE_SIZE", 5)
    d = parse_domain(DOMAIN)
    base = chain()[0]
    problems = []
    for k in range(6):
        rooms = tuple(replace(base.objects[1], name=f"extra{i}") for i in range(k))
        problems.append(replace(base, objects=(*base.objects, *rooms)))
    expected = [cold(d, p) for p in problems]
    for p, want in zip(problems, expected):
        assert outcome(d, p) == want
        assert outcome(d, p) == want
        assert len(normalize_mod._schema_cache) <= 2
        assert len(grounding._rules_cache) <= 2
        assert len(grounding._ops_cache) <= 3
        assert len(datalog._plan_cache) <= 5
    assert len(normalize_mod._schema_cache) == 2  # full, the oldest entries evicted
    clear_cache()
    assert not (
        normalize_mod._schema_cache
        or grounding._rules_cache
        or grounding._ops_cache
        or datalog._plan_cache
    )


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(domain_problem_pairs(features=FEATURES))
def test_property_warm_caches_give_the_cold_result(pair: tuple[Domain, Problem]) -> None:
    domain, problem = pair
    reference = cold(domain, problem)
    fluent = {p for a in domain.actions for p in _effect_predicates(a.effect)}
    dropped = [a for a in problem.init if a.predicate in fluent][::2]
    fewer = replace(problem, init=tuple(a for a in problem.init if a not in dropped))
    reference_fewer = cold(domain, fewer)
    goal = problem.goal
    other_goal = replace(problem, goal=Not(goal) if isinstance(goal, Atom) else Or((goal, And(()))))
    reference_other = cold(domain, other_goal)
    # Warm: the same problem twice, then variants over the same domain and objects.
    assert outcome(domain, problem) == reference
    assert outcome(domain, problem) == reference
    assert outcome(domain, fewer) == reference_fewer
    assert outcome(domain, other_goal) == reference_other
    assert outcome(domain, problem) == reference


def test_ipc_chain_with_shared_domain(ipc_dir: Path) -> None:
    for name in ("logistics00", "miconic-fulladl", "depot"):
        folder = ipc_dir / name
        problems = sorted(p for p in folder.glob("*.pddl") if p.name != "domain.pddl")[:3]
        d = parse_domain(folder / "domain.pddl")
        parsed = [parse_problem(p, d) for p in problems]
        expected = [cold(d, p) for p in parsed]
        assert [outcome(d, p) for p in parsed] == expected
        assert [outcome(d, p) for p in parsed] == expected


def test_threads_share_the_caches_safely(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(normalize_mod, "CACHE_SIZE", 1)  # constant eviction
    monkeypatch.setattr(grounding, "RULES_CACHE_SIZE", 1)
    monkeypatch.setattr(grounding, "OPS_CACHE_SIZE", 2)
    monkeypatch.setattr(grounding, "PLAN_CACHE_SIZE", 3)
    d = parse_domain(DOMAIN)
    base = chain()
    extra = replace(base[0], objects=(*base[0].objects, replace(base[0].objects[1], name="x")))
    problems = [*base, extra]
    expected = [cold(d, p) for p in problems]
    jobs = list(range(len(problems))) * 6
    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(lambda i: outcome(d, problems[i]), jobs))
    assert got == [expected[i] for i in jobs]


def test_unhashable_hand_built_domain_is_grounded_without_the_cache() -> None:
    d = parse_domain(DOMAIN)
    p = chain()[0]
    listy = replace(d, actions=list(d.actions))  # type: ignore[arg-type]
    clear_cache()
    assert outcome(listy, p) == cold(d, p)
