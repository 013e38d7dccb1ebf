"""The evaluation runner: methods x domains x scenes x trials, one JSON record per trial.

::

    from delta.evaluation import run_experiment

    result = run_experiment(
        methods=["delta", "delta-nodp", "llm+p"],
        domains=["laundry", "cleaning"],
        trials=3,
        model="simulated",
        out="runs/study",
    )
    result.records[0]["outcome"], result.out / "results.jsonl"

Every trial runs a :class:`~delta.pipeline.Pipeline` (DELTA, DELTA without
decomposition, or a baseline of :data:`delta.baselines.BASELINES`) with
``run_dir=OUT/runs/<method>/<domain>/<scene>/<trial>/`` and its record is
appended to ``OUT/results.jsonl`` (a :class:`~delta.evaluation.store.ResultsStore`)
the moment it ends.  ``resume=True`` skips the finished trials and runs again
those that failed for LLM-service reasons.

The optimal (undecomposed) plan length of each domain x scene pair is
computed once with the native planner under a time limit and cached in
``OUT/optimal.json`` (``None`` when the planner times out).

Trials run on any :class:`concurrent.futures.Executor` (``executor=``); by
default a thread pool of ``workers`` threads, and with more than one worker
the planner calls go to a shared process pool (:class:`ProcessPlanner`) so
that CPU-bound search does not serialise on the GIL.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import threading
import time
import traceback
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

from delta.errors import DeltaError, Diagnostic, InputError, LLMServiceError
from delta.evaluation.store import ResultsStore, trial_key
from delta.outcomes import Outcome

__all__ = [
    "DELTA_METHODS",
    "METHODS",
    "EvalConfig",
    "ExperimentResult",
    "ProcessPlanner",
    "TrialSpec",
    "build_pipeline",
    "compute_optimal",
    "load_instance",
    "method_label",
    "plan_trials",
    "run_experiment",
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
    """The planner's limit per (sub-)problem, seconds; also LLM-GenPlan's program limit."""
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


@dataclass
class ExperimentResult:
    """What :func:`run_experiment` did."""

    out: Path | None
    trials: list[TrialSpec]
    """Every trial of the experiment (also the finished ones skipped on resume)."""
    records: list[dict[str, Any]] = field(default_factory=list)
    """Every record in the store after the run (one per trial key)."""
    ran: int = 0
    """Trials run now."""
    skipped: int = 0
    """Trials already recorded and skipped."""
    crashed: list[tuple[TrialSpec, str]] = field(default_factory=list)
    """Trials that raised an unexpected exception (not recorded; resume runs them again)."""


def method_label(method: str, error_rate: float, repair: int | None, sweep: bool) -> str:
    """The method's name in the records: plain, or with the sweep point in a sweep."""
    if not sweep:
        return method
    rep = "default" if repair is None else str(repair)
    return f"{method}@err{error_rate:g}-rep{rep}"


# ---------------------------------------------------------------------------
# Planning in worker processes

_POOL_LOCK = threading.Lock()
_POOLS: dict[int, ProcessPoolExecutor] = {}


def _shared_pool(workers: int) -> ProcessPoolExecutor:
    with _POOL_LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            ctx = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
            _POOLS[workers] = pool
        return pool


def _shutdown_pools() -> None:
    with _POOL_LOCK:
        pools = list(_POOLS.values())
        _POOLS.clear()
    for pool in pools:
        pool.shutdown(wait=False, cancel_futures=True)


def _solve_in_process(
    planner: Any, domain: Any, problem: Any, time_limit: float | None, memory: float | None
) -> Any:
    return planner.solve(domain, problem, time_limit=time_limit, memory_limit_mb=memory)


