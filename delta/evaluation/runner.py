"""The evaluation runner: methods x domains x scenes x trials, one JSON record per trial.

::

    from delta.evaluation import run_experiment

    result = run_experiment(
        methods=["delta", "delta-nodp", "llm+p"],
        domains=["laundry", "cleaning"],
        trials=3,
        model="simulated",
        budget_expansions=20_000,
        workers=2,
        out="runs/study",
    )
    result.records[0]["outcome"], result.out / "results.jsonl"

Before the first trial runs, the study's plan (its settings and every
trial) is written to ``OUT/experiment.json`` (:mod:`delta.evaluation.study`).
Every trial runs a :class:`~delta.pipeline.Pipeline` (DELTA, DELTA without
decomposition, or a baseline of :data:`delta.baselines.BASELINES`) with
``run_dir=OUT/runs/<method>/<domain>/<scene>/<trial>/`` on an executor
(:mod:`delta.evaluation.executors`: local worker processes or Ray tasks),
and its record is appended to ``OUT/results.jsonl`` (a
:class:`~delta.evaluation.store.ResultsStore`) the moment it arrives.
``resume=True`` runs exactly the planned trials that are not recorded yet
(and again those that failed for LLM-service reasons); resuming with other
settings is refused, and so is a second session on a folder while one runs
there (the session holds an ``flock`` on ``OUT/.lock``).  Each record carries
the provenance (commit included) of the session that ran it.

``budget_expansions=N`` bounds every planner call by ``N`` expanded nodes
instead of seconds: with it (and no explicit ``time_limit``) no wall-clock
limit applies to the planner, and a trial's record depends only on the seed
and the settings (apart from the timing fields, :data:`TIMING_FIELDS`).

The optimal (undecomposed) plan of each domain x scene pair is computed once
under the same limits and cached in ``OUT/optimal.json`` (``length: null``
when the planner gave up).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO, Any, Literal

from delta.errors import DeltaError, Diagnostic, InputError, LLMServiceError
from delta.evaluation._hold import hold
from delta.evaluation.progress import Progress
from delta.evaluation.store import ResultsStore, trial_key
from delta.evaluation.study import (
    DEFAULT_TIME_LIMIT,
    PLAN_FILE,
    Plan,
    StudySettings,
    differences,
    new_session,
    read_plan,
    source_path,
    write_json_atomic,
    write_plan,
)
from delta.outcomes import Outcome

__all__ = [
    "DELTA_METHODS",
    "METHODS",
    "TIMING_FIELDS",
    "EvalConfig",
    "ExperimentResult",
    "TrialSpec",
    "build_pipeline",
    "comparable",
    "compute_optimal",
    "load_instance",
    "method_label",
    "plan_trials",
    "resume_experiment",
    "run_experiment",
    "run_study",
    "run_trial",
]

#: The DELTA variants (``delta-nodp`` is the paper's "w/o dp." ablation).
DELTA_METHODS: tuple[str, ...] = ("delta", "delta-nodp")
#: Every method name ``run_experiment`` knows.
METHODS: tuple[str, ...] = (
    *DELTA_METHODS,
    "llm+p",
    "llm-genplan",
    "sayplan",
    "llm-as-planner",
)

SIMULATED = "simulated"
#: LLM-GenPlan's program time limit (seconds) when the planner's limit is larger.
GENPLAN_TIME_LIMIT = 10.0

#: The fields of a record that measure time (top level, and per stage under ``stages``).
TIMING_FIELDS: tuple[str, ...] = ("seconds", "planning_time", "latency_s")


def comparable(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record without its timing fields (and without ``executor``), for comparing runs.

    Two runs of the same seeded study with an expansion budget give equal
    ``comparable`` records, whatever the machine's load and the executor.
    """
    out = {k: v for k, v in record.items() if k not in TIMING_FIELDS and k != "executor"}
    stages = record.get("stages")
    if isinstance(stages, Mapping):
        out["stages"] = {
            name: {k: v for k, v in s.items() if k not in TIMING_FIELDS}
            if isinstance(s, Mapping)
            else s
            for name, s in stages.items()
        }
    return out


# ---------------------------------------------------------------------------
# Specs and configuration


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run (picklable: names and paths only)."""

    method: str
    """The method label in the records (``delta``, or ``delta@err0.3-rep2`` in a sweep)."""
    base_method: str
    """The method itself: a key of :data:`METHODS`."""
    domain: str
    """The task name (built-in tasks are named after their domains)."""
    scene: str
    """The scene's name in the records."""
    trial: int
    scene_source: str
    """A registered scene name or a scene file path."""
    task_source: str
    """A registered task name or a task file path."""
    error_rate: float = 0.0
    repair_attempts: int | None = None
    """``None``: the method's own default."""
    run_dir: str = ""
    data: str = ""
    """A folder laid out as the DELTA authors' release the pair comes from (``""``:
    the built-in and registered dataset)."""

    @property
    def key(self) -> tuple[str, str, str, int]:
        """The store key (method, domain, scene, trial)."""
        return (self.method, self.domain, self.scene, self.trial)


@dataclass(frozen=True)
class EvalConfig:
    """Settings shared by every trial of an experiment (picklable)."""

    model: str = SIMULATED
    """A litellm model string, or ``"simulated"`` for :class:`~delta.evaluation.SimulatedLLM`."""
    seed: int = 0
    time_limit: float | None = 60.0
    """The planner's wall-clock limit per (sub-)problem, seconds (``None``: none); also
    LLM-GenPlan's program limit (at most :data:`GENPLAN_TIME_LIMIT`)."""
    budget_expansions: int | None = None
    """The expansion budget of every planner call (``None``: none)."""
    failure_kinds: tuple[str, ...] | None = None
    """The simulator's failure kinds (``None``: all)."""
    service_error_rate: float = 0.0
    """The simulator's rate of LLM-service failures."""
    method_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Extra keyword arguments for each method's factory, by base method name."""
    llm_options: Mapping[str, Any] = field(default_factory=dict)
    """Provider options for every call (``temperature``, ...)."""
    optimal: Mapping[str, Any] = field(default_factory=dict)
    """The cached optimal results, by ``domain/scene`` (filled by :func:`run_experiment`)."""
    executor: str = "local"
    """The executor the trials run on (``"local"`` or ``"ray"``), for the records."""
    git_commit: str = "unknown"
    """The commit of the process running the trials (this session's), for the records."""


