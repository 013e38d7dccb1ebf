"""run_experiment with the simulated LLM: records, optimum cache, resume, executors, sweeps.

Every planner call is bounded by expanded nodes (``budget_expansions``), never by the clock.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from delta.datasets import load
from delta.errors import InputError, LLMServiceError
from delta.evaluation import (
    ResultsStore,
    SimulatedLLM,
    comparable,
    resume_experiment,
    run_experiment,
    run_trial,
)
from delta.evaluation.metrics import planning_table, robustness_table
from delta.evaluation.provenance import PROVENANCE_KEYS
from delta.evaluation.report import write_report
from delta.evaluation.runner import EvalConfig, TrialSpec, plan_trials
from delta.llm import BaseBackend, Completion, Request
from delta.outcomes import Outcome

#: The expansion budget of the tests' planner calls (the 43-item office house needs more).
BUDGET = 3000


def lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def test_acceptance_decomposition_beats_undecomposed(tmp_path: Path) -> None:
    """DELTA succeeds everywhere; without decomposition planning is far costlier or times out."""
    out = tmp_path / "study"
    res = run_experiment(
        methods=["delta", "delta-nodp", "llm+p"],
        domains=["laundry", "office"],
        scenes=["ashgrove", "cloverdale"],
        trials=1,
        out=out,
        budget_expansions=BUDGET,
    )
    assert res.ran == 6 and not res.crashed
    recs = lines(out / "results.jsonl")
    assert len(recs) == 6
    by = {(r["method"], r["domain"]): r for r in recs}
    assert all(by[("delta", d)]["outcome"] == "success" for d in ("laundry", "office"))
    # the undecomposed office problem of the whole 43-item house needs more than the budget
    assert by[("llm+p", "office")]["outcome"] == "planner_timeout"
    assert by[("llm+p", "office")]["expanded"] == BUDGET
    assert "expansion limit of 3000" in by[("llm+p", "office")]["error"]
    assert by[("delta-nodp", "office")]["outcome"] in ("planner_timeout", "success")
    for d in ("laundry", "office"):
        dp, nodp = by[("delta", d)], by[("delta-nodp", d)]
        assert dp["expanded"] * 5 < nodp["expanded"]
    # the records say under which limits they ran, and where they come from
    assert {(r["budget_expansions"], r["time_limit"], r["executor"]) for r in recs} == {
        (BUDGET, None, "local")
    }
    for r in recs:
        assert set(PROVENANCE_KEYS) <= set(r)
        assert r["seed"] == 0 and r["model"] == "simulated"
        assert r["model_parameters"] == {
            "error_rate": 0.0, "failure_kinds": None, "service_error_rate": 0.0
        }  # fmt: skip
        assert r["python"].split()[0] in ("CPython", "PyPy") and r["delta_version"]
        assert isinstance(r["compiled_planner"], bool) and r["git_commit"]
    # optimum: the small laundry house solves optimally, cached once per pair
    opt = json.loads((out / "optimal.json").read_text())
    assert set(opt) == {"laundry/ashgrove", "office/cloverdale"}
    assert by[("delta", "laundry")]["optimal_length"] == opt["laundry/ashgrove"]["length"]
    if opt["laundry/ashgrove"]["length"] is not None:
        assert by[("delta-nodp", "laundry")]["plan_length"] == opt["laundry/ashgrove"]["length"]
        assert by[("delta", "laundry")]["plan_length"] >= opt["laundry/ashgrove"]["length"]
    rec = by[("delta", "office")]
    assert rec["stages"]["problem_generation"]["tokens"] > 0
    assert rec["stages"]["problem_generation"]["llm_calls"] == 1
    assert rec["tokens"] == sum(s["tokens"] for s in rec["stages"].values())
    assert rec["cost"] == 0.0 and rec["repair_attempts"] == 0 and rec["failed_stage"] is None
    assert rec["subgoals"] and rec["subgoals"] > 1
    assert rec["run_dir"] == "runs/delta/office/cloverdale/0"
    for rel in rec["artifacts"].values():
        assert (out / rel).exists()
    assert (out / rec["artifacts"]["plan"]).read_text().count("(") == rec["plan_length"]
    # the report's Table III shows it
    _, rows = planning_table(recs)
    office = next(r for r in rows if r["domain"] == "office")
    assert office["delta:solved"] == 1 and office["llm+p:timeouts"] == 1
    rep = write_report(out)
    text = rep.markdown.read_text()
    assert "Table II" in text and "Table III" in text and "planner_timeout" in text
    assert {"table2", "table3", "failures"} <= set(rep.csv)


class Flaky:
    """A backend factory whose service is down for the first ``down`` trials (picklable)."""

    def __init__(self, down: int) -> None:
        self.down = down

    def __call__(self, spec: TrialSpec, inst: Any) -> Any:
        if self.down > 0:
            self.down -= 1
            return Unavailable()
        return SimulatedLLM(inst)


def test_resume_skips_done_and_retries_llm_service_errors(tmp_path: Path) -> None:
    out = tmp_path / "r"
    kw: dict[str, Any] = dict(
        methods=["llm-as-planner"], domains=["laundry"], scenes=["ashgrove"], trials=3, out=out,
        optimal_time_limit=0, budget_expansions=BUDGET,
    )  # fmt: skip
    first = run_experiment(llm=Flaky(3), **kw)
    assert [r["outcome"] for r in first.records] == ["llm_error"] * 3
    with pytest.raises(InputError, match="holds a study"):  # never overwritten by accident
        run_experiment(**kw)
    with pytest.raises(InputError) as info:  # a resumed study keeps its settings
        run_experiment(resume=True, **{**kw, "trials": 4})
    assert info.value.first is not None and info.value.first.path == "trials"
    again = run_experiment(resume=True, llm=Flaky(0), **kw)
    assert again.ran == 3 and again.skipped == 0
    assert [r["outcome"] for r in lines(out / "results.jsonl")] == ["success"] * 3
    third = resume_experiment(out)
    assert third.ran == 0 and third.skipped == 3
    assert len(lines(out / "results.jsonl")) == 3
    plan = json.loads((out / "experiment.json").read_text())
    assert plan["trial_count"] == 3 and len(plan["plan"]) == 3 and len(plan["sessions"]) == 3
    assert [s["ran"] for s in plan["sessions"]] == [3, 3, 0]


def test_dry_run_and_limit_list_trials_without_running(tmp_path: Path) -> None:
    out = tmp_path / "dry"
    res = run_experiment(
        methods=["delta", "llm+p"], domains=["laundry", "pc"], trials=2, out=out, dry_run=True
    )
    pc_scenes = 3  # the pc task applies to the three large houses
    assert len(res.trials) == 2 * 2 * (1 + pc_scenes)
    assert not out.exists()
    assert len(plan_trials(methods=["delta"], trials=5, limit=7)) == 7
    with pytest.raises(InputError):
        plan_trials(methods=["no-such-method"])
    with pytest.raises(InputError):
        plan_trials(methods=["delta"], domains=["laundry"], scenes=["cloverdale"])


class Unavailable(BaseBackend):
    """A backend whose service is down."""

    def __init__(self) -> None:
        super().__init__("down")

    def _complete(self, request: Request) -> Completion:
        raise LLMServiceError("503 service unavailable")


def test_llm_service_error_from_a_backend_is_llm_error(tmp_path: Path) -> None:
    spec = TrialSpec("delta", "delta", "laundry", "ashgrove", 0, "ashgrove", "laundry")
    rec = run_trial(spec, EvalConfig(), llm=Unavailable())
    assert rec["outcome"] == Outcome.LLM_ERROR.value and rec["failed_stage"] == "domain_generation"
    # a backend factory per trial, and a SimulatedLLM template bound per trial
    seen: list[str] = []

    def factory(s: TrialSpec, inst: Any) -> Any:
        seen.append(inst.name)
        return SimulatedLLM(inst)

    spec2 = TrialSpec("llm-as-planner", "llm-as-planner", "laundry", "ashgrove", 1, "ashgrove",
                      "laundry")  # fmt: skip
    assert run_trial(spec2, EvalConfig(), llm=factory)["outcome"] == "success"
    assert seen == ["ashgrove/laundry"]
    assert run_trial(spec2, EvalConfig(), llm=SimulatedLLM())["outcome"] == "success"


def test_ground_truth_validation_catches_an_unchecked_wrong_neighbor(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A wrong `neighbor` fact that no check caught yields a plan invalid in the real house."""
    from delta.evaluation import runner
    from delta.stages.problem import ProblemGeneration

    original = runner.build_pipeline

    def unchecked(*a: Any, **k: Any) -> Any:
        pipe = original(*a, **k)
        return pipe.replace("problem_generation", ProblemGeneration(scene_checks=False))

    monkeypatch.setattr(runner, "build_pipeline", unchecked)
    inst = load(scene="ashgrove", task="laundry")
    outcomes = set()
    for seed in range(6):
        llm = SimulatedLLM(
            inst, error_rate=1.0, seed=seed, kinds=["wrong_neighbor"], stages=["problem_generation"]
        )
        spec = TrialSpec("delta", "delta", "laundry", "ashgrove", seed, "ashgrove", "laundry")
        config = EvalConfig(time_limit=None, budget_expansions=BUDGET, seed=seed)
        rec = run_trial(spec, config, llm=llm)
        outcomes.add(rec["outcome"])
        if rec["outcome"] == "invalid_plan":
            assert rec["failed_stage"] == "ground_truth_validation"
            assert rec["ground_truth_valid"] is False
        assert rec["injected"] and rec["injected"][0]["kind"] == "wrong_neighbor"
    assert "invalid_plan" in outcomes


