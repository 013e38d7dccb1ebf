"""The LM-cut heuristic (Helmert & Domshlak 2009): admissible, usually much better than h^max.

Algorithm (on :class:`~delta.planning.heuristics._relaxed.RelaxedTask`)::

    compute h^max and every operator's supporter (its most expensive precondition)
    while h^max(goal) > 0:
        goal zone V*  = facts from which the artificial goal is reached through
                        zero-cost operators via their supporters (backward walk)
        before zone V0 = facts reached from the state through supporter edges
                        without entering V*
        cut L         = operators whose supporter is in V0 and that add a fact of V*
        m = min cost in L;  h += m;  cost(o) -= m for o in L
        update h^max incrementally (only from the operators whose cost changed)

V0 is not walked in full: every reached fact with ``h^max < h^max(goal)`` is
in V0 (its h^max justification chain uses only operators whose effects cost
less than the goal, and every fact of V* costs at least ``h^max(goal)``), so
a positive-cost achiever of V* whose supporter is cheaper than the goal is in
the cut at once.  The remaining candidates are decided by a backward
depth-first search over supporter edges, memoised per round; once these
searches see more than half the reached facts in one evaluation, the plain
forward walk over V0 is used for its remaining rounds.

The incremental h^max update stops at the goal: buckets are taken in cost
order and the update ends at the first bucket above the goal's value (the
goal's value is final by then); a fact whose value drops above the goal's
gets the new value but is not queued.  So every fact of value up to the
goal's is exact and every other one is above the goal's value, which is all
the next round reads: V* only holds facts of at least the goal's value
(a zero-cost achiever's supporter costs at least what it achieves), and the
cut shortcut only trusts facts cheaper than the goal.  Soundness never
depends on the values anyway: a cut is a landmark for *any* supporter
choice (see 2. below), its operators all cost something, and a cut that
contains extra operators is still a landmark.

Tie-breaking follows Fast Downward's ``lmcut()`` so that values agree with
its ``initial_h`` whenever the relaxed tasks agree: the supporter is the
maximal-cost precondition dequeued last from a LIFO bucket queue; the
incremental update keeps the current supporter unless another precondition
is strictly more expensive (then the first such); while marking the goal zone,
a zero-cost operator prefers a tied precondition without zero-cost achievers,
or one already in the goal zone ("border" and "goal zone detection").
Which of several tied preconditions is "first" is the order of the
precondition rows of the relaxed task: the causal order of the predicates
(see ``_precondition_keys`` in ``_relaxed.py``), which Fast Downward's
variable order approximates too.

Admissibility with conditional effects and axioms
-------------------------------------------------
Each conditional effect of an operator ``o`` becomes a relaxed copy
``pre(o) + cond -> adds``; all copies of ``o`` form a *cost group* that shares
one cost.  When a cut contains any copy of ``o``, the whole group is reduced
by ``m`` once (a cut with several copies of ``o`` still reduces it only once).
Why this is admissible:

1. *Every real plan induces a relaxed plan of the copy task.*  For a step
   ``o`` of a real plan, each conditional effect that fires has its condition
   true in the real state, which is a subset of the relaxed state, so the
   copies for the firing effects (plus the unconditional copy) are applicable
   and add at least what the real step adds.  Derived facts of a real state
   follow from positive axiom bodies by zero-cost axiom operators.
   Negative conditions are dropped, which only enlarges the relaxed plan set.
2. *Each cut is a disjunctive action landmark of the copy task*: by induction
   over a relaxed plan that uses no cut operator, every fact it reaches stays
   in V0 (an operator whose supporter is in V0 and that is not in the cut only
   adds facts of V0), so it never reaches V*, which contains the goal.  This
   does not depend on costs, only on the supporter choice.
3. By 1 and 2, ``{o : some copy of o in the cut}`` is a disjunctive action
   landmark of the *real* task.  Subtracting ``m`` (the minimum current group
   cost on the cut) once from each such operator is a cost partitioning:
   every operator's reductions sum to at most its cost, so for an optimal
   plan ``pi``, ``sum_i m_i <= sum_{o in pi} cost(o) = h*``.

Reducing each copy separately with the full cost (counting one operator once
per copy) would *not* be admissible; sharing the cost is what makes it so.
The price: a group-wide reduction can make LM-cut weaker than h^max on the
same task (an operator whose second application fires an effect enabled by
its first), so the value returned is ``max(LM-cut, h^max)``, both admissible.
Dead ends: if the artificial goal is relaxed unreachable, so is the real goal,
and the value is ``math.inf``.
"""

