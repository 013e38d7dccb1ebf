"""The ground (propositional) task that search and heuristics work on.

Grounding (:mod:`delta.planning.grounding`) turns a lifted
:class:`~delta.pddl.Domain` and :class:`~delta.pddl.Problem` into a
:class:`GroundTask`:

* every reachable ground atom gets an integer *fact id* (``task.facts[i]`` is
  the :class:`~delta.pddl.Atom`);
* a *state* is a Python ``int`` used as a bitset: fact ``i`` is true in state
  ``s`` iff ``s >> i & 1``;
* every :class:`GroundOperator` keeps the lifted action name and arguments, so
  a plan prints as ``(pick robot mop bathroom_1)``.

Semantics of applying operator ``o`` in state ``s`` (PDDL: deletes first, then
adds, conditions evaluated in ``s``)::

    applicable(o, s) = (s & o.pre_mask) == o.pre_mask and not (s & o.pre_neg_mask)
    s' = (s & ~del) | add        where add/del include the conditional effects
                                 whose conditions hold in s

Derived predicates (axioms), when present, are evaluated after each
transition by :meth:`GroundTask.close` (a least fixpoint by strata); their
facts are listed in :attr:`GroundTask.derived`.

Artificial operators: grounding may add operators whose ``action`` starts
with ``"__"`` (e.g. ``__goal``, which achieves the fact ``(__goal-achieved)``
when a disjunctive or quantified goal holds).  They cost 0 and are not steps
of the user's plan: drop them when a plan is mapped back to PDDL actions.
Facts whose predicate starts with ``"__"`` (``__goal-achieved``,
``__aux-N`` auxiliary derived facts) are artificial as well.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

from delta.pddl.model import Atom

__all__ = [
    "GroundAxiom",
    "GroundConditionalEffect",
    "GroundOperator",
    "GroundTask",
    "GroundingStats",
    "ids_of",
    "is_artificial",
    "mask_of",
]


def mask_of(ids: Iterable[int]) -> int:
    """The bitset with exactly the given fact ids set."""
    m = 0
    for i in ids:
        m |= 1 << i
    return m


def _tuples(obj: object, fields: tuple[str, ...]) -> None:
    """Turn the given sequence fields of ``obj`` into tuples (hand-built tasks may pass lists).

    The compiled planner modules read these fields as tuples.
    """
    for name in fields:
        value = getattr(obj, name)
        if type(value) is not tuple:
            object.__setattr__(obj, name, tuple(value))


def ids_of(mask: int) -> Iterator[int]:
    """The fact ids set in ``mask``, in increasing order."""
    i = 0
    while mask:
        low = mask & -mask
        i = low.bit_length() - 1
        yield i
        mask ^= low


@dataclass(frozen=True, slots=True)
class GroundConditionalEffect:
    """``(when (and cond... (not cond_neg)...) (and add... (not delete)...))`` on fact ids."""

    cond: tuple[int, ...]
    cond_neg: tuple[int, ...]
    add: tuple[int, ...]
    delete: tuple[int, ...]
    cond_mask: int = field(init=False, repr=False, compare=False)
    cond_neg_mask: int = field(init=False, repr=False, compare=False)
    add_mask: int = field(init=False, repr=False, compare=False)
    del_mask: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _tuples(self, ("cond", "cond_neg", "add", "delete"))
        object.__setattr__(self, "cond_mask", mask_of(self.cond))
        object.__setattr__(self, "cond_neg_mask", mask_of(self.cond_neg))
        object.__setattr__(self, "add_mask", mask_of(self.add))
        object.__setattr__(self, "del_mask", mask_of(self.delete))

    def fires(self, state: int) -> bool:
        """True if the condition holds in ``state``."""
        return (state & self.cond_mask) == self.cond_mask and not state & self.cond_neg_mask


@dataclass(frozen=True, slots=True)
class GroundOperator:
    """A ground action instance.

    ``pre``/``pre_neg`` are the fact ids that must be true/false; ``add`` and
    ``delete`` the unconditional effects; ``cond_effects`` the conditional
    ones.  ``cost`` is the action cost (1 when the domain has no costs).
    """

    action: str
    args: tuple[str, ...]
    pre: tuple[int, ...]
    pre_neg: tuple[int, ...]
    add: tuple[int, ...]
    delete: tuple[int, ...]
    cost: int = 1
    cond_effects: tuple[GroundConditionalEffect, ...] = ()
    pre_mask: int = field(init=False, repr=False, compare=False)
    pre_neg_mask: int = field(init=False, repr=False, compare=False)
    add_mask: int = field(init=False, repr=False, compare=False)
    del_mask: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _tuples(self, ("args", "pre", "pre_neg", "add", "delete", "cond_effects"))
        object.__setattr__(self, "pre_mask", mask_of(self.pre))
        object.__setattr__(self, "pre_neg_mask", mask_of(self.pre_neg))
        object.__setattr__(self, "add_mask", mask_of(self.add))
        # An atom both added and deleted ends up true (delete first, then add).
        object.__setattr__(self, "del_mask", mask_of(self.delete) & ~mask_of(self.add))

    @property
    def name(self) -> str:
        """The plan step, e.g. ``(pick robot mop bathroom_1)``."""
        if not self.args:
            return f"({self.action})"
        return f"({self.action} {' '.join(self.args)})"

    def applicable(self, state: int) -> bool:
        """True if the precondition holds in ``state``."""
        return (state & self.pre_mask) == self.pre_mask and not state & self.pre_neg_mask

    def apply(self, state: int) -> int:
        """The successor state (without axiom closure; see :meth:`GroundTask.successor`)."""
        if not self.cond_effects:
            return (state & ~self.del_mask) | self.add_mask
        add = self.add_mask
        dele = self.del_mask
        for ce in self.cond_effects:
            if ce.fires(state):
                add |= ce.add_mask
                dele |= ce.del_mask
        return (state & ~(dele & ~add)) | add


@dataclass(frozen=True, slots=True)
class GroundAxiom:
    """A ground derived-predicate rule: ``head`` holds if ``body``/``body_neg`` hold.

    ``layer`` is the stratum; axioms of lower layers are evaluated first and
    negative body literals only refer to facts of strictly lower layers.
    """

    head: int
    body: tuple[int, ...]
    body_neg: tuple[int, ...]
    layer: int = 0

    def __post_init__(self) -> None:
        _tuples(self, ("body", "body_neg"))


@dataclass(frozen=True, slots=True)
class GroundingStats:
    """Timings (seconds) and sizes of one grounding run (see :attr:`GroundTask.stats`)."""

    time: float
    normalize_time: float
    reachability_time: float
    instantiate_time: float
    facts: int
    operators: int
    axioms: int
    relaxed_reachable_actions: int
    """Action instances (per DNF clause) found by relaxed reachability, before pruning."""
    mutex_pruned_operators: int = 0
    """Operators dropped because no reachable state applies them: two of their preconditions
    are mutex (never both true), or only such operators reach a precondition."""


def is_artificial(op: GroundOperator) -> bool:
    """True for operators added by grounding (``action`` starts with ``"__"``)."""
    return op.action.startswith("__")


@dataclass(slots=True, eq=False)
class GroundTask:
    """A grounded planning task with bitset states.  See the module docstring."""

    name: str
    domain_name: str
    facts: tuple[Atom, ...]
    initial: int
    goal: tuple[int, ...]
    goal_neg: tuple[int, ...]
    operators: tuple[GroundOperator, ...]
    axioms: tuple[GroundAxiom, ...] = ()
    derived: tuple[int, ...] = ()
    """Fact ids of derived atoms (set by axioms, never by operators)."""
    has_action_costs: bool = False
    stats: GroundingStats | None = None
    """Grounding timings and counts (``None`` for hand-built tasks)."""
    fact_ids: dict[Atom, int] = field(init=False, repr=False)
    goal_mask: int = field(init=False, repr=False)
    goal_neg_mask: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _tuples(self, ("facts", "goal", "goal_neg", "operators", "axioms", "derived"))
        self.fact_ids = dict(zip(self.facts, range(len(self.facts))))
        self.goal_mask = mask_of(self.goal)
        self.goal_neg_mask = mask_of(self.goal_neg)

    @property
    def num_facts(self) -> int:
        """Number of fact ids."""
        return len(self.facts)

    def is_goal(self, state: int) -> bool:
        """True if ``state`` satisfies the goal."""
        return (state & self.goal_mask) == self.goal_mask and not state & self.goal_neg_mask

    def close(self, state: int) -> int:
        """Apply the axioms to ``state`` (no-op for tasks without derived predicates)."""
        if not self.axioms:
            return state
        derived_mask = mask_of(self.derived)
        state &= ~derived_mask
        layers = sorted({a.layer for a in self.axioms})
        for layer in layers:
            rules = [a for a in self.axioms if a.layer == layer]
            changed = True
            while changed:
                changed = False
                for r in rules:
                    if state >> r.head & 1:
                        continue
                    if all(state >> b & 1 for b in r.body) and not any(
                        state >> b & 1 for b in r.body_neg
                    ):
                        state |= 1 << r.head
                        changed = True
        return state

    def successor(self, state: int, op: GroundOperator) -> int:
        """The state after applying ``op`` in ``state`` (axioms closed)."""
        return self.close(op.apply(state))

    def applicable_operators(self, state: int) -> Iterator[GroundOperator]:
        """All operators applicable in ``state`` (a plain scan; search uses faster paths)."""
        for op in self.operators:
            if op.applicable(state):
                yield op

    def atoms(self, state: int) -> frozenset[Atom]:
        """The true atoms of ``state``."""
        return frozenset(self.facts[i] for i in ids_of(state))

    def state_of(self, atoms: Iterable[Atom]) -> int:
        """The bitset of the given atoms (atoms unknown to the task are ignored)."""
        ids = self.fact_ids
        return mask_of(ids[a] for a in atoms if a in ids)

    def plan_cost(self, plan: Sequence[GroundOperator]) -> int:
        """Sum of the operators' costs."""
        return sum(op.cost for op in plan)


