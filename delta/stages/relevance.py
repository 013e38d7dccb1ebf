"""Backward relevance: which operators, facts and objects can matter for a goal.

Used offline instead of an LLM: by :class:`~delta.stages.RelevancePruning`
(which items of the scene graph can matter for the goal) and by
:class:`~delta.stages.AutoDecomposition` (which goal atoms an achiever of
another goal atom may destroy, and which operators a trial sub-plan needs).
Two analyses of the same walk: :func:`relevance` on a ground task, and
:func:`relevant_objects` on the action schemas, without grounding, for
scenes of any size (see its docstring).

The analysis walks backwards from the goal facts: an operator is relevant if
it adds (or, for a negative goal literal, deletes) a relevant fact; its
positive preconditions (and the conditions of the effect that does it) become
relevant.  Negative preconditions are not followed.  One refinement keeps the
walk from flooding through "agent state" facts: a precondition ``p`` of an
operator is not followed when another precondition ``q`` is added only by
operators that all add ``p`` too (``(agent_loaded r)`` comes with
``(agent_has_item r mop)``: every ``pick`` that gives the robot the mop also
loads it), so the achievers of ``p`` for other items are not pulled in.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace

from delta.pddl.model import And, Atom, Domain, Formula, Not, Problem
from delta.planning.normalize import TYPE_PREFIX, NormalTask
from delta.planning.task import GroundOperator, GroundTask

__all__ = ["ObjectRelevance", "Relevance", "relevance", "relevant_objects"]


@dataclass(frozen=True)
class Relevance:
    """The result of :func:`relevance`: relevant operator indices and fact ids."""

    operators: frozenset[int]
    facts: frozenset[int]

    def objects(self, task: GroundTask) -> set[str]:
        """Every object that is an argument of a relevant operator or fact."""
        names: set[str] = set()
        for i in self.operators:
            names.update(task.operators[i].args)
        for f in self.facts:
            names.update(task.facts[f].args)
        return names

    def deletes(self, task: GroundTask, fact: int) -> bool:
        """True if some relevant operator may delete ``fact``."""
        bit = 1 << fact
        for i in self.operators:
            op = task.operators[i]
            if op.del_mask & bit:
                return True
            if any(ce.del_mask & bit for ce in op.cond_effects):
                return True
        return False

    def adds(self, task: GroundTask, fact: int) -> bool:
        """True if some relevant operator may add ``fact``."""
        bit = 1 << fact
        for i in self.operators:
            op = task.operators[i]
            if op.add_mask & bit or any(ce.add_mask & bit for ce in op.cond_effects):
                return True
        return False


class _Index:
    """Achiever and deleter lists of a task, built once and shared by queries."""

    def __init__(self, task: GroundTask) -> None:
        self.task = task
        self.adders: dict[int, list[tuple[int, tuple[int, ...]]]] = defaultdict(list)
        self.deleters: dict[int, list[tuple[int, tuple[int, ...]]]] = defaultdict(list)
        for i, op in enumerate(task.operators):
            for f in op.add:
                self.adders[f].append((i, ()))
            for f in op.delete:
                self.deleters[f].append((i, ()))
            for ce in op.cond_effects:
                for f in ce.add:
                    self.adders[f].append((i, ce.cond))
                for f in ce.delete:
                    self.deleters[f].append((i, ce.cond))
        for ax in task.axioms:
            # A derived fact "comes from" its axiom body: model it as a pseudo operator -1.
            self.adders[ax.head].append((-1, ax.body))
        self._common: dict[int, frozenset[int] | None] = {}
        self.implied_of: dict[int, set[int]] = {}
        self._focus: frozenset[str] | None = None
        self._focus_args: dict[int, frozenset[str]] = {}
        self._by_object: dict[tuple[int, bool], tuple[list[int], dict[str, list[int]]]] = {}

    def inside(
        self,
        fact: int,
        positive: bool,
        items: set[str],
        op_items: Callable[[int], frozenset[str]],
    ) -> list[tuple[int, tuple[int, ...]]]:
        """The achievers (deleters) of ``fact`` whose focus arguments are all in ``items``.

        In their order in the table; found through an index of the achievers by
        focus object (built once per fact while the focus stays the same), so a
        fact with thousands of achievers costs what the few inside cost.
        """
        table = (self.adders if positive else self.deleters).get(fact, [])
        if len(table) <= len(items):
            return [(i, c) for i, c in table if op_items(i) <= items]
        key = (fact, positive)
        got = self._by_object.get(key)
        if got is None:
            free: list[int] = []
            by: dict[str, list[int]] = defaultdict(list)
            for k, (i, _) in enumerate(table):
                args = op_items(i)
                if not args:
                    free.append(k)
                for a in args:
                    by[a].append(k)
            got = self._by_object[key] = (free, dict(by))
        free, by = got
        hits = set(free)
        for it in items:
            for k in by.get(it, ()):
                if k not in hits and op_items(table[k][0]) <= items:
                    hits.add(k)
        return [table[k] for k in sorted(hits)]

    def focus_args(self, focus: frozenset[str]) -> Callable[[int], frozenset[str]]:
        """``op index -> its arguments in focus`` (cached while the focus stays the same)."""
        if focus != self._focus:
            self._focus = focus
            self._focus_args = {}
            self._by_object = {}
        cache = self._focus_args
        ops = self.task.operators
        empty: frozenset[str] = frozenset()

        def get(i: int) -> frozenset[str]:
            if i < 0:
                return empty
            got = cache.get(i)
            if got is None:
                got = cache[i] = frozenset(a for a in ops[i].args if a in focus)
            return got

        return get

    def implied(self, op: GroundOperator) -> set[int]:
        """Preconditions of ``op`` that come along with another precondition's achievers."""
        out: set[int] = set()
        pre = op.pre
        for q in pre:
            common = self.common(q)
            if common is None:
                continue
            for p in pre:
                if p != q and p in common:
                    out.add(p)
        return out

    def common(self, q: int) -> frozenset[int] | None:
        """The facts every achiever of ``q`` adds (``None``: no achiever, or an axiom one)."""
        if q in self._common:
            return self._common[q]
        achievers = self.adders.get(q)
        out: frozenset[int] | None = None
        if achievers and all(i >= 0 for i, _ in achievers):
            ops = self.task.operators
            shared = set(ops[achievers[0][0]].add)
            for i, _ in achievers[1:]:
                shared.intersection_update(ops[i].add)
                if not shared:
                    break
            out = frozenset(shared)
        self._common[q] = out
        return out