@dataclass
class ExperimentResult:
    """What :func:`run_experiment` did."""

    out: Path | None
    trials: list[TrialSpec]
    """Every trial of the experiment (also the finished ones skipped on resume); for a
    dry run of a resume, the planned trials a resume would run."""
    records: list[dict[str, Any]] = field(default_factory=list)
    """Every record in the store after the run (one per trial key)."""
    ran: int = 0
    """Trials run now."""
    skipped: int = 0
    """Trials already recorded and skipped."""
    crashed: list[tuple[TrialSpec, str]] = field(default_factory=list)
    """Trials that raised an unexpected exception (not recorded; resume runs them again)."""
    settings: StudySettings | None = None
    """The study's settings (as planned)."""


def method_label(method: str, error_rate: float, repair: int | None, sweep: bool) -> str:
    """The method's name in the records: plain, or with the sweep point in a sweep."""
    if not sweep:
        return method
    rep = "default" if repair is None else str(repair)
    return f"{method}@err{error_rate:g}-rep{rep}"


# ---------------------------------------------------------------------------
# Resolving domains and scenes


def _resolve_task(source: str) -> str:
    """A task name for ``source`` (a registered name, or a task file registered now)."""
    from delta import datasets

    if source in datasets.list_tasks():
        return source
    if source.endswith(".json") and Path(source).is_file():
        return datasets.register_task(source)
    datasets.load_task(source)  # raises DatasetError with suggestions
    return source


_RELEASES: dict[str, Any] = {}
_RELEASES_LOCK = threading.Lock()


def _release(data: str) -> Any:
    """The :class:`~delta.datasets.Release` of a folder (one per process)."""
    from delta.datasets import Release

    with _RELEASES_LOCK:
        if data not in _RELEASES:
            _RELEASES[data] = Release(data)
        return _RELEASES[data]


def load_instance(task_source: str, scene_source: str, data: str = "") -> Any:
    """The task instance of a trial: from the authors' release when ``data`` names one."""
    if data:
        return _release(data).instance(scene_source, task_source)
    from delta import datasets

    return datasets.load(scene=scene_source, task=_resolve_task(task_source))


def _release_pairs(
    data: str, domains: Sequence[str] | None, scenes: Sequence[str] | None
) -> list[tuple[str, str, str, str]]:
    """The release's pairs with a ground truth, its scene graph and domain."""
    import warnings

    release = _release(data)
    names = [release.resolve_task(d) for d in domains] if domains else None
    if domains and names:
        _refuse_repeats("--domains", names, list(domains))
    if scenes:
        _refuse_repeats("--scenes", list(scenes))
    out: list[tuple[str, str, str, str]] = []
    for pair in release.pairs(names):
        if scenes and pair.scene not in scenes:
            continue
        if pair.missing or pair.scene_file is None:
            lacks = list(pair.missing) or [f"scenes/{pair.scene}.json"]
            warnings.warn(
                f"{release.root}: {pair.scene}/{pair.task} is left out: the release has no "
                + " and no ".join(lacks),
                stacklevel=2,
            )
            continue
        out.append((pair.task, pair.task, pair.scene, pair.scene))
    if not out:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "no pair of the release has its scene graph and domain",
                    file=str(release.root),
                    text=", ".join([*(domains or []), *(scenes or [])]),
                    expected="tasks and scenes of the release (see `delta datasets --data DIR`)",
                )
            ]
        )
    return out


def _scene_label(source: str) -> str:
    from delta import datasets

    if source in datasets.list_scenes():
        return source
    return datasets.load_scene(source).name.lower()


def _pairs(
    domains: Sequence[str] | None, scenes: Sequence[str] | None
) -> list[tuple[str, str, str, str]]:
    """``(task, task_source, scene_label, scene_source)`` for every applicable pair."""
    from delta import datasets

    out: list[tuple[str, str, str, str]] = []
    task_sources = list(domains) if domains else datasets.list_tasks()
    tasks = [_resolve_task(t) for t in task_sources]
    _refuse_repeats("--domains", tasks, task_sources)
    if scenes:
        _refuse_repeats("--scenes", [_scene_label(s) for s in scenes], list(scenes))
    for tsrc, task in zip(task_sources, tasks, strict=True):
        if scenes:
            chosen = list(scenes)
            t = datasets.load_task(task)
            usable = [s for s in chosen if not t.missing(datasets.load_scene(s))]
        else:
            usable = datasets.scenes_for(task)
        for s in usable:
            out.append((task, tsrc, _scene_label(s), s))
    if not out:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "no task applies to any of the scenes given",
                    text=", ".join(scenes or []),
                    expected="scenes that have the items of the tasks (see `delta datasets`)",
                )
            ]
        )
    return out


