"""Mutex groups from lifted invariants, and the operators they prove inapplicable.

A *lifted invariant* is a set of *parts*, at most one per fluent predicate.
A part ``(P, pos)`` maps the invariant's ``n`` parameters to argument
positions of ``P``; ``P`` has ``n`` or ``n + 1`` arguments, and the one not
in ``pos`` (if any) is *counted*: it ranges over every object.  The claim is
that for every binding ``κ`` of the parameters, at most one atom of the
*group* ``{P(args) : args[pos] = κ}`` (over all parts) is true in any
reachable state.  Example (blocks): ``{clear(X), holding(X), on(_, X)}``:
a block is clear, held, or has exactly one block on it.

An invariant is *balanced* when no action can break it, checked once per
domain on the normalised action schemas (Helmert 2009, "Concise
finite-domain representations for PDDL planning tasks", section 5; the
checks below are a simpler, more conservative variant of that paper's):

* no conditional or quantified effect adds an atom of the invariant;
* no two add effects of the invariant that are not both preconditions can
  fall into the same group as different atoms, unless the unifier that puts
  them there makes the action inapplicable (see below);
* every add effect ``e`` of the invariant that is not a precondition is
  *balanced*: the action deletes (unconditionally) a precondition ``d`` of
  the invariant with the same parameter terms as ``e``.  If an add re-adds
  ``d``, that add is in ``e``'s group, so the previous check has accepted
  it only where it is ``e`` itself (then ``e`` was true already) or the
  action cannot apply.

"Inapplicable under a unifier σ": σ equates the two sides of an inequality
precondition, or two preconditions of the invariant with equal parameter
terms under σ are different atoms under every refinement of σ (different
predicates or distinct constants at one position); such a state breaks the
invariant already, so (by induction over the steps from the initial state)
no reachable state applies the action that way.  A candidate that fails only
because an add effect has no balancing delete is refined: each precondition
the action deletes, of a predicate not in the candidate, whose arguments
hold the add's parameter terms, gives a candidate with one more part.  The
search starts from every fluent predicate with no or one counted position.

Per problem, an invariant holds if its groups have at most one true atom in
the initial state; then every ground operator with two different
preconditions in one group can never be applied, and grounding drops it
(Fast Downward's translator drops such operators too).  Dropping them is
sound for every search and makes delete-relaxation heuristics (LM-cut among
them) better informed: such an operator often is a cheap relaxed achiever.

(:func:`delta.planning.stubborn.at_most_one_groups` proves groups of one
predicate on a ground task, which stubborn sets need for any task, also a
hand-built one; the groups here span several predicates, as blocks' and
depot's need, and are proven once per domain.)
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

from delta.pddl.model import And, Atom, Not, is_variable
from delta.planning._datalog import make_room
from delta.planning.normalize import TYPE_PREFIX, NormalAction, NormalTask
from delta.planning.task import GroundAxiom, GroundOperator

__all__ = [
    "Invariant",
    "balanced_invariants",
    "inapplicable_operators",
    "mutex_groups",
    "pruning_invariants",
    "relaxed_reachable",
]

#: A part: (predicate, argument positions of the invariant's parameters).
Part = tuple[str, tuple[int, ...]]
#: An invariant: its parts sorted, at most one per predicate.
Invariant = tuple[Part, ...]

#: Candidate invariants checked per domain at most (the search stops early).
MAX_CANDIDATES = 2000
#: Parts in one invariant at most.
MAX_PARTS = 6
CACHE_SIZE = 8

_cache: dict[
    int,
    tuple[
        tuple[NormalAction, ...],
        tuple[tuple[Invariant, ...], tuple[Invariant, ...], frozenset[str]],
    ],
] = {}


class _Schema:
    """What the balance checks read of one action schema."""

    __slots__ = ("add_preds", "adds", "cond_add_preds", "dels", "neq", "pre", "pre_set")

    def __init__(self, action: NormalAction, fluent: frozenset[str]) -> None:
        parts = action.precondition.parts if isinstance(action.precondition, And) else ()
        self.pre: list[Atom] = [p for p in parts if isinstance(p, Atom) and p.predicate in fluent]
        self.neq: list[tuple[str, str]] = []
        for p in parts:
            if isinstance(p, Not) and isinstance(p.arg, Atom) and p.arg.predicate == "=":
                a, b = p.arg.args
                self.neq.append((a, b))
        self.adds: list[Atom] = []
        self.dels: list[Atom] = []
        self.cond_add_preds: set[str] = set()
        for eff in action.effects:
            lit = eff.literal
            plain = not eff.vars and isinstance(eff.condition, And) and not eff.condition.parts
            if isinstance(lit, Atom):
                if plain:
                    self.adds.append(lit)
                else:
                    self.cond_add_preds.add(lit.predicate)
            elif plain and isinstance(lit.arg, Atom):
                self.dels.append(lit.arg)
        self.pre_set: frozenset[Atom] = frozenset(self.pre)
        self.add_preds: frozenset[str] = frozenset(a.predicate for a in self.adds)


def _walk(t: str, sub: dict[str, str]) -> str:
    while t in sub:
        t = sub[t]
    return t


def _unify(a: Sequence[str], b: Sequence[str], sub: dict[str, str]) -> dict[str, str] | None:
    """Extend ``sub`` so that the term sequences ``a`` and ``b`` become equal (None if impossible)."""
    out = dict(sub)
    for x, y in zip(a, b, strict=True):
        x = _walk(x, out)
        y = _walk(y, out)
        if x == y:
            continue
        if is_variable(x):
            out[x] = y
        elif is_variable(y):
            out[y] = x
        else:
            return None
    return out


def _key(atom: Atom, pos: tuple[int, ...], sub: dict[str, str] | None = None) -> tuple[str, ...]:
    if sub is None:
        return tuple(atom.args[i] for i in pos)
    return tuple(_walk(atom.args[i], sub) for i in pos)


def _same_atom(a: Atom, b: Atom, sub: dict[str, str]) -> bool:
    """True if ``a`` and ``b`` are the same atom under ``sub`` (and so under every refinement)."""
    return a.predicate == b.predicate and all(
        _walk(x, sub) == _walk(y, sub) for x, y in zip(a.args, b.args, strict=True)
    )


def _distinct(a: Atom, b: Atom, sub: dict[str, str], neq: set[frozenset[str]]) -> bool:
    """True if ``a`` and ``b`` differ under every refinement of ``sub``."""
    if a.predicate != b.predicate:
        return True
    for x, y in zip(a.args, b.args, strict=True):
        x = _walk(x, sub)
        y = _walk(y, sub)
        if x != y and ((not is_variable(x) and not is_variable(y)) or frozenset((x, y)) in neq):
            return True
    return False


def _inapplicable(s: _Schema, parts: dict[str, tuple[int, ...]], sub: dict[str, str]) -> bool:
    """True if no state satisfying the invariant applies ``s`` under ``sub`` (see module doc)."""
    neq: set[frozenset[str]] = set()
    for a, b in s.neq:
        a = _walk(a, sub)
        b = _walk(b, sub)
        if a == b:
            return True
        neq.add(frozenset((a, b)))
    inv_pre = [p for p in s.pre if p.predicate in parts]
    for p, q in itertools.combinations(inv_pre, 2):
        if _key(p, parts[p.predicate], sub) == _key(q, parts[q.predicate], sub) and _distinct(
            p, q, sub, neq
        ):
            return True
    return False


def _check(s: _Schema, parts: dict[str, tuple[int, ...]]) -> tuple[bool, list[tuple[str, ...]]]:
    """Whether ``s`` keeps the invariant; else the parameter terms of its unbalanced adds.

    The list is empty when the failure cannot be mended by adding parts.
    """
    if s.cond_add_preds and not s.cond_add_preds.isdisjoint(parts):
        return False, []
    if s.add_preds.isdisjoint(parts):
        return True, []
    adds = [a for a in s.adds if a.predicate in parts]
    pre = s.pre_set
    # Two adds in one group as different atoms.
    for e1, e2 in itertools.combinations(adds, 2):
        if e1 in pre and e2 in pre:
            continue
        sub = _unify(_key(e1, parts[e1.predicate]), _key(e2, parts[e2.predicate]), {})
        if sub is None:
            continue
        if _same_atom(e1, e2, sub):
            continue
        if not _inapplicable(s, parts, sub):
            return False, []
    unbalanced: list[tuple[str, ...]] = []
    for e in adds:
        if e in pre:
            continue
        key = _key(e, parts[e.predicate])
        if not any(_balances(parts, d, key, pre) for d in s.dels):
            unbalanced.append(key)
    return not unbalanced, unbalanced


def _balances(
    parts: dict[str, tuple[int, ...]], d: Atom, key: tuple[str, ...], pre: frozenset[Atom]
) -> bool:
    """``d`` is a deleted precondition in the group of an add with parameter terms ``key``.

    Whether another add effect re-adds ``d`` needs no check of its own: such
    an add falls into the same group as the add being balanced, and the
    check of pairs of adds in :func:`_check` has already accepted it only
    where it is that same atom or the action cannot apply.
    """
    pos = parts.get(d.predicate)
    return pos is not None and d in pre and _key(d, pos) == key


def _canonical(parts: Iterable[Part]) -> Invariant:
    """One representative of the invariants equal up to renaming the parameters."""
    ps = sorted(parts)
    n = len(ps[0][1])
    if n <= 1 or n > 4:
        return tuple(ps)
    best: Invariant | None = None
    for perm in itertools.permutations(range(n)):
        cand = tuple(sorted((p, tuple(pos[i] for i in perm)) for p, pos in ps))
        if best is None or cand < best:
            best = cand
    assert best is not None
    return best


def _refinements(
    inv: Invariant, schema: _Schema, key: tuple[str, ...], arity: dict[str, int]
) -> list[Invariant]:
    """Candidates with one more part: a deleted precondition holding ``key`` in its arguments."""
    have = {p for p, _ in inv}
    out: list[Invariant] = []
    n = len(key)
    for d in schema.dels:
        if d.predicate in have or d.predicate not in arity or d not in schema.pre_set:
            continue
        k = arity[d.predicate]
        if k not in (n, n + 1):
            continue
        choices = [[j for j, t in enumerate(d.args) if t == term] for term in key]
        for pos in itertools.product(*choices):
            if len(set(pos)) == n:
                out.append(_canonical((*inv, (d.predicate, tuple(pos)))))
    return out


def balanced_invariants(task: NormalTask) -> tuple[Invariant, ...]:
    """The balanced invariants of ``task``'s action schemas (cached per schema tuple)."""
    return _analyse(task)[0]


