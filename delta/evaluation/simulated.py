"""A simulated LLM that answers every stage from the ground truth, with seeded errors.

:class:`SimulatedLLM` is an :class:`~delta.llm.LLMBackend` bound to one
:class:`~delta.datasets.TaskInstance`.  It reads the ``stage`` label of each
call and answers as an ideal LLM would:

==========================  ==================================================
stage                       answer
==========================  ==================================================
``domain_generation``       the task's PDDL domain
``scene_graph_pruning``     the relevant items, a JSON list
``problem_generation``      the compiled problem (of the pruned scene, or of
                            the whole scene when the prompt shows the whole
                            scene, as LLM+P's does)
``goal_decomposition``      the reference sub-goals, ``[{"subgoal", "pddl"}]``
``llm_planning``,           the reference plan, one step a line
``iterative_replanning``
``genplan_*``               a summary, a strategy, then a Python ``get_plan``
                            that returns the reference plan
``semantic_search``         ``expand(room)`` for each room holding a relevant
                            item, then ``done``
==========================  ==================================================

With probability ``error_rate`` a call's answer carries one failure of a
kind applicable to the stage (chosen uniformly among ``kinds``), seeded by
``(seed, salt, stage, attempt)`` so runs are reproducible and two
configurations with the same seed see the same first answers.  A repair
request (a later attempt of the same stage) is again answered correctly with
probability ``1 - error_rate``.  ``service_error_rate`` makes calls raise
:class:`~delta.errors.LLMServiceError` instead.

Failure kinds (:data:`FAILURE_KINDS`): ``wrong_neighbor``,
``missing_attribute``, ``hallucinated_object``, ``syntax_error``,
``undefined_symbol``, ``wrong_order``, ``skipped_precondition``,
``program_exception``, ``program_timeout``, ``not_a_plan``.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
import threading
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from delta.errors import DeltaError, LLMError, LLMServiceError
from delta.llm.base import BaseBackend, Completion, Request

__all__ = ["FAILURE_KINDS", "STAGE_FAILURES", "SimulatedLLM", "reference_plan"]

#: Every failure kind the simulator can inject.
FAILURE_KINDS: tuple[str, ...] = (
    "wrong_neighbor",
    "missing_attribute",
    "hallucinated_object",
    "syntax_error",
    "undefined_symbol",
    "wrong_order",
    "skipped_precondition",
    "program_exception",
    "program_timeout",
    "not_a_plan",
)

#: The failure kinds that apply to each stage.
STAGE_FAILURES: dict[str, tuple[str, ...]] = {
    "domain_generation": ("syntax_error", "undefined_symbol"),
    "scene_graph_pruning": ("hallucinated_object",),
    "problem_generation": (
        "wrong_neighbor",
        "missing_attribute",
        "hallucinated_object",
        "syntax_error",
        "undefined_symbol",
    ),
    "goal_decomposition": ("wrong_order", "hallucinated_object", "syntax_error"),
    "llm_planning": ("skipped_precondition", "hallucinated_object", "syntax_error"),
    "iterative_replanning": ("skipped_precondition", "hallucinated_object", "syntax_error"),
    "genplan_program": (
        "program_exception",
        "program_timeout",
        "not_a_plan",
        "skipped_precondition",
        "syntax_error",
    ),
    "semantic_search": ("hallucinated_object", "syntax_error"),
}

_FAKE = "golden_statue"

_PLAN_CACHE: dict[tuple[str, float | None, int | None], tuple[str, ...]] = {}
_PLAN_LOCK = threading.Lock()


def reference_plan(
    instance: Any, *, time_limit: float | None = 60.0, planner: Any = None
) -> tuple[str, ...]:
    """A valid plan of ``instance`` (its reference sub-goal chain, solved and concatenated).

    ``planner`` (default: the native A* with LM-cut) solves each sub-problem
    within ``time_limit`` seconds (``None``: no clock limit, for a planner
    bounded by expansions).  Cached per instance, limit and planner bound
    within the process.
    """
    key = (str(instance.name), time_limit, getattr(planner, "node_limit", None))
    with _PLAN_LOCK:
        if key in _PLAN_CACHE:
            return _PLAN_CACHE[key]
    from delta.stages.base import StageContext
    from delta.stages.planning import AutoregressivePlanning

    out = AutoregressivePlanning(planner=planner, time_limit=time_limit).run(
        StageContext("reference_plan"),
        domain=instance.domain,
        problem=instance.problem(),
        subgoals=instance.subgoals,
    )
    steps = tuple(out.plan.to_strings())
    with _PLAN_LOCK:
        _PLAN_CACHE[key] = steps
    return steps


class SimulatedLLM(BaseBackend):
    """An offline LLM answering from the ground truth of ``instance``; see the module docstring.

    ``plan`` gives the plan to answer plan prompts with (default: the
    optimal plan when the caller knows it, else :func:`reference_plan`).
    ``kinds`` restricts the failure kinds injected; ``salt`` (for instance
    ``"laundry/ashgrove/3"``) separates the random draws of different trials.
    ``stages`` restricts the stages that err.  ``reference_planner`` and
    ``reference_time_limit`` bound :func:`reference_plan` when it is needed
    (an expansion-bounded planner and ``None`` make the answer independent of
    the machine's speed; when the reference chain has no plan within them
    the plan answer is empty).  ``full_scene`` forces the problem of the whole scene (``True``) or of the
    pruned one (``False``); by default it is read from the prompt.
    """

    def __init__(
        self,
        instance: Any = None,
        *,
        error_rate: float = 0.0,
        seed: int = 0,
        kinds: Sequence[str] | None = None,
        service_error_rate: float = 0.0,
        plan: Sequence[str] | None = None,
        salt: str = "",
        full_scene: bool | None = None,
        stages: Sequence[str] | None = None,
        reference_planner: Any = None,
        reference_time_limit: float | None = 60.0,
    ) -> None:
        super().__init__("simulated")
        if not 0.0 <= error_rate <= 1.0:
            raise ValueError(f"error_rate must be in [0, 1], not {error_rate}")
        unknown = [k for k in kinds or () if k not in FAILURE_KINDS]
        if unknown:
            raise ValueError(
                f"unknown failure kinds {unknown}; expected some of {', '.join(FAILURE_KINDS)}"
            )
        self.instance = instance
        self.error_rate = error_rate
        self.seed = seed
        self.kinds = tuple(kinds) if kinds is not None else None
        self.service_error_rate = service_error_rate
        self.plan = tuple(plan) if plan is not None else None
        self.salt = salt
        self.full_scene = full_scene
        self.stages = tuple(stages) if stages is not None else None
        self.reference_planner = reference_planner
        self.reference_time_limit = reference_time_limit
        self.injected: list[dict[str, Any]] = []
        """Every injected failure: ``{"stage", "attempt", "kind"}``."""
        self._counts: dict[tuple[str, int], int] = {}

    def bind(self, instance: Any, *, salt: str | None = None) -> SimulatedLLM:
        """A fresh simulator with the same settings for another task instance."""
        return SimulatedLLM(
            instance,
            error_rate=self.error_rate,
            seed=self.seed,
            kinds=self.kinds,
            service_error_rate=self.service_error_rate,
            salt=self.salt if salt is None else salt,
            full_scene=self.full_scene,
            stages=self.stages,
            reference_planner=self.reference_planner,
            reference_time_limit=self.reference_time_limit,
        )

    # -- randomness ---------------------------------------------------------

    def _rng(self, stage: str, attempt: int) -> random.Random:
        with self._lock:
            n = self._counts.get((stage, attempt), 0)
            self._counts[(stage, attempt)] = n + 1
        text = f"{self.seed}|{self.salt}|{stage}|{attempt}|{n}"
        return random.Random(int(hashlib.sha256(text.encode()).hexdigest()[:16], 16))

    def _failure(self, rng: random.Random, stage: str) -> str | None:
        applicable = STAGE_FAILURES.get(stage, ())
        if self.stages is not None and stage not in self.stages:
            applicable = ()
        if self.kinds is not None:
            applicable = tuple(k for k in applicable if k in self.kinds)
        draw = rng.random()
        if not applicable or draw >= self.error_rate:
            return None
        return rng.choice(applicable)

    # -- answering ----------------------------------------------------------

    def _complete(self, request: Request) -> Completion:
        stage = request.stage or ""
        rng = self._rng(stage, request.attempt)
        if self.service_error_rate and rng.random() < self.service_error_rate:
            raise LLMServiceError(
                f"simulated service failure (stage {stage!r}, attempt {request.attempt})"
            )
        if self.instance is None:
            raise LLMError("SimulatedLLM is not bound to a task instance (use bind(instance))")
        kind = self._failure(rng, stage)
        if kind is not None:
            with self._lock:
                self.injected.append({"stage": stage, "attempt": request.attempt, "kind": kind})
        text = self._answer(stage, request, kind, rng)
        prompt_chars = sum(len(m.content) for m in request.messages)
        return Completion(
            text,
            "simulated",
            prompt_tokens=max(1, prompt_chars // 4),
            completion_tokens=max(1, len(text) // 4),
            cost=0.0,
            finish_reason="stop",
        )

    def _answer(self, stage: str, request: Request, kind: str | None, rng: random.Random) -> str:
        if stage == "domain_generation":
            return self._domain(kind)
        if stage == "scene_graph_pruning":
            items = sorted(self.instance.relevant_items)
            if kind == "hallucinated_object":
                items.append(_FAKE)
            return "```json\n" + json.dumps(items) + "\n```"
        if stage == "problem_generation":
            return self._problem(request, kind, rng)
        if stage == "goal_decomposition":
            return self._subgoals(kind, rng)
        if stage in ("llm_planning", "iterative_replanning"):
            return "```\n" + "\n".join(self._plan(kind, rng)) + "\n```"
        if stage == "genplan_summary":
            return f"The domain {self.instance.domain.name} moves a robot between rooms."
        if stage == "genplan_strategy":
            return "Go to each item in turn and apply the actions the goal needs."
        if stage == "genplan_program":
            return self._program(kind, rng)
        if stage == "semantic_search":
            return self._search(request, kind)
        raise LLMError(f"SimulatedLLM has no answer for stage {stage!r}")

    def _domain(self, kind: str | None) -> str:
        from delta.pddl.writer import to_pddl

        text = to_pddl(self.instance.domain)
        if kind == "syntax_error":
            text = text.rstrip()[:-1].rstrip()
            text = text[: text.rfind(")")]
        elif kind == "undefined_symbol":
            new = re.sub(
                r":precondition \(and", ":precondition (and (robot_is_ready)", text, count=1
            )
            if new == text:  # no conjunction to extend: drop the first action instead
                start = text.find("(:action")
                end = text.find("(:action", start + 1)
                new = text[:start] + (text[end:] if end > 0 else ")\n")
            text = new
        return "```pddl\n" + text + "\n```"

    def _uses_full_scene(self, request: Request) -> bool:
        if self.full_scene is not None:
            return self.full_scene
        last = next((m.content for m in reversed(request.messages) if m.role == "user"), "")
        pruned = self.instance.pruned_scene().to_prompt_text()
        full = self.instance.scene.to_prompt_text()
        return full != pruned and full in last

    def _problem(self, request: Request, kind: str | None, rng: random.Random) -> str:
        from delta.pddl.model import Atom, ObjectDecl
        from delta.pddl.writer import to_pddl

        inst = self.instance
        problem = inst.problem(prune=not self._uses_full_scene(request))
        m = inst.mapping
        declared = {o.name for o in problem.objects}
        if kind == "wrong_neighbor" and m.neighbor:
            adj = inst.scene.adjacency()
            rooms = [r for r in inst.scene.room_names() if r in declared]
            pairs = [(a, b) for a in rooms for b in rooms if a != b and b not in adj.get(a, ())]
            if pairs:
                a, b = rng.choice(pairs)
                problem = replace(problem, init=(*problem.init, Atom(m.neighbor, (a, b))))
            else:
                kind = "missing_attribute"
        if kind == "missing_attribute":
            relevant = set(inst.relevant_items)
            facts = [a for a in problem.init if a.predicate == m.accessible]
            facts = [a for a in facts if a.args and a.args[0] in relevant] or facts
            if facts:
                drop = rng.choice(facts)
                problem = replace(problem, init=tuple(a for a in problem.init if a != drop))
        elif kind == "hallucinated_object":
            problem = replace(
                problem, objects=(*problem.objects, ObjectDecl(_FAKE, (m.item_type or "item",)))
            )
        elif kind == "undefined_symbol":
            item = next((o.name for o in problem.objects if o.name in inst.relevant_items), None)
            problem = replace(
                problem, init=(*problem.init, Atom("item_is_shiny", (item,) if item else ()))
            )
        text = to_pddl(problem)
        if kind == "syntax_error":
            text = text.replace("(:init", "(:init (", 1)
        return "```pddl\n" + text + "\n```"

    def _subgoals(self, kind: str | None, rng: random.Random) -> str:
        entries = [
            {"subgoal": sg.nl, "pddl": f"(:goal {sg.pddl})"} for sg in self.instance.subgoals
        ]
        if kind == "wrong_order" and len(entries) > 1:
            entries.reverse()
        elif kind == "hallucinated_object":
            names = set(self.instance.scene.item_names())
            i = rng.randrange(len(entries))
            pddl = entries[i]["pddl"]
            words = [w for w in re.findall(r"[a-z0-9_\-]+", pddl) if w in names]
            if words:
                entries[i]["pddl"] = re.sub(rf"\b{re.escape(words[0])}\b", _FAKE, pddl, count=1)
        text = json.dumps(entries, indent=2)
        if kind == "syntax_error":
            text = text.rstrip().rstrip("]").rstrip().rstrip("}")
        return "```json\n" + text + "\n```"

    def _plan_steps(self) -> list[str]:
        if self.plan is not None:
            return list(self.plan)
        try:
            return list(
                reference_plan(
                    self.instance,
                    time_limit=self.reference_time_limit,
                    planner=self.reference_planner,
                )
            )
        except DeltaError:  # no reference plan within the limits: an empty answer
            return []

    def _plan(self, kind: str | None, rng: random.Random) -> list[str]:
        steps = self._plan_steps()
        if not steps:
            return steps
        if kind == "skipped_precondition":
            del steps[rng.randrange(max(1, (len(steps) + 1) // 2))]
        elif kind == "hallucinated_object":
            i = rng.randrange(len(steps))
            parts = steps[i].strip("()").split()
            if len(parts) > 1:
                parts[-1] = _FAKE
            steps[i] = "(" + " ".join(parts) + ")"
        elif kind == "syntax_error":
            i = rng.randrange(len(steps))
            steps[i] = steps[i].replace(" ", " (", 1)
        return steps

    def _program(self, kind: str | None, rng: random.Random) -> str:
        if kind == "syntax_error":
            return "I would plan by visiting every room and acting on each item."
        if kind == "program_exception":
            body = "    plan = PLAN\n    return plan[len(plan) + len(objects)]\n"
        elif kind == "program_timeout":
            body = "    while True:\n        pass\n"
        elif kind == "not_a_plan":
            body = "    return ' then '.join(PLAN)\n"
        else:
            body = "    return list(PLAN)\n"
        plan = self._plan("skipped_precondition" if kind == "skipped_precondition" else None, rng)
        code = f"PLAN = {json.dumps(plan)}\n\n\ndef get_plan(objects, init, goal):\n{body}"
        return "```python\n" + code + "```"

    def _search(self, request: Request, kind: str | None) -> str:
        from delta.baselines.sayplan import parse_command

        if kind == "hallucinated_object":
            return f"expand({_FAKE}_room)"
        if kind == "syntax_error":
            return "Let me think about which rooms could matter."
        inst = self.instance
        rooms = set(inst.scene.room_names())
        done = set()
        for msg in request.messages:
            if msg.role == "assistant":
                cmd = parse_command(msg.content)
                if cmd is not None and cmd[0] == "expand" and cmd[1] in rooms:
                    done.add(cmd[1])
        needed: list[str] = []
        relevant = set(inst.relevant_items)
        for item, loc in inst.scene.iter_items():
            if item.name in relevant and loc.room not in needed:
                needed.append(loc.room)
        for room in needed:
            if room not in done:
                return f"expand({room})"
        return "done"