def plan_trials(
    *,
    methods: Sequence[str],
    domains: Sequence[str] | None = None,
    scenes: Sequence[str] | None = None,
    trials: int = 1,
    error_rates: Sequence[float] = (0.0,),
    repair_attempts: Sequence[int | None] = (None,),
    out: str | Path = ".",
    limit: int | None = None,
    data: str | Path | None = None,
) -> list[TrialSpec]:
    """Every trial of the experiment, in a stable order (see :func:`run_experiment`)."""
    from delta.baselines import BASELINES

    known = (*DELTA_METHODS, *BASELINES)
    bad = [m for m in methods if m not in known]
    if bad:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"unknown method {bad[0]!r}", text=bad[0], expected="one of " + ", ".join(known)
                )
            ]
        )
    if trials < 1:
        raise InputError(diagnostics=[Diagnostic("trials must be >= 1", text=str(trials))])
    for r in error_rates:
        if not 0.0 <= r <= 1.0:
            raise InputError(
                diagnostics=[Diagnostic("error rate out of range", text=str(r), expected="0..1")]
            )
    _refuse_repeats("--methods", methods)
    _refuse_repeats("--error-rates", [float(r) for r in error_rates])
    _refuse_repeats("--repair-attempts", repair_attempts)
    sweep = len(error_rates) > 1 or len(repair_attempts) > 1
    pairs = _release_pairs(str(data), domains, scenes) if data else _pairs(domains, scenes)
    base = Path(out)
    specs: list[TrialSpec] = []
    for rate in error_rates:
        for rep in repair_attempts:
            for m in methods:
                label = method_label(m, rate, rep, sweep)
                for task, tsrc, scene, ssrc in pairs:
                    for t in range(trials):
                        run_dir = base / "runs" / label / task / scene / str(t)
                        specs.append(
                            TrialSpec(
                                method=label,
                                base_method=m,
                                domain=task,
                                scene=scene,
                                trial=t,
                                scene_source=source_path(ssrc),
                                task_source=source_path(tsrc),
                                error_rate=rate,
                                repair_attempts=rep,
                                run_dir=str(run_dir),
                                data=str(data) if data else "",
                            )
                        )
    seen: set[tuple[str, str, str, int]] = set()
    for spec in specs:  # what the checks above cannot see (e.g. a release's repeated pairs)
        if spec.key in seen:
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        f"the trial {'/'.join(map(str, spec.key))} is planned twice",
                        text="/".join(map(str, spec.key)),
                        expected="each method, domain, scene and error rate given once",
                    )
                ]
            )
        seen.add(spec.key)
    return specs[:limit] if limit is not None else specs


def _refuse_repeats(flag: str, values: Sequence[Any], shown: Sequence[str] | None = None) -> None:
    """A usage error naming ``flag`` when a value comes twice (its trials would run twice).

    ``values`` are what the trial keys are made of; ``shown`` the values as given.
    """

    def text(value: Any) -> str:
        if value is None:
            return "default"
        return f"{value:g}" if isinstance(value, float) else str(value)

    first: dict[Any, int] = {}
    for i, value in enumerate(values):
        if value not in first:
            first[value] = i
            continue
        a, b = (shown[first[value]], shown[i]) if shown is not None else (text(value), "")
        what = f"{a} and {b}, both {text(value)}" if b and a != b else text(value)
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"{flag} repeats {what}: its trials would be planned twice under one key",
                    text=text(value),
                    expected=f"each value of {flag} once",
                )
            ]
        )


def _plan_entry(spec: TrialSpec, base: Path) -> dict[str, Any]:
    """A trial of the experiment file (its run folder relative to the run's folder)."""
    entry = asdict(spec)
    run_dir = Path(spec.run_dir)
    entry["run_dir"] = (
        str(run_dir.relative_to(base)) if run_dir.is_relative_to(base) else spec.run_dir
    )
    return entry


def _spec_of(entry: Mapping[str, Any], base: Path, where: str) -> TrialSpec:
    """The trial of an experiment-file entry (its run folder under ``base``)."""
    try:
        values = {f: entry[f] for f in TrialSpec.__dataclass_fields__}
        values["trial"] = int(values["trial"])
        values["error_rate"] = float(values["error_rate"])
        spec = TrialSpec(**values)
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"a planned trial is malformed ({type(e).__name__}: {e})",
                    file=where,
                    path="plan",
                    text=json.dumps(entry, sort_keys=True)[:200],
                    expected="the fields of a TrialSpec",
                )
            ]
        ) from None
    run_dir = Path(spec.run_dir)
    return replace(spec, run_dir=str(run_dir if run_dir.is_absolute() else base / run_dir))


# ---------------------------------------------------------------------------
# Optimal plan lengths


def native_planner(budget_expansions: int | None) -> Any:
    """The native planner (A* + LM-cut), bounded by ``budget_expansions`` expanded nodes."""
    from delta.planning import NativePlanner

    return NativePlanner(node_limit=budget_expansions)


def compute_optimal(
    task: str,
    scene_source: str,
    time_limit: float | None,
    planner: Any = None,
    data: str = "",
    budget_expansions: int | None = None,
) -> dict[str, Any]:
    """The optimal undecomposed plan of ``task`` on the scene (its pruned problem).

    Returns ``{"length", "status", "expanded", "seconds", "plan", "time_limit",
    "budget_expansions", "reference_plan"}``; ``length`` and ``plan`` are
    ``None`` unless the planner proved a plan optimal within ``time_limit``
    seconds and ``budget_expansions`` expanded nodes; ``time_limit=0`` skips
    the search (status ``skipped``).  ``reference_plan`` (the plan of the
    reference sub-goal chain, under the same limits, computed when there is
    no optimal plan) is what the simulated LLM answers plan prompts with
    then.
    """
    inst = load_instance(task, scene_source, data)
    t0 = time.perf_counter()
    solver = planner if planner is not None else native_planner(budget_expansions)
    skipped = time_limit is not None and time_limit <= 0
    plan = None
    status, expanded = "skipped", None
    if not skipped:
        res = solver.solve(inst.domain, inst.problem(), time_limit=time_limit)
        status, expanded = res.status.value, res.expanded
        plan = res.plan if status == "solved_optimally" else None
    reference: list[str] | None = None
    if plan is None:
        from delta.evaluation.simulated import reference_plan

        ref_limit = time_limit
        if skipped:  # the search was skipped, not the reference chain: bound it all the same
            ref_limit = None if budget_expansions is not None else DEFAULT_TIME_LIMIT
        try:
            reference = list(reference_plan(inst, time_limit=ref_limit, planner=solver))
        except DeltaError:
            reference = None
    return {
        "reference_plan": reference,
        "length": len(plan) if plan is not None else None,
        "status": status,
        "expanded": expanded,
        "seconds": time.perf_counter() - t0,
        "plan": list(plan.to_strings()) if plan is not None else None,
        "time_limit": time_limit,
        "budget_expansions": budget_expansions,
    }


