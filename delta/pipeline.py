"""The :class:`Pipeline` runner, its result and its trace.

A pipeline is a list of :class:`~delta.stages.Stage` objects that run in
order over a shared set of named artifacts: the inputs given to
:meth:`Pipeline.run` (``scene``, ``goal``, ``domain_knowledge``, ``task``,
...) and every stage's outputs.  The wiring is checked when the pipeline is
built: every required input of every stage must come from an earlier stage
or be an input of the pipeline, with a compatible type; otherwise
:class:`~delta.errors.PipelineWiringError` (a ``TypeError``) is raised
before any LLM call.  :meth:`Pipeline.run` then checks that the inputs it is
given cover what the stages need.

A failing stage does not lose what was computed: :meth:`Pipeline.run`
returns a :class:`PipelineResult` with ``ok=False``, the failed stage and
check, the artifacts computed so far and the full trace.  With ``run_dir``
every LLM call is written to ``run_dir/transcript.jsonl`` as it ends (see
:mod:`delta.llm.transcript`), so ``delta run --replay`` can answer a later
run from it.
"""

from __future__ import annotations

import dataclasses
import json
import time
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from delta.errors import (
    DeltaError,
    LLMDeadlineError,
    LLMError,
    PipelineError,
    PipelineWiringError,
    SandboxError,
    StageError,
)
from delta.llm.base import Deadline, LLMBackend
from delta.llm.config import LLMConfig
from delta.llm.transcript import TRANSCRIPT_FILE, Transcript
from delta.outcomes import Outcome
from delta.planning.plan import Plan
from delta.planning.planner import Planner
from delta.planning.validate import ValidationReport
from delta.stages.base import Stage, StageContext, StageSpec

__all__ = ["STANDARD_INPUTS", "Pipeline", "PipelineResult", "RunTrace", "StageRecord"]

#: Inputs a dataset task supplies when the caller leaves them out: (input, task attribute).
_TASK_INPUTS: tuple[tuple[str, str], ...] = (
    ("scene", "scene"),
    ("goal", "goal_nl"),
    ("domain_knowledge", "domain_knowledge"),
    ("mapping", "mapping"),
)

#: The inputs of the built-in pipelines (:meth:`Pipeline.delta`, :meth:`Pipeline.offline`,
#: :meth:`Pipeline.reference`): a dataset ``task`` and what it supplies.
STANDARD_INPUTS: tuple[str, ...] = ("task", *(name for name, _ in _TASK_INPUTS))


@dataclass
class StageRecord:
    """What one stage did: timing, status, LLM calls, repair attempts and events."""

    name: str
    stage_class: str
    status: str = "pending"
    """``ok``, ``failed`` or ``skipped``."""
    seconds: float = 0.0
    check: str | None = None
    error: str | None = None
    llm_calls: list[dict[str, Any]] = field(default_factory=list)
    attempts: list[dict[str, Any]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)

    @property
    def prompt_tokens(self) -> int:
        """Prompt tokens of the stage's LLM calls (``0`` where not reported)."""
        return sum(c.get("prompt_tokens") or 0 for c in self.llm_calls)

    @property
    def completion_tokens(self) -> int:
        """Completion tokens of the stage's LLM calls (``0`` where not reported)."""
        return sum(c.get("completion_tokens") or 0 for c in self.llm_calls)

    @property
    def tokens(self) -> int:
        """Prompt plus completion tokens of the stage's LLM calls."""
        return self.prompt_tokens + self.completion_tokens

    @property
    def cost(self) -> float | None:
        """Total LLM cost in US dollars (``None`` when no call had a price)."""
        costs = [c["cost"] for c in self.llm_calls if c.get("cost") is not None]
        return sum(costs) if costs else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        d = dataclasses.asdict(self)
        d["prompt_tokens"] = self.prompt_tokens
        d["completion_tokens"] = self.completion_tokens
        d["tokens"] = self.tokens
        d["cost"] = self.cost
        return d