def relevance(
    task: GroundTask,
    goal: Iterable[int] | None = None,
    goal_neg: Iterable[int] = (),
    *,
    focus: Iterable[str] | None = None,
    index: _Index | None = None,
    keep: Iterable[str] = (),
    refine: bool = True,
) -> Relevance:
    """Backward relevance from ``goal`` (default: the task's goal); see the module docstring.

    ``focus`` names the objects whose relevance is in question (the items of
    a scene graph).  With it, an achiever that would bring a new focus object
    into play is followed only when no achiever of that fact uses relevant
    focus objects alone: ``(agent_free robot)`` is re-achieved by dropping the
    clothes, not by picking up and dropping a towel, while
    ``(battery_full robot)`` still brings in the robot hub.  ``keep`` names
    focus objects relevant from the start, besides the goal's (the item the
    robot holds, the container a goal item is in).  ``refine=False`` turns
    the agent-state refinement of the module docstring off: it assumes the
    walk starts where the agent state is as the task begins (a free hand
    that only comes back with a drop), which does not hold from any state.
    """
    idx = index or _Index(task)
    pos = list(task.goal if goal is None else goal)
    neg = list(task.goal_neg if goal is None else goal_neg)
    focus_set = frozenset(focus) if focus is not None else None
    facts: set[int] = set(pos) | set(neg)
    ops: set[int] = set()
    items: set[str] = set()
    if focus_set is not None:
        for f in facts:
            items.update(a for a in task.facts[f].args if a in focus_set)
        items.update(k for k in keep if k in focus_set)
    restricted: set[tuple[int, bool]] = set()
    stack: list[tuple[int, bool]] = [(f, True) for f in pos] + [(f, False) for f in neg]
    implied_cache = idx.implied_of
    no_skip: set[int] = set()
    op_items = idx.focus_args(focus_set) if focus_set is not None else None

    while stack:
        fact, positive = stack.pop()
        table = idx.adders if positive else idx.deleters
        achievers = table.get(fact, [])
        if op_items is not None:
            inside = idx.inside(fact, positive, items, op_items)
            if inside and len(inside) < len(achievers):
                restricted.add((fact, positive))
                achievers = inside
            else:
                restricted.discard((fact, positive))
        grew = False
        for i, cond in achievers:
            new: list[int] = list(cond)
            if i >= 0 and i not in ops:
                ops.add(i)
                op = task.operators[i]
                skip = implied_cache.get(i) if refine else no_skip
                if skip is None:
                    skip = implied_cache[i] = idx.implied(op)
                new.extend(p for p in op.pre if p not in skip)
                if op_items is not None:
                    added = op_items(i) - items
                    if added:
                        items |= added
                        grew = True
            for p in new:
                if p not in facts:
                    facts.add(p)
                    stack.append((p, True))
        if grew and restricted:
            stack.extend(restricted)
            restricted = set()
    return Relevance(frozenset(ops), frozenset(facts))


