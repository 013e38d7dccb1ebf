"""The delete relaxation of a :class:`~delta.planning.task.GroundTask` as flat lists.

All delete-relaxation heuristics (h^max, LM-cut, h^FF) work on the same
*relaxed task*, built once per ground task:

* relaxed facts ``0 .. n-1`` are the task's fact ids.  When some fact ``f``
  occurs negatively (a negative precondition, effect condition, axiom body
  or goal), relaxed fact ``n + f`` is its *complement* "``f`` is false": true
  in a state without ``f``, added by every operator that deletes ``f``, and
  used for the negative occurrences.  This is what a multi-valued (SAS+)
  encoding gives the relaxation for free ("the atom is false" is a value of
  its variable), and it is what makes Fast Downward's LM-cut see, for
  example, that a full hand must be emptied before the next pick.  The last
  two relaxed facts are an artificial precondition (true in every state)
  given to every relaxed operator without precondition, and the artificial
  goal;
* a *relaxed operator* has positive preconditions, add effects and a cost.
  A ground operator without conditional effects gives one relaxed operator.
  An operator with conditional effects gives one relaxed *copy* for its
  unconditional add effects and one copy per conditional effect (precondition
  plus effect condition -> the effect's adds).  All copies of one operator
  form a *cost group*: they always have the same (current) cost, and cost
  changes made by LM-cut apply to the whole group (see
  :mod:`delta.planning.heuristics.lmcut` for why that is admissible);
* every ground axiom ``body -> head`` is a zero-cost relaxed operator;
* the goal operator (goal facts -> artificial goal, cost 0) is the last one;
* operators that are not *relevant* (add no fact from which the goal is
  reachable backwards through preconditions) are dropped: no relaxed plan
  needs them, so no estimate changes.

Negative conditions on derived facts are dropped (no operator deletes a
derived fact): that only makes the relaxation weaker, so every admissible
estimate stays admissible.  The complements keep the relaxation sound: in
every real state a complement holds exactly when its fact is false, and a
real step that deletes a fact adds its complement in the relaxation, so
every real plan is a relaxed plan.

Rows are stored twice, indexed by integers: as lists of tuples (read by
h^max, h^FF and LM-cut's verify mode) and as flat native-int vectors with
row offsets (CSR, read by the compiled LM-cut).  The construction is part
of every search's time, so it allocates nothing per operator beyond its two
rows: stamp marks in vectors find duplicates, and the per-fact operator
lists are CSR transposes built by counting.
"""

from __future__ import annotations

from typing import Final

from librt.vecs import append, vec
from mypy_extensions import i64

from delta.errors import CostRangeError, UnsupportedFeatureError
from delta.pddl.model import Atom
from delta.planning.task import GroundAxiom, GroundConditionalEffect, GroundOperator, GroundTask

INF: Final = 1 << 60
"""The internal "unreached" cost (an int, so comparisons stay int-int)."""


# Rows are typed as lists of tuples (not ``Sequence``): compiled, a loop over
# a list or tuple indexes it directly instead of going through an iterator.


def _csr(rows: list[tuple[int, ...]]) -> tuple[vec[i64], vec[i64]]:
    """Rows of ids as one flat vector: row ``r`` is ``ids[start[r]:start[r + 1]]``."""
    total: i64 = 0
    for row in rows:
        total += len(row)
    start = vec[i64]([0] * (len(rows) + 1))
    ids = vec[i64]([0] * total)
    k: i64 = 0
    for r, row in enumerate(rows):
        for x in row:
            ids[k] = x
            k += 1
        start[r + 1] = k
    return start, ids


def _transpose(rows: list[tuple[int, ...]], width: int) -> tuple[vec[i64], vec[i64]]:
    """The CSR rows of the transpose: row ``f`` lists the rows containing ``f``, in order."""
    count = vec[i64]([0] * (width + 1))
    for row in rows:
        for x in row:
            count[x + 1] += 1
    f: i64
    for f in range(width):
        count[f + 1] += count[f]
    fill = count[:]
    ids = vec[i64]([0] * count[width])
    for r, row in enumerate(rows):
        for x in row:
            ids[fill[x]] = r
            fill[x] += 1
    return count, ids


