"""`delta eval` fixes: LLM settings in the plan and on resume, repeated trial keys, the
simulator's reference plan under a budget, resume dry runs, the run folder's lock, provenance
per session, a Ray-safe deadline, the results file's last newline, the progress timer, the
report's "all" labels and the log-scale intervals."""

from __future__ import annotations

import fcntl
import io
import json
import os
import pickle
import shutil
from pathlib import Path
from typing import Any

import pytest

from delta.cli import main
from delta.evaluation import ResultsStore
from delta.evaluation import runner as runner_mod
from delta.evaluation import simulated as simulated_mod
from delta.evaluation.progress import Progress
from delta.evaluation.provenance import provenance
from delta.evaluation.runner import EvalConfig, TrialSpec, load_instance, run_experiment

SMALL = ["--methods", "llm-as-planner", "--domains", "laundry", "--scenes", "ashgrove",
         "--trials", "2", "--budget-expansions", "3000", "--optimal-time-limit", "0",
         "--no-report", "--quiet"]  # fmt: skip


def _records(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (folder / "results.jsonl").read_text().splitlines() if x]


def _drop_last_record(folder: Path) -> None:
    lines = (folder / "results.jsonl").read_text().splitlines(keepends=True)
    (folder / "results.jsonl").write_text("".join(lines[:-1]))


# -- 1. LLM settings -----------------------------------------------------------------------


def test_llm_flags_are_planned_and_a_resume_with_others_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("REVIEW_KEY_VAR", "sk-secret-value")
    out = tmp_path / "s"
    llm = ["--temperature", "0.5", "--max-tokens", "77", "--api-key-env", "REVIEW_KEY_VAR"]
    assert main(["eval", *SMALL, *llm, "--out", str(out)]) == 0
    assert "ignored: --model simulated" in capsys.readouterr().err  # it calls no provider
    text = (out / "experiment.json").read_text()
    plan = json.loads(text)
    assert plan["provider"] == {
        "temperature": 0.5, "max_tokens": 77, "api_key_env": "REVIEW_KEY_VAR"
    }  # fmt: skip
    assert "sk-secret-value" not in text
    capsys.readouterr()
    _drop_last_record(out)
    assert main(["eval", "--resume", str(out), "--temperature", "0.7"]) == 2
    err = capsys.readouterr().err
    assert "--temperature 0.7 differs" in err and "0.5" in err and "Traceback" not in err
    assert main(["eval", "--resume", str(out), "--llm-timeout", "5"]) == 2
    assert "--llm-timeout 5" in capsys.readouterr().err
    assert len(_records(out)) == 1  # nothing ran
    assert main(["eval", "--resume", str(out), "--temperature", "0.5"]) == 0
    assert len(_records(out)) == 2