def _read_optimal(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        import warnings

        warnings.warn(
            f"{path}: unreadable cache of optimal plans; computing them again", stacklevel=2
        )
        return {}
    return data if isinstance(data, dict) else {}


# ---------------------------------------------------------------------------
# One trial


def build_pipeline(
    method: str,
    llm: Any,
    *,
    repair_attempts: int | None = None,
    time_limit: float | None = 60.0,
    planner: Any = None,
    llm_options: Mapping[str, Any] | None = None,
    **options: Any,
) -> Any:
    """The :class:`~delta.pipeline.Pipeline` of ``method`` with ``llm``.

    ``repair_attempts=None`` keeps the method's default (2 for DELTA, 0 for
    LLM+P).  ``time_limit`` is the planner's limit per (sub-)problem; for
    LLM-GenPlan it bounds each program run, at most :data:`GENPLAN_TIME_LIMIT`.  ``options`` go to the baseline factory or to
    :meth:`~delta.pipeline.Pipeline.delta` (a ``time_limit`` there overrides
    the shared one).
    """
    from delta.pipeline import Pipeline

    extra: dict[str, Any] = dict(options)
    time_limit = extra.pop("time_limit", time_limit)  # a method's own limit wins
    if repair_attempts is not None:
        extra["repair_attempts"] = repair_attempts
    if llm_options:
        extra["llm_options"] = dict(llm_options)
    if method in DELTA_METHODS:
        pipe = Pipeline.delta(
            llm=llm,
            planner=planner,
            decompose=method == "delta",
            time_limit=time_limit,
            **extra,
        )
        if method == "delta-nodp":
            # one sub-problem: on failure there is nothing to merge, so plan it once only
            from delta.stages.planning import AutoregressivePlanning

            pipe = pipe.replace(
                "autoregressive_planning",
                AutoregressivePlanning(time_limit=time_limit, on_failure="fail"),
            )
        return pipe
    from delta.baselines import BASELINES

    if method not in BASELINES:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"unknown method {method!r}",
                    text=method,
                    expected="one of " + ", ".join((*DELTA_METHODS, *BASELINES)),
                )
            ]
        )
    if method == "llm-genplan":
        # the limit of each run of the generated program: the planner's, at most 10 s
        limit = GENPLAN_TIME_LIMIT if time_limit is None else min(time_limit, GENPLAN_TIME_LIMIT)
        extra.setdefault("time_limit", limit)
    else:
        extra.setdefault("time_limit", time_limit)
    return BASELINES[method](llm, planner=planner, **extra)


def _backend(spec: TrialSpec, config: EvalConfig, inst: Any, llm: Any) -> Any:
    from delta.evaluation.simulated import SimulatedLLM

    salt = f"{spec.domain}/{spec.scene}/{spec.trial}"
    if llm is not None:
        if isinstance(llm, SimulatedLLM):
            return llm.bind(inst, salt=salt)
        if not hasattr(llm, "complete") and callable(llm):
            return llm(spec, inst)
        return llm
    if config.model == SIMULATED:
        opt = config.optimal.get(f"{spec.domain}/{spec.scene}") or {}
        return SimulatedLLM(
            inst,
            error_rate=spec.error_rate,
            seed=config.seed,
            kinds=config.failure_kinds,
            service_error_rate=config.service_error_rate,
            plan=opt.get("plan") or opt.get("reference_plan"),
            salt=salt,
            # no cached plan: the reference chain under the trial's own limits (with a
            # budget, expansions and no clock, so that the answer does not depend on speed)
            reference_planner=native_planner(config.budget_expansions)
            if config.budget_expansions is not None
            else None,
            reference_time_limit=config.time_limit,
        )
    from delta.llm import LiteLLMBackend

    return LiteLLMBackend(config.model)


def _stage_summary(trace: Any) -> tuple[dict[str, Any], int]:
    stages: dict[str, Any] = {}
    repairs = 0
    for s in trace.stages:
        latency = sum(float(c.get("latency_s") or 0.0) for c in s.llm_calls)
        n_rep = sum(
            1
            for prev, cur in zip(s.attempts, s.attempts[1:], strict=False)
            if prev.get("failures") and cur.get("attempt", 0) > 0
        )
        repairs += n_rep
        stages[s.name] = {
            "status": s.status,
            "seconds": s.seconds,
            "llm_calls": len(s.llm_calls),
            "tokens": s.tokens,
            "cost": s.cost,
            "latency_s": latency,
            "repairs": n_rep,
            "check": s.check,
        }
    return stages, repairs


def _planning_stats(artifacts: Mapping[str, Any]) -> tuple[float | None, int | None, int]:
    """(planning time, expanded nodes, sub-problems) of a run, also of a failed one."""
    if "planning_time" in artifacts:
        return (
            float(artifacts["planning_time"]),
            int(artifacts.get("expanded") or 0),
            len(artifacts.get("planning_records") or []),
        )
    partial = artifacts.get("autoregressive_planning_partial")
    if partial is not None and hasattr(partial, "planning_time"):
        return (
            float(partial.planning_time),
            int(partial.expanded or 0),
            len(partial.planning_records),
        )
    return None, None, 0


def _unsolvable_because(artifacts: Mapping[str, Any]) -> list[str]:
    """Why the sub-problem the planning stage failed on has no plan (``[]`` if not known)."""
    partial = artifacts.get("autoregressive_planning_partial")
    explanation = getattr(partial, "unsolvable", None)
    return list(explanation.because) if explanation is not None else []


