"""Time the heuristics on sampled states: compiled modules against pure Python.

For each task, 1,200 states are sampled by seeded random walks from the
initial state; each heuristic is timed over all of them (best of three, CPU
time) once in this process and once in a child process with
``DELTA_PURE_PYTHON=1``, and the values are checked to be identical.  Prints
microseconds per evaluation and the speed-up of the compiled modules.

Usage (from the repository root; IPC tasks need ``../shared``)::

    .venv/bin/python benchmarks/heuristic.py [--heuristics lmcut,hmax,ff] [--walks 40]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IPC = ROOT.parent / "shared" / "benchmarks" / "ipc"
TASKS = [
    ("ipc", "gripper/domain.pddl", "gripper/prob03.pddl"),
    ("ipc", "blocks/domain.pddl", "blocks/probBLOCKS-7-0.pddl"),
    ("ipc", "logistics00/domain.pddl", "logistics00/probLOGISTICS-6-0.pddl"),
    ("ipc", "depot/domain.pddl", "depot/p02.pddl"),
    ("builtin", "cloverdale", "cleaning"),
    ("builtin", "brackenfield", "office"),
]


def _task(kind: str, a: str, b: str):  # type: ignore[no-untyped-def]
    from delta.planning.grounding import ground

    if kind == "ipc":
        from delta.pddl.parser import parse_domain, parse_problem

        domain = parse_domain(IPC / a)
        return ground(domain, parse_problem(IPC / b, domain))
    import delta.datasets as ds

    ti = ds.load(scene=a, task=b)
    return ground(ti.domain, ti.problem())


def _states(task, walks: int, steps: int = 30) -> list[int]:  # type: ignore[no-untyped-def]
    rng = random.Random(7)
    out: list[int] = []
    for _ in range(walks):
        s = task.initial
        for _ in range(steps):
            out.append(s)
            ops = list(task.applicable_operators(s))
            if not ops:
                break
            s = task.successor(s, rng.choice(ops))
    return out


def measure(heuristics: list[str], walks: int) -> dict[str, dict[str, object]]:
    """Per task and heuristic: microseconds per evaluation and the values."""
    from delta.planning.heuristics import HEURISTICS

    out: dict[str, dict[str, object]] = {}
    for kind, a, b in TASKS:
        if kind == "ipc" and not IPC.is_dir():
            continue
        task = _task(kind, a, b)
        states = _states(task, walks)
        for name in heuristics:
            h = HEURISTICS[name](task)
            best = float("inf")
            values: list[object] = []
            for _ in range(3):
                t0 = time.process_time()
                values = [h(s) for s in states]
                best = min(best, time.process_time() - t0)
            out[f"{b if kind == 'ipc' else a + '/' + b} {name}"] = {
                "us": best / len(states) * 1e6,
                "states": len(states),
                "values": [str(v) for v in values],
            }
    return out


def main(argv: list[str] | None = None) -> int:
    """Run both modes and print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--heuristics", default="lmcut", help="comma list of HEURISTICS keys")
    ap.add_argument("--walks", type=int, default=40, help="random walks (30 steps) per task")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    names = args.heuristics.split(",")
    if args.child:
        json.dump(measure(names, args.walks), sys.stdout)
        return 0
    import delta._native as native

    modes = sorted(set(native.status().values()))
    print(f"this process: {', '.join(modes)}")
    here = measure(names, args.walks)
    env = {**os.environ, native.ENV_VAR: "1"}
    proc = subprocess.run(
        [sys.executable, __file__, "--child", "--heuristics", args.heuristics,
         "--walks", str(args.walks)],
        capture_output=True, text=True, env=env, check=True,
    )  # fmt: skip
    pure = json.loads(proc.stdout)
    print(f"{'task / heuristic':44} {'states':>6} {'this us':>9} {'pure us':>9} {'speed-up':>8}")
    ratios = []
    for key, row in here.items():
        other = pure[key]
        if row["values"] != other["values"]:
            print(f"{key}: VALUES DIFFER between the two modes", file=sys.stderr)
            return 1
        r = other["us"] / row["us"]
        ratios.append(r)
        print(f"{key:44} {row['states']:>6} {row['us']:>9.1f} {other['us']:>9.1f} {r:>7.2f}x")
    if ratios:
        print(f"speed-up: min {min(ratios):.2f}x, max {max(ratios):.2f}x (values identical)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