# -- 2. repeated trial keys ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "named", "value"),
    [
        (["--methods", "llm-as-planner,llm-as-planner"], "--methods", "llm-as-planner"),
        (["--domains", "laundry,laundry"], "--domains", "laundry"),
        (["--error-rates", "0,0.0"], "--error-rates", "0"),
        (["--repair-attempts", "2,2"], "--repair-attempts", "2"),
    ],
)
def test_a_repeated_value_is_a_usage_error(
    flags: list[str], named: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "--domains", "laundry", "--methods", "llm-as-planner", *flags]
    assert main([*argv, "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert f"{named} repeats" in err and value in err and "Traceback" not in err
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x" / "results.jsonl").exists()


def test_two_scene_files_of_one_scene_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = Path(runner_mod.__file__).parents[1] / "datasets" / "data" / "scenes" / "ashgrove.json"
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    shutil.copy(source, a)
    shutil.copy(source, b)
    assert main(["eval", "--domains", "laundry", "--scenes", f"{a},{b}", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "--scenes repeats" in err and "ashgrove" in err


def test_a_refused_append_is_an_internal_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(ResultsStore, "append", lambda self, record: False)
    with pytest.raises(RuntimeError, match="internal inconsistency"):
        run_experiment(methods=["llm-as-planner"], domains=["laundry"], scenes=["ashgrove"],
                       out=tmp_path / "s", optimal_time_limit=0, budget_expansions=3000)  # fmt: skip


# -- 3. the simulator's reference plan under a budget --------------------------------------


def test_the_simulator_falls_back_to_the_budgeted_planner_without_a_clock(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[dict[str, Any]] = []

    def fake(instance: Any, *, time_limit: float | None = 60.0, planner: Any = None) -> Any:
        calls.append({"time_limit": time_limit, "planner": planner})
        return ("(noop)",)

    monkeypatch.setattr(simulated_mod, "reference_plan", fake)
    spec = TrialSpec("llm-as-planner", "llm-as-planner", "laundry", "ashgrove", 0,
                     "ashgrove", "laundry")  # fmt: skip
    inst = load_instance("laundry", "ashgrove")
    config = EvalConfig(time_limit=None, budget_expansions=1234, optimal={})
    backend = runner_mod._backend(spec, config, inst, None)
    assert backend._plan_steps() == ["(noop)"]
    assert calls[0]["time_limit"] is None and calls[0]["planner"].node_limit == 1234


def test_no_reference_plan_within_the_budget_is_an_empty_answer() -> None:
    inst = load_instance("laundry", "ashgrove")
    sim = simulated_mod.SimulatedLLM(
        inst, reference_planner=runner_mod.native_planner(1), reference_time_limit=None
    )
    assert sim._plan_steps() == []


# -- 4. resume dry runs --------------------------------------------------------------------


def test_resume_dry_run_lists_the_missing_trials(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", "--resume", "--dry-run"]) == 2
    assert "--resume needs the study's folder" in capsys.readouterr().err
    out = tmp_path / "s"
    assert main(["eval", *SMALL, "--out", str(out)]) == 0
    _drop_last_record(out)
    capsys.readouterr()
    assert main(["eval", "--resume", str(out), "--dry-run", "--json"]) == 0
    got = capsys.readouterr()
    rows = [json.loads(x) for x in got.out.splitlines()]
    assert [(r["method"], r["trial"]) for r in rows] == [("llm-as-planner", 1)]
    assert "1 trials still to run, 1 already done" in got.err
    assert len(_records(out)) == 1  # nothing ran


# -- 6. provenance per session -------------------------------------------------------------


def test_records_carry_the_running_sessions_commit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["eval", *SMALL, "--out", str(out)]) == 0
    plan_file = out / "experiment.json"
    plan = json.loads(plan_file.read_text())
    plan["provenance"]["git_commit"] = "0" * 40  # as if planned at another commit
    plan_file.write_text(json.dumps(plan))
    _drop_last_record(out)
    capsys.readouterr()
    assert main(["eval", "--resume", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    warnings = [x for x in err.splitlines() if "planned at " + "0" * 40 in x]
    assert len(warnings) == 1
    now = provenance()["git_commit"]
    assert now != "0" * 40
    assert _records(out)[-1]["git_commit"] == now
    sessions = json.loads(plan_file.read_text())["sessions"]
    assert len(sessions) == 2 and sessions[-1]["provenance"]["git_commit"] == now


# -- 9. the run folder's lock --------------------------------------------------------------


def test_a_second_session_on_a_locked_folder_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["eval", *SMALL, "--out", str(out)]) == 0
    _drop_last_record(out)
    fd = os.open(out / ".lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running session holds it
        capsys.readouterr()
        assert main(["eval", "--resume", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "another `delta eval`" in err and "Traceback" not in err
        assert len(_records(out)) == 1
    finally:
        os.close(fd)
    assert main(["eval", "--resume", str(out), "--quiet"]) == 0  # released: it runs
    assert len(_records(out)) == 2


# -- 10. the deadline travels as seconds left ----------------------------------------------


class _Config:
    """Stands for an LLMConfig (picklable; the factory only calls ``backend``)."""

    def backend(self, *, deadline: Any = None) -> Any:
        return deadline


def test_the_factory_sends_the_seconds_left_not_a_clock_reading() -> None:
    from delta.evaluation.executors import DeadlineFactory
    from delta.llm import Deadline

    far = Deadline(100.0, clock=lambda: 1e9)  # another machine's clock reads 1e9
    sent = pickle.loads(pickle.dumps(DeadlineFactory(_Config(), far)))
    rebuilt = sent()
    assert isinstance(rebuilt, Deadline)
    assert 0 < rebuilt.remaining() <= 100.0  # a clock reading would give about 1e9 s
    assert pickle.loads(pickle.dumps(DeadlineFactory(_Config(), None)))() is None
    # a call that waited 30 s in a queue (by the wall clock) has 30 s less
    rebuild, args = DeadlineFactory(_Config(), far).__reduce__()
    config, left, sent = args
    late = rebuild(config, left, sent - 30.0)()
    assert 0 < late.remaining() <= 70.0


# -- 11. the results file's last newline ---------------------------------------------------


def test_a_whole_last_record_without_newline_is_ended_before_appending(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    first = {"method": "m", "domain": "d", "scene": "s", "trial": 0, "outcome": "success"}
    path.write_text(json.dumps(first))  # no newline at the end
    with ResultsStore(path, resume=True) as store:
        assert store.append({**first, "trial": 1})
    assert [r["trial"] for r in ResultsStore.load(path)] == [0, 1]
    assert path.read_text().count("\n") == 2


# -- 8. the progress timer -----------------------------------------------------------------


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_progress_beats_between_updates_and_its_timer_stops_with_it() -> None:
    clock, stream = _Clock(), io.StringIO()
    with Progress("trials", 4, stream, interval=10.0, clock=clock) as bar:
        thread = bar._thread
        assert thread is not None and thread.daemon and thread.is_alive()
        assert stream.getvalue().count("\n") == 1  # the start
        bar.beat()
        assert stream.getvalue().count("\n") == 1  # no time passed: no line
        clock.now = 12.0
        bar.beat()  # what the timer does every interval, with no trial ended
        assert stream.getvalue().count("\n") == 2
        assert "trials 0/4 done" in stream.getvalue().splitlines()[-1]
        assert "elapsed 00:12" in stream.getvalue().splitlines()[-1]
    assert not thread.is_alive()


def test_no_timer_on_a_terminal_or_when_quiet() -> None:
    assert Progress("trials", 3, None)._thread is None


# -- 5 and 12. the report's labels and the log-scale intervals -----------------------------


def test_the_report_says_which_all_is_which() -> None:
    from delta.evaluation.report import render_markdown

    recs = [
        {"method": "delta", "domain": d, "scene": "s", "trial": t, "outcome": o}
        for d, t, o in [("a", 0, "success"), ("b", 0, "unsolvable"), ("b", 1, "unsolvable"),
                        ("b", 2, "unsolvable")]
    ]  # fmt: skip
    text = render_markdown(recs)
    assert "mean of domains |" in text
    assert "50%" in text  # Table II: the mean of 100% and 0%
    assert "all (pooled trials)" in text and "25%" in text  # 1 of 4 trials


def test_log_scale_intervals_stay_above_zero() -> None:
    from delta.evaluation.plots import geometric_interval
    from delta.evaluation.stats import mean_interval

    values = [0.001, 0.002, 5.0]
    assert mean_interval(values)[1] < 0  # the arithmetic interval crosses 0
    mean, low, high, n = geometric_interval([*values, 0.0, None])
    assert n == 3 and mean is not None and low is not None and high is not None
    assert 0 < low < mean < high


def test_a_resume_calls_the_provider_with_the_planned_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("litellm")
    from llm_server import FakeOpenAI

    from delta.datasets import load
    from delta.pddl.writer import to_pddl

    inst = load(scene="ashgrove", task="laundry")
    answers = [
        to_pddl(inst.domain),
        json.dumps(inst.relevant_items),
        to_pddl(inst.problem()),
        json.dumps([{"subgoal": sg.nl, "pddl": sg.pddl} for sg in inst.subgoals]),
    ]
    monkeypatch.setenv("REVIEW_LLM_KEY", "sk-local-review")
    out = tmp_path / "s"
    with FakeOpenAI() as server:
        server.script(*answers, *answers)
        argv = ["eval", "--methods", "delta", "--domains", "laundry", "--scenes", "ashgrove",
                "--trials", "2", "--optimal-time-limit", "0", "--out", str(out), "--quiet",
                "--no-report", "--model", "openai/tiny", "--api-base", server.url,
                "--api-key-env", "REVIEW_LLM_KEY", "--temperature", "0.2",
                "--max-retries", "0"]  # fmt: skip
        assert main(argv) == 0
        _drop_last_record(out)
        server.requests.clear()
        server.script(*answers)
        # no LLM flag: the planned server, key variable and temperature are used
        assert main(["eval", "--resume", str(out), "--quiet", "--no-report"]) == 0
        assert [r.body["temperature"] for r in server.requests] == [0.2] * 4
    assert [r["outcome"] for r in _records(out)] == ["success", "success"]
    assert "sk-local-review" not in (out / "experiment.json").read_text()