def _artifact_paths(run_dir: Path, base: Path | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for name in ("domain.pddl", "problem.pddl", "plan.txt", "trace.json", "transcript.jsonl"):
        p = run_dir / name
        if p.exists():
            out[name.split(".")[0]] = str(p.relative_to(base) if base else p)
    if (run_dir / "subproblems").is_dir():
        sub = run_dir / "subproblems"
        out["subproblems"] = str(sub.relative_to(base) if base else sub)
    return out


def _model_parameters(spec: TrialSpec, config: EvalConfig) -> dict[str, Any]:
    """The model's parameters for the records: provider options, and the simulator's own."""
    params: dict[str, Any] = dict(config.llm_options)
    if config.model == SIMULATED:
        params.update(
            error_rate=spec.error_rate,
            failure_kinds=list(config.failure_kinds) if config.failure_kinds is not None else None,
            service_error_rate=config.service_error_rate,
        )
    return params


def run_trial(
    spec: TrialSpec,
    config: EvalConfig,
    *,
    llm: Any = None,
    planner: Any = None,
    base: str | Path | None = None,
) -> dict[str, Any]:
    """Run one trial and return its record (see ``docs/evaluation.md`` for the fields).

    ``llm`` overrides the configured model: a backend, a
    :class:`~delta.evaluation.SimulatedLLM` (bound to the trial's task), or
    a factory ``(spec, instance) -> backend``.  ``planner`` overrides the
    native planner (bounded by ``config.budget_expansions``).  A plan of a
    DELTA variant is also validated against the ground truth (the problem
    of the whole scene); an invalid one makes the outcome ``invalid_plan``.
    Every record carries its provenance (:data:`~delta.evaluation.provenance.PROVENANCE_KEYS`).
    """
    from delta.baselines import final_plan
    from delta.evaluation.provenance import provenance
    from delta.planning.validate import validate

    t0 = time.perf_counter()
    inst = load_instance(spec.task_source, spec.scene_source, spec.data)
    if planner is None and config.budget_expansions is not None:
        planner = native_planner(config.budget_expansions)
    record: dict[str, Any] = {
        "method": spec.method,
        "base_method": spec.base_method,
        "domain": spec.domain,
        "scene": spec.scene,
        "trial": spec.trial,
        "model": config.model,
        "model_parameters": _model_parameters(spec, config),
        "seed": config.seed,
        "error_rate": spec.error_rate,
        "repair_limit": spec.repair_attempts,
        "time_limit": config.time_limit,
        "budget_expansions": config.budget_expansions,
        "executor": config.executor,
    }
    opt = config.optimal.get(f"{spec.domain}/{spec.scene}") or {}
    record["optimal_length"] = opt.get("length")
    run_dir = Path(spec.run_dir) if spec.run_dir else None
    base_dir = Path(base) if base is not None else None

    def finish(rec: dict[str, Any]) -> dict[str, Any]:
        here = provenance(git=False)
        rec.update(
            delta_version=here["delta_version"],
            git_commit=config.git_commit,
            python=here["python"],
            platform=here["platform"],
            compiled_planner=here["compiled_planner"],
        )
        return rec

    try:
        backend = _backend(spec, config, inst, llm)
        defaults = getattr(backend, "defaults", None)  # a backend's own request parameters
        if isinstance(defaults, Mapping):
            record["model_parameters"].update({str(k): v for k, v in defaults.items()})
        options = dict(config.method_options.get(spec.base_method, {}))
        pipe = build_pipeline(
            spec.base_method,
            backend,
            repair_attempts=spec.repair_attempts,
            time_limit=options.pop("time_limit", config.time_limit),
            planner=planner,
            llm_options=config.llm_options,
            **options,
        )
        if spec.base_method in DELTA_METHODS:
            inputs: dict[str, Any] = {
                "scene": inst.scene,
                "goal": inst.goal_nl,
                "domain_knowledge": inst.domain_knowledge,
                "mapping": inst.mapping,
            }
        else:
            inputs = {"task": inst}
        result = pipe.run(run_dir=run_dir, trial=spec.trial, **inputs)
    except LLMServiceError as e:
        record.update(
            outcome=Outcome.LLM_ERROR.value,
            ok=False,
            failed_stage=None,
            error=str(e),
            seconds=time.perf_counter() - t0,
        )
        return finish(record)
    outcome = result.outcome
    error = result.error
    failed = result.failed_stage
    plan, validation = final_plan(result)
    if result.ok and spec.base_method in DELTA_METHODS and plan is not None:
        # the ground truth: the authors' problem for a release pair, else the whole scene
        reference = getattr(inst, "reference_problem", None)
        truth = validate(
            inst.domain, reference if reference is not None else inst.problem(prune=False), plan
        )
        record["ground_truth_valid"] = truth.valid
        if not truth.valid:
            outcome, failed = Outcome.INVALID_PLAN, "ground_truth_validation"
            error = f"the plan does not validate against the ground truth: {truth.message}"
    stages, repairs = _stage_summary(result.trace)
    planning_time, expanded, n_sub = _planning_stats(result.artifacts)
    subgoals = result.artifacts.get("subgoals")
    record.update(
        outcome=outcome.value,
        ok=outcome is Outcome.SUCCESS,
        plan_length=len(plan) if plan is not None and len(plan) else None,
        planning_time=planning_time,
        expanded=expanded,
        subproblems=n_sub,
        subgoals=len(subgoals) if subgoals is not None else None,
        tokens=result.trace.tokens,
        cost=result.trace.cost,
        latency_s=sum(s["latency_s"] for s in stages.values()),
        llm_calls=len(result.trace.llm_calls),
        repair_attempts=repairs,
        stages=stages,
        failed_stage=failed,
        error=error,
        unsolvable_because=_unsolvable_because(result.artifacts)
        if outcome is Outcome.UNSOLVABLE
        else [],
        seconds=time.perf_counter() - t0,
        run_dir=str(run_dir.relative_to(base_dir) if run_dir and base_dir else run_dir or ""),
        artifacts=_artifact_paths(run_dir, base_dir) if run_dir else {},
    )
    injected = getattr(backend, "injected", None)
    if injected is not None:
        record["injected"] = list(injected)
    del validation
    return finish(record)


# ---------------------------------------------------------------------------
# The experiment


def _as_list(value: Any, default: Sequence[Any]) -> list[Any]:
    if value is None:
        return list(default)
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        return [value]
    return list(value)


def _tuple_or_none(values: Sequence[str] | None) -> tuple[str, ...] | None:
    return tuple(values) if values is not None else None


def study_settings(
    *,
    methods: Sequence[str] = ("delta",),
    domains: Sequence[str] | None = None,
    scenes: Sequence[str] | None = None,
    trials: int = 1,
    model: str = SIMULATED,
    limit: int | None = None,
    error_rate: float | Sequence[float] = 0.0,
    seed: int = 0,
    repair_attempts: int | Sequence[int | None] | None = None,
    time_limit: float | Literal["auto"] | None = "auto",
    optimal_time_limit: float | None = None,
    budget_expansions: int | None = None,
    failure_kinds: Sequence[str] | None = None,
    service_error_rate: float = 0.0,
    method_options: Mapping[str, Mapping[str, Any]] | None = None,
    llm_options: Mapping[str, Any] | None = None,
    data: str | Path | None = None,
    executor: str = "local",
    provider: Mapping[str, Any] | None = None,
) -> StudySettings:
    """The validated :class:`~delta.evaluation.study.StudySettings` of :func:`run_experiment`'s
    arguments (``time_limit="auto"``: 60 s without an expansion budget, none with one)."""
    if time_limit == "auto":
        time_limit = None if budget_expansions is not None else DEFAULT_TIME_LIMIT
    rates = _as_list(error_rate, (0.0,))
    settings = StudySettings(
        methods=tuple(_as_list(methods, ("delta",))),
        domains=tuple(source_path(str(d)) for d in domains) if domains is not None else None,
        scenes=tuple(source_path(str(s)) for s in scenes) if scenes is not None else None,
        data=str(Path(data).resolve()) if data else None,
        trials=trials,
        model=model,
        seed=seed,
        error_rates=tuple(float(r) if isinstance(r, int | float) else r for r in rates),
        repair_attempts=tuple(_as_list(repair_attempts, (None,))),
        time_limit=float(time_limit) if isinstance(time_limit, int) else time_limit,
        optimal_time_limit=optimal_time_limit,
        budget_expansions=budget_expansions,
        failure_kinds=_tuple_or_none(failure_kinds),
        service_error_rate=service_error_rate,
        limit=limit,
        method_options={k: dict(v) for k, v in (method_options or {}).items()},
        llm_options=dict(llm_options or {}),
        executor=executor,
        provider=dict(provider or {}),
    )
    return settings.validate()


def run_experiment(
    *,
    methods: Sequence[str] = ("delta",),
    domains: Sequence[str] | None = None,
    scenes: Sequence[str] | None = None,
    trials: int = 1,
    model: str = SIMULATED,
    out: str | Path | None = None,
    resume: bool = False,
    limit: int | None = None,
    dry_run: bool = False,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    error_rate: float | Sequence[float] = 0.0,
    seed: int = 0,
    repair_attempts: int | Sequence[int | None] | None = None,
    time_limit: float | Literal["auto"] | None = "auto",
    optimal_time_limit: float | None = None,
    budget_expansions: int | None = None,
    failure_kinds: Sequence[str] | None = None,
    service_error_rate: float = 0.0,
    method_options: Mapping[str, Mapping[str, Any]] | None = None,
    llm_options: Mapping[str, Any] | None = None,
    llm: Any = None,
    planner: Any = None,
    progress: IO[str] | bool | None = None,
    data: str | Path | None = None,
) -> ExperimentResult:
    """Run (or, with ``dry_run``, list) the trials of an experiment.

    ``methods`` are names of :data:`METHODS`; ``domains`` task names or task
    files (default: every task); ``scenes`` scene names or scene files
    (default: every scene a task applies to; a task is skipped on scenes
    lacking its items).  ``model`` is a litellm model string or
    ``"simulated"`` (``error_rate``, ``seed``, ``failure_kinds``,
    ``service_error_rate`` configure the simulator); ``llm`` overrides it
    with a backend or a factory ``(spec, instance) -> backend``.

    Limits: ``budget_expansions`` bounds every planner call by expanded
    nodes; ``time_limit`` (seconds per planner call; ``"auto"``: 60 s
    without a budget, none with one) by the clock.  ``optimal_time_limit``
    bounds the optimal plan of each pair (default ``time_limit``; 0 skips
    it; the budget applies there too).

    A list of error rates and/or of ``repair_attempts`` values makes a
    robustness sweep: every combination runs, and the method labels in the
    records carry the point (``delta@err0.3-rep2``).

    ``data`` names a folder laid out as the DELTA authors' release: the
    pairs are then its (scene, task) pairs with a ground truth and a scene
    graph (``domains`` and ``scenes`` select among them), each planned and
    judged against the authors' domain and problem.

    Records go to ``out/results.jsonl``; the plan to ``out/experiment.json``
    first.  ``resume`` continues the planned study in ``out`` (the settings
    must be the planned ones; :func:`resume_experiment` takes them from the
    plan).  ``executor`` is ``"local"`` (``workers`` processes) or
    ``"ray"`` (a local Ray cluster of ``workers`` CPUs, or the cluster at
    ``ray_address``).  ``progress`` is a stream for the progress display
    (``True``: standard error).  Returns an :class:`ExperimentResult`.
    Bad arguments raise :class:`~delta.errors.InputError` naming them.
    """
    settings = study_settings(
        methods=methods,
        domains=domains,
        scenes=scenes,
        trials=trials,
        model=model,
        limit=limit,
        error_rate=error_rate,
        seed=seed,
        repair_attempts=repair_attempts,
        time_limit=time_limit,
        optimal_time_limit=optimal_time_limit,
        budget_expansions=budget_expansions,
        failure_kinds=failure_kinds,
        service_error_rate=service_error_rate,
        method_options=method_options,
        llm_options=llm_options,
        data=data,
        executor=executor,
    )
    return run_study(
        settings,
        out=out,
        resume=resume,
        dry_run=dry_run,
        workers=workers,
        ray_address=ray_address,
        llm=llm,
        planner=planner,
        progress=progress,
    )


def resume_experiment(
    out: str | Path,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    llm: Any = None,
    planner: Any = None,
    progress: IO[str] | bool | None = None,
) -> ExperimentResult:
    """Run the planned trials of the study in ``out`` that are not recorded yet."""
    plan = read_plan(Path(out) / PLAN_FILE)
    return run_study(
        plan.settings,
        out=out,
        resume=True,
        workers=workers,
        ray_address=ray_address,
        llm=llm,
        planner=planner,
        progress=progress,
    )


def _specs(settings: StudySettings, base: Path) -> list[TrialSpec]:
    return plan_trials(
        methods=settings.methods,
        domains=settings.domains,
        scenes=settings.scenes,
        trials=settings.trials,
        error_rates=settings.error_rates,
        repair_attempts=settings.repair_attempts,
        out=base,
        limit=settings.limit,
        data=settings.data,
    )


def _refuse_other_settings(planned: StudySettings, settings: StudySettings, where: Path) -> None:
    diffs = differences(planned, settings.to_json())
    if not diffs:
        return
    raise InputError(
        diagnostics=[
            Diagnostic(
                f"resuming with other settings than planned: {name} is {given!r}, "
                f"planned {stored!r}",
                file=str(where),
                path=name,
                text=json.dumps(given, default=str),
                expected=f"{json.dumps(stored, default=str)} (the planned value), or a new "
                "output folder for a new study",
            )
            for name, given, stored in diffs
        ]
    )


def _check_picklable(llm: Any, planner: Any) -> None:
    for name, value in (("llm", llm), ("planner", planner)):
        if value is None:
            continue
        try:
            pickle.dumps(value)
        except Exception as e:  # pickling can raise nearly anything
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        f"{name}= cannot be sent to worker processes ({type(e).__name__}: {e})",
                        path=name,
                        expected="a picklable object (a module-level class or function), or "
                        "workers=1 with the local executor",
                    )
                ]
            ) from None


