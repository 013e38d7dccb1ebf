"""Strong stubborn sets: optimality-preserving pruning of applicable operators.

A partial-order reduction for A* (Alkhazraji, Wehrle, Mattmüller & Helmert
2012; Wehrle & Helmert 2014).  In a non-goal state ``s`` a *strong stubborn
set* ``T`` is a set of operators such that

1. ``T`` contains a *necessary enabling set* of the goal: every operator that
   achieves some goal literal false in ``s``;
2. for every operator ``o`` in ``T`` that is **not** applicable in ``s``,
   ``T`` contains a necessary enabling set of ``o``: every operator that
   achieves some precondition literal of ``o`` false in ``s``;
3. for every operator ``o`` in ``T`` that **is** applicable in ``s``, ``T``
   contains every operator that *interferes* with ``o``.

Expanding only the applicable operators of ``T`` keeps an optimal plan from
every solvable state: along an optimal plan, the first operator that belongs
to ``T`` is applicable in ``s`` (rule 2) and commutes with every earlier one
(rule 3), so it can be moved to the front without changing the cost.

Operators are literals over binary facts here (``pre``, ``pre_neg``, ``add``,
``delete``; :class:`~delta.planning.task.GroundOperator`).  ``o1`` and ``o2``
*interfere* when one makes a precondition literal of the other false (deletes
a positive or adds a negative precondition) or their effects contradict (one
adds what the other deletes) -- unless their preconditions can never hold in
the same reachable state: a fact required true by one and false by the other,
or two facts of one *at-most-one group* (an invariant such as "the robot is in
one room", proven once per task; see :func:`at_most_one_groups`).  Excluding
such pairs is sound because two operators that are never applicable together
can never be reordered past each other along a plan.

Tasks with conditional effects or derived predicates are not pruned (every
applicable operator is kept); :attr:`StrongStubbornSets.supported` says so.

Usage with the search's pruning hook::

    sss = StrongStubbornSets(task)
    result = astar(task, heuristic, pruning=sss)
    sss.stats                 # PruningStats: calls, operators before/after

or simply ``NativePlanner(pruning="sss")``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from delta.planning.task import GroundTask

__all__ = [
    "PLANNER_PRUNINGS",
    "PRUNING_METHODS",
    "Pruning",
    "PruningStats",
    "StrongStubbornSets",
    "at_most_one_groups",
    "make_pruning",
]

PRUNING_METHODS = ("none", "sss", "symmetry", "sss+symmetry")
"""The names :func:`make_pruning` accepts (``NativePlanner(pruning=...)``)."""

PLANNER_PRUNINGS = (*PRUNING_METHODS, "orbit")
"""What ``NativePlanner(pruning=...)`` and ``delta plan --pruning`` accept: the
pruning functions and ``"orbit"``, orbit search (A* merging symmetric states,
:class:`delta.planning._symmetry.OrbitKeys`)."""

_SSS_MIN_RATIO = 0.2
_SYMMETRY_MIN_RATIO = 0.01


@dataclass(slots=True)
class PruningStats:
    """Counters of a pruning function.

    ``calls`` is the number of states it was asked about, ``before``/``after``
    the applicable operators given to it and returned by it, summed over the
    calls.  ``disabled_after`` is the call count at which the pruning switched
    itself off for a low pruning ratio (``None`` while active).
    """

    calls: int = 0
    before: int = 0
    after: int = 0
    disabled_after: int | None = None

    @property
    def ratio(self) -> float:
        """The fraction of applicable operators pruned (0.0 before any call)."""
        return 1.0 - self.after / self.before if self.before else 0.0


def _bits(mask: int) -> list[int]:
    """The set bit positions of ``mask``."""
    out: list[int] = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


def at_most_one_groups(task: GroundTask) -> list[tuple[int, ...]]:
    """Groups of facts of which at most one is true in every reachable state.

    Candidates are the facts of one predicate that agree on all arguments but
    one (e.g. ``(agent_at robot ?r)`` for all rooms ``?r``).  A candidate is
    proven by induction: at most one of its facts holds initially, and every
    operator that adds a fact of the group adds only one and either requires
    that fact already or requires and deletes another fact of the group.
    Groups of fewer than two facts are omitted.  Derived facts never qualify.
    """
    derived = set(task.derived)
    candidates: dict[tuple[str, int, tuple[str, ...]], list[int]] = {}
    for fid, atom in enumerate(task.facts):
        if fid in derived:
            continue
        for k in range(len(atom.args)):
            rest = atom.args[:k] + atom.args[k + 1 :]
            candidates.setdefault((atom.predicate, k, rest), []).append(fid)
    groups: list[tuple[int, ...]] = []
    ops = task.operators
    for facts in candidates.values():
        if len(facts) < 2:
            continue
        gmask = 0
        for f in facts:
            gmask |= 1 << f
        if (task.initial & gmask).bit_count() > 1:
            continue
        ok = True
        for op in ops:
            if any(ce.add_mask & gmask for ce in op.cond_effects):
                ok = False
                break
            added = op.add_mask & gmask
            if not added:
                continue
            if added.bit_count() > 1:
                ok = False
                break
            if op.pre_mask & added:
                continue
            if not op.pre_mask & op.del_mask & gmask:
                ok = False
                break
        if ok:
            groups.append(tuple(facts))
    return groups


class StrongStubbornSets:
    """Strong stubborn set pruning for one task (see the module docstring).

    Call it as ``sss(state, applicable)`` with the indices (into
    ``task.operators``) of the operators applicable in ``state``; it returns
    the indices to expand, in the given order.  Goal states and states with at
    most one applicable operator are returned unchanged.

    Safeguard: after ``check_after`` calls, if less than ``min_ratio`` of the
    applicable operators were pruned, the pruning switches itself off and
    returns its input from then on (computing stubborn sets costs time).
    ``min_ratio=0`` keeps it always on.
    """

    __slots__ = (
        "_ach_neg",
        "_ach_pos",
        "_active",
        "_goal_neg",
        "_goal_pos",
        "_interfere",
        "_pre",
        "_preneg",
        "check_after",
        "min_ratio",
        "stats",
        "supported",
    )

    def __init__(
        self, task: GroundTask, *, min_ratio: float = 0.2, check_after: int = 1000
    ) -> None:
        self.min_ratio = min_ratio
        self.check_after = check_after
        self.stats = PruningStats()
        ops = task.operators
        self.supported: bool = not task.axioms and not any(op.cond_effects for op in ops)
        """False when the task has axioms or conditional effects (nothing is pruned)."""
        self._active = self.supported
        n_facts: int = task.num_facts
        ach_pos = [0] * n_facts
        ach_neg = [0] * n_facts
        users_pos = [0] * n_facts
        users_neg = [0] * n_facts
        self._pre: list[int] = [op.pre_mask for op in ops]
        self._preneg: list[int] = [op.pre_neg_mask for op in ops]
        for i, op in enumerate(ops):
            bit = 1 << i
            for f in _bits(op.add_mask):
                ach_pos[f] |= bit
            for f in _bits(op.del_mask):
                ach_neg[f] |= bit
            for f in op.pre:
                users_pos[f] |= bit
            for f in op.pre_neg:
                users_neg[f] |= bit
        self._ach_pos = ach_pos
        self._ach_neg = ach_neg
        self._goal_pos: list[int] = list(task.goal)
        self._goal_neg: list[int] = list(task.goal_neg)
        self._interfere: list[int] = []
        if not self.supported:
            return
        mutex = [0] * n_facts
        for group in at_most_one_groups(task):
            gmask = 0
            for f in group:
                gmask |= 1 << f
            for f in group:
                mutex[f] |= gmask & ~(1 << f)
        excluded: list[int] = []
        for op in ops:
            ex = 0
            for f in op.pre:
                ex |= mutex[f]
            excluded.append(ex | op.pre_neg_mask)
        pre = self._pre
        preneg = self._preneg
        for i, op in enumerate(ops):
            cand = 0
            for f in op.pre:  # others that delete a positive precondition
                cand |= ach_neg[f]
            for f in op.pre_neg:  # others that add a negative precondition
                cand |= ach_pos[f]
            for f in _bits(op.del_mask):  # others disabled by i, or conflicting
                cand |= users_pos[f] | ach_pos[f]
            for f in _bits(op.add_mask):
                cand |= users_neg[f] | ach_neg[f]
            cand &= ~(1 << i)
            keep = 0
            ex_i = excluded[i]
            pre_i = pre[i]
            for j in _bits(cand):
                if ex_i & pre[j] or excluded[j] & pre_i or preneg[j] & pre_i:
                    continue
                keep |= 1 << j
            self._interfere.append(keep)

    @property
    def active(self) -> bool:
        """True while the pruning prunes (supported and not switched off)."""
        return self._active

    def stubborn_set(self, state: int, applicable: Sequence[int]) -> int:
        """The strong stubborn set of ``state`` as a bitset over operator indices.

        The closure stops early once it holds every applicable operator (the
        result then still has all of them but may be smaller than the full
        closure).  Returns 0 for goal states.
        """
        app_mask = 0
        for i in applicable:
            app_mask |= 1 << i
        return self._closure(state, app_mask)

    def _closure(self, state: int, app_mask: int) -> int:
        ach_pos = self._ach_pos
        ach_neg = self._ach_neg
        # necessary enabling set of the goal: the unsatisfied goal literal with
        # the fewest achievers
        best = -1
        best_count = 0
        for f in self._goal_pos:
            if not state >> f & 1:
                c = ach_pos[f].bit_count()
                if best < 0 or c < best_count:
                    best, best_count = ach_pos[f], c
        for f in self._goal_neg:
            if state >> f & 1:
                c = ach_neg[f].bit_count()
                if best < 0 or c < best_count:
                    best, best_count = ach_neg[f], c
        if best < 0:
            return 0
        stubborn = best
        queue = _bits(best)
        interfere = self._interfere
        pre = self._pre
        preneg = self._preneg
        extend = queue.extend
        while queue:
            if not app_mask & ~stubborn:
                break
            o = queue.pop()
            if app_mask >> o & 1:
                new = interfere[o] & ~stubborn
            else:
                # necessary enabling set of o: achievers of one false precondition
                # literal, the one adding the fewest new operators
                new = -1
                count = 0
                missing = pre[o] & ~state
                while missing:
                    low = missing & -missing
                    missing ^= low
                    cand = ach_pos[low.bit_length() - 1] & ~stubborn
                    c = cand.bit_count()
                    if new < 0 or c < count:
                        new, count = cand, c
                        if not c:
                            break
                if count or new < 0:
                    bad = preneg[o] & state
                    while bad:
                        low = bad & -bad
                        bad ^= low
                        cand = ach_neg[low.bit_length() - 1] & ~stubborn
                        c = cand.bit_count()
                        if new < 0 or c < count:
                            new, count = cand, c
                            if not c:
                                break
                if new <= 0:
                    continue
            if new:
                stubborn |= new
                extend(_bits(new))
        return stubborn

    def __call__(self, state: int, applicable: list[int]) -> list[int]:
        """The applicable operators (indices) of ``state`` that belong to its stubborn set."""
        if not self._active or len(applicable) < 2:
            return applicable
        st = self.stats
        st.calls += 1
        n = len(applicable)
        st.before += n
        app_mask = 0
        for i in applicable:
            app_mask |= 1 << i
        stubborn = self._closure(state, app_mask)
        if stubborn == 0 or not app_mask & ~stubborn:
            kept = applicable
        else:
            kept = [i for i in applicable if stubborn >> i & 1]
        st.after += len(kept)
        if st.calls == self.check_after and st.ratio < self.min_ratio:
            self._active = False
            st.disabled_after = st.calls
        return kept


class _Chain:
    """Two prunings one after the other (sound: see :mod:`delta.planning._symmetry`)."""

    __slots__ = ("first", "second", "stats")

    def __init__(self, first: Pruning, second: Pruning) -> None:
        self.first = first
        self.second = second
        self.stats = PruningStats()

    @property
    def active(self) -> bool:
        """True while either part prunes."""
        return self.first.active or self.second.active

    def __call__(self, state: int, applicable: list[int]) -> list[int]:
        """``second(state, first(state, applicable))``."""
        kept = self.second(state, self.first(state, applicable))
        st = self.stats
        st.calls += 1
        st.before += len(applicable)
        st.after += len(kept)
        return kept


class Pruning(Protocol):
    """What :func:`make_pruning` returns and the search's ``pruning=`` hook accepts."""

    @property
    def stats(self) -> PruningStats:
        """The counters so far."""
        ...

    @property
    def active(self) -> bool:
        """False once the pruning has switched itself off (or never applied)."""
        ...

    def __call__(self, state: int, applicable: list[int]) -> list[int]:
        """The operator indices to expand in ``state`` (a sub-list of ``applicable``)."""
        ...


