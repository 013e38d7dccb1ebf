"""Symmetry pruning over interchangeable objects (stabilizer-based, optimality-preserving).

Two objects ``a`` and ``b`` are *interchangeable* when swapping their names
everywhere maps the ground task onto itself: every fact to a fact, every
operator to an operator with the same cost and the renamed preconditions and
effects, and the goal to the goal (the initial state need not be symmetric).
Such a swap is an automorphism of the state space, and since swaps compose,
interchangeability is an equivalence relation: every permutation of an
*object class* is an automorphism too.

In a state ``s``, objects of one class whose swap leaves ``s`` unchanged
(e.g. three spoons still lying in the kitchen) form an *s-class*.  For any
permutation ``p`` of the s-classes, ``p(s) = s``, so applying operator ``o`` or
``p(o)`` in ``s`` leads to symmetric successors with the same goal distance:
an optimal plan starting with ``o`` maps to one starting with ``p(o)``.
:class:`SymmetryPruning` therefore keeps one applicable operator per orbit
(operators whose arguments agree after renaming the s-class members by order
of first appearance), which keeps an optimal plan from every solvable state.

Tasks with derived predicates, or with two operators of the same name and
arguments, are not pruned.
"""

from __future__ import annotations

from collections.abc import Sequence

from delta.planning.stubborn import PruningStats
from delta.planning.task import GroundOperator, GroundTask

__all__ = ["OrbitKeys", "SymmetryPruning", "interchangeable_objects", "orbit_keys"]

_OpSig = tuple[object, ...]


def _bits(mask: int) -> list[int]:
    out: list[int] = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


class _Swaps:
    """Swap checks on one ground task (shared by class detection and pruning)."""

    def __init__(self, task: GroundTask) -> None:
        self.task = task
        self.fact_ids = task.fact_ids
        self.facts_of: dict[str, list[int]] = {}
        for fid, atom in enumerate(task.facts):
            for a in set(atom.args):
                self.facts_of.setdefault(a, []).append(fid)
        self.ops_of: dict[str, set[int]] = {}
        for i, op in enumerate(task.operators):
            objs = set(op.args)
            for f in _bits(op.pre_mask | op.pre_neg_mask | op.add_mask | op.del_mask):
                objs.update(task.facts[f].args)
            for ce in op.cond_effects:
                for f in _bits(ce.cond_mask | ce.cond_neg_mask | ce.add_mask | ce.del_mask):
                    objs.update(task.facts[f].args)
            for a in objs:
                self.ops_of.setdefault(a, set()).add(i)
        self.sigs: dict[_OpSig, int] = {_sig(op): i for i, op in enumerate(task.operators)}

    def fact_map(self, a: str, b: str) -> dict[int, int] | None:
        """The fact permutation of swapping ``a`` and ``b`` (``None`` if a fact has no image)."""
        out: dict[int, int] = {}
        facts = self.task.facts
        for x in (a, b):
            for fid in self.facts_of.get(x, ()):
                if fid in out:
                    continue
                atom = facts[fid]
                img = type(atom)(atom.predicate, _swap_args(atom.args, a, b))
                j = self.fact_ids.get(img)
                if j is None:
                    return None
                out[fid] = j
        return out

    def is_automorphism(self, a: str, b: str) -> bool:
        """True if swapping ``a`` and ``b`` maps facts, operators and the goal onto themselves."""
        fmap = self.fact_map(a, b)
        if fmap is None:
            return False
        task = self.task
        if _map_mask(task.goal_mask, fmap) != task.goal_mask:
            return False
        if _map_mask(task.goal_neg_mask, fmap) != task.goal_neg_mask:
            return False
        ops = task.operators
        for i in self.ops_of.get(a, set()) | self.ops_of.get(b, set()):
            img = _map_sig(ops[i], a, b, fmap)
            if self.sigs.get(img) is None:
                return False
        return True


def _swap_args(args: tuple[str, ...], a: str, b: str) -> tuple[str, ...]:
    return tuple(b if x == a else a if x == b else x for x in args)


def _map_mask(mask: int, fmap: dict[int, int]) -> int:
    out = 0
    for f in _bits(mask):
        out |= 1 << fmap.get(f, f)
    return out


def _sig(op: GroundOperator) -> _OpSig:
    ces = frozenset(
        (ce.cond_mask, ce.cond_neg_mask, ce.add_mask, ce.del_mask) for ce in op.cond_effects
    )
    return (
        op.action,
        op.args,
        op.cost,
        op.pre_mask,
        op.pre_neg_mask,
        op.add_mask,
        op.del_mask,
        ces,
    )


def _map_sig(op: GroundOperator, a: str, b: str, fmap: dict[int, int]) -> _OpSig:
    ces = frozenset(
        (
            _map_mask(ce.cond_mask, fmap),
            _map_mask(ce.cond_neg_mask, fmap),
            _map_mask(ce.add_mask, fmap),
            _map_mask(ce.del_mask, fmap),
        )
        for ce in op.cond_effects
    )
    return (
        op.action,
        _swap_args(op.args, a, b),
        op.cost,
        _map_mask(op.pre_mask, fmap),
        _map_mask(op.pre_neg_mask, fmap),
        _map_mask(op.add_mask, fmap),
        _map_mask(op.del_mask, fmap),
        ces,
    )