def index(task: GroundTask) -> _Index:
    """Precompute the achiever index of ``task`` for repeated :func:`relevance` calls."""
    return _Index(task)


# ---------------------------------------------------------------------- lifted relevance

#: The value of a schema variable that stands for any object outside the focus (a room,
#: the robot): the lifted analysis never enumerates those.
WILD = "*"

_Lit = tuple[bool, str, tuple[str, ...]]
"""A literal of a schema: (positive, predicate, terms)."""


class _Unsupported(Exception):
    """The task has a feature the lifted analysis does not model (it falls back)."""


@dataclass(frozen=True)
class ObjectRelevance:
    """The result of :func:`relevant_objects`.

    ``objects``: the focus objects (the scene's items) that can matter, in
    the order they were found; ``anchors``: the other objects the relevant
    actions name through constants and static facts (rooms a plan may have
    to visit); ``facts`` and ``operators``: how many lifted facts and action
    instances the analysis followed, and ``work`` how many candidate
    bindings it tried (work counters, independent of the machine);
    ``lifted`` is false when the task needed the ground analysis instead
    (derived predicates, quantified or disjunctive conditions).
    """

    objects: tuple[str, ...]
    anchors: frozenset[str]
    facts: int
    operators: int
    work: int
    lifted: bool = True


@dataclass
class _Effect:
    add: bool
    pred: str
    terms: tuple[str, ...]
    vars: tuple[str, ...]
    cond: tuple[_Lit, ...]


@dataclass
class _Schema:
    index: int
    params: tuple[str, ...]
    types: dict[str, tuple[str, ...]]
    pre: tuple[_Lit, ...]
    effects: list[_Effect]
    fluent_pre: tuple[tuple[str, tuple[str, ...]], ...] = ()


def _literals(f: Formula, where: str) -> tuple[_Lit, ...]:
    parts = f.parts if isinstance(f, And) else (f,)
    out: list[_Lit] = []
    for p in parts:
        if isinstance(p, Atom):
            out.append((True, p.predicate, p.args))
        elif isinstance(p, Not) and isinstance(p.arg, Atom):
            out.append((False, p.arg.predicate, p.arg.args))
        else:
            raise _Unsupported(f"{where}: a condition that is not a conjunction of literals")
    return tuple(out)


