"""Run an evaluation: methods x domains x scenes x trials, one JSON record per trial.

``delta eval --methods delta,delta-nodp,llm+p --domains laundry,cleaning
--trials 3 --model simulated --budget-expansions 20000 --out runs/study``
writes the study's plan to ``runs/study/experiment.json``, runs every trial,
appends its record to ``runs/study/results.jsonl`` as it ends, and writes the
report (``report.md``, ``report.json``, CSV tables) at the end.
``--resume DIR`` runs exactly the planned trials not recorded yet (trials
that failed for LLM-service reasons run again); resuming with other
settings is refused (the LLM flags but ``--deadline`` are settings too), and
``--resume DIR --dry-run`` lists what a resume would run.  ``--budget-expansions N`` bounds every planner call by
expanded nodes, so that a seeded study gives the same records on any
machine; ``--time-limit S`` bounds it by the clock (60 s by default when no
budget is given).  ``--workers N`` runs N trials at a time in worker
processes; ``--executor ray`` runs each trial as a Ray task, on a local
cluster started for the run or on the cluster at ``--ray-address``.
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
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from delta.commands._llm_options import LLM_FLAGS, add_llm_arguments, llm_config
from delta.errors import Diagnostic, InputError

__all__ = ["configure", "run"]


def _value(parse: Callable[[str], Any], setting: str, what: str) -> Callable[[str], Any]:
    """An argparse type: parse the text, then check it as ``setting`` (a usage error if bad)."""
    from delta.evaluation.study import check

    def convert(text: str) -> Any:
        try:
            value = parse(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, not {text!r}") from None
        problem = check(setting, value, shown=repr(text))
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    convert.__name__ = what  # argparse names the type in some messages
    return convert


def _list(parse: Callable[[str], Any], setting: str, what: str) -> Callable[[str], list[Any]]:
    """An argparse type for a comma-separated list, each element checked as ``setting``."""
    one = _value(parse, setting, what)

    def convert(text: str) -> list[Any]:
        parts = [t for t in (p.strip() for p in text.split(",")) if t]
        if not parts:
            raise argparse.ArgumentTypeError(
                f"expected a comma-separated list of {what}, not {text!r}"
            )
        return [one(p) for p in parts]

    convert.__name__ = f"list of {what}"
    return convert


def _repair(text: str) -> int | None:
    return None if text == "default" else int(text)


def _time_limit(text: str) -> float | None:
    return None if text.lower() == "none" else float(text)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``delta eval``."""
    from delta.evaluation.runner import METHODS
    from delta.evaluation.simulated import FAILURE_KINDS

    name = _list(str, "methods", "method names")
    parser.add_argument(
        "--methods",
        type=name,
        help=f"comma-separated methods ({', '.join(METHODS)}); default delta",
    )
    parser.add_argument(
        "--domains",
        type=_list(str, "domains", "task names or files"),
        help="comma-separated task names or task files (default: all built-in)",
    )
    parser.add_argument(
        "--scenes",
        type=_list(str, "scenes", "scene names or files"),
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
        default=None,
        help="let LLM-GenPlan run generated code without OS isolation where none works "
        "(the records say so); without it such trials stop with an error naming what to install",
    )
    parser.add_argument(
        "--trials",
        type=_value(int, "trials", "an integer"),
        help="trials per method x pair (default 1)",
    )
    parser.add_argument(
        "--model", help="litellm model string, or 'simulated' (default)", metavar="MODEL"
    )
    parser.add_argument(
        "--out", help="output folder (experiment.json, results.jsonl, runs/, report)"
    )
    parser.add_argument(
        "--resume",
        nargs="?",
        const=True,
        default=False,
        metavar="DIR",
        help="continue the planned study in --out (or DIR): run the planned trials not "
        "recorded yet (and those that failed for LLM-service reasons); other settings are refused",
    )
    parser.add_argument(
        "--limit",
        type=_value(int, "limit", "an integer"),
        metavar="N",
        help="plan only the first N trials",
    )
    parser.add_argument("--dry-run", action="store_true", help="list the trials, run nothing")
    parser.add_argument("--json", action="store_true", help="with --dry-run: one JSON per line")
    parser.add_argument(
        "--workers",
        type=_value(int, "workers", "an integer"),
        metavar="N",
        help="trials at a time: worker processes (local) or the local Ray cluster's CPUs (1)",
    )
    parser.add_argument(
        "--executor",
        type=_value(str, "executor", "an executor name"),
        metavar="local|ray",
        help="where trials run: local processes (default) or Ray tasks "
        "(pip install 'delta-planning[ray]')",
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --executor ray: join the Ray cluster at ADDR instead of starting one",
    )
    parser.add_argument(
        "--error-rate",
        type=_value(float, "error_rates", "a number"),
        metavar="R",
        help="simulated LLM: error rate per call (0)",
    )
    parser.add_argument(
        "--error-rates",
        type=_list(float, "error_rates", "numbers"),
        metavar="R1,R2",
        help="robustness sweep: comma-separated error rates, e.g. 0,0.1,0.3",
    )
    parser.add_argument(
        "--seed", type=_value(int, "seed", "an integer"), help="simulated LLM: random seed (0)"
    )
    parser.add_argument(
        "--repair-attempts",
        type=_list(_repair, "repair_attempts", "integers >= 0 or 'default'"),
        metavar="K",
        help="repair attempts after a failed check (a comma list sweeps; default: the "
        "method's own)",
    )
    parser.add_argument(
        "--budget-expansions",
        type=_value(int, "budget_expansions", "an integer"),
        metavar="N",
        help="expanded nodes per planner call; with it no clock limit applies unless "
        "--time-limit is given too",
    )
    parser.add_argument(
        "--time-limit",
        type=_value(_time_limit, "time_limit", "a number of seconds"),
        metavar="S",
        help="planner clock limit per (sub-)problem, seconds (default 60 without "
        "--budget-expansions, none with it)",
    )
    parser.add_argument(
        "--optimal-time-limit",
        type=_value(float, "optimal_time_limit", "a number of seconds"),
        metavar="S",
        help="limit for the optimal undecomposed plan of each pair (default: --time-limit; "
        "0 skips it)",
    )
    parser.add_argument(
        "--failures",
        type=_list(str, "failure_kinds", "failure kinds"),
        metavar="K1,K2",
        help=f"simulated LLM: failure kinds to inject (default all: {', '.join(FAILURE_KINDS)})",
    )
    parser.add_argument(
        "--service-error-rate",
        type=_value(float, "service_error_rate", "a number"),
        metavar="R",
        help="simulated LLM: rate of LLM-service errors per call (0)",
    )
    parser.add_argument("--no-report", action="store_true", help="do not write the report")
    parser.add_argument("--quiet", action="store_true", help="no progress display")
    add_llm_arguments(parser)  # --api-base, --temperature, --llm-timeout, --deadline, ...


