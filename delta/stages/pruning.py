"""Stage 2: scene-graph pruning.

* :class:`SceneGraphPruning`: the LLM lists the goal-relevant items; names
  that are not in the scene graph are reported back for repair, never
  silently dropped.  A scene too large for the prompt budget is pruned
  rooms first, then the items of the chosen rooms.
* :class:`RelevancePruning`: offline; keeps the items that can matter for the
  goal by backward relevance over the domain's action schemas (see
  :mod:`delta.stages.relevance`), and the rooms that connect them.

Both report the prompt size before and after pruning in the trace (pruning
exists to cut it).
"""

from __future__ import annotations

import difflib
import json
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from delta.errors import Diagnostic, PipelineError, PlanFormatError, StageError
from delta.llm.base import Message
from delta.outcomes import Outcome
from delta.pddl.model import Domain
from delta.scene.mapping import AttributeMapping
from delta.scene.model import Room, SceneGraph
from delta.stages.base import CheckFailure, Stage, StageContext
from delta.stages.prompting import render_prompt

__all__ = ["PruningOutput", "RelevancePruning", "SceneGraphPruning", "parse_item_list"]


@dataclass
class PruningOutput:
    """Outputs of the pruning stages."""

    pruned_scene: SceneGraph
    kept_items: list[str]


_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.DOTALL | re.IGNORECASE)


def parse_item_list(text: str) -> list[str]:
    """Item names from an LLM answer: a JSON list (or ``{"items": [...]}``), else one per line.

    The names keep the answer's spelling; the pruning checks match them to the
    scene's names without regard to case.
    """
    bodies = [m.group(1) for m in _FENCE.finditer(text)] or [text]
    for body in bodies:
        start = body.find("[")
        end = body.rfind("]")
        if start >= 0 and end > start:
            try:
                data: Any = json.loads(body[start : end + 1])
            except json.JSONDecodeError:
                data = None
            if isinstance(data, list) and all(isinstance(x, str) for x in data):
                return [x.strip() for x in data if x.strip()]
        try:
            obj = json.loads(body)
        except json.JSONDecodeError:
            obj = None
        if isinstance(obj, dict) and isinstance(obj.get("items"), list):
            return [str(x).strip() for x in obj["items"] if str(x).strip()]
    names = [
        re.sub(r"^[\s\-*\d.)]+", "", line).strip().strip("`'\",") for line in bodies[0].splitlines()
    ]
    names = [n for n in names if n and re.fullmatch(r"[A-Za-z0-9_\-]+", n)]
    if not names:
        raise PlanFormatError(
            diagnostics=[
                Diagnostic(
                    "no item names found in the answer",
                    expected='a JSON list of item names, e.g. ["mop", "sink_1"]',
                )
            ]
        )
    return names


def _tokens(scene: SceneGraph) -> int:
    from delta.scene.prune import count_tokens

    return count_tokens(scene.to_prompt_text())


def _pruned(
    ctx: StageContext, scene: SceneGraph, keep: list[str], *, rooms: list[str] | None = None
) -> PruningOutput:
    pruned = scene.prune(keep, rooms=rooms)
    before, after = _tokens(scene), _tokens(pruned)
    kept_rooms = "" if rooms is None else f" in {len(rooms)} of {len(scene.rooms)} rooms"
    ctx.note(
        f"kept {len(pruned.item_names())} of {len(scene.item_names())} items{kept_rooms}; "
        f"prompt tokens {before} -> {after}"
    )
    return PruningOutput(pruned, sorted(keep))