def _classes(swaps: _Swaps) -> list[tuple[str, ...]]:
    task = swaps.task
    objects: list[str] = []
    seen: set[str] = set()
    for op in task.operators:
        for x in op.args:
            if x not in seen:
                seen.add(x)
                objects.append(x)
    for atom in task.facts:
        for x in atom.args:
            if x not in seen:
                seen.add(x)
                objects.append(x)
    # cheap invariant first: equal numbers of facts and operators per object
    by_inv: dict[tuple[int, int], list[str]] = {}
    for x in objects:
        key = (len(swaps.facts_of.get(x, ())), len(swaps.ops_of.get(x, ())))
        by_inv.setdefault(key, []).append(x)
    classes: list[tuple[str, ...]] = []
    for members in by_inv.values():
        groups: list[list[str]] = []
        for x in members:
            for g in groups:
                if swaps.is_automorphism(g[0], x):
                    g.append(x)
                    break
            else:
                groups.append([x])
        classes.extend(tuple(sorted(g)) for g in groups if len(g) > 1)
    return sorted(classes)


def _supported(task: GroundTask) -> bool:
    """Symmetry methods need no derived predicates and unique (name, arguments) operators."""
    names = {(op.action, op.args) for op in task.operators}
    return not task.axioms and len(names) == len(task.operators)


def interchangeable_objects(task: GroundTask) -> list[tuple[str, ...]]:
    """The classes (of two or more objects) of interchangeable objects of ``task``.

    Empty for tasks with derived predicates.
    """
    if task.axioms:
        return []
    return _classes(_Swaps(task))


class SymmetryPruning:
    """Keeps one applicable operator per orbit of the state's object stabilizer.

    Called like :class:`~delta.planning.stubborn.StrongStubbornSets`:
    ``sym(state, applicable)`` returns a sub-list of the applicable operator
    indices.  ``classes`` lists the interchangeable object classes found; with
    none the pruning is inactive.  The same low-ratio safeguard applies
    (``min_ratio`` after ``check_after`` calls).
    """

    __slots__ = (
        "_active",
        "_args",
        "_class_of",
        "_pairs",
        "_swaps",
        "check_after",
        "classes",
        "min_ratio",
        "stats",
    )

    def __init__(
        self, task: GroundTask, *, min_ratio: float = 0.01, check_after: int = 1000
    ) -> None:
        self.min_ratio = min_ratio
        self.check_after = check_after
        self.stats = PruningStats()
        names = [(op.action, op.args) for op in task.operators]
        self._swaps = _Swaps(task)
        self.classes: list[tuple[str, ...]] = _classes(self._swaps) if _supported(task) else []
        """The interchangeable object classes (each sorted, two or more objects)."""
        self._active = bool(self.classes)
        self._class_of: dict[str, int] = {x: ci for ci, cls in enumerate(self.classes) for x in cls}
        self._args: list[tuple[str, tuple[str, ...]]] = names
        # (a, b) -> (mask of facts mentioning a or b, list of (fact bit, image bit))
        self._pairs: dict[tuple[str, str], tuple[int, tuple[tuple[int, int], ...]]] = {}

    @property
    def active(self) -> bool:
        """True while the pruning prunes (classes found and not switched off)."""
        return self._active

    def _fixes(self, state: int, a: str, b: str) -> bool:
        entry = self._pairs.get((a, b))
        if entry is None:
            fmap = self._swaps.fact_map(a, b) or {}
            mask = 0
            for f in fmap:
                mask |= 1 << f
            entry = (mask, tuple((1 << f, 1 << g) for f, g in fmap.items() if f != g))
            self._pairs[(a, b)] = entry
        sub = state & entry[0]
        if not sub:
            return True
        # the swap is a bijection on the facts of the mask: it fixes the state
        # iff every true fact's image is true
        return all(not sub & fb or sub & gb for fb, gb in entry[1])

    def state_classes(self, state: int) -> list[tuple[str, ...]]:
        """The s-classes of ``state``: objects of one class whose swap fixes ``state``."""
        out: list[tuple[str, ...]] = []
        for cls in self.classes:
            groups: list[list[str]] = []
            for x in cls:
                for g in groups:
                    if self._fixes(state, g[0], x):
                        g.append(x)
                        break
                else:
                    groups.append([x])
            out.extend(tuple(g) for g in groups if len(g) > 1)
        return out

    def __call__(self, state: int, applicable: list[int]) -> list[int]:
        """One applicable operator (index) per orbit of the stabilizer of ``state``."""
        if not self._active or len(applicable) < 2:
            return applicable
        st = self.stats
        st.calls += 1
        st.before += len(applicable)
        sclasses = self.state_classes(state)
        if not sclasses:
            kept = applicable
        else:
            member: dict[str, int] = {}
            for k, g in enumerate(sclasses):
                for x in g:
                    member[x] = k
            kept = []
            seen: set[tuple[str, tuple[str, ...]]] = set()
            args_of = self._args
            for i in applicable:
                action, args = args_of[i]
                key = _canonical(action, args, member, sclasses)
                if key in seen:
                    continue
                seen.add(key)
                kept.append(i)
        st.after += len(kept)
        if st.calls == self.check_after and st.ratio < self.min_ratio:
            self._active = False
            st.disabled_after = st.calls
        return kept


