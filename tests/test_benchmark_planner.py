"""``benchmarks/planner.py``: short runs are repeated and the row keeps their median."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest
from conftest import IPC, ROOT, require_shared


def _bench() -> ModuleType:
    path = ROOT / "benchmarks" / "planner.py"
    spec = importlib.util.spec_from_file_location("delta_bench_planner", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_median_of_repeats() -> None:
    bench = _bench()
    run = bench.Run
    first = run("solved", 11, 0.30, 0.50, 98, 92)
    again = [run("solved", 11, 0.10, 0.40, 98, 92), run("solved", 11, 0.20, 0.90, 98, 92)]
    m = bench._median_run(first, again)
    assert (m.search_s, m.total_s, m.runs) == (0.20, 0.50, 3)
    assert (m.status, m.cost, m.expanded, m.eulj) == ("solved", 11, 98, 92)
    # imprecise (log-stamp) timing in any run makes the median imprecise
    rough = run("solved", 11, 0.10, 0.40, 98, 92, precise=False)
    assert bench._median_run(first, [rough]).precise is False


def test_a_differing_repeat_keeps_the_first_run(capsys: pytest.CaptureFixture[str]) -> None:
    bench = _bench()
    first = bench.Run("solved", 11, 0.30, 0.50, 98, 92)
    other = bench.Run("solved", 12, 0.10, 0.40, 98, 92)
    assert bench._median_run(first, [other]) is first
    assert "a repeat differs" in capsys.readouterr().err
    # pyperplan's expansions change with its hash seed: not a difference
    seeded = bench.Run("solved", 11, 0.10, 0.40, 97, None)
    m = bench._median_run(first, [seeded])
    assert m.runs == 2 and m.expanded == 98


def test_short_runs_are_repeated(tmp_path: Path) -> None:
    require_shared(IPC / "gripper" / "prob01.pddl")
    bench = _bench()
    out = tmp_path / "out.json"
    args = ["--suites", "ipc", "--tasks", "gripper/prob01", "--repeat", "3"]
    args += ["--peers", str(tmp_path / "no-peers"), "--json", str(out)]
    assert bench.main(args) == 0
    (row,) = json.loads(out.read_text())["rows"]
    ours = row["runs"]["ours"]
    assert ours["status"] == "solved_optimally" and ours["cost"] == 11
    assert ours["runs"] == 3 and ours["search_s"] > 0


def test_repeat_must_be_positive(capsys: pytest.CaptureFixture[str]) -> None:
    bench = _bench()
    with pytest.raises(SystemExit) as e:
        bench.main(["--repeat", "0"])
    assert e.value.code == 2
    assert "--repeat must be at least 1 (got 0)" in capsys.readouterr().err