class SceneGraphPruning(Stage[PruningOutput]):
    """The LLM keeps the goal-relevant items of the scene graph.

    ``keep_goal_items`` adds items that the goal names literally but the LLM
    left out (noted in the trace).  ``template`` replaces the built-in
    prompt, ``rooms_template`` the prompt of the rooms step below.

    ``prompt_budget`` (tokens; default: the model's context size when litellm
    knows it, else no limit) bounds every prompt of the stage.  A scene whose
    prompt would exceed it is pruned hierarchically, as SayPlan does: first
    the LLM chooses rooms on the collapsed graph (rooms, their neighbours and
    item counts; in parts that fit the budget), then the relevant items among
    those of the chosen rooms (again in parts that fit).  The pruned scene
    then keeps the chosen rooms and those connecting them to the agent and
    to the kept items (:func:`~delta.scene.prune.connecting_rooms`), so the
    later prompts stay small too.  Every call's prompt size is in the trace
    and the transcript.
    """

    name = "scene_graph_pruning"
    uses_llm = True

    def __init__(
        self,
        keep_goal_items: bool = True,
        template: str | Path | None = None,
        prompt_budget: int | None = None,
        rooms_template: str | Path | None = None,
    ) -> None:
        self.keep_goal_items = keep_goal_items
        self.template = template
        self.prompt_budget = prompt_budget
        self.rooms_template = rooms_template

    def run(
        self,
        ctx: StageContext,
        *,
        scene: SceneGraph,
        goal: str,
        domain_knowledge: str = "",
        mapping: AttributeMapping | None = None,
    ) -> PruningOutput:
        """Ask for the relevant items, check they exist, prune."""
        if self.prompt_budget is not None and self.prompt_budget < 1:
            raise PipelineError(
                f"stage {self.name!r}: prompt_budget must be a positive number of tokens, "
                f"not {self.prompt_budget}"
            )
        known = scene.item_names()
        messages = self._items_prompt(scene, goal, domain_knowledge)
        size = _message_tokens(messages)
        budget = self.prompt_budget
        if budget is None and size > _SMALLEST_CONTEXT:
            budget = _context_size(ctx)
        rooms: list[str] | None = None
        if budget is None or size <= budget:
            ctx.note(f"prompt of {size} tokens" + (f" (budget {budget})" if budget else ""))
            items = _Names(known, "scene graph")
            keep = items.resolve(ctx.ask(messages, parse_item_list, checks=[items.check]))
        else:
            ctx.note(
                f"the scene's prompt has {size} tokens, over the budget of {budget}: "
                "choosing rooms first, then their items"
            )
            chosen = self._choose_rooms(ctx, scene, goal, domain_knowledge, budget)
            named = [r for r in _named_rooms(scene, goal, mapping) if r not in chosen]
            if named:
                ctx.note(
                    "added rooms the goal or the mapping names but the answer left out: "
                    + ", ".join(named)
                )
                chosen = [*chosen, *named]
            keep = self._choose_items(ctx, scene, chosen, goal, domain_knowledge, budget)
            terminals = set(chosen) | {scene.locate(n).room for n in keep}
            if scene.agent is not None:
                terminals.add(scene.agent.position)
                terminals.update(scene.locate(h).room for h in scene.agent.holding)
            rooms = _connected(scene, terminals)
        if self.keep_goal_items:
            words = set(re.findall(r"[a-z0-9_]+", goal.lower()))
            extra = [n for n in known if n.lower() in words and n not in keep]
            if extra:
                ctx.note("added items the goal names but the answer left out: " + ", ".join(extra))
                keep = [*keep, *extra]
                if rooms is not None:
                    rooms = _connected(scene, {*rooms, *(scene.locate(n).room for n in extra)})
        return _pruned(ctx, scene, list(dict.fromkeys(keep)), rooms=rooms)

    # -- prompts --------------------------------------------------------------

    def _items_prompt(self, scene: SceneGraph, goal: str, domain_knowledge: str) -> list[Message]:
        return render_prompt(
            self.template,
            "scene_graph_pruning",
            scene_text=scene.to_prompt_text(),
            goal=goal,
            domain_knowledge=domain_knowledge,
        )

    def _rooms_prompt(
        self,
        part: SceneGraph,
        goal: str,
        domain_knowledge: str,
        index: int,
        parts: int,
    ) -> list[Message]:
        return render_prompt(
            self.rooms_template,
            "scene_graph_pruning_rooms",
            graph_text=part.collapse().to_prompt_text(),
            rooms=part.room_names(),
            goal=goal,
            domain_knowledge=domain_knowledge,
            part=index,
            parts=parts,
        )

    # -- the two steps ----------------------------------------------------------

    def _choose_rooms(
        self, ctx: StageContext, scene: SceneGraph, goal: str, domain_knowledge: str, budget: int
    ) -> list[str]:
        """Step 1: the rooms that may hold what the goal needs (collapsed graph, in parts)."""

        def render(rooms: list[Room], index: int, parts: int) -> list[Message]:
            return self._rooms_prompt(_part(scene, rooms), goal, domain_knowledge, index, parts)

        chosen: list[str] = []
        groups = _split(scene.rooms, render, budget, what="rooms")

        def something_chosen(names: list[str]) -> list[CheckFailure]:
            if names or chosen:
                return []
            where = "here" if len(groups) == 1 else f"in any of the {len(groups)} parts"
            return [
                CheckFailure(
                    Outcome.PARSE_ERROR,
                    f"no room was chosen {where}: list the rooms shown that may hold what "
                    "the goal needs, or lead to it",
                )
            ]

        for k, (group, messages) in enumerate(groups, start=1):
            # a part shows its rooms and their neighbours (which may be in other parts)
            shown = [r.name for r in group] + [n for r in group for n in r.neighbors]
            rooms = _Names(shown, "rooms shown")
            ctx.note(
                f"rooms part {k}/{len(groups)}: {len(group)} rooms, "
                f"prompt of {_message_tokens(messages)} tokens"
            )
            checks = [rooms.check]
            if k == len(groups):
                checks.append(something_chosen)
            answer = rooms.resolve(ctx.ask(messages, parse_item_list, checks=checks))
            chosen.extend(n for n in answer if n not in chosen)
        ctx.note(f"chose {len(chosen)} of {len(scene.rooms)} rooms: " + ", ".join(chosen[:20]))
        return chosen

    def _choose_items(
        self,
        ctx: StageContext,
        scene: SceneGraph,
        chosen: list[str],
        goal: str,
        domain_knowledge: str,
        budget: int,
    ) -> list[str]:
        """Step 2: the relevant items of the chosen rooms (in parts that fit the budget)."""
        wanted = set(chosen)
        rooms = [r for r in scene.rooms if r.name in wanted]

        def render(group: list[Room], index: int, parts: int) -> list[Message]:
            return self._items_prompt(_part(scene, group), goal, domain_knowledge)

        keep: list[str] = []
        groups = _split(rooms, render, budget, what="items") if rooms else []
        for k, (group, messages) in enumerate(groups, start=1):
            shown = [it.name for r in group for it, _ in r.walk()]
            ctx.note(
                f"items part {k}/{len(groups)}: {len(shown)} items in {len(group)} rooms, "
                f"prompt of {_message_tokens(messages)} tokens"
            )
            items = _Names(shown, "rooms shown")
            answer = items.resolve(ctx.ask(messages, parse_item_list, checks=[items.check]))
            keep.extend(n for n in answer if n not in keep)
        return keep