def _given(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, str]]:
    """The study settings given on the command line, and the flag that gave each."""
    from delta.evaluation.study import source_path

    given: dict[str, Any] = {}
    flags: dict[str, str] = {}

    def put(setting: str, value: Any, flag: str) -> None:
        given[setting] = value
        flags[setting] = flag

    if args.methods is not None:
        put("methods", args.methods, "--methods")
    if args.domains is not None:
        put("domains", [source_path(d) for d in args.domains], "--domains")
    if args.scenes is not None:
        put("scenes", [source_path(s) for s in args.scenes], "--scenes")
    if args.data is not None:
        put("data", str(Path(args.data).resolve()), "--data")
    for setting, flag in (("trials", "--trials"), ("model", "--model"), ("seed", "--seed"),
                          ("budget_expansions", "--budget-expansions"), ("limit", "--limit"),
                          ("time_limit", "--time-limit"),
                          ("optimal_time_limit", "--optimal-time-limit"),
                          ("service_error_rate", "--service-error-rate"),
                          ("executor", "--executor")):  # fmt: skip
        value = getattr(args, setting)
        if value is not None:
            put(setting, value, flag)
    if args.error_rates is not None and args.error_rate is not None:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "--error-rate and --error-rates both given",
                    text=f"--error-rate {args.error_rate} --error-rates ...",
                    expected="one of them",
                )
            ]
        )
    if args.error_rates is not None:
        put("error_rates", args.error_rates, "--error-rates")
    elif args.error_rate is not None:
        put("error_rates", [args.error_rate], "--error-rate")
    if args.repair_attempts is not None:
        put("repair_attempts", args.repair_attempts, "--repair-attempts")
    if args.failures is not None:
        put("failure_kinds", args.failures, "--failures")
    if args.allow_unisolated:
        put("method_options", {"llm-genplan": {"allow_unisolated": True}}, "--allow-unisolated")
    return given, flags


#: The LLM flags a study records in its settings (``provider``), by attribute: how every
#: trial's calls are made.  ``--deadline`` is not one: it bounds each session on its own.
PROVIDER_FLAGS: tuple[tuple[str, str], ...] = tuple(
    (flag, attr) for flag, attr in LLM_FLAGS if flag != "--deadline"
)


def _provider(args: argparse.Namespace) -> dict[str, Any]:
    """The provider options given (the API key's variable name, never its value)."""
    return {a: getattr(args, a) for _, a in PROVIDER_FLAGS if getattr(args, a, None) is not None}


