"""Benchmark delta's native planner against pyperplan and Fast Downward.

Runs, side by side and in one go:

* the shared IPC tasks (``../shared/benchmarks/ipc/manifest.fd.json``);
* the reference DELTA sub-problems: for each task and scene, the chain of
  reference sub-goals, each sub-problem starting where the previous plan ended
  (written as PDDL files, so every planner solves the same files);
* the undecomposed reference problems (the paper's "w/o dp." rows), with a
  60 s limit.

For every task it prints the search-time ratios (pyperplan / ours and ours /
FD), the end-to-end ratios (our parse + ground + search in-process, with the
grounding caches emptied first, against the whole peer process; for the DELTA
sub-problems also in chain order, reusing what the previous sub-problems
left) and the expanded nodes (ours, ours until the last f-jump, FD's, FD's
until the last jump), then totals and the targets.  Garbage is collected
before each of our runs, so a collection owed to earlier work in this
process is not charged to the run (collections the run causes are).

A run that solves its task in under ``REPEAT_BELOW`` seconds (the whole run,
peer process included) is repeated, each planner once per round in turn,
until it has ``--repeat`` runs (default 5); the row keeps the median search
and end-to-end times.  A sub-millisecond search varies by 20 % or more from
one run to the next, which a single run would report as a change in the
ratio.  Our run in chain order is never repeated: a repeat would find the
caches of its own first run, not those of the previous sub-problem.

Peers come from ``bash ../shared/tools/install-peers .peers`` (run from the
repository root).  Usage::

    .venv/bin/python benchmarks/planner.py [--tasks SUBSTR ...] [--timeout 30]
        [--peers .peers] [--json out.json] [--suites ipc,delta,full] [--repeat 5]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import TypeGuard

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
IPC = SHARED / "benchmarks" / "ipc"
REFERENCE = SHARED / "reference" / "delta"
FULL_LIMIT = 60.0
REPEAT_BELOW = 1.0
"""Runs that solve a task faster than this (seconds, whole run) are repeated."""


@dataclass
class Run:
    """One planner on one task."""

    status: str
    cost: float | None = None
    search_s: float | None = None
    total_s: float | None = None
    expanded: int | None = None
    eulj: int | None = None
    precise: bool = True
    """False when ``search_s`` comes from millisecond log stamps."""
    runs: int = 1
    """How many runs the times are the median of."""


def _median_run(first: Run, again: list[Run]) -> Run:
    """``first`` with the median search and total times of it and its repeats.

    The repeats must agree with it on status and cost; a repeat that does not
    is reported and the first run kept as it is.  Expansions are the first
    run's: ours and Fast Downward's do not change between runs, pyperplan's
    do (its sets of strings iterate in an order that depends on the
    per-process hash seed, and so does its tie-breaking).
    """
    for r in again:
        if (r.status, r.cost) != (first.status, first.cost):
            print(
                f"  warning: a repeat differs ({r.status}, cost {r.cost}; "
                f"first run {first.status}, cost {first.cost}): first run kept",
                file=sys.stderr,
            )
            return first
    runs = [first, *again]
    searches = [r.search_s for r in runs if r.search_s is not None]
    totals = [r.total_s for r in runs if r.total_s is not None]
    return Run(
        first.status,
        first.cost,
        statistics.median(searches) if len(searches) == len(runs) else first.search_s,
        statistics.median(totals) if len(totals) == len(runs) else first.total_s,
        first.expanded,
        first.eulj,
        all(r.precise for r in runs),
        len(runs),
    )


@dataclass
class Row:
    """One task: its suite, name, files and the runs of each planner."""

    suite: str
    name: str
    domain: str
    problem: str
    runs: dict[str, Run] = field(default_factory=dict)


# ---------------------------------------------------------------------------
# planners


def run_ours(domain: Path, problem: Path, timeout: float, *, cold: bool = True) -> Run:
    """Parse + ground + search in-process.

    ``cold`` empties the grounding caches first; without it the run reuses
    what earlier runs over the same domain left (a sub-goal chain in one
    process, as the DELTA pipeline runs it).
    """
    from delta.planning.grounding import clear_cache
    from delta.planning.planner import NativePlanner

    if cold:
        clear_cache()
    # A collection owed to earlier work (peer runs, previous rows) is not
    # charged to this run; collections the run itself causes still are.
    gc.collect()
    t0 = time.perf_counter()
    try:
        res = NativePlanner("astar", "lmcut").solve(domain, problem, time_limit=timeout)
    except Exception as e:  # report, keep going
        return Run(f"error: {type(e).__name__}: {e}"[:120], total_s=time.perf_counter() - t0)
    return Run(
        res.status.value,
        res.cost,
        res.times.search,
        res.times.total,
        res.expanded,
        res.expanded_until_last_jump,
    )


def run_fd(binary: Path, domain: Path, problem: Path, timeout: float) -> Run:
    """The whole Fast Downward process (translate + search)."""
    from delta.planning.fast_downward import FastDownwardPlanner

    try:
        res = FastDownwardPlanner(binary).solve(domain, problem, time_limit=timeout)
    except Exception as e:
        return Run(f"error: {type(e).__name__}: {e}"[:120])
    return Run(
        res.status.value,
        res.cost,
        res.times.search,
        res.times.total,
        res.expanded,
        res.expanded_until_last_jump,
    )


# pyperplan builds its heuristic between "Grounding end" and "Search start";
# ours counts building LM-cut as search time, so the pyperplan figure runs
# from the end of grounding to the end of search (heuristic set-up + search)
# as well.  ``_pyperplan_timed.py`` reads that span from ``perf_counter``
# inside pyperplan's process; the log lines (millisecond stamps) are the
# fallback when the peers' interpreter is not beside the ``pyperplan`` script.
_PP_TIMED = Path(__file__).with_name("_pyperplan_timed.py")
_PP_MARKER = re.compile(r"^delta-bench-timing: (\{.*\})$", re.MULTILINE)
_PP_TIME = re.compile(
    r"^(\d+-\d+-\d+ \d+:\d+:\d+,\d+) INFO\s+(Grounding end|Search end)", re.MULTILINE
)
_PP_EXPANDED = re.compile(r"(\d+) Nodes expanded")


def _stamp(s: str) -> float:
    from datetime import datetime

    return datetime.strptime(s, "%Y-%m-%d %H:%M:%S,%f").timestamp()


def _pp_search_time(log: str) -> tuple[float | None, bool]:
    """pyperplan's heuristic set-up + search time, and whether it is precise."""
    m = _PP_MARKER.search(log)
    if m:
        value = json.loads(m.group(1)).get("search_s")
        if isinstance(value, float):
            return value, True
    stamps = {kind: _stamp(ts) for ts, kind in _PP_TIME.findall(log)}
    if len(stamps) == 2:
        return stamps["Search end"] - stamps["Grounding end"], False
    return None, False


