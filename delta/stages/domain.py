"""Stage 1: domain generation.

* :class:`DomainGeneration`: the LLM writes a PDDL domain from NL action
  knowledge (one-shot prompt: role, the built-in Laundry example,
  instruction).  The answer is pulled out of any surrounding prose or code
  fence, parsed and checked; every action the knowledge names must be in the
  domain.
* :class:`BuiltinDomain`: offline; the task's own domain.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from delta.outcomes import Outcome
from delta.pddl.model import Domain
from delta.stages.base import CheckFailure, Stage, StageContext
from delta.stages.prompting import render_prompt

__all__ = ["BuiltinDomain", "DomainGeneration", "DomainOutput", "action_names_in"]


@dataclass
class DomainOutput:
    """Outputs of the domain stages."""

    domain: Domain


_ACTION_HEAD = re.compile(r"(?m)^\s*[-*]?\s*([A-Za-z][A-Za-z0-9_\-]*)\s*\(")


def action_names_in(knowledge: str) -> list[str]:
    """Action names declared in NL knowledge as ``name(<args>): ...`` lines."""
    return [m.group(1).lower() for m in _ACTION_HEAD.finditer(knowledge)]


class DomainGeneration(Stage[DomainOutput]):
    """The LLM writes the PDDL domain from NL domain knowledge.

    ``template`` replaces the built-in prompt (a path or template text).
    ``require_actions`` checks that every action named in the knowledge as
    ``name(...)`` is declared in the answer.
    """

    name = "domain_generation"
    uses_llm = True

    def __init__(self, template: str | Path | None = None, require_actions: bool = True) -> None:
        self.template = template
        self.require_actions = require_actions

    def run(self, ctx: StageContext, *, domain_knowledge: str) -> DomainOutput:
        """Ask, parse, check, repair."""
        from delta.pddl.extract import extract_pddl
        from delta.pddl.parser import parse_domain

        messages = render_prompt(
            self.template, "domain_generation", domain_knowledge=domain_knowledge
        )

        def parse(text: str) -> Domain:
            return parse_domain(extract_pddl(text, kind="domain"), filename="<llm domain>")

        def actions(domain: Domain) -> list[CheckFailure]:
            if not self.require_actions:
                return []
            wanted = action_names_in(domain_knowledge)
            have = {a.name for a in domain.actions}
            missing = [a for a in dict.fromkeys(wanted) if a not in have]
            if not missing:
                return []
            return [
                CheckFailure(
                    Outcome.UNDEFINED_SYMBOL,
                    "the domain knowledge describes actions the domain does not declare: "
                    + ", ".join(missing),
                )
            ]

        return DomainOutput(ctx.ask(messages, parse, checks=[actions]))


class BuiltinDomain(Stage[DomainOutput]):
    """Offline domain stage: the domain of the task (or the one given to the run)."""

    name = "domain_generation"

    def run(
        self, ctx: StageContext, *, task: Any = None, domain: Domain | None = None
    ) -> DomainOutput:
        """Return ``domain`` if given, else ``task.domain``."""
        if domain is not None:
            return DomainOutput(domain)
        if task is None or getattr(task, "domain", None) is None:
            from delta.errors import StageError

            raise StageError(
                "the offline pipeline needs a task (delta.datasets.load(...)) or a domain",
                stage=self.name,
                check=Outcome.PARSE_ERROR.value,
            )
        found: Domain = task.domain
        return DomainOutput(found)