def make_pruning(
    name: str,
    task: GroundTask,
    *,
    min_ratio: float | None = None,
    check_after: int = 1000,
) -> Pruning | None:
    """The pruning function called ``name`` for ``task`` (``None`` for ``"none"``).

    ``"sss"`` is :class:`StrongStubbornSets`, ``"symmetry"`` is
    :class:`delta.planning._symmetry.SymmetryPruning`, ``"sss+symmetry"``
    both (stubborn sets first).  ``min_ratio``/``check_after`` set the
    low-pruning safeguard; by default stubborn sets switch off below 20 %
    pruned after 1000 calls and symmetry pruning (much cheaper) below 1 %.
    Raises :class:`~delta.errors.PipelineError`
    for unknown names; see :data:`PRUNING_METHODS`.
    """
    if name == "none":
        return None
    sss_ratio = _SSS_MIN_RATIO if min_ratio is None else min_ratio
    if name == "sss":
        return StrongStubbornSets(task, min_ratio=sss_ratio, check_after=check_after)
    if name in ("symmetry", "sss+symmetry"):
        from delta.planning._symmetry import SymmetryPruning

        sym_ratio = _SYMMETRY_MIN_RATIO if min_ratio is None else min_ratio
        sym = SymmetryPruning(task, min_ratio=sym_ratio, check_after=check_after)
        if name == "symmetry":
            return sym
        sss = StrongStubbornSets(task, min_ratio=sss_ratio, check_after=check_after)
        return _Chain(sss, sym)
    from delta.errors import PipelineError

    raise PipelineError(f"unknown pruning {name!r}; expected one of {', '.join(PRUNING_METHODS)}")