def run_study(
    settings: StudySettings,
    *,
    out: str | Path | None,
    resume: bool = False,
    dry_run: bool = False,
    workers: int = 1,
    ray_address: str | None = None,
    llm: Any = None,
    planner: Any = None,
    progress: IO[str] | bool | None = None,
) -> ExperimentResult:
    """Run the study of ``settings`` (see :func:`run_experiment`, which builds them)."""
    from delta.evaluation.executors import make_executor

    settings.validate()
    if workers < 1:
        raise InputError(
            diagnostics=[Diagnostic(f"workers must be >= 1, not {workers}", path="workers")]
        )
    base = Path(out) if out is not None else None
    if resume and base is None:
        raise InputError(
            diagnostics=[
                Diagnostic("resuming needs the study's folder", expected="--resume DIR (out=DIR)")
            ]
        )
    if dry_run and resume and base is not None:
        return _missing(settings, base)
    if dry_run:
        return ExperimentResult(
            out=base, trials=_specs(settings, base or Path(".")), settings=settings
        )
    if base is None:
        raise InputError(diagnostics=[Diagnostic("an output folder is needed", expected="out=DIR")])
    if planner is not None and settings.budget_expansions is not None:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "budget_expansions bounds the native planner; with planner= give that "
                    "planner its own bound",
                    path="budget_expansions",
                )
            ]
        )
    with _folder_lock(base):
        pool = make_executor(settings.executor, workers, ray_address)
        pool.prestart()  # local workers start (and import delta) while the study is planned
        try:
            return _run_planned(settings, base, pool, resume, workers, ray_address, llm, planner,
                                progress)  # fmt: skip
        finally:
            pool.close()


