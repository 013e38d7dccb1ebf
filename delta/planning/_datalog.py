"""A small semi-naive Datalog engine for relaxed reachability (private).

Rules are ``head(args) :- atom_1, ..., atom_n, filters`` over string
constants.  Variables and constants of a rule are *slots* of a binding list
(constants are pre-filled), so a join step reads and writes list positions
only.  Facts of static relations are loaded first and never trigger rules;
every fluent fact is queued once and, when popped, joined with the facts
known so far through a per-(rule, body position) plan whose atom order was
chosen greedily (bound arguments first, then small relations).

Each plan is compiled once into a chain of closures (one per step, bound to
the relation and index objects), which enumerate the same bindings in the
same order as the interpreter :meth:`Engine.join`.  Plans are memoised across
engines by rule and relation sizes (at most ``Engine.plan_cache_size``
entries, set by the caller), so a chain of sub-problems that reuses its rules
also reuses their plans.
"""

from __future__ import annotations

import contextlib
import operator
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from delta.planning.limits import poll

Args = tuple[str, ...]

# Joins, new facts and queue pops between two limit checks, minus one (a
# check is a pure-Python call, so it also lets signal handlers run).
_POLL_MASK = 4095

# Step kinds
_LOOK = 0  # iterate the bucket of an index (some positions bound)
_MEMBER = 1  # all positions bound: membership test
_NEQ = 2  # two slots differ
_NOTIN = 3  # all positions bound: not a member (negated static atom)


@dataclass(frozen=True, slots=True)
class RuleAtom:
    """A body or head atom: predicate and argument slots."""

    predicate: str
    slots: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class Rule:
    """``head :- body, not_in (negated static atoms), distinct (slot pairs)``.

    ``template`` holds the constant of each constant slot (``None`` for a
    variable slot).
    """

    head: RuleAtom
    body: tuple[RuleAtom, ...]
    not_in: tuple[RuleAtom, ...]
    distinct: tuple[tuple[int, int], ...]
    template: tuple[str | None, ...]


Step = tuple[Any, ...]

#: Default for the most join plans kept across engines (rules reused for a
#: chain of sub-problems); grounding passes its own ``PLAN_CACHE_SIZE``.
PLAN_CACHE_SIZE = 4096
_plan_cache: dict[tuple[int, int, tuple[int, ...]], tuple[Rule, tuple[Step, ...]]] = {}
_JoinFn = Callable[[list[Any], list[Args]], None]


def make_room(cache: dict[Any, Any], limit: int) -> None:
    """Drop the oldest entries of ``cache`` until one more fits under ``limit``.

    Tolerates other threads using the cache at the same time (it may then
    stay a few entries over the limit until the next call).
    """
    for _ in range(8):
        if len(cache) < limit:
            return
        with contextlib.suppress(KeyError, RuntimeError, StopIteration):
            del cache[next(iter(cache))]


