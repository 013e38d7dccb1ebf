"""Heuristic search on a :class:`~delta.planning.task.GroundTask`.

Two algorithms, both plain functions taking a task and a heuristic (any
callable ``h(state) -> int | float`` returning :data:`math.inf` for dead
ends):

* :func:`astar`: A* with ``f = g + h``; among nodes of equal ``f`` the one of
  smaller ``h`` (larger ``g``) comes first, then first-in-first-out.  States
  are deduplicated on their bitset; a node reached again on a cheaper path is
  reopened, so the search stays optimal with admissible but inconsistent
  heuristics.  With ``heuristic=None`` it is uniform-cost search.
* :func:`gbfs`: greedy best-first search ordered by ``h`` alone (not optimal).

Both return a :class:`SearchResult` (never ``None``): a :class:`SearchStatus`,
the operator sequence, its cost and Fast Downward-compatible statistics
(expanded, generated, evaluated, expanded until the last ``f``-layer jump,
the initial heuristic value).  A time, expansion or memory limit stops the
search cleanly with ``TIMEOUT`` or ``MEMORY_LIMIT``.

Successors are found with a :class:`SuccessorGenerator` that indexes each
operator under one of its precondition facts (the rarest), so a state visits
only the operators whose key fact it contains instead of all of them.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from heapq import heappop, heappush
from typing import final

from librt.vecs import vec
from mypy_extensions import i64

from delta._native import checkpoint
from delta.planning.heuristics._relaxed import _csr, _transpose, state_facts
from delta.planning.heuristics.lmcut import LMCutHeuristic
from delta.planning.plan import Plan, PlanStep
from delta.planning.task import GroundAxiom, GroundConditionalEffect, GroundOperator, GroundTask

__all__ = [
    "AxiomEvaluator",
    "Heuristic",
    "Pruning",
    "SearchResult",
    "SearchStatus",
    "SuccessorGenerator",
    "astar",
    "gbfs",
    "is_artificial",
]

#: A heuristic: maps a state (bitset) to an estimate, ``math.inf`` for dead ends.
Heuristic = Callable[[int], "int | float"]
#: A pruning function: (state, applicable operator indices) -> the indices to expand.
Pruning = Callable[[int, list[int]], list[int]]

# How many expansions between two looks at the clock, and at the resident memory
# (a heuristic call can take milliseconds, so the clock is read at every expansion).
_CHECK_EVERY = 1
_MEMORY_CHECK_EVERY = 1024


class SearchStatus(enum.Enum):
    """How a search ended."""

    SOLVED = "solved"
    """A plan was found."""
    UNSOLVABLE = "unsolvable"
    """The reachable state space (pruned by dead ends) was exhausted."""
    TIMEOUT = "timeout"
    """The time limit was reached."""
    MEMORY_LIMIT = "memory_limit"
    """The memory or expansion limit was reached."""
    BOUND = "bound"
    """A* with a cost bound proved that no plan costs less than the bound."""


def is_artificial(op: GroundOperator) -> bool:
    """True for operators grounding added itself (action name starting with ``__``)."""
    return op.action.startswith("__")


@dataclass(slots=True)
class SearchResult:
    """The outcome of :func:`astar` or :func:`gbfs`.

    ``operators`` is the full operator sequence (artificial ones included);
    :meth:`to_plan` drops artificial operators.  ``cost`` is the sum of the
    operators' costs (``None`` without a plan).  ``expanded_until_last_jump``
    counts the expansions made before the first expansion of a node with the
    final (largest) ``f`` value, as Fast Downward reports it.
    """

    status: SearchStatus
    operators: tuple[GroundOperator, ...] | None = None
    cost: int | float | None = None
    expanded: int = 0
    generated: int = 0
    evaluated: int = 0
    reopened: int = 0
    expanded_until_last_jump: int = 0
    initial_h: int | float | None = None
    search_time: float = 0.0
    message: str = ""
    algorithm: str = field(default="astar")

    @property
    def solved(self) -> bool:
        """True when a plan was found."""
        return self.status is SearchStatus.SOLVED

    def to_plan(self) -> Plan | None:
        """The plan without artificial operators (``None`` when not solved)."""
        if self.operators is None:
            return None
        steps = tuple(
            PlanStep(op.action, op.args) for op in self.operators if not is_artificial(op)
        )
        return Plan(steps, self.cost)


class SuccessorGenerator:
    """Finds the operators applicable in a state without scanning all of them.

    Each operator with a positive precondition is filed under its *key fact*:
    the precondition fact shared by the fewest operators.  For a state, only
    the buckets of the key facts that are true are checked in full.  Operators
    without positive preconditions are always checked.
    """

    __slots__ = ("_always", "_buckets", "_keymask", "operators")

    def __init__(
        self, operators: Sequence[GroundOperator], only: Sequence[int] | None = None
    ) -> None:
        self.operators: tuple[GroundOperator, ...] = tuple(operators)
        ops = self.operators
        # ``only``: the indices of the operators to file (default: all of them).
        chosen: list[int] = list(range(len(ops))) if only is None else sorted(set(only))
        f: i64
        width: i64 = 0
        # The preconditions, read once into typed locals (compiled, a loop
        # over a known tuple indexes it instead of iterating an object).
        pres: list[tuple[int, ...]] = []
        for i in chosen:
            pre: tuple[int, ...] = ops[i].pre
            pres.append(pre)
            for f in pre:
                if f >= width:
                    width = f + 1
        count = vec[i64]([0] * width)
        for pre in pres:
            for f in pre:
                count[f] += 1
        buckets: list[list[tuple[int, int, int]] | None] = [None] * width
        always: list[tuple[int, int, int]] = []
        for j, i in enumerate(chosen):
            op = ops[i]
            entry = (op.pre_mask, op.pre_neg_mask, i)
            pre = pres[j]
            if pre:
                # the rarest precondition fact, the smallest id among equals
                key: i64 = pre[0]
                best = count[key]
                for f in pre:
                    c = count[f]
                    if c < best or (c == best and f < key):
                        key = f
                        best = c
                bucket = buckets[key]
                if bucket is None:
                    buckets[key] = [entry]
                else:
                    bucket.append(entry)
            else:
                always.append(entry)
        self._buckets: list[tuple[tuple[int, int, int], ...]] = [
            () if x is None else tuple(x) for x in buckets
        ]
        self._always: tuple[tuple[int, int, int], ...] = tuple(always)
        self._keymask = _mask_of_flags([0 if x is None else 1 for x in buckets])

    def applicable(self, state: int) -> list[int]:
        """Indices (into :attr:`operators`) of the operators applicable in ``state``."""
        out: list[int] = []
        for pm, nm, i in self._always:
            if (state & pm) == pm and not state & nm:
                out.append(i)
        buckets = self._buckets
        m = state & self._keymask
        while m:
            low = m & -m
            m ^= low
            for pm, nm, i in buckets[low.bit_length() - 1]:
                if (state & pm) == pm and not state & nm:
                    out.append(i)
        return out


def _zero(_state: int) -> int:
    return 0


class _Limits:
    """Time/expansion/memory limits, checked every few expansions."""

    __slots__ = ("deadline", "memory_limit_kb", "node_limit", "start")

    def __init__(
        self, time_limit: float | None, node_limit: int | None, memory_limit_mb: float | None
    ) -> None:
        self.start = time.perf_counter()
        self.deadline = None if time_limit is None else self.start + time_limit
        self.node_limit = node_limit
        self.memory_limit_kb = None if memory_limit_mb is None else memory_limit_mb * 1024

    def check(self, expanded: int) -> tuple[SearchStatus, str] | None:
        # Compiled code runs no bytecode, so Python signal handlers (Ctrl-C,
        # SIGALRM, SIGXCPU) would wait for the search to end; a call into
        # pure Python lets them run and their exceptions propagate.
        checkpoint()
        if self.node_limit is not None and expanded >= self.node_limit:
            return SearchStatus.MEMORY_LIMIT, f"expansion limit of {self.node_limit} reached"
        if self.deadline is not None and time.perf_counter() >= self.deadline:
            return SearchStatus.TIMEOUT, "time limit reached"
        if (
            self.memory_limit_kb is not None
            and expanded % _MEMORY_CHECK_EVERY == 0
            and _rss_kb() > self.memory_limit_kb
        ):
            return SearchStatus.MEMORY_LIMIT, "memory limit reached"
        return None


def _rss_kb() -> float:
    """Current resident set size in KiB (peak RSS where /proc is unavailable)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            pages = int(f.read().split()[1])
        import os

        return pages * os.sysconf("SC_PAGE_SIZE") / 1024
    except (OSError, ValueError, IndexError):  # pragma: no cover - non-Linux
        import resource

        return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