from __future__ import annotations

import math
from heapq import heappop, heappush
from typing import final

from librt.vecs import append, vec
from mypy_extensions import i64

from delta.planning.heuristics._relaxed import INF, RelaxedTask, _csr
from delta.planning.task import GroundTask

__all__ = ["LMCutHeuristic"]


def _check_round(
    rt: RelaxedTask,
    start: list[int],
    cost: list[int],
    hm: list[int],
    sup: list[int],
    supported: list[list[int]],
    gz: list[int],
    stamp: int,
    cut: list[int],
) -> None:
    """Assert the invariants one round of :class:`LMCutHeuristic` relies on.

    * h^max is exact up to the goal's value and above it elsewhere (the
      early-stopped incremental update);
    * ``supported`` lists exactly the operators by supporter, every supporter
      is a precondition of its operator;
    * the cut equals the one found by a plain forward walk over V0, and all
      its operators still cost something.
    """
    from delta.planning.heuristics.hmax import explore

    goal = rt.artificial_goal
    exact = explore(rt, [f for f in start if f != rt.artificial_pre], cost)[0]
    hg = hm[goal]
    if exact[goal] != hg:
        raise AssertionError(f"h^max(goal) {hg} != {exact[goal]}")
    for f, (have, want) in enumerate(zip(hm, exact, strict=True)):
        if (want <= hg and have != want) or (want > hg and have <= hg):
            raise AssertionError(f"h^max({f}) {have} vs exact {want} (goal {hg})")
    for o, s in enumerate(sup):
        if s >= 0 and s not in rt.preconditions[o]:
            raise AssertionError(f"supporter {s} of {o} is no precondition")
    for f, ops in enumerate(supported):
        if sorted(ops) != [o for o, s in enumerate(sup) if s == f]:
            raise AssertionError(f"supported[{f}] = {ops} is stale")
    v0 = set(start)
    todo = list(start)
    want_cut = set()
    while todo:
        f = todo.pop()
        for o in supported[f]:
            es = rt.effects[o]
            if any(gz[e] == stamp for e in es):
                want_cut.add(o)
            else:
                for e in es:
                    if e not in v0:
                        v0.add(e)
                        todo.append(e)
    if len(cut) != len(set(cut)) or set(cut) != want_cut:
        raise AssertionError(f"cut {sorted(cut)} != forward cut {sorted(want_cut)}")
    if not cut or any(cost[o] <= 0 for o in cut):
        raise AssertionError(f"cut {cut} has a free operator or is empty")


# Keys (h^max values) below this get a dense array of bucket heads.
_DENSE_KEYS = 1 << 16


def _relink(
    o: i64, old: i64, new: i64, head: vec[i64], tail: vec[i64], nxt: vec[i64], prv: vec[i64]
) -> None:
    """Move operator ``o`` from supporter ``old``'s linked list to the end of ``new``'s."""
    q = prv[o]
    n = nxt[o]
    if q < 0:
        head[old] = n
    else:
        nxt[q] = n
    if n < 0:
        tail[old] = q
    else:
        prv[n] = q
    nxt[o] = -1
    _link_last(o, new, head, tail, nxt, prv)


