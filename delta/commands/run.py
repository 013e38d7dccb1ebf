"""Run the DELTA pipeline on a scene and a task, and print the plan.

``--scene`` is a built-in scene name or a scene file (our JSON or the DELTA
authors' format); ``--task`` a built-in task name or a task JSON file
(``--domain`` registers the domain spec a user task needs).  Without
``--model`` the offline pipeline runs (no LLM, no API key); with it, the
paper's five LLM stages (any litellm model string, or
``scripted:ANSWERS.json`` for recorded answers: a JSON list in call order or
an object from stage name to answer(s)).

The LLM flags (``--api-base``, ``--api-key-env``, ``--temperature``,
``--max-tokens``, ``--llm-timeout``, ``--max-retries``, ``--deadline``) say
how the model is called.  ``--out DIR`` writes the run directory, whose
``transcript.jsonl`` holds every LLM call; ``--replay DIR`` answers every
call of a new run from it, offline, with the recorded model and parameters.

Each stage is printed as it finishes (with its LLM calls, tokens and cost),
then the plan, its length, planning time and expanded nodes;
``--compare-undecomposed`` also plans the same problem without
decomposition under the same time limit.  ``--json`` prints one object
instead.  Exit codes: 0 a valid plan, 1 no valid plan (the output names the
failed stage and check), 2 bad input, 3 an LLM error (one line on standard
error naming the model, the URL and the stage).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from delta.commands._llm_options import (
    TRANSPORT_FLAGS,
    add_llm_arguments,
    check_llm_values,
    given_llm_flags,
    llm_config,
)
from delta.errors import DatasetError, Diagnostic, InputError, LLMConfigurationError
from delta.outcomes import Outcome

EXIT_OK = 0
EXIT_NO_PLAN = 1
EXIT_LLM = 3


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``run`` arguments."""
    parser.add_argument("--scene", required=True, help="scene name or scene JSON file")
    parser.add_argument("--task", required=True, help="task name or task JSON file")
    parser.add_argument(
        "--data",
        default=None,
        metavar="DIR",
        help="a folder laid out as the DELTA authors' release (domains/, problems/, scenes/, "
        "tasks/); --scene and --task then name one of its pairs",
    )
    parser.add_argument(
        "--domain",
        default=None,
        metavar="SPEC",
        help="register a domain spec (JSON beside its PDDL) that a user task refers to",
    )
    parser.add_argument(
        "--model",
        default=None,
        help="litellm model string (e.g. openai/gpt-4o) or scripted:ANSWERS.json; "
        "default: the offline pipeline",
    )
    parser.add_argument("--out", default=None, metavar="DIR", help="write the run directory")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--compare-undecomposed",
        action="store_true",
        help="also plan the whole goal at once (no decomposition) with the same time limit",
    )
    parser.add_argument(
        "--time-limit",
        type=float,
        default=60.0,
        metavar="S",
        help="planner time limit per sub-problem in seconds (default 60)",
    )
    parser.add_argument(
        "--repair-attempts",
        type=int,
        default=2,
        metavar="K",
        help="times a failed LLM answer is sent back for repair (default 2)",
    )
    parser.add_argument(
        "--prompt-budget",
        type=int,
        default=None,
        metavar="TOKENS",
        help="largest prompt of the scene-graph pruning stage; a scene over it is pruned rooms "
        "first, then the items of the chosen rooms (default: the model's context size)",
    )
    add_llm_arguments(parser, replay=True)


def _is_path(value: str) -> bool:
    return value.endswith(".json") or "/" in value or "\\" in value or Path(value).is_file()


def _load_instance(args: argparse.Namespace) -> Any:
    from delta import datasets
    from delta.scene import load_scene

    if args.data is not None:
        if args.domain is not None:
            raise DatasetError(
                diagnostics=[
                    Diagnostic(
                        "--domain cannot be combined with --data (the release has its domains)",
                        text=args.domain,
                    )
                ]
            )
        release = datasets.Release(args.data)
        inst = release.instance(args.scene, args.task)
        inst.subgoals  # noqa: B018 - read the sub-goals now: a bad one is bad input (exit 2)
        return inst
    if args.domain is not None:
        datasets.register_domain(args.domain)
    task: str = args.task
    if _is_path(task) and task not in datasets.list_tasks():
        task = datasets.register_task(Path(task))
    scene: Any = args.scene
    if _is_path(scene) and scene not in datasets.list_scenes():
        scene = load_scene(Path(scene))  # names the file and the key path when invalid
    return datasets.load(scene=scene, task=task)


