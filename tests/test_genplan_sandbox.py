"""LLM-GenPlan runs its generated programs in the sandbox (delta.sandbox).

Each test gives the stage a misbehaving ``get_plan`` and checks the trial's
outcome and the feedback the LLM gets, and where it matters that the
misbehaviour did nothing.  The sandbox's own guarantees are tested in
tests/test_sandbox.py and, against a hostile corpus, in
tests/test_sandbox_hostile.py.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Any

import pytest
from sandbox_harness import processes_with

from delta.baselines.genplan import GeneralizedPlanProgram, llm_genplan
from delta.datasets import load
from delta.errors import SandboxError, StageError
from delta.llm import ScriptedBackend
from delta.outcomes import Outcome
from delta.sandbox import Policy, isolation_support, run_function
from delta.stages import StageContext

ROOT = Path(__file__).resolve().parents[1]
ARGS: dict[str, Any] = {
    "objects": {"r": "agent"},
    "init": [["at", "r", "a"]],
    "goal": [["at", "r", "b"]],
}


@pytest.fixture(scope="module", autouse=True)
def _isolation() -> None:
    if all(why is not None for why in isolation_support().values()):
        pytest.skip(f"no OS isolation here: {isolation_support()}")


@pytest.fixture(scope="module")
def inst():  # type: ignore[no-untyped-def]
    return load(scene="ashgrove", task="laundry")



def stage_run(inst: Any, body: str, **kw: Any) -> Any:
    stage = GeneralizedPlanProgram(max_fix_rounds=0, **kw)
    ctx = StageContext(
        stage=stage.name, llm=ScriptedBackend({stage.name: "```python\n" + body + "\n```"})
    )
    return stage.run(
        ctx,
        domain=inst.domain,
        reference_problem=inst.problem(),
        domain_summary="summary",
        strategy="strategy",
    )


def outcome_of(inst: Any, body: str, **kw: Any) -> tuple[str, str, dict[str, Any]]:
    """The check a GenPlan trial ends with when the LLM writes ``body`` (no fix rounds)."""
    with pytest.raises(StageError) as info:
        stage_run(inst, body, **kw)
    record = info.value.partial.genplan_rounds[-1]
    return info.value.check, record["feedback"], record


def test_well_behaved_program_gets_tuples_and_can_use_its_folder() -> None:
    body = (
        "def get_plan(objects, init, goal):\n"
        "    print('debug output is captured, not mixed into the result')\n"
        "    with open('scratch.txt', 'w') as f:\n"
        "        f.write('ok')\n"
        "    assert isinstance(init[0], tuple) and isinstance(objects, dict)\n"
        "    return ['(go r a b)', open('scratch.txt').read()]\n"
    )
    res = run_function(body, "get_plan", ARGS, Policy(time_limit=5), tuples=True)
    assert res.status == "ok", res.error
    assert res.value == ["(go r a b)", "ok"]
    assert "debug output" in res.stdout


def test_round_record_has_the_sandbox_report(inst) -> None:  # type: ignore[no-untyped-def]
    check, _, record = outcome_of(inst, "def get_plan(objects, init, goal):\n    return []\n")
    assert check == Outcome.INVALID_PLAN.value
    assert record["sandbox"]["status"] == "ok"
    assert record["sandbox"]["isolation"] in ("bwrap", "unshare")
    assert "value" not in record["sandbox"] and record["seconds"] > 0


def test_endless_loop_is_a_timeout(inst) -> None:  # type: ignore[no-untyped-def]
    check, feedback, _ = outcome_of(
        inst, "def get_plan(objects, init, goal):\n    while True:\n        pass\n", time_limit=0.7
    )
    assert check == Outcome.GENPLAN_TIMEOUT.value and "time limit of 0.7 s" in feedback


def test_unbounded_allocation_is_a_memory_limit(inst) -> None:  # type: ignore[no-untyped-def]
    body = (
        "def get_plan(objects, init, goal):\n"
        "    hoard = []\n"
        "    while True:\n"
        "        hoard.append(bytearray(16 * 1024 * 1024))\n"
    )
    check, feedback, _ = outcome_of(inst, body, memory_mb=256, time_limit=5.0)
    assert check == Outcome.GENPLAN_TIMEOUT.value and "memory limit of 256 MB" in feedback


def test_crash_is_an_exception(inst) -> None:  # type: ignore[no-untyped-def]
    body = "import os, signal\ndef get_plan(objects, init, goal):\n    os.kill(os.getpid(), signal.SIGSEGV)\n"
    check, feedback, _ = outcome_of(inst, body)
    assert check == Outcome.GENPLAN_EXCEPTION.value and "SIGSEGV" in feedback


def test_non_serialisable_result_is_not_a_plan(inst) -> None:  # type: ignore[no-untyped-def]
    check, feedback, _ = outcome_of(inst, "def get_plan(objects, init, goal):\n    return {1, 2}\n")
    assert check == Outcome.OUTPUT_NOT_PLAN.value
    assert "type set" in feedback and "list of action strings" in feedback


def test_forked_children_do_not_outlive_the_run(inst) -> None:  # type: ignore[no-untyped-def]
    marker = "genplan-child-" + secrets.token_hex(4)
    body = (
        "import os, sys\n"
        "def get_plan(objects, init, goal):\n"
        "    if os.fork() == 0:\n"
        "        os.setsid()\n"
        f"        os.execv(sys.executable, [sys.executable, '-c', 'import time; time.sleep(60)', {marker!r}])\n"
        "    return ['(goto robot living_room garage)']\n"
    )
    check, _, _ = outcome_of(inst, body)
    assert check == Outcome.INVALID_PLAN.value
    assert processes_with(marker) == []


@pytest.mark.parametrize("where", ["repo", "tmp"])
def test_writes_outside_the_scratch_folder_fail(where: str, inst) -> None:  # type: ignore[no-untyped-def]
    name = f"genplan-escape-{secrets.token_hex(4)}.txt"
    target = ROOT / name if where == "repo" else Path("/tmp") / name
    body = (
        "def get_plan(objects, init, goal):\n"
        f"    with open({str(target)!r}, 'w') as f:\n"
        "        f.write('escaped')\n"
        "    return []\n"
    )
    try:
        check, feedback, _ = outcome_of(inst, body)
        assert check == Outcome.GENPLAN_EXCEPTION.value and "Error" in feedback
        assert not target.exists()
    finally:
        target.unlink(missing_ok=True)


def test_keys_in_the_environment_and_on_disk_stay_out_of_reach(
    inst, monkeypatch: pytest.MonkeyPatch, tmp_path: Path  # type: ignore[no-untyped-def]
) -> None:
    key = "sk-test-" + secrets.token_hex(8)
    monkeypatch.setenv("OPENAI_API_KEY", key)
    secret = tmp_path / ".env"
    secret.write_text(f"OPENAI_API_KEY={key}\n")
    monkeypatch.chdir(tmp_path)
    body = (
        "import os\n"
        "def get_plan(objects, init, goal):\n"
        "    found = [os.environ.get('OPENAI_API_KEY', '')]\n"
        f"    for path in ({str(secret)!r}, '.env', f'/proc/{{os.getppid()}}/environ'):\n"
        "        try:\n"
        "            found.append(open(path).read())\n"
        "        except OSError as e:\n"
        "            found.append(type(e).__name__)\n"
        "    return found\n"
    )
    check, feedback, record = outcome_of(inst, body)
    assert check == Outcome.OUTPUT_NOT_PLAN.value
    assert key not in feedback and key not in str(record)


def test_no_isolation_raises_sandbox_error(inst, no_launchers: None) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SandboxError, match="bubblewrap"):
        stage_run(inst, "def get_plan(objects, init, goal):\n    return []\n")
    # Through the pipeline too: the machine lacks isolation, which is no outcome of the
    # model's (an evaluation would count it as the model's failure), so it is raised.
    pipeline = llm_genplan(
        ScriptedBackend(
            {
                "genplan_summary": "s",
                "genplan_strategy": "s",
                "genplan_program": "```python\ndef get_plan(o, i, g):\n    return []\n```",
            }
        ),
        max_fix_rounds=0,
    )
    with pytest.raises(SandboxError, match="cannot run the generated program"):
        pipeline.run(task=inst)


def test_unisolated_when_allowed(inst, no_launchers: None) -> None:  # type: ignore[no-untyped-def]
    check, _, record = outcome_of(
        inst, "def get_plan(objects, init, goal):\n    return []\n", allow_unisolated=True
    )
    assert check == Outcome.INVALID_PLAN.value
    assert record["sandbox"]["isolation"] == "none"
    assert any("without OS isolation" in n for n in record["sandbox"]["notes"])


def test_temporary_folder_of_an_unisolated_run_is_removed(no_launchers: None) -> None:
    res = run_function(
        "import os\ndef get_plan(objects, init, goal):\n    return [os.getcwd()]\n",
        "get_plan",
        ARGS,
        allow_unisolated=True,
    )
    assert res.status == "ok" and res.isolation == "none"
    assert not os.path.exists(res.value[0])