def _link_last(
    o: i64, f: i64, head: vec[i64], tail: vec[i64], nxt: vec[i64], prv: vec[i64]
) -> None:
    """Append operator ``o`` (whose ``nxt`` is already -1) to supporter ``f``'s linked list."""
    t = tail[f]
    if t < 0:
        head[f] = o
    else:
        nxt[t] = o
    prv[o] = t
    tail[f] = o


@final
class _BucketQueue:
    """h^max's priority queue: LIFO buckets of facts, taken in increasing key order.

    Entries live in two native-int vectors (the fact, and the entry below it
    in the same bucket); each bucket is a stack whose top is ``heads[key]``.
    When every key is below :data:`_DENSE_KEYS` the heads are a dense vector
    and the next key is found by scanning upwards from the current one: both
    h^max explorations only push keys at or above the key being processed
    (costs are non-negative), so a key below it can only be pushed before
    the first :meth:`next_key` after a :meth:`clear`, which the scan start
    accounts for.  Otherwise the heads are a dict and a heap holds the keys
    of the buckets that became non-empty (a key can be in it twice; empty
    ones are skipped).  The pop order is that of a dict of Python lists used
    as stacks, so the tie-breaking is too.
    """

    __slots__ = (
        "_dense",
        "_facts",
        "_heads",
        "_keys",
        "_links",
        "_low",
        "_size",
        "_sparse",
        "_top",
        "key",
    )

    def __init__(self, bound: int) -> None:
        self._dense = bound < _DENSE_KEYS
        self._heads = vec[i64]([-1] * (bound + 1 if self._dense else 0))
        self._sparse: dict[int, int] = {}
        # entries 0 .. _size - 1 are live; the vectors only grow (reused)
        self._facts = vec[i64]()
        self._links = vec[i64]()
        self._size: i64 = 0
        self._keys: list[int] = []
        # dense mode: no bucket below _low or above _top is non-empty
        self._low: i64 = 1 << 62
        self._top: i64 = -1
        self.key: i64 = 0
        """The current key (set by :meth:`next_key`)."""

    def push(self, key: i64, fact: i64) -> None:
        """Put ``fact`` on top of bucket ``key``."""
        h: i64
        if self._dense:
            h = self._heads[key]
            self._heads[key] = self._size
            if key < self._low:
                self._low = key
            if key > self._top:
                self._top = key
        else:
            h = self._sparse.get(key, -1)
            self._sparse[key] = self._size
            if h < 0:
                heappush(self._keys, key)
        idx = self._size
        if idx < len(self._facts):
            self._facts[idx] = fact
            self._links[idx] = h
        else:
            self._facts = append(self._facts, fact)
            self._links = append(self._links, h)
        self._size = idx + 1

    def pop(self, key: i64) -> i64:
        """Take the top fact of bucket ``key``; -1 when it is empty."""
        h: i64
        if self._dense:
            h = self._heads[key]
            if h < 0:
                return -1
            self._heads[key] = self._links[h]
        else:
            h = self._sparse.get(key, -1)
            if h < 0:
                return -1
            self._sparse[key] = self._links[h]
        return self._facts[h]

    def next_key(self) -> bool:
        """Set :attr:`key` to the smallest key with a non-empty bucket; False if none."""
        k: i64
        if self._dense:
            k = self._low
            top = self._top
            heads = self._heads
            while k <= top:
                if heads[k] >= 0:
                    self._low = k
                    self.key = k
                    return True
                k += 1
            self._low = k
            return False
        while self._keys:
            k = heappop(self._keys)
            if self._sparse.get(k, -1) >= 0:
                self.key = k
                return True
        return False

    def clear(self) -> None:
        """Empty every bucket."""
        k: i64
        if self._dense:
            # the buckets that may be non-empty (a caller may stop before
            # emptying the current one)
            k = self._low
            while k <= self._top:
                self._heads[k] = -1
                k += 1
            self._low = 1 << 62
            self._top = -1
        else:
            self._sparse.clear()
            self._keys.clear()
        self._size = 0