def pruning_invariants(task: NormalTask) -> tuple[tuple[Invariant, ...], frozenset[str]]:
    """The balanced invariants that can make some operator inapplicable, and those actions.

    An invariant matters only if some action schema has two preconditions of
    it whose parameter terms unify (as different atoms); only the ground
    operators of such actions need checking.  Most domains of the DELTA
    benchmark have none, and then grounding skips the check altogether.
    """
    _found, useful, actions = _analyse(task)
    return useful, actions


def _analyse(
    task: NormalTask,
) -> tuple[tuple[Invariant, ...], tuple[Invariant, ...], frozenset[str]]:
    cached = _cache.get(id(task.actions))
    if cached is not None and cached[0] is task.actions:
        return cached[1]
    found, schemas = _synthesise(task)
    useful: list[Invariant] = []
    actions: set[str] = set()
    for inv in found:
        parts = dict(inv)
        hit = False
        for act, sch in zip(task.actions, schemas, strict=True):
            pre = [p for p in sch.pre if p.predicate in parts]
            for p, q in itertools.combinations(pre, 2):
                sub = _unify(_key(p, parts[p.predicate]), _key(q, parts[q.predicate]), {})
                if sub is not None and not _same_atom(p, q, sub):
                    hit = True
                    actions.add(act.name)
                    break
        if hit:
            useful.append(inv)
    result = (found, tuple(useful), frozenset(actions))
    make_room(_cache, CACHE_SIZE)
    _cache[id(task.actions)] = (task.actions, result)
    return result


