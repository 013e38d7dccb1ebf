"""Stage 3: problem generation.

* :class:`ProblemGeneration`: the LLM writes the PDDL problem (objects,
  ``neighbor`` facts in both directions, positions, attributes, goal) from the
  pruned scene graph and the NL goal.  The answer is parsed against the
  domain, then checked against the scene graph: objects that do not exist,
  connections between rooms that are not neighbours, wrong positions and
  missing attributes such as ``item_accessible`` (the paper's most common
  failures) go back to the LLM for repair.
* :class:`CompileProblem`: offline; :func:`~delta.scene.compile_problem` with
  the task's attribute mapping and goal.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from delta.pddl.model import Domain, Problem
from delta.scene.mapping import AttributeMapping
from delta.scene.model import SceneGraph
from delta.stages.base import CheckFailure, Stage, StageContext
from delta.stages.checks import check_problem
from delta.stages.prompting import render_prompt

__all__ = ["CompileProblem", "ProblemGeneration", "ProblemOutput"]


@dataclass
class ProblemOutput:
    """Outputs of the problem stages."""

    problem: Problem


class ProblemGeneration(Stage[ProblemOutput]):
    """The LLM writes the PDDL problem; see the module docstring.

    ``checks`` selects the scene-grounding checks (all by default).
    ``template`` replaces the built-in prompt.
    """

    name = "problem_generation"
    uses_llm = True

    def __init__(self, scene_checks: bool = True, template: str | Path | None = None) -> None:
        self.scene_checks = scene_checks
        self.template = template

    def run(
        self,
        ctx: StageContext,
        *,
        pruned_scene: SceneGraph,
        domain: Domain,
        goal: str,
        mapping: AttributeMapping | None = None,
    ) -> ProblemOutput:
        """Ask, parse against the domain, check against the scene graph, repair."""
        from delta.pddl.extract import extract_pddl
        from delta.pddl.parser import parse_problem
        from delta.pddl.writer import to_pddl

        messages = render_prompt(
            self.template,
            "problem_generation",
            domain_pddl=to_pddl(domain),
            scene_text=pruned_scene.to_prompt_text(),
            goal=goal,
        )
        goal_names = set(re.findall(r"[a-z0-9_]+", goal.lower()))

        def parse(text: str) -> Problem:
            return parse_problem(
                extract_pddl(text, kind="problem"), domain, filename="<llm problem>"
            )

        def grounded(problem: Problem) -> list[CheckFailure]:
            if not self.scene_checks:
                return []
            return check_problem(problem, pruned_scene, domain, mapping=mapping, allowed=goal_names)

        return ProblemOutput(ctx.ask(messages, parse, checks=[grounded]))


class CompileProblem(Stage[ProblemOutput]):
    """Offline problem stage: compile the pruned scene with the task's mapping and goal."""

    name = "problem_generation"

    def run(
        self, ctx: StageContext, *, pruned_scene: SceneGraph, domain: Domain, task: Any
    ) -> ProblemOutput:
        """:func:`~delta.scene.compile_problem` on the pruned scene."""
        from delta.scene.compile import compile_problem

        problem = compile_problem(pruned_scene, domain, task.goal, task.mapping)
        ctx.note(f"{len(problem.objects)} objects, {len(problem.init)} init facts")
        return ProblemOutput(problem)