class _Lifted:
    """Backward relevance over action schemas with the focus objects bound, others wild.

    See :func:`relevant_objects`.
    """

    def __init__(self, task: NormalTask, focus: Iterable[str]) -> None:
        if task.axioms:
            raise _Unsupported("derived predicates")
        self.task = task
        parents: dict[str, list[str]] = defaultdict(list)
        for t, p in task.type_parents:
            parents[t].append(p)
        closure: dict[str, frozenset[str]] = {}

        def ancestors(t: str) -> frozenset[str]:
            got = closure.get(t)
            if got is None:
                seen = {t, "object"}
                todo = [t]
                while todo:
                    for p in parents.get(todo.pop(), ()):
                        if p not in seen:
                            seen.add(p)
                            todo.append(p)
                got = closure[t] = frozenset(seen)
            return got

        names = [name for name, _ in task.objects]
        known = set(names)
        self.focus: frozenset[str] = frozenset(f for f in focus if f in known)
        self.obj_types: dict[str, frozenset[str]] = {}
        for name, types in task.objects:
            acc: set[str] = set()
            for t in types:
                acc |= ancestors(t)
            self.obj_types[name] = frozenset(acc)
        # type -> focus members (in declaration order) and whether it has other members
        self.focus_members: dict[str, list[str]] = defaultdict(list)
        self.has_other: set[str] = set()
        for name in names:
            for t in self.obj_types[name]:
                if name in self.focus:
                    self.focus_members[t].append(name)
                else:
                    self.has_other.add(t)
        adders: dict[str, list[tuple[_Schema, _Effect]]] = defaultdict(list)
        deleters: dict[str, list[tuple[_Schema, _Effect]]] = defaultdict(list)
        self.schemas: list[_Schema] = []
        for k, act in enumerate(task.actions):
            pre = _literals(act.precondition, f"action {act.name!r}")
            var_types = {p.name: p.types for p in act.params}
            effects: list[_Effect] = []
            for e in act.effects:
                lit = e.literal
                atom = lit if isinstance(lit, Atom) else lit.arg
                assert isinstance(atom, Atom)
                for par in e.vars:
                    var_types[par.name] = par.types
                cond = () if _true(e.condition) else _literals(e.condition, f"action {act.name!r}")
                effects.append(
                    _Effect(
                        isinstance(lit, Atom),
                        atom.predicate,
                        atom.args,
                        tuple(par.name for par in e.vars),
                        cond,
                    )
                )
            schema = _Schema(k, tuple(p.name for p in act.params), var_types, pre, effects)
            self.schemas.append(schema)
            for eff in effects:
                (adders if eff.add else deleters)[eff.pred].append((schema, eff))
        self.adders = adders
        self.deleters = deleters
        # Predicates whose atoms hold only where the initial state says so.
        self.init_bound: frozenset[str] = frozenset(
            p for p in task.predicates if p not in adders
        ) | frozenset(task.static)
        for s in self.schemas:
            s.fluent_pre = tuple(
                (pred, terms)
                for pos, pred, terms in s.pre
                if pos
                and pred != "="
                and not pred.startswith(TYPE_PREFIX)
                and pred not in task.static
            )
        self.init_set: set[tuple[str, tuple[str, ...]]] = set()
        self.rows: dict[str, list[tuple[str, ...]]] = defaultdict(list)
        self.bucket: dict[tuple[str, int, str], list[tuple[str, ...]]] = defaultdict(list)
        for a in task.init:
            self.init_set.add((a.predicate, a.args))
            self.rows[a.predicate].append(a.args)
            for i, arg in enumerate(a.args):
                self.bucket[(a.predicate, i, arg)].append(a.args)
        self.work = 0
        self.depth = 0
        self._possible: dict[tuple[str, tuple[str, ...]], bool] = {}
        self._reach: dict[tuple[str, int], tuple[list[str], frozenset[str]]] = {}
        self._is_of: dict[tuple[str, tuple[str, ...]], bool] = {}
        self._proj: dict[
            tuple[str, tuple[tuple[int, str], ...], tuple[int, ...]],
            tuple[list[str], frozenset[str]],
        ] = {}

    # -- values ---------------------------------------------------------------

    def norm(self, value: str) -> str:
        """A fact argument: focus objects stay, every other object is wild."""
        return value if value in self.focus else WILD

    def kind(self, types: tuple[str, ...]) -> tuple[bool, bool]:
        """(has focus members, has other members) of a parameter type."""
        foc = any(self.focus_members.get(t) for t in types)
        oth = any(t in self.has_other for t in types)
        return foc, oth

    def is_of(self, value: str, types: tuple[str, ...]) -> bool:
        key = (value, types)
        got = self._is_of.get(key)
        if got is None:
            if value == WILD:
                got = any(t in self.has_other for t in types)
            else:
                have = self.obj_types.get(value)
                got = have is not None and any(t in have for t in types)
            self._is_of[key] = got
        return got

    def value_of(self, term: str, b: dict[str, str]) -> str:
        return b.get(term, WILD) if term[:1] == "?" else term

    # -- literal checks ---------------------------------------------------------

    def holds(self, lit: _Lit, b: dict[str, str]) -> bool:
        """False only when the literal certainly fails for every object a wild value stands for."""
        pos, pred, terms = lit
        vals = tuple(self.value_of(t, b) for t in terms)
        if pred == "=":
            if WILD in vals:
                return True
            return (vals[0] == vals[1]) == pos
        if pred.startswith(TYPE_PREFIX):
            types = tuple(pred[len(TYPE_PREFIX) :].split("|"))
            ok = self.is_of(vals[0], types)
            return ok if pos else (vals[0] == WILD or not ok)
        if pred not in self.init_bound:
            return not pos or self.depth > 0 or self.possible(pred, vals)
        return self.in_init(pred, vals) if pos else (WILD in vals or not self.in_init(pred, vals))

    def in_init(self, pred: str, vals: tuple[str, ...]) -> bool:
        """True if an initial fact matches (a wild value matches any object)."""
        if WILD not in vals:
            return (pred, vals) in self.init_set
        known = [(i, v) for i, v in enumerate(vals) if v != WILD]
        if not known:
            return bool(self.rows.get(pred))
        i0, v0 = min(known, key=lambda iv: len(self.bucket.get((pred, iv[0], iv[1]), ())))
        for row in self.bucket.get((pred, i0, v0), ()):
            if all(row[i] == v for i, v in known):
                return True
        return False

    def possible(self, pred: str, vals: tuple[str, ...]) -> bool:
        """A fluent atom can hold: initially, or by an achiever whose static conditions hold.

        One level deep: the achiever's own fluent preconditions are not checked.
        """
        key = (pred, vals)
        got = self._possible.get(key)
        if got is None:
            got = self.in_init(pred, vals)
            if not got:
                self.depth += 1
                try:
                    got = any(
                        next(self.bindings(schema, eff, vals), None) is not None
                        for schema, eff in self.adders.get(pred, ())
                    )
                finally:
                    self.depth -= 1
            self._possible[key] = got
        return got

    # -- enumeration ------------------------------------------------------------

    def candidates(
        self,
        var: str,
        types: tuple[str, ...],
        lits: tuple[_Lit, ...],
        b: dict[str, str],
        allowed: _Range | None,
    ) -> Sequence[str] | _Typed:
        """Values of ``var`` (normalised) that its literals and ``allowed`` permit.

        The smallest source wins: the values an init-bound literal's initial
        facts give ``var`` (through the index of a bound argument), those the
        achievers of a fluent literal can give it (:meth:`reach`), the focus
        objects found so far (``allowed``), or every object of the type.
        """
        best: tuple[list[str], frozenset[str]] | None = None
        for pos, pred, terms in lits:
            if not pos or var not in terms or pred == "=" or pred.startswith(TYPE_PREFIX):
                continue
            if pred not in self.init_bound:
                if self.depth > 0:
                    continue
                got = self.reach(pred, terms.index(var))
            else:
                known = []
                for i, t in enumerate(terms):
                    if t != var:
                        v = (b.get(t, WILD)) if t[:1] == "?" else t
                        if v != WILD:
                            known.append((i, v))
                got = self.project(
                    pred, tuple(known), tuple(i for i, t in enumerate(terms) if t == var)
                )
            if best is None or len(got[0]) < len(best[0]):
                best = got
        if best is None:
            if allowed is not None:
                return [v for v in allowed.values() if self.is_of(v, types)]
            out: dict[str, None] = {}
            for t in types:
                for name in self.focus_members.get(t, ()):
                    out[name] = None
            if any(t in self.has_other for t in types):
                out[WILD] = None
            return list(out)
        values, members = best
        if allowed is None:
            return _Typed(values, types, self.is_of)
        return [v for v in allowed.intersection(members) if self.is_of(v, types)]

    def project(
        self, pred: str, known: tuple[tuple[int, str], ...], at: tuple[int, ...]
    ) -> tuple[list[str], frozenset[str]]:
        """Values (normalised) of the initial facts of ``pred`` matching ``known`` at ``at``."""
        key = (pred, known, at)
        got = self._proj.get(key)
        if got is None:
            if known:
                rows = min((self.bucket.get((pred, i, v), []) for i, v in known), key=len)
            else:
                rows = self.rows.get(pred, [])
            out: dict[str, None] = {}
            for row in rows:
                self.work += 1
                if all(row[i] == v for i, v in known):
                    vals = {row[i] for i in at}
                    if len(vals) == 1:
                        out[self.norm(vals.pop())] = None
            got = self._proj[key] = (list(out), frozenset(out))
        return got

    def reach(self, pred: str, position: int) -> tuple[list[str], frozenset[str]]:
        """Values (normalised) argument ``position`` of a fluent can take, in order and as a set.

        Those of the initial facts, and those the achievers' static
        conditions allow there (their own fluent conditions are not looked
        at, and neither are the other arguments: an over-approximation).
        """
        key = (pred, position)
        got = self._reach.get(key)
        if got is None:
            out: dict[str, None] = {}
            for row in self.rows.get(pred, ()):
                out[self.norm(row[position])] = None
            self.depth += 1
            try:
                for schema, eff in self.adders.get(pred, ()):
                    t = eff.terms[position]
                    if t[:1] != "?":
                        out[self.norm(t)] = None
                        continue
                    b = {
                        v: WILD
                        for v in (*schema.params, *eff.vars)
                        if not self.kind(schema.types[v])[0]
                    }
                    if t in b:
                        out[WILD] = None
                        continue
                    for v in self.candidates(t, schema.types[t], schema.pre + eff.cond, b, None):
                        out[v] = None
            finally:
                self.depth -= 1
            got = self._reach[key] = (list(out), frozenset(out))
        return got

    def bindings(
        self,
        schema: _Schema,
        eff: _Effect,
        args: tuple[str, ...],
        allowed: _Range | None = None,
        since: int | None = None,
    ) -> Iterator[dict[str, str]]:
        """Bindings of ``schema`` whose effect ``eff`` gives the fact with ``args``.

        ``allowed`` (None: any value) restricts every free focus variable;
        with ``since`` (and ``allowed`` the focus objects found so far) only
        the bindings that use at least one object found at or after position
        ``since`` are generated (semi-naive: the first such variable takes a
        new object, the ones before it older ones, the ones after it any).
        """
        b = self.match(eff, args)
        if b is None:
            return
        lits = schema.pre + eff.cond
        free: list[str] = []
        for v in (*schema.params, *eff.vars):
            if v in b:
                if not self.is_of(b[v], schema.types[v]):
                    return
                continue
            foc, oth = self.kind(schema.types[v])
            if not foc:
                if not oth:
                    return  # no object of this type: no instance
                b[v] = WILD
            elif v not in free:
                free.append(v)
        if not free:
            if since is not None:
                return
            self.work += 1
            if all(self.holds(lit, b) for lit in lits):
                yield dict(b)
            return
        # the literals bound already fail before any free variable is tried
        self.work += 1
        if not all(
            self.holds(lit, b) for lit in lits if all(t[:1] != "?" or t in b for t in lit[2])
        ):
            return
        plans: list[list[_Range | None]]
        if since is None:
            plans = [[allowed] * len(free)]
        else:
            assert allowed is not None
            old, new = allowed.split(since)
            plans = [
                [*([old] * j), new, *([allowed] * (len(free) - j - 1))] for j in range(len(free))
            ]
        for restrict in plans:
            yield from self._assign(schema, lits, free, restrict, b)

    def _assign(
        self,
        schema: _Schema,
        lits: tuple[_Lit, ...],
        free: list[str],
        restrict: list[_Range | None],
        b: dict[str, str],
    ) -> Iterator[dict[str, str]]:
        if not free:
            self.work += 1
            if all(self.holds(lit, b) for lit in lits):
                yield dict(b)
            return
        # the most constrained variable first
        best: tuple[int, Sequence[str] | _Typed] | None = None
        for j, var in enumerate(free):
            cands = self.candidates(var, schema.types[var], lits, b, restrict[j])
            if best is None or len(cands) < len(best[1]):
                best = (j, cands)
                if not cands:
                    return
        assert best is not None
        j, cands = best
        var = free[j]
        rest = free[:j] + free[j + 1 :]
        rest_r = restrict[:j] + restrict[j + 1 :]
        checks = [
            lit
            for lit in lits
            if var in lit[2] and all(t[:1] != "?" or t in b or t == var for t in lit[2])
        ]
        for c in cands:
            b[var] = c
            self.work += 1
            if all(self.holds(lit, b) for lit in checks):
                yield from self._assign(schema, lits, rest, rest_r, b)
            del b[var]

    # -- the fixpoint -------------------------------------------------------------

    def match(self, eff: _Effect, args: tuple[str, ...]) -> dict[str, str] | None:
        """The binding of the effect's variables that gives the fact's arguments, if any."""
        b: dict[str, str] = {}
        for t, a in zip(eff.terms, args):
            if t[:1] == "?":
                have = b.get(t)
                if have is None:
                    b[t] = a
                elif have != a:
                    return None
            elif t != a and self.norm(t) != a:
                return None
        return b

    def unify(self, schema: _Schema, eff: _Effect, args: tuple[str, ...]) -> dict[str, str] | None:
        """The binding an effect's match with a fact forces (other-kind variables wild)."""
        b = self.match(eff, args)
        if b is None:
            return None
        for v in (*schema.params, *eff.vars):
            if v not in b:
                foc, oth = self.kind(schema.types[v])
                if not foc and oth:
                    b[v] = WILD
        return b

    def common(self, q: _Fact) -> frozenset[_Fact] | None:
        """Facts every possible achiever of ``q`` adds too (``None``: no achiever)."""
        if q in self._common:
            return self._common[q]
        pred, args = q
        shared: set[_Fact] | None = None
        for schema, eff in self.adders.get(pred, ()):
            if next(self.bindings(schema, eff, args), None) is None:
                continue
            b = self.unify(schema, eff, args)
            assert b is not None
            fixed: set[_Fact] = set()
            for e2 in schema.effects:
                if (
                    e2.add
                    and not e2.cond
                    and not e2.vars
                    and all(t[:1] != "?" or t in b for t in e2.terms)
                ):
                    fixed.add((e2.pred, tuple(self.norm(self.value_of(t, b)) for t in e2.terms)))
            shared = fixed if shared is None else shared & fixed
        out = None if shared is None else frozenset(shared)
        self._common[q] = out
        return out

    def run(self, goal: list[tuple[bool, str, tuple[str, ...]]]) -> None:
        """Backward relevance from the goal literals (see :func:`relevant_objects`)."""
        self._common: dict[_Fact, frozenset[_Fact] | None] = {}
        found = self.found = _Found()
        facts: dict[_Fact, None] = {}
        ops: set[tuple[int, tuple[str, ...]]] = set()
        self.anchors: set[str] = set()
        restricted: dict[tuple[_Fact, bool], int] = {}
        pending: set[tuple[_Fact, bool]] = set()
        stack: list[tuple[_Fact, bool, bool]] = []
        for positive, pred, vals in goal:
            fact = (pred, tuple(self.norm(v) for v in vals))
            for v in vals:
                if v in self.focus:
                    found.add(v)
                else:
                    self.anchors.add(v)
            if fact not in facts:
                facts[fact] = None
                stack.append((fact, positive, False))
        while stack:
            fact, positive, recheck = stack.pop()
            key = (fact, positive)
            table = (self.adders if positive else self.deleters).get(fact[0], ())
            size = len(found)
            every = _Range(found, 0, size, True)
            chosen: list[tuple[_Schema, _Effect, dict[str, str]]]
            if recheck:
                pending.discard(key)
                since = restricted[key]
                restricted[key] = size
                chosen = [
                    (s, e, b) for s, e in table for b in self.bindings(s, e, fact[1], every, since)
                ]
            else:
                chosen = [(s, e, b) for s, e in table for b in self.bindings(s, e, fact[1], every)]
                if chosen:
                    if self.outside(table, fact[1]):
                        restricted[key] = size
                else:
                    chosen = [(s, e, b) for s, e in table for b in self.bindings(s, e, fact[1])]
            for schema, eff, b in chosen:
                new: list[_Fact] = [
                    (pred, tuple(self.norm(self.value_of(t, b)) for t in terms))
                    for pos, pred, terms in eff.cond
                    if pos
                    and pred != "="
                    and not pred.startswith(TYPE_PREFIX)
                    and pred not in self.task.static
                ]
                op = (schema.index, tuple(b[p] for p in schema.params))
                if op not in ops:
                    ops.add(op)
                    pre = [
                        (pred, tuple(self.norm(self.value_of(t, b)) for t in terms))
                        for pred, terms in schema.fluent_pre
                    ]
                    skip: set[_Fact] = set()
                    for q in pre:
                        shared = self.common(q)
                        if shared:
                            skip.update(p for p in pre if p != q and p in shared)
                    new.extend(p for p in pre if p not in skip)
                    for v in b.values():
                        if v != WILD and v not in found.pos and v in self.focus:
                            found.add(v)
                    self.note_anchors(schema, eff, b)
                for p in new:
                    if p not in facts:
                        facts[p] = None
                        stack.append((p, True, False))
            if len(found) > size:
                for k, snap in restricted.items():
                    if snap < len(found) and k not in pending:
                        pending.add(k)
                        stack.append((k[0], k[1], True))
        self.facts = facts
        self.ops = ops

    def outside(self, table: Iterable[tuple[_Schema, _Effect]], args: tuple[str, ...]) -> bool:
        """True if some achiever binds a focus object not found so far."""
        pos = self.found.pos
        for schema, eff in table:
            for b in self.bindings(schema, eff, args):
                if any(v != WILD and v not in pos and v in self.focus for v in b.values()):
                    return True
        return False

    def note_anchors(self, schema: _Schema, eff: _Effect, b: dict[str, str]) -> None:
        """Other objects the instance names: constants, and single wild slots of static facts."""
        for pos, pred, terms in (*schema.pre, *eff.cond):
            if pred == "=" or pred.startswith(TYPE_PREFIX):
                continue
            wild = []
            known = []
            for i, t in enumerate(terms):
                if t[:1] != "?":
                    if t not in self.focus:
                        self.anchors.add(t)
                    known.append((i, t))
                elif b.get(t, WILD) == WILD:
                    wild.append(i)
                else:
                    known.append((i, b[t]))
            if not pos or pred not in self.init_bound or len(wild) != 1:
                continue
            if known:
                rows = min((self.bucket.get((pred, i, v), []) for i, v in known), key=len)
            else:
                rows = self.rows.get(pred, [])
            w = wild[0]
            for row in rows:
                self.work += 1
                if all(row[i] == v for i, v in known):
                    self.anchors.add(row[w])


