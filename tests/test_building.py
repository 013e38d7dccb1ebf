"""Building-scale scene graphs: the generator, and work that grows with the task, not the building.

No timings: the work counters (relevance bindings, kept objects, ground
actions, prompt tokens) are compared over 2, 4 and 8 copies of a house.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from delta import datasets
from delta.cli import main
from delta.datasets.building import make_building
from delta.errors import DatasetError, LLMError, PipelineError
from delta.llm import ScriptedBackend
from delta.llm.base import Message
from delta.pddl.writer import to_pddl
from delta.pipeline import Pipeline
from delta.planning.grounding import ground
from delta.scene import SceneGraph, compile_problem, count_tokens, load_scene
from delta.scene.mapping import AttributeMapping
from delta.stages import AutoDecomposition, SceneGraphPruning, StageContext
from delta.stages.relevance import relevant_objects

COPIES = (2, 4, 8)


@pytest.fixture(scope="module")
def house() -> SceneGraph:
    return datasets.load_scene("cloverdale")


def _grows_linearly(values: Sequence[float], copies: Sequence[int] = COPIES) -> bool:
    """Doubling the copies at most doubles (plus a tenth) the value: no quadratic growth."""
    return all(
        b <= a * (c2 / c1) * 1.1
        for (a, c1), (b, c2) in zip(zip(values, copies), zip(values[1:], copies[1:]))
    )


# -- the generator -------------------------------------------------------------


def test_copy_zero_is_the_template(house: SceneGraph) -> None:
    one = make_building(house, 1)
    assert one.rooms == house.rooms and one.agent == house.agent
    assert one.name == "cloverdale_x1"


def test_copies_are_suffixed_and_chained(house: SceneGraph) -> None:
    b = make_building(house, 3)
    n, m = len(house.rooms), len(house.item_names())
    assert len(b.rooms) == 3 * n and len(b.item_names()) == 3 * m
    first = house.rooms[0].name
    assert b.has_room(f"{first}_c2") and b.has_item("mop_c1") and b.has_item("mop")
    # copy k's first room is joined to copy k-1's, both ways
    assert f"{first}_c1" in b.room(first).neighbors
    assert {first, f"{first}_c2"} <= set(b.room(f"{first}_c1").neighbors)
    assert b.distance(first, f"{first}_c2") == 2
    # an explicit kind is kept, a kind taken from the name follows it (a distractor)
    assert b.item("sink_1_c1").category == "sink"
    assert b.item("mop_c1").category == "mop_c1"
    # contents are copied with their containers
    assert b.locate("cola_can_c2").containers == ("coffee_table_c2",)


def test_copies_must_be_positive(house: SceneGraph) -> None:
    with pytest.raises(DatasetError, match="at least 1"):
        make_building(house, 0)


def test_cli_writes_a_building(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b.json"
    code = main(["datasets", "building", "--template", "cloverdale", "--copies", "3",
                 "--out", str(out), "--format", "delta"])  # fmt: skip
    assert code == 0
    assert "30 rooms, 129 items" in capsys.readouterr().out
    scene = load_scene(out)
    assert len(scene.rooms) == 30
    assert json.loads(out.read_text())["format"] == "delta-scene"


def test_cli_reads_a_scene_file_as_template(tmp_path: Path) -> None:
    one = tmp_path / "one.json"
    assert main(["datasets", "building", "--template", "ashgrove", "--copies", "1",
                 "--out", str(one)]) == 0  # fmt: skip
    two = tmp_path / "two.json"
    assert main(["datasets", "building", "--template", str(one), "--copies", "2",
                 "--out", str(two)]) == 0  # fmt: skip
    assert len(load_scene(two).rooms) == 2 * len(datasets.load_scene("ashgrove").rooms)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--template", "cloverdale", "--copies", "0"], "at least 1"),
        (["--template", "no_such_house", "--copies", "2"], "no_such_house"),
    ],
)
def test_cli_bad_input_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    code = main(["datasets", "building", *args, "--out", str(tmp_path / "b.json")])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "b.json").exists()


def test_cli_unwritable_out_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "no_such_folder" / "b.json"
    code = main(["datasets", "building", "--template", "cloverdale", "--copies", "2",
                 "--out", str(out)])  # fmt: skip
    assert code == 2
    assert "cannot write the building" in capsys.readouterr().err


# -- work that does not grow with the building -------------------------------------


def _offline_counters(house: SceneGraph, task: str, copies: int) -> dict[str, Any]:
    scene = make_building(house, copies)
    inst = datasets.load(scene=scene, task=task)
    problem = compile_problem(scene, inst.domain, inst.goal, inst.mapping)
    rel = relevant_objects(inst.domain, problem, scene.item_names())
    front = Pipeline(Pipeline.offline().stages[:3]).run(task=inst)
    assert front.ok, front.error
    pruned = front["pruned_scene"]
    record = front.trace.stage("scene_graph_pruning")
    assert record is not None
    tokens = [
        tuple(int(x) for x in m.groups())
        for e in record.events
        if (m := re.search(r"prompt tokens (\d+) -> (\d+)", e))
    ]
    return {
        "work": rel.work,
        "objects": len(rel.objects),
        "lifted": rel.lifted,
        "kept_items": len(pruned.item_names()),
        "kept_rooms": len(pruned.rooms),
        "ground_actions": len(ground(inst.domain, front["problem"]).operators),
        "tokens_before": tokens[0][0],
        "tokens_after": tokens[0][1],
    }


def test_pc_work_does_not_grow_with_the_building(house: SceneGraph) -> None:
    rows = [_offline_counters(house, "pc", c) for c in (1, *COPIES)]
    assert all(r["lifted"] for r in rows)
    one = rows[0]
    for r in rows[1:]:
        # the same items, rooms and ground actions as one house: the copies are distractors
        for key in ("objects", "kept_items", "kept_rooms", "ground_actions", "tokens_after"):
            assert r[key] == one[key], key
    assert _grows_linearly([r["work"] for r in rows[1:]])
    before = [r["tokens_before"] for r in rows[1:]]
    assert _grows_linearly(before) and before[0] < before[1] < before[2]


def test_cleaning_work_grows_linearly(house: SceneGraph) -> None:
    """The cleaning goal takes every copy's rubbish: what is kept grows, linearly."""
    rows = {c: _offline_counters(house, "cleaning", c) for c in (1, *COPIES)}
    per_copy = rows[2]["objects"] - rows[1]["objects"]
    assert per_copy > 0
    for c in COPIES:
        assert rows[c]["objects"] == rows[1]["objects"] + (c - 1) * per_copy
        assert rows[c]["kept_rooms"] < len(house.rooms) * c  # dead ends without rubbish go
    assert _grows_linearly([rows[c]["work"] for c in COPIES])
    assert _grows_linearly([rows[c]["kept_items"] for c in COPIES])