def _scripted_backend(path: str) -> Any:
    from delta.llm import ScriptedBackend

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as e:
        raise DatasetError(
            diagnostics=[Diagnostic(f"cannot read scripted answers: {e.strerror}", file=path)]
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise DatasetError(
            diagnostics=[
                Diagnostic(
                    f"invalid JSON: {e.msg}",
                    file=path,
                    line=e.lineno,
                    column=e.colno,
                    expected="a JSON list of answers or an object from stage name to answers",
                )
            ]
        ) from None
    if not isinstance(data, list | dict):
        raise DatasetError(
            diagnostics=[
                Diagnostic(
                    "scripted answers must be a list or an object",
                    file=path,
                    expected="a JSON list of answers or an object from stage name to answers",
                )
            ]
        )
    return ScriptedBackend(data, model=f"scripted:{file.name}")


def _pipeline(args: argparse.Namespace, deadline: Any) -> Any:
    from delta.pipeline import Pipeline

    if args.repair_attempts < 0:
        raise DatasetError(
            diagnostics=[
                Diagnostic(
                    "--repair-attempts must be >= 0",
                    text=str(args.repair_attempts),
                    expected=">= 0",
                )
            ]
        )
    if args.time_limit is not None and args.time_limit <= 0:
        raise DatasetError(
            diagnostics=[
                Diagnostic("--time-limit must be > 0", text=str(args.time_limit), expected="> 0")
            ]
        )
    budget = getattr(args, "prompt_budget", None)
    if budget is not None and budget < 1:
        raise DatasetError(
            diagnostics=[
                Diagnostic("--prompt-budget must be >= 1", text=str(budget), expected=">= 1")
            ]
        )
    backend = _backend(args, deadline)
    if backend is None:
        if budget is not None:
            import warnings

            from delta.llm import LLMWarning

            warnings.warn(
                "--prompt-budget ignored: the offline pipeline sends no prompts",
                LLMWarning,
                stacklevel=2,
            )
        if args.data is not None:
            # the release's own problem and sub-goals, ordered and improved (Table III's plans)
            return Pipeline.reference(time_limit=args.time_limit)
        return Pipeline.offline(time_limit=args.time_limit)
    pipeline = Pipeline.delta(
        llm=backend, repair_attempts=args.repair_attempts, time_limit=args.time_limit
    )
    if budget is not None:
        from delta.stages import SceneGraphPruning

        pipeline = pipeline.replace("scene_graph_pruning", SceneGraphPruning(prompt_budget=budget))
    return pipeline


def _backend(args: argparse.Namespace, deadline: Any) -> Any:
    """The LLM backend the flags ask for (``None``: the offline pipeline)."""
    if args.replay is not None:
        return _replay_backend(args)
    model: str | None = args.model
    if model is None:
        llm_config(args, model=None, deadline_used=True)  # warns about flags without effect
        return None
    if model.startswith("scripted:"):
        llm_config(args, model=model, litellm=False, deadline_used=True)
        return _scripted_backend(model[len("scripted:") :])
    config = llm_config(args, model=model)
    assert config is not None
    return config.backend(deadline=deadline)


def _replay_backend(args: argparse.Namespace) -> Any:
    """A backend answering from the transcript in ``--replay DIR`` (model and options from it)."""
    from delta.llm import ReplayBackend
    from delta.llm.transcript import transcript_path

    file = transcript_path(args.replay)
    expected = "a run directory written by delta run --out DIR (with --model)"
    if not file.is_file():
        raise InputError(
            diagnostics=[
                Diagnostic("--replay: no transcript to replay", file=str(file), expected=expected)
            ]
        )
    if args.out is not None and Path(args.out).resolve() == file.parent.resolve():
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "--out must differ from --replay (the run would overwrite its recording)",
                    text=args.out,
                    expected="another directory",
                )
            ]
        )
    try:
        backend = ReplayBackend.from_recording(file)
    except LLMConfigurationError as e:
        raise InputError(
            diagnostics=[Diagnostic(str(e), file=str(file), expected=expected)]
        ) from None
    recorded = backend.defaults
    for flag, value, key in (
        ("--model", args.model, None),
        ("--temperature", args.temperature, "temperature"),
        ("--max-tokens", args.max_tokens, "max_tokens"),
    ):
        if value is None:
            continue
        was = backend.model if key is None else recorded.get(key)
        if value != was:
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        f"{flag} {value} differs from the recording ({was if was is not None else 'not set'})",
                        file=str(file),
                        expected=f"no {flag} with --replay (the recording's is used)",
                    )
                ]
            )
    ignored = [f for f in given_llm_flags(args) if f in TRANSPORT_FLAGS]
    if ignored:
        import warnings

        from delta.llm import LLMWarning

        warnings.warn(
            f"{', '.join(ignored)} ignored with --replay: no request is sent",
            LLMWarning,
            stacklevel=2,
        )
    return backend


