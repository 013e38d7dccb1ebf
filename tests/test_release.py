"""The DELTA authors' release as a dataset: task files, pairs, problems, sub-goals, CLI.

Two releases are used: the authors' (../shared/reference/delta, skipped where
absent) and a small one written for these tests (tests/data/release_mini) in
the same layout, with what the shared one lacks: a pair without its problem
(compiled from a building-variant scene with assets), unknown keys, a task
whose given sub-goal chain is improved by re-planning.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest
from conftest import REFERENCE, require_shared

from delta.cli import main
from delta.datasets import DatasetWarning, Release, ReleaseTask
from delta.datasets.release import calibrate, paper_figures, release_mapping
from delta.errors import DatasetError, InputError, PDDLError, SceneGraphError
from delta.pddl.model import Atom
from delta.pipeline import Pipeline
from delta.planning.validate import validate
from delta.scene.compile import compile_facts

MINI = Path(__file__).parent / "data" / "release_mini"

#: The pairs of the shared release that have both files (scene graph and problem).
SHARED_PAIRS = [
    ("allensville", "clean"),
    ("parole", "clean"),
    ("allensville", "dining"),
    ("parole", "dining"),
    ("kemblesville", "laundry"),
    ("allensville", "office"),
    ("parole", "office"),
    ("allensville", "pc"),
    ("parole", "pc"),
]


@pytest.fixture(scope="module")
def shared() -> Release:
    return Release(require_shared(REFERENCE))


@pytest.fixture(scope="module")
def mini() -> Release:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Release(MINI)


def _copy_mini(tmp_path: Path) -> Path:
    dst = tmp_path / "release"
    shutil.copytree(MINI, dst)
    return dst


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------- task files


def test_every_key_of_the_authors_task_files_is_read(shared: Release) -> None:
    pc = shared.task("pc")
    assert pc.scenes == ["allensville", "shelbiana", "parole"]
    assert pc.add_obj == ["pc"] and pc.add_act[0].startswith("assemble(")
    assert pc.goal.startswith("Bring the necessary pc items")
    assert pc.gt_cost == {"allensville": 41, "shelbiana": 42, "parole": 47}
    assert pc.item_keep == ["mainboard", "cpu", "ram", "ssd", "gpu", "psu"]
    assert len(pc.subgoal) == len(pc.subgoal_pddl) == 7
    assert pc.env_state[0].startswith("item_is_mainboard(")
    assert pc.extra == {}
    clean = shared.task("clean")
    assert clean.add_obj == []  # null in the file
    # a cost of 0 means the task is not evaluated on that scene
    laundry = shared.task("laundry")
    assert laundry.gt_cost["parole"] == 0 and laundry.gt_length("parole") is None


def test_clean_and_cleaning_name_the_same_task(shared: Release) -> None:
    assert shared.resolve_task("cleaning") == shared.resolve_task("clean") == "clean"
    assert shared.task("cleaning") is shared.task("clean")
    with pytest.raises(DatasetError, match=r"unknown task 'cleen'; did you mean 'clean'"):
        shared.resolve_task("cleen")


def test_unknown_task_keys_warn_and_are_kept(mini: Release) -> None:
    with pytest.warns(DatasetWarning, match=r"fetch.json: unknown key 'difficulty'"):
        task = ReleaseTask.from_file(MINI / "tasks" / "fetch.json")
    assert task.extra == {"difficulty": "easy"}
    assert task.goal == "Bring the laptop to the lobby."


def test_a_task_without_a_goal_is_refused_naming_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "tasks" / "nogoal.json"
    path.parent.mkdir()
    path.write_text(json.dumps({"subgoal_pddl": ["(item_at a b)"], "gt_cost": {"x": 3}}))
    with pytest.raises(DatasetError) as info:
        ReleaseTask.from_file(path)
    d = info.value.first
    assert d is not None and d.file == str(path) and d.path == "goal"
    assert "no goal" in d.message


def test_task_files_with_wrong_types_name_the_key(tmp_path: Path) -> None:
    data = {"goal": "g", "gt_cost": {"a": -1, "b": "7"}, "item_keep": "mop", "subgoal": [1]}
    with pytest.raises(DatasetError) as info:
        ReleaseTask.from_dict(data, name="t", file="t.json")
    paths = {d.path for d in info.value.diagnostics}
    assert paths == {"gt_cost.a", "gt_cost.b", "item_keep", "subgoal[0]"}


# ---------------------------------------------------------------------- pairs and problems


def test_the_shared_release_lists_its_pairs_and_what_is_missing(shared: Release) -> None:
    pairs = shared.pairs()
    assert len(pairs) == 13  # pc, dining, clean, office on three scenes; laundry on one
    ok = {(p.scene, p.task) for p in pairs if p.ok}
    assert ok == set(SHARED_PAIRS)
    missing = [p for p in pairs if not p.ok]
    assert {p.scene for p in missing} == {"shelbiana"}
    assert all("shelbiana.json" in p.missing[0] for p in missing)
    with pytest.raises(DatasetError, match=r"no problems/shelbiana_pc_problem\.pddl"):
        shared.instance("shelbiana", "pc")


@pytest.mark.parametrize(("scene", "task"), SHARED_PAIRS)
def test_compiled_problems_equal_the_authors(shared: Release, scene: str, task: str) -> None:
    """The generic mapping, calibrated on the task's problems, writes the authors' facts."""
    inst = shared.instance(scene, task)
    ref = inst.reference_problem
    assert ref is not None and inst.problem_source == "release"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        facts = set(compile_facts(inst.pruned_scene(), inst.mapping, inst.domain))
    assert {str(a) for a in facts} == {str(a) for a in ref.init}


@pytest.mark.parametrize("task", ["office", "dining"])
def test_calibration_from_one_scene_carries_to_another(shared: Release, task: str) -> None:
    """Leave one out: the quirks learnt on Allensville reproduce Parole's problem."""
    from delta.pddl.parser import parse_problem

    t = shared.task(task)
    domain = shared.domain(task)
    train = shared.scene("allensville").prune(t.item_keep)
    ref_train = parse_problem(shared.problem_file("allensville", task), domain)
    cal = calibrate(domain, [(train, ref_train, release_mapping(domain, train, t))], task=task)
    assert cal.exclude and cal.notes
    test = shared.scene("parole").prune(t.item_keep)
    ref_test = parse_problem(shared.problem_file("parole", task), domain)
    mapping = cal.apply(release_mapping(domain, test, t))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        facts = set(compile_facts(test, mapping, domain))
    assert facts == set(ref_test.init)