def test_pc_plan_at_eight_copies_is_one_copys(house: SceneGraph) -> None:
    plans = []
    for copies in (1, 8):
        inst = datasets.load(scene=make_building(house, copies), task="pc")
        result = Pipeline.offline().run(task=inst)
        assert result.ok and result.valid and result.plan is not None, result.error
        plans.append(result.plan)
    assert plans[0].to_text() == plans[1].to_text()
    assert len(plans[0]) == 51


# -- the LLM pruning stage under a prompt budget --------------------------------------


def _scripted_pruning(
    scene: SceneGraph, relevant: set[str], budget: int | None
) -> tuple[Any, list[int]]:
    """The pruning stage with a script that answers like a good model; prompt sizes seen."""
    rooms = {scene.locate(n).room for n in relevant} | {"living_room"}
    sizes: list[int] = []

    def script(messages: Sequence[Message], stage: str | None, attempt: int) -> str:
        sizes.append(sum(count_tokens(m.content) for m in messages))
        text = messages[-1].content
        if "items hidden" in text:  # the rooms step
            shown = set(re.findall(r"^  ([a-z0-9_]+): ", text, re.M))
            return "```json\n" + json.dumps(sorted(rooms & shown)) + "\n```"
        names = set(re.findall(r"([a-z0-9_]+): \{", text))
        return "```json\n" + json.dumps(sorted(relevant & names)) + "\n```"

    stage = SceneGraphPruning(prompt_budget=budget)
    result = Pipeline([stage], llm=ScriptedBackend(script)).run(
        scene=scene, goal="Bring the computer parts to the living room and assemble my_pc there."
    )
    return result, sizes


