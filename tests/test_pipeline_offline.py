"""The offline pipeline on every built-in task x scene pair and on the authors' scenes.

Each pair must give a plan that validates against the *full* (unpruned)
problem.  Where the native planner finds the optimal undecomposed plan within
the limits, the decomposed plan must be within 10% of it.  The fast suite
gives the undecomposed planner 0.5 s (and 1000 expansions) per pair; the slow
version gives it 60 s.  With the fast limits the optimum is found for the
office pairs on the small reference houses (office/allensville, office/parole
on a typical machine); see
``test_undecomposed_optimum_is_compared`` for a check that does not depend on
machine speed.

Measured with the slow version (60 s, 2 cores, 2026-12-13): the optimum was
found for laundry/ashgrove (23; decomposed 24), laundry/kemblesville (32; 32),
office/allensville (17; 17), office/cloverdale (20; 22), dining/cloverdale
(22; 24), office/parole (16; 24) and office/brackenfield (26; 32); every
cleaning and pc pair and the other dining and office pairs timed out.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import REFERENCE

from delta.datasets import TaskInstance, list_tasks, load, scenes_for
from delta.errors import DatasetError
from delta.outcomes import Outcome
from delta.pipeline import Pipeline
from delta.planning.planner import NativePlanner, PlanStatus
from delta.planning.validate import validate
from delta.stages import AutoregressivePlanning, NoDecomposition

BUILTIN = [(t, s) for t in list_tasks() for s in scenes_for(t)]
REF_SCENES = sorted((REFERENCE / "scenes").glob("*.json")) if REFERENCE.exists() else []


def _reference_pairs() -> list[tuple[str, str]]:
    pairs = []
    for path in REF_SCENES:
        for t in list_tasks():
            try:
                load(scene=path, task=t)
            except DatasetError:
                continue  # the scene lacks the task's items
            pairs.append((t, str(path)))
    return pairs


REFERENCE_PAIRS = _reference_pairs()

#: Pairs whose decomposed plan is known to be more than 10% longer than the optimum.
#: office/parole: AutoDecomposition orders "switch the lamp on" before "put the lamp on
#: the desk", so the lamp is switched on where it stands and then carried (24 vs 16).
#: office/brackenfield: the goal order sends the robot upstairs first and back down for
#: the paper in the living room, where it started (32 vs 26; found by the slow test).
# Pairs where AutoDecomposition is known to lose more than 10% against the optimum (none
# since the two-step lookahead; an entry here turns the bound check into a visible xfail).
KNOWN_SUBOPTIMAL: set[tuple[str, str]] = set()


def _id(pair: tuple[str, str]) -> str:
    return f"{pair[0]}-{Path(pair[1]).stem}"


def _check_pair(task: str, scene: str, *, optimum_limit: float, node_limit: int | None) -> None:
    inst = load(scene=scene, task=task)
    result = Pipeline.offline(time_limit=10).run(task=inst)
    assert result.ok, f"{result.failed_stage}: {result.error}"
    assert result.valid and result.outcome is Outcome.SUCCESS
    plan = result.plan
    full = validate(inst.domain, inst.problem(prune=False), plan)
    assert full.valid, full.message
    optimum = _optimum(inst, optimum_limit, node_limit)
    if optimum is None:
        return  # the planner did not find the optimum within the limits: nothing to compare
    if (task, Path(scene).stem) in KNOWN_SUBOPTIMAL and len(plan) > 1.1 * optimum:
        pytest.xfail(f"known: decomposed {len(plan)} vs optimal {optimum}")
    assert optimum <= len(plan) <= 1.1 * optimum, f"decomposed {len(plan)}, optimal {optimum}"


def _optimum(inst: TaskInstance, time_limit: float | None, node_limit: int | None) -> int | None:
    planner = NativePlanner(node_limit=node_limit)
    res = planner.solve(inst.domain, inst.problem(), time_limit=time_limit)
    if res.status is not PlanStatus.SOLVED_OPTIMALLY or res.plan is None:
        return None
    return len(res.plan)


@pytest.mark.parametrize("pair", BUILTIN, ids=[_id(p) for p in BUILTIN])
def test_builtin_pair(pair: tuple[str, str]) -> None:
    _check_pair(*pair, optimum_limit=0.5, node_limit=1000)


@pytest.mark.parametrize("pair", REFERENCE_PAIRS, ids=[_id(p) for p in REFERENCE_PAIRS])
def test_reference_scene_pair(pair: tuple[str, str]) -> None:
    _check_pair(*pair, optimum_limit=0.5, node_limit=1000)


def test_reference_scenes_are_used(reference_dir: Path) -> None:
    assert REF_SCENES, "no reference scenes found"
    # every reference scene hosts at least one built-in task
    assert {Path(s).stem for _, s in REFERENCE_PAIRS} == {p.stem for p in REF_SCENES}


def test_undecomposed_optimum_is_compared() -> None:
    """The 10% criterion is exercised whatever the machine: laundry with a node limit only."""
    compared = 0
    for scene in scenes_for("laundry"):
        inst = load(scene=scene, task="laundry")
        optimum = _optimum(inst, None, 5000)
        assert optimum is not None
        result = Pipeline.offline(time_limit=10).run(task=inst)
        assert result.valid and optimum <= len(result.plan) <= 1.1 * optimum
        compared += 1
    assert compared >= 1


def test_undecomposed_timeout_is_reported_once() -> None:
    """A planner time-out without decomposition is an honest planner_timeout, paid once."""
    # over a million expansions undecomposed: out of reach in 0.5 s on any machine
    inst = load(scene="cloverdale", task="pc")
    stage = AutoregressivePlanning(time_limit=0.5, anytime=False)
    result = Pipeline([NoDecomposition(), stage]).run(domain=inst.domain, problem=inst.problem())
    assert not result.ok and result.outcome is Outcome.PLANNER_TIMEOUT
    rec = result.trace.stage("autoregressive_planning")
    assert rec is not None and rec.check == "planner_timeout"
    assert rec.seconds < 3.0  # not re-planned as "the remaining goal"
    assert len([e for e in rec.events if e.startswith("sub-problem")]) == 1


def test_undecomposed_timeout_falls_back_to_anytime_search() -> None:
    """The undecomposed baseline answers a time-out of optimal search with an anytime plan."""
    inst = load(scene="cloverdale", task="pc")
    result = Pipeline.offline(decompose=False, time_limit=0.5).run(task=inst)
    assert result.ok and result.plan is not None and result.valid
    rec = result.trace.stage("autoregressive_planning")
    assert rec is not None
    assert any("anytime search" in e for e in rec.events)


@pytest.mark.slow
@pytest.mark.parametrize(
    "pair", BUILTIN + REFERENCE_PAIRS, ids=[_id(p) for p in BUILTIN + REFERENCE_PAIRS]
)
def test_pair_against_60s_optimum(pair: tuple[str, str]) -> None:
    _check_pair(*pair, optimum_limit=60.0, node_limit=None)