def _rows(start: vec[i64], ids: vec[i64]) -> list[tuple[int, ...]]:
    """The CSR rows as tuples."""
    out: list[tuple[int, ...]] = []
    for r in range(len(start) - 1):
        out.append(tuple([ids[k] for k in range(start[r], start[r + 1])]))
    return out


def _unique(ids: tuple[int, ...] | list[int]) -> list[int]:
    """``ids`` without repetitions, first occurrence kept."""
    seen: set[int] = set()
    out: list[int] = []
    for i in ids:
        if i not in seen:
            seen.add(i)
            out.append(i)
    return out


def _set_flags(flags: vec[i64], ids: tuple[int, ...], value: i64) -> None:
    """``flags[f] = value`` for every ``f`` in ``ids``."""
    for f in ids:
        flags[f] = value


def _sort_by_key(items: list[int], key: vec[i64]) -> None:
    """Sort ``items`` in place by ``key[item]`` (insertion sort, for short rows; keys are distinct)."""
    i: i64
    for i in range(1, len(items)):
        x = items[i]
        kx = key[x]
        j: i64 = i - 1
        while j >= 0 and key[items[j]] > kx:
            items[j + 1] = items[j]
            j -= 1
        items[j + 1] = x


def _sorted_by_name(ops: tuple[GroundOperator, ...]) -> bool:
    """True if ``ops`` are already in ``(action, args)`` order (a stable sort would keep them)."""
    for i in range(1, len(ops)):
        a = ops[i - 1]
        b = ops[i]
        x: str = a.action
        y: str = b.action
        if x > y or (x == y and a.args > b.args):
            return False
    return True


def _precondition_keys(task: GroundTask) -> list[int]:
    """Sort keys of the relaxed facts ``0 .. 2n-1`` for the precondition rows.

    LM-cut's value depends on how ties between equally expensive
    preconditions are broken (see lmcut.py), and that depends on the order of
    each row.  Fact ids are alphabetical by predicate, which says nothing
    about the task, so rows are ordered by the *causal graph of the
    predicates* instead: an arc ``p -> q`` when an action reads (or changes)
    ``p`` and changes ``q``.  Predicates come in topological order of its
    strongly connected components, sources first (a fact an action needs
    before one it produces), then by fact id; a complement comes right after
    its fact.  This is the order Fast Downward's translator gives its
    variables (sources of the causal graph first), and on the shared tasks it
    keeps LM-cut's initial values equal to Fast Downward's as often as the
    id order did, while on the DELTA sub-problems the expansions become Fast
    Downward's.
    """
    facts: tuple[Atom, ...] = task.facts
    n: i64 = len(facts)
    pred_id: dict[str, int] = {}
    pred_of = vec[i64]()
    for atom in facts:
        name: str = atom.predicate
        i = pred_id.get(name)
        if i is None:
            i = len(pred_id)
            pred_id[name] = i
        pred_of = append(pred_of, i)
    k: i64 = len(pred_id)
    # succ[p]: the bitset of the predicates q with an arc p -> q.
    succ: list[int] = [0] * k
    # The predicates an action reads or writes, listed once each (a stamp per
    # action marks the ones listed), and the bitset of those it writes.
    mark = vec[i64]([0] * k)
    stamp: i64 = 0
    seen_actions: set[str] = set()
    ops: tuple[GroundOperator, ...] = task.operators
    for op in ops:
        # Ground operators of one action share their predicates (up to
        # literals grounding removed), so the first one stands for them all.
        action: str = op.action
        if action in seen_actions:
            continue
        seen_actions.add(action)
        stamp += 1
        touched: list[int] = []
        writes = _list_predicates(op.add, pred_of, mark, stamp, touched)
        writes |= _list_predicates(op.delete, pred_of, mark, stamp, touched)
        _list_predicates(op.pre, pred_of, mark, stamp, touched)
        _list_predicates(op.pre_neg, pred_of, mark, stamp, touched)
        ces: tuple[GroundConditionalEffect, ...] = op.cond_effects
        for ce in ces:
            writes |= _list_predicates(ce.add, pred_of, mark, stamp, touched)
            writes |= _list_predicates(ce.delete, pred_of, mark, stamp, touched)
            _list_predicates(ce.cond, pred_of, mark, stamp, touched)
            _list_predicates(ce.cond_neg, pred_of, mark, stamp, touched)
        for a in touched:
            succ[a] |= writes & ~(1 << a)
    position = _scc_positions(succ)
    keys = [0] * (2 * n)
    f: i64
    for f in range(n):
        key = (position[pred_of[f]] * n + f) * 2
        keys[f] = key
        keys[n + f] = key + 1
    return keys