class _Names:
    """The names an answer may use, matched without regard to case.

    :meth:`check` reports the names that match none of them (with close-match
    hints) or, ignoring case, more than one; :meth:`resolve` gives the
    others back in the scene's own spelling.
    """

    def __init__(self, known: Iterable[str], where: str) -> None:
        self.known = list(dict.fromkeys(known))
        self.where = where
        self.exact = set(self.known)
        self.by_lower: dict[str, list[str]] = {}
        for n in self.known:
            self.by_lower.setdefault(n.lower(), []).append(n)

    def spellings(self, name: str) -> list[str]:
        """The known names ``name`` stands for (one, unless it is unknown or ambiguous)."""
        if name in self.exact:
            return [name]
        return self.by_lower.get(name.lower(), [])

    def check(self, names: list[str]) -> list[CheckFailure]:
        """A failure for the unknown names and one for the ambiguous ones."""
        unknown: list[str] = []
        ambiguous: list[str] = []
        for n in names:
            found = self.spellings(n)
            if not found:
                close = difflib.get_close_matches(n.lower(), list(self.by_lower), n=1)
                hint = self.by_lower[close[0]][0] if close else None
                unknown.append(f"{n} (did you mean {hint}?)" if hint else n)
            elif len(found) > 1:
                ambiguous.append(f"{n} ({' or '.join(found)})")
        what = "items" if self.where == "scene graph" else "names"
        failures = []
        if unknown:
            failures.append(
                CheckFailure(
                    Outcome.HALLUCINATED_OBJECT,
                    f"these {what} are not in the {self.where}: " + ", ".join(unknown),
                )
            )
        if ambiguous:
            failures.append(
                CheckFailure(
                    Outcome.HALLUCINATED_OBJECT,
                    f"these {what} match more than one name in the {self.where} when case is "
                    "ignored; answer with the exact spelling: " + ", ".join(ambiguous),
                )
            )
        return failures

    def resolve(self, names: list[str]) -> list[str]:
        """``names`` (checked) in the scene's spelling, each once."""
        out: dict[str, None] = {}
        for n in names:
            found = self.spellings(n)
            if len(found) == 1:
                out.setdefault(found[0], None)
        return list(out)


