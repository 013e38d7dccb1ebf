"""Exact resume: `delta eval` killed (SIGKILL) at each window, then resumed, gives the planned
study; no worker outlives the main process; a loaded machine gives the same records.

The study is the issue's (`--methods delta,llm+p --domains pc,dining --trials 3 --workers 2`)
on one house, with an expansion budget per planner call instead of a clock limit.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from eval_processes import kill_and_check_no_orphans, run, start, wait_for

from delta.evaluation import ResultsStore, comparable, run_experiment

STUDY = ["--methods", "delta,llm+p", "--domains", "pc,dining", "--scenes", "cloverdale",
         "--trials", "3", "--model", "simulated", "--budget-expansions", "400"]  # fmt: skip
PLANNED = 2 * 2 * 3


def by_key(folder: Path) -> dict[tuple[str, str, str, int], dict[str, Any]]:
    recs = ResultsStore.load(folder)
    out = {(r["method"], r["domain"], r["scene"], r["trial"]): comparable(r) for r in recs}
    assert len(out) == len(recs)
    return out


def raw_lines(folder: Path) -> list[str]:
    return [x for x in (folder / "results.jsonl").read_text().split("\n") if x.strip()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The study run once without interruption (2 workers)."""
    out = tmp_path_factory.mktemp("reference") / "study"
    done = run(["eval", *STUDY, "--workers", "2", "--out", str(out), "--quiet"])
    assert done.returncode == 0, done.stderr
    assert f"{PLANNED} trials run, 0 already done" in done.stdout
    return out


def test_the_plan_is_written_before_the_first_trial(reference: Path) -> None:
    plan = json.loads((reference / "experiment.json").read_text())
    assert plan["trial_count"] == PLANNED == len(plan["plan"])
    assert plan["executor"] == "local" and plan["budget_expansions"] == 400
    assert plan["time_limit"] is None  # a budget and no --time-limit: no clock limit
    keys = {(t["method"], t["domain"], t["scene"], t["trial"]) for t in plan["plan"]}
    assert keys == set(by_key(reference))
    assert all(not Path(t["run_dir"]).is_absolute() for t in plan["plan"])
    outcomes = {r["outcome"] for r in by_key(reference).values()}
    assert "success" in outcomes and "planner_timeout" in outcomes  # llm+p runs out of budget