def _list_predicates(
    ids: tuple[int, ...], pred_of: vec[i64], mark: vec[i64], stamp: i64, out: list[int]
) -> int:
    """The bitset of the predicates of the facts ``ids``.

    Each predicate not yet marked with ``stamp`` is marked and appended to
    ``out``, so ``out`` lists an action's predicates once each.
    """
    m = 0
    p: i64
    for f in ids:
        p = pred_of[f]
        bit: int = p  # a Python int: ``1 << p`` on an i64 would overflow past 62
        m |= 1 << bit
        if mark[p] != stamp:
            mark[p] = stamp
            out.append(p)
    return m


def _scc_positions(succ: list[int]) -> list[int]:
    """Position of each node's strongly connected component in topological order, sources first.

    ``succ[v]`` is the bitset of ``v``'s successors, visited in increasing
    order.  Tarjan's algorithm with an explicit stack of ``(node, next
    successor to try)`` in two native vectors (it emits components sinks first).
    """
    k: i64 = len(succ)
    index = vec[i64]([-1] * k)
    low = vec[i64]([0] * k)
    on_stack = vec[i64]([0] * k)
    stack = vec[i64]([0] * k)
    top: i64 = 0
    work_v = vec[i64]([0] * k)
    work_j = vec[i64]([0] * k)
    depth: i64 = 0
    comp_of = vec[i64]([-1] * k)
    n_comps: i64 = 0
    counter: i64 = 0
    root: i64
    v: i64
    j: i64
    w: i64
    for root in range(k):
        if index[root] >= 0:
            continue
        index[root] = counter
        low[root] = counter
        counter += 1
        stack[top] = root
        top += 1
        on_stack[root] = 1
        work_v[0] = root
        work_j[0] = 0
        depth = 1
        while depth:
            v = work_v[depth - 1]
            j = work_j[depth - 1]
            # Python ints (there may be more than 63 predicates): mypyc would
            # turn an int combined with an i64 into an i64.
            shift: int = j
            bits: int = succ[v] >> shift
            if bits:
                # the next successor: the lowest set bit at or above j
                w = j + (bits & -bits).bit_length() - 1
                work_j[depth - 1] = w + 1
                if index[w] < 0:
                    index[w] = counter
                    low[w] = counter
                    counter += 1
                    stack[top] = w
                    top += 1
                    on_stack[w] = 1
                    work_v[depth] = w
                    work_j[depth] = 0
                    depth += 1
                elif on_stack[w] and index[w] < low[v]:
                    low[v] = index[w]
                continue
            depth -= 1
            if depth:
                u = work_v[depth - 1]
                if low[v] < low[u]:
                    low[u] = low[v]
            if low[v] == index[v]:
                while True:
                    top -= 1
                    w = stack[top]
                    on_stack[w] = 0
                    comp_of[w] = n_comps
                    if w == v:
                        break
                n_comps += 1
    return [n_comps - 1 - comp_of[x] for x in range(k)]