def run_pyperplan(binary: Path, domain: Path, problem: Path, timeout: float) -> Run:
    """``pyperplan -H lmcut -s astar`` on copies of the files (it writes ``.soln`` beside them)."""
    python = binary.parent / "python"
    if python.is_file() and _PP_TIMED.is_file():
        command = [str(python), str(_PP_TIMED)]
    else:
        command = [str(binary)]
    with tempfile.TemporaryDirectory(prefix="delta-pp-") as tmp:
        d = Path(tmp) / "domain.pddl"
        p = Path(tmp) / "problem.pddl"
        shutil.copy(domain, d)
        shutil.copy(problem, p)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(
                [*command, "-H", "lmcut", "-s", "astar", str(d), str(p)],
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
                cwd=tmp,
            )
        except subprocess.TimeoutExpired:
            return Run("timeout", total_s=time.perf_counter() - t0)
        total = time.perf_counter() - t0
        log = proc.stdout + proc.stderr
        soln = Path(str(p) + ".soln")
        search, precise = _pp_search_time(log)
        m = _PP_EXPANDED.search(log)
        expanded = int(m.group(1)) if m else None
        if not soln.is_file():
            status = "unsolvable" if "No solution" in log else f"failed (exit {proc.returncode})"
            return Run(status, None, search, total, expanded, precise=precise)
        steps = [ln for ln in soln.read_text().splitlines() if ln.strip().startswith("(")]
        return Run("solved", len(steps), search, total, expanded, precise=precise)


# ---------------------------------------------------------------------------
# tasks


def ipc_rows() -> list[Row]:
    """Every IPC task of the manifest with a known optimal cost."""
    manifest = json.loads((IPC / "manifest.fd.json").read_text())
    rows = []
    for t in manifest:
        if t.get("cost") is None:
            continue
        name = t["problem"].removesuffix(".pddl")
        rows.append(Row("ipc", name, str(IPC / t["domain"]), str(IPC / t["problem"])))
    return rows


