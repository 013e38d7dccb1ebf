"""Lifted grounding: a lifted :class:`~delta.pddl.Domain` and :class:`~delta.pddl.Problem`
become a :class:`~delta.planning.task.GroundTask`.

Steps:

1. :func:`~delta.planning.normalize.normalize` compiles ADL away (imply,
   negation normal form, static simplification, goal compilation, DNF
   splitting with existential variables as extra parameters, type literals,
   equality propagation).
2. *Relaxed reachability*: a Datalog program (one rule per action clause, per
   add effect, per axiom clause) is evaluated semi-naively from the initial
   state; negative literals on fluents are ignored (a sound
   over-approximation), negated static atoms and inequalities are filters.
   Only the relaxed-reachable action instances are ever built.
3. *Instantiation*: each reachable instance becomes a
   :class:`~delta.planning.task.GroundOperator`; static atoms are evaluated
   away, unreachable atoms are false, residual formulas (quantified or
   disjunctive parts) are expanded over the objects and split into several
   operators (or compiled into auxiliary derived facts when the DNF is too
   large), universally quantified effects are expanded over the reachable
   bindings of their condition.

A chain of sub-problems over one domain repeats most of steps 1-3; small
bounded caches reuse that work without changing any result (see
:func:`clear_cache`).

How lifted names map to ground ones:

===========================  =============================================
lifted                       ground
===========================  =============================================
``(pick ?r ?o ?l)``          ``GroundOperator(action="pick", args=(...))``;
                             a disjunctive precondition gives several
                             operators with the same name and arguments
atom ``(at ?o ?l)``          fact id ``i`` with ``task.facts[i] == Atom(...)``
static predicate             no fact; checked at grounding time
``(:derived (p ?x) ...)``    :class:`~delta.planning.task.GroundAxiom` rules,
                             facts listed in ``task.derived``
complex goal                 operators ``__goal`` adding ``(__goal-achieved)``
===========================  =============================================
"""

from __future__ import annotations

import itertools
import operator
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from fractions import Fraction
from typing import Any, NamedTuple

from delta.errors import GroundingError, UnsupportedFeatureError
from delta.pddl.model import (
    And,
    Atom,
    Domain,
    Exists,
    Forall,
    Formula,
    FunctionTerm,
    Not,
    Or,
    Problem,
    is_variable,
)
from delta.planning._datalog import Engine, Rule, RuleAtom, Step, _plan_cache, make_room
from delta.planning._invariants import _clear_cache as _clear_invariant_cache
from delta.planning._invariants import (
    inapplicable_operators,
    mutex_groups,
    pruning_invariants,
    relaxed_reachable,
)
from delta.planning.limits import poll
from delta.planning.normalize import (
    TYPE_PREFIX,
    NormalAction,
    NormalAxiom,
    NormalTask,
    SimpleEffect,
    is_literal,
    normalize,
)
from delta.planning.normalize import _clear_cache as _clear_normalize_cache
from delta.planning.task import (
    GroundAxiom,
    GroundConditionalEffect,
    GroundingStats,
    GroundOperator,
    GroundTask,
    _new_ground_operator,
    _new_ground_operator_masked,
)

__all__ = ["GroundingStats", "clear_cache", "ground"]

#: Largest number of ground DNF clauses of a residual formula before auxiliary facts are used.
GROUND_DNF_LIMIT = 64

# Ground formulas are True, False, ("l", fact_id, positive), ("a", parts) or ("o", parts).


def _parts(f: Formula) -> tuple[Formula, ...]:
    if isinstance(f, And):
        return f.parts
    return (f,)


_Getter = Callable[[tuple[str, ...]], tuple[str, ...]]


def _empty_args(values: tuple[str, ...]) -> tuple[str, ...]:
    return ()


def _getter(slots: list[int]) -> _Getter:
    """A function picking ``slots`` of a binding tuple, as a tuple."""
    if not slots:
        return _empty_args
    if len(slots) == 1:
        i = slots[0]
        return lambda values: (values[i],)
    get: _Getter = operator.itemgetter(*slots)
    return get


def _keys(slots: tuple[int, ...], rows: list[tuple[str, ...]]) -> Iterable[tuple[str, ...]]:
    """What ``_getter(slots)`` gives for every row, without a Python call per row."""
    if len(slots) == 1:
        return zip(map(operator.itemgetter(slots[0]), rows))
    if not slots:
        return itertools.repeat((), len(rows))
    get: _Getter = operator.itemgetter(*slots)
    return map(get, rows)


_bit = (1).__lshift__


def _mask_column(cols: list[tuple[str, list[Any]]], n: int) -> list[int]:
    """Per row, the bitset of the fact ids in ``cols`` (``None`` entries add nothing)."""
    out: list[int] | None = None
    for _, col in cols:
        bits = (
            list(map(_bit, col)) if None not in col else [0 if v is None else 1 << v for v in col]
        )
        out = bits if out is None else list(map(operator.or_, out, bits))
    return [0] * n if out is None else out


class _ActionPlan(NamedTuple):
    """The precompiled instantiation data of one :class:`NormalAction`."""

    names: list[str]
    consts: tuple[str, ...]
    checks: tuple[tuple[int, _Getter, bool, set[tuple[str, ...]]], ...]
    fluents: tuple[tuple[dict[tuple[str, ...], int], _Getter, bool], ...]
    fluent_preds: tuple[str, ...]
    fluent_slots: tuple[tuple[int, ...], ...]
    residual: list[Formula]
    simple: tuple[tuple[dict[tuple[str, ...], int], _Getter, bool], ...]
    simple_preds: tuple[str, ...]
    simple_slots: tuple[tuple[int, ...], ...]
    complex_effects: list[SimpleEffect]
    args_of: _Getter
    args_injective: bool
    """True if distinct bindings always give distinct plan arguments."""
    args_are_binding: bool
    """True if the plan arguments are the binding tuple itself."""
    fixed_cost: int | None


class _CachedRules(NamedTuple):
    """Reachability rules built for one tuple of normalised schemas."""

    actions: tuple[NormalAction, ...]
    axioms: tuple[NormalAxiom, ...]
    predicates: frozenset[str]
    type_parents: tuple[tuple[str, str], ...]
    derived: frozenset[str]
    rules: tuple[Rule, ...]
    loads: tuple[str, ...]
    """The static predicates loaded while building the rules, in order."""


class _CachedOps(NamedTuple):
    """The operators built for one plain action schema (no deduplication needed)."""

    actions: tuple[NormalAction, ...]
    act: NormalAction
    facts: tuple[Atom, ...]
    bindings: frozenset[tuple[str, ...]]
    ops: tuple[GroundOperator, ...]