def _undecomposed(result: Any, time_limit: float | None) -> dict[str, Any]:
    """Plan the run's own domain and problem as one goal, with the same time limit."""
    from delta.pipeline import Pipeline
    from delta.stages import AutoregressivePlanning, NoDecomposition

    domain, problem = result.artifacts.get("domain"), result.artifacts.get("problem")
    if domain is None or problem is None:
        return {"status": "not_run", "error": "the decomposed run produced no problem"}
    t0 = time.perf_counter()
    plain = Pipeline([NoDecomposition(), AutoregressivePlanning(time_limit=time_limit)]).run(
        domain=domain, problem=problem
    )
    out = _summary(plain)
    out["seconds"] = time.perf_counter() - t0
    out["time_limit"] = time_limit
    return out


def _partial(result: Any, key: str) -> Any:
    if key in result.artifacts:
        return result.artifacts[key]
    part = result.artifacts.get("autoregressive_planning_partial")
    return getattr(part, key, None) if part is not None else None


def _summary(result: Any) -> dict[str, Any]:
    plan = result.plan
    validation = result.validation
    failed = result.trace.stage(result.failed_stage) if result.failed_stage else None
    subgoals = result.artifacts.get("subgoals")
    cost = getattr(validation, "cost", None) if validation is not None else None
    if cost is None and plan is not None:
        cost = plan.cost
    # Why, when the run ended unsolvable (empty lists otherwise): the planning stage's
    # explanation of the sub-problem that failed, or the failed stage's error.
    because: list[str] = []
    causes: list[dict[str, Any]] = []
    if result.outcome is Outcome.UNSOLVABLE:
        explanation = _partial(result, "unsolvable")
        if explanation is not None:
            because = explanation.because
            causes = [c.to_dict() for c in explanation.causes]
        elif result.error:
            because = [result.error]
    return {
        "status": result.outcome.value,
        "plan": plan.to_strings() if plan is not None else None,
        "length": len(plan) if plan is not None else None,
        "cost": cost,
        "valid": result.valid,
        "subgoals": [{"nl": sg.nl, "pddl": sg.pddl} for sg in subgoals] if subgoals else [],
        "planning_time": _partial(result, "planning_time"),
        "expanded": _partial(result, "expanded"),
        "failed_stage": result.failed_stage,
        "check": failed.check if failed is not None else None,
        "error": result.error,
        "unsolvable_because": because,
        "unsolvable_causes": causes,
    }


def _stage_dict(rec: Any) -> dict[str, Any]:
    return {
        "name": rec.name,
        "class": rec.stage_class,
        "status": rec.status,
        "seconds": rec.seconds,
        "check": rec.check,
        "error": rec.error,
        "llm_calls": len(rec.llm_calls),
        "attempts": len(rec.attempts),
        "prompt_tokens": rec.prompt_tokens,
        "completion_tokens": rec.completion_tokens,
        "tokens": rec.tokens,
        "cost": rec.cost,
        "events": rec.events,
    }


def _usage(calls: int, prompt: int, completion: int, cost: float | None) -> str:
    text = f"{calls} LLM call(s), {prompt + completion} tokens ({prompt} in, {completion} out)"
    return text + (f", ${cost:.4f}" if cost is not None else ", cost unknown")