def _reference_pairs() -> list[tuple[str, str, Path, Path, dict[str, object]]]:
    out = []
    for tfile in sorted((REFERENCE / "tasks").glob("*.json")):
        task = tfile.stem
        data = json.loads(tfile.read_text())
        dom = REFERENCE / "domains" / f"{task}_domain.pddl"
        for scene in data["scene"]:
            prob = REFERENCE / "problems" / f"{scene}_{task}_problem.pddl"
            if dom.is_file() and prob.is_file():
                out.append((scene, task, dom, prob, data))
    return out


def delta_rows(workdir: Path, timeout: float) -> list[Row]:
    """Write the reference sub-goal chains as PDDL files (planned with our planner)."""
    from delta.errors import PDDLError
    from delta.pddl.parser import parse_domain, parse_problem
    from delta.pddl.writer import to_pddl
    from delta.planning.planner import NativePlanner
    from delta.planning.simulate import goal_from_text, problem_from_state, simulate

    rows = []
    for scene, task, dom_file, prob_file, data in _reference_pairs():
        domain = parse_domain(dom_file)
        problem = parse_problem(prob_file, domain)
        state = problem.init
        dpath = workdir / f"{task}_domain.pddl"
        shutil.copy(dom_file, dpath)
        subgoals = data["subgoal_pddl"]
        assert isinstance(subgoals, list)
        for i, text in enumerate(subgoals):
            try:
                goal = goal_from_text(str(text), domain, problem)
            except PDDLError as e:
                first = e.diagnostics[0].message if e.diagnostics else str(e)
                print(f"  skipping {scene}/{task} from sub-goal {i}: {first}", file=sys.stderr)
                break
            sub = problem_from_state(problem, state, goal, name=f"{scene}-{task}-sg{i}")
            ppath = workdir / f"{scene}_{task}_sg{i}.pddl"
            ppath.write_text(to_pddl(sub))
            rows.append(Row("delta", f"{scene}/{task}/sg{i}", str(dpath), str(ppath)))
            res = NativePlanner().solve(domain, sub, time_limit=timeout)
            if res.plan is None:
                print(
                    f"  warning: {scene}/{task} sub-goal {i}: {res.status.value}", file=sys.stderr
                )
                break
            sim = simulate(domain, sub, res.plan)
            state = tuple(sim.states[-1])
    return rows


def full_rows() -> list[Row]:
    """The undecomposed reference problems ("w/o dp.")."""
    return [
        Row("full", f"{scene}/{task}", str(dom), str(prob))
        for scene, task, dom, prob, _ in _reference_pairs()
    ]


# ---------------------------------------------------------------------------
# report


def _ratio(a: float | None, b: float | None, floor: float = 1e-3) -> float | None:
    if a is None or b is None:
        return None
    return max(a, floor) / max(b, floor)


def _fmt(x: float | int | None, spec: str = ".3f") -> str:
    if x is None:
        return "-"
    if isinstance(x, int):
        return str(x)
    return format(x, spec)


def _solved(r: Run | None) -> TypeGuard[Run]:
    return r is not None and r.status.startswith("solved")


