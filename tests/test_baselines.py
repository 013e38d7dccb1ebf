"""The four baselines end to end with scripted LLM answers on the built-in Laundry task.

The right answers are derived from the ground truth (the task's compiled
problem and a plan that validates on it); faulty answers must produce the
outcome each baseline is meant to report.
"""

from __future__ import annotations

import pytest

from delta.baselines import BASELINES, final_plan, llm_as_planner, llm_genplan, llm_plus_p, sayplan
from delta.baselines.genplan import extract_program, genplan_inputs
from delta.baselines.llm_as_planner import read_plan_answer
from delta.baselines.sayplan import explain_failure, parse_command
from delta.datasets import load
from delta.llm import ScriptedBackend
from delta.outcomes import Outcome
from delta.pddl.writer import to_pddl
from delta.planning.plan import Plan
from delta.planning.planner import NativePlanner
from delta.planning.validate import validate
from delta.stages import AutoregressivePlanning, StageContext, check_stage


@pytest.fixture(scope="module")
def inst():  # type: ignore[no-untyped-def]
    return load(scene="ashgrove", task="laundry")


@pytest.fixture(scope="module")
def good_plan(inst) -> list[str]:  # type: ignore[no-untyped-def]
    """A plan of the ground truth: the reference sub-goal chain solved by the planner."""
    out = AutoregressivePlanning(time_limit=30).run(
        StageContext("test"), domain=inst.domain, problem=inst.problem(), subgoals=inst.subgoals
    )
    full = inst.problem(prune=False)
    assert validate(inst.domain, full, out.plan).valid
    return out.plan.to_strings()


def fenced(lines: list[str]) -> str:
    return "Here is the plan:\n```\n" + "\n".join(lines) + "\n```\n"


def test_registry_names_and_stage_contract() -> None:
    assert set(BASELINES) == {"llm-as-planner", "llm+p", "llm-genplan", "sayplan"}
    llm = ScriptedBackend(["unused"])
    for name, factory in BASELINES.items():
        pipe = factory(llm)
        assert pipe.stage_names[0] == "baseline_inputs", name
        for stage in pipe.stages:
            check_stage(stage)


def test_read_plan_answer_kinds() -> None:
    plan, fail = read_plan_answer("1. (goto robot a b)\n2) (pick robot x b)\nThat's it.")
    assert fail is None and plan is not None
    assert plan.to_strings() == ["(goto robot a b)", "(pick robot x b)"]
    plan, fail = read_plan_answer("(Note: the robot starts in a.)\n(goto robot a b)")
    assert fail is None and plan is not None and len(plan) == 1
    plan, fail = read_plan_answer("```\ngoto robot a b\n```")
    assert plan is not None and plan.to_strings() == ["(goto robot a b)"]
    plan, fail = read_plan_answer("I would first go to the kitchen.")
    assert plan is None and fail is not None and fail.check is Outcome.OUTPUT_NOT_PLAN
    plan, fail = read_plan_answer("```\n(goto robot a b\n```")
    assert plan is None and fail is not None and fail.check is Outcome.PARSE_ERROR


# -- LLM-As-Planner ----------------------------------------------------------