_new_object = object.__new__


def _slot_setter(name: str) -> Callable[[object, object], None]:
    """The ``__set__`` of a slot of :class:`GroundOperator` (bypasses the frozen check)."""
    setter: Callable[[object, object], None] = vars(GroundOperator)[name].__set__
    return setter


_SET_ACTION = _slot_setter("action")
_SET_ARGS = _slot_setter("args")
_SET_PRE = _slot_setter("pre")
_SET_PRE_NEG = _slot_setter("pre_neg")
_SET_ADD = _slot_setter("add")
_SET_DELETE = _slot_setter("delete")
_SET_COST = _slot_setter("cost")
_SET_COND_EFFECTS = _slot_setter("cond_effects")
_SET_PRE_MASK = _slot_setter("pre_mask")
_SET_PRE_NEG_MASK = _slot_setter("pre_neg_mask")
_SET_ADD_MASK = _slot_setter("add_mask")
_SET_DEL_MASK = _slot_setter("del_mask")


def _new_ground_operator(
    action: str,
    args: tuple[str, ...],
    pre: tuple[int, ...],
    pre_neg: tuple[int, ...],
    add: tuple[int, ...],
    delete: tuple[int, ...],
    cost: int,
) -> GroundOperator:
    """``GroundOperator(action, args, pre, pre_neg, add, delete, cost, ())``, built faster.

    Private to the grounder, which builds thousands of operators; the result
    equals the one of the constructor, masks included.
    """
    a = mask_of(add)
    # As in GroundOperator.__post_init__: an atom both added and deleted ends up true.
    return _new_ground_operator_masked(
        action,
        args,
        pre,
        pre_neg,
        add,
        delete,
        cost,
        mask_of(pre),
        mask_of(pre_neg),
        a,
        mask_of(delete) & ~a,
    )


