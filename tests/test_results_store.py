"""ResultsStore: durable appends, torn lines, duplicates and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from delta.errors import InputError
from delta.evaluation.store import ResultsStore, ResultsWarning, pending


def rec(trial: int, outcome: str = "success", method: str = "delta") -> dict[str, object]:
    return {"method": method, "domain": "d", "scene": "s", "trial": trial, "outcome": outcome}


def test_append_is_durable_and_refuses_duplicates(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    with ResultsStore(path) as store:
        assert store.append(rec(0))
        assert not store.append(rec(0, "unsolvable"))
        assert store.append(rec(1))
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["outcome"] == "success"


def test_existing_results_need_resume(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    with ResultsStore(path) as store:
        store.append(rec(0))
    with pytest.raises(InputError, match="resume"):
        ResultsStore(path)


def test_resume_drops_torn_line_and_retries_llm_errors(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    path.write_text(
        json.dumps(rec(0)) + "\n" + json.dumps(rec(1, "llm_error")) + "\n" + '{"method": "del'
    )
    with pytest.warns(ResultsWarning, match="cut short"), ResultsStore(path, resume=True) as store:
        assert store.done == {("delta", "d", "s", 0)}
        todo = pending([("delta", "d", "s", t) for t in range(3)], store)
        assert todo == [("delta", "d", "s", 1), ("delta", "d", "s", 2)]
        for _, _, _, t in todo:
            store.append(rec(t))
    records = ResultsStore.load(tmp_path)
    assert sorted(int(r["trial"]) for r in records) == [0, 1, 2]  # type: ignore[call-overload]
    assert len(path.read_text().splitlines()) == 3


def test_corrupt_middle_line_is_a_located_error(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(rec(0)) + "\nnot json\n" + json.dumps(rec(1)) + "\n")
    with pytest.raises(InputError) as info:
        ResultsStore(path, resume=True)
    assert info.value.line == 2


WRITER = """
import sys, time
from delta.evaluation.store import ResultsStore, pending
store = ResultsStore(sys.argv[1], resume=True)
keys = [("m", "d", "s", t) for t in range(int(sys.argv[2]))]
for k in pending(keys, store):
    store.append({"method": k[0], "domain": k[1], "scene": k[2], "trial": k[3],
                  "outcome": "success", "pad": "x" * 2000})
    time.sleep(0.002)
"""


def test_sigkill_mid_run_then_resume_gives_one_record_per_trial(tmp_path: Path) -> None:
    path = tmp_path / "results.jsonl"
    n = 400
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(n)], env=env)
    deadline = time.time() + 20
    while time.time() < deadline and (not path.exists() or path.stat().st_size < 20_000):
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(ResultsStore.load(path))
    assert 0 < done_before < n
    subprocess.run([sys.executable, "-c", WRITER, str(path), str(n)], env=env, check=True)
    keys = [json.loads(line)["trial"] for line in path.read_text().splitlines()]
    assert sorted(keys) == list(range(n))