#: Most action schemas whose operators are kept.
OPS_CACHE_SIZE = 256
#: Most operators kept for one schema (larger groundings are not cached, so the
#: cache never holds on to the operators of a big task).
OPS_CACHE_MAX_OPERATORS = 4096
_ops_cache: dict[int, _CachedOps] = {}

#: Most schema tuples whose reachability rules are kept.
RULES_CACHE_SIZE = 16
#: Most Datalog join plans kept across sub-problems (the engine's plan cache).
PLAN_CACHE_SIZE = 4096
_rules_cache: dict[int, _CachedRules] = {}


class _Slots:
    """Allocates rule slots for variables and constants."""

    def __init__(self) -> None:
        self.index: dict[str, int] = {}
        self.template: list[str | None] = []

    def __call__(self, term: str) -> int:
        s = self.index.get(term)
        if s is None:
            s = self.index[term] = len(self.template)
            self.template.append(None if term.startswith("?") else term)  # is_variable
        return s

    def atom(self, pred: str, args: Iterable[str]) -> RuleAtom:
        return RuleAtom(pred, tuple([self(a) for a in args]))


def _strata(task: NormalTask) -> dict[str, int]:
    """Stratum of each derived predicate; raises if negation is recursive."""
    edges: set[tuple[str, str, int]] = set()

    def walk(f: Formula, head: str, neg: bool) -> None:
        if isinstance(f, Atom):
            if f.predicate in task.derived:
                edges.add((f.predicate, head, 1 if neg else 0))
        elif isinstance(f, Not):
            walk(f.arg, head, not neg)
        elif isinstance(f, And | Or):
            for p in f.parts:
                walk(p, head, neg)
        elif isinstance(f, Exists | Forall):
            walk(f.body, head, neg)

    for ax in task.axioms:
        walk(ax.body, ax.predicate, False)
    level = dict.fromkeys(task.derived, 0)
    bound = len(level) + 1
    changed = True
    while changed:
        changed = False
        for q, p, w in edges:
            if level[q] + w > level[p]:
                level[p] = level[q] + w
                changed = True
                if level[p] > bound:
                    raise UnsupportedFeatureError(
                        f"derived predicate {p!r} depends negatively on itself "
                        "(through a cycle); the axioms are not stratifiable"
                    )
    return level


def _effect_atom(e: SimpleEffect) -> Atom:
    atom = e.literal.arg if isinstance(e.literal, Not) else e.literal
    assert isinstance(atom, Atom)
    return atom


