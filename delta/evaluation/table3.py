"""Table III of the DELTA paper, recomputed on the authors' release.

For every (scene, task) pair of a release with a ground-truth cost,
:func:`reproduce_table3` runs

(a) DELTA's decomposed planning: the authors' domain and problem (or the
    problem compiled from the scene graph where the release has none) and
    the task's ``subgoal_pddl``, planned as a chain of accumulating
    sub-problems, with the order search and the plan improvement of
    :mod:`delta.planning.chain` (:meth:`delta.pipeline.Pipeline.reference`);
(b) the undecomposed optimal planner (A* with LM-cut) on the same problem
    within the time limit;

and puts our figures beside the paper's (carried in
``delta/datasets/data/release/release.json``).  Every plan of (a) is checked
by the validator against the authors' domain and problem.

Semantics of the sub-goals, against the paper's Algorithm 1: sub-problem
``k`` starts in the state where sub-plan ``k - 1`` ended (as in the paper);
its goal is sub-goal ``k`` *together with every earlier sub-goal* (the paper
states sub-goal ``k`` alone; the authors' own sub-goals repeat an earlier
fact where a later step would undo it, e.g. laundry, but not everywhere, and
chained alone the office sub-goals leave the full goal false).  The last
sub-problem's goal is therefore the conjunction of all sub-goals, which is
the problem's goal; where it is not (a decomposition that misses a goal
fact), one more sub-problem plans the full goal from where the chain ended.
The paper's LLM chose the order of the sub-goals; here the order search may
plan them in any order (under accumulation every order ends in the same full
goal), and the improvement may re-plan windows of two or three sub-plans.
"""

from __future__ import annotations

import math
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from delta.datasets.release import Release, ReleasePair
from delta.planning.planner import NativePlanner, PlanStatus

__all__ = ["Table3", "Table3Row", "UndecomposedResult", "reproduce_table3"]


@dataclass
class UndecomposedResult:
    """(b): the undecomposed optimal planner on the pair's problem."""

    status: str
    length: int | None = None
    expanded: int | None = None
    time_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dict(self.__dict__)