class AxiomEvaluator:
    """Computes the derived facts of a state, like :meth:`GroundTask.close` but fast.

    Layer by layer (strata), a rule's body is split into the facts fixed when
    the layer starts (non-derived facts and those derived in lower layers) and
    the facts derived in the same layer (all false when the layer starts).
    One pass over the rules finds those whose fixed part holds; among those,
    a counter of missing same-layer facts per rule is decremented as facts are
    derived (semi-naive propagation), so each layer costs time linear in its
    rules.  The state is unpacked once into a flag per fact and the rules are
    flat native-int rows, so a rule costs a few indexed reads however wide
    the state (psr-large: 1,822 rules over 1,278 facts).
    """

    __slots__ = (
        "_body_ids",
        "_body_start",
        "_clear",
        "_head",
        "_layer_end",
        "_miss",
        "_n_inner",
        "_nbytes",
        "_neg_ids",
        "_neg_start",
        "_stamp",
        "_watch_ids",
        "_watch_start",
        "_width",
        "_zeros",
    )

    def __init__(self, task: GroundTask) -> None:
        n: i64 = task.num_facts
        derived = 0
        ids: tuple[int, ...] = task.derived
        for f in ids:
            derived |= 1 << f
        axioms: tuple[GroundAxiom, ...] = task.axioms
        for ax in axioms:
            derived |= 1 << ax.head
        self._clear = ~derived
        by_layer: dict[int, list[GroundAxiom]] = {}
        for ax in axioms:
            by_layer.setdefault(ax.layer, []).append(ax)
        # Rules in layer order; rule r's fixed body is body_ids[body_start[r]:
        # body_start[r + 1]], its negative body likewise, n_inner[r] the
        # number of its distinct same-layer body facts; watch row f (the
        # transpose of those) lists the rules with f as a same-layer body fact.
        bodies: list[tuple[int, ...]] = []
        negs: list[tuple[int, ...]] = []
        heads: list[int] = []
        inners: list[tuple[int, ...]] = []
        layer_end: list[int] = []
        for layer in sorted(by_layer):
            layer_axioms = by_layer[layer]
            layer_heads = {ax.head for ax in layer_axioms}
            for ax in layer_axioms:
                fixed: list[int] = []
                inner: set[int] = set()
                body: tuple[int, ...] = ax.body
                for f in body:
                    if f in layer_heads:
                        inner.add(f)
                    else:
                        fixed.append(f)
                bodies.append(tuple(fixed))
                negs.append(tuple(ax.body_neg))
                heads.append(ax.head)
                inners.append(tuple(sorted(inner)))
            layer_end.append(len(heads))
        self._body_start, self._body_ids = _csr(bodies)
        self._neg_start, self._neg_ids = _csr(negs)
        self._watch_start, self._watch_ids = _transpose(inners, n)
        self._head = vec[i64](heads)
        self._n_inner = vec[i64]([len(x) for x in inners])
        self._layer_end = vec[i64](layer_end)
        nbytes: int = (task.num_facts + 7) >> 3
        self._nbytes: i64 = nbytes
        # Bits at or above the task's facts (none in a real state) are left
        # as they are.
        self._width: int = (1 << (8 * nbytes)) - 1
        self._zeros = vec[i64]([0] * (8 * nbytes))
        # miss[r]: same-layer facts rule r still waits for, valid when
        # stamp[r] is the current call's stamp.
        self._miss = vec[i64]([0] * len(heads))
        self._stamp = vec[i64]([0] * (len(heads) + 1))

    def __call__(self, state: int) -> int:
        """``state`` with its derived facts recomputed from the non-derived ones."""
        f: i64
        r: i64
        k: i64
        h: i64
        c: i64
        s = state & self._clear
        nbytes = self._nbytes
        val = self._zeros[:]
        for f in state_facts(s & self._width):
            val[f] = 1
        body_start = self._body_start
        body_ids = self._body_ids
        neg_start = self._neg_start
        neg_ids = self._neg_ids
        watch_start = self._watch_start
        watch_ids = self._watch_ids
        head = self._head
        n_inner = self._n_inner
        miss = self._miss
        stamps = self._stamp
        stamp: i64 = stamps[len(stamps) - 1] + 1
        stamps[len(stamps) - 1] = stamp
        out = bytearray(nbytes)
        derived_any = False
        queue: list[int] = []
        first: i64 = 0
        for end in self._layer_end:
            for r in range(first, end):
                ok = True
                for k in range(body_start[r], body_start[r + 1]):
                    if not val[body_ids[k]]:
                        ok = False
                        break
                if not ok:
                    continue
                for k in range(neg_start[r], neg_start[r + 1]):
                    if val[neg_ids[k]]:
                        ok = False
                        break
                if not ok:
                    continue
                c = n_inner[r]
                if c:
                    miss[r] = c
                    stamps[r] = stamp
                else:
                    h = head[r]
                    if not val[h]:
                        val[h] = 1
                        queue.append(h)
            while queue:
                f = queue.pop()
                out[f >> 3] |= 1 << (f & 7)
                derived_any = True
                for k in range(watch_start[f], watch_start[f + 1]):
                    r = watch_ids[k]
                    if stamps[r] != stamp:
                        continue
                    c = miss[r] - 1
                    miss[r] = c
                    if c == 0:
                        h = head[r]
                        if not val[h]:
                            val[h] = 1
                            queue.append(h)
            first = end
        if not derived_any:
            return s
        return s | int.from_bytes(out, "little")