def test_prompts_stay_under_the_budget_at_1000_rooms(house: SceneGraph) -> None:
    scene = make_building(house, 100)
    assert len(scene.rooms) == 1000
    relevant = set(datasets.load(scene="cloverdale", task="pc").relevant_items)
    budget = 8000
    result, sizes = _scripted_pruning(scene, relevant, budget)
    assert result.ok, result.error
    assert count_tokens(scene.to_prompt_text()) > 10 * budget  # far over it as a whole
    assert max(sizes) <= budget
    assert relevant <= set(result["kept_items"])
    pruned = result["pruned_scene"]
    assert len(pruned.rooms) < 20 and count_tokens(pruned.to_prompt_text()) < budget
    record = result.trace.stage("scene_graph_pruning")
    assert record is not None
    assert any("choosing rooms first" in e for e in record.events)
    # what docs/pipeline.md says: four rooms calls and one items call
    assert sum(e.startswith("rooms part ") for e in record.events) == 4
    assert sum(e.startswith("items part ") for e in record.events) == 1
    assert len(sizes) == 5
    assert sum("prompt of" in e for e in record.events) == len(sizes)
    # every call's prompt size is in the transcript lines of the trace too
    assert all(c.get("prompt_tokens") for c in record.llm_calls)


def test_prompt_tokens_grow_linearly_under_a_budget(house: SceneGraph) -> None:
    relevant = set(datasets.load(scene="cloverdale", task="pc").relevant_items)
    totals, kept = [], []
    for copies in COPIES:
        result, sizes = _scripted_pruning(make_building(house, copies), relevant, 3000)
        assert result.ok and max(sizes) <= 3000
        totals.append(sum(sizes))
        kept.append(sorted(result["kept_items"]))
    assert _grows_linearly(totals)
    assert kept[0] == kept[1] == kept[2]


def test_small_scene_is_one_call_under_the_budget(house: SceneGraph) -> None:
    relevant = set(datasets.load(scene="cloverdale", task="pc").relevant_items)
    result, sizes = _scripted_pruning(house, relevant, 100_000)
    assert result.ok and len(sizes) == 1
    assert result["pruned_scene"].room_names() == house.room_names()  # rooms untouched


def test_a_budget_under_the_fixed_part_of_the_prompt_says_so(house: SceneGraph) -> None:
    with pytest.raises(PipelineError, match=r"fixed part of the prompt .* alone has \d+ tokens"):
        _scripted_pruning(make_building(house, 2), set(), 50)


def test_a_budget_too_small_for_one_room_is_a_configuration_error(house: SceneGraph) -> None:
    scene = make_building(house, 2)
    with pytest.raises(PipelineError) as info:
        _scripted_pruning(scene, set(), 50)
    found = re.search(r"alone has (\d+) tokens", str(info.value))
    assert found is not None
    fixed = int(found.group(1))
    # the fixed part fits, one room does not: the error names the room and what it needs
    with pytest.raises(
        PipelineError, match=r"rooms step's prompt showing room 'foyer' alone has \d+ tokens"
    ) as info:
        _scripted_pruning(scene, set(), fixed + 1)
    assert not isinstance(info.value, LLMError) and "raise the budget" in str(info.value)


