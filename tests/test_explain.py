"""Why unsolvable: one test per kind of cause, the bounds, the planning stage and ``delta run``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delta.cli import main
from delta.datasets import DATA_DIR
from delta.errors import StageError
from delta.pddl.model import Domain, Problem
from delta.pddl.parser import parse_domain, parse_problem
from delta.pipeline import Pipeline
from delta.planning import (
    CauseKind,
    NativePlanner,
    PlanStatus,
    UnsolvableExplanation,
    explain_unsolvable,
)
from delta.planning.explain import MAX_CAUSES, MAX_FACTS
from delta.planning.grounding import ground
from delta.stages import AutoregressivePlanning, NoDecomposition

# A robot carries items between rooms; nothing ever frees its hand.
HANDS = """(define (domain hands)
  (:requirements :strips :typing)
  (:types agent item room)
  (:predicates (at ?a - agent ?r - room) (item_at ?i - item ?r - room) (hand-free ?a - agent)
               (holding ?a - agent ?i - item) (neighbor ?x ?y - room))
  (:action goto :parameters (?a - agent ?x ?y - room)
    :precondition (and (at ?a ?x) (neighbor ?x ?y))
    :effect (and (at ?a ?y) (not (at ?a ?x))))
  (:action pick :parameters (?a - agent ?i - item ?r - room)
    :precondition (and (at ?a ?r) (item_at ?i ?r) (hand-free ?a))
    :effect (and (holding ?a ?i) (not (item_at ?i ?r)) (not (hand-free ?a))))
  (:action drop :parameters (?a - agent ?i - item ?r - room)
    :precondition (and (at ?a ?r) (holding ?a ?i))
    :effect (and (item_at ?i ?r) (not (holding ?a ?i)))))
"""
HANDS_PROBLEM = """(define (problem p) (:domain hands)
  (:objects robot - agent cup - item kitchen hall - room)
  (:init (at robot hall) (item_at cup kitchen) (neighbor hall kitchen) (neighbor kitchen hall))
  (:goal {goal}))
"""


def _task(domain: str, problem: str) -> tuple[Domain, Problem]:
    d = parse_domain(domain)
    return d, parse_problem(problem, d)


def _explain(domain: str, problem: str) -> UnsolvableExplanation:
    d, p = _task(domain, problem)
    res = NativePlanner(heuristic="blind").solve(d, p)
    assert res.status is PlanStatus.UNSOLVABLE
    return explain_unsolvable(d, p, expanded=res.expanded)


def test_a_missing_fact_is_traced_from_the_goal_to_the_action_that_needs_it() -> None:
    e = _explain(HANDS, HANDS_PROBLEM.format(goal="(item_at cup hall)"))
    (cause,) = e.causes
    assert cause.kind is CauseKind.UNREACHABLE
    assert cause.facts == ("(item_at cup hall)",)
    assert cause.missing == ("(hand-free robot)",)
    assert cause.actions == ("pick",)
    assert cause.preconditions == ("pick: (hand-free ?a)",)
    assert cause.chain == (
        "(item_at cup hall)",
        "drop",
        "(holding robot cup)",
        "pick",
        "(hand-free robot)",
    )
    assert cause.message == (
        "goal (item_at cup hall) is unreachable: (hand-free robot) is needed by pick but is "
        "neither true at the start nor added by any action [(item_at cup hall) <- drop <- "
        "(holding robot cup) <- pick <- (hand-free robot)]"
    )
    assert e.because == [cause.message] and e.summary() == cause.message
    assert e.to_dict()["unsolvable_causes"][0]["kind"] == "unreachable"


def test_the_ground_task_can_be_passed_in() -> None:
    d, p = _task(HANDS, HANDS_PROBLEM.format(goal="(item_at cup hall)"))
    assert explain_unsolvable(d, p, task=ground(d, p)) == explain_unsolvable(d, p)


def test_a_goal_fact_no_action_adds() -> None:
    e = _explain(HANDS, HANDS_PROBLEM.format(goal="(and (item_at cup hall) (neighbor hall hall))"))
    kinds = {c.kind: c for c in e.causes}
    cause = kinds[CauseKind.NO_ACHIEVER]
    assert cause.facts == cause.missing == ("(neighbor hall hall)",)
    assert cause.message == (
        "goal (neighbor hall hall) is neither true at the start nor added by any action"
    )
    # The other goal fact has its own cause.
    assert kinds[CauseKind.UNREACHABLE].missing == ("(hand-free robot)",)


PAINT = """(define (domain paint)
  (:requirements :strips :typing)
  (:types room item key)
  (:predicates (painted ?x - object) (in ?r - room) (has ?k - key) (adjacent ?a ?b - room))
  (:action paint :parameters (?r - room)
    :precondition (in ?r)
    :effect (painted ?r))
  (:action paint_item :parameters (?i - item ?k - key)
    :precondition (has ?k)
    :effect (painted ?i))
  (:action walk :parameters (?a ?b - room)
    :precondition (and (in ?a) (adjacent ?a ?b))
    :effect (and (in ?b) (not (in ?a)))))
