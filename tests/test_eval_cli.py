"""`delta eval` on the command line: dry runs, bad input, SIGKILL mid-run and resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from eval_processes import kill_and_check_no_orphans, run, start, wait_for

from delta.cli import main
from delta.evaluation.runner import METHODS

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("method", METHODS)
def test_every_method_dry_runs(
    method: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "d"
    code = main(["eval", "--methods", method, "--domains", "laundry,office", "--trials", "2",
                 "--out", str(out), "--dry-run"])  # fmt: skip
    assert code == 0
    rows = [x.split("\t") for x in capsys.readouterr().out.splitlines()]
    office_scenes = 3
    assert len(rows) == 2 * (1 + office_scenes)
    assert {r[0] for r in rows} == {method} and {r[3] for r in rows} == {"0", "1"}
    assert not out.exists()


def test_dry_run_json_and_sweep_labels(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["eval", "--methods", "delta", "--domains", "laundry", "--dry-run", "--json",
                 "--error-rates", "0,0.3", "--repair-attempts", "0,2"])  # fmt: skip
    assert code == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert {r["method"] for r in rows} == {
        "delta@err0-rep0", "delta@err0-rep2", "delta@err0.3-rep0", "delta@err0.3-rep2"
    }  # fmt: skip


def test_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--methods", "delta"]) == 2  # no --out
    with pytest.raises(SystemExit) as info:  # a usage error of the flag
        main(["eval", "--methods", "gpt-planner", "--out", str(tmp_path / "x")])
    assert info.value.code == 2
    assert main(["eval", "--domains", "cooking", "--out", str(tmp_path / "y"), "--dry-run"]) == 2
    with pytest.raises(SystemExit) as info:
        main(["eval", "--error-rates", "0,x", "--out", str(tmp_path / "z")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "gpt-planner" in err and "cooking" in err and "--error-rates" in err


#: The ten bad values of the issue, each with the flag its message must name.
BAD_FLAGS = [
    (["--limit", "-1"], "--limit"),
    (["--limit", "0"], "--limit"),
    (["--time-limit", "0"], "--time-limit"),
    (["--service-error-rate", "3"], "--service-error-rate"),
    (["--failures", "bogus_kind"], "--failures"),
    (["--repair-attempts", "-1"], "--repair-attempts"),
    (["--methods", ","], "--methods"),
    (["--trials", "0"], "--trials"),
    (["--error-rate", "-0.5"], "--error-rate"),
    (["--budget-expansions", "-5"], "--budget-expansions"),
]


@pytest.mark.parametrize("dry_run", [False, True])
@pytest.mark.parametrize(("bad", "flag"), BAD_FLAGS, ids=[" ".join(b) for b, _ in BAD_FLAGS])
def test_every_bad_flag_value_is_a_usage_error(
    bad: list[str], flag: str, dry_run: bool, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    argv = ["eval", "--domains", "laundry", "--out", str(out), *bad]
    with pytest.raises(SystemExit) as info:
        main([*argv, "--dry-run"] if dry_run else argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}:" in err and bad[-1] in err and "Traceback" not in err
    assert not out.exists()  # refused before anything ran


def test_bad_flags_leave_no_traceback_from_the_command(tmp_path: Path) -> None:
    env = {**os.environ, "LITELLM_LOCAL_MODEL_COST_MAP": "True"}
    for bad, flag in BAD_FLAGS[:3]:
        done = subprocess.run(
            [sys.executable, "-m", "delta", "eval", "--out", str(tmp_path / "x"), *bad],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert done.returncode == 2, done.stderr
        assert "Traceback" not in done.stderr and f"argument {flag}:" in done.stderr
        assert done.stderr.startswith("usage: delta eval")


def test_ray_address_needs_the_ray_executor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x"
    assert main(["eval", "--ray-address", "127.0.0.1:1", "--out", str(out)]) == 2
    assert "--executor ray" in capsys.readouterr().err and not out.exists()


def test_sigkill_mid_run_then_resume_gives_one_record_per_trial(tmp_path: Path) -> None:
    out = tmp_path / "k"
    trials = 10
    held = trials + 2  # killed after the 12th of 20 records (the run pauses there)
    args = ["eval", "--methods", "llm-as-planner,delta", "--domains", "laundry",
            "--scenes", "ashgrove", "--trials", str(trials), "--out", str(out),
            "--optimal-time-limit", "0", "--no-report", "--budget-expansions", "3000"]  # fmt: skip
    log = tmp_path / "first.log"
    proc = start(args, log=log, DELTA_EVAL_HOLD=f"record:{held}")
    try:
        wait_for(out / ".hold", proc, log)
        assert proc.poll() is None, "the run ended before it could be killed"
        kill_and_check_no_orphans(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    results = out / "results.jsonl"
    killed = results.read_text().count("\n")
    assert killed == held
    done = run([*args, "--resume"], timeout=300)
    assert done.returncode == 0, done.stderr
    recs = [json.loads(x) for x in results.read_text().splitlines() if x.strip()]
    keys = [(r["method"], r["domain"], r["scene"], r["trial"]) for r in recs]
    assert len(keys) == len(set(keys)) == 2 * trials
    assert all(r["outcome"] == "success" for r in recs)
    assert f"{2 * trials - killed} trials run, {killed} already done" in done.stdout


def test_eval_then_report_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "e"
    code = main(["eval", "--methods", "llm-as-planner,llm-genplan", "--domains", "laundry",
                 "--trials", "2", "--out", str(out), "--optimal-time-limit", "0",
                 "--budget-expansions", "3000",
                 "--error-rate", "0.5", "--seed", "3", "--quiet"])  # fmt: skip
    assert code == 0
    assert (out / "report.md").exists() and (out / "table2.csv").exists()
    capsys.readouterr()
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--print"]) == 0
    text = capsys.readouterr().out
    assert "Table II" in text and "llm-genplan" in text
    for name in ("report.md", "table2.csv", "table3.csv", "failures.csv"):
        assert (tmp_path / "rep" / name).exists()
    assert main(["report", str(tmp_path / "nothing")]) == 2


def test_progress_on_stderr_and_nothing_with_quiet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "--methods", "llm-as-planner", "--domains", "laundry", "--trials", "2",
            "--budget-expansions", "3000", "--no-report"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "loud")]) == 0
    err = capsys.readouterr().err
    assert "delta eval: optimal plans 1/1 done" in err  # the precompute shows too
    assert "delta eval: trials 2/2 done, 0 failed" in err and "ETA" in err
    assert main([*argv, "--out", str(tmp_path / "quiet"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