def test_run_reports_a_small_budget_as_a_configuration_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    inst = datasets.load(scene="cloverdale", task="pc")
    answers = tmp_path / "answers.json"
    domain = "```pddl\n" + to_pddl(inst.domain) + "\n```"
    answers.write_text(json.dumps({"domain_generation": [domain]}), encoding="utf-8")
    code = main(["run", "--scene", "cloverdale", "--task", "pc",
                 "--model", f"scripted:{answers}", "--prompt-budget", "50"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1  # not 3, the exit code of an LLM error
    assert "LLM error" not in err
    assert "fixed part of the prompt (instructions, goal and domain knowledge)" in err


def test_run_refuses_a_non_positive_budget(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", "--scene", "cloverdale", "--task", "pc", "--prompt-budget", "0"])
    assert code == 2
    assert "--prompt-budget must be >= 1" in capsys.readouterr().err


def test_lookahead_trials_are_bounded_by_the_node_budget() -> None:
    inst = datasets.load(scene="cloverdale", task="pc")
    ctx = StageContext(stage="goal_decomposition")
    out = AutoDecomposition(lookahead_budget=3).run(
        ctx, domain=inst.domain, problem=inst.problem(), task=inst
    )
    found = re.search(r"(\d+) trial sub-plans, (\d+) expanded", " ".join(ctx.events))
    assert found is not None
    calls, expanded = (int(x) for x in found.groups())
    assert calls > 0 and expanded <= calls * 4
    assert any(e.startswith("grounded once:") for e in ctx.events)
    assert len(out.subgoals) == 7  # the orderings do not need the trials


# -- the rooms step: what the goal names stays, neighbours count, nothing is not an answer ------

_PART_ROOMS = re.compile(r"^  ([A-Za-z0-9_]+): \{.*neighbor: \[([^\]]*)\]", re.M)


def _parts_script(
    rooms_answer: Callable[[dict[str, list[str]], int], list[str]],
    items: set[str] = frozenset(),  # type: ignore[assignment]
) -> Callable[[Sequence[Message], str | None, int], str]:
    """A script: ``rooms_answer(shown rooms -> their neighbours, attempt)`` in the rooms step,
    the ``items`` shown in the items step."""

    def script(messages: Sequence[Message], stage: str | None, attempt: int) -> str:
        text = messages[-1].content if attempt == 0 else messages[1].content
        if "items hidden" in text:
            shown = {m.group(1): m.group(2).split(", ") for m in _PART_ROOMS.finditer(text)}
            return json.dumps(rooms_answer(shown, attempt))
        names = set(re.findall(r"([A-Za-z0-9_]+): \{", text))
        return json.dumps(sorted(items & names))

    return script


def _prune(scene: SceneGraph, script: Any, budget: int, goal: str, **inputs: Any) -> Any:
    stage = SceneGraphPruning(prompt_budget=budget)
    return Pipeline([stage], llm=ScriptedBackend(script)).run(scene=scene, goal=goal, **inputs)


_FAR_GOAL = "Tidy up a little."


def test_an_empty_choice_of_rooms_goes_back_for_repair(house: SceneGraph) -> None:
    """Every part answered ``[]``: the last part's answer fails a check and is repaired."""
    scene = make_building(house, 10)
    repaired: list[str] = []

    def rooms(shown: dict[str, list[str]], attempt: int) -> list[str]:
        if attempt == 0:
            return []
        repaired[:] = sorted(shown)[:1]
        return list(repaired)

    result = _prune(scene, _parts_script(rooms), 1500, _FAR_GOAL)
    assert result.ok, result.error
    record = result.trace.stage("scene_graph_pruning")
    assert record is not None
    failed = [a for a in record.attempts if a["failures"]]
    assert len(failed) == 1 and failed[0]["failures"][0]["check"] == "parse_error"
    assert "no room was chosen in any of the" in failed[0]["failures"][0]["message"]
    assert repaired and repaired[0] in result["pruned_scene"].room_names()


def test_no_room_chosen_at_all_fails_the_stage(house: SceneGraph) -> None:
    result = _prune(make_building(house, 10), _parts_script(lambda shown, a: []), 1500, _FAR_GOAL)
    assert not result.ok and result.failed_stage == "scene_graph_pruning"
    assert result.outcome.value == "parse_error"
    assert "no room was chosen" in (result.error or "")


def test_rooms_the_goal_names_are_kept_when_the_answer_leaves_them_out(
    house: SceneGraph,
) -> None:
    scene = make_building(house, 10)
    script = _parts_script(lambda shown, a: sorted({"office"} & set(shown)))
    without = _prune(scene, script, 1500, _FAR_GOAL)
    assert without.ok, without.error
    far = next(r for r in house.room_names() if r not in without["pruned_scene"].room_names())
    goal = f"Tidy up the {far.replace('_', ' ')} a little."
    result = _prune(scene, script, 1500, goal)
    assert result.ok, result.error
    assert far in result["pruned_scene"].room_names()
    record = result.trace.stage("scene_graph_pruning")
    assert record is not None
    assert any(e.startswith("added rooms the goal") and far in e for e in record.events)


def test_rooms_the_mapping_names_are_kept(house: SceneGraph) -> None:
    scene = make_building(house, 10)
    far = "office_c7"
    mapping = AttributeMapping(extra_init=[f"(charger_at {far})"])
    script = _parts_script(lambda shown, a: sorted({"office"} & set(shown)))
    assert far not in _prune(scene, script, 1500, _FAR_GOAL)["pruned_scene"].room_names()
    result = _prune(scene, script, 1500, _FAR_GOAL, mapping=mapping)
    assert result.ok, result.error
    assert far in result["pruned_scene"].room_names()


def test_a_neighbour_shown_in_a_part_may_be_chosen_there(house: SceneGraph) -> None:
    scene = make_building(house, 10)
    picked: list[str] = []

    def rooms(shown: dict[str, list[str]], attempt: int) -> list[str]:
        if picked:
            return []
        outside = sorted({n for ns in shown.values() for n in ns} - set(shown))
        picked.extend(outside[:1])  # a room of another part, shown here as a neighbour
        return list(picked)

    result = _prune(scene, _parts_script(rooms), 1500, _FAR_GOAL)
    assert picked, "no part showed a neighbour from another part"
    assert result.ok, result.error
    assert picked[0] in result["pruned_scene"].room_names()


# -- names are matched without regard to case ---------------------------------------------------


def _mixed_case_scene(*, twin: bool = False) -> SceneGraph:
    thing = {"accessible": True, "affordance": ["pick", "drop"], "state": "free"}
    rooms: dict[str, Any] = {}
    names = ["Kitchen", "Hall", "Garage", "Attic"]
    for k, room in enumerate(names):
        stuff = {f"Thing_{k}_{i}": dict(thing) for i in range(12)}
        rooms[room] = {"items": stuff, "neighbor": [n for n in names if n != room]}
    rooms["Kitchen"]["items"]["Mop"] = dict(thing)
    if twin:
        rooms["Kitchen"]["items"]["mop"] = dict(thing)
    return load_scene(
        {"name": "mixed", "rooms": rooms,
         "agent": {"name": "robot", "position": "Hall", "state": "hand-free"}}
    )  # fmt: skip


def test_mixed_case_items_are_matched_and_spelled_as_in_the_scene() -> None:
    scene = _mixed_case_scene()
    stage = SceneGraphPruning(keep_goal_items=False)
    result = Pipeline([stage], llm=ScriptedBackend(['["mop", "THING_1_3"]'])).run(
        scene=scene, goal="Clean the floor."
    )
    assert result.ok, result.error
    assert result["kept_items"] == ["Mop", "Thing_1_3"]
    assert set(result["pruned_scene"].item_names()) == {"Mop", "Thing_1_3"}


def test_the_goal_names_mixed_case_items_too() -> None:
    result = Pipeline([SceneGraphPruning()], llm=ScriptedBackend(["[]"])).run(
        scene=_mixed_case_scene(), goal="Bring the mop to the hall."
    )
    assert result.ok, result.error
    assert result["kept_items"] == ["Mop"]


def test_mixed_case_rooms_are_matched_in_the_rooms_step() -> None:
    scene = _mixed_case_scene()
    script = _parts_script(lambda shown, a: ["kitchen"], items={"Mop"})
    result = _prune(scene, script, 1200, "Clean the floor.")
    assert result.ok, result.error
    record = result.trace.stage("scene_graph_pruning")
    assert record is not None and any("choosing rooms first" in e for e in record.events)
    assert "Kitchen" in result["pruned_scene"].room_names()
    assert result["kept_items"] == ["Mop"]


def test_a_name_that_matches_two_spellings_goes_back_for_repair() -> None:
    scene = _mixed_case_scene(twin=True)
    llm = ScriptedBackend(['["MOP"]', '["Mop"]'])
    stage = SceneGraphPruning(keep_goal_items=False)
    result = Pipeline([stage], llm=llm).run(scene=scene, goal="Clean the floor.")
    assert result.ok, result.error
    assert result["kept_items"] == ["Mop"]
    record = result.trace.stage("scene_graph_pruning")
    assert record is not None
    (failure,) = record.attempts[0]["failures"]
    assert failure["check"] == "hallucinated_object"
    assert "MOP (Mop or mop)" in failure["message"]