KINDS = ["hallucinated_object", "wrong_neighbor", "missing_attribute", "syntax_error"]


def test_robustness_repair_loop_raises_success(tmp_path: Path) -> None:
    out = tmp_path / "rob"
    res = run_experiment(
        methods=["delta"],
        domains=["laundry"],
        scenes=["ashgrove"],
        trials=6,
        out=out,
        error_rate=[0.0, 0.5],
        repair_attempts=[0, 2],
        seed=7,
        failure_kinds=KINDS,
        optimal_time_limit=0,
        budget_expansions=BUDGET,
        workers=2,
    )
    assert len(res.records) == 24
    assert {r["method"] for r in res.records} == {
        "delta@err0-rep0", "delta@err0-rep2", "delta@err0.5-rep0", "delta@err0.5-rep2"
    }  # fmt: skip
    rates, rows = robustness_table(res.records)
    assert rates == [0.0, 0.5]
    table = {r["repair"]: r["rates"] for r in rows}
    assert table["0"][0.0] == table["2"][0.0] == 1.0
    assert table["2"][0.5] > table["0"][0.5]
    repaired = [r for r in res.records if r["method"] == "delta@err0.5-rep2"]
    assert any(r["repair_attempts"] > 0 for r in repaired)
    text = write_report(out).markdown.read_text()
    assert "Robustness" in text and "err 0.5" in text