_Fact = tuple[str, tuple[str, ...]]


class _Typed:
    """The values of a list that have one of ``types``, checked as they are read.

    Its length is the list's: an upper bound, enough to choose the most
    constrained variable.
    """

    def __init__(
        self,
        values: list[str],
        types: tuple[str, ...],
        is_of: Callable[[str, tuple[str, ...]], bool],
    ) -> None:
        self.values, self.types, self.is_of = values, types, is_of

    def __len__(self) -> int:
        return len(self.values)

    def __iter__(self) -> Iterator[str]:
        types, is_of = self.types, self.is_of
        return (v for v in self.values if is_of(v, types))


class _Found:
    """The focus objects found so far, in order, with their positions."""

    def __init__(self) -> None:
        self.order: list[str] = []
        self.pos: dict[str, int] = {}

    def add(self, name: str) -> None:
        if name not in self.pos:
            self.pos[name] = len(self.order)
            self.order.append(name)

    def __len__(self) -> int:
        return len(self.order)


class _Range:
    """The focus objects found at positions ``lo`` to ``hi`` (plus the wild value)."""

    __slots__ = ("found", "hi", "lo", "wild")

    def __init__(self, found: _Found, lo: int, hi: int, wild: bool) -> None:
        self.found, self.lo, self.hi, self.wild = found, lo, hi, wild

    def __len__(self) -> int:
        return self.hi - self.lo + (1 if self.wild else 0)

    def __contains__(self, value: str) -> bool:
        if value == WILD:
            return self.wild
        p = self.found.pos.get(value)
        return p is not None and self.lo <= p < self.hi

    def values(self) -> list[str]:
        out = self.found.order[self.lo : self.hi]
        return [*out, WILD] if self.wild else out

    def intersection(self, members: frozenset[str]) -> list[str]:
        """The values of the range that are in ``members``, in the range's order."""
        pos = self.found.pos
        lo, hi = self.lo, self.hi
        hits = [(p, v) for v in members & pos.keys() if lo <= (p := pos[v]) < hi]
        hits.sort()
        out = [v for _, v in hits]
        if self.wild and WILD in members:
            out.append(WILD)
        return out

    def split(self, at: int) -> tuple[_Range, _Range]:
        """The objects before ``at`` (with the wild value) and from ``at`` on."""
        return _Range(self.found, self.lo, at, self.wild), _Range(self.found, at, self.hi, False)


