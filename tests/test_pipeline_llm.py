"""The five LLM stages end to end with scripted answers: checks, repair loop, trace, run dir."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from delta.datasets import TaskInstance, load
from delta.errors import LLMServiceError, PipelineError
from delta.llm import LiteLLMBackend, ScriptedBackend
from delta.outcomes import Outcome
from delta.pddl.writer import to_pddl
from delta.pipeline import Pipeline, PipelineResult
from delta.scene import SceneGraph
from delta.stages import AutoregressivePlanning, PruningOutput, Stage, StageContext

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def inst() -> TaskInstance:
    return load(scene="cloverdale", task="cleaning")


def truth(inst: TaskInstance) -> dict[str, str]:
    """Ground-truth answers for the four LLM stages."""
    return {
        "domain_generation": to_pddl(inst.domain),
        "scene_graph_pruning": json.dumps(inst.relevant_items),
        "problem_generation": to_pddl(inst.problem()),
        "goal_decomposition": json.dumps(
            [{"subgoal": sg.nl, "pddl": f"(:goal {sg.pddl})"} for sg in inst.subgoals]
        ),
    }


def run(inst: TaskInstance, answers: dict[str, Any], **kw: Any) -> tuple[PipelineResult, Any]:
    backend = ScriptedBackend(answers)
    result = Pipeline.delta(llm=backend, time_limit=10, **kw).run(task=inst)
    return result, backend


def repair_prompts(backend: ScriptedBackend, stage: str) -> list[str]:
    """The last user message of every repair call (attempt > 0) of ``stage``."""
    return [c.messages[-1].content for c in backend.calls if c.stage == stage and c.attempt > 0]


def test_ground_truth_answers_give_a_valid_plan(inst: TaskInstance) -> None:
    result, backend = run(inst, truth(inst))
    assert result.ok and result.valid and result.outcome is Outcome.SUCCESS
    assert len(result.plan) > 10
    assert [c.stage for c in backend.calls] == [
        "domain_generation",
        "scene_graph_pruning",
        "problem_generation",
        "goal_decomposition",
    ]
    assert len(result["subgoals"]) == len(inst.subgoals)
    assert set(inst.relevant_items) <= set(result["pruned_scene"].item_names())
    assert result["kept_items"] == sorted(inst.relevant_items)


def test_prose_around_the_code_is_extracted(inst: TaskInstance) -> None:
    t = truth(inst)
    t["domain_generation"] = (
        "Sure! Here is the domain you asked for:\n```pddl\n"
        + t["domain_generation"]
        + "\n```\nLet me know if you need anything else."
    )
    t["problem_generation"] = "The problem:\n\n" + t["problem_generation"] + "\n\nDone."
    t["goal_decomposition"] = "Sub-goals:\n```json\n" + t["goal_decomposition"] + "\n```"
    result, backend = run(inst, t)
    assert result.ok and result.valid
    assert all(c.attempt == 0 for c in backend.calls)  # nothing needed repair


def _break_syntax(pddl: str) -> str:
    return pddl.replace("(:action", "(:action (", 1)


def test_syntax_error_is_repaired(inst: TaskInstance) -> None:
    t = truth(inst)
    result, backend = run(
        inst,
        {**t, "domain_generation": [_break_syntax(t["domain_generation"]), t["domain_generation"]]},
    )
    assert result.ok and result.valid
    rec = result.trace.stage("domain_generation")
    assert rec is not None and len(rec.attempts) == 2
    assert rec.attempts[0]["failures"][0]["check"] == Outcome.PARSE_ERROR.value
    (prompt,) = repair_prompts(backend, "domain_generation")
    assert "parse_error" in prompt and "never closed" in prompt


def _add_neighbor(problem: str) -> str:
    # bedroom_1 only touches the corridor in cloverdale
    return problem.replace("(:init", "(:init\n    (neighbor bedroom_1 kitchen)", 1)


def _drop(problem: str, fact: str) -> str:
    assert fact in problem
    return problem.replace(fact, "", 1)


def _add_object(problem: str) -> str:
    return problem.replace("robot_hub coffee_table", "toaster robot_hub coffee_table", 1)


@pytest.mark.parametrize(
    ("corrupt", "check", "needle"),
    [
        (_add_neighbor, Outcome.WRONG_TOPOLOGY, "(neighbor bedroom_1 kitchen)"),
        (
            lambda p: _drop(p, "(item_accessible mop)"),
            Outcome.MISSING_ATTRIBUTE,
            "(item_accessible mop)",
        ),
        (_add_object, Outcome.HALLUCINATED_OBJECT, "toaster"),
    ],
    ids=["hallucinated-neighbor", "missing-accessible", "object-not-in-graph"],
)
def test_problem_checks_catch_and_repair(
    inst: TaskInstance, corrupt: Any, check: Outcome, needle: str
) -> None:
    t = truth(inst)
    bad = corrupt(t["problem_generation"])
    result, backend = run(inst, {**t, "problem_generation": [bad, t["problem_generation"]]})
    assert result.ok and result.valid
    rec = result.trace.stage("problem_generation")
    assert rec is not None and len(rec.attempts) == 2
    assert {f["check"] for f in rec.attempts[0]["failures"]} == {check.value}
    assert rec.attempts[1]["failures"] == []
    (prompt,) = repair_prompts(backend, "problem_generation")
    assert check.value in prompt and needle in prompt
    # the wrong answer went back to the model before the complaint
    repair_call = [c for c in backend.calls if c.stage == "problem_generation"][1]
    assert repair_call.messages[-2].role == "assistant"
    assert repair_call.messages[-2].content == bad


def test_failed_repair_names_the_check(inst: TaskInstance) -> None:
    t = truth(inst)
    bad = _add_neighbor(t["problem_generation"])
    result, backend = run(inst, {**t, "problem_generation": [bad, bad, bad]}, repair_attempts=2)
    assert not result.ok and not result.valid
    assert result.outcome is Outcome.WRONG_TOPOLOGY
    assert result.failed_stage == "problem_generation"
    assert result.error is not None and "wrong_topology" in result.error
    rec = result.trace.stage("problem_generation")
    assert rec is not None and rec.status == "failed" and rec.check == "wrong_topology"
    assert len(rec.attempts) == 3
    assert [s.status for s in result.trace.stages[-2:]] == ["skipped", "skipped"]
    assert "domain" in result.artifacts  # earlier results are kept
    assert len(backend.calls) == 5  # domain, pruning, three problem attempts; no more


def test_raise_on_error_raises_the_stage_error(inst: TaskInstance) -> None:
    from delta.errors import StageError

    t = truth(inst)
    bad = _add_neighbor(t["problem_generation"])
    backend = ScriptedBackend({**t, "problem_generation": [bad]})
    with pytest.raises(StageError) as err:
        Pipeline.delta(llm=backend, repair_attempts=0).run(task=inst, raise_on_error=True)
    assert err.value.check == "wrong_topology" and err.value.stage == "problem_generation"
    assert len(err.value.attempts) == 1


def test_pruning_rejects_items_not_in_the_graph(inst: TaskInstance) -> None:
    t = truth(inst)
    bad = json.dumps([*inst.relevant_items, "vacuum_robot"])
    result, backend = run(inst, {**t, "scene_graph_pruning": [bad, t["scene_graph_pruning"]]})
    assert result.ok
    rec = result.trace.stage("scene_graph_pruning")
    assert rec is not None
    assert rec.attempts[0]["failures"][0]["check"] == Outcome.HALLUCINATED_OBJECT.value
    (prompt,) = repair_prompts(backend, "scene_graph_pruning")
    assert "vacuum_robot" in prompt


def test_decomposition_with_an_unknown_object_is_repaired(inst: TaskInstance) -> None:
    t = truth(inst)
    bad = json.dumps([{"subgoal": "polish the car", "pddl": "(:goal (item_clean car))"}])
    result, backend = run(inst, {**t, "goal_decomposition": [bad, t["goal_decomposition"]]})
    assert result.ok and result.valid
    rec = result.trace.stage("goal_decomposition")
    assert rec is not None and len(rec.attempts) == 2
    (prompt,) = repair_prompts(backend, "goal_decomposition")
    assert "car" in prompt


def test_unsolvable_subgoal_is_reported(inst: TaskInstance) -> None:
    t = truth(inst)
    # the robot hub cannot be disposed of: an unsolvable sub-goal
    bad = json.dumps([{"subgoal": "throw away the hub", "pddl": "(item_disposed robot_hub)"}])
    t["goal_decomposition"] = bad
    backend = ScriptedBackend(t)
    pipe = Pipeline.delta(llm=backend, time_limit=10).replace(
        "autoregressive_planning", AutoregressivePlanning(time_limit=10, on_failure="fail")
    )
    result = pipe.run(task=inst)
    assert not result.ok
    assert result.outcome is Outcome.UNSOLVABLE
    assert result.failed_stage == "autoregressive_planning"
    rec = result.trace.stage("autoregressive_planning")
    assert rec is not None and rec.check == "unsolvable"
    assert "throw away the hub" in (result.error or "")


def test_merge_policy_recovers_from_an_unsolvable_first_subgoal(inst: TaskInstance) -> None:
    t = truth(inst)
    subgoals = json.loads(t["goal_decomposition"])
    hub = {"subgoal": "throw away the hub", "pddl": "(item_disposed robot_hub)"}
    t["goal_decomposition"] = json.dumps([hub, *subgoals])
    result, _ = run(inst, t)
    assert not result.ok and result.outcome is Outcome.UNSOLVABLE  # never satisfiable
    rec = result.trace.stage("autoregressive_planning")
    assert rec is not None and any("merged into sub-goal 2" in e for e in rec.events)


def test_llm_service_error_is_an_llm_error_outcome(inst: TaskInstance) -> None:
    t = truth(inst)
    result, backend = run(inst, {**t, "scene_graph_pruning": LLMServiceError("rate limited")})
    assert not result.ok and result.outcome is Outcome.LLM_ERROR
    assert result.failed_stage == "scene_graph_pruning"
    assert len(backend.calls) == 1  # the failed call is not logged as answered


def test_trace_tokens_attempts_and_run_dir(inst: TaskInstance, tmp_path: Path) -> None:
    t = truth(inst)
    answers = {
        **t,
        "problem_generation": [_add_neighbor(t["problem_generation"]), t["problem_generation"]],
    }
    backend = ScriptedBackend(answers)
    out = tmp_path / "run"
    result = Pipeline.delta(llm=backend).run(task=inst, run_dir=out)
    assert result.ok and result.run_dir == out
    expected = sum((c.prompt_tokens or 0) + (c.completion_tokens or 0) for c in backend.calls)
    assert result.trace.tokens == expected > 0
    assert result.trace.cost == 0.0
    assert [len(s.attempts) for s in result.trace.stages] == [1, 1, 2, 1, 0]
    names = {p.name for p in out.iterdir()}
    assert {"domain.pddl", "problem.pddl", "plan.txt", "trace.json", "transcript.jsonl"} <= names
    n_sub = len(list((out / "subproblems").glob("subproblem_*.pddl")))
    assert n_sub == len(result["subproblems"]) >= len(inst.subgoals)
    lines = (out / "transcript.jsonl").read_text().splitlines()
    assert len(lines) == len(backend.calls) == 5
    assert json.loads(lines[3])["attempt"] == 1
    trace = json.loads((out / "trace.json").read_text())
    assert trace["ok"] and trace["outcome"] == "success"
    assert trace["trace"]["tokens"] == expected
    from delta.planning.plan import read_plan

    assert len(read_plan(out / "plan.txt")) == len(result.plan)


@dataclass
class _Kept:
    pruned_scene: SceneGraph
    kept_items: list[str]


class KeepListed(Stage):
    """A custom pruning stage: keeps a fixed list of items, no LLM."""

    name = "scene_graph_pruning"

    def __init__(self, items: tuple[str, ...] = ()) -> None:
        self.items = items

    def run(self, ctx: StageContext, *, scene: SceneGraph) -> PruningOutput:
        ctx.note(f"keeping {len(self.items)} listed items")
        return PruningOutput(scene.prune(list(self.items)), sorted(self.items))


def test_replace_with_a_custom_stage(inst: TaskInstance) -> None:
    t = truth(inst)
    del t["scene_graph_pruning"]
    backend = ScriptedBackend(t)
    pipe = Pipeline.delta(llm=backend).replace(
        "scene_graph_pruning", KeepListed(tuple(inst.relevant_items))
    )
    result = pipe.run(task=inst)
    assert result.ok and result.valid
    assert "scene_graph_pruning" not in {c.stage for c in backend.calls}
    rec = result.trace.stage("scene_graph_pruning")
    assert rec is not None and rec.stage_class == "KeepListed"
    assert rec.events == [f"keeping {len(inst.relevant_items)} listed items"]


class NeedsFloorPlan(Stage):
    name = "scene_graph_pruning"

    def run(self, ctx: StageContext, *, scene: SceneGraph, floor_plan: str) -> PruningOutput:
        raise AssertionError("never runs")


def test_wiring_errors_come_before_any_llm_call(inst: TaskInstance) -> None:
    backend = ScriptedBackend(truth(inst))
    # built: an input that no earlier stage produces and the pipeline does not take
    with pytest.raises(TypeError, match="'floor_plan', which no earlier stage produces"):
        Pipeline.delta(llm=backend).replace("scene_graph_pruning", NeedsFloorPlan())
    # declared as an input of the pipeline, it must be given to run()
    pipe = Pipeline.delta(llm=backend).replace(
        "scene_graph_pruning", NeedsFloorPlan(), inputs=["floor_plan"]
    )
    with pytest.raises(PipelineError, match=r"needs 'floor_plan'.*not given"):
        pipe.run(task=inst)
    with pytest.raises(PipelineError, match="domain_knowledge"):
        Pipeline.delta(llm=backend).run(scene=inst.scene, goal=inst.goal_nl)
    assert backend.calls == []


def test_on_stage_sees_every_stage_in_order(inst: TaskInstance) -> None:
    t = truth(inst)
    seen: list[tuple[str, str]] = []
    bad = _add_neighbor(t["problem_generation"])
    backend = ScriptedBackend({**t, "problem_generation": [bad]})
    Pipeline.delta(llm=backend, repair_attempts=0).run(
        task=inst, on_stage=lambda r: seen.append((r.name, r.status))
    )
    assert seen == [
        ("domain_generation", "ok"),
        ("scene_graph_pruning", "ok"),
        ("problem_generation", "failed"),
        ("goal_decomposition", "skipped"),
        ("autoregressive_planning", "skipped"),
    ]


# -- the litellm backend inside the pipeline ---------------------------------


@pytest.fixture
def litellm() -> Any:
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    return pytest.importorskip("litellm")


def test_litellm_backend_in_the_pipeline_retries_a_rate_limit(
    inst: TaskInstance, litellm: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    t = truth(inst)
    rate_limit = litellm.RateLimitError("slow down", llm_provider="openai", model="gpt-4o-mini")
    mocks: Iterator[Any] = iter(
        [
            rate_limit,
            t["domain_generation"],
            t["scene_graph_pruning"],
            t["problem_generation"],
            t["goal_decomposition"],
        ]
    )
    real = litellm.completion
    sent: list[list[dict[str, str]]] = []

    def completion(**kwargs: Any) -> Any:
        assert kwargs["max_retries"] == 0 and kwargs["temperature"] == 0
        sent.append(kwargs["messages"])
        return real(**{**kwargs, "mock_response": next(mocks)})

    monkeypatch.setattr(litellm, "completion", completion)
    sleeps: list[float] = []
    backend = LiteLLMBackend(
        "gpt-4o-mini", backoff=0.25, jitter=0.0, sleep=sleeps.append, temperature=0
    )
    result = Pipeline.delta(backend).run(task=inst)
    assert result.ok and result.valid
    assert sleeps == [0.25]  # one rate limit, one wait, then the answer
    assert len(sent) == 5 and sent[0] == sent[1]  # the same request was sent again
    assert len(result.trace.llm_calls) == 4
    assert result.trace.tokens > 0
    cost = result.trace.cost
    assert cost is not None and cost > 0
    assert re.search("domain", sent[0][-1]["content"], re.IGNORECASE)
