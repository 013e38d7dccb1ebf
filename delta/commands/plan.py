"""Find a plan for a PDDL domain and problem.

Prints the plan in IPC format, one ``(action args)`` a line, then
``; cost = N (unit cost|general cost)``; with ``--plan-file FILE`` the same
text goes to FILE (which ``delta validate`` and VAL accept); with ``--json``
one JSON object instead.  When the task is proven unsolvable, the cause is
named (see :mod:`delta.planning.explain`): on stderr after ``; no plan:
unsolvable``, and in the JSON as ``"unsolvable_because"`` (one message per
cause) and ``"unsolvable_causes"`` (the same as records); both are empty
lists for every other status.

``--timeout S`` and ``--memory-limit MB`` hold in every phase (parsing,
grounding, search).  ``--anytime`` returns a first plan fast and improves it
until the time limit, printing each plan's cost on stderr.

Exit codes (a limit stop numbered as Fast Downward numbers it):

====  ===========================================================
0     plan found
2     bad input (including a cost too large for the heuristic)
10    proven unsolvable
12    the search stopped at its expansion limit
13    the planner does not support a feature of the task
20    memory limit while parsing or grounding
21    time limit while parsing or grounding
22    memory limit while searching
23    time limit while searching
====  ===========================================================
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from delta.errors import Diagnostic, InputError
from delta.planning.limits import EXIT_CODES
from delta.planning.planner import (
    AnytimePlan,
    NativePlanner,
    PlanResult,
    PlanStatus,
    PlanTimes,
    get_planner,
)
from delta.planning.stubborn import PLANNER_PRUNINGS

EXIT_SOLVED = 0
EXIT_UNSOLVABLE = 10
EXIT_LIMIT = 12
EXIT_UNSUPPORTED = 13

_HEURISTICS = ("lmcut", "hmax", "blind", "ff")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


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
    parser.add_argument(
        "--anytime",
        action="store_true",
        help="native planner: a first plan fast (greedy search with FF), improved until "
        "the time limit (weighted A*, then A* bounded by the best cost)",
    )
    parser.add_argument(
        "--timeout",
        type=_positive,
        default=None,
        metavar="SECONDS",
        help="time limit for parsing, grounding and search together",
    )
    parser.add_argument(
        "--memory-limit",
        type=_positive,
        default=None,
        metavar="MB",
        help="limit on the process's resident memory (MB of 2**20 bytes), in every phase",
    )
    parser.add_argument(
        "--plan-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the plan to FILE in the IPC format (anytime: each better plan)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _exit_code(res: PlanResult) -> int:
    status = res.status
    if status.solved:
        return EXIT_SOLVED
    if status is PlanStatus.UNSOLVABLE:
        return EXIT_UNSOLVABLE
    if status is PlanStatus.UNSUPPORTED:
        return EXIT_UNSUPPORTED
    if res.limit is not None and res.phase is not None:
        return EXIT_CODES.get((res.limit, res.phase), EXIT_LIMIT)
    if status is PlanStatus.TIMEOUT:
        return EXIT_CODES[("time", "search")]
    return EXIT_LIMIT


def _write_plan(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole (a temporary file renamed), or raise InputError."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError as e:
        raise InputError(
            diagnostics=[Diagnostic(f"cannot write the plan file: {e}", file=str(path))]
        ) from None


def run(args: argparse.Namespace) -> int:
    """Parse, plan and print; see the module docstring for the exit codes."""
    from delta.pddl.parser import parse_domain, parse_problem
    from delta.planning.limits import Budget, LimitReached, alarm

    if args.anytime and args.planner != "native":
        raise InputError("--anytime needs the native planner")
    budget = Budget(args.timeout, args.memory_limit)
    t0 = budget.start
    unit_cost = True
    parse_s = 0.0
    name: str = args.planner

    def on_plan(found: AnytimePlan) -> None:
        proven = ", proven optimal" if found.optimal else ""
        print(
            f"; plan {found.search}: cost {found.cost}, {len(found.plan)} steps, "
            f"{found.time:.3f} s{proven}",
            file=sys.stderr,
            flush=True,
        )
        if args.plan_file is not None:
            _write_plan(args.plan_file, found.plan.to_text(unit_cost=unit_cost))

    with budget.active(), alarm(budget):
        try:
            domain = parse_domain(args.domain)
            problem = parse_problem(args.problem, domain)
            budget.check()
            unit_cost = not domain.uses_action_costs
            parse_s = time.perf_counter() - t0
            if args.planner == "native":
                planner = get_planner(
                    "native",
                    search=args.search,
                    heuristic=args.heuristic,
                    pruning=args.pruning,
                    anytime=args.anytime,
                )
            else:
                planner = get_planner(args.planner)
            name = planner.name
            left = budget.remaining()
            if isinstance(planner, NativePlanner):
                res = planner.solve(
                    domain,
                    problem,
                    time_limit=left,
                    memory_limit_mb=args.memory_limit,
                    on_plan=on_plan if args.anytime else None,
                )
            else:
                res = planner.solve(
                    domain, problem, time_limit=left, memory_limit_mb=args.memory_limit
                )
        except (LimitReached, MemoryError) as e:
            # Parsing, or the moment between two phases (the alarm's last resort).
            stop = e if isinstance(e, LimitReached) else budget.out_of_memory()
            now = time.perf_counter() - t0
            parsed = parse_s > 0
            res = PlanResult(
                PlanStatus.TIMEOUT if stop.kind == "time" else PlanStatus.MEMORY_LIMIT,
                times=PlanTimes(
                    0.0 if parsed else now,
                    now - parse_s if parsed and stop.phase == "ground" else 0.0,
                    now - parse_s if parsed and stop.phase == "search" else 0.0,
                    0.0,
                ),
                planner=name,
                message=stop.describe(),
                limit=stop.kind,
                phase=stop.phase,
                compiled=_compiled_search() if args.planner == "native" else None,
            )
    times = res.times
    res = _with_times(
        res,
        PlanTimes(
            parse_s + times.parse,
            times.ground,
            times.search,
            time.perf_counter() - t0,
        ),
    )
    if res.limit == "time" and args.timeout is not None and res.phase is not None:
        # The planner saw the time left after parsing; name the user's limit.
        stop = LimitReached("time", res.phase, args.timeout)  # type: ignore[arg-type]
        res = _with_message(res, stop.describe())
    out = res.to_dict()
    explanation = None
    if res.status is PlanStatus.UNSOLVABLE:
        from delta.planning.explain import explain_unsolvable

        explanation = explain_unsolvable(domain, problem, expanded=res.expanded)
    out["unsolvable_because"] = explanation.because if explanation is not None else []
    out["unsolvable_causes"] = (
        [c.to_dict() for c in explanation.causes] if explanation is not None else []
    )
    if res.plan is not None and args.plan_file is not None:
        _write_plan(args.plan_file, res.plan.to_text(unit_cost=unit_cost))
    if args.json:
        print(json.dumps(out))
    elif res.plan is not None:
        sys.stdout.write(res.plan.to_text(unit_cost=unit_cost))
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
    return _exit_code(res)


def _compiled_search() -> bool:
    from delta._native import is_compiled
    from delta.planning import search

    return is_compiled(search)


def _with_times(res: PlanResult, times: PlanTimes) -> PlanResult:
    from dataclasses import replace

    return replace(res, times=times)


def _with_message(res: PlanResult, message: str) -> PlanResult:
    from dataclasses import replace

    if res.plans:  # anytime: keep the plan count, replace the limit text
        head = res.message.split(":", 1)[0]
        return replace(res, message=f"{head}: {message}")
    return replace(res, message=message)