def _provider_differences(
    planned: Mapping[str, Any], args: argparse.Namespace, flags: dict[str, str]
) -> list[tuple[str, Any, Any]]:
    """The LLM flags given on resume that differ from the planned study's (named in ``flags``)."""
    out: list[tuple[str, Any, Any]] = []
    for flag, attr in PROVIDER_FLAGS:
        value = getattr(args, attr, None)
        if value is not None and value != planned.get(attr):
            name = f"provider.{attr}"
            flags[name] = flag
            out.append((name, value, planned.get(attr)))
    return out


def _refuse(diffs: list[tuple[str, Any, Any]], flags: dict[str, str], where: Path) -> None:
    from delta.evaluation.study import flag_list

    def shown(value: Any) -> str:
        if isinstance(value, list):
            return flag_list(value)
        return "(not set)" if value is None else json.dumps(value)

    raise InputError(
        diagnostics=[
            Diagnostic(
                f"{flags[name]} {shown(given)} differs from the planned study's "
                f"{shown(stored)}: a resumed study keeps its settings",
                file=str(where),
                path=name,
                expected=f"no {flags[name]} (or the planned value), or a new --out for a new study",
            )
            for name, given, stored in diffs
        ]
    )


def run(args: argparse.Namespace) -> int:
    """Run ``delta eval``."""
    from delta.evaluation.runner import run_study, study_settings
    from delta.evaluation.study import PLAN_FILE, StudySettings, differences, read_plan

    out = args.out
    if isinstance(args.resume, str):
        if out is not None and Path(out).resolve() != Path(args.resume).resolve():
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        "--out and --resume name different folders",
                        text=f"--out {out} --resume {args.resume}",
                        expected="one folder (--resume DIR alone is enough)",
                    )
                ]
            )
        out = args.resume
    if out is None and args.resume:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "--resume needs the study's folder",
                    text="--resume",
                    expected="--resume DIR (or --resume --out DIR)",
                )
            ]
        )
    if out is None and not args.dry_run:
        raise InputError(
            diagnostics=[Diagnostic("delta eval needs --out DIR", expected="--out DIR")]
        )
    given, flags = _given(args)
    settings: StudySettings
    if args.resume:
        plan = read_plan(Path(out) / PLAN_FILE)
        diffs = differences(plan.settings, given)
        diffs += _provider_differences(plan.settings.provider, args, flags)
        if diffs:
            _refuse(diffs, flags, Path(out) / PLAN_FILE)
        settings = plan.settings
        # the planned provider options hold for every session of the study
        args = argparse.Namespace(**{**vars(args), **dict(settings.provider)})
    else:
        settings = study_settings(
            methods=given.get("methods", ["delta"]),
            domains=given.get("domains"),
            scenes=given.get("scenes"),
            trials=given.get("trials", 1),
            model=given.get("model", "simulated"),
            limit=given.get("limit"),
            error_rate=given.get("error_rates", [0.0]),
            seed=given.get("seed", 0),
            repair_attempts=given.get("repair_attempts"),
            time_limit=given.get("time_limit", "auto"),
            optimal_time_limit=given.get("optimal_time_limit"),
            budget_expansions=given.get("budget_expansions"),
            failure_kinds=given.get("failure_kinds"),
            service_error_rate=given.get("service_error_rate", 0.0),
            method_options=given.get("method_options"),
            data=given.get("data"),
            executor=given.get("executor", "local"),
            provider=_provider(args),
        )
    if args.ray_address and settings.executor != "ray":
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "--ray-address needs --executor ray (or a study planned on Ray)",
                    text=f"--ray-address {args.ray_address}",
                    expected="--executor ray --ray-address ADDR",
                )
            ]
        )
    # the LLM flags: one backend per trial, all sharing the --deadline of the whole study
    llm = llm_config(args, model=settings.model, litellm=settings.model != "simulated")
    factory = None
    if llm is not None:
        from delta.evaluation.executors import DeadlineFactory

        # sent to the workers as the seconds left, not as a clock reading of this machine
        factory = DeadlineFactory(llm, llm.start_deadline())
    result = run_study(
        settings,
        out=out,
        resume=bool(args.resume),
        dry_run=args.dry_run,
        workers=args.workers or 1,
        ray_address=args.ray_address,
        progress=None if args.quiet else sys.stderr,
        llm=factory,
    )
    if args.dry_run:
        for s in result.trials:
            if args.json:
                print(json.dumps({"method": s.method, "domain": s.domain, "scene": s.scene,
                                  "trial": s.trial, "run_dir": s.run_dir}))  # fmt: skip
            else:
                print(f"{s.method}\t{s.domain}\t{s.scene}\t{s.trial}\t{s.run_dir}")
        if args.resume:
            print(
                f"{len(result.trials)} trials still to run, {result.skipped} already done "
                "(dry run: nothing was run)",
                file=sys.stderr,
            )
        else:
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