def _canonical(
    action: str,
    args: tuple[str, ...],
    member: dict[str, int],
    sclasses: Sequence[tuple[str, ...]],
) -> tuple[str, tuple[str, ...]]:
    """``args`` with each s-class's members renamed to its first members, by first appearance."""
    renamed: dict[str, str] = {}
    used: dict[int, int] = {}
    out: list[str] = []
    for x in args:
        k = member.get(x)
        if k is None:
            out.append(x)
            continue
        y = renamed.get(x)
        if y is None:
            n = used.get(k, 0)
            y = sclasses[k][n]
            used[k] = n + 1
            renamed[x] = y
        out.append(y)
    return action, tuple(out)


class OrbitKeys:
    """``keys(state)`` -> a representative of the state's orbit (for orbit search).

    The representative renames the members of every interchangeable object
    class (:func:`interchangeable_objects`) by sorting them on a *profile*:
    the patterns of the true facts that mention them (the object itself as
    ``#``, members of other classes by their class, other objects by name).
    Renaming objects within their classes is an automorphism of the task, so
    the representative is a state symmetric to ``state``: both have the same
    goal distance, and A* may merge all states with one representative
    (:func:`delta.planning.search.astar` with ``canonical=``) without losing
    optimality.  Symmetric states get the same representative whenever their
    profiles tell the members apart (e.g. items whose facts mention no other
    class member); otherwise they may stay apart, which only merges less.
    """

    __slots__ = ("_by_args", "_classes", "_facts", "_keep", "_profile", "classes")

    def __init__(self, task: GroundTask, classes: Sequence[tuple[str, ...]] | None = None) -> None:
        self.classes: list[tuple[str, ...]] = list(
            interchangeable_objects(task) if classes is None else classes
        )
        """The object classes whose members are renamed."""
        member: dict[str, tuple[int, int]] = {}
        for ci, cls in enumerate(self.classes):
            for pos, x in enumerate(cls):
                member[x] = (ci, pos)
        self._classes: list[list[str]] = [list(c) for c in self.classes]
        self._by_args: dict[tuple[str, tuple[str, ...]], int] = {}
        # facts that mention a class member: (fact id, predicate, args)
        self._facts: list[tuple[int, str, tuple[str, ...]]] = []
        # per class, per member: (fact id, pattern id) of the facts mentioning it
        self._profile: list[list[list[tuple[int, int]]]] = [[[] for _ in c] for c in self.classes]
        patterns: dict[tuple[str, tuple[str, ...]], int] = {}
        moving = 0
        for fid, atom in enumerate(task.facts):
            args: tuple[str, ...] = atom.args
            pred: str = atom.predicate
            self._by_args[(pred, args)] = fid
            if not any(a in member for a in args):
                continue
            moving |= 1 << fid
            self._facts.append((fid, pred, args))
            for x in dict.fromkeys(a for a in args if a in member):
                ci, pos = member[x]
                shape = tuple(
                    "#" if a == x else (f"\x00{member[a][0]}" if a in member else a) for a in args
                )
                pid = patterns.setdefault((pred, shape), len(patterns))
                self._profile[ci][pos].append((fid, pid))
        self._keep = ~moving

    def __call__(self, state: int) -> int:
        """The representative of ``state``'s orbit (``state`` itself without classes)."""
        if not self.classes:
            return state
        rename: dict[str, str] = {}
        for ci, members in enumerate(self._classes):
            profiles = self._profile[ci]
            keyed: list[tuple[tuple[int, ...], int]] = []
            for pos in range(len(members)):
                pids = [pid for fid, pid in profiles[pos] if state >> fid & 1]
                pids.sort()
                keyed.append((tuple(pids), pos))
            keyed.sort()
            for k, (_, pos) in enumerate(keyed):
                if pos != k:
                    rename[members[pos]] = members[k]
        if not rename:
            return state
        out = state & self._keep
        by_args = self._by_args
        for fid, pred, args in self._facts:
            if state >> fid & 1:
                mapped = tuple([rename.get(a, a) for a in args])
                out |= 1 << by_args[(pred, mapped)]
        return out


def orbit_keys(task: GroundTask) -> OrbitKeys | None:
    """:class:`OrbitKeys` for ``task``, or ``None`` when it has no interchangeable objects.

    Like :class:`SymmetryPruning`, tasks with derived predicates or with two
    operators of the same name and arguments get ``None``.
    """
    if not _supported(task):
        return None
    keys = OrbitKeys(task)
    return keys if keys.classes else None