def _synthesise(task: NormalTask) -> tuple[tuple[Invariant, ...], list[_Schema]]:
    fluent_set: set[str] = set()
    arity: dict[str, int] = {}
    for act in task.actions:
        for eff in act.effects:
            lit = eff.literal
            atom = lit if isinstance(lit, Atom) else lit.arg
            if isinstance(atom, Atom):
                fluent_set.add(atom.predicate)
                arity.setdefault(atom.predicate, len(atom.args))
    fluent = frozenset(
        p
        for p in fluent_set
        if p not in task.derived and not p.startswith(TYPE_PREFIX) and not p.startswith("__")
    )
    arity = {p: k for p, k in arity.items() if p in fluent}
    schemas = [_Schema(a, fluent) for a in task.actions]
    # adders[p]: the schemas that can add an atom of p (the only ones that can break a part)
    adders: dict[str, list[int]] = {}
    for i, sch in enumerate(schemas):
        for p in sch.add_preds | sch.cond_add_preds:
            adders.setdefault(p, []).append(i)
    queue: list[Invariant] = []
    seen: set[Invariant] = set()
    for p in sorted(fluent):
        k = arity[p]
        for omitted in (None, *range(k)):
            cand = _canonical([(p, tuple(i for i in range(k) if i != omitted))])
            if cand not in seen:
                seen.add(cand)
                queue.append(cand)
    found: list[Invariant] = []
    checked = 0
    while queue and checked < MAX_CANDIDATES:
        inv = queue.pop(0)
        checked += 1
        parts = dict(inv)
        ok = True
        refine: list[Invariant] = []
        if len(inv) == 1:
            which = adders.get(inv[0][0], [])
        else:
            which = sorted({i for p, _pos in inv for i in adders.get(p, ())})
        for i in which:
            s = schemas[i]
            good, unbalanced = _check(s, parts)
            if good:
                continue
            ok = False
            if unbalanced and len(inv) < MAX_PARTS:
                refine = _refinements(inv, s, unbalanced[0], arity)
            break
        if ok:
            # a single part without a counted position groups one atom: no mutex
            if len(inv) > 1 or len(inv[0][1]) < arity[inv[0][0]]:
                found.append(inv)
            continue
        for r in refine:
            if r not in seen:
                seen.add(r)
                queue.append(r)
    return tuple(found), schemas


