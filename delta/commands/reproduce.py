"""Reproduce a table of the DELTA paper on the authors' release.

``delta reproduce table3 --data DIR`` plans every (scene, task) pair of the
release that has a ground-truth cost, (a) decomposed as DELTA does (the
authors' problem and ``subgoal_pddl``, with the order search and the plan
improvement) and (b) undecomposed with the optimal planner within
``--time-limit``, and prints the paper's figures beside ours, then the
overall node and time reduction.  ``--json`` prints one object,
``{"rows": [...], "summary": {...}}``; ``--out DIR`` also writes
``table3.json``, ``table3.md`` and one IPC plan file per pair under
``plans/``; ``--markdown FILE`` writes the Markdown page alone (the docs'
Table III page is made this way).

Exit codes: 0 every planned pair has a valid plan, 1 some pair has no valid
plan, 2 bad input (the message names the file and key or line).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from delta.errors import DatasetError, Diagnostic

__all__ = ["configure", "run"]

EXIT_OK = 0
EXIT_NO_PLAN = 1


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    return [t.strip() for t in text.split(",") if t.strip()] or None


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``delta reproduce``."""
    sub = parser.add_subparsers(dest="table", metavar="TABLE")
    p = sub.add_parser(
        "table3",
        help="Table III: plan lengths, expansions and times, decomposed and not",
        description=(__doc__ or "").strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--data", required=True, metavar="DIR", help="a folder laid out as the authors' release"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--time-limit",
        type=float,
        default=60.0,
        metavar="S",
        help="seconds for the undecomposed planner, and for each sub-problem (default 60)",
    )
    p.add_argument("--out", metavar="DIR", help="write table3.json, table3.md and plans/ here")
    p.add_argument("--markdown", metavar="FILE", help="write the table as a Markdown page")
    p.add_argument("--tasks", help="comma-separated tasks (default: all; 'cleaning' = 'clean')")
    p.add_argument("--scenes", help="comma-separated scenes (default: all)")
    p.add_argument(
        "--no-undecomposed",
        action="store_true",
        help="skip (b), the undecomposed planner",
    )


def _print_row(row: Any) -> None:
    pair = f"{row.scene}/{row.task}"
    if row.status == "missing":
        print(f"{pair:<24} missing: {row.reason}", flush=True)
        return
    if row.length is None:
        print(f"{pair:<24} no plan: {row.reason}", flush=True)
        return
    u = row.undecomposed
    und = ""
    if u is not None:
        und = (
            f" | undecomposed {u.status}"
            + (f", length {u.length}" if u.length is not None else "")
            + f", {u.expanded:,} expanded, {u.time_s:.2f} s"
        )
        if row.node_ratio is not None:
            und += f" | nodes {row.node_ratio:,.0f}x"
    paper = row.paper_length if row.paper_length is not None else "-"
    print(
        f"{pair:<24} GT {row.gt_length} paper {paper} ours {row.length} "
        f"{'valid' if row.valid else 'NOT VALID'} ({row.decomposition}), "
        f"{row.expanded:,} expanded, {row.time_s:.2f} s{und}",
        flush=True,
    )
    if row.reason:
        print(f"{'':<24} {row.reason}", flush=True)


def run(args: argparse.Namespace) -> int:
    """Run ``delta reproduce``."""
    if getattr(args, "table", None) != "table3":
        raise DatasetError(
            diagnostics=[
                Diagnostic(
                    "name the table to reproduce", expected="delta reproduce table3 --data DIR"
                )
            ]
        )
    if args.time_limit is not None and args.time_limit <= 0:
        raise DatasetError(
            diagnostics=[
                Diagnostic("--time-limit must be > 0", text=str(args.time_limit), expected="> 0")
            ]
        )
    from delta.datasets import Release
    from delta.evaluation.table3 import reproduce_table3

    release = Release(args.data)
    tasks = _names(args.tasks)
    scenes = _names(args.scenes)
    if tasks:
        for t in tasks:
            release.resolve_task(t)
    if scenes:
        known = {p.scene for p in release.pairs(tasks)}
        for s in scenes:
            if s not in known:
                raise DatasetError(
                    diagnostics=[
                        Diagnostic(
                            f"no pair of the release is on scene {s!r}",
                            file=str(release.root),
                            text=s,
                            expected="one of " + ", ".join(sorted(known)),
                        )
                    ]
                )
    if not args.json:
        print(f"delta reproduce table3: {release.root}", flush=True)
    table = reproduce_table3(
        release,
        time_limit=args.time_limit,
        tasks=tasks,
        scenes=scenes,
        undecomposed=not args.no_undecomposed,
        on_row=None if args.json else _print_row,
    )
    command = "delta " + " ".join(shlex.quote(a) for a in _argv())
    if args.out:
        out = Path(args.out)
        (out / "plans").mkdir(parents=True, exist_ok=True)
        (out / "table3.json").write_text(json.dumps(table.to_dict(), indent=2) + "\n", "utf-8")
        (out / "table3.md").write_text(table.to_markdown(command=command), "utf-8")
        for row in table.rows:
            if row.plan is not None:
                lines = [*row.plan, f"; cost = {len(row.plan)} (unit cost)"]
                (out / "plans" / f"{row.scene}_{row.task}.plan").write_text(
                    "\n".join(lines) + "\n", "utf-8"
                )
    if args.markdown:
        Path(args.markdown).write_text(table.to_markdown(command=command), "utf-8")
    if args.json:
        print(json.dumps(table.to_dict()))
    else:
        print(table.closing_line(), flush=True)
    planned = [r for r in table.rows if r.status != "missing"]
    return EXIT_OK if all(r.valid for r in planned) else EXIT_NO_PLAN


def _argv() -> list[str]:
    argv = sys.argv[1:]
    return argv if argv and argv[0] == "reproduce" else ["reproduce", *argv]