class ProcessPlanner:
    """A :class:`~delta.planning.Planner` that runs another planner in a shared process pool.

    ``planner`` (default :class:`~delta.planning.NativePlanner`) must be
    picklable, as are the domain and problem.  The pool (``workers``
    processes, ``spawn`` start method) is shared by every
    :class:`ProcessPlanner` with the same ``workers``.  A pickled
    :class:`ProcessPlanner` (sent to another process) solves in that process.
    """

    def __init__(self, planner: Any = None, *, workers: int = 2) -> None:
        from delta.planning import NativePlanner

        self.planner = planner if planner is not None else NativePlanner()
        self.workers = workers
        self._local = False

    @property
    def name(self) -> str:
        """The inner planner's name."""
        return str(self.planner.name)

    def __getstate__(self) -> dict[str, Any]:
        return {"planner": self.planner, "workers": self.workers, "_local": True}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def solve(
        self,
        domain: Any,
        problem: Any,
        *,
        time_limit: float | None = None,
        memory_limit_mb: float | None = None,
    ) -> Any:
        """Solve in a worker process (in this process after unpickling, or if the pool broke)."""
        if self._local:
            return self.planner.solve(
                domain, problem, time_limit=time_limit, memory_limit_mb=memory_limit_mb
            )
        from concurrent.futures.process import BrokenProcessPool

        try:
            future = _shared_pool(self.workers).submit(
                _solve_in_process, self.planner, domain, problem, time_limit, memory_limit_mb
            )
            return future.result()
        except (BrokenProcessPool, RuntimeError):
            return self.planner.solve(
                domain, problem, time_limit=time_limit, memory_limit_mb=memory_limit_mb
            )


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
    for tsrc in task_sources:
        task = _resolve_task(tsrc)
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
                                scene_source=ssrc,
                                task_source=tsrc,
                                error_rate=rate,
                                repair_attempts=rep,
                                run_dir=str(run_dir),
                                data=str(data) if data else "",
                            )
                        )
    return specs[:limit] if limit is not None else specs


# ---------------------------------------------------------------------------
# Optimal plan lengths


def compute_optimal(
    task: str,
    scene_source: str,
    time_limit: float | None,
    planner: Any = None,
    data: str = "",
) -> dict[str, Any]:
    """The optimal undecomposed plan of ``task`` on the scene (its pruned problem).

    Returns ``{"length", "status", "expanded", "seconds", "plan", "time_limit",
    "reference_plan"}``; ``length`` and ``plan`` are ``None`` unless the
    planner proved a plan optimal within ``time_limit``; ``reference_plan``
    (the plan of the reference sub-goal chain, computed when there is no
    optimal plan) is what the simulated LLM answers plan prompts with then.
    """
    from delta.planning import NativePlanner

    inst = load_instance(task, scene_source, data)
    t0 = time.perf_counter()
    if time_limit is not None and time_limit <= 0:
        return {"length": None, "status": "skipped", "expanded": None, "seconds": 0.0,
                "plan": None, "time_limit": time_limit}  # fmt: skip
    res = (planner or NativePlanner()).solve(inst.domain, inst.problem(), time_limit=time_limit)
    plan = res.plan if res.status.value == "solved_optimally" else None
    reference: list[str] | None = None
    if plan is None:
        from delta.evaluation.simulated import reference_plan

        try:
            reference = list(reference_plan(inst, time_limit=time_limit))
        except DeltaError:
            reference = None
    return {
        "reference_plan": reference,
        "length": len(plan) if plan is not None else None,
        "status": res.status.value,
        "expanded": res.expanded,
        "seconds": time.perf_counter() - t0,
        "plan": list(plan.to_strings()) if plan is not None else None,
        "time_limit": time_limit,
    }