def _necessary(task: GroundTask) -> tuple[int, list[int]]:
    """The facts and operators that can matter for reaching the goal.

    Backward from the goal: a fact is *necessary* if it is a goal fact, or a
    precondition (or effect condition, or axiom body fact) of a necessary
    operator or axiom; an operator is necessary if it adds or deletes a
    necessary fact.  Any other operator only changes facts that no necessary
    operator or goal reads, so dropping it from a plan leaves a plan that is
    no more expensive; and states that differ only in unnecessary facts have
    the same necessary futures.  So the searches apply only the necessary
    operators and keep only the necessary bits of a state, which merges such
    states (Fast Downward's translator drops such variables and operators).
    Returns (the mask of necessary facts, the necessary operator indices).
    """
    ops: tuple[GroundOperator, ...] = task.operators
    n: int = task.num_facts
    f: i64
    i: i64
    ces: tuple[GroundConditionalEffect, ...]
    # touching: fact -> the operators that add or delete it (rows of a CSR).
    changed: list[tuple[int, ...]] = []
    for op in ops:
        row: tuple[int, ...] = op.add + op.delete
        ces = op.cond_effects
        for ce in ces:
            row = row + ce.add + ce.delete
        changed.append(row)
    start, touching = _transpose(changed, n)
    bodies: dict[int, list[tuple[int, ...]]] = {}  # derived fact -> axiom bodies
    for ax in task.axioms:
        bodies.setdefault(ax.head, []).append((*ax.body, *ax.body_neg))
    needed = vec[i64]([0] * n)
    chosen = vec[i64]([0] * len(ops))
    todo: list[int] = [*task.goal, *task.goal_neg]
    while todo:
        f = todo.pop()
        if needed[f]:
            continue
        needed[f] = 1
        if bodies:
            for body in bodies.get(f, ()):
                todo.extend(body)
        for k in range(start[f], start[f + 1]):
            i = touching[k]
            if not chosen[i]:
                chosen[i] = 1
                op = ops[i]
                todo.extend(op.pre)
                todo.extend(op.pre_neg)
                ces = op.cond_effects
                for ce in ces:
                    todo.extend(ce.cond)
                    todo.extend(ce.cond_neg)
    return _mask_of_flags(needed), [i for i in range(len(ops)) if chosen[i]]