@dataclass
class RunTrace:
    """The trace of a run: one :class:`StageRecord` per stage, in order."""

    stages: list[StageRecord] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def llm_calls(self) -> list[dict[str, Any]]:
        """Every LLM call of the run, in order."""
        return [c for s in self.stages for c in s.llm_calls]

    @property
    def prompt_tokens(self) -> int:
        """Prompt tokens over all stages."""
        return sum(s.prompt_tokens for s in self.stages)

    @property
    def completion_tokens(self) -> int:
        """Completion tokens over all stages."""
        return sum(s.completion_tokens for s in self.stages)

    @property
    def tokens(self) -> int:
        """Total tokens over all stages."""
        return sum(s.tokens for s in self.stages)

    @property
    def cost(self) -> float | None:
        """Total LLM cost (``None`` when no call had a price)."""
        costs = [c for c in (s.cost for s in self.stages) if c is not None]
        return sum(costs) if costs else None

    def stage(self, name: str) -> StageRecord | None:
        """The record of the stage called ``name``."""
        for s in self.stages:
            if s.name == name:
                return s
        return None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "seconds": self.seconds,
            "llm_calls": len(self.llm_calls),
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "tokens": self.tokens,
            "cost": self.cost,
            "stages": [s.to_dict() for s in self.stages],
        }


@dataclass
class PipelineResult:
    """The outcome of :meth:`Pipeline.run`.

    ``artifacts`` holds the inputs and every output computed (``domain``,
    ``pruned_scene``, ``problem``, ``subgoals``, ``plan``, ``validation``,
    ...), also when a stage failed.
    """

    ok: bool
    outcome: Outcome
    artifacts: dict[str, Any]
    trace: RunTrace
    failed_stage: str | None = None
    error: str | None = None
    run_dir: Path | None = None

    @property
    def plan(self) -> Plan | None:
        """The final :class:`~delta.planning.plan.Plan`, or ``None``."""
        plan: Plan | None = self.artifacts.get("plan")
        return plan

    @property
    def validation(self) -> ValidationReport | None:
        """The :class:`~delta.planning.validate.ValidationReport` of the plan, or ``None``."""
        report: ValidationReport | None = self.artifacts.get("validation")
        return report

    @property
    def valid(self) -> bool:
        """True if the plan validates against the full problem."""
        v = self.validation
        return bool(v is not None and getattr(v, "valid", False))

    def __getitem__(self, name: str) -> Any:
        return self.artifacts[name]