def _read_optimal(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        return {}  # a cache: recompute rather than fail
    return data if isinstance(data, dict) else {}


def _write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True), encoding="utf-8")
    os.replace(tmp, path)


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
    a factory ``(spec, instance) -> backend``.  A plan of a DELTA variant is
    also validated against the ground truth (the problem of the whole
    scene); an invalid one makes the outcome ``invalid_plan``.
    """
    from delta.baselines import final_plan
    from delta.planning.validate import validate

    t0 = time.perf_counter()
    inst = load_instance(spec.task_source, spec.scene_source, spec.data)
    record: dict[str, Any] = {
        "method": spec.method,
        "base_method": spec.base_method,
        "domain": spec.domain,
        "scene": spec.scene,
        "trial": spec.trial,
        "model": config.model,
        "seed": config.seed,
        "error_rate": spec.error_rate,
        "repair_limit": spec.repair_attempts,
        "time_limit": config.time_limit,
    }
    opt = config.optimal.get(f"{spec.domain}/{spec.scene}") or {}
    record["optimal_length"] = opt.get("length")
    run_dir = Path(spec.run_dir) if spec.run_dir else None
    base_dir = Path(base) if base is not None else None
    try:
        backend = _backend(spec, config, inst, llm)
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
        return record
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
    return record


# ---------------------------------------------------------------------------
# Progress


class _Progress:
    """A one-line progress display on a stream (``\\r`` on a terminal, lines otherwise)."""

    def __init__(self, total: int, stream: IO[str] | None) -> None:
        self.total = total
        self.stream = stream
        self.done = 0
        self.success = 0
        self.cost = 0.0
        self.t0 = time.perf_counter()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def update(self, record: Mapping[str, Any] | None) -> None:
        self.done += 1
        if record is not None:
            self.success += 1 if record.get("outcome") == Outcome.SUCCESS.value else 0
            self.cost += float(record.get("cost") or 0.0)
        if self.stream is None:
            return
        rate = 100.0 * self.success / self.done if self.done else 0.0
        line = (
            f"[{self.done}/{self.total}] success {self.success}/{self.done} ({rate:.0f}%) "
            f"cost ${self.cost:.4f} elapsed {time.perf_counter() - self.t0:.0f}s"
        )
        if self.tty:
            self.stream.write("\r" + line + ("\n" if self.done == self.total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


# ---------------------------------------------------------------------------
# The experiment


def _as_list(value: Any, default: Sequence[Any]) -> list[Any]:
    if value is None:
        return list(default)
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        return [value]
    return list(value)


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
    executor: Executor | None = None,
    error_rate: float | Sequence[float] = 0.0,
    seed: int = 0,
    repair_attempts: int | Sequence[int | None] | None = None,
    time_limit: float | None = 60.0,
    optimal_time_limit: float | None = None,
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

    A list of error rates and/or of ``repair_attempts`` values makes a
    robustness sweep: every combination runs, and the method labels in the
    records carry the point (``delta@err0.3-rep2``).

    ``data`` names a folder laid out as the DELTA authors' release: the
    pairs are then its (scene, task) pairs with a ground truth and a scene
    graph (``domains`` and ``scenes`` select among them), each planned and
    judged against the authors' domain and problem.

    Records go to ``out/results.jsonl``; ``resume`` continues an earlier run
    in ``out``.  ``executor`` runs the trials (default: a thread pool of
    ``workers``); ``progress`` is a stream for the progress line (``True``:
    standard error).  Returns an :class:`ExperimentResult`.
    """
    rates = [float(r) for r in _as_list(error_rate, (0.0,))]
    repairs = _as_list(repair_attempts, (None,))
    base = Path(out) if out is not None else None
    specs = plan_trials(
        methods=methods,
        domains=domains,
        scenes=scenes,
        trials=trials,
        error_rates=rates,
        repair_attempts=repairs,
        out=base if base is not None else Path("."),
        limit=limit,
        data=data,
    )
    if dry_run:
        return ExperimentResult(out=base, trials=specs)
    if base is None:
        raise InputError(diagnostics=[Diagnostic("an output folder is needed", expected="out=DIR")])
    base.mkdir(parents=True, exist_ok=True)
    stream: IO[str] | None = sys.stderr if progress is True else (progress or None)
    own_pool = executor is None
    pool: Executor = executor or ThreadPoolExecutor(max_workers=max(1, workers))
    plan_with = planner
    if plan_with is None and own_pool and workers > 1:
        plan_with = ProcessPlanner(workers=workers)
    store = ResultsStore(base / "results.jsonl", resume=resume)
    result = ExperimentResult(out=base, trials=specs)
    try:
        optimal = _optimal_table(specs, base, pool, time_limit, optimal_time_limit, plan_with)
        config = EvalConfig(
            model=model,
            seed=seed,
            time_limit=time_limit,
            failure_kinds=tuple(failure_kinds) if failure_kinds is not None else None,
            service_error_rate=service_error_rate,
            method_options={k: dict(v) for k, v in (method_options or {}).items()},
            llm_options=dict(llm_options or {}),
            optimal=optimal,
        )
        todo = [s for s in specs if s.key not in store]
        result.skipped = len(specs) - len(todo)
        bar = _Progress(len(todo), stream)
        futures: dict[Future[dict[str, Any]], TrialSpec] = {
            pool.submit(run_trial, s, config, llm=llm, planner=plan_with, base=base): s
            for s in todo
        }
        pending = set(futures)
        while pending:
            finished, pending = wait_futures(pending, return_when="FIRST_COMPLETED")
            for fut in finished:
                spec = futures[fut]
                try:
                    rec = fut.result()
                except Exception as e:  # a bug or bad input in one trial: not recorded
                    detail = "".join(traceback.format_exception_only(type(e), e)).strip()
                    result.crashed.append((spec, detail))
                    bar.update(None)
                    continue
                if trial_key(rec) != spec.key:
                    result.crashed.append((spec, f"record key {trial_key(rec)} != {spec.key}"))
                    bar.update(None)
                    continue
                store.append(rec)
                result.ran += 1
                bar.update(rec)
    finally:
        store.close()
        if own_pool:
            pool.shutdown(wait=True, cancel_futures=True)
            _shutdown_pools()
    result.records = ResultsStore.load(base / "results.jsonl") if result.ran or len(store) else []
    _write_json_atomic(
        base / "experiment.json",
        {
            "methods": list(methods),
            "domains": list(domains or []),
            "scenes": list(scenes or []),
            "trials": trials,
            "model": model,
            "error_rates": rates,
            "repair_attempts": repairs,
            "seed": seed,
            "time_limit": time_limit,
            "trial_count": len(specs),
            "data": str(data) if data else None,
        },
    )
    return result