def _mask_of_flags(flags: vec[i64] | list[int]) -> int:
    """The bitset of the positions whose flag is non-zero (linear time, unlike ``|=`` per bit)."""
    n: i64 = len(flags)
    raw = bytearray((n + 7) >> 3)
    i: i64
    for i in range(n):
        if flags[i]:
            raw[i >> 3] |= 1 << (i & 7)
    return int.from_bytes(raw, "little")


def _flat(
    task: GroundTask,
    all_operators: bool,
    defer_axioms: bool = False,
) -> tuple[
    Callable[[int], list[int]],
    list[int],
    list[int],
    list[int],
    int,
    int,
    Callable[[int, int], int] | None,
    AxiomEvaluator | None,
]:
    """What both searches bind locally.

    The successor generator (necessary operators only, see
    :func:`_necessary`), per-operator costs, keep and add masks, the initial
    state (axioms closed), the mask of necessary facts (states are told apart
    on these bits only), a transition function for tasks that need more
    than ``(s & keep) | add`` (axioms or conditional effects), else ``None``,
    and the axiom evaluator (``None`` without axioms).  With
    ``defer_axioms`` the transition does not evaluate the axioms (the
    caller closes the states it uses; see :func:`astar`).  With
    ``all_operators`` the successor generator keeps every operator: a
    pruning function's guarantee (e.g. strong stubborn sets) is stated for
    the whole task, so its choices are not filtered further.
    """
    ops: tuple[GroundOperator, ...] = task.operators
    rel, useful = _necessary(task)
    if all_operators:
        useful = list(range(len(ops)))
    transition: Callable[[int, int], int] | None = None
    init = task.initial
    keeps = [~op.del_mask for op in ops]
    adds = [op.add_mask for op in ops]
    close: AxiomEvaluator | None = None
    if task.axioms:
        close = AxiomEvaluator(task)
        init = close(init)
    step_close = None if defer_axioms else close
    if step_close is not None or any(op.cond_effects for op in ops):
        transition = _Transition(ops, keeps, adds, step_close)
    return (
        SuccessorGenerator(ops, useful).applicable,
        [op.cost for op in ops],
        keeps,
        adds,
        init,
        rel,
        transition,
        close,
    )