@pytest.mark.parametrize("window", ["planned", "optimal:1", "record:3", "report"])
def test_sigkill_at_each_window_then_resume_gives_the_planned_study(
    window: str, reference: Path, tmp_path: Path
) -> None:
    out = tmp_path / "study"
    log = tmp_path / "first.log"
    proc = start(["eval", *STUDY, "--workers", "2", "--out", str(out)], log=log,
                 DELTA_EVAL_HOLD=window)  # fmt: skip
    try:
        wait_for(out / ".hold", proc, log)
        others = kill_and_check_no_orphans(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    recorded = len(raw_lines(out)) if (out / "results.jsonl").exists() else 0
    optimal = json.loads((out / "optimal.json").read_text()) if window != "planned" else {}
    if window == "planned":
        assert recorded == 0 and (out / "experiment.json").exists()
        assert not (out / "optimal.json").exists()
    elif window == "optimal:1":  # in the middle of the precompute
        assert recorded == 0 and len(optimal) == 1
    elif window == "record:3":
        assert recorded == 3
        assert len(others) >= 2  # the two workers were alive (and are gone now)
    else:
        assert recorded == PLANNED and not (out / "report.md").exists()
    # --resume DIR alone: the settings come from the plan
    done = run(["eval", "--resume", str(out), "--workers", "2"])
    assert done.returncode == 0, done.stderr
    assert f"{PLANNED - recorded} trials run, {recorded} already done" in done.stdout
    assert by_key(out) == by_key(reference)
    assert len(raw_lines(out)) == PLANNED  # one line per trial, none twice
    after = json.loads((out / "optimal.json").read_text())
    assert all(after[k] == v for k, v in optimal.items())  # what was computed is kept
    assert set(after) == set(json.loads((reference / "optimal.json").read_text()))
    report = json.loads((out / "report.json").read_text())
    expected = json.loads((reference / "report.json").read_text())
    for table in ("table2", "success", "paired", "failures"):
        assert report[table] == expected[table], table
    assert (out / "report.md").exists() and not list(out.glob(".*.tmp"))
    sessions = json.loads((out / "experiment.json").read_text())["sessions"]
    assert len(sessions) == 2 and "finished" in sessions[1]
    assert ("finished" in sessions[0]) == (window == "report")  # killed after the trials


def test_a_torn_last_line_is_repaired_on_resume(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "torn"
    log = tmp_path / "first.log"
    proc = start(["eval", *STUDY, "--out", str(out)], log=log, DELTA_EVAL_HOLD="record:2")
    try:
        wait_for(out / ".hold", proc, log)
        kill_and_check_no_orphans(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = raw_lines(out)
    assert len(lines) == 2
    # the kill came in the middle of writing the third record
    with (out / "results.jsonl").open("a") as fh:
        fh.write(lines[0][: len(lines[0]) // 2])
    done = run(["eval", "--resume", str(out)])
    assert done.returncode == 0, done.stderr
    assert "cut short" in done.stderr and "delta: warning:" in done.stderr
    assert f"{PLANNED - 2} trials run, 2 already done" in done.stdout
    assert by_key(out) == by_key(reference)


def test_resuming_with_other_settings_is_refused_naming_the_flag(reference: Path) -> None:
    before = (reference / "results.jsonl").read_text()
    for flags, named in (
        (["--trials", "4"], "--trials"),
        (["--budget-expansions", "2000"], "--budget-expansions"),
        (["--seed", "1"], "--seed"),
        (["--error-rate", "0.5"], "--error-rate"),
        (["--methods", "delta"], "--methods"),
        (["--executor", "ray"], "--executor"),
        (["--time-limit", "5"], "--time-limit"),
    ):
        done = run(["eval", "--resume", str(reference), *flags])
        assert done.returncode == 2, (flags, done.stderr)
        assert named in done.stderr and "Traceback" not in done.stderr, done.stderr
        assert "planned" in done.stderr
    # the planned values themselves are fine (nothing to run)
    same = run(["eval", "--resume", str(reference), "--trials", "3", "--no-report"])
    assert same.returncode == 0, same.stderr
    assert f"0 trials run, {PLANNED} already done" in same.stdout
    assert (reference / "results.jsonl").read_text() == before


def test_resume_without_a_plan_and_a_new_run_over_a_plan_are_refused(
    reference: Path, tmp_path: Path
) -> None:
    done = run(["eval", "--resume", str(tmp_path / "nothing")])
    assert done.returncode == 2 and "no study plan" in done.stderr
    again = run(["eval", *STUDY, "--out", str(reference)])
    assert again.returncode == 2 and "--resume" in again.stderr


BUSY = "import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end:\n    pass\n"


def test_a_loaded_machine_gives_the_same_records(tmp_path: Path) -> None:
    """With expansion budgets a trial depends on the seed and the settings only."""
    kw: dict[str, Any] = dict(
        methods=["delta", "llm+p"], domains=["office", "laundry"],
        scenes=["cloverdale", "ashgrove"], trials=2, error_rate=0.2, seed=11,
        budget_expansions=1000,
    )  # fmt: skip
    idle = run_experiment(out=tmp_path / "idle", **kw)
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(3)]
    try:
        time.sleep(0.5)
        assert all(p.poll() is None for p in busy)
        loaded = run_experiment(out=tmp_path / "loaded", workers=2, **kw)
    finally:
        for p in busy:
            p.kill()
            p.wait(timeout=30)
    a, b = by_key(tmp_path / "idle"), by_key(tmp_path / "loaded")
    assert len(a) == 8 and a == b
    assert {r["outcome"] for r in idle.records} >= {"success", "planner_timeout"}
    # the timings are measured, not part of the comparison (they are not compared at all:
    # whether two measurements differ says nothing about the records)
    assert all("seconds" not in r for r in a.values()) and len(loaded.records) == 8