"""


def test_a_goal_naming_objects_no_action_adds_it_for() -> None:
    problem = """(define (problem p) (:domain paint)
      (:objects hall - room cup - item k - key)
      (:init (in hall))
      (:goal (painted k)))"""
    (cause,) = _explain(PAINT, problem).causes
    assert cause.kind is CauseKind.NO_ACHIEVER
    assert cause.message == (
        "goal (painted k) is neither true at the start nor added by any action for these "
        "objects (paint adds it only for ?r of type room; paint_item adds it only for ?i "
        "of type item)"
    )


def test_a_type_without_objects() -> None:
    problem = """(define (problem p) (:domain paint)
      (:objects hall - room cup - item)
      (:init (in hall))
      (:goal (painted cup)))"""
    (cause,) = _explain(PAINT, problem).causes
    assert cause.kind is CauseKind.UNREACHABLE
    assert cause.missing == ("an object of type key",)
    assert cause.actions == ("paint_item",)
    assert "paint_item needs an object of type key, and the problem has none" in cause.message


def test_a_static_precondition_no_objects_satisfy() -> None:
    problem = """(define (problem p) (:domain paint)
      (:objects hall attic - room)
      (:init (in hall))
      (:goal (painted attic)))"""
    (cause,) = _explain(PAINT, problem).causes
    assert cause.kind is CauseKind.UNREACHABLE
    assert cause.missing == ("(adjacent ?a attic)",)
    assert cause.chain == ("(painted attic)", "paint", "(in attic)", "walk", "(adjacent ?a attic)")
    assert cause.preconditions == ("walk: (adjacent ?a ?b)",)


SPREAD = """(define (domain spread)
  (:requirements :strips :typing)
  (:types room)
  (:predicates (lit ?r - room) (adjacent ?a ?b - room))
  (:action spread :parameters (?a ?b - room)
    :precondition (and (lit ?a) (adjacent ?a ?b))
    :effect (lit ?b)))
"""

LIGHT = """(define (domain light)
  (:requirements :strips :typing :conditional-effects)
  (:types room)
  (:predicates (lit ?r - room) (adjacent ?a ?b - room) (powered) (switch ?r - room))
  (:action spread :parameters (?a ?b - room)
    :precondition (and (lit ?a) (adjacent ?a ?b))
    :effect (lit ?b))
  (:action flip :parameters (?r - room)
    :precondition (switch ?r)
    :effect (when (powered) (lit ?r))))
