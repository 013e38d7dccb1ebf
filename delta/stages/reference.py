"""Offline stages that take a task's own problem and decomposition (no LLM).

A dataset task may come with its problem and its reference decomposition:
the DELTA authors' release has a PDDL problem per (scene, task) and the
task file's ``subgoal_pddl``; a built-in task compiles its problem and
instantiates its sub-goal templates.  These stages hand them to the
planning stage, so that a pipeline plans exactly what the dataset says
(:meth:`delta.pipeline.Pipeline.reference`):

* :class:`TaskProblem` (slot ``problem_generation``): ``task.problem()``;
* :class:`TaskDecomposition` (slot ``goal_decomposition``): ``task.subgoals``.
"""

from __future__ import annotations

from typing import Any

from delta.errors import InputError, StageError
from delta.outcomes import Outcome
from delta.pddl.model import Domain, Problem
from delta.stages.base import Stage, StageContext
from delta.stages.decomposition import DecompositionOutput
from delta.stages.problem import ProblemOutput

__all__ = ["TaskDecomposition", "TaskProblem"]


class TaskProblem(Stage[ProblemOutput]):
    """The task's own PDDL problem (the authors' where the release has it)."""

    name = "problem_generation"

    def run(self, ctx: StageContext, *, task: Any) -> ProblemOutput:
        """``task.problem()``; notes where it came from."""
        problem = getattr(task, "problem", None)
        if problem is None:
            raise StageError(
                "the task has no problem of its own (use a dataset task)",
                stage=self.name,
                check=Outcome.PARSE_ERROR.value,
            )
        found: Problem = problem()
        source = getattr(task, "problem_source", "compiled")
        if source == "release":
            where = getattr(getattr(task, "pair", None), "problem_file", None)
            ctx.note(f"the authors' problem {where}" if where else "the authors' problem")
        else:
            ctx.note(
                "compiled from the scene graph, pruned to the task's relevant items "
                f"({len(getattr(task, 'relevant_items', []))})"
            )
        ctx.note(f"{len(found.objects)} objects, {len(found.init)} init facts")
        return ProblemOutput(found)


class TaskDecomposition(Stage[DecompositionOutput]):
    """The task's reference sub-goals, checked against the problem's objects."""

    name = "goal_decomposition"

    def run(
        self, ctx: StageContext, *, task: Any, domain: Domain, problem: Problem
    ) -> DecompositionOutput:
        """``task.subgoals``, each sub-goal parsed against the domain and problem."""
        from delta.planning.simulate import goal_from_text
        from delta.subgoals import SubGoalSequence

        seq: SubGoalSequence | None = getattr(task, "subgoals", None)
        if seq is None or not len(seq):
            raise StageError(
                "the task has no reference sub-goals",
                stage=self.name,
                check=Outcome.PARSE_ERROR.value,
            )
        for i, sg in enumerate(seq):
            try:
                goal_from_text(sg.pddl, domain, problem)
            except InputError as e:
                raise StageError(
                    f"reference sub-goal {i + 1} ({sg.nl}) does not fit the problem: {e}",
                    stage=self.name,
                    check=Outcome.PARSE_ERROR.value,
                ) from None
        ctx.note(
            f"{len(seq)} reference sub-goals"
            + (" (each sub-problem keeps the earlier ones)" if seq.accumulate else "")
        )
        return DecompositionOutput(seq)