class Pipeline:
    """Runs stages in order; see the module docstring.

    ``Pipeline([...stages], llm=backend, planner=planner)``;
    :meth:`delta` builds the paper's five LLM stages, :meth:`offline` their
    offline counterparts, :meth:`reference` a dataset task's own problem and
    decomposition.

    ``llm`` is the :class:`~delta.llm.LLMBackend` of the LLM stages (required
    when a stage has ``uses_llm``); ``planner`` the
    :class:`~delta.planning.Planner` of the planning stages (``None``: the
    in-process A* with LM-cut); ``llm_options`` go with every LLM call.
    ``inputs`` names what :meth:`run` will be given (a mapping to types, or
    just names): then an input that no earlier stage produces and that is
    not among them is a wiring error.  Without ``inputs`` the pipeline's
    inputs are the required inputs that no stage produces (listed by
    :attr:`inputs`).  Either way the wiring is checked here, and
    :class:`~delta.errors.PipelineWiringError` (a ``TypeError``) names every
    stage input that only a later stage produces, that is not available, or
    whose type does not match what produces it, and every LLM stage without
    a backend.
    """

    def __init__(
        self,
        stages: Sequence[Stage[Any]],
        *,
        llm: LLMBackend | None = None,
        planner: Planner | None = None,
        repair_attempts: int = 2,
        llm_options: Mapping[str, Any] | None = None,
        inputs: Mapping[str, Any] | Iterable[str] | None = None,
    ) -> None:
        if not stages:
            raise PipelineError("a pipeline needs at least one stage")
        for s in stages:
            if not isinstance(s, Stage):
                raise PipelineError(
                    f"{s!r} is not a Stage (subclass delta.stages.Stage and define run())"
                )
        names = [s.name for s in stages]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise PipelineError(f"two stages fill the same slot: {sorted(dup)}")
        if repair_attempts < 0:
            raise PipelineError("repair_attempts must be >= 0")
        if llm is not None and not callable(getattr(llm, "complete", None)):
            raise PipelineWiringError(
                f"llm={llm!r} is not an LLM backend (it needs a complete(messages, ...) method)"
            )
        if planner is None:
            from delta.planning.planner import NativePlanner

            planner = NativePlanner()
        elif not callable(getattr(planner, "solve", None)):
            raise PipelineWiringError(
                f"planner={planner!r} is not a Planner (it needs a solve(domain, problem) method)"
            )
        self.stages: list[Stage[Any]] = list(stages)
        self.llm: LLMBackend | None = llm
        self.planner: Planner = planner
        self.repair_attempts = repair_attempts
        self.llm_options: dict[str, Any] = dict(llm_options or {})
        self.declared_inputs: dict[str, Any] | None = (
            None
            if inputs is None
            else (dict(inputs) if isinstance(inputs, Mapping) else dict.fromkeys(inputs, Any))
        )
        """The ``inputs`` given to the constructor (``None``: inferred)."""
        self.specs: list[StageSpec] = []
        """Every stage's :class:`~delta.stages.StageSpec`, in order."""
        self._needs: dict[str, tuple[Any, str]] = {}
        self._wire()

    @property
    def inputs(self) -> dict[str, Any]:
        """The required inputs :meth:`run` must be given (unless a ``task`` supplies them)."""
        return {name: t for name, (t, _) in self._needs.items()}

    def _wire(self) -> None:
        """Read every stage's spec and check that the stages fit (see the class docstring)."""
        specs = [type(stage).spec() for stage in self.stages]
        declared = self.declared_inputs
        # name -> (type, who provides it)
        available: dict[str, tuple[Any, str]] = {
            k: (t, "the pipeline's input") for k, t in (declared or {}).items()
        }
        needs: dict[str, tuple[Any, str]] = {}
        problems: list[str] = []
        for i, (stage, spec) in enumerate(zip(self.stages, specs, strict=True)):
            label = f"stage {stage.name!r} ({type(stage).__name__})"
            if stage.uses_llm and self.llm is None:
                problems.append(
                    f"{label} calls an LLM but the pipeline has no backend "
                    "(pass llm=... or model=...)"
                )
            for pname, ptype in spec.required.items():
                if pname in available:
                    problems += _mismatch(label, "needs", pname, ptype, available[pname])
                    if available[pname][1] == "the pipeline's input":
                        needs.setdefault(pname, (ptype, label))
                    continue
                later = next(
                    (
                        f"stage {self.stages[j].name!r}"
                        for j in range(i + 1, len(specs))
                        if pname in specs[j].outputs
                    ),
                    None,
                )
                if later is not None:
                    problems.append(
                        f"{label} needs {pname!r}, which no earlier stage produces (only the "
                        f"later {later} does)"
                    )
                elif declared is not None:
                    problems.append(
                        f"{label} needs {pname!r}, which no earlier stage produces and which is "
                        f"not an input of the pipeline ({', '.join(sorted(declared)) or 'none'})"
                    )
                else:
                    needs[pname] = (ptype, label)
                    available[pname] = (ptype, "the pipeline's input")
            for pname, ptype in spec.optional.items():
                if pname in available:
                    problems += _mismatch(label, "takes", pname, ptype, available[pname])
            for oname, otype in spec.outputs.items():
                available[oname] = (otype, f"stage {stage.name!r}")
        if problems:
            raise PipelineWiringError(
                "the pipeline does not fit together:\n- " + "\n- ".join(problems)
            )
        self.specs = specs
        self._needs = needs

    # -- construction -------------------------------------------------------

    @classmethod
    def delta(
        cls,
        model: str | LLMBackend | LLMConfig | None = None,
        *,
        llm: LLMBackend | None = None,
        planner: Planner | None = None,
        repair_attempts: int = 2,
        decompose: bool = True,
        accumulate: bool = False,
        time_limit: float | None = 60.0,
        llm_options: Mapping[str, Any] | None = None,
    ) -> Pipeline:
        """The paper's five stages with an LLM.

        ``model`` is a litellm model string (``"openai/gpt-4o"``), an
        :class:`~delta.llm.LLMConfig` (model, URL, key, temperature,
        time-outs, deadline) or an :class:`~delta.llm.LLMBackend`; ``llm`` is
        the same as a keyword.  ``decompose=False`` gives the "w/o dp."
        ablation.
        """
        from delta.stages import (
            AutoregressivePlanning,
            DomainGeneration,
            GoalDecomposition,
            NoDecomposition,
            ProblemGeneration,
            SceneGraphPruning,
        )

        choice: str | LLMBackend | LLMConfig | None = llm if llm is not None else model
        if choice is None:
            raise PipelineError(
                "Pipeline.delta needs a model (a litellm model string, an LLMConfig or a backend)"
            )
        backend: LLMBackend
        if isinstance(choice, str):
            from delta.llm import LiteLLMBackend

            backend = LiteLLMBackend(choice)
        elif isinstance(choice, LLMConfig):
            backend = choice.backend()
        else:
            backend = choice
        return cls(
            [
                DomainGeneration(),
                SceneGraphPruning(),
                ProblemGeneration(),
                GoalDecomposition(accumulate=accumulate) if decompose else NoDecomposition(),
                AutoregressivePlanning(time_limit=time_limit),
            ],
            llm=backend,
            planner=planner,
            repair_attempts=repair_attempts,
            llm_options=llm_options,
            inputs=STANDARD_INPUTS,
        )

    @classmethod
    def offline(
        cls,
        *,
        planner: Planner | None = None,
        decompose: bool = True,
        accumulate: bool = True,
        time_limit: float | None = 60.0,
    ) -> Pipeline:
        """The offline counterparts of the five stages (no LLM, no API key).

        Runs on a task from :func:`delta.datasets.load` (``run(task=...)``):
        the task's domain, relevance pruning, the compiled problem, automatic
        goal decomposition (or none, with ``decompose=False``), and
        autoregressive planning.
        """
        from delta.stages import (
            AutoDecomposition,
            AutoregressivePlanning,
            BuiltinDomain,
            CompileProblem,
            NoDecomposition,
            RelevancePruning,
        )

        return cls(
            [
                BuiltinDomain(),
                RelevancePruning(),
                CompileProblem(),
                AutoDecomposition(accumulate=accumulate) if decompose else NoDecomposition(),
                AutoregressivePlanning(time_limit=time_limit),
            ],
            planner=planner,
            inputs=STANDARD_INPUTS,
        )

    @classmethod
    def reference(
        cls,
        *,
        planner: Planner | None = None,
        order: str = "search",
        improve: bool = True,
        time_limit: float | None = 60.0,
        order_budget: int | None = None,
        trial_budget: int | None = None,
        improve_budget: int | None = None,
        window_budget: int | None = None,
    ) -> Pipeline:
        """The task's own domain, problem and reference decomposition (no LLM).

        For a dataset task, above all a :class:`~delta.datasets.ReleaseInstance`
        of the DELTA authors' release: their domain, their problem (or the one
        compiled from the scene graph where the release has none) and their
        ``subgoal_pddl``, planned as an accumulating chain.  ``order="search"``
        lets the planning stage choose the order of the sub-goals and
        ``improve`` re-plans windows around the seams (see
        :class:`~delta.stages.AutoregressivePlanning`); the budgets are node
        counts (``None``: the defaults of :mod:`delta.planning.chain`; those of one
        trial and one window grow with the sub-problems of the given chain).
        """
        from delta.planning import chain
        from delta.stages import AutoregressivePlanning, BuiltinDomain, TaskDecomposition
        from delta.stages.reference import TaskProblem

        if order not in ("given", "search"):
            raise PipelineError(f"unknown order {order!r}; expected 'given' or 'search'")
        planning = AutoregressivePlanning(
            time_limit=time_limit,
            accumulate=True,
            order="search" if order == "search" else "given",
            improve=improve,
            order_budget=chain.ORDER_BUDGET if order_budget is None else order_budget,
            trial_budget=trial_budget,
            improve_budget=chain.IMPROVE_BUDGET if improve_budget is None else improve_budget,
            window_budget=window_budget,
        )
        return cls(
            [BuiltinDomain(), TaskProblem(), TaskDecomposition(), planning],
            planner=planner,
            inputs=STANDARD_INPUTS,
        )

    def replace(
        self,
        name: str,
        stage: Stage[Any],
        *,
        inputs: Mapping[str, Any] | Iterable[str] | None = None,
    ) -> Pipeline:
        """A copy with the stage in slot ``name`` replaced by ``stage`` (wiring checked again).

        ``inputs`` adds inputs the new stage needs to those the pipeline
        declared (a pipeline without declared inputs infers them anyway).
        """
        if name not in self.stage_names:
            raise PipelineError(f"no stage {name!r}; stages are {self.stage_names}")
        stages = [stage if s.name == name else s for s in self.stages]
        declared = self.declared_inputs
        if declared is not None and inputs is not None:
            extra = dict(inputs) if isinstance(inputs, Mapping) else dict.fromkeys(inputs, Any)
            declared = {**declared, **extra}
        return Pipeline(
            stages,
            llm=self.llm,
            planner=self.planner,
            repair_attempts=self.repair_attempts,
            llm_options=self.llm_options,
            inputs=declared,
        )

    @property
    def stage_names(self) -> list[str]:
        """The slots, in order."""
        return [s.name for s in self.stages]

    # -- wiring -------------------------------------------------------------

    def check(self, inputs: Mapping[str, Any] | Iterable[str]) -> list[StageSpec]:
        """Check that the given run inputs cover what the stages need (before any LLM call).

        ``inputs`` maps input names to values (their types are checked) or
        is just the names.  Raises :class:`~delta.errors.PipelineWiringError`
        (a :class:`~delta.errors.PipelineError` and a ``TypeError``) listing
        every missing or mistyped input; returns the stages' specs.
        """
        if isinstance(inputs, Mapping):
            given: dict[str, Any] = {k: type(v) for k, v in inputs.items() if v is not None}
        else:
            given = dict.fromkeys(inputs, Any)
        problems: list[str] = []
        for pname, (ptype, label) in self._needs.items():
            if pname not in given:
                problems.append(
                    f"{label} needs {pname!r}, which no earlier stage produces and the run was "
                    "not given"
                )
            elif not _compatible(given[pname], ptype):
                problems.append(
                    f"{label} needs {pname!r} of type {_tname(ptype)}, but gets "
                    f"{_tname(given[pname])}"
                )
        # an optional input given with the wrong type is as wrong as a required one
        produced: set[str] = set()
        for stage, spec in zip(self.stages, self.specs, strict=True):
            for pname, ptype in spec.optional.items():
                if (
                    pname in given
                    and pname not in produced
                    and not _compatible(given[pname], ptype)
                ):
                    problems.append(
                        f"stage {stage.name!r} takes {pname!r} of type {_tname(ptype)}, but gets "
                        f"{_tname(given[pname])}"
                    )
            produced.update(spec.outputs)
        if problems:
            raise PipelineWiringError(
                "the pipeline does not fit together:\n- " + "\n- ".join(problems)
            )
        return list(self.specs)

    # -- running ------------------------------------------------------------

    def run(
        self,
        *,
        run_dir: str | Path | None = None,
        trial: int = 0,
        raise_on_error: bool = False,
        on_stage: Callable[[StageRecord], None] | None = None,
        deadline: Deadline | float | None = None,
        **inputs: Any,
    ) -> PipelineResult:
        """Run every stage in order on ``inputs`` (``scene``, ``goal``, ...).

        ``task`` (a :class:`~delta.datasets.TaskInstance`) fills in ``scene``,
        ``goal``, ``domain_knowledge`` and ``mapping`` where they are not given.

        Returns a :class:`PipelineResult`.  A stage that fails its checks
        ends the run with ``ok=False`` (or raises, with
        ``raise_on_error=True``); every artifact computed so far is kept, and
        written to ``run_dir`` when given, where ``transcript.jsonl`` gets
        every LLM call as it ends.  ``on_stage`` is called with each stage's
        :class:`StageRecord` as soon as the stage has finished (ok, failed or
        skipped), e.g. to print progress.  ``deadline`` (seconds from now, or
        a :class:`~delta.llm.Deadline` shared with the backend) bounds the
        run: no stage starts after it (the run ends with
        :class:`~delta.errors.LLMDeadlineError`, outcome ``llm_error``) and
        every LLM call ends by it; a planning stage runs to its own time limit.

        Each stage's result is checked against its ``run()`` annotation: an
        instance of the declared dataclass, or a mapping with every declared
        field, each holding a value of its declared class.  A :class:`~delta.errors.PipelineError` while a
        stage runs (a result without a declared output, a stage setting the
        input cannot meet such as a prompt budget too small for one room) is
        raised, not recorded as an outcome: the configuration or the plug-in
        is at fault, not the model.
        """
        inputs = {k: v for k, v in inputs.items() if v is not None}
        task = inputs.get("task")
        if task is not None:
            # A dataset task (delta.datasets.load) supplies whatever the caller left out.
            for name, attr in _TASK_INPUTS:
                value = getattr(task, attr, None)
                if name not in inputs and value is not None:
                    inputs[name] = value
        self.check(inputs)
        limit = Deadline.for_run(deadline, self.llm)
        out_dir = Path(run_dir) if run_dir is not None else None
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
        transcript = self._transcript(out_dir)
        artifacts: dict[str, Any] = dict(inputs)
        trace = RunTrace()
        t_start = time.perf_counter()
        failed: str | None = None
        error: str | None = None
        outcome = Outcome.SUCCESS
        caught: BaseException | None = None
        try:
            for stage, spec in zip(self.stages, self.specs, strict=True):
                record = StageRecord(stage.name, type(stage).__name__)
                trace.stages.append(record)
                if failed is not None:
                    record.status = "skipped"
                    if on_stage is not None:
                        on_stage(record)
                    continue
                ctx = StageContext(
                    stage=stage.name,
                    llm=self.llm,
                    planner=self.planner,
                    repair_attempts=self.repair_attempts,
                    trial=trial,
                    run_dir=out_dir,
                    llm_options=self.llm_options,
                    deadline=limit,
                    transcript=transcript,
                )
                kwargs = {
                    k: artifacts[k] for k in (*spec.required, *spec.optional) if k in artifacts
                }
                t0 = time.perf_counter()
                try:
                    if limit is not None and limit.expired:
                        raise LLMDeadlineError(
                            f"the deadline of {limit.seconds:g} s was reached before stage "
                            f"{stage.name!r} started",
                            model=getattr(self.llm, "model", None),
                            attempts=0,
                        )
                    produced = stage.run(ctx, **kwargs)
                    values = _outputs_of(produced, spec, stage)
                    artifacts.update(values)
                    record.outputs = list(values)
                    record.status = "ok"
                except StageError as e:
                    failed, error, caught = stage.name, str(e), e
                    outcome = _outcome(e.check)
                    record.status, record.check, record.error = "failed", e.check, str(e)
                    if e.partial is not None:
                        artifacts[f"{stage.name}_partial"] = e.partial
                except LLMError as e:
                    failed, error, caught = stage.name, str(e), e
                    outcome = Outcome.LLM_ERROR
                    record.status, record.check, record.error = "failed", outcome.value, str(e)
                except (SandboxError, PipelineError):
                    # No OS isolation here, a stage that breaks its contract, or a setting
                    # the input cannot meet (a prompt budget too small for one room): the
                    # fault of the machine or of the configuration, not the model's. Not an
                    # outcome of the run (an evaluation would blame the model): raised.
                    raise
                except DeltaError as e:
                    failed, error, caught = stage.name, str(e), e
                    outcome = Outcome.PARSE_ERROR
                    record.status, record.check, record.error = "failed", outcome.value, str(e)
                finally:
                    record.seconds = time.perf_counter() - t0
                    record.llm_calls = list(ctx.llm_calls)
                    record.attempts = [a.to_dict() for a in ctx.attempts]
                    record.events = list(ctx.events)
                if on_stage is not None:
                    on_stage(record)
        finally:
            transcript.close()
        trace.seconds = time.perf_counter() - t_start
        ok = failed is None
        if ok:
            validation = artifacts.get("validation")
            if validation is not None and not getattr(validation, "valid", True):
                ok, outcome = False, Outcome.INVALID_PLAN
                error = getattr(validation, "message", "the plan does not validate")
        result = PipelineResult(
            ok=ok,
            outcome=outcome,
            artifacts=artifacts,
            trace=trace,
            failed_stage=failed,
            error=error,
            run_dir=out_dir,
        )
        if out_dir is not None:
            write_run_dir(result, out_dir)
        if caught is not None and raise_on_error:
            raise caught
        return result

    def _transcript(self, out_dir: Path | None) -> Transcript:
        """The run's transcript: ``out_dir/transcript.jsonl``, or in memory only.

        A :class:`~delta.llm.ReplayBackend` that records into that very file
        keeps it (the run's calls are its recording); one that replays from
        it is refused, since the run would overwrite what it replays.
        """
        if out_dir is None:
            return Transcript()
        path = out_dir / TRANSCRIPT_FILE
        from delta.llm.replay import ReplayBackend

        llm = self.llm
        if isinstance(llm, ReplayBackend) and _same_file(llm.file, path):
            if llm.mode == "replay":
                raise PipelineError(
                    f"run_dir {out_dir} holds the recording this run replays ({path}); "
                    "write the run to another directory"
                )
            return Transcript()
        return Transcript(path)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _outputs_of(produced: Any, spec: StageSpec, stage: Stage[Any]) -> dict[str, Any]:
    """A stage's result as its outputs, checked against what its ``run()`` declares.

    The result must be an instance of the declared output dataclass, or a
    mapping (or another dataclass) with every declared field; each declared
    field must hold a value of its declared type (classes are compared, not
    the arguments of generics).  Raises :class:`~delta.errors.PipelineError`
    naming the stage and every missing or mistyped field.
    """
    label = f"stage {stage.name!r} ({type(stage).__name__})"
    declared = spec.output_type
    if dataclasses.is_dataclass(produced) and not isinstance(produced, type):
        values = {f.name: getattr(produced, f.name) for f in dataclasses.fields(produced)}
    elif isinstance(produced, Mapping):
        values = dict(produced)
    else:
        want = "the dataclass named in its run() annotation"
        if declared is not None:
            want = declared.__name__
        raise PipelineError(
            f"{label} returned {type(produced).__name__}; it must return {want} "
            "(or a mapping of its fields)"
        )
    if declared is None:
        return values
    problems: list[str] = []
    missing = [name for name in spec.outputs if name not in values]
    if missing:
        problems.append(
            f"no {', '.join(repr(m) for m in missing)} "
            f"(its run() declares {declared.__name__} with {', '.join(spec.outputs)})"
        )
    for name, want_type in spec.outputs.items():
        if name in values and not _fits(values[name], want_type):
            problems.append(f"{name!r} is {type(values[name]).__name__}, not {_tname(want_type)}")
    if problems:
        raise PipelineError(f"{label} returned a wrong result: " + "; ".join(problems))
    return values