def test_a_subgoal_naming_an_undeclared_object_is_read_as_the_only_one_of_its_kind(
    shared: Release,
) -> None:
    inst = shared.instance("parole", "pc")
    with pytest.warns(DatasetWarning, match=r"subgoal_pddl\[6\] names 'pc_1'.*read as 'my_pc'"):
        goals = inst.subgoals.goals
    assert goals[-1] == Atom("pc_assembled", ("my_pc",))
    assert inst.subgoals.accumulate


def test_the_goal_of_a_compiled_problem_is_the_conjunction_of_the_subgoals(mini: Release) -> None:
    inst = mini.instance("office_building", "fetch")
    assert inst.problem_source == "compiled" and inst.reference_problem is None
    problem = inst.problem()
    assert problem.goal == Atom("item_at", ("laptop", "lobby"))
    assert {o.name for o in problem.objects} >= {"robot", "laptop", "desk_201", "lobby"}
    # the building variant: the laptop lies on its desk, and the hand-free default holds
    assert Atom("item_on", ("laptop", "desk_201")) in problem.init
    assert Atom("agent_free", ("robot",)) in problem.init


def test_an_added_object_is_named_as_the_task_names_it(shared: Release) -> None:
    pc = shared.task("pc")
    domain = shared.domain("pc")
    mapping = release_mapping(domain, shared.scene("allensville"), pc)
    assert mapping.extra_objects == {"my_pc": "pc"}
    assert mapping.agent_holding == "agent_has_item" and mapping.agent_loaded == "agent_loaded"


def test_paper_figures_are_carried() -> None:
    fig = paper_figures("cleaning", "parole")
    assert fig is not None and fig["gt_length"] == 41 and fig["paper_length"] == 45
    assert paper_figures("laundry", "kemblesville") is None