def test_workers_run_trials_in_processes_with_the_same_records(tmp_path: Path) -> None:
    kw: dict[str, Any] = dict(
        methods=["llm-as-planner", "delta", "llm+p"], domains=["laundry"], scenes=["ashgrove"],
        trials=2, optimal_time_limit=0, budget_expansions=BUDGET, error_rate=0.3, seed=5,
    )  # fmt: skip
    one = run_experiment(out=tmp_path / "one", **kw)
    two = run_experiment(out=tmp_path / "two", workers=2, **kw)
    recs = ResultsStore.load(tmp_path / "two")
    keys = [(r["method"], r["domain"], r["scene"], r["trial"]) for r in recs]
    assert len(keys) == len(set(keys)) == 6
    assert json.loads((tmp_path / "two" / "experiment.json").read_text())["trial_count"] == 6
    by_one = {(r["method"], r["trial"]): comparable(r) for r in one.records}
    by_two = {(r["method"], r["trial"]): comparable(r) for r in two.records}
    assert by_one == by_two  # in this process or in two workers: the same records
    assert {r["outcome"] for r in one.records} != {"success"}  # errors were injected
    assert any(r["expanded"] for r in one.records if r["method"] == "delta")


def test_unpicklable_llm_with_workers_is_refused(tmp_path: Path) -> None:
    def local(spec: TrialSpec, inst: Any) -> Any:
        return SimulatedLLM(inst)

    with pytest.raises(InputError, match="cannot be sent to worker processes"):
        run_experiment(methods=["llm-as-planner"], domains=["laundry"], out=tmp_path / "p",
                       optimal_time_limit=0, llm=local, workers=2)  # fmt: skip


