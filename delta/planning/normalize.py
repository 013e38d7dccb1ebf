"""Normalisation of a lifted task before grounding: a list of named pure passes.

:func:`normalize` turns a :class:`~delta.pddl.Domain` and
:class:`~delta.pddl.Problem` into a :class:`NormalTask` and then runs
:data:`PASSES` in order.  Every pass is a pure function
``NormalTask -> NormalTask`` (the model is immutable, passes build new
objects).  After the last pass:

* every precondition, effect condition and axiom body is an :class:`And`
  whose parts are *literals* (``Atom`` or ``Not(Atom)``) or *residual*
  sub-formulas (quantified or disjunctive parts that were not split because
  the disjunctive normal form would grow too large); residuals are evaluated
  per ground instance by the grounder;
* existential variables of preconditions are extra schema parameters (only
  :attr:`NormalAction.args` are printed in plans);
* disjunctions are split: one :class:`NormalAction` per DNF clause, all with
  the lifted action's name;
* typed variables carry type literals ``(%type:t ?v)``, static unary
  relations built by the grounder; positive equalities are substituted away;
* ground atoms of static predicates and ground (in)equalities are evaluated;
* a goal that is not a conjunction of ground literals becomes an artificial
  zero-cost action ``__goal`` adding the fact ``(__goal-achieved)``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, replace

from delta.errors import GroundingError, UnsupportedFeatureError
from delta.pddl.model import (
    Action,
    And,
    Atom,
    Domain,
    Effect,
    EffectAnd,
    Exists,
    Forall,
    ForallEffect,
    Formula,
    FunctionTerm,
    Imply,
    Increase,
    Not,
    Or,
    Parameter,
    Problem,
    When,
    is_variable,
)
from delta.planning._datalog import make_room

__all__ = [
    "GOAL_ACTION",
    "GOAL_FACT",
    "PASSES",
    "TYPE_PREFIX",
    "NormalAction",
    "NormalAxiom",
    "NormalTask",
    "SimpleEffect",
    "normalize",
    "type_predicate",
]

#: Name of the artificial goal action(s); plans drop actions whose name starts with ``__``.
GOAL_ACTION = "__goal"
#: The artificial fact added by :data:`GOAL_ACTION`.
GOAL_FACT = Atom("__goal-achieved")
#: Prefix of the static type relations ``(%type:robot ?r)``.
TYPE_PREFIX = "%type:"
#: Largest number of DNF clauses a formula is split into before parts are kept as residuals.
DNF_LIMIT = 32

TRUE: Formula = And(())
FALSE: Formula = Or(())

CostTerm = int | float | FunctionTerm


def type_predicate(types: tuple[str, ...]) -> str:
    """The static relation name of a (possibly ``either``) type."""
    return TYPE_PREFIX + "|".join(sorted(set(types)))


@dataclass(frozen=True, slots=True)
class SimpleEffect:
    """One effect literal: ``forall vars: when condition: literal``.

    ``literal`` is an add (``Atom``) or a delete (``Not(Atom)``).
    """

    vars: tuple[Parameter, ...]
    condition: Formula
    literal: Atom | Not


@dataclass(frozen=True, slots=True)
class NormalAction:
    """An action schema (or one DNF clause of it) ready for grounding.

    ``params`` are all variables of the schema (the lifted parameters followed
    by existential ones); ``args`` are the terms printed in the plan step.
    """

    name: str
    params: tuple[Parameter, ...]
    args: tuple[str, ...]
    precondition: Formula
    effects: tuple[SimpleEffect, ...]
    costs: tuple[CostTerm, ...] = ()


@dataclass(frozen=True, slots=True)
class NormalAxiom:
    """A derived-predicate rule (or one DNF clause of it): ``predicate(head) :- body``."""

    predicate: str
    params: tuple[Parameter, ...]
    head: tuple[str, ...]
    body: Formula


@dataclass(frozen=True, slots=True)
class NormalTask:
    """The normalised lifted task.  See the module docstring."""

    name: str
    domain_name: str
    objects: tuple[tuple[str, tuple[str, ...]], ...]
    type_parents: tuple[tuple[str, str], ...]
    predicates: frozenset[str]
    static: frozenset[str]
    derived: frozenset[str]
    init: frozenset[Atom]
    numeric_init: tuple[tuple[FunctionTerm, int | float], ...]
    actions: tuple[NormalAction, ...]
    axioms: tuple[NormalAxiom, ...]
    goal: Formula
    uses_costs: bool

    def objects_of(self, types: tuple[str, ...]) -> tuple[str, ...]:
        """Objects (and constants) of any of ``types``, in declaration order.

        A type may have several parents (one ``type_parents`` pair each); an
        object is of a type if the type is among the ancestors of its own.
        """
        parents: dict[str, list[str]] = {}
        for t, p in self.type_parents:
            parents.setdefault(t, []).append(p)
        wanted = set(types)
        if "object" in wanted:
            return tuple(name for name, _ in self.objects)
        is_wanted: dict[str, bool] = {}  # declared type -> it or an ancestor is wanted
        out = []
        for name, otypes in self.objects:
            for t in otypes:
                hit = is_wanted.get(t)
                if hit is None:
                    seen = {t}
                    todo = [t]
                    hit = False
                    while todo:
                        cur = todo.pop()
                        if cur in wanted:
                            hit = True
                            break
                        for p in parents.get(cur, ()):
                            if p not in seen:
                                seen.add(p)
                                todo.append(p)
                    is_wanted[t] = hit
                if hit:
                    out.append(name)
                    break
        return tuple(out)


# ---------------------------------------------------------------------------
# Building the NormalTask


def _flatten_effect(
    action: Action,
    eff: Effect,
    vars: tuple[Parameter, ...],
    conds: tuple[Formula, ...],
    out: list[SimpleEffect],
    costs: list[CostTerm],
) -> None:
    if isinstance(eff, EffectAnd):
        for p in eff.parts:
            _flatten_effect(action, p, vars, conds, out, costs)
    elif isinstance(eff, ForallEffect):
        _flatten_effect(action, eff.effect, vars + eff.params, conds, out, costs)
    elif isinstance(eff, When):
        _flatten_effect(action, eff.effect, vars, (*conds, eff.condition), out, costs)
    elif isinstance(eff, Atom):
        out.append(SimpleEffect(vars, And(conds) if conds else TRUE, eff))
    elif isinstance(eff, Not):
        if not isinstance(eff.arg, Atom):
            raise GroundingError(f"action {action.name!r}: a delete effect must be (not (atom))")
        out.append(SimpleEffect(vars, And(conds) if conds else TRUE, eff))
    elif isinstance(eff, Increase):
        if eff.fluent.name != "total-cost" or eff.fluent.args:
            raise UnsupportedFeatureError(
                f"action {action.name!r}: numeric effect on {eff.fluent} is not supported "
                "(only (increase (total-cost) ...))"
            )
        if vars or conds:
            raise UnsupportedFeatureError(
                f"action {action.name!r}: conditional or quantified action costs are not supported"
            )
        costs.append(eff.amount)
    else:  # pragma: no cover - exhaustive over the model
        raise GroundingError(f"action {action.name!r}: unknown effect {eff!r}")


def _effect_predicates(eff: Effect) -> Iterator[str]:
    if isinstance(eff, EffectAnd):
        for p in eff.parts:
            yield from _effect_predicates(p)
    elif isinstance(eff, ForallEffect | When):
        yield from _effect_predicates(eff.effect)
    elif isinstance(eff, Atom):
        yield eff.predicate
    elif isinstance(eff, Not) and isinstance(eff.arg, Atom):
        yield eff.arg.predicate


def _from_pddl(domain: Domain, problem: Problem) -> NormalTask:
    objects: dict[str, tuple[str, ...]] = {}
    for o in (*domain.constants, *problem.objects):
        if o.name in objects and objects[o.name] != o.types:
            objects[o.name] = tuple(dict.fromkeys(objects[o.name] + o.types))
        else:
            objects[o.name] = o.types
    actions = []
    uses_costs = domain.uses_action_costs
    for a in domain.actions:
        effs: list[SimpleEffect] = []
        costs: list[CostTerm] = []
        _flatten_effect(a, a.effect, (), (), effs, costs)
        if costs:
            uses_costs = True
        actions.append(
            NormalAction(
                a.name,
                a.params,
                tuple(p.name for p in a.params),
                a.precondition,
                tuple(effs),
                tuple(costs),
            )
        )
    # The predicates of the effect literals (what _effect_predicates yields).
    fluent: set[str] = set()
    for na in actions:
        for e in na.effects:
            lit = e.literal
            atom = lit if isinstance(lit, Atom) else lit.arg
            assert isinstance(atom, Atom)
            fluent.add(atom.predicate)
    derived = {ax.predicate for ax in domain.axioms}
    preds = {p.name for p in domain.predicates} | derived
    static = frozenset(p for p in preds if p not in fluent and p not in derived)
    axioms = tuple(
        NormalAxiom(ax.predicate, ax.params, tuple(p.name for p in ax.params), ax.body)
        for ax in domain.axioms
    )
    if problem.metric is not None and problem.metric.direction == "maximize":
        raise UnsupportedFeatureError("(:metric maximize ...) is not supported")
    return NormalTask(
        name=problem.name,
        domain_name=domain.name,
        objects=tuple(objects.items()),
        type_parents=tuple((t.name, t.parent) for t in domain.types),
        predicates=frozenset(preds),
        static=static,
        derived=frozenset(derived),
        init=frozenset(problem.init),
        numeric_init=tuple((n.fluent, n.value) for n in problem.numeric_init),
        actions=tuple(actions),
        axioms=axioms,
        goal=problem.goal,
        uses_costs=uses_costs,
    )


# ---------------------------------------------------------------------------
# Formula helpers


def _is_true(f: Formula) -> bool:
    """True for the empty conjunction (the condition of most effects)."""
    return isinstance(f, And) and not f.parts


def _map_formulas(task: NormalTask, fn: Callable[[Formula], Formula]) -> NormalTask:
    """Apply ``fn`` to every precondition, effect condition, axiom body and the goal.

    ``fn`` must map the empty conjunction (true) to itself: effect conditions
    that are true are kept without calling it.
    """
    actions = []
    for a in task.actions:
        pre = fn(a.precondition)
        effects = []
        changed = pre is not a.precondition
        for e in a.effects:
            if _is_true(e.condition):
                effects.append(e)
                continue
            c = fn(e.condition)
            if c is not e.condition:
                e = SimpleEffect(e.vars, c, e.literal)
                changed = True
            effects.append(e)
        if changed:
            a = NormalAction(a.name, a.params, a.args, pre, tuple(effects), a.costs)
        actions.append(a)
    axioms = []
    for x in task.axioms:
        body = fn(x.body)
        axioms.append(x if body is x.body else NormalAxiom(x.predicate, x.params, x.head, body))
    return replace(task, actions=tuple(actions), axioms=tuple(axioms), goal=fn(task.goal))


def _same(new: tuple[object, ...], old: tuple[object, ...]) -> bool:
    """True if every element of ``new`` is the very object of ``old`` at its position."""
    for x, y in zip(new, old):  # noqa: SIM110 - a plain loop is faster here
        if x is not y:
            return False
    return True


def _already_flat(parts: tuple[Formula, ...], same: type[And | Or], dual: type[And | Or]) -> bool:
    """True if ``_conj(parts)`` (``same=And, dual=Or``) or ``_disj(parts)`` (``same=Or,
    dual=And``) equals the plain junction of ``parts``: nothing to flatten or short-cut."""
    if len(parts) == 1:
        return False
    for p in parts:  # noqa: SIM110 - a plain loop is faster here
        if isinstance(p, same) or (isinstance(p, dual) and not p.parts):
            return False
    return True


def _conj(parts: Iterable[Formula]) -> Formula:
    out: list[Formula] = []
    for p in parts:
        if isinstance(p, And):
            out.extend(p.parts)
        elif isinstance(p, Or) and not p.parts:
            return FALSE
        else:
            out.append(p)
    if len(out) == 1:
        return out[0]
    return And(tuple(out))


def _disj(parts: Iterable[Formula]) -> Formula:
    out: list[Formula] = []
    for p in parts:
        if isinstance(p, Or):
            out.extend(p.parts)
        elif isinstance(p, And) and not p.parts:
            return TRUE
        else:
            out.append(p)
    if len(out) == 1:
        return out[0]
    return Or(tuple(out))


def substitute(f: Formula, sub: Mapping[str, str]) -> Formula:
    """``f`` with free variables replaced by ``sub`` (bound variables are left alone)."""
    if isinstance(f, Atom):
        if any(a in sub for a in f.args):
            return Atom(f.predicate, tuple(sub.get(a, a) for a in f.args))
        return f
    if isinstance(f, Not):
        arg = substitute(f.arg, sub)
        return f if arg is f.arg else Not(arg)
    if isinstance(f, And | Or):
        parts = tuple([substitute(p, sub) for p in f.parts])
        return f if _same(parts, f.parts) else type(f)(parts)
    if isinstance(f, Imply):
        return Imply(substitute(f.antecedent, sub), substitute(f.consequent, sub))
    if isinstance(f, Exists | Forall):
        bound = {p.name for p in f.params}
        inner = {k: v for k, v in sub.items() if k not in bound}
        body = substitute(f.body, inner) if inner else f.body
        return type(f)(f.params, body)
    raise GroundingError(f"unknown formula {f!r}")  # pragma: no cover


def is_literal(f: Formula) -> bool:
    """True for ``Atom`` and ``Not(Atom)``."""
    return isinstance(f, Atom) or (isinstance(f, Not) and isinstance(f.arg, Atom))


# ---------------------------------------------------------------------------
# Passes


def eliminate_imply(task: NormalTask) -> NormalTask:
    """Pass: ``(imply a b)`` becomes ``(or (not a) b)``."""

    def go(f: Formula) -> Formula:
        if isinstance(f, Atom):
            return f
        if isinstance(f, Imply):
            return Or((Not(go(f.antecedent)), go(f.consequent)))
        if isinstance(f, Not):
            arg = go(f.arg)
            return f if arg is f.arg else Not(arg)
        if isinstance(f, And | Or):
            parts = tuple([go(p) for p in f.parts])
            return f if _same(parts, f.parts) else type(f)(parts)
        if isinstance(f, Exists | Forall):
            body = go(f.body)
            return f if body is f.body else type(f)(f.params, body)
        return f

    return _map_formulas(task, go)


def _nnf(f: Formula, neg: bool) -> Formula:
    if isinstance(f, Atom):
        return Not(f) if neg else f
    if isinstance(f, Not):
        return _nnf(f.arg, not neg)
    if isinstance(f, And):
        parts = tuple([_nnf(p, neg) for p in f.parts])
        if neg:
            return _disj(parts)
        return f if _same(parts, f.parts) and _already_flat(parts, And, Or) else _conj(parts)
    if isinstance(f, Or):
        parts = tuple([_nnf(p, neg) for p in f.parts])
        if neg:
            return _conj(parts)
        return f if _same(parts, f.parts) and _already_flat(parts, Or, And) else _disj(parts)
    if isinstance(f, Exists):
        body = _nnf(f.body, neg)
        if neg:
            return Forall(f.params, body)
        return f if body is f.body else Exists(f.params, body)
    if isinstance(f, Forall):
        body = _nnf(f.body, neg)
        if neg:
            return Exists(f.params, body)
        return f if body is f.body else Forall(f.params, body)
    if isinstance(f, Imply):
        return _nnf(Or((Not(f.antecedent), f.consequent)), neg)
    raise GroundingError(f"unknown formula {f!r}")  # pragma: no cover


def negation_normal_form(task: NormalTask) -> NormalTask:
    """Pass: push negations down to atoms; flatten nested conjunctions/disjunctions."""
    return _map_formulas(task, lambda f: _nnf(f, False))


def _static_simplifier(task: NormalTask) -> Callable[[Formula], Formula]:
    init = task.init
    static = task.static
    type_members: dict[str, frozenset[str]] = {}

    def members(pred: str) -> frozenset[str]:
        if pred not in type_members:
            types = tuple(pred[len(TYPE_PREFIX) :].split("|"))
            type_members[pred] = frozenset(task.objects_of(types))
        return type_members[pred]

    def go(f: Formula) -> Formula:
        if isinstance(f, Atom):
            for a in f.args:
                if a[:1] == "?":  # is_variable(a), inlined: this runs for every atom
                    return f
            if f.predicate == "=":
                return TRUE if f.args[0] == f.args[1] else FALSE
            if f.predicate.startswith(TYPE_PREFIX):
                return TRUE if f.args[0] in members(f.predicate) else FALSE
            if f.predicate in static:
                return TRUE if f in init else FALSE
            return f
        if isinstance(f, Not):
            inner = go(f.arg)
            if inner is f.arg and isinstance(inner, Atom):
                return f
            if inner == TRUE:
                return FALSE
            if inner == FALSE:
                return TRUE
            return Not(inner)
        if isinstance(f, And):
            parts = tuple([go(p) for p in f.parts])
            return f if _same(parts, f.parts) and _already_flat(parts, And, Or) else _conj(parts)
        if isinstance(f, Or):
            parts = tuple([go(p) for p in f.parts])
            return f if _same(parts, f.parts) and _already_flat(parts, Or, And) else _disj(parts)
        if isinstance(f, Exists | Forall):
            body = go(f.body)
            if body in (TRUE, FALSE):
                # The quantifier is vacuous unless its type is empty.
                empty = any(not task.objects_of(p.types) for p in f.params)
                if empty:
                    return TRUE if isinstance(f, Forall) else FALSE
                return body
            return f if body is f.body else type(f)(f.params, body)
        return f

    return go


def simplify_static(task: NormalTask) -> NormalTask:
    """Pass: evaluate ground static atoms, ground (in)equalities and ground type literals.

    Actions and axioms whose condition becomes false are dropped, as are
    effects whose condition becomes false.
    """
    go = _static_simplifier(task)
    actions = []
    for a in task.actions:
        pre = go(a.precondition)
        if pre == FALSE:
            continue
        effects = []
        changed = pre is not a.precondition
        for e in a.effects:
            c = e.condition if _is_true(e.condition) else go(e.condition)
            if c is e.condition:
                effects.append(e)
            elif c != FALSE:
                effects.append(SimpleEffect(e.vars, c, e.literal))
                changed = True
            else:
                changed = True
        if changed:
            a = NormalAction(a.name, a.params, a.args, pre, tuple(effects), a.costs)
        actions.append(a)
    axioms = []
    for x in task.axioms:
        body = go(x.body)
        if body is x.body:
            axioms.append(x)
        elif body != FALSE:
            axioms.append(NormalAxiom(x.predicate, x.params, x.head, body))
    return replace(task, actions=tuple(actions), axioms=tuple(axioms), goal=go(task.goal))


def _ground_goal_literals(goal: Formula) -> bool:
    parts = goal.parts if isinstance(goal, And) else (goal,)
    for p in parts:
        if not is_literal(p):
            return False
        atom = p.arg if isinstance(p, Not) else p
        assert isinstance(atom, Atom)
        if any(is_variable(a) for a in atom.args):
            return False
    return True


def compile_goal(task: NormalTask) -> NormalTask:
    """Pass: a goal that is not a conjunction of ground literals becomes a ``__goal`` action."""
    if _ground_goal_literals(task.goal):
        return task
    goal_action = NormalAction(
        GOAL_ACTION, (), (), task.goal, (SimpleEffect((), TRUE, GOAL_FACT),), (0,)
    )
    return replace(task, actions=(*task.actions, goal_action), goal=GOAL_FACT)


def standardize_apart(task: NormalTask) -> NormalTask:
    """Pass: rename every quantified variable to a fresh name (``?x@3``)."""
    counter = itertools.count(1)

    def fresh(p: Parameter) -> Parameter:
        base = p.name.split("@", 1)[0]
        return Parameter(f"{base}@{next(counter)}", p.types)

    def go(f: Formula) -> Formula:
        if isinstance(f, Atom):
            return f
        if isinstance(f, Exists | Forall):
            params = tuple(fresh(p) for p in f.params)
            sub = {o.name: n.name for o, n in zip(f.params, params)}
            return type(f)(params, go(substitute(f.body, sub)))
        if isinstance(f, Not):
            arg = go(f.arg)
            return f if arg is f.arg else Not(arg)
        if isinstance(f, And | Or):
            parts = tuple([go(p) for p in f.parts])
            return f if _same(parts, f.parts) else type(f)(parts)
        return f

    actions = []
    for a in task.actions:
        effects = []
        for e in a.effects:
            if not e.vars:
                c = e.condition if _is_true(e.condition) else go(e.condition)
                effects.append(e if c is e.condition else SimpleEffect(e.vars, c, e.literal))
                continue
            vars = tuple(fresh(p) for p in e.vars)
            sub = {o.name: n.name for o, n in zip(e.vars, vars)}
            lit = e.literal
            atom = lit if isinstance(lit, Atom) else lit.arg
            assert isinstance(atom, Atom)
            new_atom = Atom(atom.predicate, tuple(sub.get(t, t) for t in atom.args))
            effects.append(
                SimpleEffect(
                    vars,
                    go(substitute(e.condition, sub)),
                    new_atom if isinstance(lit, Atom) else Not(new_atom),
                )
            )
        pre = go(a.precondition)
        effects_t = tuple(effects)
        if pre is a.precondition and _same(effects_t, a.effects):
            actions.append(a)  # no quantified variable to rename
        else:
            actions.append(NormalAction(a.name, a.params, a.args, pre, effects_t, a.costs))
    axioms = tuple(NormalAxiom(x.predicate, x.params, x.head, go(x.body)) for x in task.axioms)
    return replace(task, actions=tuple(actions), axioms=axioms, goal=go(task.goal))


_Clause = tuple[tuple[Parameter, ...], tuple[Formula, ...]]


def _dnf(f: Formula, limit: int) -> list[_Clause]:
    """Clauses ``(extra variables, parts)`` whose disjunction is ``f``.

    A part is a literal or a residual formula kept whole because splitting it
    would exceed ``limit`` clauses (or because it is universally quantified).
    """
    if is_literal(f):
        return [((), (f,))]
    if isinstance(f, And):
        if all(is_literal(p) for p in f.parts):
            return [((), f.parts)]
        split = [_dnf(p, limit) for p in f.parts]
        size = 1
        for cs in split:
            size *= len(cs)
        result: list[_Clause] = [((), ())]
        for p, cs in zip(f.parts, split):
            if size > limit and len(cs) > 1:
                # Too many clauses: keep every disjunctive part whole (a residual).
                result = [(e, (*ps, p)) for e, ps in result]
            else:
                result = [(e1 + e2, ps1 + ps2) for e1, ps1 in result for e2, ps2 in cs]
        return result
    if isinstance(f, Or):
        out: list[_Clause] = []
        for p in f.parts:
            out.extend(_dnf(p, limit))
        if len(out) > limit:
            return [((), (f,))]
        return out
    if isinstance(f, Exists):
        return [(f.params + e, ps) for e, ps in _dnf(f.body, limit)]
    return [((), (f,))]


def _and_of(f: Formula, parts: tuple[Formula, ...]) -> Formula:
    """``And(parts)``, reusing ``f`` when it is that very conjunction."""
    if isinstance(f, And) and f.parts is parts:
        return f
    return And(parts)


def split_disjunctions(task: NormalTask) -> NormalTask:
    """Pass: DNF splitting; existential variables become extra parameters.

    An action becomes one :class:`NormalAction` per clause (same name, same
    ``args``), a conditional effect one :class:`SimpleEffect` per clause of its
    condition, an axiom one :class:`NormalAxiom` per clause of its body.
    """
    actions = []
    for a in task.actions:
        effects = []
        for e in a.effects:
            if _is_true(e.condition):  # one clause, the condition itself
                effects.append(e)
                continue
            for extra, parts in _dnf(e.condition, DNF_LIMIT):
                effects.append(SimpleEffect(e.vars + extra, _and_of(e.condition, parts), e.literal))
        effects_t = tuple(effects)
        clauses = _dnf(a.precondition, DNF_LIMIT)
        if (
            len(clauses) == 1
            and not clauses[0][0]
            and isinstance(a.precondition, And)
            and clauses[0][1] is a.precondition.parts
            and _same(effects_t, a.effects)
        ):
            actions.append(a)  # one clause, the action itself
            continue
        for extra, parts in clauses:
            actions.append(
                NormalAction(
                    a.name,
                    a.params + extra,
                    a.args,
                    _and_of(a.precondition, parts),
                    effects_t,
                    a.costs,
                )
            )
    axioms = []
    for x in task.axioms:
        for extra, parts in _dnf(x.body, DNF_LIMIT):
            axioms.append(replace(x, params=x.params + extra, body=And(parts)))
    goal_clauses = _dnf(task.goal, DNF_LIMIT)
    goal = task.goal
    if len(goal_clauses) == 1 and not goal_clauses[0][0]:
        goal = And(goal_clauses[0][1])
    return replace(task, actions=tuple(actions), axioms=tuple(axioms), goal=goal)


def _free_vars(f: Formula) -> set[str]:
    if isinstance(f, Atom):
        return {a for a in f.args if is_variable(a)}
    if isinstance(f, Not):
        return _free_vars(f.arg)
    if isinstance(f, And | Or):
        out: set[str] = set()
        for p in f.parts:
            out |= _free_vars(p)
        return out
    if isinstance(f, Exists | Forall):
        return _free_vars(f.body) - {p.name for p in f.params}
    if isinstance(f, Imply):
        return _free_vars(f.antecedent) | _free_vars(f.consequent)
    return set()  # pragma: no cover


def drop_unused_effect_variables(task: NormalTask) -> NormalTask:
    """Pass: forget ``forall`` effect variables used neither in the literal nor the condition.

    An effect over an unused variable of an empty type never happens and is dropped.
    """
    actions = []
    for a in task.actions:
        effects = []
        for e in a.effects:
            if not e.vars:  # nothing to drop
                effects.append(e)
                continue
            atom = e.literal if isinstance(e.literal, Atom) else e.literal.arg
            assert isinstance(atom, Atom)
            used = set(atom.args) | _free_vars(e.condition)
            unused = [v for v in e.vars if v.name not in used]
            if any(not task.objects_of(v.types) for v in unused):
                continue
            if unused:
                e = SimpleEffect(tuple(v for v in e.vars if v.name in used), e.condition, e.literal)
            effects.append(e)
        if len(effects) == len(a.effects) and all(x is y for x, y in zip(effects, a.effects)):
            actions.append(a)
        else:
            actions.append(
                NormalAction(a.name, a.params, a.args, a.precondition, tuple(effects), a.costs)
            )
    return replace(task, actions=tuple(actions))


def _type_literals(params: Iterable[Parameter]) -> tuple[Formula, ...]:
    return tuple(Atom(type_predicate(p.types), (p.name,)) for p in params)


def _with_parts(f: Formula, extra: tuple[Formula, ...]) -> Formula:
    if isinstance(f, And):
        return And(extra + f.parts) if extra else f
    return And((*extra, f))


def add_type_literals(task: NormalTask) -> NormalTask:
    """Pass: add ``(%type:t ?v)`` for every schema, effect and axiom variable."""
    actions = tuple(
        NormalAction(
            a.name,
            a.params,
            a.args,
            _with_parts(a.precondition, _type_literals(a.params)),
            tuple(
                SimpleEffect(e.vars, _with_parts(e.condition, _type_literals(e.vars)), e.literal)
                if e.vars or not isinstance(e.condition, And)
                else e
                for e in a.effects
            ),
            a.costs,
        )
        for a in task.actions
    )
    axioms = tuple(
        NormalAxiom(x.predicate, x.params, x.head, _with_parts(x.body, _type_literals(x.params)))
        for x in task.axioms
    )
    return replace(task, actions=actions, axioms=axioms)


def _propagate(
    parts: tuple[Formula, ...], free: frozenset[str] | None = None
) -> tuple[tuple[Formula, ...], dict[str, str]] | None:
    """Substitute away positive equalities among ``parts``; None if they are unsatisfiable.

    Only variables in ``free`` (all variables when ``None``) may be substituted;
    other equalities are kept as literals (evaluated per ground instance).
    """
    sub: dict[str, str] = {}

    def find(t: str) -> str:
        while t in sub:
            t = sub[t]
        return t

    def substitutable(t: str) -> bool:
        return is_variable(t) and (free is None or t in free)

    kept: list[Formula] = []
    for p in parts:
        if isinstance(p, Atom) and p.predicate == "=":
            a, b = find(p.args[0]), find(p.args[1])
            if a == b:
                continue
            if substitutable(a):
                sub[a] = b
            elif substitutable(b):
                sub[b] = a
            elif not is_variable(a) and not is_variable(b):
                return None
            else:
                kept.append(Atom("=", (a, b)))
            continue
        kept.append(p)
    full = {k: find(k) for k in sub}
    if not full:
        return tuple(kept), full
    return tuple(substitute(p, full) for p in kept), full


def propagate_equality(task: NormalTask) -> NormalTask:
    """Pass: substitute away positive equalities ``(= ?x ?y)`` / ``(= ?x c)`` in clauses."""
    actions = []
    for a in task.actions:
        assert isinstance(a.precondition, And)
        res = _propagate(a.precondition.parts)
        if res is None:
            continue
        parts, sub = res
        effects = []
        for e in a.effects:
            if not sub and _is_true(e.condition):
                effects.append(e)  # nothing to substitute
                continue
            c = substitute(e.condition, sub) if sub else e.condition
            assert isinstance(c, And)
            r2 = _propagate(c.parts, frozenset(v.name for v in e.vars))
            if r2 is None:
                continue
            cparts, esub = r2
            if not sub and not esub and len(cparts) == len(c.parts) and _same(cparts, c.parts):
                effects.append(e)  # nothing to substitute
                continue
            lit = substitute(e.literal, sub) if sub else e.literal
            if esub:
                lit = substitute(lit, esub)
            assert isinstance(lit, Atom | Not)
            vars = tuple(v for v in e.vars if v.name not in esub)
            effects.append(SimpleEffect(vars, And(cparts), lit))
        pre = a.precondition
        if (
            not sub
            and len(parts) == len(pre.parts)
            and _same(parts, pre.parts)
            and len(effects) == len(a.effects)
            and all(x is y for x, y in zip(effects, a.effects))
        ):
            actions.append(a)
            continue
        params = tuple(p for p in a.params if p.name not in sub)
        args = tuple(sub.get(t, t) for t in a.args)
        actions.append(
            NormalAction(a.name, params, args, And(parts), tuple(effects), _sub_costs(a.costs, sub))
        )
    axioms = []
    for x in task.axioms:
        assert isinstance(x.body, And)
        res = _propagate(x.body.parts)
        if res is None:
            continue
        parts, sub = res
        params = tuple(p for p in x.params if p.name not in sub)
        head = tuple(sub.get(t, t) for t in x.head)
        axioms.append(NormalAxiom(x.predicate, params, head, And(parts)))
    return replace(task, actions=tuple(actions), axioms=tuple(axioms))


def _sub_costs(costs: tuple[CostTerm, ...], sub: Mapping[str, str]) -> tuple[CostTerm, ...]:
    if not sub:
        return costs
    return tuple(
        FunctionTerm(c.name, tuple(sub.get(t, t) for t in c.args))
        if isinstance(c, FunctionTerm)
        else c
        for c in costs
    )


#: The normalisation passes, in order.  Each is a pure ``NormalTask -> NormalTask``.
PASSES: tuple[tuple[str, Callable[[NormalTask], NormalTask]], ...] = (
    ("eliminate-imply", eliminate_imply),
    ("negation-normal-form", negation_normal_form),
    ("simplify-static", simplify_static),
    ("compile-goal", compile_goal),
    ("standardize-apart", standardize_apart),
    ("split-disjunctions", split_disjunctions),
    ("drop-unused-effect-variables", drop_unused_effect_variables),
    ("add-type-literals", add_type_literals),
    ("propagate-equality", propagate_equality),
    ("simplify-static-again", simplify_static),
)


#: Most (domain, objects, static facts) entries whose normalised schemas :func:`normalize`
#: keeps; :func:`delta.planning.grounding.clear_cache` empties the cache.
CACHE_SIZE = 16

_SchemaKey = tuple[Domain, tuple[tuple[str, tuple[str, ...]], ...], frozenset[Atom]]
_schema_cache: dict[_SchemaKey, tuple[tuple[NormalAction, ...], tuple[NormalAxiom, ...]]] = {}


def _clear_cache() -> None:
    """Forget the normalised action schemas :func:`normalize` reuses across problems."""
    _schema_cache.clear()


def _run(
    task: NormalTask, passes: Iterable[tuple[str, Callable[[NormalTask], NormalTask]]]
) -> NormalTask:
    for _name, fn in passes:
        task = fn(task)
    return task


def normalize(
    domain: Domain,
    problem: Problem,
    passes: Iterable[tuple[str, Callable[[NormalTask], NormalTask]]] = PASSES,
) -> NormalTask:
    """Build the :class:`NormalTask` of ``domain``/``problem`` and run ``passes`` on it.

    With the default :data:`PASSES`, the normalised actions and axioms are
    reused for later problems over an equal domain with the same objects and
    the same static facts (a chain of sub-problems), in a small bounded
    cache: the passes treat every schema independently of the goal unless the
    goal is compiled into a ``__goal`` action, and they read the problem
    only through its objects and static facts.  The result is the same as
    running every pass on the whole task.
    """
    task = _from_pddl(domain, problem)
    if passes is not PASSES:
        return _run(task, passes)
    static = task.static
    key = (domain, task.objects, frozenset([a for a in task.init if a.predicate in static]))
    try:
        schemas = _schema_cache.get(key)
    except TypeError:  # a hand-built model holding lists is not hashable: no caching
        return _run(task, PASSES)
    if schemas is not None:
        # The goal alone: unless it needs a __goal action, the schemas do not depend on it.
        goal_task = _run(replace(task, actions=(), axioms=()), PASSES)
        if not goal_task.actions and not goal_task.axioms:
            return replace(goal_task, actions=schemas[0], axioms=schemas[1])
        return _run(task, PASSES)
    compiled_goal = False
    for _name, fn in PASSES:
        done = fn(task)
        if fn is compile_goal and done is not task:
            compiled_goal = True
        task = done
    if not compiled_goal:
        make_room(_schema_cache, CACHE_SIZE)
        _schema_cache[key] = (task.actions, task.axioms)
    return task
