"""The :class:`Plan` model and IPC plan files.

A plan is a sequence of ground action applications, written one per line as
``(action arg ...)``; IPC plan files may contain ``;`` comments, and Fast
Downward's ``sas_plan`` ends with ``; cost = N (unit cost)``.  Some planners
prefix steps with a time stamp (``0: (pick r b)``) or suffix a duration
(``[1]``); both are accepted and dropped.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from delta.errors import Diagnostic, PlanFormatError

__all__ = ["Plan", "PlanStep", "read_plan"]


@dataclass(frozen=True, slots=True)
class PlanStep:
    """One step of a plan: a lower-case action name and its object arguments."""

    action: str
    args: tuple[str, ...] = ()

    def __str__(self) -> str:
        if not self.args:
            return f"({self.action})"
        return f"({self.action} {' '.join(self.args)})"

    @classmethod
    def parse(cls, text: str) -> PlanStep:
        """Parse one step, ``"(pick robot mop kitchen)"``; raises PlanFormatError otherwise."""
        steps = read_plan(text).steps
        if len(steps) != 1:
            raise PlanFormatError(
                diagnostics=[Diagnostic("expected exactly one plan step", text=text, line=1)]
            )
        return steps[0]


@dataclass(frozen=True, slots=True)
class Plan:
    """A sequential plan.

    ``cost`` is the plan's cost when known (from the planner, or a
    ``; cost = N`` line); ``None`` otherwise.  ``len(plan)`` is the number of
    steps.
    """

    steps: tuple[PlanStep, ...] = ()
    cost: int | float | None = None

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[PlanStep]:
        return iter(self.steps)

    def __getitem__(self, index: int) -> PlanStep:
        return self.steps[index]

    @classmethod
    def from_strings(cls, steps: Iterable[str], cost: int | float | None = None) -> Plan:
        """Build a plan from ``"(action arg ...)"`` strings."""
        return cls(read_plan("\n".join(steps)).steps, cost)

    def to_strings(self) -> list[str]:
        """The steps as ``"(action arg ...)"`` strings."""
        return [str(s) for s in self.steps]

    def to_text(self, *, unit_cost: bool | None = None) -> str:
        """IPC plan text: one step a line, then ``; cost = N``.

        With ``unit_cost`` given, the last line says which, as IPC plan files
        (and Fast Downward's) do: ``; cost = N (unit cost)`` or
        ``; cost = N (general cost)``.
        """
        lines = self.to_strings()
        cost = self.cost if self.cost is not None else len(self.steps)
        if isinstance(cost, float) and cost.is_integer():
            cost = int(cost)
        kind = "" if unit_cost is None else (" (unit cost)" if unit_cost else " (general cost)")
        lines.append(f"; cost = {cost}{kind}")
        return "\n".join(lines) + "\n"

    def __add__(self, other: Plan) -> Plan:
        cost = None if self.cost is None or other.cost is None else self.cost + other.cost
        return Plan(self.steps + other.steps, cost)

    @classmethod
    def concatenate(cls, plans: Sequence[Plan]) -> Plan:
        """The plans one after the other (cost is the sum where all are known)."""
        out = cls((), 0)
        for p in plans:
            out = out + p
        return out


_STEP = re.compile(
    r"^\s*(?:\d+(?:\.\d+)?\s*:\s*)?\(\s*([^()\s]+)((?:\s+[^()\s]+)*)\s*\)\s*(?:\[[^\]]*\])?\s*$"
)
_COST = re.compile(r"^\s*;+\s*cost\s*=\s*([0-9]+(?:\.[0-9]+)?)", re.IGNORECASE)


def read_plan(source: str | os.PathLike[str], *, filename: str | None = None) -> Plan:
    """Read an IPC plan from text or a file.

    A ``str`` is read as a file path when it names an existing file and has no
    parenthesis in it; otherwise it is plan text.  Raises
    :class:`~delta.errors.PlanFormatError` naming the line and column of the
    first line that is not a step, a comment or blank.
    """
    text: str
    if isinstance(source, os.PathLike) or ("(" not in source and Path(source).is_file()):
        path = Path(source)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise PlanFormatError(
                diagnostics=[Diagnostic(f"cannot read plan file: {e}", file=str(path))]
            ) from None
        filename = filename or str(path)
    else:
        text = source
    steps: list[PlanStep] = []
    cost: int | float | None = None
    problems: list[Diagnostic] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        m_cost = _COST.match(raw)
        if m_cost:
            whole, _, frac = m_cost.group(1).partition(".")
            # An integer stays exact, whatever its size.
            cost = float(m_cost.group(1)) if frac.strip("0") else int(whole)
            continue
        line = raw.split(";", 1)[0]
        if not line.strip():
            continue
        m = _STEP.match(line)
        if not m:
            col = len(line) - len(line.lstrip()) + 1
            problems.append(
                Diagnostic(
                    "not a plan step",
                    file=filename,
                    line=lineno,
                    column=col,
                    text=raw,
                    expected="one step per line, like (pick robot mop kitchen)",
                )
            )
            continue
        steps.append(PlanStep(m.group(1).lower(), tuple(a.lower() for a in m.group(2).split())))
    if problems:
        raise PlanFormatError(diagnostics=problems)
    return Plan(tuple(steps), cost)
