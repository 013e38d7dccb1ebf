"""Speed-up of `delta eval` with local worker processes: one worker against two (or more).

The study (26 trials): DELTA without decomposition and LLM+P, on every built-in
domain x house pair, one trial each, the simulated LLM, every planner call bounded
by ``--budget`` expanded nodes (so both runs do exactly the same work: the records
are compared, apart from timings).  Each configuration runs as a fresh
``python -m delta eval ... --quiet --no-report`` (start-up, the precompute of the
optimal plans and the trials all count), ``--repeat`` times; the medians are kept.

Usage (from the repository root)::

    .venv/bin/python benchmarks/eval_workers.py [--workers 2] [--budget 3000] [--repeat 1]
        [--min-speedup 1.8] [--out /tmp/eval-bench]

It prints one line per run (wall-clock seconds, and the CPU seconds of the main
process and its workers, which the machine's load barely changes) and the speed-up;
with ``--min-speedup`` it exits 1 when the speed-up is below it.  The machine should
be otherwise idle: the speed-up is a ratio of wall-clock times.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
STUDY = ["--methods", "delta-nodp,llm+p", "--domains", "laundry,dining,pc,office,cleaning",
         "--trials", "1", "--model", "simulated"]  # fmt: skip


def _run(out: Path, workers: int, budget: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the whole run: main process and workers)."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "delta", "eval", *STUDY, "--budget-expansions", str(budget),
           "--workers", str(workers), "--out", str(out), "--quiet", "--no-report"]  # fmt: skip
    env = {**os.environ, "LITELLM_LOCAL_MODEL_COST_MAP": "True"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
    seconds = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"delta eval failed ({done.returncode}): {done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return seconds, cpu


def _records(out: Path) -> dict[tuple[str, str, str, int], Any]:
    from delta.evaluation import ResultsStore, comparable

    return {
        (r["method"], r["domain"], r["scene"], r["trial"]): comparable(r)
        for r in ResultsStore.load(out)
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; the exit code is 1 below ``--min-speedup``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2, help="workers of the parallel run (2)")
    ap.add_argument("--budget", type=int, default=3000, help="expansions per planner call")
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration (median)")
    ap.add_argument("--min-speedup", type=float, help="exit 1 below this speed-up")
    ap.add_argument("--out", type=Path, help="scratch folder (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    args = ap.parse_args(argv)
    if args.workers < 2 or args.repeat < 1 or args.budget < 1:
        ap.error("--workers must be >= 2, --repeat and --budget >= 1")
    base = args.out or Path(tempfile.mkdtemp(prefix="delta-eval-bench-"))
    times: dict[int, list[float]] = {1: [], args.workers: []}
    cpus: dict[int, list[float]] = {1: [], args.workers: []}
    for i in range(args.repeat):
        for workers in (1, args.workers):  # alternate, so that drifts hit both alike
            t, cpu = _run(base / f"w{workers}", workers, args.budget)
            times[workers].append(t)
            cpus[workers].append(cpu)
            print(f"run {i + 1}: {workers} worker(s): {t:.1f} s wall, {cpu:.1f} s CPU "
                  f"(load average {os.getloadavg()[0]:.1f})", flush=True)  # fmt: skip
    same = _records(base / "w1") == _records(base / f"w{args.workers}")
    trials = len(_records(base / "w1"))
    one = statistics.median(times[1])
    many = statistics.median(times[args.workers])
    speedup = one / many
    result = {"trials": trials, "budget": args.budget, "cores": os.cpu_count(),
              "seconds_1": round(one, 2), f"seconds_{args.workers}": round(many, 2),
              "speedup": round(speedup, 2), "same_records": same,
              "cpu_1": round(statistics.median(cpus[1]), 2),
              f"cpu_{args.workers}": round(statistics.median(cpus[args.workers]), 2),
              "load_average": os.getloadavg()[0]}  # fmt: skip
    if args.json:
        print(json.dumps(result))
    print(
        f"{trials} trials, budget {args.budget}: 1 worker {one:.1f} s, {args.workers} workers "
        f"{many:.1f} s: speed-up {speedup:.2f}x; records identical: {same}; CPU seconds "
        f"{statistics.median(cpus[1]):.1f} and {statistics.median(cpus[args.workers]):.1f}"
    )
    if not args.out:
        shutil.rmtree(base, ignore_errors=True)
    if not same:
        return 1
    if args.min_speedup is not None and speedup < args.min_speedup:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