def test_a_problem_for_another_domain_is_refused(tmp_path: Path) -> None:
    root = _copy_mini(tmp_path)
    (root / "problems" / "corridor_tidy_problem.pddl").write_text(
        "(define (problem p) (:domain fetch) (:objects robot - agent) (:init) (:goal (and)))"
    )
    with pytest.raises(PDDLError) as info:
        Release(root).instance("corridor", "tidy").problem()
    assert info.value.file is not None and info.value.file.endswith("corridor_tidy_problem.pddl")


def test_a_scene_naming_a_room_that_does_not_exist_is_refused(tmp_path: Path) -> None:
    root = _copy_mini(tmp_path)
    path = root / "scenes" / "corridor.json"
    data = json.loads(path.read_text())
    data["rooms"]["room_e"]["neighbor"].append("attic")
    path.write_text(json.dumps(data))
    with pytest.raises(SceneGraphError) as info:
        Release(root).scene("corridor")
    d = info.value.first
    assert d is not None and d.path == "rooms.room_e.neighbor[1]" and d.text == "attic"


# ---------------------------------------------------------------------- planning


@pytest.mark.parametrize(("scene", "task"), SHARED_PAIRS)
def test_reference_pipeline_plans_each_shared_pair_validly_at_gt(
    shared: Release, scene: str, task: str
) -> None:
    inst = shared.instance(scene, task)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = Pipeline.reference().run(task=inst)
    assert result.ok and result.valid and result.plan is not None
    ref = inst.reference_problem
    assert ref is not None and validate(inst.domain, ref, result.plan).valid
    paper = inst.paper
    bound = paper["paper_length"] if paper else inst.gt_length
    assert bound is not None and len(result.plan) <= bound
    assert len(result.plan) == inst.gt_length  # all nine reach the optimum
    a = result.artifacts
    assert a["decomposition"] in ("given", "reordered", "improved")
    # every search counts: the given chain, the order search's trials, the windows
    searches = a["search_expanded"] + a["improve_expanded"]
    if a["decomposition"] == "given":
        assert a["expanded"] == a["chain_expanded"] + searches
    else:
        assert a["expanded"] > searches


def test_parole_clean_is_reordered_to_gt(shared: Release) -> None:
    """The authors' order chains to 43 steps; GT is 41."""
    inst = shared.instance("parole", "clean")
    given = Pipeline.reference(order="given", improve=False).run(task=inst)
    assert given.valid and len(given.plan) == 43 and given["decomposition"] == "given"
    best = Pipeline.reference().run(task=inst)
    assert best.valid and len(best.plan) == 41 and best["decomposition"] == "reordered"
    assert best["given_cost"] == 43
    order = best["order"]
    assert sorted(order) == sorted(set(order)) and order != list(range(len(order)))
    # the records describe the final chain: one per sub-plan, lengths adding up
    records = best["planning_records"]
    assert sum(r.length for r in records) == 41 == sum(len(p) for p in best["subplans"])
    assert len(best["subproblems"]) == len(records)


def test_a_chain_that_no_order_fixes_is_improved_by_replanning_a_window(mini: Release) -> None:
    """Throwing the wrapper into the nearer bin strands the robot: 10 steps, GT 8."""
    inst = mini.instance("corridor", "tidy")
    given = Pipeline.reference(order="given", improve=False).run(task=inst)
    assert given.valid and len(given.plan) == 10
    reordered = Pipeline.reference(improve=False).run(task=inst)
    assert len(reordered.plan) == 10 and reordered["decomposition"] == "given"
    best = Pipeline.reference().run(task=inst)
    assert best.valid and len(best.plan) == 8 == inst.gt_length
    assert best["decomposition"] == "improved"
    assert any("plan improvement: 1 window(s) re-planned, cost 10 -> 8" in n for n in best["notes"])
    (record,) = best["planning_records"]
    assert record.goal.startswith("re-planned window: ") and record.length == 8


def test_order_search_and_improvement_budgets_bound_the_work(shared: Release) -> None:
    inst = shared.instance("parole", "clean")
    result = Pipeline.reference(order_budget=300, improve_budget=200).run(task=inst)
    assert result.valid
    assert result["search_expanded"] <= 300 + 500  # the budget, plus at most one trial's own
    assert result["improve_expanded"] <= 200 + 2000


# ---------------------------------------------------------------------- commands