@dataclass
class Table3Row:
    """One pair: the paper's figures, ours for (a) and (b), and why where it matters.

    ``status`` is ``"ok"`` (a valid plan), ``"failed"`` (no valid plan: see
    ``reason``) or ``"missing"`` (the release lacks the pair's files).
    """

    scene: str
    task: str
    status: str
    gt_length: int | None = None
    paper_length: int | None = None
    length: int | None = None
    valid: bool | None = None
    plan: list[str] | None = None
    decomposition: str | None = None
    expanded: int | None = None
    time_s: float | None = None
    undecomposed: UndecomposedResult | None = None
    reason: str | None = None
    """Why the row is missing or failed, or why its plan stays above GT."""
    problem_source: str | None = None
    given_length: int | None = None
    """The plan length of the authors' sub-goal order, before reordering and improvement."""
    order: list[int] = field(default_factory=list)
    chain_expanded: int | None = None
    search_expanded: int | None = None
    improve_expanded: int | None = None
    search_complete: bool | None = None
    """Whether the order search tried every order (``None`` where it did not run)."""
    chain_time_s: float | None = None
    paper: dict[str, float | int] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def node_ratio(self) -> float | None:
        """Undecomposed expansions per decomposed expansion (a lower bound after a time-out)."""
        u = self.undecomposed
        if u is None or u.expanded is None or not self.expanded:
            return None
        return u.expanded / self.expanded

    @property
    def time_ratio(self) -> float | None:
        """Undecomposed seconds per decomposed second (a lower bound after a time-out)."""
        u = self.undecomposed
        if u is None or u.time_s is None or not self.time_s:
            return None
        return u.time_s / self.time_s

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the keys of ``delta reproduce table3 --json``)."""
        d = dict(self.__dict__)
        d["undecomposed"] = self.undecomposed.to_dict() if self.undecomposed else None
        d["node_ratio"] = self.node_ratio
        d["time_ratio"] = self.time_ratio
        return d


@dataclass
class Table3:
    """The rows, the settings they were made with, and the overall reductions."""

    rows: list[Table3Row]
    data: str
    time_limit: float | None
    provenance: dict[str, Any] = field(default_factory=dict)

    def totals(self) -> dict[str, Any]:
        """Counts, and the overall node and time reduction over the pairs where both (a)
        and (b) ran.

        ``within_bound`` counts the plans no longer than the paper's DELTA length,
        or than GT where the paper has no figure (laundry); ``at_gt`` those of GT
        length.  ``lower_bound`` is true when some undecomposed search hit the time
        limit (its expansions and seconds so far are counted, so the true
        reduction is larger).
        """
        both = [
            r
            for r in self.rows
            if r.status == "ok"
            and r.undecomposed is not None
            and r.undecomposed.expanded is not None
            and r.undecomposed.time_s is not None
        ]
        dec_nodes = sum(r.expanded or 0 for r in both)
        und_nodes = sum(r.undecomposed.expanded or 0 for r in both if r.undecomposed)
        dec_time = sum(r.time_s or 0.0 for r in both)
        und_time = sum(r.undecomposed.time_s or 0.0 for r in both if r.undecomposed)
        ok = [r for r in self.rows if r.status == "ok"]
        return {
            "pairs": len(self.rows),
            "planned": len(ok),
            "valid": sum(1 for r in ok if r.valid),
            "at_gt": sum(1 for r in ok if r.gt_length is not None and r.length == r.gt_length),
            "within_bound": sum(
                1
                for r in ok
                if r.length is not None
                and (r.paper_length if r.paper_length is not None else r.gt_length) is not None
                and r.length <= (r.paper_length if r.paper_length is not None else r.gt_length or 0)
            ),
            "compared": len(both),
            "decomposed_expanded": dec_nodes,
            "undecomposed_expanded": und_nodes,
            "node_reduction": und_nodes / dec_nodes if dec_nodes else None,
            "decomposed_time_s": dec_time,
            "undecomposed_time_s": und_time,
            "time_reduction": und_time / dec_time if dec_time else None,
            "lower_bound": any(
                r.undecomposed is not None and r.undecomposed.status != "solved_optimally"
                for r in both
            ),
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``{"rows": [...], "summary": {...}, ...}``."""
        return {
            "rows": [r.to_dict() for r in self.rows],
            "summary": self.totals(),
            "data": self.data,
            "time_limit": self.time_limit,
            "provenance": self.provenance,
        }

    def closing_line(self) -> str:
        """The overall node and time reduction in one sentence."""
        t = self.totals()
        if not t["compared"]:
            return "no pair was planned both ways"
        bound = "at least " if t["lower_bound"] else ""

        def factor(x: float | None, fewer: str, more: str) -> str:
            if x is None:
                return f"as many {fewer.split()[-1]}"
            if x >= 1:
                return f"{bound}{_x(x)} {fewer}"
            return f"{_x(1 / x)} {more}"

        nodes = factor(t["node_reduction"], "fewer nodes", "more nodes")
        secs = factor(t["time_reduction"], "less time", "more time")
        return (
            f"over {t['compared']} pairs, decomposed planning expanded {nodes} "
            f"({t['decomposed_expanded']:,} against {t['undecomposed_expanded']:,} undecomposed) "
            f"and took {secs} ({t['decomposed_time_s']:.2f} s against "
            f"{t['undecomposed_time_s']:.2f} s)"
        )

    def to_markdown(self, *, command: str | None = None) -> str:
        """The table in the paper's form, ours beside the paper's, as a Markdown page."""
        lines = ["# Table III of the DELTA paper, recomputed", ""]
        if command:
            lines += [
                "This page is written by the command below; do not edit it by hand.",
                "",
                "```console",
                f"$ {command}",
                "```",
                "",
            ]
        prov = self.provenance
        if prov:
            lines.append(
                "Made with delta "
                + str(prov.get("delta_version"))
                + f" on Python {prov.get('python')} ({prov.get('platform')}), "
                + ("compiled" if prov.get("compiled") else "pure-Python")
                + " planner, undecomposed time limit "
                + (f"{self.time_limit:g} s" if self.time_limit is not None else "none")
                + "."
            )
            lines.append("")
        lines += [
            "Lengths are plan lengths; GT is the task file's optimal length (`gt_cost`). "
            "(a) is DELTA's decomposed planning, (b) the undecomposed optimal planner "
            "(A* with LM-cut) on the same problem; `>` marks a search stopped by the time "
            "limit (its figures are what it had done by then). Expansions of (a) count "
            "every search: the chain's sub-problems, the order search and the plan "
            "improvement.",
            "",
            "| pair | GT | paper DELTA | ours | valid | decomposition | (a) expanded | "
            "paper (a) expanded | (b) expanded | paper (b) expanded | (a) s | (b) s | "
            "nodes (b)/(a) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in self.rows:
            pair = f"{r.scene} {r.task}"
            if r.status == "missing":
                lines.append(
                    f"| {pair} | {_n(r.gt_length)} | {_n(r.paper_length)} | "
                    f"missing: {r.reason} | | | | | | | | | |"
                )
                continue
            paper = r.paper or {}
            u = r.undecomposed
            over = ">" if u is not None and u.status != "solved_optimally" else ""
            lines.append(
                f"| {pair} | {_n(r.gt_length)} | {_n(r.paper_length)} | {_n(r.length)} | "
                f"{'yes' if r.valid else 'NO'} | {r.decomposition or ''} | {_n(r.expanded)} | "
                f"{_n(paper.get('paper_expanded'))} | "
                f"{over}{_n(u.expanded if u else None)} | "
                f"{_n(paper.get('paper_undecomposed_expanded'))} | "
                f"{_s(r.time_s)} | {over}{_s(u.time_s if u else None)} | "
                f"{over}{_x(r.node_ratio)} |"
            )
        lines += ["", self.closing_line() + ".", ""]
        reasons = [r for r in self.rows if r.reason]
        if reasons:
            lines += ["Notes:", ""]
            lines += [f"- {r.scene} {r.task}: {r.reason}" for r in reasons]
            lines.append("")
        return "\n".join(lines)


def _n(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not x.is_integer():
        return f"{x:g}"
    return f"{int(x):,}"


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}" if x < 10 else f"{x:.1f}"


def _x(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:,.0f}x" if x >= 10 else f"{x:.1f}x" if x >= 1 else f"{x:.2f}x"


def provenance() -> dict[str, Any]:
    """Versions and settings a reader needs to trust the figures."""
    import delta
    import delta._native as native

    status = native.status()
    return {
        "delta_version": delta.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "compiled": bool(status) and all(v == "compiled" for v in status.values()),
        "argv": list(sys.argv),
    }


def _row_for(
    release: Release,
    pair: ReleasePair,
    *,
    time_limit: float | None,
    undecomposed: bool,
    pipeline_options: dict[str, Any],
) -> Table3Row:
    from delta.errors import InputError
    from delta.pipeline import Pipeline
    from delta.planning.validate import validate

    paper = None
    try:
        from delta.datasets.release import paper_figures

        paper = paper_figures(pair.task, pair.scene)
    except KeyError:  # pragma: no cover - the table is data shipped with delta
        paper = None
    row = Table3Row(
        scene=pair.scene,
        task=pair.task,
        status="missing",
        gt_length=pair.gt_length,
        paper_length=int(paper["paper_length"]) if paper else None,
        paper=paper,
    )
    if pair.missing:
        row.reason = "the release has no " + " and no ".join(pair.missing)
        return row
    try:
        inst = release.instance(pair.scene, pair.task)
        problem = inst.problem()
        inst.subgoals  # noqa: B018 - a sub-goal that does not fit is this row's failure
    except InputError as e:
        row.status = "failed"
        row.reason = e.format().splitlines()[0]
        return row
    row.problem_source = inst.problem_source
    row.notes = list(inst.notes)
    t0 = time.perf_counter()
    result = Pipeline.reference(time_limit=time_limit, **pipeline_options).run(task=inst)
    row.time_s = time.perf_counter() - t0
    a = result.artifacts
    part = a.get("autoregressive_planning_partial")

    def get(key: str) -> Any:
        return a[key] if key in a else getattr(part, key, None)

    row.decomposition = get("decomposition")
    row.expanded = get("expanded")
    row.chain_expanded = get("chain_expanded")
    row.search_expanded = get("search_expanded")
    row.improve_expanded = get("improve_expanded")
    row.search_complete = get("search_complete")
    given = get("given_cost")
    row.given_length = int(given) if given is not None else None
    row.order = [k + 1 for k in (get("order") or [])]
    row.notes += list(get("notes") or [])
    chain_secs = sum(r.seconds for r in (get("chain_records") or []))
    row.chain_time_s = chain_secs
    plan = result.plan
    if plan is None:
        row.status = "failed"
        row.reason = result.error or "no plan"
    else:
        report = validate(inst.domain, problem, plan)
        row.status = "ok" if report.valid else "failed"
        row.valid = report.valid
        row.length = len(plan)
        row.plan = plan.to_strings()
        if not report.valid:
            row.reason = f"the plan does not validate: {report.message}"
        elif row.gt_length is not None and row.length > row.gt_length:
            row.reason = _above_gt(row, get)
    if undecomposed:
        row.undecomposed = _undecomposed(inst.domain, problem, time_limit)
    return row


def _above_gt(row: Table3Row, get: Any) -> str:
    why = [f"{row.length} steps against GT {row.gt_length}"]
    complete = get("search_complete")
    if complete is None:
        why.append("the order search did not run")
    elif complete:
        why.append("the order search tried every order: no chain of optimal sub-plans is shorter")
    else:
        why.append(
            f"the order search did not try every order ({get('search_skipped')} trial "
            "sub-plans stopped at their node budget)"
        )
    notes = " ".join(get("notes") or [])
    if "plan improvement: no window got shorter" in notes:
        why.append("no window of 2-3 consecutive sub-plans could be re-planned shorter")
    return "; ".join(why)


def _undecomposed(domain: Any, problem: Any, time_limit: float | None) -> UndecomposedResult:
    t0 = time.perf_counter()
    res = NativePlanner().solve(domain, problem, time_limit=time_limit)
    secs = time.perf_counter() - t0
    status = res.status.value
    if res.status is PlanStatus.TIMEOUT:
        status = "timeout"
    return UndecomposedResult(
        status=status,
        length=len(res.plan) if res.plan is not None else None,
        expanded=res.expanded,
        time_s=secs,
    )


def reproduce_table3(
    release: Release | str,
    *,
    time_limit: float | None = 60.0,
    tasks: Sequence[str] | None = None,
    scenes: Sequence[str] | None = None,
    undecomposed: bool = True,
    on_row: Any = None,
    **pipeline_options: Any,
) -> Table3:
    """Table III on ``release`` (a :class:`~delta.datasets.Release` or its folder).

    ``tasks`` and ``scenes`` restrict the pairs (task aliases work);
    ``time_limit`` bounds (b), and each sub-problem of (a); ``undecomposed``
    false skips (b).  ``on_row(row)`` is called as each row is done.  Further
    keywords go to :meth:`~delta.pipeline.Pipeline.reference` (``order``,
    ``improve``, node budgets).
    """
    rel = release if isinstance(release, Release) else Release(release)
    names = [rel.resolve_task(t) for t in tasks] if tasks else None
    rows = []
    for pair in rel.pairs(names):
        if scenes and pair.scene not in scenes:
            continue
        row = _row_for(
            rel,
            pair,
            time_limit=time_limit,
            undecomposed=undecomposed,
            pipeline_options=dict(pipeline_options),
        )
        rows.append(row)
        if on_row is not None:
            on_row(row)
    return Table3(rows, str(rel.root), time_limit, provenance())