def _named_rooms(scene: SceneGraph, goal: str, mapping: AttributeMapping | None) -> list[str]:
    """The rooms the goal names (``living_room`` or "living room") and those the mapping's
    extra objects and facts name, in the scene's order and spelling."""
    text = " ".join(re.findall(r"[a-z0-9]+", goal.lower().replace("_", " ")))
    named: set[str] = set()
    if mapping is not None:
        for atom in [*mapping.extra_init, *mapping.extra_objects]:
            named.update(w.lower() for w in re.findall(r"[^\s()]+", atom))
    out = []
    for room in scene.rooms:
        low = room.name.lower()
        phrase = " ".join(re.findall(r"[a-z0-9]+", low.replace("_", " ")))
        if low in named or (
            phrase and re.search(rf"(?<![a-z0-9]){re.escape(phrase)}(?![a-z0-9])", text)
        ):
            out.append(room.name)
    return out


def _message_tokens(messages: list[Message]) -> int:
    """Tokens of a prompt's messages (their contents, with litellm's default tokenizer)."""
    from delta.scene.prune import count_tokens

    return sum(count_tokens(m.content) for m in messages)


#: Prompts up to this many tokens fit any model: no need to look its context size up.
_SMALLEST_CONTEXT = 4096


def _context_size(ctx: StageContext) -> int | None:
    """The input context size of the stage's model, when litellm knows the model."""
    model = getattr(ctx.llm, "model", None)
    if not isinstance(model, str) or not model or model.startswith("scripted"):
        return None
    from delta.scene.prune import _load_litellm  # offline: the bundled cost map

    litellm = _load_litellm()
    if litellm is None:
        return None
    try:
        info = litellm.get_model_info(model)
    except Exception:  # an unknown model: no default budget
        return None
    size = info.get("max_input_tokens") or info.get("max_tokens")
    return int(size) if isinstance(size, int) and size > 0 else None


def _part(scene: SceneGraph, rooms: list[Room]) -> SceneGraph:
    """A view of ``scene`` with only ``rooms`` (for a prompt; not validated)."""
    names = {r.name for r in rooms}
    agent = scene.agent if scene.agent is not None and scene.agent.position in names else None
    return scene.model_copy(
        update={
            "rooms": rooms,
            "agent": agent,
            "humans": [h for h in scene.humans if h.position in names],
            "warnings": [],
        }
    )


