"""``delta run``: output, JSON, run directory, undecomposed comparison and exit codes."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from conftest import REFERENCE, require_shared

from delta.cli import main
from delta.datasets import DATA_DIR, load
from delta.errors import LLMServiceError
from delta.llm import ScriptedBackend
from delta.pddl.writer import to_pddl

STAGES = [
    "domain_generation",
    "scene_graph_pruning",
    "problem_generation",
    "goal_decomposition",
    "autoregressive_planning",
]


@pytest.fixture(autouse=True)
def _fresh_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """User tasks, domains and scenes registered by a run do not leak into other tests."""
    import delta.datasets

    monkeypatch.setattr(delta.datasets, "_DEFAULT", delta.datasets.Registry())


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["run", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, Any]]:
    code, out, _ = _run(capsys, *argv, "--json")
    return code, json.loads(out)


def _truth(scene: str, task: str) -> dict[str, str]:
    inst = load(scene=scene, task=task)
    return {
        "domain_generation": to_pddl(inst.domain),
        "scene_graph_pruning": json.dumps(inst.relevant_items),
        "problem_generation": to_pddl(inst.problem()),
        "goal_decomposition": json.dumps(
            [{"subgoal": sg.nl, "pddl": sg.pddl} for sg in inst.subgoals]
        ),
    }


def test_main_job_prints_stages_then_the_plan(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "--scene", "cloverdale", "--task", "cleaning")
    assert code == 0
    stage_lines = re.findall(r"^\[\s*(\w+)\] (\w+)", out, re.MULTILINE)
    assert stage_lines == [("ok", s) for s in STAGES]
    m = re.search(r"^plan \((\d+) steps, valid\):$", out, re.MULTILINE)
    assert m is not None
    n = int(m.group(1))
    steps = re.findall(r"^\s+\d+\. \(", out, re.MULTILINE)
    assert len(steps) == n
    summary = re.search(
        r"decomposed \((\d+) sub-goals\): length (\d+), cost \d+, planning time [\d.]+ s, "
        r"expanded (\d+)",
        out,
    )
    assert summary is not None and int(summary.group(2)) == n and int(summary.group(3)) > 0


def test_json_output(capsys: pytest.CaptureFixture[str]) -> None:
    code, d = _json(capsys, "--scene", "cloverdale", "--task", "cleaning")
    assert code == 0
    assert {
        "status",
        "plan",
        "length",
        "cost",
        "valid",
        "subgoals",
        "planning_time",
        "expanded",
        "stages",
    } <= set(d)
    assert d["status"] == "success" and d["valid"] is True
    assert d["length"] == len(d["plan"]) == d["cost"]
    assert [s["name"] for s in d["stages"]] == STAGES
    assert all(s["status"] == "ok" for s in d["stages"])
    assert d["subgoals"] and all(set(sg) == {"nl", "pddl"} for sg in d["subgoals"])
    assert d["planning_time"] > 0 and d["expanded"] > 0
    assert "undecomposed" not in d


def test_compare_undecomposed_falls_back_to_anytime_search(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # The undecomposed pc task needs over a million expansions: no machine solves it
    # optimally in 0.5 s, so the baseline's anytime search gives a plan instead.
    argv = ("--scene", "cloverdale", "--task", "pc", "--compare-undecomposed")
    code, d = _json(capsys, *argv, "--time-limit", "0.5")
    assert code == 0  # the decomposed plan is what counts
    und = d["undecomposed"]
    assert und["status"] == "success" and und["plan"] and und["valid"]
    assert und["time_limit"] == 0.5 and und["seconds"] < 10
    code, out, _ = _run(capsys, *argv, "--time-limit", "0.5")
    assert "not decomposed:" in out and "no plan" not in out


def test_compare_undecomposed_finds_the_optimum(capsys: pytest.CaptureFixture[str]) -> None:
    code, d = _json(capsys, "--scene", "ashgrove", "--task", "laundry", "--compare-undecomposed")
    assert code == 0
    und = d["undecomposed"]
    assert und["status"] == "success" and und["valid"]
    assert und["length"] <= d["length"] <= 1.1 * und["length"]
    assert len(und["subgoals"]) == 1


def test_out_writes_the_run_directory(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_dir = tmp_path / "run1"
    code, out, _ = _run(capsys, "--scene", "ashgrove", "--task", "laundry", "--out", str(out_dir))
    assert code == 0 and f"run directory: {out_dir}" in out
    names = {p.name for p in out_dir.iterdir()}
    assert {"domain.pddl", "problem.pddl", "plan.txt", "trace.json", "subproblems"} <= names
    trace = json.loads((out_dir / "trace.json").read_text())
    assert trace["ok"] is True


def test_user_scene_in_the_authors_format(capsys: pytest.CaptureFixture[str]) -> None:
    scene = require_shared(REFERENCE / "scenes" / "kemblesville.json")
    code, d = _json(capsys, "--scene", str(scene), "--task", "laundry")
    assert code == 0 and d["valid"]


def test_user_task_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = json.loads((DATA_DIR / "tasks" / "laundry.json").read_text())
    data["name"] = "my_laundry"
    path = tmp_path / "my_laundry.json"
    path.write_text(json.dumps(data))
    code, d = _json(capsys, "--scene", "ashgrove", "--task", str(path))
    assert code == 0 and d["valid"]


def test_bad_scene_file_exits_2_naming_file_and_key(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bad = tmp_path / "bad_scene.json"
    bad.write_text(json.dumps({"name": "x", "rooms": 3}))
    code, out, err = _run(capsys, "--scene", str(bad), "--task", "cleaning")
    assert code == 2 and out == ""
    assert str(bad) in err and "rooms" in err
    code, _, err = _run(capsys, "--scene", str(tmp_path / "missing.json"), "--task", "cleaning")
    assert code == 2 and "missing.json" in err
    code, _, err = _run(capsys, "--scene", "cloverdal", "--task", "cleaning")
    assert code == 2 and "cloverdale" in err  # a did-you-mean hint


def test_bad_task_file_exits_2_naming_the_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bad = tmp_path / "task.json"
    bad.write_text('{\n  "name": "t",\n  "domain": "laundry",\n  "goal": {,\n}\n')
    code, _, err = _run(capsys, "--scene", "ashgrove", "--task", str(bad))
    assert code == 2 and f"{bad}:4" in err
    bad.write_text(json.dumps({"name": "t", "domain": "laundry", "goal": {"nl": "x"}}))
    code, _, err = _run(capsys, "--scene", "ashgrove", "--task", str(bad))
    assert code == 2 and "goal.pddl" in err


def test_scene_lacking_the_task_items_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, "--scene", "ashgrove", "--task", "cleaning")
    assert code == 2 and "mop" in err


def test_scripted_model_runs_the_llm_stages(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps(_truth("ashgrove", "laundry")))
    code, d = _json(
        capsys, "--scene", "ashgrove", "--task", "laundry", "--model", f"scripted:{answers}"
    )
    assert code == 0 and d["valid"] and d["tokens"] > 0
    assert [s["class"] for s in d["stages"]][:2] == ["DomainGeneration", "SceneGraphPruning"]
    assert all(s["llm_calls"] == 1 for s in d["stages"][:4])


def test_no_valid_plan_exits_1_naming_stage_and_check(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    truth = _truth("ashgrove", "laundry")
    truth["problem_generation"] = truth["problem_generation"].replace(
        "(:objects", "(:objects toaster - item", 1
    )
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps(truth))
    argv = ("--scene", "ashgrove", "--task", "laundry", "--model", f"scripted:{answers}")
    code, d = _json(capsys, *argv, "--repair-attempts", "1")
    assert code == 1
    assert d["status"] == "hallucinated_object" and d["valid"] is False
    assert d["failed_stage"] == "problem_generation" and d["check"] == "hallucinated_object"
    failed = d["stages"][2]
    assert failed["status"] == "failed" and failed["attempts"] == 2
    code, out, err = _run(capsys, *argv, "--repair-attempts", "0")
    assert code == 1 and "failed check hallucinated_object" in out
    assert "stage problem_generation, check hallucinated_object" in err


def test_llm_service_error_exits_3(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import delta.llm.config

    def fake_backend(model: str, **kw: Any) -> ScriptedBackend:
        return ScriptedBackend([LLMServiceError(f"{model}: RateLimitError after 5 attempt(s)")])

    monkeypatch.setattr(delta.llm.config, "LiteLLMBackend", fake_backend)
    code, d = _json(capsys, "--scene", "ashgrove", "--task", "laundry", "--model", "openai/x")
    assert code == 3
    assert d["status"] == "llm_error" and d["failed_stage"] == "domain_generation"
    assert "RateLimitError" in d["error"]


def test_bad_scripted_answer_file_exits_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    answers = tmp_path / "answers.json"
    answers.write_text("[1, 2")
    code, _, err = _run(
        capsys, "--scene", "ashgrove", "--task", "laundry", "--model", f"scripted:{answers}"
    )
    assert code == 2 and str(answers) in err


def test_bad_limits_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, "--scene", "ashgrove", "--task", "laundry", "--time-limit", "0")
    assert code == 2 and "--time-limit" in err


def test_user_domain_and_task(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    import shutil

    spec = json.loads((DATA_DIR / "domains" / "laundry.json").read_text())
    spec["name"] = "my_wash"
    (tmp_path / "my_wash.json").write_text(json.dumps(spec))
    shutil.copy(DATA_DIR / "domains" / "laundry.pddl", tmp_path / "laundry.pddl")
    task = json.loads((DATA_DIR / "tasks" / "laundry.json").read_text())
    task.update(name="my_wash_task", domain="my_wash")
    (tmp_path / "task.json").write_text(json.dumps(task))
    argv = ("--scene", "ashgrove", "--task", str(tmp_path / "task.json"))
    code, d = _json(capsys, *argv, "--domain", str(tmp_path / "my_wash.json"))
    assert code == 0 and d["valid"]
    # a broken PDDL file is bad input naming the file and line
    (tmp_path / "laundry.pddl").write_text("(define (domain laundry)\n  (:predicates (p)\n")
    spec["name"] = "my_wash_broken"
    (tmp_path / "broken.json").write_text(json.dumps(spec))
    code, _, err = _run(capsys, *argv, "--domain", str(tmp_path / "broken.json"))
    assert code == 2 and "laundry.pddl:" in err


def test_registrations_stay_in_this_test(capsys: pytest.CaptureFixture[str]) -> None:
    from delta import datasets

    assert "my_wash" not in datasets.list_domains()
    assert "my_laundry" not in datasets.list_tasks()
