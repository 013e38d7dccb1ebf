"""Find a plan for a PDDL domain and problem.

Prints the plan in IPC format, one ``(action args)`` a line, then
``; cost = N``; with ``--json`` one JSON object instead.  When the task is
proven unsolvable, the cause is named (see :mod:`delta.planning.explain`):
on stderr after ``; no plan: unsolvable``, and in the JSON as
``"unsolvable_because"`` (one message per cause) and ``"unsolvable_causes"``
(the same as records); both are empty lists for every other status.  Exit
codes: 0 plan found, 2 bad input, 10 proven unsolvable, 12 a time or memory
limit was reached, 13 the planner does not support a feature of the task.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from delta.planning.planner import PlanResult, PlanStatus, PlanTimes, get_planner
from delta.planning.stubborn import PLANNER_PRUNINGS

EXIT_SOLVED = 0
EXIT_UNSOLVABLE = 10
EXIT_LIMIT = 12
EXIT_UNSUPPORTED = 13

_HEURISTICS = ("lmcut", "hmax", "blind", "ff")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``plan`` arguments."""
    parser.add_argument("domain", help="PDDL domain file")
    parser.add_argument("problem", help="PDDL problem file")
    parser.add_argument(
        "--planner",
        default="native",
        help="planner: native (default), fast-downward, or a registered plug-in",
    )
    parser.add_argument("--search", choices=("astar", "gbfs"), default="astar")
    parser.add_argument("--heuristic", choices=_HEURISTICS, default="lmcut")
    parser.add_argument(
        "--pruning",
        choices=PLANNER_PRUNINGS,
        default="none",
        help="optimality-preserving pruning for the native planner (default: none)",
    )
    parser.add_argument("--timeout", type=float, default=None, metavar="SECONDS", help="time limit")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _exit_code(status: PlanStatus) -> int:
    if status.solved:
        return EXIT_SOLVED
    if status is PlanStatus.UNSOLVABLE:
        return EXIT_UNSOLVABLE
    if status is PlanStatus.UNSUPPORTED:
        return EXIT_UNSUPPORTED
    return EXIT_LIMIT


def run(args: argparse.Namespace) -> int:
    """Parse, plan and print; see the module docstring for the exit codes."""
    from delta.pddl.parser import parse_domain, parse_problem

    t0 = time.perf_counter()
    domain = parse_domain(args.domain)
    problem = parse_problem(args.problem, domain)
    parse_s = time.perf_counter() - t0
    if args.planner == "native":
        planner = get_planner(
            "native", search=args.search, heuristic=args.heuristic, pruning=args.pruning
        )
    else:
        planner = get_planner(args.planner)
    res: PlanResult = planner.solve(domain, problem, time_limit=args.timeout)
    times = res.times
    res_times = PlanTimes(
        parse_s + times.parse, times.ground, times.search, time.perf_counter() - t0
    )
    out = res.to_dict()
    out["time"] = res_times.to_dict()
    explanation = None
    if res.status is PlanStatus.UNSOLVABLE:
        from delta.planning.explain import explain_unsolvable

        explanation = explain_unsolvable(domain, problem, expanded=res.expanded)
    out["unsolvable_because"] = explanation.because if explanation is not None else []
    out["unsolvable_causes"] = (
        [c.to_dict() for c in explanation.causes] if explanation is not None else []
    )
    if args.json:
        print(json.dumps(out))
    elif res.plan is not None:
        sys.stdout.write(res.plan.to_text())
    else:
        msg = res.message or res.status.value
        line = f"; no plan: {res.status.value} ({msg})"
        if explanation is not None:
            line += f": {explanation.summary()}"
        print(line, file=sys.stderr)
        if explanation is not None and len(explanation.because) > 1:
            for cause in explanation.causes:
                print(f"; because {cause.message}", file=sys.stderr)
            if explanation.omitted:
                print(f"; {explanation.because[-1]}", file=sys.stderr)
    return _exit_code(res.status)
