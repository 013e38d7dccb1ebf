"""Write ``docs/planning-benchmarks.md`` from the benchmark results.

Reads the files the benchmark scripts write (``--json``) and renders their
tables, so the figures in the docs are always the ones measured::

    .venv/bin/python benchmarks/memory.py --storage DIR --json benchmarks/results/memory.json
    .venv/bin/python benchmarks/undecomposed.py --pruning none,orbit \\
        --json benchmarks/results/undecomposed.jsonl
    .venv/bin/python benchmarks/figures.py [--results benchmarks/results] [--out docs/planning-benchmarks.md]

A missing results file leaves its section saying how to make it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import memory  # noqa: E402
import undecomposed  # noqa: E402

#: The paper's undecomposed problems that the DELTA release does not include.
MISSING = ("shelbiana/clean", "shelbiana/dining", "shelbiana/office", "shelbiana/pc")

HEAD = """# Planning benchmarks

Figures measured by the scripts in `benchmarks/`; this page is written by
`benchmarks/figures.py` from their result files in `benchmarks/results/`
(do not edit it by hand). How the planner works is in
[planning.md](planning.md), its options in
[planning-reference.md](planning-reference.md).

Machine: {machine}.
"""

MEMORY = """## Memory beside Fast Downward

`benchmarks/memory.py` runs each task once per planner in a fresh process
(A* + LM-cut; Fast Downward `seq-opt-lmcut`). "FD search peak" is Fast
Downward's own `Peak memory` line (its C++ search); "FD largest process" is
the largest process of its run (the translator, a Python program, is
usually it). "our baseline" is our process's resident memory right after
the imports, before the task: the interpreter and the package. Expanded
states are all expansions; times are search times in seconds.

{table}
Target: our peak at most 2x FD's search peak. {verdict}
"""

UNDECOMPOSED = """## Undecomposed reference problems

`benchmarks/undecomposed.py` plans the DELTA reference problems without
decomposition (the paper's "w/o dp."), A* + LM-cut, one process per run,
{limit:g} s of CPU each (grounding not counted); Fast Downward's
`seq-opt-lmcut` figures are from `../shared/README.md`.

{table}
The paper has 13 such problems; the release has 9 of them. Not in the
release, so not measured: {missing}.

Target: all 13 solved optimally within 60 s each. {verdict}
"""


def _memory(results: Path) -> str:
    path = results / "memory.json"
    if not path.is_file():
        return MEMORY.format(
            table=f"(no results: run `benchmarks/memory.py --json {path}`)\n", verdict=""
        )
    rows: list[dict[str, Any]] = json.loads(path.read_text())
    ratios = [
        r["ours"]["peak_kb"] / r["fd"]["search_peak_kb"]
        for r in rows
        if r["ours"].get("peak_kb") and r["fd"].get("search_peak_kb")
    ]
    within = sum(1 for x in ratios if x <= 2.0)
    verdict = (
        f"Met on {within} of {len(ratios)} tasks; ratios {min(ratios):.1f}x-{max(ratios):.1f}x."
        if ratios
        else ""
    )
    return MEMORY.format(table=memory.table(rows), verdict=verdict)


def _undecomposed(results: Path) -> str:
    path = results / "undecomposed.jsonl"
    missing = ", ".join(MISSING)
    if not path.is_file():
        return UNDECOMPOSED.format(
            limit=60,
            table=f"(no results: run `benchmarks/undecomposed.py --json {path}`)\n",
            missing=missing,
            verdict="",
        )
    records = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    prunings = sorted({r["pruning"] for r in records}, key=lambda p: (p != "none", p))
    limit = 60.0
    head = "| problem | FD cost / expanded / s | " + " | ".join(
        f"{p}: status, cost, expanded, CPU s" for p in prunings
    )
    lines = [head + " |", "|---" * (2 + len(prunings)) + "|"]
    solved_any: set[str] = set()
    problems = sorted({r["problem"] for r in records})
    for pid in problems:
        name = pid.split(":", 1)[1]
        fd = undecomposed.FD.get(name) if pid.startswith("ref:") else None
        if fd is None:
            fd_cell = "timeout" if name in undecomposed.FD else "-"
        else:
            fd_cell = f"{fd[0]} / {'-' if fd[1] is None else f'{fd[1]:,}'} / {fd[2]:g}"
        cells = []
        for p in prunings:
            rec = next((r for r in records if r["problem"] == pid and r["pruning"] == p), None)
            if rec is None:
                cells.append("-")
                continue
            if rec.get("status") == "solved" and rec.get("cpu_s", 1e9) <= 60:
                solved_any.add(pid)
            exp = rec.get("expanded")
            cost = rec.get("cost")
            cells.append(
                f"{rec.get('status')}, {'-' if cost is None else cost}, "
                f"{'-' if exp is None else f'{exp:,}'}, {rec.get('cpu_s', 0):.1f}"
            )
        lines.append(f"| {pid} | {fd_cell} | " + " | ".join(cells) + " |")
    ref = [p for p in problems if p.startswith("ref:")]
    done = [p for p in ref if p in solved_any]
    verdict = (
        f"{'Met' if len(done) == 13 else 'Not met'}: {len(done)} of the 9 reference "
        "problems in the release solved "
        f"optimally within 60 s ({', '.join(p[4:] for p in done) or 'none'}); the other "
        f"4 are not in the release."
    )
    return UNDECOMPOSED.format(
        limit=limit, table="\n".join(lines) + "\n", missing=missing, verdict=verdict
    )


def render(results: Path, machine: str) -> str:
    """The whole page."""
    return "\n".join([HEAD.format(machine=machine), _memory(results), _undecomposed(results)])


def main(argv: list[str] | None = None) -> int:
    """Write the page (or print it with ``--out -``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--out", default=str(ROOT / "docs" / "planning-benchmarks.md"))
    ap.add_argument(
        "--machine",
        default="the project's 2-core machine, shared with other jobs while measured",
        help="a line describing where the figures were measured",
    )
    args = ap.parse_args(argv)
    text = render(args.results, args.machine)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
