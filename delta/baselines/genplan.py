"""LLM-GenPlan: the LLM writes a Python program that plans, and debugs it with feedback.

Pipeline: :class:`~delta.baselines.llm_as_planner.BaselineInputs` ->
:class:`DomainSummary` (the LLM summarises the PDDL domain) ->
:class:`StrategyProposal` (it proposes a simple strategy) ->
:class:`GeneralizedPlanProgram` (it implements the strategy as
``get_plan(objects, init, goal)``; the program is run in the sandbox
(:mod:`delta.sandbox`: OS isolation, limits) on the ground-truth problem, its
plan validated, and up to ``max_fix_rounds`` times the traceback, time-out or
the validator's report goes back to the LLM for a fix).

The three prompts form one conversation.  Outcomes of the program stage:
``genplan_exception`` (the program raised, exited or crashed),
``genplan_timeout`` (time or memory limit), ``output_not_plan`` (it returned
something that is not a list of steps), ``invalid_plan``; ``parse_error``
when an answer holds no ``get_plan``.  Where no OS isolation works the stage
raises :class:`~delta.errors.SandboxError` instead of running the program,
unless ``allow_unisolated=True``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from delta.baselines.llm_as_planner import BaselineInputs, PlanValidation, backend_of
from delta.errors import PlanFormatError, SandboxError, StageError
from delta.llm.base import Message
from delta.outcomes import Outcome
from delta.pddl.model import Atom, Domain, Not, Problem
from delta.pipeline import Pipeline
from delta.planning.plan import Plan, PlanStep, read_plan
from delta.planning.validate import ValidationReport, validate
from delta.sandbox import IsolationChoice, Policy, SandboxResult, run_function
from delta.stages.base import CheckFailure, LLMAttempt, Stage, StageContext
from delta.stages.decomposition import goal_literals
from delta.stages.prompting import render_prompt

__all__ = [
    "DomainSummary",
    "GenPlanOutput",
    "GeneralizedPlanProgram",
    "StrategyOutput",
    "StrategyProposal",
    "SummaryOutput",
    "extract_program",
    "genplan_inputs",
    "llm_genplan",
]

FUNCTION = "get_plan"


def genplan_inputs(domain: Domain, problem: Problem) -> dict[str, Any]:
    """The arguments of ``get_plan`` for ``problem`` (JSON-ready; tuples arrive as lists).

    ``objects``: ``{name: type}`` (problem objects and domain constants);
    ``init``: ``[(predicate, arg, ...), ...]``; ``goal``: the goal literals,
    ``(predicate, arg, ...)`` or ``("not", (predicate, arg, ...))``.  Raises
    :class:`~delta.errors.StageError` when the goal is not a conjunction of
    literals.
    """
    objects = {c.name: c.type for c in domain.constants}
    objects.update({o.name: o.type for o in problem.objects})
    init = [[a.predicate, *a.args] for a in problem.init]
    literals = goal_literals(problem.goal)
    if literals is None:
        raise StageError(
            "LLM-GenPlan passes the goal as a list of literals, but this goal is not a "
            "conjunction of literals",
            stage=GeneralizedPlanProgram.name,
            check=Outcome.PARSE_ERROR.value,
        )
    goal: list[Any] = []
    for lit in literals:
        if isinstance(lit, Not) and isinstance(lit.arg, Atom):
            goal.append(["not", [lit.arg.predicate, *lit.arg.args]])
        elif isinstance(lit, Atom):
            goal.append([lit.predicate, *lit.args])
    return {"objects": objects, "init": init, "goal": goal}


def _py(value: Any) -> str:
    """Python-literal text of JSON-ready inputs (lists of facts shown as tuples)."""
    if isinstance(value, list):
        if value and all(isinstance(v, str) for v in value):
            return "(" + ", ".join(repr(v) for v in value) + ("," if len(value) == 1 else "") + ")"
        return "(" + ", ".join(_py(v) for v in value) + ")"
    return repr(value)


def _input_example(inputs: dict[str, Any], n: int = 6) -> dict[str, str]:
    objects = dict(list(inputs["objects"].items())[:n])
    init = inputs["init"][:n]
    return {
        "objects": "{" + ", ".join(f"{k!r}: {v!r}" for k, v in objects.items()) + ", ...}",
        "init": "[" + ", ".join(_py(f) for f in init) + ", ...]",
        "goal": "[" + ", ".join(_py(g) for g in inputs["goal"]) + "]",
    }


def _conversation(
    domain: Domain,
    problem: Problem,
    templates: dict[str, str | Path | None],
    summary: str | None = None,
    strategy: str | None = None,
) -> list[Message]:
    from delta.pddl.writer import to_pddl

    msgs = render_prompt(
        templates.get("summary"),
        "genplan_summary",
        domain_pddl=to_pddl(domain),
        problem_pddl=to_pddl(problem),
    )
    if summary is None:
        return msgs
    msgs = [*msgs, Message("assistant", summary)]
    msgs += render_prompt(templates.get("strategy"), "genplan_strategy")
    if strategy is None:
        return msgs
    inputs = genplan_inputs(domain, problem)
    msgs = [*msgs, Message("assistant", strategy)]
    msgs += render_prompt(
        templates.get("program"),
        "genplan_program",
        function=FUNCTION,
        input_example=_input_example(inputs),
    )
    return msgs


@dataclass
class SummaryOutput:
    """Outputs of :class:`DomainSummary`."""

    domain_summary: str


class DomainSummary(Stage):
    """The LLM summarises the PDDL domain (first prompt of LLM-GenPlan)."""

    name = "genplan_summary"
    uses_llm = True

    def __init__(self, template: str | Path | None = None) -> None:
        self.template = template

    def run(
        self, ctx: StageContext, *, domain: Domain, reference_problem: Problem
    ) -> SummaryOutput:
        """One call; the answer is kept as it is."""
        text = ctx.complete(_conversation(domain, reference_problem, {"summary": self.template}))
        ctx.attempts.append(LLMAttempt(0, text))
        return SummaryOutput(text.strip())


@dataclass
class StrategyOutput:
    """Outputs of :class:`StrategyProposal`."""

    strategy: str


class StrategyProposal(Stage):
    """The LLM proposes a simple strategy for every problem of the domain (second prompt)."""

    name = "genplan_strategy"
    uses_llm = True

    def __init__(
        self, template: str | Path | None = None, summary_template: str | Path | None = None
    ) -> None:
        self.template = template
        self.summary_template = summary_template

    def run(
        self, ctx: StageContext, *, domain: Domain, reference_problem: Problem, domain_summary: str
    ) -> StrategyOutput:
        """One call continuing the summary conversation."""
        templates = {"summary": self.summary_template, "strategy": self.template}
        text = ctx.complete(_conversation(domain, reference_problem, templates, domain_summary))
        ctx.attempts.append(LLMAttempt(0, text))
        return StrategyOutput(text.strip())


@dataclass
class GenPlanOutput:
    """Outputs of :class:`GeneralizedPlanProgram` (also the ``partial`` of its failure).

    ``genplan_rounds`` has one record per program run: round, outcome,
    feedback and the sandbox's report.
    """

    plan: Plan
    validation: ValidationReport
    program: str = ""
    genplan_rounds: list[dict[str, Any]] = field(default_factory=list)


_CODE = re.compile(r"```(?:python|py)?[ \t]*\n(.*?)```", re.DOTALL | re.IGNORECASE)


def extract_program(text: str) -> str | None:
    """The Python code defining ``get_plan`` in an answer (last such code block), or ``None``."""
    blocks = [b for b in _CODE.findall(text) if f"def {FUNCTION}" in b]
    if blocks:
        return str(blocks[-1])
    if f"def {FUNCTION}" in text and "```" not in text:
        return text
    return None


def _to_plan(value: Any, serialisable: bool, type_name: str, shown: str) -> tuple[Plan | None, str]:
    """The plan a program returned, or why its value is not one."""
    if not serialisable:
        return None, (
            f"{shown[:300]}; {FUNCTION}() must return a list of action strings like "
            "['(goto robot kitchen hallway)', ...]"
        )
    if not isinstance(value, list):
        what = type_name or type(value).__name__
        return None, (
            f"{FUNCTION}() returned a {what}, not a list of action strings like "
            "['(goto robot kitchen hallway)', ...]"
        )
    steps: list[PlanStep] = []
    for i, item in enumerate(value):
        if not isinstance(item, str):
            return None, (
                f"element {i} of the returned list is {type(item).__name__} {item!r:.80}, not an "
                "action string like '(goto robot kitchen hallway)'"
            )
        text = item.strip()
        if not text.startswith("("):
            text = f"({text})"
        try:
            steps.extend(read_plan(text).steps)
        except PlanFormatError:
            return None, f"element {i} of the returned list, {item!r:.80}, is not an action string"
    return Plan(tuple(steps)), ""


class GeneralizedPlanProgram(Stage):
    """The LLM writes ``get_plan``; run it in the sandbox, validate, feed failures back.

    ``max_fix_rounds`` fix rounds after the first program (default 4);
    ``time_limit`` (wall-clock seconds), ``memory_mb`` and ``file_size_mb``
    (the size of the program's scratch folder) bound each run, in the
    isolation ``isolation`` (``auto``, ``bwrap`` or ``unshare``; see
    :func:`delta.sandbox.run_function`).  Where none works the stage raises
    :class:`~delta.errors.SandboxError`, unless ``allow_unisolated=True``.
    Templates: ``template`` (the program prompt), ``fix_template`` and the
    two earlier prompts (to rebuild the conversation).
    """

    name = "genplan_program"
    uses_llm = True

    def __init__(
        self,
        max_fix_rounds: int = 4,
        time_limit: float = 10.0,
        memory_mb: int = 1024,
        file_size_mb: int = 8,
        template: str | Path | None = None,
        fix_template: str | Path | None = None,
        summary_template: str | Path | None = None,
        strategy_template: str | Path | None = None,
        isolation: IsolationChoice = "auto",
        allow_unisolated: bool = False,
    ) -> None:
        self.max_fix_rounds = max_fix_rounds
        self.time_limit = time_limit
        self.memory_mb = memory_mb
        self.file_size_mb = file_size_mb
        self.template = template
        self.fix_template = fix_template
        self.summary_template = summary_template
        self.strategy_template = strategy_template
        self.isolation = isolation
        self.allow_unisolated = allow_unisolated

    def run(
        self,
        ctx: StageContext,
        *,
        domain: Domain,
        reference_problem: Problem,
        domain_summary: str,
        strategy: str,
    ) -> GenPlanOutput:
        """Write, run, validate and fix the program (see the class docstring)."""
        templates = {
            "summary": self.summary_template,
            "strategy": self.strategy_template,
            "program": self.template,
        }
        convo = _conversation(domain, reference_problem, templates, domain_summary, strategy)
        inputs = genplan_inputs(domain, reference_problem)
        out = GenPlanOutput(plan=Plan(()), validation=_not_run())
        last: CheckFailure | None = None
        for rnd in range(self.max_fix_rounds + 1):
            text = ctx.complete(convo, attempt=rnd)
            failure, record = self._judge(text, domain, reference_problem, inputs, out)
            record["round"] = rnd
            out.genplan_rounds.append(record)
            ctx.attempts.append(LLMAttempt(rnd, text, [failure] if failure else []))
            ctx.note(f"round {rnd}: {record['outcome']}")
            if failure is None:
                return out
            last = failure
            convo = [*convo, Message("assistant", text)]
            convo += render_prompt(
                self.fix_template,
                "genplan_fix",
                outcome=failure.check.value,
                feedback=failure.message,
                function=FUNCTION,
            )
        assert last is not None
        raise StageError(
            f"stage {self.name!r} failed check {last.check.value!r} after "
            f"{self.max_fix_rounds + 1} program(s): {last.message[:500]}",
            stage=self.name,
            check=last.check.value,
            attempts=list(ctx.attempts),
            partial=out,
        )

    def _judge(
        self,
        text: str,
        domain: Domain,
        problem: Problem,
        inputs: dict[str, Any],
        out: GenPlanOutput,
    ) -> tuple[CheckFailure | None, dict[str, Any]]:
        out.plan, out.validation = Plan(()), _not_run()
        code = extract_program(text)
        if code is None:
            msg = (
                f"your answer has no Python code defining {FUNCTION}(objects, init, goal); "
                "answer with the complete program in one ```python code block"
            )
            return CheckFailure(Outcome.PARSE_ERROR, msg), {"outcome": "parse_error"}
        out.program = code
        policy = Policy(
            time_limit=self.time_limit, memory_mb=self.memory_mb, scratch_mb=self.file_size_mb
        )
        res = run_function(
            code,
            FUNCTION,
            inputs,
            policy,
            isolation=self.isolation,
            allow_unisolated=self.allow_unisolated,
            tuples=True,
        )
        if res.status == "refused":
            raise SandboxError(f"LLM-GenPlan cannot run the generated program: {res.error}")
        report = {k: v for k, v in res.to_dict().items() if k != "value"}
        record: dict[str, Any] = {"sandbox": report, "seconds": res.wall_s}
        failure = self._outcome(res, domain, problem, out)
        record["outcome"] = failure.check.value if failure else Outcome.SUCCESS.value
        record["feedback"] = failure.message if failure else ""
        return failure, record

    def _outcome(
        self, res: SandboxResult, domain: Domain, problem: Problem, out: GenPlanOutput
    ) -> CheckFailure | None:
        if res.status == "error":
            return CheckFailure(
                Outcome.GENPLAN_EXCEPTION,
                f"running {FUNCTION}() raised an exception:\n{res.error.strip()}",
            )
        if res.status == "killed":
            return CheckFailure(
                Outcome.GENPLAN_EXCEPTION, f"running {FUNCTION}() crashed: {res.error.strip()}"
            )
        if res.status == "timeout":
            return CheckFailure(
                Outcome.GENPLAN_TIMEOUT,
                f"{res.error}; the program must finish within {self.time_limit:g} s "
                "(avoid exhaustive search and endless loops)",
            )
        if res.status == "memory":
            return CheckFailure(
                Outcome.GENPLAN_TIMEOUT,
                f"{res.error} (memory limit {self.memory_mb} MB, scratch folder "
                f"{self.file_size_mb} MB)",
            )
        plan, why = _to_plan(res.value, res.serialisable, res.value_type, res.error)
        if plan is None:
            return CheckFailure(Outcome.OUTPUT_NOT_PLAN, why)
        out.plan = plan
        out.validation = validate(domain, problem, plan)
        if not out.validation.valid:
            return CheckFailure(
                Outcome.INVALID_PLAN,
                f"the plan returned by {FUNCTION}() is not valid: {out.validation.message}",
            )
        return None


def _not_run() -> ValidationReport:
    from delta.planning.simulate import Reason

    return ValidationReport(
        valid=False, steps_applied=0, cost=0, reason=Reason.GOAL_NOT_REACHED, message="not run"
    )


def llm_genplan(
    llm: Any,
    *,
    max_fix_rounds: int = 4,
    time_limit: float | None = 10.0,
    memory_mb: int = 1024,
    file_size_mb: int = 8,
    prune_reference: bool = False,
    isolation: IsolationChoice = "auto",
    allow_unisolated: bool = False,
    **pipeline: Any,
) -> Pipeline:
    """The LLM-GenPlan baseline as a :class:`~delta.pipeline.Pipeline`.

    The run needs ``domain`` and the ground-truth ``problem`` (or ``task``);
    the program receives that problem.  ``time_limit`` (seconds, ``None``
    for 10), ``memory_mb`` and ``file_size_mb`` (scratch folder) bound each
    program run, which happens in the sandbox (``isolation``,
    ``allow_unisolated``: see :class:`GeneralizedPlanProgram`);
    ``max_fix_rounds`` is the number of debugging rounds.  Further keywords
    go to the pipeline.
    """
    return Pipeline(
        [
            BaselineInputs(prune=prune_reference),
            DomainSummary(),
            StrategyProposal(),
            GeneralizedPlanProgram(
                max_fix_rounds=max_fix_rounds,
                time_limit=10.0 if time_limit is None else time_limit,
                memory_mb=memory_mb,
                file_size_mb=file_size_mb,
                isolation=isolation,
                allow_unisolated=allow_unisolated,
            ),
            PlanValidation(),
        ],
        llm=backend_of(llm),
        **pipeline,
    )