class _Grounder:
    """State of one grounding run: the Datalog engine, fact ids, auxiliary axioms."""

    def __init__(self, task: NormalTask) -> None:
        self.task = task
        self.objects = [name for name, _ in task.objects]
        self.type_cache: dict[str, tuple[str, ...]] = {}
        self.type_names = {t for t, _ in task.type_parents} | {"object"}
        self.numeric: dict[FunctionTerm, int | float] = dict(task.numeric_init)
        fluent = {_effect_atom(e).predicate for act in task.actions for e in act.effects}
        fluent |= task.derived
        self.fluent_preds = fluent
        self.act_pred = [f"%act:{i}" for i in range(len(task.actions))]
        self.ax_pred = [f"%ax:{i}" for i in range(len(task.axioms))]
        self.engine = Engine(
            fluent | set(self.act_pred) | set(self.ax_pred), plan_cache_size=PLAN_CACHE_SIZE
        )
        self.fact_ids: dict[Atom, int] = {}
        self.ids: dict[tuple[str, tuple[str, ...]], int] = {}
        self.by_pred: dict[str, dict[tuple[str, ...], int]] = {}
        self.compiled_parts: dict[
            int,
            tuple[
                tuple[Formula, ...],
                list[tuple[int, str, tuple[str, ...], bool, set[tuple[str, ...]]]],
                list[Formula],
            ],
        ] = {}
        self.facts: list[Atom] = []
        self.extra_axioms: list[GroundAxiom] = []
        self.layer_of: dict[int, int] = {}
        self.aux_memo: dict[object, int] = {}
        self.strata = _strata(task)
        self.loads: list[str] | None = None
        self.n_assigned = 0
        """Number of facts numbered by :meth:`assign_facts` (in (predicate, args) order)."""

    # -- helpers ------------------------------------------------------------

    def pred_name(self, pred: str) -> str:
        """Map a type used as a predicate to its type relation."""
        if pred not in self.task.predicates and pred in self.type_names and pred != "=":
            return TYPE_PREFIX + pred
        return pred

    def members(self, pred: str) -> tuple[str, ...]:
        got = self.type_cache.get(pred)
        if got is None:
            types = tuple(pred[len(TYPE_PREFIX) :].split("|"))
            got = self.type_cache[pred] = self.task.objects_of(types)
        return got

    def is_static(self, pred: str) -> bool:
        return pred not in self.fluent_preds

    def load_static(self, pred: str) -> None:
        if self.loads is not None:
            self.loads.append(pred)
        eng = self.engine
        if pred in eng.rel:
            return
        eng.ensure(pred)
        if pred.startswith(TYPE_PREFIX):
            for o in self.members(pred):
                eng.add(pred, (o,))

    # -- rules --------------------------------------------------------------

    def _body(
        self, slots: _Slots, parts: Iterable[Formula]
    ) -> tuple[list[RuleAtom], list[RuleAtom], list[tuple[int, int]]]:
        body: list[RuleAtom] = []
        not_in: list[RuleAtom] = []
        distinct: list[tuple[int, int]] = []
        for p in parts:
            if isinstance(p, Atom):
                pred = self.pred_name(p.predicate)
                if pred == "=":
                    # Only left when one side is a constant not unified; treat as filter-free.
                    continue
                if self.is_static(pred):
                    self.load_static(pred)
                body.append(slots.atom(pred, p.args))
            elif isinstance(p, Not) and isinstance(p.arg, Atom):
                a = p.arg
                pred = self.pred_name(a.predicate)
                if pred == "=":
                    distinct.append((slots(a.args[0]), slots(a.args[1])))
                elif self.is_static(pred):
                    self.load_static(pred)
                    not_in.append(slots.atom(pred, a.args))
        return body, not_in, distinct

    def build_rules(self) -> None:
        eng = self.engine
        task = self.task
        for p in task.predicates:
            if self.is_static(p):
                eng.ensure(p)
        init = sorted(task.init, key=operator.attrgetter("predicate", "args"))
        for atom in init:
            if self.is_static(atom.predicate):
                eng.add(atom.predicate, atom.args)
        # The rules depend on the schemas only; normalize() hands out the same schema
        # tuples for a chain of sub-problems, so they are reused (with the static
        # relations they load, replayed in the same order).
        key = id(task.actions)
        cached = _rules_cache.get(key)
        if (
            cached is not None
            and cached.actions is task.actions
            and cached.axioms is task.axioms
            and cached.predicates == task.predicates
            and cached.type_parents == task.type_parents
            and cached.derived == task.derived
        ):
            for pred in cached.loads:
                self.load_static(pred)
            rules: Sequence[Rule] = cached.rules
        else:
            self.loads = []
            rules = self._make_rules()
            make_room(_rules_cache, RULES_CACHE_SIZE)
            _rules_cache[key] = _CachedRules(
                task.actions,
                task.axioms,
                task.predicates,
                task.type_parents,
                task.derived,
                tuple(rules),
                tuple(self.loads),
            )
            self.loads = None
        for r in rules:
            eng.add_rule(r)
        for atom in init:
            if not self.is_static(atom.predicate) and atom.predicate not in task.derived:
                eng.add(atom.predicate, atom.args)

    def _make_rules(self) -> list[Rule]:
        """The reachability rules of the actions, their add effects and the axioms."""
        rules: list[Rule] = []
        for k, act in enumerate(self.task.actions):
            slots = _Slots()
            params = [slots(p.name) for p in act.params]
            body, not_in, distinct = self._body(slots, _parts(act.precondition))
            head = RuleAtom(self.act_pred[k], tuple(params))
            rules.append(
                Rule(head, tuple(body), tuple(not_in), tuple(distinct), tuple(slots.template))
            )
            for eff in act.effects:
                if not isinstance(eff.literal, Atom):
                    continue
                es = _Slots()
                eparams = [es(p.name) for p in act.params]
                ebody, enot, edist = self._body(es, _parts(eff.condition))
                ebody.insert(0, RuleAtom(self.act_pred[k], tuple(eparams)))
                ehead = es.atom(eff.literal.predicate, eff.literal.args)
                rules.append(
                    Rule(ehead, tuple(ebody), tuple(enot), tuple(edist), tuple(es.template))
                )
        for k, ax in enumerate(self.task.axioms):
            slots = _Slots()
            params = [slots(p.name) for p in ax.params]
            body, not_in, distinct = self._body(slots, _parts(ax.body))
            head = RuleAtom(self.ax_pred[k], tuple(params))
            rules.append(
                Rule(head, tuple(body), tuple(not_in), tuple(distinct), tuple(slots.template))
            )
            hs = _Slots()
            hparams = [hs(p.name) for p in ax.params]
            hhead = hs.atom(ax.predicate, ax.head)
            rules.append(
                Rule(
                    hhead, (RuleAtom(self.ax_pred[k], tuple(hparams)),), (), (), tuple(hs.template)
                )
            )
        return rules

    # -- facts --------------------------------------------------------------

    def assign_facts(self) -> None:
        """Number the reachable fluent atoms in (predicate, arguments) order."""
        facts = self.facts
        fact_ids = self.fact_ids
        ids = self.ids
        rel = self.engine.rel
        derived = self.task.derived
        for pred in sorted(self.fluent_preds):
            got = rel.get(pred)
            if not got:
                continue
            of_pred = self.of_pred(pred)
            layer = self.strata[pred] if pred in derived else None
            for args in sorted(got):
                i = len(facts)
                atom = Atom(pred, args)
                fact_ids[atom] = ids[(pred, args)] = of_pred[args] = i
                facts.append(atom)
                if layer is not None:
                    self.layer_of[i] = layer
        self.n_assigned = len(facts)

    def new_fact(self, atom: Atom) -> int:
        i = self.fact_ids.get(atom)
        if i is None:
            i = self.fact_ids[atom] = self.ids[(atom.predicate, atom.args)] = len(self.facts)
            self.of_pred(atom.predicate)[atom.args] = i
            self.facts.append(atom)
        return i

    def of_pred(self, pred: str) -> dict[tuple[str, ...], int]:
        """The fact ids of the atoms of ``pred``, by arguments (kept in sync with ``ids``)."""
        got = self.by_pred.get(pred)
        if got is None:
            got = self.by_pred[pred] = {}
        return got

    # -- ground formulas ----------------------------------------------------

    def literal(self, pred: str, args: tuple[str, ...], positive: bool) -> object:
        """True, False or ("l", id, positive) for a ground literal."""
        pred = self.pred_name(pred)
        if pred == "=":
            val = args[0] == args[1]
            return val if positive else not val
        if self.is_static(pred):
            if pred.startswith(TYPE_PREFIX):
                val = args[0] in self.members(pred)
            else:
                rel = self.engine.rel.get(pred)
                val = rel is not None and args in rel
            return val if positive else not val
        i = self.ids.get((pred, args))
        if i is None:
            return not positive
        return ("l", i, positive)

    def geval(self, f: Formula, b: Mapping[str, str]) -> object:
        if isinstance(f, Atom):
            return self.literal(f.predicate, tuple(b.get(t, t) for t in f.args), True)
        if isinstance(f, Not):
            a = f.arg
            if not isinstance(a, Atom):
                raise GroundingError(f"formula not in negation normal form: {f!r}")
            return self.literal(a.predicate, tuple(b.get(t, t) for t in a.args), False)
        if isinstance(f, And):
            return self._and(self.geval(p, b) for p in f.parts)
        if isinstance(f, Or):
            return self._or(self.geval(p, b) for p in f.parts)
        if isinstance(f, Exists | Forall):
            domains = [self.task.objects_of(p.types) for p in f.params]
            names = [p.name for p in f.params]
            subs = (
                self.geval(f.body, {**b, **dict(zip(names, combo))})
                for combo in itertools.product(*domains)
            )
            return self._or(subs) if isinstance(f, Exists) else self._and(subs)
        raise GroundingError(f"unsupported formula {f!r}")

    @staticmethod
    def _and(parts: Iterable[object]) -> object:
        out: list[object] = []
        for p in parts:
            if p is False:
                return False
            if p is True:
                continue
            if isinstance(p, tuple) and p[0] == "a":
                out.extend(p[1])
            else:
                out.append(p)
        if not out:
            return True
        if len(out) == 1:
            return out[0]
        return ("a", tuple(out))

    @staticmethod
    def _or(parts: Iterable[object]) -> object:
        out: list[object] = []
        for p in parts:
            if p is True:
                return True
            if p is False:
                continue
            if isinstance(p, tuple) and p[0] == "o":
                out.extend(p[1])
            else:
                out.append(p)
        if not out:
            return False
        if len(out) == 1:
            return out[0]
        return ("o", tuple(out))

    def gdnf(self, gf: object) -> list[tuple[frozenset[int], frozenset[int]]] | None:
        """Clauses ``(positive ids, negative ids)`` of a ground formula, None if too many."""
        if gf is True:
            return [(frozenset(), frozenset())]
        if gf is False:
            return []
        assert isinstance(gf, tuple)
        if gf[0] == "l":
            one = frozenset((gf[1],))
            return [(one, frozenset())] if gf[2] else [(frozenset(), one)]
        if gf[0] == "a":
            result = [(frozenset[int](), frozenset[int]())]
            for p in gf[1]:
                cs = self.gdnf(p)
                if cs is None:
                    return None
                nxt = []
                for pos1, neg1 in result:
                    for pos2, neg2 in cs:
                        pos, neg = pos1 | pos2, neg1 | neg2
                        if not pos & neg:
                            nxt.append((pos, neg))
                result = list(dict.fromkeys(nxt))
                if len(result) > GROUND_DNF_LIMIT:
                    return None
            return result
        out: list[tuple[frozenset[int], frozenset[int]]] = []
        for p in gf[1]:
            cs = self.gdnf(p)
            if cs is None:
                return None
            out.extend(cs)
            if len(out) > GROUND_DNF_LIMIT:
                return None
        return list(dict.fromkeys(out))

    def aux(self, gf: object) -> tuple[frozenset[int], frozenset[int]]:
        """A conjunction of literals equivalent to ``gf`` using auxiliary derived facts."""
        if gf is True:
            return frozenset(), frozenset()
        assert isinstance(gf, tuple)
        if gf[0] == "l":
            one = frozenset((gf[1],))
            return (one, frozenset()) if gf[2] else (frozenset(), one)
        if gf[0] == "a":
            pos: set[int] = set()
            neg: set[int] = set()
            for p in gf[1]:
                p1, n1 = self.aux(p)
                pos |= p1
                neg |= n1
            return frozenset(pos), frozenset(neg)
        got = self.aux_memo.get(gf)
        if got is None:
            head = self.new_fact(Atom(f"__aux-{len(self.aux_memo)}"))
            self.aux_memo[gf] = head
            layer = 0
            for p in gf[1]:
                body, body_neg = self.aux(p)
                for x in body:
                    layer = max(layer, self.layer_of.get(x, 0))
                for x in body_neg:
                    if x in self.layer_of:
                        layer = max(layer, self.layer_of[x] + 1)
                self.extra_axioms.append(
                    GroundAxiom(head, tuple(sorted(body)), tuple(sorted(body_neg)), 0)
                )
            self.layer_of[head] = layer
            got = head
        return frozenset((got,)), frozenset()

    def clauses(self, gf: object) -> list[tuple[frozenset[int], frozenset[int]]]:
        cs = self.gdnf(gf)
        if cs is None:
            if gf is False:
                return []
            return [self.aux(gf)]
        return cs

    # -- instantiation ------------------------------------------------------

    def _compiled(
        self, parts: tuple[Formula, ...]
    ) -> tuple[list[tuple[int, str, tuple[str, ...], bool, set[tuple[str, ...]]]], list[Formula]]:
        got = self.compiled_parts.get(id(parts))
        if got is not None and got[0] is parts:
            return got[1], got[2]
        lits: list[tuple[int, str, tuple[str, ...], bool, set[tuple[str, ...]]]] = []
        residual: list[Formula] = []
        for p in parts:
            if isinstance(p, Atom):
                atom, positive = p, True
            elif isinstance(p, Not) and isinstance(p.arg, Atom):
                atom, positive = p.arg, False
            else:
                residual.append(p)
                continue
            pred = self.pred_name(atom.predicate)
            if pred == "=":
                lits.append((0, pred, atom.args, positive, set()))
            elif self.is_static(pred):
                self.load_static(pred)
                lits.append((1, pred, atom.args, positive, self.engine.rel[pred]))
            else:
                lits.append((2, pred, atom.args, positive, set()))
        self.compiled_parts[id(parts)] = (parts, lits, residual)
        return lits, residual

    def conjunction(
        self, parts: tuple[Formula, ...], b: Mapping[str, str]
    ) -> tuple[set[int], set[int], list[Formula]] | None:
        """Literals of a clause: (positive ids, negative ids, residuals); None if false."""
        lits, residual = self._compiled(parts)
        pos: set[int] = set()
        neg: set[int] = set()
        ids = self.ids
        for kind, pred, args, positive, rel in lits:
            vals = tuple([b.get(t, t) for t in args])
            if kind == 2:
                i = ids.get((pred, vals))
                if i is None:
                    if positive:
                        return None
                elif positive:
                    pos.add(i)
                else:
                    neg.add(i)
            elif kind == 1:
                if (vals in rel) != positive:
                    return None
            elif (vals[0] == vals[1]) != positive:
                return None
        return pos, neg, residual

    def effect_bindings(
        self, k: int, eff: SimpleEffect, act: NormalAction, b: dict[str, str]
    ) -> list[dict[str, str]]:
        if not eff.vars:
            return [b]
        key = (k, id(eff))
        plan = self.effect_plans.get(key)
        if plan is None:
            slots = _Slots()
            for p in act.params:
                slots(p.name)
            body, not_in, distinct = self._body(slots, _parts(eff.condition))
            rule = Rule(
                RuleAtom("", ()), tuple(body), tuple(not_in), tuple(distinct), tuple(slots.template)
            )
            steps = self.engine.plan(rule, body, range(len(act.params)))
            var_slots = [(v.name, slots(v.name)) for v in eff.vars]
            plan = (rule, steps, var_slots)
            self.effect_plans[key] = plan
        rule, steps, var_slots = plan
        start = list(rule.template)
        for i, p in enumerate(act.params):
            start[i] = b[p.name]
        out: list[list[str | None]] = []
        self.engine.join(steps, start, out)
        result = []
        seen = set()
        for full in out:
            vals = tuple(full[s] for _, s in var_slots)
            if vals in seen:
                continue
            seen.add(vals)
            nb = dict(b)
            for (name, _), v in zip(var_slots, vals):
                nb[name] = v  # type: ignore[assignment]
            result.append(nb)
        return result

    def cost(self, act: NormalAction, b: Mapping[str, str]) -> int:
        if act.name.startswith("__"):
            return 0
        if not self.task.uses_costs:
            return 1
        # Summed exactly (a float term as the exact binary fraction it holds),
        # so any integer cost stays exact, whatever its size.
        total: int | Fraction = 0
        for c in act.costs:
            if isinstance(c, FunctionTerm):
                term = FunctionTerm(c.name, tuple(b.get(t, t) for t in c.args))
                val = self.numeric.get(term)
                if val is None:
                    raise GroundingError(
                        f"action {act.name!r}: the cost {term} has no value in the problem's :init"
                    )
            else:
                val = c
            if isinstance(val, float):
                if abs(val) >= 2.0**53:
                    # The parser reads an integral decimal this large as an int,
                    # so this one had a fraction the float has rounded away.
                    raise UnsupportedFeatureError(
                        f"action {act.name!r}: cost term {val!r} is not an integer "
                        "(a number this large with a fractional part)"
                    )
                total += Fraction(val)
            else:
                total += val
        if total < 0 or (isinstance(total, Fraction) and total.denominator != 1):
            shown = float(total) if isinstance(total, Fraction) else total
            raise UnsupportedFeatureError(
                f"action {act.name!r}: cost {shown} is not a non-negative integer"
            )
        return int(total)

    def _action_plan(self, act: NormalAction) -> _ActionPlan:
        """Precompile the precondition literals and simple effects of ``act`` into slot form.

        A binding is the tuple of the action relation (one value per parameter)
        extended by the constants the schema mentions; every literal becomes a
        getter of its argument tuple.  Static literals and inequalities whose
        variables are all parameters are already enforced by the reachability
        rule of the action, so they are not checked again.
        """
        names = [p.name for p in act.params]
        index: dict[str, int] = {}
        for i, n in enumerate(names):
            index[n] = i  # the last one wins, as in dict(zip(names, values))
        consts: dict[str, int] = {}

        def slot(t: str) -> int:
            i = index.get(t)
            if i is None:
                i = consts.get(t)
                if i is None:
                    i = consts[t] = len(names) + len(consts)
            return i

        lits, residual = self._compiled(_parts(act.precondition))
        checks: list[tuple[int, _Getter, bool, set[tuple[str, ...]]]] = []
        fluents: list[tuple[dict[tuple[str, ...], int], _Getter, bool]] = []
        fluent_preds: list[str] = []
        fluent_slots: list[tuple[int, ...]] = []
        for kind, pred, args, positive, rel in lits:
            lit_slots = [slot(t) for t in args]
            if kind == 2:
                fluents.append((self.of_pred(pred), _getter(lit_slots), positive))
                fluent_preds.append(pred)
                fluent_slots.append(tuple(lit_slots))
            elif (kind == 0 and positive) or any(is_variable(t) and t not in index for t in args):
                checks.append((kind, _getter(lit_slots), positive, rel))
        simple: list[tuple[dict[tuple[str, ...], int], _Getter, bool]] = []
        simple_preds: list[str] = []
        simple_slots: list[tuple[int, ...]] = []
        complex_effects: list[SimpleEffect] = []
        for eff in act.effects:
            if eff.vars or _parts(eff.condition):
                complex_effects.append(eff)
            else:
                lit = eff.literal
                atom = lit if isinstance(lit, Atom) else lit.arg
                assert isinstance(atom, Atom)
                eff_slots = [slot(t) for t in atom.args]
                simple.append(
                    (self.of_pred(atom.predicate), _getter(eff_slots), isinstance(lit, Atom))
                )
                simple_preds.append(atom.predicate)
                simple_slots.append(tuple(eff_slots))
        arg_slots = [slot(t) for t in act.args]
        args_of = _getter(arg_slots)
        if act.name.startswith("__"):
            fixed_cost: int | None = 0
        elif not self.task.uses_costs:
            fixed_cost = 1
        else:
            fixed_cost = None
        return _ActionPlan(
            names,
            tuple(consts),
            tuple(checks),
            tuple(fluents),
            tuple(fluent_preds),
            tuple(fluent_slots),
            residual,
            tuple(simple),
            tuple(simple_preds),
            tuple(simple_slots),
            complex_effects,
            args_of,
            set(range(len(names))) <= set(arg_slots),
            not consts and arg_slots == list(range(len(names))),
            fixed_cost,
        )

    def instantiate_actions(self) -> list[GroundOperator]:
        self.effect_plans: dict[
            tuple[int, int], tuple[Rule, tuple[Step, ...], list[tuple[str, int]]]
        ] = {}
        ops: list[GroundOperator] = []
        seen: set[tuple[object, ...]] = set()
        trivial = [(frozenset[int](), frozenset[int]())]
        name_count: dict[str, int] = {}
        for act in self.task.actions:
            name_count[act.name] = name_count.get(act.name, 0) + 1
        # Operators of a plain action are a function of its reachable bindings and of
        # the fact numbering: reuse them when both are as in an earlier grounding of
        # the same schema (a chain of sub-problems often has the same reachable facts).
        facts = tuple(self.facts)
        n_facts = len(facts)
        schemas = self.task.actions
        for k, act in enumerate(schemas):
            poll()
            bindings = self.engine.rel.get(self.act_pred[k], set())
            cached = _ops_cache.get(id(act))
            if (
                cached is not None
                and cached.act is act
                and cached.actions is schemas
                and len(self.facts) == n_facts
                and (cached.facts is facts or cached.facts == facts)
                and cached.bindings == bindings
            ):
                ops.extend(cached.ops)
                facts = cached.facts  # later comparisons are identity checks
                continue
            plan = self._action_plan(act)
            if (
                not plan.checks
                and not plan.residual
                and not plan.complex_effects
                and plan.fixed_cost is not None
            ):
                dedupe = name_count[act.name] > 1 or not plan.args_injective
                first = len(ops)
                self._instantiate_simple(
                    act.name, plan, sorted(bindings), plan.fixed_cost, dedupe, ops, seen
                )
                if (
                    not dedupe
                    and len(self.facts) == n_facts
                    and len(ops) - first <= OPS_CACHE_MAX_OPERATORS
                ):
                    make_room(_ops_cache, OPS_CACHE_SIZE)
                    _ops_cache[id(act)] = _CachedOps(
                        schemas, act, facts, frozenset(bindings), tuple(ops[first:])
                    )
                continue
            names = plan.names
            consts = plan.consts
            checks = plan.checks
            fluents = plan.fluents
            residual = plan.residual
            simple = plan.simple
            complex_effects = plan.complex_effects
            args_of = plan.args_of
            fixed_cost = plan.fixed_cost
            need_binding = bool(residual or complex_effects or fixed_cost is None)
            for count, tup in enumerate(sorted(self.engine.rel.get(self.act_pred[k], ()))):
                if not count & 4095:
                    poll()
                ext = tup + consts if consts else tup
                ok = True
                for kind, get, positive, rel in checks:
                    vals = get(ext)
                    if kind == 1:
                        if (vals in rel) != positive:
                            ok = False
                            break
                    elif (vals[0] == vals[1]) != positive:
                        ok = False
                        break
                if not ok:
                    continue
                pos: set[int] = set()
                neg: set[int] = set()
                for of_pred, get, positive in fluents:
                    i = of_pred.get(get(ext))
                    if i is None:
                        if positive:
                            ok = False
                            break
                    elif positive:
                        pos.add(i)
                    else:
                        neg.add(i)
                if not ok or pos & neg:
                    continue
                b: dict[str, str] = dict(zip(names, tup)) if need_binding else {}
                if residual:
                    pre_clauses = self.clauses(self.geval(And(tuple(residual)), b))
                    if not pre_clauses:
                        continue
                else:
                    pre_clauses = trivial
                add: set[int] = set()
                dele: set[int] = set()
                conds: dict[tuple[frozenset[int], frozenset[int]], tuple[set[int], set[int]]] = {}
                for of_pred, get, is_add in simple:
                    fid = of_pred.get(get(ext))
                    if fid is not None:
                        (add if is_add else dele).add(fid)
                    elif is_add:
                        raise GroundingError(
                            f"internal error: add effect of {act.name!r} not reachable"
                        )
                for eff in complex_effects:
                    self._complex_effect(k, eff, act, b, add, dele, conds)
                cost = self.cost(act, b) if fixed_cost is None else fixed_cost
                args = args_of(ext)
                if not conds and pre_clauses is trivial:
                    # Fast path of make_operator: no conditional effects, one clause.
                    dele -= add
                    add -= pos
                    dele -= neg
                    if not add and not dele:
                        continue
                    t_pre = tuple(sorted(pos))
                    t_neg = tuple(sorted(neg))
                    t_add = tuple(sorted(add))
                    t_del = tuple(sorted(dele))
                    key: tuple[object, ...] = (
                        act.name,
                        args,
                        t_pre,
                        t_neg,
                        t_add,
                        t_del,
                        cost,
                        (),
                    )
                    if key not in seen:
                        seen.add(key)
                        ops.append(
                            _new_ground_operator(act.name, args, t_pre, t_neg, t_add, t_del, cost)
                        )
                    continue
                for cp, cn in pre_clauses:
                    op: GroundOperator | None = self.make_operator(
                        act.name, args, pos | cp, neg | cn, add, dele, conds, cost
                    )
                    if op is None:
                        continue
                    key = (
                        op.action,
                        op.args,
                        op.pre,
                        op.pre_neg,
                        op.add,
                        op.delete,
                        op.cost,
                        op.cond_effects,
                    )
                    if key in seen:
                        continue
                    seen.add(key)
                    ops.append(op)
        ops.sort(key=operator.attrgetter("action", "args"))
        return ops

    def _instantiate_simple(
        self,
        name: str,
        plan: _ActionPlan,
        bindings: list[tuple[str, ...]],
        cost: int,
        dedupe: bool,
        ops: list[GroundOperator],
        seen: set[tuple[object, ...]],
    ) -> None:
        """Operators of an action with only fluent literals and plain effects, column-wise.

        Does what the general loop of :meth:`instantiate_actions` does for such
        an action, but looks the fact ids of every literal up for all bindings
        at once.  ``dedupe`` is False when no other action can build an equal
        operator (unique name, arguments determine the binding).
        """
        exts = [t + plan.consts for t in bindings] if plan.consts else bindings
        n = len(exts)
        # Columns of fact ids (None for an unreachable atom) with their predicates.
        pos_lits: list[tuple[str, list[Any]]] = []
        neg_lits: list[tuple[str, list[Any]]] = []
        for (of_pred, _, positive), pred, slots in zip(
            plan.fluents, plan.fluent_preds, plan.fluent_slots
        ):
            col = list(map(of_pred.get, _keys(slots, exts)))
            (pos_lits if positive else neg_lits).append((pred, col))
        add_lits: list[tuple[str, list[Any]]] = []
        del_lits: list[tuple[str, list[Any]]] = []
        for (of_pred, _, is_add), pred, slots in zip(
            plan.simple, plan.simple_preds, plan.simple_slots
        ):
            col = list(map(of_pred.get, _keys(slots, exts)))
            (add_lits if is_add else del_lits).append((pred, col))
        empty: list[tuple[Any, ...]] = [()] * n
        groups = (pos_lits, neg_lits, add_lits, del_lits)
        if len(self.facts) == self.n_assigned and all(
            len({p for p, _ in g}) == len(g) for g in groups
        ):
            args_col: Iterable[tuple[str, ...]] = (
                exts if plan.args_are_binding else map(plan.args_of, exts)
            )
            self._instantiate_ordered(name, exts, args_col, groups, cost, dedupe, ops, seen)
            return
        pos_cols = [c for _, c in pos_lits]
        neg_cols = [c for _, c in neg_lits]
        add_cols = [c for _, c in add_lits]
        del_cols = [c for _, c in del_lits]

        def rows(cols: list[list[Any]]) -> Iterable[tuple[Any, ...]]:
            return zip(*cols) if cols else empty

        for args, prow, nrow, arow, drow in zip(
            map(plan.args_of, exts), rows(pos_cols), rows(neg_cols), rows(add_cols), rows(del_cols)
        ):
            if None in prow:
                continue
            pos: set[int] = set(prow)
            neg: set[int] = set(nrow)
            neg.discard(None)
            if not pos.isdisjoint(neg):
                continue
            if None in arow:
                raise GroundingError(f"internal error: add effect of {name!r} not reachable")
            add: set[int] = set(arow)
            dele: set[int] = set(drow)
            dele.discard(None)
            dele -= add
            add -= pos
            dele -= neg
            if not add and not dele:
                continue
            t_pre: tuple[int, ...] = tuple(sorted(pos))
            t_neg: tuple[int, ...] = tuple(sorted(neg))
            t_add: tuple[int, ...] = tuple(sorted(add))
            t_del: tuple[int, ...] = tuple(sorted(dele))
            if dedupe:
                key = (name, args, t_pre, t_neg, t_add, t_del, cost, ())
                if key in seen:
                    continue
                seen.add(key)
            ops.append(_new_ground_operator(name, args, t_pre, t_neg, t_add, t_del, cost))

    @staticmethod
    def _instantiate_ordered(
        name: str,
        exts: list[tuple[str, ...]],
        args_col: Iterable[tuple[str, ...]],
        groups: tuple[list[tuple[str, list[Any]]], ...],
        cost: int,
        dedupe: bool,
        ops: list[GroundOperator],
        seen: set[tuple[object, ...]],
    ) -> None:
        """:meth:`_instantiate_simple` when no predicate occurs twice in a literal group.

        Fact ids are numbered in (predicate, arguments) order, so the ids of
        literals of distinct predicates sort like the predicate names: with the
        columns of each group ordered by predicate, every row is already sorted
        and duplicate-free, and only literals of one predicate in two groups
        can hold the same fact.  Such overlaps are found with the rows' fact
        masks (an id is in a row exactly when its bit is in the row's mask),
        and only then are the rows filtered entry by entry.
        """
        pos_l, neg_l, add_l, del_l = (sorted(g, key=lambda lit: lit[0]) for g in groups)

        def partner(pred: str, other: list[tuple[str, list[Any]]]) -> int:
            for i, (p, _) in enumerate(other):
                if p == pred:
                    return i
            return -1

        del_vs = [(partner(p, add_l), partner(p, neg_l)) for p, _ in del_l]
        del_partners = any(a >= 0 or g >= 0 for a, g in del_vs)
        n = len(exts)
        empty: list[tuple[Any, ...]] = [()] * n

        def rows(cols: list[tuple[str, list[Any]]]) -> Iterable[tuple[Any, ...]]:
            return zip(*[c for _, c in cols]) if cols else empty

        # Per add entry: keep it unless it is the required fact of its predicate.
        keep_add: list[Iterable[bool]] = []
        for p, col in add_l:
            i = partner(p, pos_l)
            keep_add.append(
                map(operator.ne, col, pos_l[i][1]) if i >= 0 else itertools.repeat(True)
            )
        keep_rows: Iterable[tuple[bool, ...]] = zip(*keep_add) if keep_add else empty

        # The operator masks, column-wise: with fact ids unique per atom, a fact id
        # is in another group exactly when it equals that group's entry of the same
        # predicate, so the filtered tuples below have the masks
        # add = A & ~P and delete = D & ~(A | N) (P, N, A, D: the rows' full masks).
        for args, prow, nrow, arow, drow, pm, nm, am, dm, keep in zip(
            args_col,
            rows(pos_l),
            rows(neg_l),
            rows(add_l),
            rows(del_l),
            _mask_column(pos_l, n),
            _mask_column(neg_l, n),
            _mask_column(add_l, n),
            _mask_column(del_l, n),
            keep_rows,
        ):
            if None in prow:
                continue
            if pm & nm:  # a fact both required and forbidden
                continue
            if None in arow:
                raise GroundingError(f"internal error: add effect of {name!r} not reachable")
            # add -= pre (a precondition fact it adds); delete -= add and -= pre_neg.
            t_add: tuple[int, ...] = tuple(itertools.compress(arow, keep)) if am & pm else arow
            if del_partners and dm & (am | nm):
                t_del: tuple[int, ...] = tuple(
                    [
                        v
                        for v, (a, g) in zip(drow, del_vs)
                        if v is not None and (a < 0 or v != arow[a]) and (g < 0 or v != nrow[g])
                    ]
                )
            elif None in drow:
                t_del = tuple([v for v in drow if v is not None])
            else:
                t_del = drow
            if not t_add and not t_del:
                continue
            t_neg: tuple[int, ...] = (
                tuple([v for v in nrow if v is not None]) if None in nrow else nrow
            )
            if dedupe:
                key = (name, args, prow, t_neg, t_add, t_del, cost, ())
                if key in seen:
                    continue
                seen.add(key)
            ops.append(
                _new_ground_operator_masked(
                    name, args, prow, t_neg, t_add, t_del, cost, pm, nm, am & ~pm, dm & ~(am | nm)
                )
            )

    def _complex_effect(
        self,
        k: int,
        eff: SimpleEffect,
        act: NormalAction,
        b: dict[str, str],
        add: set[int],
        dele: set[int],
        conds: dict[tuple[frozenset[int], frozenset[int]], tuple[set[int], set[int]]],
    ) -> None:
        """Ground a quantified or conditional effect of ``act`` under binding ``b``."""
        lit = eff.literal
        atom = lit if isinstance(lit, Atom) else lit.arg
        assert isinstance(atom, Atom)
        cparts = _parts(eff.condition)
        for eb in self.effect_bindings(k, eff, act, b):
            cres = self.conjunction(cparts, eb)
            if cres is None:
                continue
            cpos, cneg, cresid = cres
            if cresid:
                cclauses = self.clauses(self.geval(And(tuple(cresid)), eb))
                cclauses = [(frozenset(cpos | p), frozenset(cneg | n)) for p, n in cclauses]
            else:
                cclauses = [(frozenset(cpos), frozenset(cneg))]
            fid = self.ids.get((atom.predicate, tuple([eb.get(t, t) for t in atom.args])))
            if fid is None:
                if isinstance(lit, Atom):
                    raise GroundingError(
                        f"internal error: add effect of {act.name!r} not reachable"
                    )
                continue
            for cp, cn in cclauses:
                if cp & cn:
                    continue
                if not cp and not cn:
                    (add if isinstance(lit, Atom) else dele).add(fid)
                else:
                    entry = conds.setdefault((frozenset(cp), frozenset(cn)), (set(), set()))
                    entry[0 if isinstance(lit, Atom) else 1].add(fid)

    @staticmethod
    def make_operator(
        action: str,
        args: tuple[str, ...],
        pre: set[int] | frozenset[int],
        pre_neg: set[int] | frozenset[int],
        add: set[int],
        dele: set[int],
        conds: Mapping[tuple[frozenset[int], frozenset[int]], tuple[set[int], set[int]]],
        cost: int,
    ) -> GroundOperator | None:
        if pre & pre_neg:
            return None
        add = set(add)
        dele = set(dele)
        ces: list[tuple[tuple[int, ...], tuple[int, ...], set[int], set[int]]] = []
        for (cp, cn), (c_add, c_del) in conds.items():
            if cp & pre_neg or cn & pre:
                continue  # never fires
            cp2 = cp - pre
            cn2 = cn - pre_neg
            if not cp2 and not cn2:
                add |= c_add
                dele |= c_del
                continue
            ces.append((tuple(sorted(cp2)), tuple(sorted(cn2)), c_add, c_del))
        # Drop no-op effects: a delete of an added fact (add wins), an add of a
        # precondition fact no conditional effect deletes, a delete of a fact
        # that must be false.
        dele -= add
        ce_deleted: set[int] = set()
        for ce in ces:
            ce_deleted.update(ce[3])
        add -= {a for a in add if a in pre and a not in ce_deleted}
        dele -= set(pre_neg)
        deleted_somewhere = dele | ce_deleted
        final_ces = []
        for cond, cond_neg, c_add, c_del in ces:
            cadd = tuple(
                sorted(
                    a
                    for a in c_add
                    if a not in add and not (a in pre and a not in deleted_somewhere)
                )
            )
            cdel = tuple(sorted(d for d in c_del if d not in add and d not in pre_neg))
            if not cadd and not cdel:
                continue
            final_ces.append(GroundConditionalEffect(cond, cond_neg, cadd, cdel))
        if not add and not dele and not final_ces:
            return None
        final_ces.sort(key=lambda c: (c.cond, c.cond_neg, c.add, c.delete))
        return GroundOperator(
            action,
            args,
            tuple(sorted(pre)),
            tuple(sorted(pre_neg)),
            tuple(sorted(add)),
            tuple(sorted(dele)),
            cost,
            tuple(final_ces),
        )

    def instantiate_axioms(self) -> list[GroundAxiom]:
        axioms: list[GroundAxiom] = []
        for k, ax in enumerate(self.task.axioms):
            poll()
            names = [p.name for p in ax.params]
            parts = _parts(ax.body)
            for tup in sorted(self.engine.rel.get(self.ax_pred[k], ())):
                b = dict(zip(names, tup))
                res = self.conjunction(parts, b)
                if res is None:
                    continue
                pos, neg, residual = res
                head = self.fact_ids[Atom(ax.predicate, tuple(b.get(t, t) for t in ax.head))]
                layer = self.strata[ax.predicate]
                clauses = (
                    self.clauses(self.geval(And(tuple(residual)), b))
                    if residual
                    else [(frozenset(), frozenset())]
                )
                for cp, cn in clauses:
                    p2, n2 = pos | cp, neg | cn
                    if p2 & n2:
                        continue
                    axioms.append(GroundAxiom(head, tuple(sorted(p2)), tuple(sorted(n2)), layer))
        for extra in self.extra_axioms:
            axioms.append(
                GroundAxiom(extra.head, extra.body, extra.body_neg, self.layer_of[extra.head])
            )
        return list(dict.fromkeys(axioms))


