"""Run an evaluation: methods x domains x scenes x trials, one JSON record per trial.

``delta eval --methods delta,delta-nodp,llm+p --domains laundry,cleaning
--trials 3 --model simulated --out runs/study`` runs every trial, appends
its record to ``runs/study/results.jsonl`` as it ends, and writes the report
(``report.md``, ``table2.csv``, ``table3.csv``, ``failures.csv``) at the end.
``--resume`` continues a run in ``--out`` (or ``--resume DIR``): finished
trials are skipped, trials that failed for LLM-service reasons run again.
``--model simulated`` (the default) answers every LLM stage from the ground
truth with errors injected at ``--error-rate`` (seeded by ``--seed``); any
other value is a litellm model string.  ``--error-rates 0,0.1,0.3`` and/or
``--repair-attempts 0,2`` make a robustness sweep.  ``--dry-run`` lists the
trials and runs nothing.  ``--data DIR`` evaluates on a folder laid out as
the DELTA authors' release (its pairs with a ground truth and a scene graph;
plans are judged against the authors' domain and problem).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from delta.errors import Diagnostic, InputError

__all__ = ["configure", "run"]


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    out = [t.strip() for t in text.split(",") if t.strip()]
    return out or None


def _floats(text: str, flag: str) -> list[float]:
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError(
            diagnostics=[Diagnostic(f"{flag}: not a list of numbers", text=text, expected="0,0.1")]
        ) from None


def _ints(text: str, flag: str) -> list[int]:
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError(
            diagnostics=[Diagnostic(f"{flag}: not a list of integers", text=text, expected="0,2")]
        ) from None


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``delta eval``."""
    from delta.evaluation.runner import METHODS

    parser.add_argument(
        "--methods",
        default="delta",
        help=f"comma-separated methods ({', '.join(METHODS)}); default delta",
    )
    parser.add_argument(
        "--domains", help="comma-separated task names or task files (default: all built-in)"
    )
    parser.add_argument(
        "--scenes",
        help="comma-separated scene names or scene files, also the DELTA authors' format "
        "(default: every scene a task applies to)",
    )
    parser.add_argument(
        "--data",
        metavar="DIR",
        help="a folder laid out as the DELTA authors' release: its pairs instead of the "
        "built-in dataset (--domains and --scenes select among them)",
    )
    parser.add_argument(
        "--allow-unisolated",
        action="store_true",
        help="let LLM-GenPlan run generated code without OS isolation where none works "
        "(the records say so); without it such trials stop with an error naming what to install",
    )
    parser.add_argument("--trials", type=int, default=1, help="trials per method x pair")
    parser.add_argument(
        "--model", default="simulated", help="litellm model string, or 'simulated' (default)"
    )
    parser.add_argument("--out", help="output folder (results.jsonl, runs/, report)")
    parser.add_argument(
        "--resume",
        nargs="?",
        const=True,
        default=False,
        metavar="DIR",
        help="continue the run in --out (or DIR): skip finished trials, retry LLM-service errors",
    )
    parser.add_argument("--limit", type=int, help="run at most N trials (the first N)")
    parser.add_argument("--dry-run", action="store_true", help="list the trials, run nothing")
    parser.add_argument("--json", action="store_true", help="with --dry-run: one JSON per line")
    parser.add_argument("--workers", type=int, default=1, help="trials in parallel (threads)")
    parser.add_argument(
        "--error-rate", type=float, default=0.0, help="simulated LLM: error rate per call"
    )
    parser.add_argument(
        "--error-rates", help="robustness sweep: comma-separated error rates, e.g. 0,0.1,0.3"
    )
    parser.add_argument("--seed", type=int, default=0, help="simulated LLM: random seed")
    parser.add_argument(
        "--repair-attempts",
        help="repair attempts after a failed check (a comma list sweeps; default: the "
        "method's own)",
    )
    parser.add_argument(
        "--time-limit", type=float, default=60.0, help="planner limit per (sub-)problem, seconds"
    )
    parser.add_argument(
        "--optimal-time-limit",
        type=float,
        help="limit for the optimal undecomposed plan of each pair (default: --time-limit; "
        "0 skips it)",
    )
    parser.add_argument(
        "--failures", help="simulated LLM: comma-separated failure kinds to inject (default all)"
    )
    parser.add_argument(
        "--service-error-rate",
        type=float,
        default=0.0,
        help="simulated LLM: rate of LLM-service errors per call",
    )
    parser.add_argument("--no-report", action="store_true", help="do not write the report")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def run(args: argparse.Namespace) -> int:
    """Run ``delta eval``."""
    from delta.evaluation.runner import run_experiment

    out = args.out
    if isinstance(args.resume, str):
        out = out or args.resume
    if out is None and not args.dry_run:
        raise InputError(
            diagnostics=[Diagnostic("delta eval needs --out DIR", expected="--out DIR")]
        )
    methods = _names(args.methods) or ["delta"]
    rates: Any = _floats(args.error_rates, "--error-rates") if args.error_rates else args.error_rate
    repairs: Any = None
    if args.repair_attempts:
        values = _ints(args.repair_attempts, "--repair-attempts")
        repairs = values if len(values) > 1 else values[0]
    result = run_experiment(
        methods=methods,
        domains=_names(args.domains),
        scenes=_names(args.scenes),
        trials=args.trials,
        model=args.model,
        out=out,
        resume=bool(args.resume),
        limit=args.limit,
        dry_run=args.dry_run,
        workers=args.workers,
        error_rate=rates,
        seed=args.seed,
        repair_attempts=repairs,
        time_limit=args.time_limit,
        optimal_time_limit=args.optimal_time_limit,
        failure_kinds=_names(args.failures),
        service_error_rate=args.service_error_rate,
        progress=None if args.quiet else sys.stderr,
        data=args.data,
        method_options={"llm-genplan": {"allow_unisolated": True}}
        if args.allow_unisolated
        else None,
    )
    if args.dry_run:
        for s in result.trials:
            if args.json:
                print(json.dumps({"method": s.method, "domain": s.domain, "scene": s.scene,
                                  "trial": s.trial, "run_dir": s.run_dir}))  # fmt: skip
            else:
                print(f"{s.method}\t{s.domain}\t{s.scene}\t{s.trial}\t{s.run_dir}")
        print(f"{len(result.trials)} trials (dry run: nothing was run)", file=sys.stderr)
        return 0
    for spec, detail in result.crashed:
        print(
            f"delta: trial {spec.method}/{spec.domain}/{spec.scene}/{spec.trial} crashed: {detail}",
            file=sys.stderr,
        )
    ok = sum(1 for r in result.records if r.get("outcome") == "success")
    print(
        f"{result.ran} trials run, {result.skipped} already done; "
        f"{ok}/{len(result.records)} successful; results in {out}/results.jsonl"
    )
    if not args.no_report and result.records:
        from delta.evaluation.report import write_report

        rep = write_report(out)
        print(f"report: {rep.markdown}")
    return 1 if result.crashed else 0