"""


def test_a_cycle_with_no_way_in() -> None:
    problem = """(define (problem p) (:domain spread)
      (:objects r1 r2 - room)
      (:init (adjacent r1 r2) (adjacent r2 r1))
      (:goal (lit r2)))"""
    (cause,) = _explain(SPREAD, problem).causes
    assert cause.kind is CauseKind.UNREACHABLE
    assert cause.missing == ("(lit r2)",)
    assert cause.chain == ("(lit r2)", "spread", "(lit r1)", "spread", "(lit r2)")
    assert (
        "(lit r2) is needed by spread but is not true at the start, and the actions that add "
        "it (spread) need it first (through (lit r1))"
    ) in cause.message


def test_an_effect_condition_nothing_provides() -> None:
    problem = """(define (problem p) (:domain light)
      (:objects r1 r2 - room)
      (:init (adjacent r1 r2) (adjacent r2 r1) (switch r1) (switch r2))
      (:goal (lit r2)))"""
    # The cycle through spread needs no words of its own: (powered) would unlock it.
    (cause,) = _explain(LIGHT, problem).causes
    assert cause.missing == ("(powered)",)
    assert cause.actions == ("flip",)
    assert cause.preconditions == ("flip: (powered)",)
    assert cause.chain == ("(lit r2)", "flip", "(powered)")


# The hand is freed by drop: the hand-free/holding group moves one token around.
HANDS_FREED = HANDS.replace(
    "(item_at ?i ?r) (not (holding ?a ?i)))))",
    "(item_at ?i ?r) (hand-free ?a) (not (holding ?a ?i)))))",
)


def test_an_empty_mutex_group() -> None:
    assert HANDS_FREED != HANDS
    (cause,) = _explain(HANDS_FREED, HANDS_PROBLEM.format(goal="(item_at cup hall)")).causes
    assert cause.kind is CauseKind.UNREACHABLE
    assert set(cause.missing) == {"(hand-free robot)", "(holding robot cup)"}
    assert set(cause.actions) == {"pick", "drop"}
    assert (
        "but none of (hand-free robot) or (holding robot *) is true at the start, and every "
        "action that adds one of them deletes another"
    ) in cause.message


BOX = """(define (domain delivery)
  (:requirements :strips :typing :negative-preconditions)
  (:types room box)
  (:predicates (at-robot ?r - room) (connected ?a ?b - room) (at ?b - box ?r - room)
               (holding ?b - box) (free) (sealed ?b - box) (broken ?b - box) (fuel))
  (:action move :parameters (?from ?to - room)
    :precondition (and (at-robot ?from) (connected ?from ?to))
    :effect (and (at-robot ?to) (not (at-robot ?from))))
  (:action pick :parameters (?b - box ?r - room)
    :precondition (and (at-robot ?r) (at ?b ?r) (free) (not (sealed ?b)))
    :effect (and (holding ?b) (not (at ?b ?r)) (not (free))))
  (:action drop :parameters (?b - box ?r - room)
    :precondition (and (at-robot ?r) (holding ?b))
    :effect (and (at ?b ?r) (free) (not (holding ?b)))))
"""


def _box(init: str, goal: str) -> str:
    return f"""(define (problem p) (:domain delivery)
      (:objects r1 r2 - room b - box)
      (:init (at-robot r1) (free) (connected r1 r2) (connected r2 r1) (at b r1) {init})
      (:goal {goal}))"""


def test_a_negative_goal_that_can_never_hold() -> None:
    (cause,) = _explain(BOX, _box("(sealed b)", "(not (sealed b))")).causes
    assert cause.kind is CauseKind.NEVER_FALSE
    assert cause.facts == cause.missing == ("(not (sealed b))",)
    assert cause.message == (
        "goal (not (sealed b)) can never hold: (sealed b) is true at the start and no action "
        "deletes it"
    )


def test_a_negative_static_precondition_that_can_never_hold() -> None:
    (cause,) = _explain(BOX, _box("(sealed b)", "(at b r2)")).causes
    assert cause.kind is CauseKind.NEVER_FALSE
    assert cause.missing == ("(not (sealed b))",)
    assert cause.preconditions == ("pick: (not (sealed ?b))",)
    assert "(not (sealed b)) is needed by pick, but (sealed b) is true at the start" in (
        cause.message
    )


# A closed box can be closed again but opened only when it is openable.
CONTAINER = """(define (domain container)
  (:requirements :strips :typing :negative-preconditions)
  (:types item box)
  (:predicates (in ?i - item ?b - box) (closed ?b - box) (openable ?b - box) (holding ?i - item))
  (:action open :parameters (?b - box)
    :precondition (and (openable ?b) (closed ?b))
    :effect (not (closed ?b)))
  (:action close :parameters (?b - box)
    :precondition (not (closed ?b))
    :effect (closed ?b))
  (:action take_out :parameters (?i - item ?b - box)
    :precondition (and (in ?i ?b) (not (closed ?b)))
    :effect (and (holding ?i) (not (in ?i ?b)))))