class RelaxedTask:
    """Flat-list delete relaxation of a ground task (see the module docstring)."""

    __slots__ = (
        "_pre_of",
        "ach_ids",
        "ach_start",
        "artificial_goal",
        "artificial_pre",
        "base_cost",
        "complement_mask",
        "complement_shift",
        "cost_overflow",
        "cost_vec",
        "eff_ids",
        "eff_start",
        "effects",
        "goal_op",
        "group",
        "grp_ids",
        "grp_start",
        "has_groups",
        "num_facts",
        "num_ops",
        "num_pre",
        "num_pre_vec",
        "owner",
        "pre_ids",
        "pre_of_ids",
        "pre_of_start",
        "pre_start",
        "preconditions",
        "unit_cost",
        "zero_achieved_vec",
    )

    def __init__(self, task: GroundTask) -> None:
        # Annotated: the task's class is not compiled with this module, so
        # mypyc would otherwise treat these as arbitrary objects.
        n: int = task.num_facts
        ops: tuple[GroundOperator, ...] = task.operators
        # Operator fields are read into annotated locals for the same reason
        # (a loop over a known tuple indexes it; an unknown object iterates).
        ids: tuple[int, ...]
        ces: tuple[GroundConditionalEffect, ...]
        f: i64
        c: i64
        o: i64
        # isneg[f]: f occurs negatively (and is not derived), so it gets a
        # complement, relaxed fact n + f.
        isneg = vec[i64]([0] * n)
        _set_flags(isneg, task.goal_neg, 1)
        for op in ops:
            _set_flags(isneg, op.pre_neg, 1)
            ces = op.cond_effects
            for ce in ces:
                _set_flags(isneg, ce.cond_neg, 1)
        axioms: tuple[GroundAxiom, ...] = task.axioms
        for ax in axioms:
            _set_flags(isneg, ax.body_neg, 1)
        _set_flags(isneg, task.derived, 0)
        negated = [g for g in range(n) if isneg[g]]
        comp_mask = 0
        for g in negated:  # a Python int: a native shift would overflow
            comp_mask |= 1 << g
        self.complement_mask = comp_mask
        self.complement_shift = n
        top: i64 = 2 * n if negated else n
        self.artificial_pre = top
        self.artificial_goal = top + 1
        self.num_facts = top + 2
        nrf: i64 = top + 2

        def comp(fs: tuple[int, ...] | list[int] | set[int]) -> list[int]:
            return [n + f for f in fs if isneg[f]]

        # Precondition rows are sorted by these keys (only LM-cut's
        # tie-breaking depends on the order; see _precondition_keys).
        order_key = vec[i64](_precondition_keys(task))

        def row(pre: list[int]) -> tuple[int, ...]:
            if not pre:
                return (top,)
            if len(pre) > 16:
                pre.sort(key=lambda x: order_key[x])
            elif len(pre) > 1:
                _sort_by_key(pre, order_key)
            return tuple(pre)

        pres: list[tuple[int, ...]] = []
        effs: list[tuple[int, ...]] = []
        costs: list[int] = []
        owner: list[int] = []
        # groups[r]: the rows of r's cost group; () for a group of r alone.
        groups: list[tuple[int, ...]] = []
        has_groups = False

        def add(pre: list[int], eff: list[int], cost: int, own: int) -> int:
            pre_set = set(pre)
            eff_u = [e for e in _unique(eff) if e not in pre_set]
            if not eff_u:
                return -1
            pres.append(row(list(pre)))
            effs.append(tuple(eff_u))
            costs.append(cost)
            owner.append(own)
            groups.append(())
            return len(pres) - 1

        op_costs: list[int] = []
        for op in ops:
            cost_value: object = op.cost
            if not isinstance(cost_value, int) or cost_value < 0:
                raise UnsupportedFeatureError(
                    f"operator {op.name}: cost {op.cost!r} is not a non-negative integer "
                    "(the relaxation heuristics need integer costs; grounding ensures them)"
                )
            op_costs.append(cost_value)
        # Fast Downward's translator sorts operators by name; visiting them in
        # the same order makes tie-breaking (and so LM-cut values) agree more often.
        order: list[int] = list(range(len(ops)))
        if not _sorted_by_name(ops):
            order.sort(key=lambda i: (ops[i].action, ops[i].args))
        # Marks with a per-operator stamp: in the precondition, in the effects,
        # among the (positive) add effects.
        in_pre = vec[i64]([0] * nrf)
        in_eff = vec[i64]([0] * nrf)
        in_add = vec[i64]([0] * nrf)
        stamp: i64 = 0
        for index in order:
            op = ops[index]
            stamp += 1
            pre: list[int] = []
            ids = op.pre
            for f in ids:
                if in_pre[f] != stamp:
                    in_pre[f] = stamp
                    pre.append(f)
            ids = op.pre_neg
            for f in ids:
                if isneg[f]:
                    c = n + f
                    if in_pre[c] != stamp:
                        in_pre[c] = stamp
                        pre.append(c)
            ces = op.cond_effects
            if ces:
                members: list[int] = []
                unconditional = list(op.add)
                if negated:
                    unconditional += comp(set(op.delete).difference(op.add))
                conditional: list[tuple[list[int], list[int]]] = []
                for ce in ces:
                    ce_adds = [*ce.add, *comp(set(ce.delete).difference(ce.add))]
                    if not ce_adds:
                        continue
                    cond = [
                        x for x in _unique([*ce.cond, *comp(ce.cond_neg)]) if in_pre[x] != stamp
                    ]
                    if not cond:
                        unconditional.extend(ce_adds)
                    else:
                        conditional.append((pre + cond, ce_adds))
                r = add(pre, unconditional, op_costs[index], index)
                if r >= 0:
                    members.append(r)
                for cpre, cadd in conditional:
                    r = add(cpre, cadd, op_costs[index], index)
                    if r >= 0:
                        members.append(r)
                if len(members) > 1:
                    has_groups = True
                    group = tuple(members)
                    for r in members:
                        groups[r] = group
                continue
            # The common case: add effects not in the precondition, first
            # occurrence kept, then the complements of the deleted facts.
            eff: list[int] = []
            ids = op.add
            for f in ids:
                in_add[f] = stamp
                if in_pre[f] != stamp and in_eff[f] != stamp:
                    in_eff[f] = stamp
                    eff.append(f)
            if negated:
                # Complements of deleted (and not added) negated facts, in the
                # iteration order of the set of deleted facts.
                k: i64 = 0
                last: i64 = -1
                ids = op.delete
                for f in ids:
                    if isneg[f] and in_add[f] != stamp:
                        k += 1
                        last = f
                if k == 1:
                    c = n + last
                    if in_pre[c] != stamp and in_eff[c] != stamp:
                        in_eff[c] = stamp
                        eff.append(c)
                elif k > 1:
                    for f in set(ids).difference(op.add):
                        if isneg[f]:
                            c = n + f
                            if in_pre[c] != stamp and in_eff[c] != stamp:
                                in_eff[c] = stamp
                                eff.append(c)
            if not eff:
                continue
            pres.append(row(pre))
            effs.append(tuple(eff))
            costs.append(op_costs[index])
            owner.append(index)
            groups.append(())

        for ax in axioms:
            add(_unique([*ax.body, *comp(ax.body_neg)]), [ax.head], 0, -1)

        goal_pre = _unique([*task.goal, *comp(task.goal_neg)])
        # The goal operator's row keeps decreasing fact ids: with it, initial
        # values agree with Fast Downward's on more shared tasks (92 of 100
        # against 91 in causal order and 90 in reverse causal order).
        pres.append(tuple(sorted(goal_pre, reverse=True)) if goal_pre else (top,))
        effs.append((top + 1,))
        costs.append(0)
        owner.append(-1)
        groups.append(())

        # Relevance: only operators that add a fact from which the goal can be
        # reached backwards (through preconditions) can matter; the others are
        # in no relaxed plan, so dropping them changes no estimate.
        ach_start, ach_ids = _transpose(effs, nrf)
        nall: i64 = len(pres)
        relevant = vec[i64]([0] * nall)
        seen_fact = vec[i64]([0] * nrf)
        seen_fact[top + 1] = 1
        todo: list[int] = [top + 1]
        nkeep: i64 = 0
        while todo:
            f = todo.pop()
            for k2 in range(ach_start[f], ach_start[f + 1]):
                o = ach_ids[k2]
                if not relevant[o]:
                    relevant[o] = 1
                    nkeep += 1
                    for q in pres[o]:
                        if not seen_fact[q]:
                            seen_fact[q] = 1
                            todo.append(q)
        if nkeep < nall:
            keep = [o for o in range(nall) if relevant[o]]
            new_id = vec[i64]([-1] * nall)
            for i, o in enumerate(keep):
                new_id[o] = i
            pres = [pres[o] for o in keep]
            effs = [effs[o] for o in keep]
            costs = [costs[o] for o in keep]
            owner = [owner[o] for o in keep]
            if has_groups:
                groups = [tuple([new_id[m] for m in groups[o] if new_id[m] >= 0]) for o in keep]
            ach_start, ach_ids = _transpose(effs, nrf)
        if has_groups:
            groups = [g if len(g) > 1 else (r,) for r, g in enumerate(groups)]
            has_groups = any(len(g) > 1 for g in groups)
        self.goal_op = len(pres) - 1

        nops: i64 = len(pres)
        self.num_ops = nops
        self.preconditions = pres
        self.effects = effs
        self.base_cost = costs
        self.owner = owner
        self.has_groups = has_groups
        self.num_pre = [len(p) for p in pres]
        self.unit_cost = all(x == 0 or x == 1 for x in costs)
        # The rows as flat native-int vectors (the compiled LM-cut indexes
        # these; row r of X is X_ids[X_start[r]:X_start[r + 1]]).
        self.pre_start, self.pre_ids = _csr(pres)
        self.eff_start, self.eff_ids = _csr(effs)
        self.pre_of_start, self.pre_of_ids = _transpose(pres, nrf)
        self._pre_of: list[tuple[int, ...]] | None = None
        self.ach_start = ach_start
        self.ach_ids = ach_ids
        if has_groups:
            self.group = groups
            self.grp_start, self.grp_ids = _csr(groups)
        else:
            self.group = [(r,) for r in range(nops)]
            self.grp_start = vec[i64]([0] * (nops + 1))
            self.grp_ids = vec[i64]([0] * nops)
            for o in range(nops):
                self.grp_start[o + 1] = o + 1
                self.grp_ids[o] = o
        num_pre = vec[i64]([0] * nops)
        cost = vec[i64]([0] * nops)
        zero = vec[i64]([0] * nrf)
        # The native-int heuristics (h^max, LM-cut) are exact while no value
        # reaches INF; no estimate exceeds the sum of all costs.  Past that
        # they refuse the task (see check_cost_range); the cost vector is
        # then left at zero.
        total: int = 0
        big: int = 0
        for o in range(nops):
            total += costs[o]
            if costs[o] > costs[big]:
                big = o
        self.cost_overflow: tuple[int, int] | None = None
        if total >= INF:
            self.cost_overflow = (owner[big], costs[big])
        for o in range(nops):
            num_pre[o] = len(pres[o])
            if total >= INF:
                c = 0
            else:
                c = costs[o]
            cost[o] = c
            if c == 0:
                for e in effs[o]:
                    zero[e] = 1
        self.num_pre_vec = num_pre
        self.cost_vec = cost
        self.zero_achieved_vec = zero

    def check_cost_range(self, task: GroundTask, heuristic: str) -> None:
        """Raise :class:`~delta.errors.CostRangeError` when the costs are too large for ``heuristic``.

        h^max and LM-cut compute on native 64-bit integers; they are exact
        while the sum of all operator costs stays below :data:`INF` (no
        estimate exceeds it).
        """
        over = self.cost_overflow
        if over is None:
            return
        owner, value = over
        name = task.operators[owner].name if owner >= 0 else "an axiom"
        raise CostRangeError(
            f"action {name}: cost {value} is too large for the {heuristic} heuristic "
            f"(its native integers are exact while the sum of all action costs stays "
            f"below 2**60 = {INF}); use --heuristic blind or ff, whose arithmetic is exact "
            "at any size"
        )

    @property
    def pre_of(self) -> list[tuple[int, ...]]:
        """Row ``f``: the operators with precondition ``f``, in increasing order."""
        rows = self._pre_of
        if rows is None:
            rows = _rows(self.pre_of_start, self.pre_of_ids)
            self._pre_of = rows
        return rows

    @property
    def achievers(self) -> list[tuple[int, ...]]:
        """Row ``f``: the operators that add ``f``, in increasing order."""
        return _rows(self.ach_start, self.ach_ids)

    @property
    def zero_achieved(self) -> list[bool]:
        """Entry ``f``: some operator of base cost 0 adds ``f``."""
        return [bool(z) for z in self.zero_achieved_vec]

    def facts(self, state: int) -> list[int]:
        """The relaxed facts true in ``state``: its facts and the complements of its false ones."""
        mask = self.complement_mask
        if mask:
            state |= (~state & mask) << self.complement_shift
        return state_facts(state)


def state_facts(state: int) -> list[int]:
    """The fact ids set in ``state`` (not negative) in increasing order.

    The bitset is read as bytes (one conversion), so the loop runs on native
    ints; the zero bytes of a sparse state cost one test each.
    """
    out: list[int] = []
    if state <= 0:
        return out
    nbytes: i64 = (state.bit_length() + 7) >> 3
    raw = state.to_bytes(nbytes, "little")
    i: i64
    b: i64
    f: i64
    for i in range(nbytes):
        b = raw[i]
        f = i << 3
        while b:
            if b & 1:
                out.append(f)
            b >>= 1
            f += 1
    return out