def _print_stage(rec: Any) -> None:
    line = f"[{rec.status:>7}] {rec.name:<24} {rec.stage_class:<22} {rec.seconds:7.2f} s"
    if rec.llm_calls:
        line += "  " + _usage(
            len(rec.llm_calls), rec.prompt_tokens, rec.completion_tokens, rec.cost
        )
    print(line, flush=True)
    for event in rec.events:
        print(f"          {event}", flush=True)
    if rec.status == "failed":
        print(f"          failed check {rec.check}: {rec.error}", flush=True)


def _print_plan(summary: dict[str, Any], title: str) -> None:
    if summary["plan"] is None:
        print(f"{title}: no plan ({summary['status']})")
    else:
        verdict = "valid" if summary["valid"] else "NOT valid"
        print(f"{title} ({summary['length']} steps, {verdict}):")
        for i, step in enumerate(summary["plan"], start=1):
            print(f"  {i:3d}. {step}")


def _metrics_line(summary: dict[str, Any]) -> str:
    parts = [
        f"length {summary['length']}" if summary["length"] is not None else "no plan",
        f"cost {summary['cost']}" if summary["cost"] is not None else None,
        f"planning time {summary['planning_time']:.2f} s"
        if summary["planning_time"] is not None
        else None,
        f"expanded {summary['expanded']}" if summary["expanded"] is not None else None,
    ]
    return ", ".join(p for p in parts if p)


def run(args: argparse.Namespace) -> int:
    """Load, run, print; see the module docstring for the exit codes."""
    from delta.llm import Deadline

    check_llm_values(args, key=args.replay is None)  # a replay needs no key (nor network)
    deadline = Deadline(args.deadline) if args.deadline is not None else None  # the whole run
    inst = _load_instance(args)
    pipeline = _pipeline(args, deadline)
    llm = pipeline.llm
    if args.replay is not None:
        mode = f"replay of {args.replay}, model {getattr(llm, 'model', '?')}"
    elif args.model is None:
        mode = "offline"
    else:
        url = getattr(llm, "url", None)
        mode = f"model {args.model}" + (f" at {url}" if url else "")
    release = args.data is not None
    uses_llm = llm is not None
    scene_name = inst.scene_name if release else inst.scene.name
    if release and uses_llm and inst.scene is None:
        inst.require_scene()  # the LLM stages need the scene graph: exit 2 naming the file
    if not args.json:
        print(f"delta run: task {inst.task.name} on scene {scene_name} ({mode})", flush=True)
        print(f"goal: {inst.goal_nl}", flush=True)
        if release:
            print(_problem_line(inst, uses_llm), flush=True)
    result = pipeline.run(
        task=inst,
        run_dir=args.out,
        on_stage=None if args.json else _print_stage,
        deadline=deadline,
    )
    if args.replay is not None and hasattr(llm, "warn_unused"):
        llm.warn_unused()  # recorded calls this run did not make
    summary = _summary(result)
    trace = result.trace
    summary["stages"] = [_stage_dict(r) for r in trace.stages]
    summary["run_dir"] = str(result.run_dir) if result.run_dir is not None else None
    summary["llm_calls"] = len(trace.llm_calls)
    summary["prompt_tokens"] = trace.prompt_tokens
    summary["completion_tokens"] = trace.completion_tokens
    summary["tokens"] = trace.tokens
    summary["llm_cost"] = trace.cost
    summary["llm"] = (
        {
            "model": getattr(llm, "model", None),
            "url": getattr(llm, "url", None),
            "replay": args.replay,
        }
        if uses_llm
        else None
    )
    if release:
        summary.update(_release_summary(inst, result, llm=uses_llm))
    if args.compare_undecomposed:
        summary["undecomposed"] = _undecomposed(result, args.time_limit)
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        _print_text(summary)
        if release:
            _print_release(summary)
    if result.outcome is Outcome.LLM_ERROR:
        # one line: the error names the model, the URL and what failed
        print(f"delta: LLM error in stage {result.failed_stage}: {result.error}", file=sys.stderr)
        return EXIT_LLM
    return EXIT_OK if result.ok and result.valid else EXIT_NO_PLAN