"""


def test_a_negative_fluent_precondition_that_can_never_hold() -> None:
    problem = """(define (problem p) (:domain container)
      (:objects cup - item safe jar - box)
      (:init (in cup safe) (closed safe) (closed jar) (openable jar))
      (:goal (holding cup)))"""
    (cause,) = _explain(CONTAINER, problem).causes
    assert cause.kind is CauseKind.NEVER_FALSE
    assert cause.facts == ("(holding cup)",)
    assert cause.missing == ("(not (closed safe))",)
    assert cause.actions == ("take_out",)
    assert cause.preconditions == ("take_out: (not (closed ?b))",)
    assert cause.message == (
        "goal (holding cup) is unreachable: (not (closed safe)) is needed by take_out, but "
        "(closed safe) is true at the start and no action deletes it"
    )


def test_goal_facts_that_cannot_hold_together() -> None:
    (cause,) = _explain(BOX, _box("", "(and (at b r1) (at b r2))")).causes
    assert cause.kind is CauseKind.MUTEX
    assert cause.facts == ("(at b r1)", "(at b r2)")
    assert cause.message == (
        "goals (at b r1) and (at b r2) cannot hold together: at most one of (at b *) or "
        "(holding b) is true in any reachable state"
    )


FUEL = """(define (domain fuel)
  (:requirements :strips :typing)
  (:types room)
  (:predicates (at-robot ?r - room) (connected ?a ?b - room) (fuel))
  (:action move :parameters (?from ?to - room)
    :precondition (and (at-robot ?from) (connected ?from ?to) (fuel))
    :effect (and (at-robot ?to) (not (at-robot ?from)) (not (fuel)))))
"""


def test_an_exhausted_search_names_the_irreversible_deletions() -> None:
    problem = """(define (problem p) (:domain fuel)
      (:objects r1 r2 r3 - room)
      (:init (at-robot r1) (fuel) (connected r1 r2) (connected r2 r3))
      (:goal (at-robot r3)))"""
    d, p = _task(FUEL, problem)
    res = NativePlanner(heuristic="blind").solve(d, p)
    assert res.status is PlanStatus.UNSOLVABLE and res.expanded == 2
    (cause,) = explain_unsolvable(d, p, expanded=res.expanded).causes
    assert cause.kind is CauseKind.EXHAUSTED
    assert cause.facts == ("(at-robot r3)",)
    assert cause.missing == ("(fuel)", "(at-robot r1)")
    assert cause.actions == ("move",)
    assert "the reachable states were exhausted after 2 expanded states" in cause.message
    assert cause.message.endswith(
        "; irreversible: (fuel) (needed by move) is true at the start, deleted by move and "
        "added by no action; (at-robot r1) (needed by move) is true at the start, deleted by "
        "move and added by no action"
    )


def test_an_analysis_that_cannot_run_says_why() -> None:
    domain = """(define (domain loop)
      (:requirements :strips :derived-predicates :negative-preconditions)
      (:predicates (p) (q) (r))
      (:derived (p) (not (q)))
      (:derived (q) (not (p)))
      (:action a :parameters () :precondition (p) :effect (r)))"""
    problem = "(define (problem x) (:domain loop) (:init) (:goal (r)))"
    d, p = _task(domain, problem)
    (cause,) = explain_unsolvable(d, p).causes
    assert cause.kind is CauseKind.UNEXPLAINED
    assert cause.message.startswith("the cause could not be analysed: ")
    assert "stratifiable" in cause.message


def test_many_causes_are_bounded() -> None:
    rooms = " ".join(f"r{i}" for i in range(30))
    goal = " ".join(f"(connected r{i} r{i})" for i in range(30))
    problem = f"""(define (problem p) (:domain delivery)
      (:objects {rooms} - room b - box)
      (:init (at-robot r0) (free))
      (:goal (and {goal})))"""
    e = _explain(BOX, problem)
    assert len(e.causes) == MAX_CAUSES and e.omitted == 30 - MAX_CAUSES
    assert e.because[-1] == f"and {30 - MAX_CAUSES} more causes"
    assert e.summary().endswith(f"(and {30 - 1} more causes)")


STEPS = """(define (domain steps)
  (:requirements :strips :typing)
  (:types stage)
  (:predicates (done ?s - stage) (next ?a ?b - stage))
  (:action step :parameters (?a ?b - stage)
    :precondition (and (done ?a) (next ?a ?b))
    :effect (done ?b)))
