"""Where the search time of small tasks goes: set-up against search proper.

On a DELTA sub-problem (tens to hundreds of ground operators, a handful of
expansions) building the heuristic and the search's tables is a large part
of the search time.  For each task this prints, best of ``--repeat`` runs
(wall clock, in-process, compiled modules unless ``DELTA_PURE_PYTHON=1``):

* ``relaxed``: building the delete relaxation (``RelaxedTask``);
* ``lmcut``: constructing ``LMCutHeuristic`` (the relaxed task included);
* ``tables``: the search's own set-up (necessary facts and operators,
  successor generator, per-operator masks);
* ``solve``: ``NativePlanner().solve_task`` (everything: the figure the
  planner reports as search time), and the share of the first two in it;
* the same per ground operator, in microseconds.

Usage (from the repository root; the tasks need ``../shared``)::

    .venv/bin/python benchmarks/search_setup.py [--repeat 20] [--tasks SUBSTR ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

IPC_TASKS = [
    "visitall-opt11-strips/problem02-half",
    "miconic/s1-0",
    "miconic/s2-1",
    "blocks/probBLOCKS-4-2",
    "psr-small/p02-s5-n1-l3-f30",
    "rovers/p02",
    "zenotravel/p01",
    "depot/p01",
    "elevators-opt08-strips/p01",
]


def _best(repeat: int, fn: Callable[..., object], *args: object) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    """Print the table; returns 1 when the shared data is missing."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeat", type=int, default=20, help="runs per figure (the best is kept)")
    ap.add_argument("--tasks", nargs="*", default=None, help="substrings of task names to run")
    args = ap.parse_args(argv)

    import planner as bench  # benchmarks/planner.py: task lists and the DELTA chains

    if not bench.SHARED.is_dir():
        print(f"shared data not found at {bench.SHARED}", file=sys.stderr)
        return 1
    import delta._native as native
    from delta.pddl.parser import parse_domain, parse_problem
    from delta.planning.grounding import ground
    from delta.planning.heuristics._relaxed import RelaxedTask
    from delta.planning.heuristics.lmcut import LMCutHeuristic
    from delta.planning.planner import NativePlanner
    from delta.planning.search import _flat

    print(f"delta planner modules: {', '.join(sorted(set(native.status().values())))}")
    with tempfile.TemporaryDirectory(prefix="delta-setup-") as tmp:
        rows = [r for r in bench.ipc_rows() if r.name in IPC_TASKS]
        rows += bench.delta_rows(Path(tmp), 30.0)
        if args.tasks:
            rows = [r for r in rows if any(s in f"{r.suite}/{r.name}" for s in args.tasks)]
        print(
            f"{'task':40} {'ops':>5} {'relaxed':>8} {'lmcut':>8} {'tables':>8} {'solve':>8} "
            f"{'set-up':>7} {'us/op':>6} {'exp':>5}"
        )
        totals = [0.0, 0.0, 0.0, 0.0]
        n_ops = 0
        for r in rows:
            domain = parse_domain(r.domain)
            task = ground(domain, parse_problem(r.problem, domain))
            planner = NativePlanner()
            res = planner.solve_task(task)
            figures = [
                _best(args.repeat, RelaxedTask, task),
                _best(args.repeat, LMCutHeuristic, task),
                _best(args.repeat, _flat, task, False),
                _best(args.repeat, planner.solve_task, task),
            ]
            ops = len(task.operators)
            n_ops += ops
            totals = [a + b for a, b in zip(totals, figures)]
            rel, lm, tab, solve = (x * 1e6 for x in figures)
            print(
                f"{r.suite + '/' + r.name:40.40} {ops:5} {rel:8.0f} {lm:8.0f} {tab:8.0f} "
                f"{solve:8.0f} {(lm + tab) / solve:7.0%} {(lm + tab) / max(ops, 1):6.2f} "
                f"{res.expanded:5}"
            )
        rel, lm, tab, solve = (x * 1e6 for x in totals)
        print(
            f"{'total (us)':40} {n_ops:5} {rel:8.0f} {lm:8.0f} {tab:8.0f} {solve:8.0f} "
            f"{(lm + tab) / solve:7.0%} {(lm + tab) / max(n_ops, 1):6.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