def _stale(entry: Any, limit: float | None) -> bool:
    """True if a cached optimum must be computed (again) under ``limit``."""
    if not isinstance(entry, dict):
        return True
    if limit is not None and limit <= 0:
        return False
    if entry.get("status") == "skipped":
        return True
    cached = entry.get("time_limit")
    if entry.get("length") is None and cached is not None:
        return limit is None or float(cached) < limit
    return False


def _optimal_table(
    specs: Sequence[TrialSpec],
    base: Path,
    pool: Executor,
    time_limit: float | None,
    optimal_time_limit: float | None,
    planner: Any,
) -> dict[str, Any]:
    """Load ``optimal.json`` and compute the missing pairs (each once, on ``pool``)."""
    path = base / "optimal.json"
    table = _read_optimal(path)
    limit = optimal_time_limit if optimal_time_limit is not None else time_limit
    wanted: dict[str, tuple[str, str, str]] = {}
    for s in specs:
        wanted.setdefault(f"{s.domain}/{s.scene}", (s.task_source, s.scene_source, s.data))
    missing = {k: v for k, v in wanted.items() if _stale(table.get(k), limit)}
    futures = {
        pool.submit(compute_optimal, tsrc, ssrc, limit, planner, data): key
        for key, (tsrc, ssrc, data) in missing.items()
    }
    for fut in futures:
        table[futures[fut]] = fut.result()
        _write_json_atomic(path, table)
    return table


def spec_dict(spec: TrialSpec) -> dict[str, Any]:
    """A trial spec as a JSON-ready dictionary (for ``--dry-run`` listings)."""
    return asdict(spec)
