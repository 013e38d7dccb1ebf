"""Aggregates of trial records: the tables of the report.

Every function takes the records of a ``results.jsonl`` (dictionaries, see
``docs/evaluation.md``) and returns plain rows, so the report can render
them as Markdown, CSV or plots.

* :func:`success_table`: success rate per method and domain, averaged over
  scenes (the paper's Table II);
* :func:`planning_table`: plan length against the optimum, planning time and
  expanded nodes per domain x scene (the paper's Table III);
* :func:`failure_table`: failures per method, stage and outcome (Fig. 4);
* :func:`robustness_table`: success rate against the injected error rate,
  per method and repair limit;
* :func:`cost_table`: tokens, cost, latency and repairs per method.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from statistics import mean
from typing import Any

__all__ = [
    "TABLE3_METHODS",
    "cost_table",
    "failure_table",
    "method_order",
    "planning_table",
    "robustness_table",
    "success_table",
]

Record = Mapping[str, Any]

#: Methods whose planning statistics Table III shows (with and without decomposition).
TABLE3_METHODS: tuple[str, ...] = ("delta", "delta-nodp", "llm+p")

_ORDER = ("llm-as-planner", "llm+p", "llm-genplan", "sayplan", "delta-nodp", "delta")


def _ok(r: Record) -> bool:
    return r.get("outcome") == "success"


def _base(r: Record) -> str:
    return str(r.get("base_method") or r["method"])


def method_order(methods: Iterable[str]) -> list[str]:
    """Method labels in the paper's order (baselines first, DELTA last), others after."""

    def key(m: str) -> tuple[int, str]:
        base = m.split("@", 1)[0]
        return (_ORDER.index(base) if base in _ORDER else len(_ORDER), m)

    return sorted(set(methods), key=key)


def _rate(records: Sequence[Record]) -> float | None:
    return sum(1 for r in records if _ok(r)) / len(records) if records else None


def _mean(values: Iterable[Any]) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return mean(vals) if vals else None