def mutex_groups(invariants: Sequence[Invariant], init: Iterable[Atom]) -> list[Invariant]:
    """The invariants whose groups hold at most one atom of ``init`` each."""
    wanted = {pred for inv in invariants for pred, _pos in inv}
    init_by_pred: dict[str, list[Atom]] = {}
    for a in init:
        if a.predicate in wanted:
            init_by_pred.setdefault(a.predicate, []).append(a)
    out: list[Invariant] = []
    for inv in invariants:
        seen: set[tuple[str, ...]] = set()
        ok = True
        for pred, pos in inv:
            for a in init_by_pred.get(pred, ()):
                k = _key(a, pos)
                if k in seen:
                    ok = False
                    break
                seen.add(k)
            if not ok:
                break
        if ok:
            out.append(inv)
    return out


def inapplicable_operators(
    groups: Sequence[Invariant],
    facts: Sequence[Atom],
    preconditions: Sequence[tuple[int, ...]],
) -> list[int]:
    """Indices (into ``preconditions``) of the operators with two different facts in one group."""
    if not groups:
        return []
    by_pred: dict[str, list[tuple[int, tuple[int, ...]]]] = {}
    for g, inv in enumerate(groups):
        for pred, pos in inv:
            by_pred.setdefault(pred, []).append((g, pos))
    # The groups of a fact, computed when an operator first needs it.
    group_of: dict[tuple[int, tuple[str, ...]], int] = {}
    fact_groups: dict[int, tuple[int, ...]] = {}
    out: list[int] = []
    for i, pre in enumerate(preconditions):
        if len(pre) < 2:
            continue
        seen: set[int] = set()
        clash = False
        for f in set(pre):
            gs = fact_groups.get(f)
            if gs is None:
                atom = facts[f]
                ids: list[int] = []
                for g, pos in by_pred.get(atom.predicate, ()):
                    k = (g, tuple(atom.args[j] for j in pos))
                    gid = group_of.get(k)
                    if gid is None:
                        gid = group_of[k] = len(group_of)
                    ids.append(gid)
                gs = fact_groups[f] = tuple(ids)
            for gid in gs:
                if gid in seen:
                    clash = True
                    break
                seen.add(gid)
            if clash:
                out.append(i)
                break
    return out


def relaxed_reachable(
    num_facts: int,
    initial: Iterable[int],
    operators: Sequence[GroundOperator],
    axioms: Sequence[GroundAxiom],
) -> list[bool]:
    """Which ``operators`` are applicable in the delete relaxation from ``initial``.

    Positive preconditions only (negative ones and effect conditions never
    block an operator; a conditional effect adds its facts once its
    condition is reached).  Used after dropping operators, whose effects
    may have been the only way to reach some facts.
    """
    reached = [False] * num_facts
    waiting: list[list[int]] = [[] for _ in range(num_facts)]
    # Rules: operators first, then axioms, then conditional effects.
    n_ops = len(operators)
    heads: list[tuple[int, ...]] = []
    missing: list[int] = []
    owner: list[int] = []
    for i, op in enumerate(operators):
        heads.append(op.add)
        missing.append(len(op.pre))
        owner.append(i)
        for f in op.pre:
            waiting[f].append(len(heads) - 1)
    for ax in axioms:
        heads.append((ax.head,))
        missing.append(len(ax.body))
        owner.append(-1)
        for f in ax.body:
            waiting[f].append(len(heads) - 1)
    # A conditional effect waits for its operator (a pseudo-fact per operator) and its condition.
    cond_rules: list[list[int]] = [[] for _ in range(n_ops)]
    for i, op in enumerate(operators):
        for ce in op.cond_effects:
            heads.append(ce.add)
            missing.append(len(ce.cond) + 1)
            owner.append(-1)
            cond_rules[i].append(len(heads) - 1)
            for f in ce.cond:
                waiting[f].append(len(heads) - 1)
    applicable = [False] * n_ops
    todo: list[int] = []
    stack: list[int] = []

    def fire(r: int) -> None:
        o = owner[r]
        if o >= 0:
            applicable[o] = True
            for c in cond_rules[o]:
                missing[c] -= 1
                if not missing[c]:
                    stack.append(c)
        todo.extend(heads[r])

    for r in range(len(heads)):
        if not missing[r]:
            stack.append(r)
    todo.extend(initial)
    while todo or stack:
        while stack:
            fire(stack.pop())
        while todo:
            f = todo.pop()
            if reached[f]:
                continue
            reached[f] = True
            for r in waiting[f]:
                missing[r] -= 1
                if not missing[r]:
                    stack.append(r)
    return applicable


def _clear_cache() -> None:
    _cache.clear()