"""


def test_a_long_chain_is_cut_and_named_compactly() -> None:
    n = MAX_FACTS + 50
    stages = " ".join(f"s{i}" for i in range(n))
    links = " ".join(f"(next s{i} s{i + 1})" for i in range(n - 1))
    problem = f"""(define (problem p) (:domain steps)
      (:objects {stages} - stage)
      (:init {links})
      (:goal (done s{n - 1})))"""
    (cause,) = _explain(STEPS, problem).causes
    assert cause.kind is CauseKind.UNREACHABLE
    stopped = f"s{n - 1 - MAX_FACTS}"
    assert cause.missing == (f"(done {stopped})",)
    assert f"(done {stopped}) is needed by step; the analysis stopped after {MAX_FACTS} facts" in (
        cause.message
    )
    assert " <- ... <- " in cause.message and len(cause.message) < 400
    assert len(cause.chain) == 2 * MAX_FACTS + 1  # the record keeps the whole chain


def test_the_planning_stage_names_the_cause_of_the_failed_sub_problem() -> None:
    d, p = _task(HANDS, HANDS_PROBLEM.format(goal="(item_at cup hall)"))
    pipe = Pipeline([NoDecomposition(), AutoregressivePlanning(time_limit=None)])
    result = pipe.run(domain=d, problem=p)
    assert not result.ok and result.outcome.value == "unsolvable"
    assert result.error is not None
    assert result.error.endswith(
        "because goal (item_at cup hall) is unreachable: (hand-free robot) is needed by pick "
        "but is neither true at the start nor added by any action [(item_at cup hall) <- drop "
        "<- (holding robot cup) <- pick <- (hand-free robot)]"
    )
    partial = result.artifacts["autoregressive_planning_partial"]
    assert partial.unsolvable.causes[0].missing == ("(hand-free robot)",)
    with pytest.raises(StageError, match=r"\(hand-free robot\) is needed by pick"):
        pipe.run(domain=d, problem=p, raise_on_error=True)


def test_the_planning_stage_explains_nothing_on_success() -> None:
    d, p = _task(HANDS_FREED, HANDS_PROBLEM.format(goal="(at robot kitchen)"))
    result = Pipeline([NoDecomposition(), AutoregressivePlanning(time_limit=None)]).run(
        domain=d, problem=p
    )
    assert result.ok and result.artifacts["unsolvable"] is None


def test_evaluation_records_carry_the_cause() -> None:
    from dataclasses import replace

    from delta.datasets import load
    from delta.evaluation import run_trial
    from delta.evaluation.runner import EvalConfig, TrialSpec
    from delta.llm import ScriptedBackend
    from delta.pddl.model import And, Atom
    from delta.pddl.writer import to_pddl

    # LLM+P with a problem whose goal wants the clothes held and on the floor at once.
    problem = load(scene="ashgrove", task="laundry").problem()
    goal = And(
        (Atom("item_at", ("clothes", "bedroom_1")), Atom("agent_holding", ("robot", "clothes")))
    )
    answer = to_pddl(replace(problem, goal=goal))
    spec = TrialSpec("llm+p", "llm+p", "laundry", "ashgrove", 0, "ashgrove", "laundry")
    record = run_trial(spec, EvalConfig(), llm=ScriptedBackend({"problem_generation": answer}))
    assert record["outcome"] == "unsolvable"
    (because,) = record["unsolvable_because"]
    assert because.startswith(
        "goals (agent_holding robot clothes) and (item_at clothes bedroom_1) cannot hold together"
    )
    assert because in record["error"]
    ok = run_trial(
        spec, EvalConfig(), llm=ScriptedBackend({"problem_generation": to_pddl(problem)})
    )
    assert ok["outcome"] == "success" and ok["unsolvable_because"] == []


# ---------------------------------------------------------------------------
# delta run: a scene in our format whose wardrobe (holding the cpu) is closed for good


@pytest.fixture(autouse=True)
def _fresh_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """Nothing a run registers leaks into other tests."""
    import delta.datasets

    monkeypatch.setattr(delta.datasets, "_DEFAULT", delta.datasets.Registry())


def _stuck_wardrobe_scene(tmp_path: Path) -> Path:
    from delta.scene import load_scene
    from delta.scene.io import dumps_scene

    scene = load_scene(DATA_DIR / "scenes" / "cloverdale.json")
    rooms = []
    found = False
    for room in scene.rooms:
        items = []
        for it in room.items:
            if it.name == "wardrobe":
                assert "open" in it.affordances and "closed" in it.states
                assert [c.name for c in it.contents] == ["cpu"]
                it = it.model_copy(
                    update={"affordances": [a for a in it.affordances if a != "open"]}
                )
                found = True
            items.append(it)
        rooms.append(room.model_copy(update={"items": items}))
    assert found
    text = dumps_scene(scene.model_copy(update={"rooms": rooms}))
    assert json.loads(text)["format"] == "delta-scene"
    path = tmp_path / "stuck_wardrobe.json"
    path.write_text(text)
    return path


def test_delta_run_names_why_the_task_is_unsolvable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = str(_stuck_wardrobe_scene(tmp_path))
    assert main(["run", "--scene", scene, "--task", "pc", "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "unsolvable" and d["failed_stage"] == "autoregressive_planning"
    (cause,) = d["unsolvable_causes"]
    assert cause["kind"] == "never_false"
    assert cause["missing"] == ["(not (item_closed wardrobe))"]
    assert cause["actions"] == ["take_out"]
    assert cause["preconditions"] == ["take_out: (not (item_closed ?c))"]
    assert "(pc_assembled my_pc)" in cause["facts"]
    assert d["unsolvable_because"] == [cause["message"]]
    expected = (
        "(not (item_closed wardrobe)) is needed by take_out, but (item_closed wardrobe) is "
        "true at the start and no action deletes it"
    )
    assert expected in cause["message"] and expected in d["error"]

    assert main(["run", "--scene", scene, "--task", "pc"]) == 1
    out, err = capsys.readouterr()
    assert f"unsolvable because:\n  - {cause['message']}" in out
    (line,) = [x for x in err.splitlines() if x.startswith("failed:")]
    assert "check unsolvable" in line and expected in line


def test_delta_run_says_nothing_when_solvable(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--scene", "cloverdale", "--task", "cleaning", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "success"
    assert d["unsolvable_because"] == [] and d["unsolvable_causes"] == []