def success_table(records: Iterable[Record]) -> tuple[list[str], list[str], dict[str, Any]]:
    """``(methods, domains, rates)``: ``rates[method][domain]`` is the success rate (0..1).

    Each domain's rate is the mean over its scenes of the per-scene rate;
    ``rates[method]["all"]`` is the mean over domains.  Missing cells are
    absent.
    """
    cells: dict[str, dict[str, dict[str, list[Record]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for r in records:
        cells[str(r["method"])][str(r["domain"])][str(r["scene"])].append(r)
    methods = method_order(cells)
    domains = sorted({d for m in cells.values() for d in m})
    rates: dict[str, Any] = {}
    for m in methods:
        row: dict[str, float] = {}
        for d, scenes in cells[m].items():
            per_scene = [x for x in (_rate(v) for v in scenes.values()) if x is not None]
            if per_scene:
                row[d] = mean(per_scene)
        if row:
            row["all"] = mean(row[d] for d in domains if d in row)
        rates[m] = row
    return methods, domains, rates


def planning_table(
    records: Iterable[Record], optimal: Mapping[str, Any] | None = None
) -> tuple[list[str], list[dict[str, Any]]]:
    """``(methods, rows)``: one row per domain x scene with the optimum and, per method,
    ``"<m>:length"`` (mean over successful trials), ``"<m>:time"`` (mean planning
    seconds over trials that planned), ``"<m>:expanded"``, ``"<m>:solved"``
    (successes) and ``"<m>:trials"``, ``"<m>:timeouts"``.  ``optimal`` (the
    ``optimal.json`` table, by ``domain/scene``) overrides the records'
    ``optimal_length``.
    """
    recs = [r for r in records if _base(r) in TABLE3_METHODS]
    methods = method_order({str(r["method"]) for r in recs})
    groups: dict[tuple[str, str], dict[str, list[Record]]] = defaultdict(lambda: defaultdict(list))
    best: dict[tuple[str, str], Any] = {}
    for r in recs:
        key = (str(r["domain"]), str(r["scene"]))
        groups[key][str(r["method"])].append(r)
        if r.get("optimal_length") is not None:
            best[key] = r["optimal_length"]
    for k, entry in (optimal or {}).items():
        domain, _, scene = k.partition("/")
        if isinstance(entry, Mapping) and entry.get("length") is not None:
            best[(domain, scene)] = entry["length"]
    rows: list[dict[str, Any]] = []
    for key in sorted(groups):
        row: dict[str, Any] = {"domain": key[0], "scene": key[1], "optimal": best.get(key)}
        for m in methods:
            rs = groups[key].get(m, [])
            if not rs:
                continue
            good = [r for r in rs if _ok(r)]
            row[f"{m}:length"] = _mean(r.get("plan_length") for r in good)
            row[f"{m}:time"] = _mean(r.get("planning_time") for r in rs)
            row[f"{m}:expanded"] = _mean(r.get("expanded") for r in rs)
            row[f"{m}:solved"] = len(good)
            row[f"{m}:trials"] = len(rs)
            row[f"{m}:timeouts"] = sum(1 for r in rs if r.get("outcome") == "planner_timeout")
        rows.append(row)
    return methods, rows


def failure_table(records: Iterable[Record]) -> list[dict[str, Any]]:
    """Failed trials counted by ``method``, ``stage`` (the failed stage) and ``outcome``."""
    counts: dict[tuple[str, str, str], int] = defaultdict(int)
    totals: dict[str, int] = defaultdict(int)
    for r in records:
        totals[str(r["method"])] += 1
        if _ok(r):
            continue
        stage = str(r.get("failed_stage") or "-")
        counts[(str(r["method"]), stage, str(r.get("outcome")))] += 1
    order = {m: i for i, m in enumerate(method_order(totals))}
    rows: list[dict[str, Any]] = [
        {
            "method": m,
            "stage": s,
            "outcome": o,
            "count": n,
            "share": n / totals[m] if totals[m] else 0.0,
        }
        for (m, s, o), n in counts.items()
    ]
    rows.sort(
        key=lambda x: (
            order[str(x["method"])],
            -int(x["count"]),
            str(x["stage"]),
            str(x["outcome"]),
        )
    )
    return rows


def robustness_table(records: Iterable[Record]) -> tuple[list[float], list[dict[str, Any]]]:
    """``(error_rates, rows)``: success rate per (base method, repair limit) and error rate.

    Each row has ``method``, ``repair``, ``rates`` (error rate -> success
    rate, over every trial at that point) and ``counts`` (error rate ->
    ``(successes, trials)``).  Empty when all records share one
    error rate.
    """
    groups: dict[tuple[str, str], dict[float, list[Record]]] = defaultdict(
        lambda: defaultdict(list)
    )
    rates_seen: set[float] = set()
    for r in records:
        rate = float(r.get("error_rate") or 0.0)
        rates_seen.add(rate)
        rep = r.get("repair_limit")
        groups[(_base(r), "default" if rep is None else str(rep))][rate].append(r)
    if len(rates_seen) < 2 and len({k[1] for k in groups}) < 2:
        return [], []
    error_rates = sorted(rates_seen)
    order = {m: i for i, m in enumerate(method_order(k[0] for k in groups))}
    rows = []
    for (m, rep), by_rate in sorted(groups.items(), key=lambda kv: (order[kv[0][0]], kv[0][1])):
        rows.append(
            {
                "method": m,
                "repair": rep,
                "rates": {e: _rate(v) for e, v in by_rate.items()},
                "counts": {e: (sum(1 for r in v if _ok(r)), len(v)) for e, v in by_rate.items()},
                "trials": sum(len(v) for v in by_rate.values()),
            }
        )
    return error_rates, rows


def cost_table(records: Iterable[Record]) -> list[dict[str, Any]]:
    """Per method: trials, mean tokens, total cost, mean LLM latency, mean LLM calls and repairs."""
    by: dict[str, list[Record]] = defaultdict(list)
    for r in records:
        by[str(r["method"])].append(r)
    rows = []
    for m in method_order(by):
        rs = by[m]
        costs = [float(r["cost"]) for r in rs if r.get("cost") is not None]
        rows.append(
            {
                "method": m,
                "trials": len(rs),
                "success_rate": _rate(rs),
                "tokens": _mean(r.get("tokens") for r in rs),
                "cost": sum(costs) if costs else None,
                "latency_s": _mean(r.get("latency_s") for r in rs),
                "llm_calls": _mean(r.get("llm_calls") for r in rs),
                "repairs": _mean(r.get("repair_attempts") for r in rs),
            }
        )
    return rows