class _Transition:
    """``GroundTask.successor`` for tasks with conditional effects or axioms, without
    calling the (interpreted) operator methods: each operator's conditional effects are
    kept as ``(cond_mask, cond_neg_mask, add_mask, del_mask)`` tuples."""

    __slots__ = ("_adds", "_close", "_conds", "_keeps")

    def __init__(
        self,
        ops: Sequence[GroundOperator],
        keeps: list[int],
        adds: list[int],
        close: AxiomEvaluator | None,
    ) -> None:
        self._keeps = keeps
        self._adds = adds
        self._close = close
        self._conds: list[tuple[tuple[int, int, int, int], ...]] = [
            tuple((c.cond_mask, c.cond_neg_mask, c.add_mask, c.del_mask) for c in op.cond_effects)
            for op in ops
        ]

    def __call__(self, s: int, i: int) -> int:
        """The state after operator ``i`` in ``s`` (axioms closed)."""
        conds = self._conds[i]
        if conds:
            add = self._adds[i]
            dele = ~self._keeps[i]
            for cm, nm, am, dm in conds:
                if (s & cm) == cm and not s & nm:
                    add |= am
                    dele |= dm
            t = (s & ~(dele & ~add)) | add
        else:
            t = (s & self._keeps[i]) | self._adds[i]
        close = self._close
        return t if close is None else close(t)


def _extract(
    nodes: dict[int, tuple[int, int | float, int, int]],
    goal_state: int,
    ops: Sequence[GroundOperator],
) -> tuple[GroundOperator, ...]:
    """The operators on the path to ``goal_state`` (nodes are ``(g, h, parent key, operator)``)."""
    path: list[GroundOperator] = []
    s = goal_state
    while True:
        node = nodes[s]
        if node[3] < 0:
            break
        path.append(ops[node[3]])
        s = node[2]
    path.reverse()
    return tuple(path)


@final
class _Fifo:
    """One bucket of A*'s open list: entries ``(g, state, key)`` in arrival order.

    A list read from ``head`` on (cheaper to make and to use than a deque,
    which matters for small tasks); the consumed front is dropped once it is
    most of the list, so memory stays within twice the live entries.
    """

    __slots__ = ("head", "items")

    def __init__(self, entry: tuple[int, int, int]) -> None:
        self.items: list[tuple[int, int, int]] = [entry]
        self.head: i64 = 0

    def pop(self) -> tuple[int, int, int]:
        """The oldest entry (the bucket must not be empty)."""
        items = self.items
        head = self.head
        entry = items[head]
        head += 1
        if head >= 1024 and 2 * head >= len(items):
            del items[:head]
            head = 0
        self.head = head
        return entry

    def empty(self) -> bool:
        """True when every entry has been popped."""
        return self.head >= len(self.items)