def _split(
    rooms: list[Room],
    render: Callable[[list[Room], int, int], list[Message]],
    budget: int,
    *,
    what: str,
) -> list[tuple[list[Room], list[Message]]]:
    """``rooms`` cut into consecutive groups whose prompts fit ``budget`` (with the prompts).

    Starts from as many equal groups as the whole prompt's size asks for and
    halves any group whose prompt is still too large.  A budget that the
    fixed part of the prompt (instructions, goal, domain knowledge) or a
    single room's prompt does not fit is a configuration error
    (:class:`~delta.errors.PipelineError`: raise the budget).
    """
    whole = _message_tokens(render(rooms, 1, 1))
    empty = _message_tokens(render([], 1, 1))
    if empty >= budget:
        raise PipelineError(
            f"stage 'scene_graph_pruning': the fixed part of the prompt (instructions, goal "
            f"and domain knowledge) alone has {empty} tokens, which leaves nothing of the "
            f"prompt budget of {budget} tokens for the scene in the {what} step; raise the budget "
            f"above {empty}"
        )
    room_for_scene = max(1, budget - empty)
    parts = max(1, -(-(whole - empty) // room_for_scene))
    size = max(1, -(-len(rooms) // parts))
    todo = [rooms[i : i + size] for i in range(0, len(rooms), size)]
    done: list[list[Room]] = []
    while todo:
        group = todo.pop(0)
        if _message_tokens(render(group, 1, 1)) <= budget:
            done.append(group)
        elif len(group) == 1:
            need = _message_tokens(render(group, 1, 1))
            raise PipelineError(
                f"stage 'scene_graph_pruning': the {what} step's prompt showing room "
                f"{group[0].name!r} alone has {need} tokens ({empty} of them the fixed part: "
                f"instructions, goal and domain knowledge), over the prompt budget of {budget} "
                f"tokens; raise the budget to at least {need}"
            )
        else:
            half = len(group) // 2
            todo[:0] = [group[:half], group[half:]]
    return [(g, render(g, k, len(done))) for k, g in enumerate(done, start=1)]


def _connected(scene: SceneGraph, terminals: set[str]) -> list[str]:
    from delta.scene.prune import connecting_rooms

    return connecting_rooms(scene, terminals)


class RelevancePruning(Stage[PruningOutput]):
    """Offline pruning: keep the items that can matter for the task's goal.

    Compiles the full scene with the task's mapping and keeps the items that
    backward relevance over the domain's action schemas finds (plus items
    the agent holds; see :func:`~delta.stages.relevance.relevant_objects`,
    which grounds nothing: its work grows with what is relevant, not with
    the building).  With ``rooms`` (the default) only the rooms that connect
    what the task needs stay (:func:`~delta.scene.prune.connecting_rooms`):
    the rooms of the kept items, the agent's room, rooms the goal or the
    relevant actions name, and the rooms on simple paths between them.
    """

    name = "scene_graph_pruning"

    def __init__(self, rooms: bool = True) -> None:
        self.rooms = rooms

    def run(
        self, ctx: StageContext, *, scene: SceneGraph, domain: Domain, task: Any
    ) -> PruningOutput:
        """Relevance analysis, then prune."""
        from delta.errors import DeltaError
        from delta.scene.compile import compile_problem
        from delta.scene.prune import connecting_rooms
        from delta.stages.relevance import relevant_objects

        problem = compile_problem(scene, domain, task.goal, task.mapping)
        names = scene.item_names()
        try:
            rel = relevant_objects(domain, problem, names)
        except DeltaError as e:  # a library call on the task; surface it as the stage's failure
            raise StageError(
                f"cannot analyse the scene's relevance for the goal: {e}",
                stage=self.name,
                check=Outcome.UNSOLVABLE.value,
            ) from e
        found = set(rel.objects)
        keep = [n for n in names if n.lower() in found]
        if scene.agent is not None:
            keep += [h for h in scene.agent.holding if h not in keep]
        rooms: list[str] | None = None
        if self.rooms:
            by_lower = {r.name.lower(): r.name for r in scene.rooms}
            terminals = {scene.locate(n).room for n in keep}
            terminals.update(by_lower[a] for a in rel.anchors if a in by_lower)
            if scene.agent is not None:
                terminals.add(scene.agent.position)
            rooms = connecting_rooms(scene, terminals)
        how = "on the action schemas" if rel.lifted else "on the ground task"
        ctx.note(
            f"relevance {how}: {rel.operators} actions and {rel.facts} facts followed, "
            f"{rel.work} bindings tried"
        )
        return _pruned(ctx, scene, keep, rooms=rooms)