def _fits(value: Any, want: Any) -> bool:
    """Whether ``value`` is of the declared type ``want`` (the class only, for generics)."""
    want = _strip_annotated(want)
    if want is Any:
        return True
    if want is None or want is type(None):
        return value is None
    if _is_union(want):
        return any(_fits(value, member) for member in typing.get_args(want))
    origin = typing.get_origin(want)
    if origin is typing.Literal:
        return value in typing.get_args(want)
    cls = want if origin is None else origin
    if not isinstance(cls, type):
        return True  # a TypeVar, a NewType, a forward reference: nothing to test
    try:
        return isinstance(value, cls)
    except TypeError:  # e.g. a protocol that is not runtime-checkable
        return True


def _outcome(check: str) -> Outcome:
    try:
        return Outcome(check)
    except ValueError:
        return Outcome.INVALID_PLAN


def _mismatch(label: str, verb: str, name: str, want: Any, have: tuple[Any, str]) -> list[str]:
    """``[problem]`` when what is available as ``name`` does not fit the type wanted."""
    if _compatible(have[0], want):
        return []
    return [
        f"{label} {verb} {name!r} of type {_tname(want)}, but {have[1]} gives {_tname(have[0])}"
    ]


def _tname(t: Any) -> str:
    """A type as written in an annotation (``SceneGraph``, ``dict[str, Any]``, ``Domain | None``)."""
    if t is Any:
        return "Any"
    if t is type(None) or t is None:
        return "None"
    if _is_union(t):
        return " | ".join(_tname(a) for a in typing.get_args(t))
    origin = typing.get_origin(t)
    args = typing.get_args(t)
    if origin is not None and args:
        shown = [
            "[" + ", ".join(_tname(x) for x in a) + "]" if isinstance(a, list) else _tname(a)
            for a in args
        ]
        return f"{_tname(origin)}[{', '.join(shown)}]"
    if a_name := getattr(t, "__name__", None):
        return str(a_name)
    return "..." if t is Ellipsis else str(t)