def _push(
    buckets: dict[tuple[int | float, int | float], _Fifo],
    keys: list[tuple[int | float, int | float]],
    key: tuple[int | float, int | float],
    entry: tuple[int, int, int],
) -> None:
    """Append ``entry`` to the FIFO bucket of ``key`` in A*'s open list (a new key enters the heap)."""
    b = buckets.get(key)
    if b is None:
        buckets[key] = _Fifo(entry)
        heappush(keys, key)
    else:
        b.items.append(entry)


def astar(
    task: GroundTask,
    heuristic: Heuristic | None = None,
    *,
    time_limit: float | None = None,
    node_limit: int | None = None,
    memory_limit_mb: float | None = None,
    pruning: Pruning | None = None,
    canonical: Callable[[int], int] | None = None,
    lazy: bool = True,
    cost_bound: int | float | None = None,
) -> SearchResult:
    """A* search for an optimal plan of ``task`` (optimal if ``heuristic`` is admissible).

    ``heuristic=None`` is uniform-cost search.  ``time_limit`` is in seconds,
    ``node_limit`` caps the expansions and ``memory_limit_mb`` the process's
    resident memory; reaching one returns ``TIMEOUT`` or ``MEMORY_LIMIT``.
    ``pruning(state, applicable) -> kept`` filters the applicable operator
    indices of each expanded state (e.g. strong stubborn sets,
    :func:`delta.planning.stubborn.make_pruning`); it must preserve optimality.
    ``canonical(state) -> representative`` turns on *orbit search*: states
    with the same representative are merged, which is optimal when every
    representative is a state symmetric to its input (same goal distance),
    e.g. :class:`delta.planning._symmetry.OrbitKeys`.  The plan stays a
    real plan: each recorded step was applied to the real state stored with
    its parent, and that is the state the next step was expanded from.

    ``lazy`` (the default) defers the heuristic: a new state enters the open
    list with the admissible estimate ``max(h(parent) - cost, 0)`` and is
    evaluated only when it comes first.  If its value then raises ``(f, h)``
    it goes back with the real value, else it is expanded at once.  Nodes are
    still expanded in order of their real ``(f, h)`` (FIFO among equals), so
    costs and optimality are those of eager evaluation (``lazy=False``, which
    evaluates every new state when it is generated, as Fast Downward does),
    and with a consistent heuristic so are the expansions before the last
    ``f``-layer; what changes is that the states generated in the last layer
    and never reached are never evaluated.

    ``cost_bound`` asks only for plans cheaper than it: the search stops with
    ``BOUND`` as soon as the smallest ``f`` left reaches the bound (with an
    admissible heuristic no plan below the bound exists then).
    """
    h_fn: Heuristic = heuristic if heuristic is not None else _zero
    # LM-cut is called directly (a native call) rather than as any callable.
    lmcut = heuristic if isinstance(heuristic, LMCutHeuristic) else None
    limits = _Limits(time_limit, node_limit, memory_limit_mb)
    ops = task.operators
    # With axioms, a generated state is closed (its derived facts computed)
    # only when it is popped: derived facts are a function of the others, so
    # states are told apart on the non-derived necessary facts alone (the
    # same partition as on all necessary facts, since the bodies of
    # necessary derived facts are necessary), and most generated states are
    # never popped.  Orbit search (representatives of closed states) and
    # eager evaluation (which evaluates at generation) close at generation.
    defer = bool(task.axioms) and canonical is None and lazy
    applicable, costs, keeps, adds, init, rel, transition, close = _flat(
        task, pruning is not None, defer
    )
    close_at_pop = close if defer else None
    if close_at_pop is not None:
        rel &= close_at_pop._clear
    goal_mask: int = task.goal_mask
    goal_neg: int = task.goal_neg_mask
    inf = math.inf
    bound: int | float = inf if cost_bound is None else cost_bound

    h0 = h_fn(init) if lmcut is None else lmcut(init)
    res = SearchResult(SearchStatus.UNSOLVABLE, initial_h=h0, evaluated=1, algorithm="astar")
    if h0 == inf:
        res.message = "the heuristic proves the initial state a dead end"
        res.search_time = time.perf_counter() - limits.start
        return res

    # States are told apart on their necessary facts (the "key", ``s & rel``).
    # key -> (g, h, parent key, operator index); h == -1: not evaluated yet;
    # h <= -2: closed (expanded), with the value -2 - h (one dict, no closed set).
    k0 = init & rel if canonical is None else canonical(init & rel)
    # g is an int (costs are ints); h may be any number (a user heuristic).
    nodes: dict[int, tuple[int, int | float, int, int]] = {k0: (0, h0, k0, -1)}
    # Without pruning or merging, the key is all a state's future depends on
    # (only necessary operators are applied, and their conditions, the goal
    # and the heuristics read necessary facts only), so the open list holds
    # the key alone as the state: one int per entry instead of two.
    # (Only for heuristics that say so: the built-in ones; a user heuristic may
    # read any fact.)
    key_only = pruning is None and canonical is None and _reads_necessary_only(heuristic)
    # open list: (f, h) keys in a heap, a FIFO bucket of (g, state, key) per key
    s0 = k0 if key_only else init
    buckets: dict[tuple[int | float, int | float], _Fifo] = {(h0, h0): _Fifo((0, s0, k0))}
    keys: list[tuple[int | float, int | float]] = [(h0, h0)]
    expanded = generated = evaluated = reopened = 0
    evaluated = 1
    last_jump_f: int | float = -1
    last_jump_expanded = 0
    next_check = _CHECK_EVERY

    while keys:
        key = keys[0]
        bucket = buckets[key]
        g, s, sk = bucket.pop()
        if bucket.empty():
            heappop(keys)
            del buckets[key]
        node = nodes[sk]
        og = node[0]
        oh = node[1]
        if og < g or oh <= -2:
            continue
        if close_at_pop is not None:
            s = close_at_pop(s)
        if oh < 0:
            # Deferred: evaluate now; expand only if the value keeps (f, h).
            oh = h_fn(s) if lmcut is None else lmcut(s)
            evaluated += 1
            nodes[sk] = (g, oh, node[2], node[3])
            if oh == inf:
                continue
            if oh != key[1] or g + oh != key[0]:
                _push(buckets, keys, (g + oh, oh), (g, s, sk))
                continue
        f = key[0]
        if f >= bound:
            res.status = SearchStatus.BOUND
            res.message = f"no plan costs less than {bound}"
            break
        nodes[sk] = (g, -2 - oh, node[2], node[3])
        if f > last_jump_f:
            last_jump_f = f
            last_jump_expanded = expanded
        expanded += 1
        if (s & goal_mask) == goal_mask and not s & goal_neg:
            res.status = SearchStatus.SOLVED
            res.operators = _extract(nodes, sk, ops)
            res.cost = g
            break
        if expanded >= next_check:
            next_check += _CHECK_EVERY
            stop = limits.check(expanded)
            if stop is not None:
                res.status, res.message = stop
                break
        app = applicable(s)
        if pruning is not None:
            app = pruning(s, app)
        for i in app:
            if transition is None:
                t = (s & keeps[i]) | adds[i]
            else:
                t = transition(s, i)
            generated += 1
            ng = g + costs[i]
            tk = t & rel
            if canonical is not None:
                tk = canonical(tk)
            elif key_only:
                t = tk
            old = nodes.get(tk)
            if old is None:
                if lazy:
                    # Admissible: h(parent) <= cost + h*(child).
                    h = oh - costs[i]
                    if h < 0:
                        h = 0
                    nodes[tk] = (ng, -1, sk, i)
                else:
                    h = h_fn(t) if lmcut is None else lmcut(t)
                    evaluated += 1
                    nodes[tk] = (ng, h, sk, i)
                    if h == inf:
                        continue
            else:
                og = old[0]
                h = old[1]
                if ng >= og or h == inf:
                    continue
                if h == -1:
                    h = oh - costs[i]
                    if h < 0:
                        h = 0
                    nodes[tk] = (ng, -1, sk, i)
                else:
                    if h <= -2:  # closed: reopen it
                        h = -2 - h
                        reopened += 1
                    nodes[tk] = (ng, h, sk, i)
            _push(buckets, keys, (ng + h, h), (ng, t, tk))
    else:
        res.message = "search space exhausted: no plan exists"

    res.expanded = expanded
    res.generated = generated
    res.evaluated = evaluated
    res.reopened = reopened
    res.expanded_until_last_jump = last_jump_expanded
    res.search_time = time.perf_counter() - limits.start
    if canonical is not None and res.operators is not None and not _replays(task, res.operators):
        # A key reopened from another real state of its orbit can leave a stale
        # step behind when the representatives are not exact; never return a
        # wrong plan: solve again without merging (rare; said in the message).
        left = None if time_limit is None else max(time_limit - res.search_time, 0.0)
        again = astar(
            task,
            heuristic,
            time_limit=left,
            node_limit=node_limit,
            memory_limit_mb=memory_limit_mb,
            pruning=pruning,
            lazy=lazy,
        )
        again.message = "orbit search plan did not replay; solved again without merging"
        again.search_time += res.search_time
        return again
    return res


