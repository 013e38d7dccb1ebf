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

Everything is stored in plain lists indexed by integers, which is what makes
the pure-Python inner loops fast.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

from librt.vecs import append, vec
from mypy_extensions import i64

from delta.errors import UnsupportedFeatureError
from delta.planning.task import GroundTask

INF: Final = 1 << 60
"""The internal "unreached" cost (an int, so comparisons stay int-int)."""


def _csr(rows: Sequence[Sequence[int]]) -> tuple[vec[i64], vec[i64]]:
    """Rows of ids as one flat vector: row ``r`` is ``ids[start[r]:start[r + 1]]``."""
    start = vec[i64]([0])
    ids = vec[i64]()
    for row in rows:
        for x in row:
            ids = append(ids, x)
        start = append(start, len(ids))
    return start, ids


def _unique(ids: tuple[int, ...] | list[int]) -> list[int]:
    """``ids`` without repetitions, first occurrence kept."""
    seen: set[int] = set()
    out: list[int] = []
    for i in ids:
        if i not in seen:
            seen.add(i)
            out.append(i)
    return out


class RelaxedTask:
    """Flat-list delete relaxation of a ground task (see the module docstring)."""

    __slots__ = (
        "ach_ids",
        "ach_start",
        "achievers",
        "artificial_goal",
        "artificial_pre",
        "base_cost",
        "complement_mask",
        "complement_shift",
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
        "pre_of",
        "pre_of_ids",
        "pre_of_start",
        "pre_start",
        "preconditions",
        "unit_cost",
        "zero_achieved",
        "zero_achieved_vec",
    )

    def __init__(self, task: GroundTask) -> None:
        # Annotated: the task's class is not compiled with this module, so
        # mypyc would otherwise treat these as arbitrary objects.
        n: int = task.num_facts
        ops = task.operators
        derived = set(task.derived)
        negated: set[int] = set(task.goal_neg)
        for op in ops:
            negated.update(op.pre_neg)
            for ce in op.cond_effects:
                negated.update(ce.cond_neg)
        for ax in task.axioms:
            negated.update(ax.body_neg)
        negated -= derived
        # Complement of fact f: relaxed fact n + f (only for negated facts).
        comp_mask = 0
        for f in negated:
            comp_mask |= 1 << f
        self.complement_mask = comp_mask
        self.complement_shift = n
        top = 2 * n if negated else n
        self.artificial_pre = top
        self.artificial_goal = top + 1
        self.num_facts = top + 2

        def comp(fs: tuple[int, ...] | list[int] | set[int]) -> list[int]:
            return [n + f for f in fs if f in negated]

        pres: list[tuple[int, ...]] = []
        effs: list[tuple[int, ...]] = []
        costs: list[int] = []
        owner: list[int] = []
        groups: list[tuple[int, ...]] = []
        has_groups = False

        def add(pre: list[int], eff: list[int], cost: int, own: int) -> int:
            pre_set = set(pre)
            eff_u = [e for e in _unique(eff) if e not in pre_set]
            if not eff_u:
                return -1
            # Preconditions in decreasing fact id order: the order matters
            # only for LM-cut's tie-breaking (see lmcut.py).
            pres.append(tuple(sorted(pre, reverse=True)) if pre else (top,))
            effs.append(tuple(eff_u))
            costs.append(cost)
            owner.append(own)
            groups.append(())
            return len(pres) - 1

        for op in ops:
            if not isinstance(op.cost, int) or op.cost < 0:
                raise UnsupportedFeatureError(
                    f"operator {op.name}: cost {op.cost!r} is not a non-negative integer "
                    "(the relaxation heuristics need integer costs; grounding ensures them)"
                )
        # Fast Downward's translator sorts operators by name; visiting them in
        # the same order makes tie-breaking (and so LM-cut values) agree more often.
        order = sorted(range(len(ops)), key=lambda i: (ops[i].action, ops[i].args))
        for index in order:
            op = ops[index]
            opre: tuple[int, ...] = op.pre
            oneg: tuple[int, ...] = op.pre_neg
            oadd: tuple[int, ...] = op.add
            odel: tuple[int, ...] = op.delete
            pre = list(opre)
            for f in oneg:
                if f in negated:
                    pre.append(n + f)
            if len(pre) > 1 and len(set(pre)) < len(pre):
                pre = _unique(pre)
            adds = list(oadd)
            if negated:
                for f in set(odel).difference(oadd):
                    if f in negated:
                        adds.append(n + f)
            if not op.cond_effects:
                # The common case, inlined (same result as ``add`` below).
                pre_set = set(pre)
                eff_u: list[int] = []
                for e in adds:
                    if e not in pre_set and e not in eff_u:
                        eff_u.append(e)
                if not eff_u:
                    continue
                r = len(pres)
                pres.append(tuple(sorted(pre, reverse=True)) if pre else (top,))
                effs.append(tuple(eff_u))
                costs.append(op.cost)
                owner.append(index)
                groups.append((r,))
                continue
            unconditional = adds
            conditional: list[tuple[list[int], list[int]]] = []
            for ce in op.cond_effects:
                ce_adds = [*ce.add, *comp(set(ce.delete).difference(ce.add))]
                if not ce_adds:
                    continue
                cond = [c for c in _unique([*ce.cond, *comp(ce.cond_neg)]) if c not in pre]
                if not cond:
                    unconditional.extend(ce_adds)
                else:
                    conditional.append((pre + cond, ce_adds))
            members: list[int] = []
            r = add(pre, unconditional, op.cost, index)
            if r >= 0:
                members.append(r)
            for cpre, cadd in conditional:
                r = add(cpre, cadd, op.cost, index)
                if r >= 0:
                    members.append(r)
            if len(members) > 1:
                has_groups = True
            for r in members:
                groups[r] = tuple(members)

        for ax in task.axioms:
            r = add(_unique([*ax.body, *comp(ax.body_neg)]), [ax.head], 0, -1)
            if r >= 0:
                groups[r] = (r,)

        goal_pre = _unique([*task.goal, *comp(task.goal_neg)])
        pres.append(tuple(sorted(goal_pre, reverse=True)) if goal_pre else (top,))
        effs.append((top + 1,))
        costs.append(0)
        owner.append(-1)
        groups.append((len(pres) - 1,))

        # Relevance: only operators that add a fact from which the goal can be
        # reached backwards (through preconditions) can matter; the others are
        # in no relaxed plan, so dropping them changes no estimate.
        nrf = top + 2
        adders: list[list[int]] = [[] for _ in range(nrf)]
        for o, es in enumerate(effs):
            for e in es:
                adders[e].append(o)
        relevant = [False] * len(pres)
        seen_fact = [False] * nrf
        seen_fact[top + 1] = True
        todo = [top + 1]
        while todo:
            for o in adders[todo.pop()]:
                if not relevant[o]:
                    relevant[o] = True
                    for q in pres[o]:
                        if not seen_fact[q]:
                            seen_fact[q] = True
                            todo.append(q)
        keep = [o for o in range(len(pres)) if relevant[o]]
        new_id = {o: i for i, o in enumerate(keep)}
        pres = [pres[o] for o in keep]
        effs = [effs[o] for o in keep]
        costs = [costs[o] for o in keep]
        owner = [owner[o] for o in keep]
        if has_groups:
            groups = [tuple([new_id[m] for m in groups[o] if m in new_id]) for o in keep]
            has_groups = any(len(g) > 1 for g in groups)
        else:
            groups = [(i,) for i in range(len(keep))]
        self.goal_op = len(pres) - 1

        nops = len(pres)
        self.num_ops = nops
        self.preconditions = pres
        self.effects = effs
        self.base_cost = costs
        self.owner = owner
        self.group = groups
        self.has_groups = has_groups
        self.num_pre = [len(p) for p in pres]
        self.unit_cost = all(c == 0 or c == 1 for c in costs)
        pre_of: list[list[int]] = [[] for _ in range(nrf)]
        achievers: list[list[int]] = [[] for _ in range(nrf)]
        for o in range(nops):
            for p in pres[o]:
                pre_of[p].append(o)
            for e in effs[o]:
                achievers[e].append(o)
        self.pre_of = [tuple(x) for x in pre_of]
        self.achievers = [tuple(x) for x in achievers]
        self.zero_achieved = [any(costs[o] == 0 for o in achievers[f]) for f in range(nrf)]
        # The same lists as flat native-int vectors (the compiled LM-cut
        # indexes these; row r of X is X_ids[X_start[r]:X_start[r + 1]]).
        self.pre_start, self.pre_ids = _csr(pres)
        self.eff_start, self.eff_ids = _csr(effs)
        self.pre_of_start, self.pre_of_ids = _csr(self.pre_of)
        self.ach_start, self.ach_ids = _csr(self.achievers)
        self.grp_start, self.grp_ids = _csr(groups)
        self.num_pre_vec = vec[i64](self.num_pre)
        self.cost_vec = vec[i64](costs)
        self.zero_achieved_vec = vec[i64]([1 if z else 0 for z in self.zero_achieved])

    def facts(self, state: int) -> list[int]:
        """The relaxed facts true in ``state``: its facts and the complements of its false ones."""
        mask = self.complement_mask
        if mask:
            state |= (~state & mask) << self.complement_shift
        return state_facts(state)


def state_facts(state: int) -> list[int]:
    """The fact ids set in ``state`` in increasing order (fast for wide bitsets)."""
    bits = bin(state)[:1:-1]
    out: list[int] = []
    i = bits.find("1")
    while i >= 0:
        out.append(i)
        i = bits.find("1", i + 1)
    return out