def _true(f: Formula) -> bool:
    return isinstance(f, And) and not f.parts


def relevant_objects(
    domain: Domain,
    problem: Problem,
    focus: Iterable[str],
    *,
    goal: Formula | None = None,
) -> ObjectRelevance:
    """The focus objects that can matter for the goal, found on the action schemas.

    The same backward relevance as :func:`relevance` (achievers of relevant
    facts, their preconditions, the focus restriction and the agent-state
    refinement), computed without grounding the task: a focus object (an
    item of the scene) is bound to a value, every other object (rooms, the
    robot) stands for any object of its type, and the achievers of a fact are
    generated from the schemas whose effects match it, their free focus
    variables drawn from indexes of the static facts (``item_is_cpu``) or
    from the focus objects found so far.  The work grows with what is
    relevant, not with the size of the scene: a thousand copies of a house
    cost one copy's analysis plus a scan of their facts.

    ``goal`` replaces the problem's goal.  A task with derived predicates or
    with quantified or disjunctive conditions the normaliser could not split
    is analysed on its grounding instead (``lifted`` is then false).
    """
    from delta.planning.normalize import normalize

    prob = problem if goal is None else replace(problem, goal=goal)
    task = normalize(domain, prob)
    focus_set = {f.lower() for f in focus}
    try:
        goal_lits = _literals(task.goal, "goal")
        lifted = _Lifted(task, focus_set)
    except _Unsupported:
        return _ground_objects(domain, prob, focus_set)
    lifted.run(list(goal_lits))
    found = list(lifted.found.order)
    seen = set(found)
    for _pred, args in lifted.facts:
        for a in args:
            if a != WILD and a not in seen:
                seen.add(a)
                found.append(a)
    return ObjectRelevance(
        objects=tuple(found),
        anchors=frozenset(lifted.anchors),
        facts=len(lifted.facts),
        operators=len(lifted.ops),
        work=lifted.work,
    )


def _ground_objects(domain: Domain, problem: Problem, focus: set[str]) -> ObjectRelevance:
    from delta.planning.grounding import ground

    gtask = ground(domain, problem)
    rel = relevance(gtask, focus=focus)
    names = rel.objects(gtask)
    objects = tuple(n for n in dict.fromkeys(sorted(names)) if n in focus)
    return ObjectRelevance(
        objects=objects,
        anchors=frozenset(n for n in names if n not in focus),
        facts=len(rel.facts),
        operators=len(rel.operators),
        work=len(gtask.operators),
        lifted=False,
    )