def _reads_necessary_only(heuristic: object) -> bool:
    """True if ``heuristic`` (``None``: uniform-cost search) reads the necessary facts only.

    The relaxation heuristics do: an unnecessary fact is a precondition of
    unnecessary operators only, which add no fact the goal needs.
    """
    return heuristic is None or bool(getattr(heuristic, "reads_necessary_only", False))


def _replays(task: GroundTask, plan: Sequence[GroundOperator]) -> bool:
    """True if ``plan`` applies step by step from the initial state and reaches the goal."""
    s = task.close(task.initial)
    for op in plan:
        if not op.applicable(s):
            return False
        s = task.successor(s, op)
    return task.is_goal(s)


def gbfs(
    task: GroundTask,
    heuristic: Heuristic,
    *,
    time_limit: float | None = None,
    node_limit: int | None = None,
    memory_limit_mb: float | None = None,
    pruning: Pruning | None = None,
) -> SearchResult:
    """Greedy best-first search: expand the open node of smallest ``h`` (not optimal).

    Duplicates are dropped when generated; ties are broken first-in-first-out.
    Limits and ``pruning`` behave as in :func:`astar`.
    """
    limits = _Limits(time_limit, node_limit, memory_limit_mb)
    ops = task.operators
    applicable, costs, keeps, adds, init, rel, transition, _close = _flat(task, pruning is not None)
    goal_mask: int = task.goal_mask
    goal_neg: int = task.goal_neg_mask
    inf = math.inf

    h0 = heuristic(init)
    res = SearchResult(SearchStatus.UNSOLVABLE, initial_h=h0, evaluated=1, algorithm="gbfs")
    if h0 == inf:
        res.message = "the heuristic proves the initial state a dead end"
        res.search_time = time.perf_counter() - limits.start
        return res
    # States are told apart on their necessary facts, as in astar.
    k0 = init & rel
    # key -> (g, h, parent key, operator index), as in astar
    nodes: dict[int, tuple[int, int | float, int, int]] = {k0: (0, h0, k0, -1)}
    key_only = pruning is None and _reads_necessary_only(heuristic)
    counter = 0
    heap: list[tuple[int | float, int, int]] = [(h0, counter, k0 if key_only else init)]
    expanded = generated = 0
    evaluated = 1
    next_check = _CHECK_EVERY
    while heap:
        _h, _c, s = heappop(heap)
        sk = s & rel
        expanded += 1
        if (s & goal_mask) == goal_mask and not s & goal_neg:
            res.status = SearchStatus.SOLVED
            res.operators = _extract(nodes, sk, ops)
            res.cost = sum(op.cost for op in res.operators)
            break
        if expanded >= next_check:
            next_check += _CHECK_EVERY
            stop = limits.check(expanded)
            if stop is not None:
                res.status, res.message = stop
                break
        g = nodes[sk][0]
        app = applicable(s)
        if pruning is not None:
            app = pruning(s, app)
        for i in app:
            t = (s & keeps[i]) | adds[i] if transition is None else transition(s, i)
            generated += 1
            tk = t & rel
            if tk in nodes:
                continue
            if key_only:
                t = tk  # the key is the state's future (see astar)
            h = heuristic(t)
            evaluated += 1
            nodes[tk] = (g + costs[i], h, sk, i)
            if h == inf:
                continue
            counter += 1
            heappush(heap, (h, counter, t))
    else:
        res.message = "search space exhausted: no plan exists"
    res.expanded = expanded
    res.generated = generated
    res.evaluated = evaluated
    res.search_time = time.perf_counter() - limits.start
    return res