#: The lock file of a run folder: held (``flock``) by the session running the study.
LOCK_FILE = ".lock"


@contextlib.contextmanager
def _folder_lock(base: Path) -> Iterator[None]:
    """Hold the run folder's lock for the session; a usage error if another session holds it."""
    import fcntl

    base.mkdir(parents=True, exist_ok=True)
    path = base / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        f"another `delta eval` (process {holder}) is running this study; "
                        "two sessions at once would run its trials twice",
                        file=str(path),
                        expected="wait for it to end (or stop it), then --resume",
                    )
                ]
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _missing(settings: StudySettings, base: Path) -> ExperimentResult:
    """What ``--resume --dry-run`` lists: the planned trials not recorded yet (nothing written)."""
    from delta.evaluation.store import RETRY_OUTCOMES

    plan_path = base / PLAN_FILE
    plan = read_plan(plan_path)
    _refuse_other_settings(plan.settings, settings, plan_path)
    specs = [_spec_of(entry, base, str(plan_path)) for entry in plan.trials]
    results = base / "results.jsonl"
    records = ResultsStore.load(results) if results.exists() else []
    done = {trial_key(r) for r in records if r.get("outcome") not in RETRY_OUTCOMES}
    todo = [s for s in specs if s.key not in done]
    return ExperimentResult(
        out=base, trials=todo, skipped=len(specs) - len(todo), settings=plan.settings
    )