def _is_union(t: Any) -> bool:
    origin = typing.get_origin(t)
    return origin is typing.Union or origin is types.UnionType


def _strip_annotated(t: Any) -> Any:
    while typing.get_origin(t) is typing.Annotated:
        t = typing.get_args(t)[0]
    return t


def _compatible(have: Any, want: Any) -> bool:
    """Whether what is declared as ``have`` may be passed where ``want`` is declared.

    ``Any`` fits everything.  A union fits when every member fits (so
    ``Domain | None`` fits ``Domain | None`` but not ``Domain``); a value fits
    a union when it fits a member.  Generics compare their classes
    (``typing.get_origin``) and, where both give them, their arguments
    (``list[str]`` does not fit ``list[int]``).  What cannot be compared
    statically (type variables, forward references, protocols that are not
    runtime-checkable) fits; the outputs are checked again when the stage
    has run.
    """
    have, want = _strip_annotated(have), _strip_annotated(want)
    if have is Any or want is Any or have == want:
        return True
    if have is None:
        have = type(None)
    if want is None:
        want = type(None)
    if _is_union(have):
        return all(_compatible(member, want) for member in typing.get_args(have))
    if _is_union(want):
        return any(_compatible(have, member) for member in typing.get_args(want))
    h_origin, w_origin = typing.get_origin(have), typing.get_origin(want)
    if h_origin is typing.Literal:
        if w_origin is typing.Literal:
            return set(typing.get_args(have)) <= set(typing.get_args(want))
        return all(_compatible(type(v), want) for v in typing.get_args(have))
    if w_origin is typing.Literal:
        return True  # a str may or may not be one of the literals: checked when it runs
    if have is type(None) or want is type(None):
        return want is object
    h_cls = have if h_origin is None else h_origin
    w_cls = want if w_origin is None else w_origin
    # Test the classes, never the aliases: on Python 3.10 isinstance(list[str], type) is true
    # and issubclass(list[str], ...) raises TypeError.
    if not (isinstance(h_cls, type) and isinstance(w_cls, type)):
        return True  # a TypeVar, a NewType, a forward reference: nothing to compare
    try:
        if not issubclass(h_cls, w_cls):
            return False
    except TypeError:  # e.g. a protocol that is not runtime-checkable
        return True
    return _args_compatible(typing.get_args(have), typing.get_args(want))


