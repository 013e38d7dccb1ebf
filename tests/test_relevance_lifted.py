"""Relevance on the action schemas (no grounding) against the ground analysis, and its safety.

* On every built-in task x scene pair and the authors' scenes, the lifted
  analysis keeps exactly the items the ground one keeps.
* A property test on small random buildings: the pruned scene (items and
  rooms) keeps an optimal plan of the unpruned task (same optimal cost with
  the native planner, under an expansion limit).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from conftest import REFERENCE
from hypothesis import HealthCheck, Phase, event, given, seed, settings, target
from hypothesis import strategies as st

from delta.datasets import list_tasks, load, scenes_for
from delta.datasets import load_scene as load_scene_named
from delta.datasets.building import make_building
from delta.errors import DatasetError
from delta.pddl import parse_domain, parse_problem
from delta.pipeline import Pipeline
from delta.planning.grounding import ground
from delta.planning.planner import NativePlanner, PlanStatus
from delta.scene import SceneGraph, compile_problem, load_scene
from delta.stages import RelevancePruning, StageContext
from delta.stages.relevance import relevance, relevant_objects

BUILTIN = [(t, s) for t in list_tasks() for s in scenes_for(t)]


def _reference_pairs() -> list[tuple[str, str]]:
    pairs = []
    for path in sorted((REFERENCE / "scenes").glob("*.json")) if REFERENCE.exists() else []:
        for t in list_tasks():
            try:
                load(scene=path, task=t)
            except DatasetError:
                continue
            pairs.append((t, str(path)))
    return pairs


PAIRS = BUILTIN + _reference_pairs()


@pytest.mark.parametrize("pair", PAIRS, ids=[f"{t}-{Path(s).stem}" for t, s in PAIRS])
def test_lifted_relevance_keeps_what_the_ground_analysis_keeps(pair: tuple[str, str]) -> None:
    inst = load(scene=pair[1], task=pair[0])
    problem = inst.problem(prune=False)
    items = inst.scene.item_names()
    task = ground(inst.domain, problem)
    names = relevance(task, focus=items).objects(task)
    lifted = relevant_objects(inst.domain, problem, items)
    assert lifted.lifted
    assert set(lifted.objects) == {n for n in items if n in names}
    assert set(inst.relevant_items) <= set(lifted.objects)
    # far fewer lifted instances than ground operators: nothing was grounded
    assert lifted.operators < len(task.operators)


_DERIVED = """
(define (domain lamps) (:requirements :strips :typing :derived-predicates)
  (:types room item)
  (:predicates (at ?i - item ?r - room) (lit ?r - room) (lamp ?i - item) (on ?i - item))
  (:derived (lit ?r - room) (exists (?i - item) (and (lamp ?i) (at ?i ?r) (on ?i))))
  (:action switch :parameters (?i - item) :precondition (lamp ?i) :effect (on ?i)))
"""
_DERIVED_PROBLEM = """
(define (problem p) (:domain lamps)
  (:objects hall - room l1 l2 cup - item)
  (:init (lamp l1) (lamp l2) (at l1 hall) (at cup hall))
  (:goal (lit hall)))