def test_llm_as_planner_success(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    llm = ScriptedBackend({"llm_planning": fenced(good_plan)})
    result = llm_as_planner(llm).run(task=inst)
    assert result.ok and result.outcome is Outcome.SUCCESS
    assert isinstance(result.plan, Plan) and result.plan.to_strings() == good_plan
    assert result.validation.valid
    prompt = result.trace.llm_calls[0]["messages"][-1]["content"]
    assert inst.goal_nl in prompt and "closet" in prompt


def test_llm_as_planner_explicit_inputs(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    llm = ScriptedBackend([fenced(good_plan)])
    result = llm_as_planner(llm).run(
        domain=inst.domain,
        problem=inst.problem(prune=False),
        scene=inst.scene,
        goal=inst.goal_nl,
        domain_knowledge=inst.domain_knowledge,
    )
    assert result.ok


@pytest.mark.parametrize(
    ("answer", "outcome"),
    [
        ("I am sorry, I cannot plan this.", Outcome.OUTPUT_NOT_PLAN),
        ("```\n(goto robot living_room hallway\n```", Outcome.PARSE_ERROR),
    ],
)
def test_llm_as_planner_unreadable(inst, answer: str, outcome: Outcome) -> None:  # type: ignore[no-untyped-def]
    result = llm_as_planner(ScriptedBackend([answer])).run(task=inst)
    assert not result.ok and result.outcome is outcome
    assert result.failed_stage == "llm_planning"


def test_llm_as_planner_invalid_plan(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    bad = [*good_plan[:1], "(goto robot hallway garage)", *good_plan[1:]]
    result = llm_as_planner(ScriptedBackend([fenced(bad)])).run(task=inst)
    assert not result.ok and result.outcome is Outcome.INVALID_PLAN
    plan, validation = final_plan(result)
    assert plan is not None and plan.to_strings() == bad
    assert validation is not None and not validation.valid and validation.failed_step == 1


# -- LLM+P -------------------------------------------------------------------


def test_llm_plus_p_success(inst) -> None:  # type: ignore[no-untyped-def]
    # A correct problem (every object of it grounded in the scene); the relevant
    # items only, so that the undecomposed problem is planned quickly.
    answer = "```pddl\n" + to_pddl(inst.problem()) + "\n```"
    llm = ScriptedBackend({"problem_generation": answer})
    result = llm_plus_p(llm).run(task=inst)
    assert result.ok, result.error
    assert result.validation.valid and len(result.plan) > 0
    prompt = result.trace.llm_calls[0]["messages"][-1]["content"]
    assert "towel" in prompt  # the unpruned scene graph went to the prompt
    assert result.trace.stage("goal_decomposition").status == "ok"


def test_llm_plus_p_hallucinated_object(inst) -> None:  # type: ignore[no-untyped-def]
    answer = to_pddl(inst.problem()).replace("clothes - item", "clothes unicorn - item")
    result = llm_plus_p(ScriptedBackend({"problem_generation": answer})).run(task=inst)
    assert not result.ok and result.outcome is Outcome.HALLUCINATED_OBJECT
    assert result.failed_stage == "problem_generation"
    assert len(result.trace.llm_calls) == 1  # no repair by default


def test_llm_plus_p_planner_timeout(inst) -> None:  # type: ignore[no-untyped-def]
    # The whole house needs about 2,700 expansions; a budget of 100 cuts the search
    # off on any machine, fast or slow (a limit in seconds would not).
    answer = to_pddl(inst.problem(prune=False))
    llm = ScriptedBackend({"problem_generation": answer})
    planner = NativePlanner(node_limit=100)
    result = llm_plus_p(llm, time_limit=None, planner=planner).run(task=inst)
    assert not result.ok and result.outcome is Outcome.PLANNER_TIMEOUT
    partial = result.artifacts["autoregressive_planning_partial"]
    (record,) = partial.planning_records
    assert record.status == "memory_limit" and record.expanded == 100
    assert "expansion limit of 100" in (result.error or "")
    assert result.plan is None or len(result.plan) == 0


# -- LLM-GenPlan -------------------------------------------------------------


def program(body: str) -> str:
    return "```python\n" + body + "\n```"


def genplan_llm(*programs: str) -> ScriptedBackend:
    return ScriptedBackend(
        {
            "genplan_summary": "A robot moves between rooms and washes clothes.",
            "genplan_strategy": "Fetch the clothes and detergent, wash, bring them back.",
            "genplan_program": list(programs),
        }
    )


def plan_program(plan: list[str]) -> str:
    # Uses its inputs: checks the goal and the robot's start before returning the plan.
    return program(
        f"PLAN = {plan!r}\n"
        "def get_plan(objects, init, goal):\n"
        "    assert objects['robot'] == 'agent'\n"
        "    assert ('agent_at', 'robot', 'living_room') in init\n"
        "    assert ('item_clean', 'clothes') in goal\n"
        "    return list(PLAN)\n"
    )


def test_genplan_inputs_format(inst) -> None:  # type: ignore[no-untyped-def]
    data = genplan_inputs(inst.domain, inst.problem())
    assert data["objects"]["robot"] == "agent" and data["objects"]["closet"] == "room"
    assert ["neighbor", "closet", "bedroom_2"] in data["init"]
    assert data["goal"] == [["item_clean", "clothes"], ["item_at", "clothes", "bedroom_1"]]
    assert (
        extract_program("text\n```python\ndef get_plan(o, i, g):\n    return []\n```") is not None
    )
    assert extract_program("no code here") is None


def test_genplan_fix_round_recovers(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    crash = program("def get_plan(objects, init, goal):\n    return objects['nothing']\n")
    llm = genplan_llm(crash, plan_program(good_plan))
    result = llm_genplan(llm, time_limit=3).run(task=inst)
    assert result.ok, result.error
    assert result.plan.to_strings() == good_plan
    rounds = result.artifacts["genplan_rounds"]
    assert [r["outcome"] for r in rounds] == ["genplan_exception", "success"]
    fix_prompt = result.trace.llm_calls[-1]["messages"][-1]["content"]
    assert "KeyError" in fix_prompt and "program.py" in fix_prompt
    # The three prompts form one conversation.
    roles = [m["role"] for m in result.trace.llm_calls[2]["messages"]]
    assert roles.count("assistant") == 2


@pytest.mark.parametrize(
    ("body", "outcome"),
    [
        ("def get_plan(objects, init, goal):\n    return 1 / 0\n", Outcome.GENPLAN_EXCEPTION),
        (
            "def get_plan(objects, init, goal):\n    return 'goto robot a b'\n",
            Outcome.OUTPUT_NOT_PLAN,
        ),
        ("def get_plan(objects, init, goal):\n    return [1, 2]\n", Outcome.OUTPUT_NOT_PLAN),
        (
            "def get_plan(objects, init, goal):\n    return (s for s in [])\n",
            Outcome.OUTPUT_NOT_PLAN,
        ),
        (
            "def get_plan(objects, init, goal):\n    return ['(goto robot living_room garage)']\n",
            Outcome.INVALID_PLAN,
        ),
    ],
)
def test_genplan_outcomes(inst, body: str, outcome: Outcome) -> None:  # type: ignore[no-untyped-def]
    result = llm_genplan(genplan_llm(program(body)), max_fix_rounds=0, time_limit=3).run(task=inst)
    assert not result.ok and result.outcome is outcome
    assert result.failed_stage == "genplan_program"
    partial = result.artifacts["genplan_program_partial"]
    assert partial.genplan_rounds[-1]["outcome"] == outcome.value


def test_genplan_timeout_after_all_fix_rounds(inst) -> None:  # type: ignore[no-untyped-def]
    loop = program("def get_plan(objects, init, goal):\n    while True:\n        pass\n")
    result = llm_genplan(genplan_llm(loop, loop), max_fix_rounds=1, time_limit=0.5).run(task=inst)
    assert not result.ok and result.outcome is Outcome.GENPLAN_TIMEOUT
    assert len(result.artifacts["genplan_program_partial"].genplan_rounds) == 2
    assert len(result.trace.stage("genplan_program").llm_calls) == 2


def test_genplan_answer_without_code(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    llm = genplan_llm("I would search the state space.", plan_program(good_plan))
    result = llm_genplan(llm, time_limit=3).run(task=inst)
    assert result.ok
    assert result.artifacts["genplan_rounds"][0]["outcome"] == "parse_error"


# -- SayPlan -----------------------------------------------------------------


def test_parse_command() -> None:
    assert parse_command('{"command": "expand", "room": "kitchen"}') == ("expand", "kitchen")
    assert parse_command("expand(closet)") == ("expand", "closet")
    assert parse_command("contract bedroom_1") == ("contract", "bedroom_1")
    assert parse_command("done") == ("done", None)
    assert parse_command("let me think") is None


def test_sayplan_search_and_replanning_recovers(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    search = [
        "expand(closet)",
        "expand(atlantis)",  # unknown room: feedback, no change
        "expand utility_room",
        '{"command": "expand", "room": "garage"}',
        "contract(garage)",
        "hmm",  # unreadable
        "expand(bedroom_1)",
        "done",
    ]
    wrong_move = ["(goto robot living_room bathroom)", *good_plan[1:]]
    llm = ScriptedBackend(
        {"semantic_search": search, "iterative_replanning": [fenced(wrong_move), fenced(good_plan)]}
    )
    result = sayplan(llm).run(task=inst)
    assert result.ok, result.error
    assert result.artifacts["expanded_rooms"] == ["utility_room", "bedroom_1", "closet"]
    assert result.artifacts["search_steps"] == len(search)
    explored = result.artifacts["explored_scene"]
    assert "clothes" in explored.item_names() and "towel" not in explored.item_names()
    calls = result.trace.stage("semantic_search").llm_calls
    assert "There is no room called atlantis" in calls[2]["messages"][-1]["content"]
    rounds = result.artifacts["replanning_rounds"]
    assert [r["outcome"] for r in rounds] == ["invalid_plan", "success"]
    assert rounds[0]["feedback"] == (
        "step 1 (goto robot living_room bathroom) cannot be done: "
        "cannot go from living_room to bathroom: they are not neighbours"
    )
    replan_prompt = result.trace.stage("iterative_replanning").llm_calls[1]["messages"][-1]
    assert "they are not neighbours" in replan_prompt["content"]
    plan_prompt = result.trace.stage("iterative_replanning").llm_calls[0]["messages"][-1]
    assert "laundry_basket" in plan_prompt["content"] and "towel" not in plan_prompt["content"]


def test_sayplan_search_budget_and_failure(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    wrong = [*good_plan[:-1]]  # stops before dropping the clothes in bedroom_1
    llm = ScriptedBackend(
        {"semantic_search": "expand(closet)", "iterative_replanning": fenced(wrong)}
    )
    result = sayplan(llm, max_steps=3, max_replans=2).run(task=inst)
    assert not result.ok and result.outcome is Outcome.INVALID_PLAN
    assert result.artifacts["search_steps"] == 3
    assert any("budget" in e for e in result.trace.stage("semantic_search").events)
    partial = result.artifacts["iterative_replanning_partial"]
    assert len(partial.replanning_rounds) == 3
    assert "clothes is not in bedroom_1" in partial.replanning_rounds[0]["feedback"]
    plan, validation = final_plan(result)
    assert plan is not None and plan.to_strings() == wrong and not validation.valid


def test_explain_failure_item_elsewhere(inst, good_plan) -> None:  # type: ignore[no-untyped-def]
    problem = inst.problem(prune=False)
    plan = Plan.from_strings(["(pick robot towel living_room)"])
    report = validate(inst.domain, problem, plan)
    text = explain_failure(inst.domain, problem, plan, report, inst.mapping)
    assert "towel is not in living_room (it is in bathroom)" in text
    plan = Plan.from_strings(["(goto robot kitchen hallway)"])
    report = validate(inst.domain, problem, plan)
    text = explain_failure(inst.domain, problem, plan, report, inst.mapping)
    assert "robot is not in kitchen (it is in living_room)" in text