class Engine:
    """Relations, indexes and the fixpoint loop."""

    def __init__(self, fluent: Iterable[str], plan_cache_size: int = PLAN_CACHE_SIZE) -> None:
        self.fluent = set(fluent)
        self.plan_cache_size = plan_cache_size
        self.rel: dict[str, set[Args]] = {}
        self.lst: dict[str, list[Args]] = {}
        self.indexes: dict[str, dict[tuple[int, ...], dict[Args, list[Args]]]] = {}
        self.queue: list[tuple[str, Args]] = []
        self.triggers: dict[str, list[tuple[Rule, RuleAtom, tuple[Step, ...]]]] = {}
        self.start: list[tuple[Rule, tuple[Step, ...]]] = []
        self._adders: dict[str, Callable[[Args], None]] = {}
        self._trigger_fns: dict[str, list[Callable[[Args], None]]] = {}
        self._start_fns: list[Callable[[Args], None]] = []

    # -- facts -------------------------------------------------------------

    def add(self, pred: str, args: Args) -> bool:
        """Add a fact; queue it if it is new and fluent.  Returns True if new."""
        rel = self.rel.get(pred)
        if rel is None:
            rel = self.ensure(pred)
        if args in rel:
            return False
        rel.add(args)
        self.lst[pred].append(args)
        for positions, index in self.indexes.get(pred, {}).items():
            key = tuple([args[p] for p in positions])
            bucket = index.get(key)
            if bucket is None:
                index[key] = [args]
            else:
                bucket.append(args)
        if pred in self.fluent:
            self.queue.append((pred, args))
        return True

    def ensure(self, pred: str) -> set[Args]:
        """The relation of ``pred`` (created empty if missing)."""
        rel = self.rel.get(pred)
        if rel is None:
            rel = self.rel[pred] = set()
            self.lst[pred] = []
        return rel

    def _index(self, pred: str, positions: tuple[int, ...]) -> None:
        per = self.indexes.setdefault(pred, {})
        if positions in per:
            return
        index: dict[Args, list[Args]] = {}
        for args in self.lst.get(pred, ()):
            index.setdefault(tuple([args[p] for p in positions]), []).append(args)
        per[positions] = index
        self.ensure(pred)

    # -- plans -------------------------------------------------------------

    def _estimate(self, pred: str) -> int:
        n = len(self.lst.get(pred, ()))
        return n + 1000 if pred in self.fluent else n

    def _estimates(self, atoms: Sequence[RuleAtom]) -> list[int]:
        """:meth:`_estimate` of every atom's relation."""
        lst = self.lst
        fluent = self.fluent
        return [
            len(lst.get(a.predicate, ())) + (1000 if a.predicate in fluent else 0) for a in atoms
        ]

    def plan(self, rule: Rule, atoms: Sequence[RuleAtom], bound: Iterable[int]) -> tuple[Step, ...]:
        """A join order for ``atoms`` given the already bound slots.

        Greedy: repeatedly take the first remaining atom minimising (has a free
        slot, has no bound slot, estimated size, -number of bound positions);
        inequalities and negated atoms are checked as soon as their slots are
        bound.
        """
        return self._plan(rule, atoms, bound, self._estimates(atoms))

    def _plan(
        self,
        rule: Rule,
        atoms: Sequence[RuleAtom],
        bound: Iterable[int],
        estimates: list[int],
    ) -> tuple[Step, ...]:
        """:meth:`plan` with the size estimates of ``atoms`` given (they do not change)."""
        bound_set = set(bound)
        for i, c in enumerate(rule.template):
            if c is not None:
                bound_set.add(i)
        steps: list[Step] = []
        pending_neq = list(rule.distinct)
        pending_not = list(rule.not_in)
        if pending_neq or pending_not:
            self._flush(steps, bound_set, pending_neq, pending_not)
        # Keep the number of bound argument positions of every atom up to date.
        remaining = list(atoms)
        sizes: list[int] = []
        nbound: list[int] = []
        occurs: dict[int, list[int]] = {}
        rel = self.rel
        indexes = self.indexes
        for j, a in enumerate(remaining):
            sizes.append(len(a.slots))
            nb = 0
            for s in a.slots:
                if s in bound_set:
                    nb += 1
                occ = occurs.get(s)
                if occ is None:
                    occurs[s] = [j]
                else:
                    occ.append(j)
            nbound.append(nb)
        # The key (has a free slot, has no bound slot, estimate, -bound positions) as
        # one int: ((free * 2 + unbound) * E + estimate) * S + (S - 1 - bound), with E
        # and S above every estimate and arity, so ints order like the key tuples.
        big_e = max(estimates, default=0) + 1
        big_s = max(sizes, default=0) + 1

        def rank_of(j: int) -> int:
            nb = nbound[j]
            flags = (nb != sizes[j]) * 2 + (nb == 0)
            return (flags * big_e + estimates[j]) * big_s + (big_s - 1 - nb)

        rank = [rank_of(j) for j in range(len(remaining))]
        alive = list(range(len(remaining)))
        while alive:
            best_j = min(alive, key=rank.__getitem__)  # the first minimum, as with tuples
            alive.remove(best_j)
            best = remaining[best_j]
            slots = best.slots
            pred = best.predicate
            if nbound[best_j] == sizes[best_j]:
                steps.append((_MEMBER, pred, slots))
                if pred not in rel:
                    self.ensure(pred)
            else:
                positions_l: list[int] = []
                binds: list[tuple[int, int]] = []
                checks: list[tuple[int, int]] = []
                seen: set[int] = set()
                for i, s in enumerate(slots):
                    if s in bound_set:
                        positions_l.append(i)
                    elif s in seen:
                        checks.append((i, s))
                    else:
                        binds.append((i, s))
                        seen.add(s)
                positions = tuple(positions_l)
                key_slots = tuple([slots[i] for i in positions_l])
                per = indexes.get(pred)
                if per is None or positions not in per or pred not in rel:
                    self._index(pred, positions)
                steps.append((_LOOK, pred, positions, key_slots, tuple(binds), tuple(checks)))
                bound_set.update(seen)
                for s in seen:
                    for j in occurs[s]:
                        nbound[j] += 1
                        rank[j] = rank_of(j)
            if pending_neq or pending_not:
                self._flush(steps, bound_set, pending_neq, pending_not)
        return tuple(steps)

    def _flush(
        self,
        steps: list[Step],
        bound_set: set[int],
        pending_neq: list[tuple[int, int]],
        pending_not: list[RuleAtom],
    ) -> None:
        """Append the inequality and negated-atom checks whose slots are all bound."""
        for pair in list(pending_neq):
            if pair[0] in bound_set and pair[1] in bound_set:
                steps.append((_NEQ, pair[0], pair[1]))
                pending_neq.remove(pair)
        for atom in list(pending_not):
            if all(s in bound_set for s in atom.slots):
                steps.append((_NOTIN, atom.predicate, atom.slots))
                self.ensure(atom.predicate)
                pending_not.remove(atom)

    def _cached_plan(self, rule: Rule, i: int) -> tuple[Step, ...]:
        """:meth:`plan` for ``rule`` triggered by body atom ``i`` (-1: no trigger), memoised.

        A plan depends on the rule and the size estimates of its relations
        only; a memoised plan is replayed with the side effects of planning
        (the relations and indexes its steps use).
        """
        if i < 0:
            atoms = rule.body
            bound: tuple[int, ...] = ()
        else:
            atoms = rule.body[:i] + rule.body[i + 1 :]
            bound = rule.body[i].slots
        estimates = self._estimates(atoms)
        key = (id(rule), i, tuple(estimates))
        got = _plan_cache.get(key)
        if got is not None and got[0] is rule:
            steps = got[1]
            for step in steps:
                if step[0] == _LOOK:
                    self._index(step[1], step[2])
                elif step[0] != _NEQ:
                    self.ensure(step[1])
            return steps
        steps = self._plan(rule, atoms, bound, estimates)
        make_room(_plan_cache, self.plan_cache_size)
        _plan_cache[key] = (rule, steps)
        return steps

    def add_rule(self, rule: Rule) -> None:
        """Compile trigger plans for ``rule`` (call before :meth:`run`)."""
        fluent_positions = [i for i, a in enumerate(rule.body) if a.predicate in self.fluent]
        if not fluent_positions:
            steps = self._cached_plan(rule, -1)
            self.start.append((rule, steps))
            self._start_fns.append(self._compile_fire(rule, None, steps))
            return
        for i in fluent_positions:
            trigger = rule.body[i]
            plan = self._cached_plan(rule, i)
            self.triggers.setdefault(trigger.predicate, []).append((rule, trigger, plan))
            self._trigger_fns.setdefault(trigger.predicate, []).append(
                self._compile_fire(rule, trigger, plan)
            )

    # -- compilation ---------------------------------------------------------
    #
    # A plan is compiled into a chain of closures, one per step, each calling
    # the next; the last one appends the head tuple.  They capture the index,
    # list and set objects of the relations (which are never replaced), and
    # enumerate exactly the bindings :meth:`_join` enumerates, in the same
    # order.

    def _adder(self, pred: str) -> Callable[[Args], None]:
        """A function adding facts of ``pred`` (what :meth:`add` does, pre-resolved)."""
        got = self._adders.get(pred)
        if got is not None:
            return got
        rel = self.ensure(pred)
        lst = self.lst[pred]
        per = self.indexes.setdefault(pred, {})
        queue = self.queue
        fluent = pred in self.fluent

        def add(args: Args) -> None:
            if args in rel:
                return
            rel.add(args)
            lst.append(args)
            if not len(lst) & _POLL_MASK:
                poll()
            if per:
                for positions, index in per.items():
                    key = tuple([args[p] for p in positions])
                    bucket = index.get(key)
                    if bucket is None:
                        index[key] = [args]
                    else:
                        bucket.append(args)
            if fluent:
                queue.append((pred, args))

        self._adders[pred] = add
        return add

    def _compile_steps(self, steps: tuple[Step, ...], head: tuple[int, ...]) -> _JoinFn:
        """A function ``(binding, out)`` appending the head tuple of every complete join."""
        nxt: _JoinFn
        if not head:

            def nxt(b: list[Any], out: list[Args]) -> None:
                out.append(())
                if not len(out) & _POLL_MASK:
                    poll()

        elif len(head) == 1:
            h0 = head[0]

            def nxt(b: list[Any], out: list[Args]) -> None:
                out.append((b[h0],))
                if not len(out) & _POLL_MASK:
                    poll()

        elif len(head) == 2:
            h0, h1 = head

            def nxt(b: list[Any], out: list[Args]) -> None:
                out.append((b[h0], b[h1]))
                if not len(out) & _POLL_MASK:
                    poll()

        elif len(head) == 3:
            h0, h1, h2 = head

            def nxt(b: list[Any], out: list[Args]) -> None:
                out.append((b[h0], b[h1], b[h2]))
                if not len(out) & _POLL_MASK:
                    poll()

        else:

            def nxt(b: list[Any], out: list[Args]) -> None:
                out.append(tuple([b[s] for s in head]))
                if not len(out) & _POLL_MASK:
                    poll()

        for step in reversed(steps):
            nxt = self._compile_step(step, nxt)
        return nxt

    def _compile_step(self, step: Step, nxt: _JoinFn) -> _JoinFn:
        kind = step[0]
        f: _JoinFn
        if kind == _LOOK:
            _, pred, positions, key_slots, binds, checks = step
            if not positions:
                lst = self.lst[pred]
                if len(binds) == 1 and not checks:
                    ((p0, s0),) = binds

                    def f(b: list[Any], out: list[Args]) -> None:
                        for t in lst:
                            b[s0] = t[p0]
                            nxt(b, out)

                    return f

                def f(b: list[Any], out: list[Args]) -> None:
                    for t in lst:
                        for p, s in binds:
                            b[s] = t[p]
                        if checks and any(t[p] != b[s] for p, s in checks):
                            continue
                        nxt(b, out)

                return f
            index = self.indexes[pred][positions]
            if len(key_slots) == 1 and len(binds) == 1 and not checks:
                (k0,) = key_slots
                ((p0, s0),) = binds

                def f(b: list[Any], out: list[Args]) -> None:
                    bucket = index.get((b[k0],))
                    if bucket:
                        for t in bucket:
                            b[s0] = t[p0]
                            nxt(b, out)

                return f

            def f(b: list[Any], out: list[Args]) -> None:
                bucket = index.get(tuple([b[s] for s in key_slots]))
                if bucket:
                    for t in bucket:
                        for p, s in binds:
                            b[s] = t[p]
                        if checks and any(t[p] != b[s] for p, s in checks):
                            continue
                        nxt(b, out)

            return f
        if kind == _NEQ:
            _, x, y = step

            def f(b: list[Any], out: list[Args]) -> None:
                if b[x] != b[y]:
                    nxt(b, out)

            return f
        rel = self.rel[step[1]]
        slots = step[2]
        if kind == _MEMBER:
            if len(slots) == 1:
                (m0,) = slots

                def f(b: list[Any], out: list[Args]) -> None:
                    if (b[m0],) in rel:
                        nxt(b, out)

                return f
            if len(slots) == 2:
                m0, m1 = slots

                def f(b: list[Any], out: list[Args]) -> None:
                    if (b[m0], b[m1]) in rel:
                        nxt(b, out)

                return f

            def f(b: list[Any], out: list[Args]) -> None:
                if tuple([b[s] for s in slots]) in rel:
                    nxt(b, out)

            return f

        def not_in(b: list[Any], out: list[Args]) -> None:
            if tuple([b[s] for s in slots]) not in rel:
                nxt(b, out)

        return not_in

    def _compile_fire(
        self, rule: Rule, trigger: RuleAtom | None, steps: tuple[Step, ...]
    ) -> Callable[[Args], None]:
        """A function firing ``rule`` for one new fact of ``trigger`` (``()`` for start rules)."""
        add = self._adder(rule.head.predicate)
        template = list(rule.template)
        tslots = trigger.slots if trigger is not None else ()
        plain = len(set(tslots)) == len(tslots) and all(template[s] is None for s in tslots)
        head = rule.head.slots
        if not steps and plain:
            # A projection: the head is read off the trigger fact (and constants).
            where = {s: p for p, s in enumerate(tslots)}
            if all(s in where or template[s] is not None for s in head):
                if all(s in where for s in head):
                    picks = [where[s] for s in head]
                    if picks == list(range(len(tslots))):

                        def fire(args: Args) -> None:
                            add(args)

                        return fire
                    if len(picks) == 1:
                        (q0,) = picks

                        def fire(args: Args) -> None:
                            add((args[q0],))

                        return fire
                    if len(picks) >= 2:
                        pick = operator.itemgetter(*picks)

                        def fire(args: Args) -> None:
                            add(pick(args))

                        return fire
                parts: list[tuple[int, str]] = []
                for s in head:
                    c = template[s]
                    parts.append((where[s], "") if s in where or c is None else (-1, c))

                def fire(args: Args) -> None:
                    add(tuple([args[p] if p >= 0 else c for p, c in parts]))

                return fire
        join = self._compile_steps(steps, head)
        pairs = tuple(enumerate(tslots))

        if plain:

            def fire(args: Args) -> None:
                b = template[:]
                for p, s in pairs:
                    b[s] = args[p]
                out: list[Args] = []
                join(b, out)
                for h in out:
                    add(h)

            return fire

        def fire_checked(args: Args) -> None:
            b = template[:]
            for p, s in pairs:
                v = b[s]
                if v is None:
                    b[s] = args[p]
                elif v != args[p]:
                    return
            out: list[Args] = []
            join(b, out)
            for h in out:
                add(h)

        return fire_checked

    # -- evaluation --------------------------------------------------------

    def join(
        self, steps: tuple[Step, ...], b: list[str | None], out: list[list[str | None]]
    ) -> None:
        """Run ``steps`` from binding ``b``; append a copy of each complete binding to ``out``."""
        self._join(steps, 0, len(steps), b, out)

    def _join(
        self,
        steps: tuple[Step, ...],
        i: int,
        n: int,
        b: list[str | None],
        out: list[list[str | None]],
    ) -> None:
        if i == n:
            out.append(b[:])
            if not len(out) & _POLL_MASK:
                poll()
            return
        step = steps[i]
        kind = step[0]
        if kind == _LOOK:
            _, pred, positions, key_slots, binds, checks = step
            if positions:
                bucket = self.indexes[pred][positions].get(tuple([b[s] for s in key_slots]))
            else:
                bucket = self.lst[pred]
            if not bucket:
                return
            for t in bucket:
                for p, s in binds:
                    b[s] = t[p]
                if checks and any(t[p] != b[s] for p, s in checks):
                    continue
                self._join(steps, i + 1, n, b, out)
        elif kind == _MEMBER:
            if tuple([b[s] for s in step[2]]) in self.rel[step[1]]:
                self._join(steps, i + 1, n, b, out)
        elif kind == _NEQ:
            if b[step[1]] != b[step[2]]:
                self._join(steps, i + 1, n, b, out)
        elif tuple([b[s] for s in step[2]]) not in self.rel[step[1]]:
            self._join(steps, i + 1, n, b, out)

    def _fire(self, rule: Rule, steps: tuple[Step, ...], b: list[str | None]) -> None:
        out: list[list[str | None]] = []
        self._join(steps, 0, len(steps), b, out)
        head = rule.head
        for full in out:
            # Every head slot is bound after a complete join.
            self.add(head.predicate, tuple([full[s] for s in head.slots]))  # type: ignore[misc]

    def run(self) -> None:
        """Evaluate to the least fixpoint."""
        for fire in self._start_fns:
            fire(())
        queue = self.queue
        triggers = self._trigger_fns
        popped = 0
        while queue:
            pred, args = queue.pop()
            popped += 1
            if not popped & _POLL_MASK:
                poll()
            for fire in triggers.get(pred, ()):
                fire(args)