def test_delta_run_data_plans_offline_with_the_tables_plan(
    shared: Release, capsys: pytest.CaptureFixture[str]
) -> None:
    data = str(REFERENCE)
    code, out, _ = _run(capsys, "run", "--data", data, "--scene", "parole", "--task", "cleaning")
    assert code == 0
    assert "problem: the authors' (" in out and "parole_clean_problem.pddl" in out
    assert "decomposition: reordered (the authors' order gives 43)" in out
    assert "ground truth (gt_cost): 41, the paper's DELTA: 45" in out
    code, out, _ = _run(
        capsys, "run", "--data", data, "--scene", "parole", "--task", "clean", "--json"
    )
    d = json.loads(out)
    assert code == 0 and d["valid"] and d["length"] == 41 and d["problem_source"] == "release"
    assert d["gt_length"] == 41 and d["paper_length"] == 45 and d["decomposition"] == "reordered"
    # the same plan as Table III's row
    from delta.evaluation.table3 import reproduce_table3

    table = reproduce_table3(shared, tasks=["clean"], scenes=["parole"], undecomposed=False)
    (row,) = table.rows
    assert row.plan == d["plan"]


def test_delta_run_data_says_when_the_problem_is_compiled(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out, _ = _run(
        capsys, "run", "--data", str(MINI), "--scene", "office_building", "--task", "fetch"
    )
    assert code == 0
    assert "problem: compiled from the scene graph" in out
    assert "has no problems/office_building_fetch_problem.pddl" in out
    assert "plan (8 steps, valid)" in out


def test_bad_release_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = _copy_mini(tmp_path)
    (root / "tasks" / "tidy.json").write_text(json.dumps({"scene": ["corridor"]}))
    out_dir = tmp_path / "run"
    code, out, err = _run(
        capsys,
        "run",
        "--data",
        str(root),
        "--scene",
        "corridor",
        "--task",
        "tidy",
        "--out",
        str(out_dir),
    )
    assert code == 2 and not out_dir.exists() and out == ""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "tidy.json" in lines[0] and "goal" in lines[0]
    code, _, err = _run(capsys, "reproduce", "table3", "--data", str(tmp_path / "nowhere"))
    assert code == 2 and "not a folder" in err


def test_datasets_data_lists_and_shows_pairs(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "datasets", "--data", str(MINI), "list", "--json")
    d = json.loads(out)
    assert code == 0
    assert {(p["scene"], p["task"], p["problem"]) for p in d["pairs"]} == {
        ("corridor", "tidy", "release"),
        ("office_building", "fetch", "compiled"),
    }
    assert {t["name"]: t["unknown_keys"] for t in d["tasks"]}["fetch"] == ["difficulty"]
    code, out, _ = _run(
        capsys, "datasets", "show", "--data", str(MINI), "office_building", "fetch", "--problem"
    )
    assert code == 0 and "problem: compiled" in out and "(item_on laptop desk_201)" in out


def test_reproduce_table3_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "t3"
    code, out, _ = _run(
        capsys,
        "reproduce",
        "table3",
        "--data",
        str(MINI),
        "--json",
        "--time-limit",
        "30",
        "--out",
        str(out_dir),
    )
    assert code == 0
    d = json.loads(out)
    keys = {
        "scene",
        "task",
        "gt_length",
        "paper_length",
        "length",
        "valid",
        "plan",
        "decomposition",
        "expanded",
        "time_s",
        "undecomposed",
    }
    rows = {(r["scene"], r["task"]): r for r in d["rows"]}
    assert set(rows) == {("corridor", "tidy"), ("office_building", "fetch")}
    for r in rows.values():
        assert keys <= set(r)
        assert r["valid"] is True and r["length"] == r["gt_length"] == len(r["plan"])
        assert set(r["undecomposed"]) >= {"status", "length", "expanded", "time_s"}
        assert r["undecomposed"]["length"] == r["gt_length"]  # tiny tasks: solved undecomposed
    assert rows[("corridor", "tidy")]["decomposition"] == "improved"
    assert d["summary"]["valid"] == 2 and d["summary"]["at_gt"] == 2
    # the files: the table, the page and IPC plan files the validator reads back
    assert json.loads((out_dir / "table3.json").read_text())["rows"]
    page = (out_dir / "table3.md").read_text()
    assert "| corridor tidy | 8 | - | 8 | yes | improved |" in page
    from delta.planning.plan import read_plan

    plan = read_plan(out_dir / "plans" / "corridor_tidy.plan")
    inst = Release(MINI).instance("corridor", "tidy")
    assert validate(inst.domain, inst.problem(), plan).valid


def test_reproduce_table3_on_one_pair_per_task_of_the_shared_release(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """CI's run of the paper's table: every task once, the undecomposed search cut short."""
    require_shared(REFERENCE)
    code, out, _ = _run(
        capsys,
        "reproduce",
        "table3",
        "--data",
        str(REFERENCE),
        "--scenes",
        "parole,kemblesville",
        "--time-limit",
        "2",
        "--json",
    )
    assert code == 0
    rows = json.loads(out)["rows"]
    assert {r["task"] for r in rows} == {"pc", "dining", "clean", "office", "laundry"}
    for r in rows:
        assert r["valid"] is True, r
        bound = r["paper_length"] if r["paper_length"] is not None else r["gt_length"]
        assert r["length"] <= bound, r
        assert r["length"] == r["gt_length"], r
        und = r["undecomposed"]
        assert und["status"] in ("solved_optimally", "timeout")
        if und["status"] == "solved_optimally":
            assert und["length"] == r["gt_length"]


def test_reproduce_lists_missing_pairs_as_rows(shared: Release) -> None:
    from delta.evaluation.table3 import reproduce_table3

    table = reproduce_table3(shared, scenes=["shelbiana"], undecomposed=False)
    assert len(table.rows) == 4
    for row in table.rows:
        assert row.status == "missing" and row.length is None
        assert "shelbiana.json" in (row.reason or "")
        assert row.paper_length is not None and row.gt_length is not None


def test_eval_runs_on_a_release(tmp_path: Path) -> None:
    from delta.evaluation import run_experiment

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run_experiment(
            methods=["delta"], data=MINI, trials=1, out=tmp_path / "study", time_limit=30
        )
    recs = {(r["domain"], r["scene"]): r for r in result.records}
    assert set(recs) == {("tidy", "corridor"), ("fetch", "office_building")}
    assert all(r["outcome"] == "success" for r in recs.values()), recs
    assert json.loads((tmp_path / "study" / "experiment.json").read_text())["data"] == str(MINI)


def test_input_errors_are_typed() -> None:
    assert issubclass(DatasetError, InputError)


def test_llm_stages_get_the_task_files_knowledge(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With --model, add_act, env_state and add_obj reach the prompts; the plan is checked
    against the authors' problem too."""
    ref = require_shared(REFERENCE)
    task = json.loads((ref / "tasks" / "pc.json").read_text())
    subgoals = [{"subgoal": nl, "pddl": pddl.replace("pc_1", "my_pc")}
                for nl, pddl in zip(task["subgoal"], task["subgoal_pddl"])]  # fmt: skip
    answers = {
        "domain_generation": (ref / "domains" / "pc_domain.pddl").read_text(),
        "scene_graph_pruning": json.dumps(task["item_keep"]),
        "problem_generation": (ref / "problems" / "parole_pc_problem.pddl").read_text(),
        "goal_decomposition": json.dumps(subgoals),
    }
    script = tmp_path / "answers.json"
    script.write_text(json.dumps(answers))
    out_dir = tmp_path / "run"
    argv = ["run", "--data", str(ref), "--scene", "parole", "--task", "pc"]
    code, out, _ = _run(capsys, *argv, "--model", f"scripted:{script}", "--out", str(out_dir))
    assert code == 0, out
    assert "against the authors' domain and problem: valid" in out
    calls = [json.loads(line) for line in (out_dir / "transcript.jsonl").read_text().splitlines()]
    by_stage = {c["stage"]: json.dumps(c["messages"]) for c in calls}
    domain_prompt = by_stage["domain_generation"]
    assert "assemble(<agent>, <room>, <item_1>" in domain_prompt  # add_act
    assert "item_is_mainboard(<item>): <item> is mainboard." in domain_prompt  # env_state
    assert "Object types besides agent, room and item: pc" in domain_prompt  # add_obj
    assert "my_pc (a pc)" in by_stage["problem_generation"]  # the added object, by name
    code, out, _ = _run(capsys, *argv, "--model", f"scripted:{script}", "--json")
    d = json.loads(out)
    assert d["reference_valid"] is True and d["problem_source"] == "llm" and d["valid"]
