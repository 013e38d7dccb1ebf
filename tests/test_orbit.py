"""Orbit search: A* merging states that are symmetric under interchangeable objects."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delta.pddl.parser import parse_domain, parse_problem
from delta.planning._symmetry import OrbitKeys, orbit_keys
from delta.planning.grounding import ground
from delta.planning.heuristics import LMCutHeuristic
from delta.planning.planner import NativePlanner, PlanStatus
from delta.planning.search import astar
from delta.planning.validate import validate

DOMAIN = """
(define (domain carry)
  (:requirements :strips :typing :negative-preconditions)
  (:types room ball)
  (:predicates (at-robot ?r - room) (at ?b - ball ?r - room) (holding ?b - ball)
               (link ?a ?b - room) (busy))
  (:action move :parameters (?a ?b - room)
    :precondition (and (at-robot ?a) (link ?a ?b))
    :effect (and (at-robot ?b) (not (at-robot ?a))))
  (:action pick :parameters (?b - ball ?r - room)
    :precondition (and (at ?b ?r) (at-robot ?r) (not (busy)))
    :effect (and (holding ?b) (busy) (not (at ?b ?r))))
  (:action drop :parameters (?b - ball ?r - room)
    :precondition (and (holding ?b) (at-robot ?r))
    :effect (and (at ?b ?r) (not (holding ?b)) (not (busy)))))
"""


def problem_text(rooms: int, start: list[int], goal: list[int | None]) -> str:
    """Balls ``b<i>`` start in room ``start[i]`` and must end in ``goal[i]`` (None: anywhere)."""
    rs = " ".join(f"r{i}" for i in range(rooms))
    bs = " ".join(f"b{i}" for i in range(len(start)))
    links = " ".join(f"(link r{i} r{i + 1}) (link r{i + 1} r{i})" for i in range(rooms - 1))
    init = " ".join(f"(at b{i} r{r})" for i, r in enumerate(start))
    goals = " ".join(f"(at b{i} r{r})" for i, r in enumerate(goal) if r is not None)
    return (
        f"(define (problem p) (:domain carry) (:objects {rs} - room {bs} - ball)"
        f" (:init (at-robot r0) {links} {init}) (:goal (and {goals})))"
    )


def _solve(text: str, orbit: bool):  # type: ignore[no-untyped-def]
    domain = parse_domain(DOMAIN)
    problem = parse_problem(text, domain)
    task = ground(domain, problem)
    keys = orbit_keys(task) if orbit else None
    res = astar(task, LMCutHeuristic(task), canonical=keys)
    return domain, problem, task, res


def test_swapped_states_share_a_representative() -> None:
    _, _, task, _ = _solve(problem_text(3, [0, 0, 0], [2, 2, 2]), orbit=False)
    keys = OrbitKeys(task)
    assert keys.classes == [("b0", "b1", "b2")]
    # b0 carried to r1 and dropped, versus b2 carried there: symmetric states
    ids = task.fact_ids
    from delta.pddl.model import Atom

    def state(atoms: list[Atom]) -> int:
        return task.state_of(atoms)

    common = [Atom("at-robot", ("r1",))]
    s1 = state(
        [*common, Atom("at", ("b0", "r1")), Atom("at", ("b1", "r0")), Atom("at", ("b2", "r0"))]
    )
    s2 = state(
        [*common, Atom("at", ("b2", "r1")), Atom("at", ("b0", "r0")), Atom("at", ("b1", "r0"))]
    )
    assert s1 != s2
    assert keys(s1) == keys(s2)
    rep = keys(s1)
    assert bin(rep).count("1") == bin(s1).count("1")
    # the representative is the state with the members renamed: one ball in r1
    in_r1 = [b for b in ("b0", "b1", "b2") if rep >> ids[Atom("at", (b, "r1"))] & 1]
    assert len(in_r1) == 1
    # different situations keep different representatives
    s3 = state(
        [*common, Atom("at", ("b0", "r1")), Atom("at", ("b1", "r1")), Atom("at", ("b2", "r0"))]
    )
    assert keys(s3) != keys(s1)


def test_orbit_search_merges_symmetric_states_and_stays_optimal() -> None:
    text = problem_text(3, [0, 0, 0, 0], [2, 2, 2, 2])
    domain, problem, _, plain = _solve(text, orbit=False)
    _, _, _, orbit = _solve(text, orbit=True)
    assert plain.solved and orbit.solved
    assert orbit.cost == plain.cost
    assert orbit.expanded < plain.expanded / 4
    plan = orbit.to_plan()
    assert plan is not None and validate(domain, problem, plan).valid


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(2, 3).flatmap(
        lambda rooms: st.tuples(
            st.just(rooms),
            st.lists(st.integers(0, rooms - 1), min_size=2, max_size=4).flatmap(
                lambda start: st.tuples(
                    st.just(start),
                    st.lists(
                        st.one_of(st.none(), st.integers(0, rooms - 1)),
                        min_size=len(start),
                        max_size=len(start),
                    ),
                )
            ),
        )
    )
)
def test_orbit_search_cost_equals_plain_a_star(
    case: tuple[int, tuple[list[int], list[int | None]]],
) -> None:
    rooms, (start, goal) = case
    text = problem_text(rooms, start, goal)
    domain, problem, _, plain = _solve(text, orbit=False)
    _, _, _, orbit = _solve(text, orbit=True)
    assert orbit.status == plain.status
    assert orbit.cost == plain.cost
    assert orbit.expanded <= plain.expanded
    if orbit.solved:
        plan = orbit.to_plan()
        assert plan is not None and validate(domain, problem, plan).valid


def test_planner_orbit_option_and_tasks_without_symmetry() -> None:
    domain = parse_domain(DOMAIN)
    problem = parse_problem(problem_text(2, [0, 1], [1, 0]), domain)
    res = NativePlanner(pruning="orbit").solve(domain, problem)
    assert res.status is PlanStatus.SOLVED_OPTIMALLY
    assert res.plan is not None and validate(domain, problem, res.plan).valid
    # b0 and b1 have different goals: no interchangeable objects, no keys
    assert orbit_keys(ground(domain, problem)) is None
    assert NativePlanner(pruning="orbit").name.endswith("-orbit")


def test_plans_are_replayed_before_they_are_returned() -> None:
    from delta.planning.search import _replays

    _, _, task, res = _solve(problem_text(2, [0, 0], [1, 1]), orbit=True)
    plan = list(res.operators or ())
    assert plan and _replays(task, plan)
    assert not _replays(task, plan[1:])  # first step dropped: not applicable
    assert not _replays(task, plan[:-1])  # last step dropped: goal not reached


def test_delta_plan_accepts_orbit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from delta.cli import main

    d = tmp_path / "domain.pddl"
    p = tmp_path / "problem.pddl"
    d.write_text(DOMAIN)
    p.write_text(problem_text(3, [0, 0, 0], [2, 2, 2]))
    assert main(["plan", str(d), str(p), "--pruning", "orbit", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "solved_optimally" and out["cost"] == 16
    plain_code = main(["plan", str(d), str(p), "--json"])
    plain = json.loads(capsys.readouterr().out)
    assert plain_code == 0 and plain["cost"] == 16 and out["expanded"] < plain["expanded"]