"""


def test_derived_predicates_fall_back_to_the_ground_analysis() -> None:
    domain = parse_domain(_DERIVED)
    problem = parse_problem(_DERIVED_PROBLEM, domain)
    rel = relevant_objects(domain, problem, ["l1", "l2", "cup"])
    assert not rel.lifted
    task = ground(domain, problem)
    expected = relevance(task, focus=["l1", "l2", "cup"]).objects(task)
    assert set(rel.objects) == {"l1", "l2", "cup"} & expected
    assert "cup" not in rel.objects


# -- property: pruning never loses an optimal plan -------------------------------------

_PARTS = ("mainboard", "cpu", "ram")
_NODES = 20_000


@st.composite
def houses(draw: st.DrawFn) -> dict[str, Any]:
    """A small random house in the authors' format: rooms joined as a random connected
    graph, the pc parts and distractors spread over rooms, containers and surfaces."""
    n = draw(st.integers(2, 5))
    rooms = [f"r{i}" for i in range(n)]
    edges = {(draw(st.integers(0, i - 1)), i) for i in range(1, n)}
    for _ in range(draw(st.integers(0, 2))):
        a, b = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if a != b:
            edges.add((min(a, b), max(a, b)))
    data: dict[str, Any] = {
        r: {"items": {}, "neighbor": sorted({rooms[b] for a, b in edges if rooms[a] == r}
                                           | {rooms[a] for a, b in edges if rooms[b] == r})}
        for r in rooms
    }  # fmt: skip
    pickable = {"accessible": True, "affordance": ["pick", "drop"], "state": "free"}
    holders: list[tuple[str, str]] = []
    for name, aff, state, rel in (
        ("box", ["open", "close", "contain"], "closed", "in"),
        ("table", ["support"], "free", "on"),
    ):
        if draw(st.booleans()):
            r = rooms[draw(st.integers(0, n - 1))]
            data[r]["items"][name] = {"accessible": True, "affordance": aff, "state": state,
                                      "content": {}}  # fmt: skip
            holders.append((name, rel))
    things = [p for p in _PARTS if draw(st.booleans())] or ["mainboard"]
    # a second cpu or ram, of the same kind: an alternative in every copy of the house
    spares = [f"spare_{p}" for p in ("cpu", "ram") if p in things and draw(st.booleans())]
    books = [f"book_{k}" for k in range(draw(st.integers(0, 2)))]
    for name in [*things, *spares, *books]:
        attrs = dict(pickable)
        if name.startswith("spare_"):
            attrs["kind"] = name.removeprefix("spare_")
        spot = draw(st.integers(0, len(holders) + n - 1))
        if spot < len(holders):
            holder, rel = holders[spot]
            for r in rooms:
                if holder in data[r]["items"]:
                    data[r]["items"][holder]["content"][name] = {**attrs, "relation": rel}
        else:
            data[rooms[spot - len(holders)]]["items"][name] = attrs
    agent_room = rooms[draw(st.integers(0, n - 1))]
    goal_item = draw(st.sampled_from(things))
    goal_room = rooms[draw(st.integers(0, n - 1))]
    goal = f"(item_at {goal_item} {goal_room})"
    if {"mainboard", "cpu"} <= set(things) and draw(st.booleans()):
        goal = f"(and (board_has_cpu mainboard) (item_at mainboard {goal_room}))"
    return {
        "scene": {"name": "random", "rooms": data,
                  "agent": {"name": "robot", "position": agent_room, "state": "hand-free"}},
        "goal": goal,
        "goal_room": goal_room,
        "copies": draw(st.integers(1, 3)),
    }  # fmt: skip


def _optimum(inst: Any, scene: SceneGraph, goal: str) -> tuple[PlanStatus, float | None]:
    problem = compile_problem(scene, inst.domain, goal, inst.mapping)
    res = NativePlanner(node_limit=_NODES).solve(inst.domain, problem)
    return res.status, (float(res.cost) if res.cost is not None else None)


def _check_pruning(case: dict[str, Any]) -> str:
    """Prune a random building and compare optima; what was compared (for ``event``)."""
    pc = load(scene="cloverdale", task="pc")
    building = make_building(load_scene(case["scene"]), case["copies"])
    task = SimpleNamespace(goal=case["goal"], mapping=pc.mapping)
    pruned = (
        RelevancePruning()
        .run(StageContext(stage="scene_graph_pruning"), scene=building, domain=pc.domain, task=task)
        .pruned_scene
    )
    # the pruned scene keeps the agent's room and the goal's, and reaches every kept item
    kept = set(pruned.room_names())
    agent = building.agent
    assert agent is not None and agent.position in kept
    assert case["goal_room"] in kept, f"the goal's room {case['goal_room']} was pruned"
    reachable = pruned.distances(agent.position)
    for name in pruned.item_names():
        assert pruned.locate(name).room in reachable, f"{name} cannot be reached"
    full_status, full_cost = _optimum(pc, building, case["goal"])
    if full_status is not PlanStatus.SOLVED_OPTIMALLY:
        return f"unpruned: {full_status.value}"
    status, cost = _optimum(pc, pruned, case["goal"])
    assert status is not PlanStatus.UNSOLVABLE, "pruning made a solvable task unsolvable"
    if status is not PlanStatus.SOLVED_OPTIMALLY:
        return f"pruned: {status.value}"
    assert cost == full_cost, f"pruned optimum {cost}, unpruned {full_cost}"
    return "compared"


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(houses())
def test_pruning_keeps_an_optimal_plan(case: dict[str, Any]) -> None:
    what = _check_pruning(case)
    event(what)  # the statistics (pytest --hypothesis-show-statistics) show vacuous runs
    target(1.0 if what == "compared" else 0.0, label="optima compared")


@pytest.mark.parametrize("fixed_seed", [1, 2, 3])
def test_the_property_compares_optima_on_fixed_seeds(fixed_seed: int) -> None:
    """The property test is not vacuous: on fixed seeds most examples compare two optima."""
    seen: list[str] = []

    @seed(fixed_seed)
    @settings(
        max_examples=10,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(houses())
    def run(case: dict[str, Any]) -> None:
        seen.append(_check_pruning(case))

    run()
    assert len(seen) >= 10
    assert seen.count("compared") >= len(seen) // 2, seen


def test_pruning_drops_the_copies_of_a_house_for_the_pc_task() -> None:
    inst = load(scene=make_building(load_scene_named("cloverdale"), 3), task="pc")
    result = Pipeline(Pipeline.offline().stages[:2]).run(task=inst)
    pruned = result["pruned_scene"]
    assert not any("_c" in r for r in pruned.room_names())
    assert not any("_c" in n for n in pruned.item_names())