def _new_ground_operator_masked(
    action: str,
    args: tuple[str, ...],
    pre: tuple[int, ...],
    pre_neg: tuple[int, ...],
    add: tuple[int, ...],
    delete: tuple[int, ...],
    cost: int,
    pre_mask: int,
    pre_neg_mask: int,
    add_mask: int,
    del_mask: int,
) -> GroundOperator:
    """:func:`_new_ground_operator` with the masks already known.

    The caller guarantees ``pre_mask == mask_of(pre)``, ``pre_neg_mask ==
    mask_of(pre_neg)``, ``add_mask == mask_of(add)`` and ``del_mask ==
    mask_of(delete) & ~add_mask`` (what :class:`GroundOperator` computes).
    """
    op: GroundOperator = _new_object(GroundOperator)
    _SET_ACTION(op, action)
    _SET_ARGS(op, args)
    _SET_PRE(op, pre)
    _SET_PRE_NEG(op, pre_neg)
    _SET_ADD(op, add)
    _SET_DELETE(op, delete)
    _SET_COST(op, cost)
    _SET_COND_EFFECTS(op, ())
    _SET_PRE_MASK(op, pre_mask)
    _SET_PRE_NEG_MASK(op, pre_neg_mask)
    _SET_ADD_MASK(op, add_mask)
    _SET_DEL_MASK(op, del_mask)
    return op
