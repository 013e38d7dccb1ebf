"""Optimal planning on undecomposed DELTA problems, with and without pruning.

The paper's "w/o dp." setting: the whole goal at once, no sub-goal chain.
Problems:

* the 9 reference problems of the DELTA release
  (``../shared/reference/delta/problems/<scene>_<task>_problem.pddl`` with
  ``domains/<task>_domain.pddl``), shown next to Fast Downward's
  ``seq-opt-lmcut`` figures from ``../shared/README.md``;
* the 13 built-in task instances (``delta.datasets``, every task on every
  scene that hosts it).

Each (problem, pruning) pair runs A* + LM-cut in its own process with a CPU
time limit (``--limit``, default 60 s; the machine may be shared, so CPU time
is what is limited and reported).  Grounding is not counted.  The table gives
solved / cost / expanded / search CPU seconds per pruning method and the
pruning ratio (share of applicable operators pruned).  A timed-out run shows
its status and the CPU seconds used.

Usage (from the repository root)::

    .venv/bin/python benchmarks/undecomposed.py [--pruning none,sss,symmetry,orbit]
        [--limit 60] [--jobs 2] [--problems SUBSTR ...] [--json out.jsonl]
    .venv/bin/python benchmarks/undecomposed.py --table out.jsonl   # table only
    .venv/bin/python benchmarks/undecomposed.py --probe 1000        # pruning ratios
"""

from __future__ import annotations

import argparse
import json
import resource
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference" / "delta"

# Fast Downward seq-opt-lmcut on the reference problems (../shared/README.md):
# (cost, expanded, search seconds); None = timed out.
FD: dict[str, tuple[int, int | None, float] | None] = {
    "kemblesville/laundry": (27, 621, 0.02),
    "parole/dining": (33, 63_693, 3.6),
    "parole/clean": (41, 1_077_221, 48.0),
    "parole/pc": (47, None, 56.0),
    "allensville/pc": (41, 599_099, 68.0),
    "allensville/dining": (39, 834_917, 78.0),
    "allensville/clean": None,
    "allensville/office": None,
    "parole/office": None,
}


def problem_ids(filters: list[str]) -> list[str]:
    """``ref:<scene>/<task>`` for the reference problems, ``builtin:<scene>/<task>`` for ours."""
    ids: list[str] = []
    if REFERENCE.is_dir():
        for p in sorted((REFERENCE / "problems").glob("*_problem.pddl")):
            scene, task = p.stem.split("_")[:2]
            ids.append(f"ref:{scene}/{task}")
    from delta import datasets

    for task in datasets.list_tasks():
        for scene in datasets.scenes_for(task):
            ids.append(f"builtin:{scene}/{task}")
    if filters:
        ids = [i for i in ids if any(f in i for f in filters)]
    return ids


def _load(pid: str) -> Any:
    from delta.planning.grounding import ground

    kind, name = pid.split(":", 1)
    scene, task = name.split("/")
    if kind == "ref":
        from delta.pddl.parser import parse_domain, parse_problem

        domain = parse_domain(REFERENCE / "domains" / f"{task}_domain.pddl")
        problem = parse_problem(REFERENCE / "problems" / f"{scene}_{task}_problem.pddl", domain)
    else:
        from delta import datasets

        inst = datasets.load(scene=scene, task=task)
        domain, problem = inst.domain, inst.problem()
    return ground(domain, problem)


class _CpuLimit(Exception):
    pass


def _on_xcpu(_signum: int, _frame: Any) -> None:
    raise _CpuLimit


def run_one(pid: str, pruning: str, limit: float) -> dict[str, Any]:
    """Ground and search one problem in this process; a JSON-ready record."""
    from delta.planning._symmetry import orbit_keys
    from delta.planning.heuristics import LMCutHeuristic
    from delta.planning.search import astar
    from delta.planning.stubborn import make_pruning

    task = _load(pid)
    # "orbit" is a search option (merging symmetric states), not a pruning function
    prune = None if pruning == "orbit" else make_pruning(pruning, task)
    canonical = orbit_keys(task) if pruning == "orbit" else None
    h = LMCutHeuristic(task)
    record: dict[str, Any] = {"problem": pid, "pruning": pruning, "operators": len(task.operators)}
    used = time.process_time()
    soft = int(used + limit) + 1
    resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 30))
    signal.signal(signal.SIGXCPU, _on_xcpu)
    t0 = time.process_time()
    try:
        res = astar(task, h, pruning=prune, time_limit=None, canonical=canonical)
    except _CpuLimit:
        record.update(status="timeout", cost=None, expanded=None)
    else:
        record.update(status=res.status.value, cost=res.cost, expanded=res.expanded)
    record["cpu_s"] = round(time.process_time() - t0, 2)
    if prune is not None:
        st = prune.stats
        record["pruned_ratio"] = round(st.ratio, 3)
        record["calls"] = st.calls
        record["active_at_end"] = prune.active
    return record