def _run_planned(
    settings: StudySettings,
    base: Path,
    pool: Any,
    resume: bool,
    workers: int,
    ray_address: str | None,
    llm: Any,
    planner: Any,
    progress: IO[str] | bool | None,
) -> ExperimentResult:
    from delta.evaluation.provenance import provenance

    plan_path = base / PLAN_FILE
    results_path = base / "results.jsonl"
    here = provenance()  # this session's (the records carry it, not the planner's)
    if resume:
        plan = read_plan(plan_path)
        _refuse_other_settings(plan.settings, settings, plan_path)
        specs = [_spec_of(entry, base, str(plan_path)) for entry in plan.trials]
        planned_commit = plan.provenance.get("git_commit")
        if planned_commit and planned_commit != here["git_commit"]:
            print(
                f"delta eval: warning: resuming at commit {here['git_commit']}, the study was "
                f"planned at {planned_commit}; each record names the commit that ran it",
                file=sys.stderr,
            )
    else:
        if plan_path.exists() or (results_path.exists() and results_path.stat().st_size):
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        "this folder holds a study already; resume it (--resume) or choose "
                        "another output folder",
                        file=str(plan_path if plan_path.exists() else results_path),
                    )
                ]
            )
        specs = _specs(settings, base)
        base.mkdir(parents=True, exist_ok=True)
        plan = Plan(
            settings=settings,
            trials=[_plan_entry(s, base) for s in specs],
            provenance={
                **here,
                "executor": settings.executor,
                "model": settings.model,
                "model_parameters": {**settings.provider, **settings.llm_options},
                "seed": settings.seed,
            },
            created=time.time(),
        )
    session = new_session(settings.executor, workers, ray_address)
    session["provenance"] = here
    plan.sessions.append(session)
    write_plan(plan_path, plan)
    hold("planned", base)

    stream: IO[str] | None = sys.stderr if progress is True else (progress or None)
    store = ResultsStore(results_path, resume=True)
    planned = {s.key for s in specs}
    strangers = [k for k in store.done if k not in planned]
    if strangers:
        store.close()
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"{len(strangers)} record(s) are of trials the plan does not have, "
                    f"e.g. {'/'.join(map(str, strangers[0]))}",
                    file=str(results_path),
                    expected=f"the trials planned in {plan_path}",
                )
            ]
        )
    result = ExperimentResult(out=base, trials=specs, settings=settings)
    commit = str(here.get("git_commit") or "unknown")
    try:
        with pool:
            if not pool.in_process:
                _check_picklable(llm, planner)
            optimal = _optimal_table(specs, base, pool, settings, planner, stream)
            config = EvalConfig(
                model=settings.model,
                seed=settings.seed,
                time_limit=settings.time_limit,
                budget_expansions=settings.budget_expansions,
                failure_kinds=settings.failure_kinds,
                service_error_rate=settings.service_error_rate,
                method_options={k: dict(v) for k, v in settings.method_options.items()},
                llm_options=dict(settings.llm_options),
                optimal=optimal,
                executor=settings.executor,
                git_commit=commit,
            )
            todo = [s for s in specs if s.key not in store]
            result.skipped = len(specs) - len(todo)
            if not pool.in_process:
                # the pairs whose optimal plan took longest first: fewer idle workers at the end
                todo.sort(key=lambda s: -_pair_seconds(optimal, s))
            calls = [(run_trial, (s, config), {"llm": llm, "planner": planner, "base": base})
                     for s in todo]  # fmt: skip
            with Progress("trials", len(todo), stream, done=result.skipped) as bar:
                for i, status, value in pool.map(_run_call, calls):
                    spec = todo[i]
                    if status != "ok":
                        result.crashed.append((spec, str(value)))
                        bar.update(crashed=True)
                        continue
                    rec = value
                    if trial_key(rec) != spec.key:
                        result.crashed.append((spec, f"record key {trial_key(rec)} != {spec.key}"))
                        bar.update(crashed=True)
                        continue
                    if not store.append(rec):  # the plan's keys are unique: this is a bug
                        raise RuntimeError(
                            f"internal inconsistency: trial {'/'.join(map(str, spec.key))} "
                            "was recorded twice"
                        )
                    result.ran += 1
                    bar.update(failed=rec.get("outcome") != Outcome.SUCCESS.value)
                    hold(f"record:{result.ran}", base)
    finally:
        store.close()
    result.records = ResultsStore.load(results_path) if results_path.exists() else []
    plan.sessions[-1].update(finished=time.time(), ran=result.ran, crashed=len(result.crashed))
    write_plan(plan_path, plan)
    return result


def _pair_seconds(optimal: Mapping[str, Any], spec: TrialSpec) -> float:
    """How long the optimal plan of the trial's pair took (a guess of the trial's cost)."""
    entry = optimal.get(f"{spec.domain}/{spec.scene}")
    seconds = entry.get("seconds") if isinstance(entry, Mapping) else None
    return float(seconds) if isinstance(seconds, int | float) else 0.0


def _run_call(fn: Any, args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> Any:
    """``fn(*args, **kwargs)`` (the executors call module-level functions with positionals)."""
    return fn(*args, **kwargs)


def _fresh(entry: Any, limit: float | None, budget: int | None) -> bool:
    """True if a cached optimum was computed under these very limits."""
    return (
        isinstance(entry, dict)
        and entry.get("status") != "error"
        and entry.get("time_limit") == limit
        and entry.get("budget_expansions") == budget
    )


def _optimal_table(
    specs: Sequence[TrialSpec],
    base: Path,
    pool: Any,
    settings: StudySettings,
    planner: Any,
    stream: IO[str] | None,
) -> dict[str, Any]:
    """Load ``optimal.json`` and compute the missing pairs (each once, on ``pool``)."""
    import warnings

    path = base / "optimal.json"
    table = _read_optimal(path)
    limit = settings.optimal_limit
    budget = settings.budget_expansions
    wanted: dict[str, tuple[str, str, str]] = {}
    for s in specs:
        wanted.setdefault(f"{s.domain}/{s.scene}", (s.task_source, s.scene_source, s.data))
    missing = [k for k in wanted if not _fresh(table.get(k), limit, budget)]
    calls: list[tuple[Any, tuple[Any, ...], dict[str, Any]]] = [
        (compute_optimal, (*wanted[k][:2], limit, planner, wanted[k][2], budget), {})
        for k in missing
    ]
    with Progress("optimal plans", len(calls), stream) as bar:
        for i, status, value in pool.map(_run_call, calls):
            key = missing[i]
            if status != "ok":
                warnings.warn(f"the optimal plan of {key} failed: {value}", stacklevel=2)
                value = {"status": "error", "error": str(value), "length": None, "plan": None,
                         "time_limit": limit, "budget_expansions": budget}  # fmt: skip
            table[key] = value
            write_json_atomic(path, table)
            bar.update(failed=value.get("length") is None)
            hold(f"optimal:{bar.done}", base)
    return table