def _problem_line(inst: Any, llm: bool) -> str:
    if llm:
        return "problem: written by the LLM from the scene graph (checked against the authors')"
    if inst.problem_source == "release":
        return f"problem: the authors' ({inst.pair.problem_file})"
    return (
        f"problem: compiled from the scene graph ({inst.pair.scene_file}) with the task's goal "
        f"and item_keep (the release has no problems/{inst.scene_name}_{inst.task.name}_problem.pddl)"
    )


def _release_summary(inst: Any, result: Any, *, llm: bool) -> dict[str, Any]:
    """What a run on the authors' release adds: the problem's source, GT, decomposition."""
    out: dict[str, Any] = {
        "data": str(inst.release.root),
        "scene": inst.scene_name,
        "task": inst.task.name,
        "problem_source": "llm" if llm else inst.problem_source,
        "gt_length": inst.gt_length,
        "paper_length": (inst.paper or {}).get("paper_length"),
    }
    a = result.artifacts
    part = a.get("autoregressive_planning_partial")

    def get(key: str) -> Any:
        return a[key] if key in a else getattr(part, key, None)

    out["decomposition"] = get("decomposition")
    out["given_cost"] = get("given_cost")
    out["chain_expanded"] = get("chain_expanded")
    out["search_expanded"] = get("search_expanded")
    out["improve_expanded"] = get("improve_expanded")
    out["search_complete"] = get("search_complete")
    out["order"] = [k + 1 for k in (get("order") or [])]
    out["notes"] = list(get("notes") or []) + list(inst.notes)
    if llm and result.plan is not None:
        # The LLM wrote its own domain and problem: check the plan against the authors' too.
        from delta.planning.validate import validate

        ref = inst.problem()
        try:
            report = validate(inst.domain, ref, result.plan)
            out["reference_valid"] = report.valid
            out["reference_message"] = report.message
        except Exception as e:  # a plan in the LLM's own vocabulary may not even parse there
            out["reference_valid"] = False
            out["reference_message"] = str(e)
    return out


def _print_release(summary: dict[str, Any]) -> None:
    decomposition = summary.get("decomposition")
    if decomposition is not None:
        given = summary.get("given_cost")
        line = f"decomposition: {decomposition}"
        if decomposition != "given" and given is not None:
            line += f" (the authors' order gives {given:g})"
        print(line)
    for note in summary.get("notes", []):
        print(f"  {note}")
    gt, paper = summary.get("gt_length"), summary.get("paper_length")
    if gt is not None:
        print(
            f"ground truth (gt_cost): {gt}"
            + (f", the paper's DELTA: {paper}" if paper is not None else "")
        )
    if "reference_valid" in summary:
        verdict = "valid" if summary["reference_valid"] else "NOT valid"
        print(f"against the authors' domain and problem: {verdict} {summary['reference_message']}")


def _print_text(summary: dict[str, Any]) -> None:
    print()
    _print_plan(summary, "plan")
    print(f"decomposed ({len(summary['subgoals'])} sub-goals): {_metrics_line(summary)}")
    if summary["llm_calls"]:
        usage = _usage(
            summary["llm_calls"],
            summary["prompt_tokens"],
            summary["completion_tokens"],
            summary["llm_cost"],
        )
        print(f"total: {usage}")
    if summary["failed_stage"] is not None and summary["status"] != Outcome.LLM_ERROR.value:
        print(
            f"failed: stage {summary['failed_stage']}, check {summary['check']}: "
            f"{summary['error']}",
            file=sys.stderr,
        )
    if summary.get("unsolvable_because"):
        print("unsolvable because:")
        for reason in summary["unsolvable_because"]:
            print(f"  - {reason}")
    und = summary.get("undecomposed")
    if und is not None:
        if und["status"] == "not_run":
            print(f"not decomposed: not run ({und['error']})")
        elif und["status"] == Outcome.PLANNER_TIMEOUT.value:
            print(f"not decomposed: no plan, time limit of {und['time_limit']:g} s reached")
        elif und["plan"] is None:
            print(f"not decomposed: no plan ({und['status']}: {und['error']})")
        else:
            print(f"not decomposed: {_metrics_line(und)}")
    if summary["run_dir"] is not None:
        print(f"run directory: {summary['run_dir']}")
