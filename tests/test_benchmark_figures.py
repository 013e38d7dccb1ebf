"""The benchmark figures page is made from the result files, and says what is met."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

from conftest import ROOT


def _figures() -> ModuleType:
    path = ROOT / "benchmarks" / "figures.py"
    spec = importlib.util.spec_from_file_location("delta_bench_figures", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_figures_render_the_results_side_by_side(tmp_path: Path) -> None:
    figures = _figures()
    memory = [
        {
            "task": "gripper/prob04",
            "fd": {"cost": 29.0, "expanded": 66170.0, "search_s": 1.0, "search_peak_kb": 10240,
                   "children_peak_kb": 25600},
            "ours": {"cost": 29, "expanded": 66167, "time": {"search": 4.0},
                     "peak_kb": 40960, "baseline_kb": 24576},
        },
        {
            "task": "storage/p01",
            "fd": {"cost": 3.0, "expanded": 4.0, "search_s": 0.0, "search_peak_kb": 10240,
                   "children_peak_kb": 25600},
            "ours": {"cost": 3, "expanded": 4, "time": {"search": 0.0},
                     "peak_kb": 20000, "baseline_kb": 19000},
        },
    ]  # fmt: skip
    (tmp_path / "memory.json").write_text(json.dumps(memory))
    records = [
        {"problem": "ref:parole/dining", "pruning": "orbit", "status": "solved", "cost": 33,
         "expanded": 3205, "cpu_s": 0.15},
        {"problem": "ref:allensville/office", "pruning": "orbit", "status": "timeout",
         "cost": None, "expanded": None, "cpu_s": 59.0},
    ]  # fmt: skip
    (tmp_path / "undecomposed.jsonl").write_text("\n".join(json.dumps(r) for r in records))
    page = figures.render(tmp_path, "a test machine")
    assert "| gripper/prob04 | 29 / 29 | 66,170 / 66,167 | 1.00 / 4.00 |" in page
    assert "| 10.0 | 25.0 | 40.0 | 24.0 | 4.0x | 1.6x |" in page
    assert "Met on 1 of 2 tasks; ratios 2.0x-4.0x." in page
    assert "| ref:parole/dining | 33 / 63,693 / 3.6 | solved, 33, 3,205, 0.1 |" in page
    assert "| ref:allensville/office | timeout | timeout, -, -, 59.0 |" in page
    assert "Not met: 1 of the 9 reference problems" in page
    assert "shelbiana/clean" in page


def test_figures_say_how_to_make_missing_results(tmp_path: Path) -> None:
    page = _figures().render(tmp_path, "a test machine")
    assert "no results: run `benchmarks/memory.py --json" in page
    assert "no results: run `benchmarks/undecomposed.py --json" in page