def _child(pid: str, pruning: str, limit: float) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--one", pid, "--pruning", pruning, "--limit", str(limit)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    for line in reversed(out.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)  # type: ignore[no-any-return]
    return {"problem": pid, "pruning": pruning, "status": "error", "message": out.stderr[-500:]}


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "n/a"
    if r["status"] == "solved":
        ratio = f" p={r['pruned_ratio']:.2f}" if "pruned_ratio" in r else ""
        return f"{r['cost']:>3} {r['expanded']:>8,} {r['cpu_s']:>5.1f}s{ratio}"
    return f"{r['status']:<8} {r.get('cpu_s', 0.0):>5.1f}s"


def print_table(records: list[dict[str, Any]], prunings: list[str], limit: float) -> None:
    """Solved / cost / expanded / CPU seconds per problem and pruning method."""
    by = {(r["problem"], r["pruning"]): r for r in records}
    problems = list(dict.fromkeys(r["problem"] for r in records))
    width = 34
    head = f"{'problem':<27}" + "".join(f"{p:<{width}}" for p in prunings) + "Fast Downward"
    print(head)
    print("-" * len(head))
    for pid in problems:
        line = f"{pid:<27}" + "".join(f"{_cell(by.get((pid, p))):<{width}}" for p in prunings)
        if pid.startswith("ref:"):
            fd = FD.get(pid[4:])
            if fd is None:
                line += "timeout"
            else:
                exp = "?" if fd[1] is None else f"{fd[1]:,}"
                line += f"{fd[0]} {exp} {fd[2]}s"
        print(line)
    print()
    for p in prunings:
        for kind in ("ref", "builtin"):
            rs = [r for (pid, q), r in by.items() if q == p and pid.startswith(kind + ":")]
            solved = sum(r["status"] == "solved" for r in rs)
            print(f"{p:<14} {kind:<8} solved {solved}/{len(rs)} (limit {limit:g} s CPU)")
    print("Fast Downward   ref      solved 6/9 within 100 s, 4/9 within 60 s (../shared/README.md)")


def probe(pids: list[str], prunings: list[str], n: int) -> None:
    """Print the share of applicable operators each pruning removes in the first ``n`` expansions.

    The safeguard is off (``min_ratio=0``), so this shows what a method would
    prune before it could switch itself off.
    """
    from delta.planning.heuristics import LMCutHeuristic
    from delta.planning.search import astar
    from delta.planning.stubborn import make_pruning

    print(f"{'problem':<32}" + "".join(f"{p:>14}" for p in prunings) + "   (pruned share)")
    for pid in pids:
        task = _load(pid)
        cells = []
        for name in prunings:
            prune = make_pruning(name, task, min_ratio=0.0)
            assert prune is not None
            astar(task, LMCutHeuristic(task), pruning=prune, node_limit=n)
            cells.append(f"{prune.stats.ratio:>14.3f}")
        print(f"{pid:<32}" + "".join(cells), flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark (or one child run with ``--one``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pruning", default="none,sss,symmetry", help="comma-separated methods")
    ap.add_argument("--limit", type=float, default=60.0, help="CPU seconds per search")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--problems", nargs="*", default=[], help="substrings of problem ids")
    ap.add_argument("--json", type=Path, default=None, help="append JSON lines here")
    ap.add_argument("--table", type=Path, default=None, help="only print the table of a JSONL")
    ap.add_argument(
        "--probe",
        type=int,
        default=None,
        metavar="N",
        help="only print each method's pruning ratio over the first N expansions",
    )
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    prunings = args.pruning.split(",")
    if args.one is not None:
        print(json.dumps(run_one(args.one, prunings[0], args.limit)), flush=True)
        return 0
    if args.probe is not None:
        probe(problem_ids(args.problems), [p for p in prunings if p != "none"], args.probe)
        return 0
    if args.table is not None:
        loaded = [json.loads(x) for x in args.table.read_text().splitlines() if x.strip()]
        present = [p for p in prunings if any(r["pruning"] == p for r in loaded)]
        print_table(loaded, present, args.limit)
        return 0
    jobs = [(pid, p) for pid in problem_ids(args.problems) for p in prunings]
    records: list[dict[str, Any]] = []
    with ThreadPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        for rec in pool.map(lambda j: _child(j[0], j[1], args.limit), jobs):
            records.append(rec)
            print(json.dumps(rec), file=sys.stderr, flush=True)
            if args.json is not None:
                with args.json.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(rec) + "\n")
    print_table(records, prunings, args.limit)
    return 0


if __name__ == "__main__":
    sys.exit(main())