class LMCutHeuristic:
    """LM-cut: ``h = LMCutHeuristic(task); h(state)`` -> int, or ``math.inf`` for a dead end.

    ``tie_breaking`` (default on) enables Fast Downward's goal-zone and border
    tie-breaking for zero-cost operators; it never affects admissibility.
    ``verify`` (for tests; slow) checks every round against a from-scratch
    computation and raises :class:`AssertionError` on a mismatch;
    :attr:`rounds_verified` counts the rounds checked.
    """

    name = "lmcut"
    admissible = True
    #: The value depends on the necessary facts only (see :func:`delta.planning.search.astar`).
    reads_necessary_only = True

    def __init__(
        self, task: GroundTask, *, tie_breaking: bool = True, verify: bool = False
    ) -> None:
        rt = RelaxedTask(task)
        rt.check_cost_range(task, "lmcut")
        self._rt = rt
        self._verify = verify
        self.rounds_verified = 0
        n = rt.num_facts
        nops = rt.num_ops
        # Zone marks carry the round's stamp (a native int that never wraps),
        # so they need no reset.
        self._goal_zone = vec[i64]([0] * n)
        self._yes = vec[i64]([0] * n)
        self._before_zone = vec[i64]([0] * n)
        self._no = vec[i64]([0] * n)
        self._seen = vec[i64]([0] * n)
        self._query: i64 = 0
        self._op_mark = vec[i64]([0] * nops)
        self._group_mark = vec[i64]([0] * nops)
        self._stamp: i64 = 0
        self._tie_breaking = tie_breaking
        # Preconditions scanned by the goal-zone tie-breaking (none for
        # single-precondition operators or without tie-breaking).
        self._tb_start, self._tb_ids = _csr(
            [p if tie_breaking and len(p) > 1 else () for p in rt.preconditions]
        )
        # Initial values, copied (one memcpy each) at every evaluation.
        self._inf_facts = vec[i64]([INF] * n)
        self._inf_ops = vec[i64]([INF] * nops)
        self._none_facts = vec[i64]([-1] * n)
        self._none_ops = vec[i64]([-1] * nops)
        # No h^max value exceeds the sum of all costs (costs only go down).
        self._queue = _BucketQueue(sum(rt.base_cost))
        # Scratch stacks of one round, used up to a counter (nothing is
        # allocated per round): an operator enters the cut or the pending
        # candidates at most once per round, a fact the walks at most once.
        self._cut = vec[i64]([0] * nops)
        self._pending = vec[i64]([0] * nops)
        self._changed = vec[i64]([0] * nops)
        self._stack_f = vec[i64]([0] * (n + 1))
        self._stack_i = vec[i64]([0] * (n + 1))
        self._visited = vec[i64]([0] * (n + 1))

    def __call__(self, state: int) -> int | float:
        """The LM-cut value of ``state`` (an int for integer costs)."""
        # Native ints for the compiled loops (see the import of ``i64``).
        c: i64
        f: i64
        o: i64
        u: i64
        nc: i64
        e: i64
        p: i64
        v: i64
        bv: i64
        old: i64
        best: i64
        s: i64
        a: i64
        x: i64
        y: i64
        k: i64
        j: i64
        end: i64
        m: i64
        hg: i64
        sc: i64
        nexto: i64
        stamp: i64
        query: i64
        total: i64
        hmax0: i64
        work: i64
        budget: i64
        top: i64
        rt = self._rt
        # The state's relaxed facts and the artificial precondition.  They
        # are queued in decreasing id order, so the LIFO bucket pops the
        # artificial precondition first and then increasing ids.
        start = rt.facts(state)
        start.reverse()
        start.append(rt.artificial_pre)
        cost = rt.cost_vec[:]
        pre_start = rt.pre_start
        pre_ids = rt.pre_ids
        eff_start = rt.eff_start
        eff_ids = rt.eff_ids
        pre_of_start = rt.pre_of_start
        pre_of_ids = rt.pre_of_ids
        ach_start = rt.ach_start
        ach_ids = rt.ach_ids
        nf: i64 = rt.num_facts
        # -- h^max from scratch.  The operators whose supporter is ``f`` form
        # a doubly linked list (``head[f]`` .. ``tail[f]`` through ``nxt`` and
        # ``prv``, kept exact below, in the order they were filed), so the
        # walks never scan all operators that merely have ``f`` as a
        # precondition, and an evaluation allocates no list per fact.
        hm = self._inf_facts[:]
        unsat = rt.num_pre_vec[:]
        sup = self._none_ops[:]
        supc = self._inf_ops[:]
        head = self._none_facts[:]
        tail = self._none_facts[:]
        nxt = self._none_ops[:]
        prv = self._none_ops[:]
        for f in start:
            hm[f] = 0
        queue = self._queue
        queue.clear()
        for f in start:
            queue.push(0, f)
        while queue.next_key():
            c = queue.key
            while True:
                f = queue.pop(c)
                if f < 0:
                    break
                if hm[f] != c:
                    continue
                for k in range(pre_of_start[f], pre_of_start[f + 1]):
                    o = pre_of_ids[k]
                    u = unsat[o] - 1
                    unsat[o] = u
                    if u:
                        continue
                    sup[o] = f
                    supc[o] = c
                    _link_last(o, f, head, tail, nxt, prv)  # nxt starts all -1
                    nc = c + cost[o]
                    for j in range(eff_start[o], eff_start[o + 1]):
                        e = eff_ids[j]
                        if nc < hm[e]:
                            hm[e] = nc
                            queue.push(nc, e)
        goal: i64 = rt.artificial_goal
        if hm[goal] >= INF:
            return math.inf
        grp_start = rt.grp_start
        grp_ids = rt.grp_ids
        has_groups = rt.has_groups
        tb_start = self._tb_start
        tb_ids = self._tb_ids
        # Unit costs: every cut's minimum cost is 1 (costs are 0 or 1).
        unit = rt.unit_cost
        # zero_ach[f]: f has a zero-cost achiever (costs only decrease).
        zero_ach = rt.zero_achieved_vec[:]
        gz = self._goal_zone
        yes = self._yes
        no = self._no
        seen = self._seen
        omark = self._op_mark
        query = self._query
        gmark = self._group_mark
        stamp = self._stamp
        total = 0
        hmax0 = hm[goal]
        backward = True
        budget = 0
        for f in range(nf):
            if hm[f] < INF:
                budget += 1
        budget = budget >> 1
        bz = self._before_zone
        cut = self._cut
        pending = self._pending
        changed = self._changed
        zf = self._stack_f
        zi = self._stack_i
        visited = self._visited
        ncut: i64 = 0
        npend: i64 = 0
        nchanged: i64 = 0
        nvis: i64 = 0
        depth: i64 = 0
        k2: i64
        k2b: i64
        while hm[goal]:
            stamp += 1
            # -- goal zone V*: backward over zero-cost achievers' supporters
            # (an explicit stack of (fact, next achiever) that visits in the
            # order of the recursion).  In backward mode the walk also
            # collects the cut candidates: the positive-cost achievers of V*.
            hg = hm[goal]
            ncut = 0
            npend = 0
            gz[goal] = stamp
            zf[0] = goal
            zi[0] = ach_start[goal]
            depth = 1
            while depth:
                top = depth - 1
                k = zi[top]
                end = ach_start[zf[top] + 1]
                pushed = False
                while k < end:
                    a = ach_ids[k]
                    k += 1
                    if cost[a]:
                        if backward and omark[a] != stamp:
                            omark[a] = stamp
                            if supc[a] < hg:
                                cut[ncut] = a
                                ncut += 1
                            elif sup[a] >= 0:
                                pending[npend] = a
                                npend += 1
                        continue
                    s = sup[a]
                    if s < 0:
                        continue
                    if tb_start[a] < tb_start[a + 1]:
                        sc = supc[a]
                        for j in range(tb_start[a], tb_start[a + 1]):
                            p = tb_ids[j]
                            if hm[p] == sc and (not zero_ach[p] or gz[p] == stamp):
                                if p != s:
                                    _relink(a, s, p, head, tail, nxt, prv)
                                    sup[a] = p
                                    s = p
                                break
                    if gz[s] != stamp:
                        gz[s] = stamp
                        zi[top] = k
                        zf[depth] = s
                        zi[depth] = ach_start[s]
                        depth += 1
                        pushed = True
                        break
                if not pushed:
                    depth -= 1
            # -- the cut: positive-cost achievers of V* whose supporter lies in
            # V0, the facts reachable from the state along supporter edges of
            # operators without effects in V*.  Every reached fact ``y`` with
            # ``hm[y] < hm[goal]`` is in V0 (its h^max justification chain
            # only uses operators whose effects cost less than ``hm[goal]``,
            # while every fact of V* costs at least ``hm[goal]``), so only
            # supporters at or above ``hm[goal]`` need a search: a backward
            # depth-first search over valid supporter edges, memoised per
            # round ("yes" for the found path, "no" for all a failed search saw).
            if backward:
                work = 0
                for k2 in range(npend):
                    o = pending[k2]
                    x = sup[o]
                    if no[x] == stamp or gz[x] == stamp:
                        continue
                    # State facts (h^max 0) need no "yes" mark: hm < hg covers them.
                    if yes[x] == stamp or hm[x] < hg:
                        cut[ncut] = o
                        ncut += 1
                        continue
                    query += 1
                    seen[x] = query
                    visited[0] = x
                    nvis = 1
                    # the path and each step's next achiever (zf/zi are free now)
                    zf[0] = x
                    zi[0] = ach_start[x]
                    depth = 1
                    found = False
                    while depth:
                        top = depth - 1
                        k = zi[top]
                        end = ach_start[zf[top] + 1]
                        descended = False
                        while k < end:
                            a = ach_ids[k]
                            k += 1
                            y = sup[a]
                            if y < 0 or seen[y] == query or no[y] == stamp or gz[y] == stamp:
                                continue
                            hits = False
                            for j in range(eff_start[a], eff_start[a + 1]):
                                if gz[eff_ids[j]] == stamp:
                                    hits = True
                                    break
                            if hits:
                                continue
                            if hm[y] < hg or yes[y] == stamp:
                                found = True
                                break
                            seen[y] = query
                            visited[nvis] = y
                            nvis += 1
                            zi[top] = k
                            zf[depth] = y
                            zi[depth] = ach_start[y]
                            depth += 1
                            descended = True
                            break
                        if found:
                            break
                        if not descended:
                            depth -= 1
                    if found:
                        for k2b in range(depth):
                            yes[zf[k2b]] = stamp
                        cut[ncut] = o
                        ncut += 1
                    else:
                        for k2b in range(nvis):
                            no[visited[k2b]] = stamp
                    work += nvis
                if work > budget:
                    # Searches see more than half the reached facts: from
                    # now on the plain forward walk over V0 is cheaper.
                    backward = False
            else:
                ncut = 0
                # the walk's stack (each fact enters it once: bz marks)
                depth = 0
                for f in start:
                    bz[f] = stamp
                    zf[depth] = f
                    depth += 1
                while depth:
                    depth -= 1
                    o = head[zf[depth]]
                    while o >= 0:
                        hits = False
                        for j in range(eff_start[o], eff_start[o + 1]):
                            if gz[eff_ids[j]] == stamp:
                                hits = True
                                break
                        if hits:
                            cut[ncut] = o
                            ncut += 1
                        else:
                            for j in range(eff_start[o], eff_start[o + 1]):
                                e = eff_ids[j]
                                if bz[e] != stamp:
                                    bz[e] = stamp
                                    zf[depth] = e
                                    depth += 1
                        o = nxt[o]
            if self._verify:
                self._check(start, cost, hm, sup, head, nxt, stamp, [cut[i] for i in range(ncut)])
            if not ncut:  # cannot happen (the goal is reachable); never loop forever
                break
            # -- cost reduction.
            if unit:
                m = 1
            else:
                m = cost[cut[0]]
                for k2 in range(ncut):
                    o = cut[k2]
                    if cost[o] < m:
                        m = cost[o]
            total += m
            if has_groups:
                nchanged = 0
                for k2 in range(ncut):
                    o = cut[k2]
                    for j in range(grp_start[o], grp_start[o + 1]):
                        c = grp_ids[j]
                        if gmark[c] != stamp:
                            gmark[c] = stamp
                            cost[c] -= m
                            changed[nchanged] = c
                            nchanged += 1
            else:
                for k2 in range(ncut):
                    cost[cut[k2]] -= m
                nchanged = ncut
            # -- incremental h^max: costs only went down.  Facts above the
            # goal's value are updated but not queued (see the module docstring).
            queue.clear()
            lowered = changed if has_groups else cut
            for k2 in range(nchanged):
                o = lowered[k2]
                k = cost[o]
                if not k:
                    for j in range(eff_start[o], eff_start[o + 1]):
                        zero_ach[eff_ids[j]] = 1
                if sup[o] < 0:
                    continue
                nc = supc[o] + k
                for j in range(eff_start[o], eff_start[o + 1]):
                    e = eff_ids[j]
                    if nc < hm[e]:
                        hm[e] = nc
                        if nc > hg:
                            continue
                        queue.push(nc, e)
            while queue.next_key():
                c = queue.key
                if c > hm[goal]:
                    break
                while True:
                    f = queue.pop(c)
                    if f < 0:
                        break
                    if hm[f] != c:
                        continue
                    nexto = head[f]
                    while nexto >= 0:
                        o = nexto
                        nexto = nxt[o]
                        old = supc[o]
                        if old <= c:
                            continue
                        best = f
                        bv = c
                        for j in range(pre_start[o], pre_start[o + 1]):
                            p = pre_ids[j]
                            v = hm[p]
                            if v > bv:
                                best = p
                                bv = v
                                # Values only go down, so none exceeds the
                                # old maximum: the first to reach it wins.
                                if v >= old:
                                    break
                        if best != f:
                            sup[o] = best
                            _relink(o, f, best, head, tail, nxt, prv)
                            if bv == old:
                                continue
                        supc[o] = bv
                        nc = bv + cost[o]
                        for j in range(eff_start[o], eff_start[o + 1]):
                            e = eff_ids[j]
                            if nc < hm[e]:
                                hm[e] = nc
                                if nc == c or nc <= hm[goal]:
                                    queue.push(nc, e)
        self._stamp = stamp
        self._query = query
        # Without cost groups LM-cut >= h^max always; with them the group-wide
        # reduction can lose to h^max (an operator needed twice), and the
        # maximum of two admissible estimates is admissible.
        return total if total >= hmax0 else hmax0

    def _check(
        self,
        start: list[int],
        cost: vec[i64],
        hm: vec[i64],
        sup: vec[i64],
        head: vec[i64],
        nxt: vec[i64],
        stamp: i64,
        cut: list[int],
    ) -> None:
        """Run :func:`_check_round` on plain lists (``verify=True``)."""
        supported: list[list[int]] = []
        for f in range(len(head)):
            ops: list[int] = []
            o = head[f]
            while o >= 0:
                ops.append(o)
                o = nxt[o]
            supported.append(ops)
        gz = [int(x) for x in self._goal_zone]
        _check_round(
            self._rt,
            start,
            [int(x) for x in cost],
            [int(x) for x in hm],
            [int(x) for x in sup],
            supported,
            gz,
            stamp,
            cut,
        )
        self.rounds_verified += 1
