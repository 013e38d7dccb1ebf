"""The report's aggregates and files, on hand-made records."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from delta.evaluation.metrics import (
    cost_table,
    failure_table,
    method_order,
    planning_table,
    robustness_table,
    success_table,
)
from delta.evaluation.report import render_markdown, write_report


def rec(method: str, domain: str, scene: str, trial: int, outcome: str = "success",
        **extra: Any) -> dict[str, Any]:  # fmt: skip
    r: dict[str, Any] = {
        "method": method, "base_method": method.split("@")[0], "domain": domain,
        "scene": scene, "trial": trial, "outcome": outcome, "model": "simulated",
        "error_rate": 0.0, "repair_limit": None, "tokens": 100, "cost": 0.01,
        "latency_s": 0.5, "llm_calls": 4, "repair_attempts": 0,
        "failed_stage": None if outcome == "success" else "problem_generation",
    }  # fmt: skip
    r.update(extra)
    return r


RECORDS = [
    # laundry: scene a 2/2, scene b 0/2 -> mean over scenes 50% (not pooled 2/4 by chance: see c)
    rec("delta", "laundry", "a", 0), rec("delta", "laundry", "a", 1),
    rec("delta", "laundry", "b", 0, "wrong_topology"), rec("delta", "laundry", "b", 1, "wrong_topology"),
    # pc: one scene with 1 of 4 successes, one with 1 of 1 -> per-scene mean 62.5%, pooled 40%
    rec("delta", "pc", "a", 0), rec("delta", "pc", "a", 1, "missing_attribute"),
    rec("delta", "pc", "a", 2, "missing_attribute"), rec("delta", "pc", "a", 3, "parse_error"),
    rec("delta", "pc", "b", 0),
    rec("llm+p", "laundry", "a", 0, "planner_timeout", failed_stage="autoregressive_planning"),
]  # fmt: skip


def test_success_table_averages_scenes() -> None:
    methods, domains, rates = success_table(RECORDS)
    assert methods == ["llm+p", "delta"]  # the paper's order: baselines first, DELTA last
    assert domains == ["laundry", "pc"]
    assert rates["delta"]["laundry"] == pytest.approx(0.5)
    assert rates["delta"]["pc"] == pytest.approx((0.25 + 1.0) / 2)
    assert rates["delta"]["all"] == pytest.approx((0.5 + 0.625) / 2)
    assert rates["llm+p"] == {"laundry": 0.0, "all": 0.0}


def test_failure_table_counts_by_stage_and_outcome() -> None:
    rows = failure_table(RECORDS)
    got = {(r["method"], r["stage"], r["outcome"]): r["count"] for r in rows}
    assert got == {
        ("delta", "problem_generation", "wrong_topology"): 2,
        ("delta", "problem_generation", "missing_attribute"): 2,
        ("delta", "problem_generation", "parse_error"): 1,
        ("llm+p", "autoregressive_planning", "planner_timeout"): 1,
    }
    share = next(r["share"] for r in rows if r["outcome"] == "parse_error")
    assert share == pytest.approx(1 / 9)


def test_planning_table_rows_per_pair() -> None:
    recs = [
        rec("delta", "pc", "a", 0, plan_length=30, planning_time=0.5, expanded=100, optimal_length=28),
        rec("delta", "pc", "a", 1, plan_length=32, planning_time=1.5, expanded=300, optimal_length=28),
        rec("delta-nodp", "pc", "a", 0, "planner_timeout", planning_time=10.0, expanded=9000),
        rec("sayplan", "pc", "a", 0, plan_length=40),
    ]  # fmt: skip
    methods, rows = planning_table(recs)
    assert methods == ["delta-nodp", "delta"]
    (row,) = rows
    assert row["optimal"] == 28
    assert row["delta:length"] == 31 and row["delta:time"] == 1.0 and row["delta:expanded"] == 200
    assert row["delta-nodp:length"] is None and row["delta-nodp:timeouts"] == 1
    assert row["delta-nodp:solved"] == 0 and row["delta-nodp:trials"] == 1


def test_robustness_table_only_for_sweeps() -> None:
    assert robustness_table(RECORDS) == ([], [])
    recs = []
    for rate, rep, wins in ((0.0, 0, 2), (0.5, 0, 0), (0.0, 2, 2), (0.5, 2, 1)):
        for t in range(2):
            recs.append(
                rec(f"delta@err{rate:g}-rep{rep}", "laundry", "a", t,
                    "success" if t < wins else "parse_error", error_rate=rate, repair_limit=rep)
            )  # fmt: skip
    rates, rows = robustness_table(recs)
    assert rates == [0.0, 0.5]
    table = {r["repair"]: r["rates"] for r in rows}
    assert table == {"0": {0.0: 1.0, 0.5: 0.0}, "2": {0.0: 1.0, 0.5: 0.5}}
    assert "Robustness" in render_markdown(recs)


def test_cost_table_and_order() -> None:
    rows = cost_table(RECORDS)
    delta = next(r for r in rows if r["method"] == "delta")
    assert delta["trials"] == 9 and delta["cost"] == pytest.approx(0.09)
    assert delta["tokens"] == 100 and delta["success_rate"] == pytest.approx(4 / 9)
    assert method_order(["delta", "x", "llm-as-planner", "delta@err0-rep2"]) == [
        "llm-as-planner", "delta", "delta@err0-rep2", "x"
    ]  # fmt: skip


def test_write_report_files(tmp_path: Path) -> None:
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in RECORDS))
    rep = write_report(tmp_path, out=tmp_path / "out")
    assert rep.records == len(RECORDS)
    with (tmp_path / "out" / "table2.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    delta = next(r for r in rows if r["method"] == "delta")
    assert float(delta["laundry"]) == pytest.approx(0.5)
    with (tmp_path / "out" / "failures.csv").open() as fh:
        assert sum(int(r["count"]) for r in csv.DictReader(fh)) == 6
    text = rep.markdown.read_text()
    assert "| delta | 50% | 62% | 56% |" in text
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert rep.plots == [] and "matplotlib is not installed" in text
    else:
        assert all(p.exists() for p in rep.plots) and rep.plots


def test_report_takes_the_optimum_from_optimal_json(tmp_path: Path) -> None:
    recs = [rec("delta", "pc", "a", 0, plan_length=30, planning_time=0.5, expanded=10)]
    (tmp_path / "results.jsonl").write_text(json.dumps(recs[0]) + "\n")
    (tmp_path / "optimal.json").write_text(json.dumps({"pc/a": {"length": 28}}))
    write_report(tmp_path)
    with (tmp_path / "table3.csv").open() as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["optimal"] == "28" and row["delta:length"] == "30.0"


def test_report_json_has_intervals_paired_tests_and_provenance(tmp_path: Path) -> None:
    recs = [dict(r, executor="local", seed=0, git_commit="abc") for r in RECORDS]
    recs += [rec("llm+p", "laundry", "a", 1, "parse_error")]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    rep = write_report(tmp_path, plots=False)
    assert rep.json is not None and rep.html is None
    data = json.loads(rep.json.read_text())
    cell = next(s for s in data["success"] if (s["method"], s["domain"]) == ("delta", "pc"))
    assert (cell["successes"], cell["trials"]) == (2, 5)
    assert cell["ci_low"] == pytest.approx(0.1176, abs=1e-4)
    assert cell["ci_high"] == pytest.approx(0.7693, abs=1e-4)
    (pair,) = data["paired"]  # delta and llm+p share laundry/a trials 0 and 1
    assert (pair["a"], pair["b"], pair["pairs"], pair["b_only"]) == ("llm+p", "delta", 2, 2)
    assert pair["p_value"] == pytest.approx(0.5)
    assert data["provenance"]["executor"] == {'"local"': 10, "null": 1}
    text = rep.markdown.read_text()
    assert "Wilson" in text and "McNemar" in text and "## Provenance" in text
    with (tmp_path / "paired.csv").open() as fh:
        assert float(next(csv.DictReader(fh))["p_value"]) == pytest.approx(0.5)
