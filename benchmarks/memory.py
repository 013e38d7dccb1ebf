"""Peak memory of our planner beside Fast Downward's, task by task.

Each task runs once per planner, each run in a fresh process:

* ours: ``benchmarks/_peak.py`` (A* + LM-cut, parse + ground + search in one
  process), peak resident memory from ``ru_maxrss``, and the resident
  memory right after the imports (the interpreter and the package, which a
  planner written in C does not pay);
* Fast Downward ``seq-opt-lmcut``: its search component's ``Peak memory``
  line, and the largest process of the run (the translator, a Python
  program, is usually it), from ``RUSAGE_CHILDREN``.

The table puts expanded states beside times and both peaks side by side,
with our peak over FD's search peak (the figure of the "<= 2x" target) and
our peak less our baseline over the same.

Usage (from the repository root)::

    .venv/bin/python benchmarks/memory.py [--tasks SUBSTR ...] [--limit 60]
        [--storage DIR] [--json out.json]
    .venv/bin/python benchmarks/memory.py --table out.json   # table only

``--storage DIR`` adds the IPC 2006 Storage tasks of DIR (``domain.pddl``
and ``p*.pddl``, not shipped with delta).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
IPC = ROOT.parent / "shared" / "benchmarks" / "ipc"
REFERENCE = ROOT.parent / "shared" / "reference" / "delta"
FD = ROOT / ".peers" / "bin" / "fast-downward"

#: IPC tasks whose searches are long enough for memory to matter (FD: 1e4-1e5 expansions).
IPC_TASKS = (
    "gripper/prob03.pddl",
    "gripper/prob04.pddl",
    "blocks/probBLOCKS-9-0.pddl",
    "logistics00/probLOGISTICS-7-0.pddl",
    "depot/p03.pddl",
    "driverlog/p02.pddl",
    "rovers/p05.pddl",
    "elevators-opt08-strips/p03.pddl",
)
#: Undecomposed DELTA reference problems FD solves within a minute.
DELTA_TASKS = ("kemblesville_laundry", "parole_dining", "parole_clean")

_CHILD = """
import json, resource, subprocess, sys
proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)
print(json.dumps({"rc": proc.returncode, "log": proc.stdout,
                  "children_peak_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))
"""


def tasks(filters: list[str], storage: Path | None) -> list[tuple[str, Path, Path]]:
    """(name, domain, problem) of every task to run."""
    out: list[tuple[str, Path, Path]] = []
    for rel in IPC_TASKS:
        prob = IPC / rel
        dom = prob.parent / "domain.pddl"
        if not dom.is_file():
            dom = prob.parent / f"domain_{prob.name}"
        out.append((rel.removesuffix(".pddl"), dom, prob))
    for name in DELTA_TASKS:
        task = name.split("_", 1)[1]
        out.append(
            (
                f"delta/{name}",
                REFERENCE / "domains" / f"{task}_domain.pddl",
                REFERENCE / "problems" / f"{name}_problem.pddl",
            )
        )
    if storage is not None:
        for prob in sorted(storage.glob("p*.pddl")):
            out.append((f"storage/{prob.stem}", storage / "domain.pddl", prob))
    return [t for t in out if not filters or any(f in t[0] for f in filters)]


def run_ours(domain: Path, problem: Path, limit: float) -> dict[str, Any]:
    """Our figures for one task (a fresh process)."""
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "_peak.py"),
            str(domain),
            str(problem),
            str(limit),
        ],
        capture_output=True,
        text=True,
        timeout=limit + 120,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        return {"status": "error", "error": proc.stderr.strip().splitlines()[-1:]}
    got: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return got


def _num(pattern: str, log: str) -> float | None:
    m = re.search(pattern, log)
    return float(m.group(1)) if m else None


def run_fd(domain: Path, problem: Path, limit: float) -> dict[str, Any]:
    """Fast Downward's figures for one task (a fresh process)."""
    if not FD.is_file():
        return {"status": "missing"}
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run(
            [
                sys.executable,
                "-c",
                _CHILD,
                str(FD),
                "--overall-time-limit",
                f"{int(limit)}s",
                "--alias",
                "seq-opt-lmcut",
                str(domain),
                str(problem),
            ],
            capture_output=True,
            text=True,
            timeout=limit + 120,
            cwd=tmp,
        )
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    log = got["log"]
    return {
        "status": "solved" if got["rc"] == 0 else f"exit {got['rc']}",
        "cost": _num(r"Plan cost: (\d+)", log),
        "expanded": _num(r"Expanded (\d+) state", log),
        "expanded_until_last_jump": _num(r"Expanded until last jump: (\d+)", log),
        "search_s": _num(r"Search time: ([\d.]+)s", log),
        "total_s": _num(r"Total time: ([\d.]+)s", log),
        "search_peak_kb": _num(r"Peak memory: (\d+) KB", log),
        "children_peak_kb": got["children_peak_kb"],
    }


def _mb(kb: float | None) -> str:
    return "-" if kb is None else f"{kb / 1024:.1f}"


def _int(x: float | None) -> str:
    return "-" if x is None else f"{int(x):,}"


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def table(rows: list[dict[str, Any]]) -> str:
    """The side-by-side table (Markdown)."""
    head = (
        "| task | cost FD / ours | expanded FD / ours | search s FD / ours "
        "| FD search peak MB | FD largest process MB | our peak MB | our baseline MB "
        "| ours / FD search | (ours - baseline) / FD search |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        fd, us = r["fd"], r["ours"]
        fd_peak = fd.get("search_peak_kb")
        peak = us.get("peak_kb")
        base = us.get("baseline_kb")
        ratio = f"{peak / fd_peak:.1f}x" if peak and fd_peak else "-"
        net = f"{(peak - base) / fd_peak:.1f}x" if peak and base and fd_peak else "-"
        search = us.get("time", {}).get("search") if us.get("time") else None
        cost_us = us.get("cost")
        lines.append(
            f"| {r['task']} | {_int(fd.get('cost'))} / {_int(cost_us)} "
            f"| {_int(fd.get('expanded'))} / {_int(us.get('expanded'))} "
            f"| {_s(fd.get('search_s'))} / {_s(search)} "
            f"| {_mb(fd_peak)} | {_mb(fd.get('children_peak_kb'))} | {_mb(peak)} | {_mb(base)} "
            f"| {ratio} | {net} |"
        )
    return head + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the tasks (or only print the table of ``--table FILE``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="*", default=[], help="substrings of task names")
    ap.add_argument("--limit", type=float, default=60.0, help="seconds per run (default 60)")
    ap.add_argument("--storage", type=Path, default=None, help="a directory of Storage tasks")
    ap.add_argument("--json", type=Path, default=None, help="write the rows to this file")
    ap.add_argument("--table", type=Path, default=None, help="print the table of a --json file")
    args = ap.parse_args(argv)
    if args.table is not None:
        sys.stdout.write(table(json.loads(args.table.read_text())))
        return 0
    rows = []
    for name, dom, prob in tasks(args.tasks, args.storage):
        row = {
            "task": name,
            "fd": run_fd(dom, prob, args.limit),
            "ours": run_ours(dom, prob, args.limit),
        }
        rows.append(row)
        print(table([row]).splitlines()[-1], flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    sys.stdout.write("\n" + table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