def _without_mutex_preconditions(
    norm: NormalTask,
    facts: Sequence[Atom],
    ops: list[GroundOperator],
    axioms: Sequence[GroundAxiom],
    initial: Iterable[int],
) -> list[GroundOperator]:
    """``ops`` without the operators that no reachable state can apply.

    First those with two preconditions in one mutex group (see
    :mod:`delta.planning._invariants`), then those that relaxed
    reachability no longer reaches without them.
    """
    invariants, actions = pruning_invariants(norm)
    if not invariants:
        return ops
    groups = mutex_groups(invariants, norm.init)
    checked = [i for i, op in enumerate(ops) if op.action in actions]
    hits = inapplicable_operators(groups, facts, [ops[i].pre for i in checked])
    dropped = [checked[j] for j in hits]
    if not dropped:
        return ops
    gone = set(dropped)
    kept = [op for i, op in enumerate(ops) if i not in gone]
    reach = relaxed_reachable(len(facts), initial, kept, axioms)
    return [op for op, ok in zip(kept, reach, strict=True) if ok]


def clear_cache() -> None:
    """Empty the bounded caches that let :func:`ground` reuse domain-level work.

    :func:`ground` keeps the normalised action schemas of the last few
    (domain, objects, static facts) combinations, so that a chain of
    sub-problems over one domain normalises the domain once.  Results never
    depend on the caches; this is for cold-start measurements and to free
    memory.
    """
    _clear_normalize_cache()
    _clear_invariant_cache()
    _rules_cache.clear()
    _plan_cache.clear()
    _ops_cache.clear()


