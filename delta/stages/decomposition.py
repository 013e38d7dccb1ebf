"""Stage 4: goal decomposition into ordered sub-goals.

* :class:`GoalDecomposition`: the LLM splits the goal, taking the actions'
  preconditions and effects into account; every sub-goal is parsed against
  the domain and problem and sent back for repair when it names unknown
  predicates or objects.
* :class:`AutoDecomposition`: offline; orders the goal atoms by their
  interactions: an atom that the achievers of other atoms may delete (a full
  battery, a clean mop) goes after them; atoms that delete each other are
  merged into one sub-goal.
* :class:`NoDecomposition`: the whole goal as one sub-goal (the paper's
  "w/o dp." ablation).
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from delta.errors import Diagnostic, PlanFormatError
from delta.pddl.model import And, Atom, Domain, Formula, Not, Problem
from delta.pddl.writer import formula_to_pddl
from delta.planning.simulate import goal_from_text
from delta.planning.task import GroundOperator, GroundTask, ids_of, mask_of
from delta.stages.base import CheckFailure, Stage, StageContext
from delta.stages.checks import check_goal_objects
from delta.stages.prompting import render_prompt
from delta.subgoals import SubGoal, SubGoalSequence

if TYPE_CHECKING:
    from delta.planning.chain import ChainTask

__all__ = [
    "AutoDecomposition",
    "DecompositionOutput",
    "GoalDecomposition",
    "NoDecomposition",
    "goal_literals",
]


@dataclass
class DecompositionOutput:
    """Outputs of the decomposition stages."""

    subgoals: SubGoalSequence


@dataclass(frozen=True)
class Step:
    """One step of an automatic decomposition (see :func:`order_literals`).

    ``facts`` are reached together; ``is_goal`` is false for landmark steps;
    ``supports`` names the goal literals a landmark step is needed for;
    ``deps`` are the indices of the steps that must come before this one.
    """

    facts: list[Formula]
    is_goal: bool
    supports: frozenset[Formula]
    deps: frozenset[int]


def goal_literals(goal: Formula) -> list[Formula] | None:
    """The literals of a conjunctive goal (``None`` if the goal is not a conjunction of literals)."""
    parts = goal.parts if isinstance(goal, And) else (goal,)
    out: list[Formula] = []
    for p in parts:
        if isinstance(p, And):
            inner = goal_literals(p)
            if inner is None:
                return None
            out.extend(inner)
        elif isinstance(p, Atom) or (isinstance(p, Not) and isinstance(p.arg, Atom)):
            out.append(p)
        else:
            return None
    return out


def _describe(lit: Formula) -> str:
    if isinstance(lit, Not) and isinstance(lit.arg, Atom):
        return f"make {lit.arg} false"
    return f"achieve {lit}"


class NoDecomposition(Stage[DecompositionOutput]):
    """The whole goal as a single sub-goal (the paper's "w/o dp." ablation)."""

    name = "goal_decomposition"

    def run(self, ctx: StageContext, *, problem: Problem) -> DecompositionOutput:
        """One sub-goal: the problem's goal."""
        return DecompositionOutput(
            SubGoalSequence(
                subgoals=[SubGoal(nl="the whole goal", pddl=formula_to_pddl(problem.goal))]
            )
        )


class AutoDecomposition(Stage[DecompositionOutput]):
    """Offline decomposition by goal-atom interactions (see the module docstring).

    ``accumulate`` (default true) makes each sub-problem keep the earlier
    goal literals, which protects them against later sub-plans.
    ``landmarks`` (default true) adds intermediate sub-goals: facts that every
    achiever of a goal literal needs (the mainboard in the living room, each
    part installed), which splits goals with few literals but long plans.
    ``lookahead`` (default 4): among the next steps the orderings allow, the
    one with the cheapest sub-plan from the state so far goes first; 1 keeps
    the static order.  The problem is grounded once: the orderings and every
    trial sub-plan work on that one ground task (the problem's objects only,
    i.e. the pruned scene's), each trial an optimal search of at most
    ``lookahead_budget`` expanded nodes (so the choice does not depend on the
    machine's speed).
    """

    name = "goal_decomposition"

    def __init__(
        self,
        accumulate: bool = True,
        landmarks: bool = True,
        lookahead: int = 4,
        lookahead_budget: int = 10_000,
    ) -> None:
        self.accumulate = accumulate
        self.landmarks = landmarks
        self.lookahead = lookahead
        self.lookahead_budget = lookahead_budget

    def run(
        self, ctx: StageContext, *, domain: Domain, problem: Problem, task: Any = None
    ) -> DecompositionOutput:
        """Order the goal's literals and their landmarks; merge those that destroy each other."""
        from delta.planning.chain import ChainTask

        literals = goal_literals(problem.goal)
        if literals is None:
            ctx.note("goal is not a conjunction of literals: one sub-goal")
            return DecompositionOutput(
                SubGoalSequence(
                    subgoals=[SubGoal(nl="the whole goal", pddl=formula_to_pddl(problem.goal))]
                )
            )
        agent_types = {"agent", "robot"}
        mapping = getattr(task, "mapping", None)
        if mapping is not None:
            agent_types.add(mapping.agent_type)
        agents = frozenset(o.name for o in problem.objects if set(o.types) & agent_types)
        # The things whose relevance a trial sub-plan is restricted to: neither agents nor rooms.
        focus: frozenset[str] | None = None
        if mapping is not None:
            focus = frozenset(
                o.name
                for o in problem.objects
                if o.name not in agents and mapping.room_type not in o.types
            )
        chain = ChainTask(domain, problem)
        ctx.note(
            f"grounded once: {len(chain.task.operators)} actions, {chain.task.num_facts} facts"
        )
        steps = order_literals(
            domain, problem, literals, landmarks=self.landmarks, agents=agents, task=chain.task
        )
        sequence = self._sequence(ctx, chain, steps, focus, agents)
        n_landmarks = sum(1 for st in steps if not st.is_goal)
        ctx.note(
            f"{len(steps)} sub-goals from {len(literals)} goal literals"
            + (f" and {n_landmarks} landmark steps" if n_landmarks else "")
        )
        return DecompositionOutput(SubGoalSequence(subgoals=sequence, accumulate=False))

    def _sequence(
        self,
        ctx: StageContext,
        chain: ChainTask,
        steps: list[Step],
        focus: frozenset[str] | None = None,
        agents: frozenset[str] = frozenset(),
    ) -> list[SubGoal]:
        """The steps as sub-goals, in static order or chosen greedily by lookahead."""
        kept: list[Formula] = []
        # landmark -> the goal literals it is needed for; kept true until they are planned
        active: dict[Formula, frozenset[Formula]] = {}

        def formula_of(step: Step) -> Formula:
            held_lm = [lm for lm, goals in active.items() if not (goals & set(step.facts))]
            held = [*kept, *held_lm] if self.accumulate else held_lm
            parts = list(dict.fromkeys([*held, *step.facts]))
            return parts[0] if len(parts) == 1 else And(tuple(parts))

        trials = (
            _Trials(chain, self.lookahead_budget, focus, agents) if self.lookahead > 1 else None
        )
        state = chain.task.initial
        placed: set[int] = set()
        out: list[SubGoal] = []
        while len(placed) < len(steps):
            ready = [k for k, st in enumerate(steps) if k not in placed and st.deps <= placed]
            choice = ready[0]
            if trials is not None and len(ready) > 1:
                cands = ready[: self.lookahead]

                def then(a: int) -> list[Formula]:
                    nxt = [
                        k
                        for k, st in enumerate(steps)
                        if k not in placed and k != a and st.deps <= placed | {a}
                    ][: self.lookahead]
                    extra = steps[a].facts if steps[a].is_goal and self.accumulate else []
                    out2: list[Formula] = []
                    for b in nxt:
                        parts = list(dict.fromkeys([*_parts(formula_of(steps[b])), *extra]))
                        out2.append(parts[0] if len(parts) == 1 else And(tuple(parts)))
                    return out2

                choice, state = trials.cheapest(
                    state, cands, [formula_of(steps[k]) for k in cands], then
                )
            elif trials is not None:
                state = trials.advance(state, formula_of(steps[choice]))
            step = steps[choice]
            formula = formula_of(step)
            placed.add(choice)
            if step.is_goal:
                for lm in [lm for lm, goals in active.items() if goals & set(step.facts)]:
                    del active[lm]
                kept.extend(g for g in step.facts if g not in kept)
                nl = "; ".join(_describe(g) for g in step.facts)
            else:
                for g in step.facts:
                    active[g] = step.supports
                nl = "; ".join(f"first {_describe(g)}" for g in step.facts)
            out.append(SubGoal(nl=nl, pddl=formula_to_pddl(formula)))
        if trials is not None and trials.calls:
            ctx.note(
                f"ordered by lookahead: {trials.calls} trial sub-plans, {trials.expanded} expanded"
            )
        return out


def _parts(f: Formula) -> list[Formula]:
    return list(f.parts) if isinstance(f, And) else [f]


def _compact(
    task: GroundTask,
    ops: list[GroundOperator],
    start: int,
    pos: tuple[int, ...],
    neg: tuple[int, ...],
) -> tuple[GroundTask, dict[int, GroundOperator]]:
    """``ops`` as a task over the facts they (and the goal) mention, renumbered, from ``start``.

    The heuristic's and the search's work then follows the trial, not the
    whole task's facts.  Returns the task and, by ``id``, the original of
    each of its operators.
    """
    from delta.planning.task import GroundConditionalEffect

    used = set(pos) | set(neg)
    for op in ops:
        used.update(op.pre, op.pre_neg, op.add, op.delete)
        for ce in op.cond_effects:
            used.update(ce.cond, ce.cond_neg, ce.add, ce.delete)
    order = sorted(used)
    new_id = {f: k for k, f in enumerate(order)}

    def m(ids: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(new_id[f] for f in ids)

    back: dict[int, GroundOperator] = {}
    out: list[GroundOperator] = []
    for op in ops:
        ces = tuple(
            GroundConditionalEffect(m(ce.cond), m(ce.cond_neg), m(ce.add), m(ce.delete))
            for ce in op.cond_effects
        )
        new = GroundOperator(
            op.action, op.args, m(op.pre), m(op.pre_neg), m(op.add), m(op.delete), op.cost, ces
        )
        back[id(new)] = op
        out.append(new)
    initial = 0
    for k, f in enumerate(order):
        if start >> f & 1:
            initial |= 1 << k
    sub = GroundTask(
        task.name,
        task.domain_name,
        tuple(task.facts[f] for f in order),
        initial,
        m(pos),
        m(neg),
        tuple(out),
        has_action_costs=task.has_action_costs,
    )
    return sub, back


class _Trials:
    """Trial sub-plans of the lookahead on one ground task (states are its bitsets).

    Each trial is an optimal search of at most ``budget`` expanded nodes;
    results are cached by (state, goal).  With ``focus`` (the objects that
    are neither agents nor rooms) a trial searches only the operators
    relevant to its goal (:func:`~delta.stages.relevance.relevance` with that
    focus, from the goal's objects, what the agents hold and what holds the
    goal's objects in the trial's start state), so its cost follows the goal,
    not the size of the task; when that finds no plan, the whole task is
    searched.  ``calls`` and ``expanded`` count the searches run.
    """

    def __init__(
        self,
        chain: ChainTask,
        budget: int,
        focus: frozenset[str] | None = None,
        agents: frozenset[str] = frozenset(),
    ) -> None:
        from delta.stages.relevance import index

        self.chain = chain
        self.budget = budget
        self.focus = focus
        self.agents = agents
        self.calls = 0
        self.expanded = 0
        self._cache: dict[tuple[int, Formula], tuple[float, int] | None] = {}
        self._to_go: dict[int, float] = {}
        self._idx = index(chain.task) if focus is not None else None
        self._deleted = (
            {f for f, dels in self._idx.deleters.items() if dels} if self._idx else set()
        )

    def trial(self, start: int, goal: Formula) -> tuple[float, int] | None:
        """(cost, end state) of an optimal sub-plan for ``goal`` from ``start``, or ``None``."""
        key = (start, goal)
        if key not in self._cache:
            found: tuple[float, int] | None = None
            ids = self.chain.goal_ids(goal)
            if ids is not None:
                ops = self._search(start, ids)
                if ops is not None:
                    cost = float(sum(op.cost for op in ops))
                    found = (cost, self.chain.states_along(ops, start)[-1])
            self._cache[key] = found
        return self._cache[key]

    def _search(
        self, start: int, goal: tuple[tuple[int, ...], tuple[int, ...]]
    ) -> tuple[GroundOperator, ...] | None:
        from delta.planning.heuristics import HEURISTICS
        from delta.planning.search import SearchStatus, astar

        pos, neg = goal
        if all(start >> f & 1 for f in pos) and not any(start >> f & 1 for f in neg):
            return ()
        if self.focus is not None and self._idx is not None:
            # what holds already and nothing can undo needs no achiever
            seeds = [f for f in pos if not start >> f & 1 or f in self._deleted]
            sub, back = self._restricted(start, seeds, list(neg), pos)
            self.calls += 1
            res = astar(sub, HEURISTICS["lmcut"](sub), node_limit=self.budget)
            self.expanded += res.expanded
            if res.status is SearchStatus.SOLVED and res.operators is not None:
                return tuple(back[id(op)] for op in res.operators if not op.action.startswith("__"))
            if res.status is not SearchStatus.UNSOLVABLE:
                return None  # out of budget: the whole task would not do better
        self.calls += 1
        full = self.chain.solve(start, goal, self.budget)
        self.expanded += full.expanded
        return full.operators

    def _restricted(
        self, start: int, seeds: list[int], neg: list[int], pos: tuple[int, ...]
    ) -> tuple[GroundTask, dict[int, GroundOperator]]:
        """The operators relevant to ``seeds`` as a task of their own facts, from ``start``.

        Returns the task and, by ``id``, the whole task's operator of each of its operators.
        """
        from delta.stages.relevance import relevance

        task = self.chain.task
        assert self.focus is not None
        focus = self.focus
        keep: set[str] = {a for f in (*seeds, *neg) for a in task.facts[f].args if a in focus}
        true = [task.facts[f] for f in ids_of(start)]
        for atom in true:  # what the agents hold
            if any(a in self.agents for a in atom.args):
                keep.update(a for a in atom.args if a in focus)
        grew = True
        while grew:  # what holds the kept objects (a container, a surface), transitively
            grew = False
            for atom in true:
                args = atom.args
                if len(args) > 1 and args[0] in keep:
                    for a in args[1:]:
                        if a in focus and a not in keep:
                            keep.add(a)
                            grew = True
        rel = relevance(task, seeds, neg, focus=focus, index=self._idx, keep=keep, refine=False)
        ops = [task.operators[i] for i in sorted(rel.operators)]
        if task.axioms:  # derived facts: keep the task's own numbering
            sub = copy.copy(task)
            sub.operators = tuple(ops)
            sub.initial = start
            sub.goal, sub.goal_neg = tuple(pos), tuple(neg)
            sub.goal_mask, sub.goal_neg_mask = mask_of(pos), mask_of(neg)
            sub.stats = None
            return sub, {id(op): op for op in ops}
        return _compact(task, ops, start, pos, tuple(neg))

    def to_go(self, state: int) -> float:
        """LM-cut's estimate of the full goal's cost from ``state`` (dead ends: 1e9)."""
        got = self._to_go.get(state)
        if got is None:
            value = self.chain.estimate(state)
            got = self._to_go[state] = value if value != float("inf") else 1e9
        return got

    def advance(self, state: int, goal: Formula) -> int:
        """The state after planning ``goal`` from ``state`` (unchanged when that fails)."""
        found = self.trial(state, goal)
        return state if found is None else found[1]

    def cheapest(
        self,
        state: int,
        candidates: list[int],
        goals: list[Formula],
        then: Callable[[int], list[Formula]],
    ) -> tuple[int, int]:
        """The best candidate by a two-step lookahead, and the state after it.

        A candidate's score is its sub-plan's cost plus the cheapest sub-plan
        of a step that may follow it (``then(candidate)`` lists their goals),
        plus LM-cut's estimate of the full goal from where that leaves the
        robot: a cheap step that strands the robot far from the rest loses to
        a dearer one on the way.  Candidates that cannot be planned are passed
        over; when none can, the first is chosen and the state is left as it is.
        """
        best: tuple[float, int, int] | None = None
        for k, goal in zip(candidates, goals):
            first = self.trial(state, goal)
            if first is None:
                continue
            cost, after = first
            seconds = [r for r in (self.trial(after, g) for g in then(k)) if r is not None]
            if seconds:
                score = cost + min(c + self.to_go(s2) for c, s2 in seconds)
            else:
                score = cost + self.to_go(after)
            if best is None or score < best[0]:
                best = (score, k, after)
        if best is None:
            return candidates[0], state
        return best[1], best[2]


def _landmarks(
    task: Any, goal_facts: list[int], idx: Any, agents: frozenset[str]
) -> dict[int, set[int]]:
    """Depth-one fact landmarks: preconditions shared by every achiever of a goal fact.

    Returns ``landmark -> goal facts it is needed for``.  Facts true
    initially, and facts about the agents (where the robot is, what it holds:
    passing states, not steps worth planning to), are left out.
    """
    out: dict[int, set[int]] = {}
    goal_set = set(goal_facts)
    for g in goal_facts:
        if task.initial >> g & 1:
            continue
        achievers = [task.operators[i] for i, cond in idx.adders.get(g, []) if i >= 0]
        # prefer achievers that reach the other goal facts they add too (co-achievement)
        if not achievers:
            continue
        shared: set[int] | None = None
        for op in achievers:
            pre = set(op.pre)
            shared = pre if shared is None else shared & pre
        for p in shared or ():
            if p in goal_set or task.initial >> p & 1:
                continue
            if any(arg in agents for arg in task.facts[p].args):
                continue
            out.setdefault(p, set()).add(g)
    return out


def order_literals(
    domain: Domain,
    problem: Problem,
    literals: list[Formula],
    *,
    landmarks: bool = True,
    agents: frozenset[str] = frozenset(),
    task: GroundTask | None = None,
) -> list[Step]:
    """Groups of goal literals (and landmark facts) in a good order.

    Returns :class:`Step` records in an order that respects every ordering;
    a step of landmarks (facts every achiever of some goal literal needs)
    becomes an intermediate sub-goal.  Orderings, between any two such facts ``a`` and
    ``b``:

    * ``a`` after ``b`` when an operator relevant to ``b`` may destroy ``a``, or
      when some achiever of ``a`` needs ``b`` (both soft: dropped where they
      contradict a hard ordering below);
    * ``b`` after ``a`` when an operator relevant to ``b`` deletes, for good
      (nothing adds it back), a precondition of an operator relevant to ``a``;
    * a landmark before the goal literals it is needed for;
    * literals that every achiever of one of them achieves too go together.

    Strongly connected facts form one group; groups are ordered
    topologically, ties in the goal's order (landmarks first).  ``task`` is
    the problem's grounding when the caller has it already.
    """
    from delta.planning.grounding import ground
    from delta.stages.relevance import Relevance, index, relevance

    if task is None:
        task = ground(domain, problem)
    idx = index(task)
    facts: list[Formula] = list(literals)
    ids: list[tuple[int | None, bool]] = []
    for lit in literals:
        atom, positive = (lit.arg, False) if isinstance(lit, Not) else (lit, True)
        assert isinstance(atom, Atom)
        ids.append((task.fact_ids.get(atom), positive))
    n_goal = len(facts)
    needed_for: dict[int, set[int]] = {}
    if landmarks:
        goal_pos = [f for f, pos in ids if f is not None and pos]
        for lm, goals in sorted(_landmarks(task, goal_pos, idx, agents).items()):
            facts.append(task.facts[lm])
            ids.append((lm, True))
            needed_for[len(facts) - 1] = {i for i, (f, _) in enumerate(ids[:n_goal]) if f in goals}
    n = len(facts)
    rel: list[Relevance | None] = []
    for fid, positive in ids:
        if fid is None:
            rel.append(None)
        else:
            rel.append(
                relevance(task, [fid] if positive else [], [] if positive else [fid], index=idx)
            )
    no_adders = {f for f in range(task.num_facts) if not idx.adders.get(f)}
    pre_of: list[int] = []  # the preconditions nothing adds, of the operators relevant to each
    dels: list[int] = []  # what the operators relevant to each may delete
    adds: list[int] = []  # and add
    for r in rel:
        pre: set[int] = set()
        d = a = 0
        if r is not None:
            for i in r.operators:
                op = task.operators[i]
                pre.update(op.pre)
                d |= op.del_mask
                a |= op.add_mask
                for ce in op.cond_effects:
                    d |= ce.del_mask
                    a |= ce.add_mask
        pre_of.append(mask_of(pre & no_adders))
        dels.append(d)
        adds.append(a)
    supports = {(lm, g) for lm, goals in needed_for.items() for g in goals}
    # Hard orderings first: doing them the other way round makes the task unsolvable
    # (an irreversible deletion), or they are what landmarks and co-achievement mean.
    hard: list[set[int]] = [set() for _ in range(n)]
    soft: list[set[int]] = [set() for _ in range(n)]
    for a in range(n):
        fa, pa = ids[a]
        if fa is None:
            continue
        for b in range(n):
            rb = rel[b]
            if a == b or rb is None or (a, b) in supports or (b, a) in supports:
                continue
            if (dels[b] if pa else adds[b]) >> fa & 1:
                soft[a].add(b)
            if pre_of[a] & dels[b]:
                hard[b].add(a)
    # Interference both ways is no evidence of an order (the relevance sets overlap).
    for a in range(n):
        for b in list(hard[a]):
            if a in hard[b] and a < b:
                hard[a].discard(b)
                hard[b].discard(a)
    for lm, goals in needed_for.items():
        for g in goals:
            hard[g].add(lm)
    # Literals that every achiever of one of them achieves too belong together
    # (assembling the pc both assembles it and places it): a two-way edge merges them.
    for a in range(n_goal):
        fa, pa = ids[a]
        if fa is None or not pa:
            continue
        achievers = [task.operators[i] for i, cond in idx.adders.get(fa, []) if i >= 0 and not cond]
        if not achievers:
            continue
        for b in range(n_goal):
            fb, pb = ids[b]
            if a != b and fb is not None and pb and all(op.add_mask >> fb & 1 for op in achievers):
                hard[a].add(b)
                hard[b].add(a)
    # Enabling: a goal literal, false at first, that some achiever of another needs goes
    # first (the lamp on the desk before switching it on there).
    for b in range(n_goal):
        fb, pb = ids[b]
        if fb is None or not pb:
            continue
        needs: set[int] = set()
        for i, cond in idx.adders.get(fb, []):
            if i >= 0:
                needs.update(task.operators[i].pre)
                needs.update(cond)
        for a in range(n_goal):
            fa, pa = ids[a]
            if a != b and fa is not None and pa and fa in needs and not task.initial >> fa & 1:
                soft[b].add(a)
    # Soft orderings ("b's achievers may undo a") only where no hard one says otherwise.
    reach = _closure(n, hard)
    after = [set(h) for h in hard]
    for a in range(n):
        for b in soft[a]:
            if a not in reach[b]:
                after[a].add(b)
    comps = _scc(n, after)
    comp_of = {v: ci for ci, comp in enumerate(comps) for v in comp}
    deps: list[set[int]] = [set() for _ in comps]
    for a in range(n):
        for b in after[a]:
            if comp_of[a] != comp_of[b]:
                deps[comp_of[a]].add(comp_of[b])

    def rank(c: int) -> tuple[int, int]:
        first = min(comps[c])
        return (0 if first >= n_goal else 1, first)

    order: list[int] = []
    placed: set[int] = set()
    remaining = sorted(range(len(comps)), key=rank)
    while remaining:
        for c in remaining:
            if deps[c] <= placed:
                order.append(c)
                placed.add(c)
                remaining.remove(c)
                break
    position = {c: k for k, c in enumerate(order)}
    out: list[Step] = []
    for c in order:
        members = sorted(comps[c])
        is_goal = any(v < n_goal for v in members)
        if is_goal:
            # a landmark tangled with goal literals is only a hint: leave it to the planner
            members = [v for v in members if v < n_goal]
            sup: frozenset[Formula] = frozenset()
        else:
            sup = frozenset(facts[g] for v in members for g in needed_for.get(v, ()))
        out.append(
            Step([facts[v] for v in members], is_goal, sup, frozenset(position[d] for d in deps[c]))
        )
    return out


def _closure(n: int, edges: list[set[int]]) -> list[set[int]]:
    """``reach[v]``: every node reachable from ``v`` along ``edges`` (not ``v`` itself)."""
    reach: list[set[int]] = []
    for v in range(n):
        seen: set[int] = set()
        stack = list(edges[v])
        while stack:
            w = stack.pop()
            if w not in seen:
                seen.add(w)
                stack.extend(edges[w])
        seen.discard(v)
        reach.append(seen)
    return reach


def _scc(n: int, edges: list[set[int]]) -> list[list[int]]:
    """Tarjan's strongly connected components (iterative)."""
    index_of: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    comps: list[list[int]] = []
    counter = 0
    for root in range(n):
        if root in index_of:
            continue
        work: list[tuple[int, list[int]]] = [(root, sorted(edges[root]))]
        index_of[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, succ = work[-1]
            if succ:
                w = succ.pop(0)
                if w not in index_of:
                    index_of[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, sorted(edges[w])))
                elif w in on_stack:
                    low[v] = min(low[v], index_of[w])
                continue
            work.pop()
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
            if low[v] == index_of[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                comps.append(sorted(comp))
    return comps


_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.DOTALL | re.IGNORECASE)


def parse_subgoal_answer(text: str) -> list[tuple[str, str]]:
    """Read an LLM's decomposition: a JSON list of ``{"subgoal": NL, "pddl": "(:goal ...)"}``.

    Also accepted: a ``{"subgoals": [...]}`` object, and ``nl``/``goal`` keys.
    Raises :class:`~delta.errors.PlanFormatError` (a ``parse_error``) with
    what was expected.
    """
    candidates = [m.group(1) for m in _FENCE.finditer(text)] or [text]
    data: Any = None
    for cand in candidates:
        start = min((i for i in (cand.find("["), cand.find("{")) if i >= 0), default=-1)
        if start < 0:
            continue
        try:
            data = json.loads(cand[start:])
            break
        except json.JSONDecodeError:
            end = max(cand.rfind("]"), cand.rfind("}"))
            try:
                data = json.loads(cand[start : end + 1])
                break
            except json.JSONDecodeError:
                continue
    expected = 'a JSON list like [{"subgoal": "...", "pddl": "(:goal ...)"}]'
    if isinstance(data, dict):
        data = data.get("subgoals")
    if not isinstance(data, list) or not data:
        raise PlanFormatError(
            diagnostics=[Diagnostic("no list of sub-goals found in the answer", expected=expected)]
        )
    out: list[tuple[str, str]] = []
    for i, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise PlanFormatError(
                diagnostics=[Diagnostic(f"sub-goal {i + 1} is not an object", expected=expected)]
            )
        nl = entry.get("subgoal", entry.get("nl", entry.get("description", "")))
        pddl = entry.get("pddl", entry.get("goal"))
        if not isinstance(pddl, str) or not pddl.strip():
            raise PlanFormatError(
                diagnostics=[
                    Diagnostic(f"sub-goal {i + 1} has no PDDL goal", expected='a "pddl" string')
                ]
            )
        out.append((str(nl), pddl))
    return out


class GoalDecomposition(Stage[DecompositionOutput]):
    """The LLM splits the goal into ordered sub-goals (NL and PDDL each).

    ``accumulate`` makes every sub-problem keep the earlier sub-goals (as the
    DELTA authors did for Home Office).  ``template`` replaces the built-in
    prompt (a path or template text).
    """

    name = "goal_decomposition"
    uses_llm = True

    def __init__(self, accumulate: bool = False, template: str | Path | None = None) -> None:
        self.accumulate = accumulate
        self.template = template

    def run(
        self, ctx: StageContext, *, domain: Domain, problem: Problem, goal: str = ""
    ) -> DecompositionOutput:
        """Ask, parse every sub-goal against the problem, repair."""
        from delta.pddl.writer import to_pddl

        messages = render_prompt(
            self.template,
            "goal_decomposition",
            domain_pddl=to_pddl(domain),
            problem_pddl=to_pddl(problem),
            goal=goal,
        )

        def parse(text: str) -> SubGoalSequence:
            pairs = parse_subgoal_answer(text)
            subgoals = [
                SubGoal(nl=nl, pddl=formula_to_pddl(goal_from_text(pddl, domain, problem)))
                for nl, pddl in pairs
            ]
            return SubGoalSequence(subgoals=subgoals, accumulate=self.accumulate)

        def objects(seq: SubGoalSequence) -> list[CheckFailure]:
            out: list[CheckFailure] = []
            for sg in seq:
                out.extend(check_goal_objects(sg.goal, problem, domain))
            return out

        seq = ctx.ask(messages, parse, checks=[objects])
        return DecompositionOutput(seq)