@pytest.mark.slow
def test_full_offline_study_every_domain_and_house(tmp_path: Path) -> None:
    """The whole built-in study at zero error rate: DELTA solves every trial."""
    out = tmp_path / "full"
    res = run_experiment(
        methods=["delta", "delta-nodp", "llm+p"], trials=1, out=out, budget_expansions=50_000,
        workers=2,
    )  # fmt: skip
    assert not res.crashed
    delta = [r for r in res.records if r["method"] == "delta"]
    assert len(delta) == 13 and all(r["outcome"] == "success" for r in delta)
    _, rows = planning_table(res.records)
    for row in rows:
        if row.get("delta-nodp:solved"):
            assert row["delta:expanded"] <= row["delta-nodp:expanded"]
        if row["optimal"] is not None:
            assert row["delta:length"] >= row["optimal"]
    write_report(out)


def test_reference_scene_by_path_with_a_builtin_task(tmp_path: Path, reference_dir: Path) -> None:
    """A scene file in the DELTA authors' format runs with a built-in task."""
    scene = str(reference_dir / "scenes" / "parole.json")
    res = run_experiment(
        methods=["delta"], domains=["dining", "laundry"], scenes=[scene], out=tmp_path / "ref",
        optimal_time_limit=0, budget_expansions=20_000,
    )  # fmt: skip
    # parole lacks the laundry items: only dining runs
    (rec,) = res.records
    assert (rec["domain"], rec["scene"], rec["outcome"]) == ("dining", "parole", "success")
    assert rec["plan_length"] >= 33  # the authors' optimum for parole dining


def test_a_crashing_trial_is_reported_not_recorded(tmp_path: Path) -> None:
    def broken(spec: TrialSpec, inst: Any) -> Any:
        if spec.trial == 1:
            raise RuntimeError("bug in a backend factory")
        return SimulatedLLM(inst)

    out = tmp_path / "c"
    res = run_experiment(
        methods=["llm-as-planner"], domains=["laundry"], trials=3, out=out, llm=broken,
        optimal_time_limit=0,
    )  # fmt: skip
    assert [(s.trial, "RuntimeError" in d) for s, d in res.crashed] == [(1, True)]
    assert sorted(r["trial"] for r in lines(out / "results.jsonl")) == [0, 2]
    again = run_experiment(
        methods=["llm-as-planner"], domains=["laundry"], trials=3, out=out, resume=True,
        optimal_time_limit=0,
    )  # fmt: skip
    assert again.ran == 1 and len(again.records) == 3


def test_optimal_cache_is_reused_on_resume_and_tied_to_the_limits(tmp_path: Path) -> None:
    from delta.evaluation.runner import _fresh

    assert _fresh(
        {"status": "solved_optimally", "time_limit": None, "budget_expansions": 5}, None, 5
    )
    assert not _fresh(
        {"status": "memory_limit", "time_limit": None, "budget_expansions": 5}, None, 9
    )
    assert not _fresh({"status": "error", "time_limit": None, "budget_expansions": 5}, None, 5)
    assert not _fresh(None, None, 5)
    out = tmp_path / "o"
    kw: dict[str, Any] = dict(methods=["llm-as-planner"], domains=["laundry"], out=out,
                              budget_expansions=BUDGET)  # fmt: skip
    run_experiment(**kw)
    cached = (out / "optimal.json").read_text()
    entry = json.loads(cached)["laundry/ashgrove"]
    assert entry["status"] == "solved_optimally" and entry["length"] == len(entry["plan"])
    assert entry["budget_expansions"] == BUDGET and entry["time_limit"] is None
    (out / "results.jsonl").unlink()  # as if killed before the first record
    res = resume_experiment(out)
    assert res.ran == 1 and res.records[0]["optimal_length"] == entry["length"]
    assert (out / "optimal.json").read_text() == cached  # not computed again
    with pytest.raises(InputError) as info:  # other limits: another study
        run_experiment(resume=True, **{**kw, "optimal_time_limit": 20})
    assert info.value.first is not None and info.value.first.path == "optimal_time_limit"


def test_skipped_optimum_still_gives_the_simulator_a_bounded_reference_plan(tmp_path: Path) -> None:
    res = run_experiment(methods=["llm-as-planner"], domains=["laundry"], out=tmp_path / "s",
                         optimal_time_limit=0, budget_expansions=BUDGET)  # fmt: skip
    entry = json.loads((tmp_path / "s" / "optimal.json").read_text())["laundry/ashgrove"]
    assert entry["status"] == "skipped" and entry["length"] is None
    assert entry["reference_plan"] and res.records[0]["outcome"] == "success"
    assert res.records[0]["plan_length"] == len(entry["reference_plan"])