def report(rows: list[Row]) -> dict[str, object]:
    """Print the table and the totals; returns the summary."""
    head = (
        f"{'task':44} {'cost':>5} {'ours_s':>8} {'pp_s':>8} {'fd_s':>8} {'pp/ours':>8} "
        f"{'ours/fd':>8} {'e2e fd/o':>8} {'e2e pp/o':>8} {'exp':>8} {'exp_lj':>8} "
        f"{'fd_exp':>8} {'fd_lj':>8}"
    )
    summary: dict[str, object] = {}
    for suite in ("ipc", "delta", "full"):
        srows = [r for r in rows if r.suite == suite]
        if not srows:
            continue
        print(f"\n== {suite} ({len(srows)} tasks)")
        print(head)
        pp_ratios: list[float] = []
        pp_ratios_big: list[float] = []
        fd_ratios: list[float] = []
        fd_ratios_big: list[float] = []
        e2e_fd: list[float] = []
        e2e_pp: list[float] = []
        e2e_fd_chain: list[float] = []
        lj_excess: list[float] = []
        mismatches: list[str] = []
        sums = {"ours": 0.0, "fd": 0.0}  # over the tasks both solve
        for r in srows:
            o, f, p = r.runs.get("ours"), r.runs.get("fd"), r.runs.get("pp")
            cost = o.cost if o and o.cost is not None else (f.cost if f else None)
            # Both clocks are perf_counter unless pyperplan's figure comes from
            # its millisecond log stamps (then both sides are floored at 1 ms).
            pp_floor = 1e-5 if p is not None and p.precise else 1e-3
            rp = (
                _ratio(p.search_s, o.search_s, pp_floor)
                if _solved(o) and _solved(p) and p
                else None
            )
            rf = _ratio(o.search_s, f.search_s) if _solved(o) and _solved(f) and f else None
            ef = _ratio(f.total_s, o.total_s) if _solved(o) and _solved(f) and f else None
            ep = _ratio(p.total_s, o.total_s) if _solved(o) and _solved(p) and p else None
            if rp is not None and p is not None:
                pp_ratios.append(rp)
                # Reported apart: where pyperplan searches for a while, fixed
                # set-up costs matter little on either side.
                if (p.search_s or 0) >= 0.1:
                    pp_ratios_big.append(rp)
            if rf is not None and f is not None and o is not None:
                fd_ratios.append(rf)
                if (f.search_s or 0) > 0.1:
                    fd_ratios_big.append(rf)
                sums["ours"] += o.search_s or 0
                sums["fd"] += f.search_s or 0
            if ef is not None:
                e2e_fd.append(ef)
            oc = r.runs.get("ours_chain")
            if oc is not None and _solved(oc) and _solved(f) and f is not None:
                rc = _ratio(f.total_s, oc.total_s)
                if rc is not None:
                    e2e_fd_chain.append(rc)
            if ep is not None:
                e2e_pp.append(ep)
            if _solved(o) and _solved(f) and o and f and o.eulj is not None and f.eulj is not None:
                lj_excess.append((o.eulj - f.eulj) / max(f.eulj, 1))
                if o.cost != f.cost:
                    mismatches.append(r.name)
            status = "" if _solved(o) else f"  [ours: {o.status if o else '-'}]"
            print(
                f"{r.name[:44]:44} {_fmt(cost, '.0f'):>5} {_fmt(o.search_s if o else None):>8} "
                f"{_fmt(p.search_s if p else None):>8} {_fmt(f.search_s if f else None):>8} "
                f"{_fmt(rp, '.1f'):>8} {_fmt(rf, '.2f'):>8} {_fmt(ef, '.1f'):>8} "
                f"{_fmt(ep, '.1f'):>8} {_fmt(o.expanded if o else None):>8} "
                f"{_fmt(o.eulj if o else None):>8} {_fmt(f.expanded if f else None):>8} "
                f"{_fmt(f.eulj if f else None):>8}{status}"
            )

        def gmean(xs: list[float]) -> float | None:
            return math.exp(statistics.fmean(math.log(x) for x in xs)) if xs else None

        s = {
            "tasks": len(srows),
            "ours_solved": sum(_solved(r.runs.get("ours")) for r in srows),
            "fd_solved": sum(_solved(r.runs.get("fd")) for r in srows),
            "pp_solved": sum(_solved(r.runs.get("pp")) for r in srows),
            "search_speedup_vs_pyperplan_min": min(pp_ratios) if pp_ratios else None,
            "search_speedup_vs_pyperplan_gmean": gmean(pp_ratios),
            "search_speedup_vs_pyperplan_min_pp_over_0.1s": (
                min(pp_ratios_big) if pp_ratios_big else None
            ),
            "search_speedup_vs_pyperplan_gmean_pp_over_0.1s": gmean(pp_ratios_big),
            "tasks_pp_over_0.1s": len(pp_ratios_big),
            "tasks_under_30x_pyperplan": sum(x < 30 for x in pp_ratios),
            "pyperplan_timer": (
                "perf_counter"
                if all(r.runs["pp"].precise for r in srows if _solved(r.runs.get("pp")))
                else "log stamps (ms)"
            ),
            "search_ratio_vs_fd_gmean": gmean(fd_ratios),
            "search_ratio_vs_fd_max_fd_over_0.1s": max(fd_ratios_big) if fd_ratios_big else None,
            "search_ratio_vs_fd_gmean_fd_over_0.1s": gmean(fd_ratios_big),
            "search_total_s": sums,
            "e2e_speedup_vs_fd_gmean": gmean(e2e_fd),
            "e2e_speedup_vs_fd_min": min(e2e_fd) if e2e_fd else None,
            "e2e_speedup_vs_fd_gmean_in_chain": gmean(e2e_fd_chain),
            "e2e_speedup_vs_fd_min_in_chain": min(e2e_fd_chain) if e2e_fd_chain else None,
            "e2e_speedup_vs_pyperplan_gmean": gmean(e2e_pp),
            "expanded_until_last_jump_excess_max": max(lj_excess) if lj_excess else None,
            "cost_mismatches_vs_fd": mismatches,
            "solved_by_fd_only": [
                r.name
                for r in srows
                if _solved(r.runs.get("fd")) and not _solved(r.runs.get("ours"))
            ],
        }
        summary[suite] = s
        print(f"-- {suite} totals:")
        for k, v in s.items():
            print(f"   {k}: {v if not isinstance(v, float) else round(v, 3)}")
    return summary


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns 0 (the targets are reported, not enforced)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--tasks", nargs="*", default=None, help="substrings of task names to run")
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds per planner and task")
    ap.add_argument("--peers", type=Path, default=ROOT / ".peers", help="install-peers folder")
    ap.add_argument("--json", type=Path, default=None, help="write all figures to this file")
    ap.add_argument("--suites", default="ipc,delta,full", help="comma list of ipc,delta,full")
    ap.add_argument("--no-pyperplan", action="store_true", help="skip pyperplan")
    ap.add_argument(
        "--repeat",
        type=int,
        default=5,
        help=f"runs (median kept) for each planner that solves a task in under {REPEAT_BELOW} s",
    )
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1 (got {args.repeat})")
    if not SHARED.is_dir():
        print(f"shared data not found at {SHARED}", file=sys.stderr)
        return 1
    fd_bin = args.peers / "bin" / "fast-downward"
    pp_bin = args.peers / "bin" / "pyperplan"
    have_fd = fd_bin.is_file()
    have_pp = pp_bin.is_file() and not args.no_pyperplan
    if not have_fd or not have_pp:
        print(
            f"note: peers missing in {args.peers} (fd={have_fd}, pyperplan={have_pp}); "
            "run `bash ../shared/tools/install-peers .peers`",
            file=sys.stderr,
        )
    import delta._native as native

    modes = set(native.status().values())
    print(f"delta planner modules: {', '.join(sorted(modes))}", flush=True)
    suites = set(args.suites.split(","))
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="delta-bench-") as tmp:
        if "ipc" in suites:
            rows += ipc_rows()
        if "delta" in suites:
            rows += delta_rows(Path(tmp), args.timeout)
        if "full" in suites:
            rows += full_rows()
        if args.tasks:
            rows = [r for r in rows if any(s in f"{r.suite}/{r.name}" for s in args.tasks)]
        for n, r in enumerate(rows, 1):
            limit = FULL_LIMIT if r.suite == "full" else args.timeout
            d, p = Path(r.domain), Path(r.problem)
            print(f"[{n}/{len(rows)}] {r.suite}/{r.name}", file=sys.stderr, flush=True)
            if r.suite == "delta":
                # in chain order: caches from the previous sub-problems, then cold
                r.runs["ours_chain"] = run_ours(d, p, limit, cold=False)
            planners: dict[str, Callable[[], Run]] = {"ours": partial(run_ours, d, p, limit)}
            if have_fd:
                planners["fd"] = partial(run_fd, fd_bin, d, p, limit)
            if have_pp and r.suite != "full":
                planners["pp"] = partial(run_pyperplan, pp_bin, d, p, limit)
            first = {k: run() for k, run in planners.items()}
            short = [
                k for k, x in first.items() if _solved(x) and (x.total_s or 0.0) < REPEAT_BELOW
            ]
            again: dict[str, list[Run]] = {k: [] for k in short}
            for _ in range(args.repeat - 1):
                for k in short:  # each planner once per round, in turn
                    again[k].append(planners[k]())
            for k, x in first.items():
                r.runs[k] = _median_run(x, again[k]) if k in again else x
        summary = report(rows)
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "rows": [
                        {
                            **{k: v for k, v in asdict(r).items() if k != "runs"},
                            "runs": {k: asdict(v) for k, v in r.runs.items()},
                        }
                        for r in rows
                    ],
                    "summary": summary,
                },
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