def ground(domain: Domain, problem: Problem) -> GroundTask:
    """Ground ``problem`` over ``domain`` into a :class:`GroundTask` by relaxed reachability.

    Operators that no reachable state can apply (two preconditions in one
    mutex group, see :mod:`delta.planning._invariants`) are dropped.

    Raises :class:`~delta.errors.GroundingError` for a task that cannot be
    grounded (e.g. an action cost without a value) and
    :class:`~delta.errors.UnsupportedFeatureError` for unsupported features
    (non-stratifiable axioms, numeric effects other than ``total-cost``).
    The result's :attr:`GroundTask.stats` holds timings and counts.  Under
    an active :class:`~delta.planning.limits.Budget` the long loops check
    its limits and raise :class:`~delta.planning.limits.LimitReached`.
    """
    t0 = time.perf_counter()
    norm = normalize(domain, problem)
    poll()
    t1 = time.perf_counter()
    g = _Grounder(norm)
    g.build_rules()
    g.engine.run()
    poll()
    t2 = time.perf_counter()
    g.assign_facts()
    relaxed = sum(len(g.engine.rel.get(p, ())) for p in g.act_pred)
    ops = g.instantiate_actions()
    axioms = g.instantiate_axioms()
    # Goal
    goal: list[int] = []
    goal_neg: list[int] = []
    initial_extra: list[int] = []
    for p in _parts(norm.goal):
        positive = isinstance(p, Atom)
        atom = p.arg if isinstance(p, Not) else p
        if not isinstance(atom, Atom) or not is_literal(p):
            raise GroundingError(f"internal error: goal part {p!r} is not a literal")
        v = g.literal(atom.predicate, atom.args, positive)
        if v is True:
            continue
        if v is False:
            # Unsatisfiable goal literal: keep its atom as a fact that never changes.
            fid = g.new_fact(Atom(g.pred_name(atom.predicate), atom.args))
            if positive:
                goal.append(fid)
            else:
                initial_extra.append(fid)
                goal_neg.append(fid)
            continue
        assert isinstance(v, tuple)
        (goal if v[2] else goal_neg).append(v[1])
    derived_ids = sorted(i for i, a in enumerate(g.facts) if a.predicate in norm.derived)
    derived_ids += sorted(g.layer_of.keys() - set(derived_ids))
    # g.ids holds the fact ids of g.fact_ids by (predicate, arguments), cheaper to hash.
    init_ids = [
        i
        for a in norm.init
        if (i := g.ids.get((a.predicate, a.args))) is not None and a.predicate not in norm.derived
    ]
    initial = 0
    for i in itertools.chain(init_ids, initial_extra):
        initial |= 1 << i
    n_ops = len(ops)
    ops = _without_mutex_preconditions(
        norm, g.facts, ops, axioms, itertools.chain(init_ids, initial_extra)
    )
    t3 = time.perf_counter()
    stats = GroundingStats(
        time=t3 - t0,
        normalize_time=t1 - t0,
        reachability_time=t2 - t1,
        instantiate_time=t3 - t2,
        facts=len(g.facts),
        operators=len(ops),
        axioms=len(axioms),
        relaxed_reachable_actions=relaxed,
        mutex_pruned_operators=n_ops - len(ops),
    )
    task = GroundTask(
        name=problem.name,
        domain_name=domain.name,
        facts=tuple(g.facts),
        initial=initial,
        goal=tuple(sorted(set(goal))),
        goal_neg=tuple(sorted(set(goal_neg))),
        operators=tuple(ops),
        axioms=tuple(axioms),
        derived=tuple(sorted(derived_ids)),
        has_action_costs=norm.uses_costs,
        stats=stats,
    )
    task.initial = task.close(task.initial)
    return task