def _args_compatible(have: tuple[Any, ...], want: tuple[Any, ...]) -> bool:
    """The arguments of two generics whose classes fit (missing arguments mean ``Any``)."""
    if not have or not want:
        return True
    if Ellipsis in have or Ellipsis in want:  # tuple[X, ...]: every element type must fit
        h_items = [a for a in have if a is not Ellipsis]
        w_items = [a for a in want if a is not Ellipsis]
        return all(_compatible(h, w) for h in h_items for w in w_items)
    if len(have) != len(want):
        return True  # different generics (a subclass with other parameters): not comparable
    for h, w in zip(have, want, strict=True):
        if isinstance(h, list) or isinstance(w, list):  # Callable[[args], result]
            both = isinstance(h, list) and isinstance(w, list) and len(h) == len(w)
            # parameters are contravariant
            if both and not all(_compatible(wa, ha) for ha, wa in zip(h, w, strict=True)):
                return False
            continue
        if not _compatible(h, w):
            return False
    return True


def write_run_dir(result: PipelineResult, out_dir: Path) -> None:
    """Write a run's artifacts: PDDL files, sub-problems, plan and trace (``trace.json``)."""
    from delta.pddl.writer import to_pddl

    a = result.artifacts
    domain = a.get("domain")
    problem = a.get("problem")
    if domain is not None:
        (out_dir / "domain.pddl").write_text(to_pddl(domain), encoding="utf-8")
    if problem is not None:
        (out_dir / "problem.pddl").write_text(to_pddl(problem), encoding="utf-8")
    subproblems = a.get("subproblems") or []
    if subproblems:
        sub_dir = out_dir / "subproblems"
        sub_dir.mkdir(exist_ok=True)
        for i, sp in enumerate(subproblems, start=1):
            (sub_dir / f"subproblem_{i:02d}.pddl").write_text(to_pddl(sp), encoding="utf-8")
    plan = a.get("plan")
    if plan is not None:
        (out_dir / "plan.txt").write_text(plan.to_text(), encoding="utf-8")
    summary = {
        "ok": result.ok,
        "outcome": result.outcome.value,
        "failed_stage": result.failed_stage,
        "error": result.error,
        "trace": result.trace.to_dict(),
    }
    (out_dir / "trace.json").write_text(json.dumps(summary, indent=2, default=str), "utf-8")
    # transcript.jsonl was written call by call during the run (see Pipeline.run)
