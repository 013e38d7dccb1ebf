"""Why a task has no plan: the causes behind a proof of unsolvability.

:func:`explain_unsolvable` runs after a planner has said "unsolvable" and
names the cause.  Steps 1 and 2 look at every goal fact; steps 3 and 4 run
only when those two find nothing:

1. *Lifted relaxed reachability.*  Grounding's Datalog exploration (negative
   conditions on fluents ignored, every delete ignored) gives the atoms that
   can ever become true.  A goal atom outside that set is traced back over
   the action schemas as the user wrote them (an atom grounding never built
   has no operator that could name it): each action that adds it, and the
   precondition of that action nothing can provide, down to the *root*: an
   atom that is neither true at the start nor added by any action, a type
   with no object, or a set of atoms that are only added by actions needing
   one of them first (a cycle).  A cycle through atoms of one mutex group
   (see step 3) that has no atom at the start is named as that group: an
   action adds an atom of such a group only by deleting another one, so the
   group stays empty (a robot whose hand is neither free nor holding
   anything).  A negative goal whose atom is true at the start and deleted
   by no action is a root of its own, and so is a negative static
   precondition whose atom is true.  When every precondition of an action
   can hold on its own but not together, the culprits of two joins are
   followed (the fluent preconditions first, then the static ones, and the
   other way round).  Of several missing atoms, one that alone would make
   a goal fact reachable (tested with the same exploration) is named first,
   and one that reads like a type check of another kind of object
   (``(truck obj12)`` for a package) last.
2. *Relaxed reachability with negative conditions.*  On the ground task, the
   delete relaxation the heuristics use (every negated fact gets a "false"
   twin, added by the actions that delete it; see
   :mod:`delta.planning.heuristics._relaxed`) catches the negative goals and
   negative preconditions that can never become true: the atom holds at the
   start and nothing deletes it (or only actions that cannot apply do).
3. *Mutex goals.*  Every goal fact is relaxed reachable, but two of them
   are in one mutex group of :mod:`delta.planning._invariants` (at most one
   atom of the group is true in any reachable state).
4. *Exhausted search.*  None of the above: the search proved the goal
   unreachable by visiting the reachable state space, so the cause is in the
   delete effects.  The explanation says how many states were expanded and
   names *irreversible deletions* it finds cheaply: an atom an action that
   leads to the goal needs, true at the start, deleted by some action and
   added by none.

Each cause is an :class:`UnsolvableCause` (a kind, the goal facts, the
actions and the missing facts it names, the chain from the goal to the
root, and a one-line message); :class:`UnsolvableExplanation` holds them
with bounded output (at most :data:`MAX_CAUSES` causes; lists in messages
are cut after :data:`MAX_NAMES` names with "and N more").  The analysis
explores at most :data:`MAX_FACTS` facts per step and :data:`MAX_BINDINGS`
bindings per precondition, so it stays cheap on large tasks.
"""

from __future__ import annotations

import enum
import itertools
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from delta.errors import DeltaError
from delta.pddl.model import (
    Action,
    And,
    Atom,
    Domain,
    Exists,
    Forall,
    Formula,
    Imply,
    Not,
    Or,
    Problem,
    is_variable,
)
from delta.pddl.writer import formula_to_pddl
from delta.planning._invariants import Invariant, balanced_invariants, mutex_groups
from delta.planning.normalize import (
    GOAL_ACTION,
    GOAL_FACT,
    PASSES,
    TYPE_PREFIX,
    NormalTask,
    normalize,
)
from delta.planning.task import GroundTask

__all__ = [
    "MAX_BINDINGS",
    "MAX_CAUSES",
    "MAX_FACTS",
    "MAX_NAMES",
    "CauseKind",
    "UnsolvableCause",
    "UnsolvableExplanation",
    "explain_unsolvable",
]

#: Facts (lifted patterns or ground facts) analysed at most per step.
MAX_FACTS = 200
#: Bindings of one action's parameters enumerated at most while looking for the blocking precondition.
MAX_BINDINGS = 2000
#: Causes kept in an explanation (the others are counted in :attr:`UnsolvableExplanation.omitted`).
MAX_CAUSES = 10
#: Names listed in one message before "and N more".
MAX_NAMES = 3
#: Instances of one blocked precondition followed at most.
MAX_TARGETS = 3
#: Elements of a chain printed in a message (goal fact, action, fact, ..., root).
MAX_CHAIN = 9
#: Missing atoms tested at most per step for whether they alone would unlock a goal fact.
MAX_FIX_TESTS = 5

# The passes of normalize() without static simplification: an action whose precondition
# is statically false is kept, so the explanation can name it and that precondition.
_EXPLAIN_PASSES = tuple((name, fn) for name, fn in PASSES if not name.startswith("simplify-static"))


class CauseKind(str, enum.Enum):
    """What kind of reason an :class:`UnsolvableCause` gives."""

    NO_ACHIEVER = "no_achiever"
    """A goal fact is not true at the start and no action adds it (for these objects)."""
    UNREACHABLE = "unreachable"
    """A goal fact is unreachable even ignoring deletes: traced to facts nothing provides."""
    NEVER_FALSE = "never_false"
    """A negative goal or precondition: its atom is true at the start and nothing deletes it."""
    MUTEX = "mutex"
    """Facts that can never hold together (a goal, or every way to add a needed fact)."""
    EXHAUSTED = "exhausted"
    """Everything is relaxed reachable; the search visited every reachable state."""
    UNEXPLAINED = "unexplained"
    """The analysis could not run on this task (the message says why)."""

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True, slots=True)
class UnsolvableCause:
    """One reason why no plan exists.

    ``facts`` are the goal facts it blocks, ``actions`` the (lifted) actions
    it names, ``missing`` the facts or preconditions nothing provides (ground
    where the objects are known, with the action's variables otherwise),
    ``preconditions`` the same as written in the actions
    (``"pick: (hand-free ?a)"``) and ``chain`` the way from a goal fact to
    the missing fact, alternating facts and actions.  All are PDDL text.
    """

    kind: CauseKind
    message: str
    facts: tuple[str, ...] = ()
    actions: tuple[str, ...] = ()
    missing: tuple[str, ...] = ()
    preconditions: tuple[str, ...] = ()
    chain: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        return {
            "kind": self.kind.value,
            "message": self.message,
            "facts": list(self.facts),
            "actions": list(self.actions),
            "missing": list(self.missing),
            "preconditions": list(self.preconditions),
            "chain": list(self.chain),
        }


@dataclass(frozen=True, slots=True)
class UnsolvableExplanation:
    """The causes found by :func:`explain_unsolvable`, most direct first."""

    causes: tuple[UnsolvableCause, ...]
    omitted: int = 0
    """Further causes found but not kept (beyond :data:`MAX_CAUSES`)."""

    @property
    def because(self) -> list[str]:
        """One message per cause (and a last line counting the omitted ones)."""
        out = [c.message for c in self.causes]
        if self.omitted:
            out.append(f"and {self.omitted} more cause{'s' if self.omitted > 1 else ''}")
        return out

    def summary(self) -> str:
        """One line: the first cause and how many more there are."""
        if not self.causes:
            return "no cause found"
        more = len(self.causes) - 1 + self.omitted
        first = self.causes[0].message
        return first if not more else f"{first} (and {more} more cause{'s' if more > 1 else ''})"

    def to_dict(self) -> dict[str, Any]:
        """``{"unsolvable_because": [...messages], "unsolvable_causes": [...records]}``."""
        return {
            "unsolvable_because": self.because,
            "unsolvable_causes": [c.to_dict() for c in self.causes],
        }


def explain_unsolvable(
    domain: Domain,
    problem: Problem,
    *,
    task: GroundTask | None = None,
    expanded: int | None = None,
) -> UnsolvableExplanation:
    """Why ``problem`` over ``domain`` has no plan; see the module docstring.

    ``task`` is the problem's ground task when the caller has it (it is
    grounded here otherwise); ``expanded`` the number of states the search
    expanded before it gave up, quoted when the cause is in the delete
    effects.  Meant to run after a planner has proven the task unsolvable;
    on a solvable task it still returns an :data:`CauseKind.EXHAUSTED`
    record, which is then wrong.  Never raises for a task the planner could
    read: when the analysis itself fails, the explanation is one
    :data:`CauseKind.UNEXPLAINED` record that says why.
    """
    try:
        return _explain(domain, problem, task, expanded)
    except DeltaError as e:
        why = str(e)
    except Exception as e:  # a diagnostic must not turn the planner's answer into a crash
        why = f"internal error {type(e).__name__}: {e}"
    return UnsolvableExplanation(
        (UnsolvableCause(CauseKind.UNEXPLAINED, f"the cause could not be analysed: {why}"),)
    )


# ---------------------------------------------------------------------------
# The explanation graph (both relaxation steps build it)


@dataclass(eq=False, slots=True)
class _Node:
    """A fact (or lifted pattern) that cannot be reached, and why."""

    text: str
    key: object
    root: str | None = None
    """None (see the achievers), or why it is a root (``_ABSENT``, ``_CYCLE``, ...)."""
    achievers: list[_Achiever] = field(default_factory=list)
    detail: str = ""
    """For roots: the atom that is true at the start (never-false), the type (no-object), ..."""
    group: object = None
    """The empty mutex group of the fact, if any (all its facts are one root)."""
    weak: bool = False
    """A root that reads like a type check of another kind of object ((truck obj12))."""
    atom: Atom | None = None
    """For roots of missing atoms: the atom (with variables where not known)."""


@dataclass(eq=False, slots=True)
class _Block:
    """A precondition of an achiever that cannot hold: as written, and its node."""

    written: str
    node: _Node


@dataclass(eq=False, slots=True)
class _Achiever:
    name: str
    blocks: list[_Block] = field(default_factory=list)


_ABSENT = "absent"  # neither true at the start nor added by any action
_EMPTY_GROUP = "empty-group"  # no atom of its mutex group is true at the start
_NO_OBJECT = "no-object"  # a type without objects
_CYCLE = "cycle"  # added only by actions that need it first
_NEVER_FALSE = "never-false"  # (not x): x is true at the start and nothing deletes it
_PRUNED = "pruned"  # every achiever has preconditions that are mutex
_JOINT = "joint"  # no objects satisfy the preconditions together
_BUDGET = "budget"  # the analysis stopped


def _names(names: Sequence[str], limit: int = MAX_NAMES) -> str:
    """``a``, ``a and b``, ``a, b and c``, ``a, b, c and 4 more``."""
    if not names:
        return ""
    if len(names) <= limit:
        if len(names) == 1:
            return names[0]
        return ", ".join(names[:-1]) + " and " + names[-1]
    return ", ".join(names[:limit]) + f" and {len(names) - limit} more"


#: How a compiled complex goal (the fact ``(__goal-achieved)``) is named.
_THE_GOAL = "the goal"


def _action_text(name: str) -> str:
    """How an action is named in a message (the compiled goal's action as "the goal")."""
    return _THE_GOAL if name == GOAL_ACTION else name


def _chain_text(chain: Sequence[str]) -> str:
    if len(chain) > MAX_CHAIN:
        head = list(chain[: MAX_CHAIN // 2])
        tail = list(chain[-(MAX_CHAIN // 2) :])
        chain = [*head, "...", *tail]
    return " <- ".join(chain)


@dataclass(slots=True)
class _Root:
    """A root reached from the goal, with everything the message needs."""

    node: _Node
    kind: str
    goals: list[str] = field(default_factory=list)
    needed_by: dict[str, str] = field(default_factory=dict)
    """Action name -> the precondition as written."""
    chain: list[str] = field(default_factory=list)
    via: list[str] = field(default_factory=list)
    """For cycles: the facts between the repeated fact and itself."""
    adders: list[str] = field(default_factory=list)
    """For cycles: the actions that add the repeated fact."""
    needed: list[str] = field(default_factory=list)
    """The facts of this root the actions need (several for an empty group)."""
    order: int = -1
    """When the walk from the goal facts first reached it."""


class _Collector:
    """Walks the explanation graph from the goal facts and gathers the roots."""

    def __init__(self, memo: dict[object, _Node]) -> None:
        self.memo = memo
        self.roots: dict[tuple[str, object], _Root] = {}

    def needers(self, nodes: Iterable[_Node]) -> None:
        """Record, for every root, every action that needs it (not only on the first path).

        The facts of an empty mutex group that a cycle runs through count as needed
        facts of that group's root too.
        """
        nodes = list(nodes)
        grouped: list[tuple[_Node, str, str]] = []
        for node in nodes:
            for a in node.achievers:
                for b in a.blocks:
                    if b.node.root is not None:
                        r = self._root(b.node)
                        r.needed_by.setdefault(_action_text(a.name), b.written)
                    elif b.node.group is not None:
                        grouped.append((b.node, _action_text(a.name), b.written))
        for n, action, written in grouped:
            group_root = self.roots.get((_EMPTY_GROUP, n.group))
            if group_root is not None:
                group_root.needed_by.setdefault(action, written)
                if n.text not in group_root.needed:
                    group_root.needed.append(n.text)

    def _root(self, node: _Node) -> _Root:
        assert node.root is not None
        key = (node.root, node.key if node.group is None else node.group)
        r = self.roots.get(key)
        if r is None:
            r = self.roots[key] = _Root(node, node.root)
        if node.text not in r.needed and (node.group is not None or not r.needed):
            r.needed.append(node.text)
        return r

    def walk(self, goal: str, node: _Node) -> None:
        """Breadth first from the goal fact ``goal``: each root gets the goal and its shortest chain."""
        seen: set[int] = set()
        # A path: the chain so far (facts and actions) and, per fact on it, (node key, position).
        Path = tuple[list[str], list[tuple[object, int]]]
        queue: deque[tuple[_Node, Path]] = deque([(node, ([goal], [(node.key, 0)]))])
        while queue:
            n, (chain, facts) = queue.popleft()
            if n.root is not None:
                r = self._root(n)
                if goal not in r.goals:
                    r.goals.append(goal)
                if not r.chain:
                    r.chain = chain
                    r.order = len([x for x in self.roots.values() if x.order >= 0])
                    earlier = [k for k, _ in facts[:-1]]
                    if n.root == _CYCLE and n.key in earlier:
                        start = earlier.index(n.key)
                        r.via = [chain[i] for _, i in facts[start + 1 : -1]]
                        first = self.memo.get(n.key)
                        if first is not None:
                            r.adders = list(
                                dict.fromkeys(_action_text(a.name) for a in first.achievers)
                            )
                continue
            if id(n) in seen:
                continue
            seen.add(id(n))
            for a in n.achievers:
                step = [] if a.name == GOAL_ACTION else [_action_text(a.name)]
                for b in a.blocks:
                    nchain = [*chain, *step, b.node.text]
                    queue.append((b.node, (nchain, [*facts, (b.node.key, len(nchain) - 1)])))


def _goal_subject(goals: Sequence[str]) -> str:
    """``goal (x)``, ``goals (x) and (y)``, or ``the goal`` for a compiled complex goal."""
    if len(goals) == 1:
        return goals[0] if goals[0] == _THE_GOAL else f"goal {goals[0]}"
    return f"goals {_names(goals)}"


def _cause_of(r: _Root, n_facts: int) -> UnsolvableCause:
    """The :class:`UnsolvableCause` of a root."""
    node = r.node
    goals = r.goals
    needers = list(r.needed_by)
    written = tuple(f"{a}: {w}" for a, w in r.needed_by.items())
    missing = tuple(r.needed) or (node.text,)
    fact = _names(missing)
    needs = f"{'is' if len(missing) == 1 else 'are'} needed by {_names(needers)}"
    kind = CauseKind.UNREACHABLE
    if len(r.chain) == 1:
        # The goal fact is the root itself.
        subject = _goal_subject([fact])
        if r.kind == _NEVER_FALSE:
            kind = CauseKind.NEVER_FALSE
            msg = f"{subject} can never hold: {node.detail} is true at the start and no action deletes it"
        elif r.kind == _EMPTY_GROUP:
            msg = (
                f"{subject} is unreachable: none of {node.detail} is true at the start, and every "
                "action that adds one of them deletes another"
            )
        else:
            kind = CauseKind.NO_ACHIEVER
            msg = f"{subject} is neither true at the start nor added by any action"
            if node.detail:
                msg += f" for these objects ({node.detail})"
        return UnsolvableCause(kind, msg, tuple(goals), (), missing, (), tuple(r.chain))
    if r.kind == _ABSENT:
        reason = f"{fact} {needs} but is neither true at the start nor added by any action"
        if node.detail:
            reason += f" for these objects ({node.detail})"
    elif r.kind == _EMPTY_GROUP:
        reason = (
            f"{fact} {needs}, but none of {node.detail} is true at the start, and every action "
            "that adds one of them deletes another"
        )
    elif r.kind == _NO_OBJECT:
        missing = (f"an object of type {node.detail}",)
        reason = (
            f"{_names(needers)} need{'s' if len(needers) == 1 else ''} an object of type "
            f"{node.detail}, and the problem has none"
        )
    elif r.kind == _CYCLE:
        via = f" (through {_names(r.via)})" if r.via else ""
        adders = f" ({_names(r.adders)})" if r.adders else ""
        reason = (
            f"{fact} {needs} but is not true at the start, and the actions that add it"
            f"{adders} need it first{via}"
        )
    elif r.kind == _NEVER_FALSE:
        kind = CauseKind.NEVER_FALSE
        reason = f"{fact} {needs}, but {node.detail} is true at the start and no action deletes it"
    elif r.kind == _PRUNED:
        kind = CauseKind.MUTEX
        reason = (
            f"{fact} {needs}, but every action that adds it has preconditions that can never "
            "hold together"
        )
    elif r.kind == _JOINT:
        reason = f"no objects satisfy the preconditions of {_names(needers)} together: {fact}"
    else:
        reason = (
            f"{fact} {needs}; the analysis stopped after {n_facts} facts before finding why "
            "it is unreachable"
        )
    subject = _goal_subject(goals) + (" is" if len(goals) == 1 else " are") + " unreachable"
    chain = "" if len(r.chain) <= 3 else f" [{_chain_text(r.chain)}]"
    return UnsolvableCause(
        kind,
        f"{subject}: {reason}{chain}",
        tuple(goals),
        tuple(needers),
        missing,
        written,
        tuple(r.chain),
    )


_ORDER = {
    _EMPTY_GROUP: -1,
    _ABSENT: 0,
    _NO_OBJECT: 0,
    _NEVER_FALSE: 0,
    _PRUNED: 1,
    _JOINT: 1,
    _CYCLE: 2,
    _BUDGET: 3,
}


def _fixed_by_roots(memo: dict[object, _Node]) -> set[int]:
    """The nodes (by ``id``) that the facts of the non-cycle roots alone would make reachable.

    A node is such when one of its achievers is blocked only by such roots or
    nodes.  A cycle through such a node says nothing the roots do not say.
    """
    out: set[int] = set()

    def fixed(n: _Node) -> bool:
        if n.root == _CYCLE:
            m = memo.get(n.key)
            return m is not None and id(m) in out
        if n.root is not None:
            return n.root != _BUDGET
        return id(n) in out

    changed = True
    while changed:
        changed = False
        for n in memo.values():
            if (
                n.root is None
                and id(n) not in out
                and any(a.blocks and all(fixed(b.node) for b in a.blocks) for a in n.achievers)
            ):
                out.add(id(n))
                changed = True
    return out


def _causes(
    collector: _Collector,
    n_facts: int,
    fixes: Callable[[Atom, Sequence[Atom]], bool] | None = None,
    goal_atoms: dict[str, Atom] | None = None,
) -> list[UnsolvableCause]:
    """The causes of the collected roots, the most telling first.

    ``fixes(atom, goals)`` says whether ``atom``, true at the start, would make one
    of ``goals`` relaxed reachable: such a missing atom is listed first (after an
    empty mutex group, which is a statement about several atoms).
    """
    fixed = _fixed_by_roots(collector.memo)
    roots = []
    for r in collector.roots.values():
        if not r.goals:
            continue
        if r.kind == _CYCLE:
            first = collector.memo.get(r.node.key)
            if first is not None and id(first) in fixed:
                continue
        roots.append(r)
    # Roots nothing can provide come before cycles and stopped analyses; otherwise first found.
    roots.sort(key=lambda r: (_ORDER.get(r.kind, 3) + (0.5 if r.node.weak else 0), r.order))
    unlocking: set[int] = set()
    if fixes is not None and goal_atoms and len(roots) > 1:
        tests = 0
        for r in roots:
            atom = r.node.atom
            if r.kind != _ABSENT or atom is None or any(is_variable(a) for a in atom.args):
                continue
            goals = [goal_atoms[g] for g in r.goals if g in goal_atoms]
            if not goals:
                continue
            if fixes(atom, goals):
                unlocking.add(id(r))
            tests += 1
            if tests >= MAX_FIX_TESTS:
                break
    roots.sort(key=lambda r: (r.kind != _EMPTY_GROUP, id(r) not in unlocking))
    return [_cause_of(r, n_facts) for r in roots]


# ---------------------------------------------------------------------------
# Step 1: lifted relaxed reachability


Binding = dict[str, str]


def _parts(f: Formula) -> tuple[Formula, ...]:
    return f.parts if isinstance(f, And) else (f,)


@dataclass(frozen=True, slots=True)
class _Schema:
    """An action clause (or derived-predicate rule) that adds atoms of one predicate."""

    name: str
    head: tuple[str, ...]
    """The arguments of the added atom."""
    condition: tuple[Formula, ...]
    """Precondition parts plus the effect's condition parts."""


class _Graph:
    """The nodes of one step's explanation graph, memoised and bounded by :data:`MAX_FACTS`."""

    def __init__(self) -> None:
        self.memo: dict[object, _Node] = {}
        self.count = 0

    def _open(self, text: str, key: object) -> tuple[_Node, bool]:
        """``(node, True)`` for a new node of ``key`` to fill in, else the node to use as is."""
        got = self.memo.get(key)
        if got is not None:
            return got, False
        if self.count >= MAX_FACTS:
            return _Node(text, key, _BUDGET), False
        self.count += 1
        node = self.memo[key] = _Node(text, key)
        return node, True


class _Lifted(_Graph):
    """Relaxed reachability of atoms over the action schemas; see the module docstring."""

    def __init__(self, domain: Domain, problem: Problem) -> None:
        from delta.planning.grounding import _Grounder

        super().__init__()

        real = normalize(domain, problem)
        g = _Grounder(real)  # the grounder's own reachability, not a second implementation
        g.build_rules()
        g.engine.run()
        self.rel: dict[str, set[tuple[str, ...]]] = g.engine.rel
        self.real = real
        self.domain = domain
        self.problem = problem
        self.task: NormalTask = normalize(domain, problem, _EXPLAIN_PASSES)
        init: dict[str, set[tuple[str, ...]]] = {}
        for a in self.task.init:
            init.setdefault(a.predicate, set()).add(a.args)
        self.init = init
        self.adders: dict[str, list[_Schema]] = {}
        self.deleters: dict[str, list[_Schema]] = {}
        for act in self.task.actions:
            for eff in act.effects:
                cond = (*_parts(act.precondition), *_parts(eff.condition))
                lit = eff.literal
                if isinstance(lit, Atom):
                    self.adders.setdefault(lit.predicate, []).append(
                        _Schema(act.name, lit.args, cond)
                    )
                elif isinstance(lit.arg, Atom):
                    self.deleters.setdefault(lit.arg.predicate, []).append(
                        _Schema(act.name, lit.arg.args, cond)
                    )
        for ax in self.task.axioms:
            self.adders.setdefault(ax.predicate, []).append(
                _Schema(f"(:derived {ax.predicate})", ax.head, _parts(ax.body))
            )
        self._tuples: dict[str, frozenset[tuple[str, ...]]] = {}
        self._indexes: dict[
            tuple[str, tuple[int, ...]], dict[tuple[str, ...], list[tuple[str, ...]]]
        ] = {}
        self._groups: dict[str, list[tuple[Invariant, tuple[int, ...]]]] | None = None
        self._init_index: dict[tuple[str, tuple[int, ...]], set[tuple[str, ...]]] = {}
        self._unary: dict[str, set[str]] | None = None
        self.arity = {p.name: len(p.params) for p in domain.predicates}

    # -- facts -----------------------------------------------------------------

    def tuples(self, pred: str) -> frozenset[tuple[str, ...]]:
        """Every argument tuple of ``pred`` that is true at the start or relaxed reachable."""
        got = self._tuples.get(pred)
        if got is None:
            if pred.startswith(TYPE_PREFIX):
                types = tuple(pred[len(TYPE_PREFIX) :].split("|"))
                got = frozenset((o,) for o in self.task.objects_of(types))
            else:
                got = frozenset(self.rel.get(pred, set()) | self.init.get(pred, set()))
            self._tuples[pred] = got
        return got

    def index(
        self, pred: str, positions: tuple[int, ...]
    ) -> dict[tuple[str, ...], list[tuple[str, ...]]]:
        got = self._indexes.get((pred, positions))
        if got is None:
            got = {}
            for t in self.tuples(pred):
                got.setdefault(tuple(t[i] for i in positions), []).append(t)
            self._indexes[(pred, positions)] = got
        return got

    def matches(self, pred: str, args: tuple[str, ...]) -> bool:
        """True if some reachable atom fits ``args`` (variables match anything)."""
        if pred == "=":
            x, y = args
            return is_variable(x) or is_variable(y) or x == y
        bound = tuple(i for i, t in enumerate(args) if not is_variable(t))
        key = tuple(args[i] for i in bound)
        for tup in self.index(pred, bound).get(key, ()):
            seen: Binding = {}
            if all(seen.setdefault(t, v) == v for t, v in zip(args, tup, strict=True)):
                return True
        return False

    def extend(
        self, bindings: list[Binding], pred: str, args: tuple[str, ...]
    ) -> list[Binding] | None:
        """The extensions of ``bindings`` that make ``(pred args)`` reachable.

        None when there are more than :data:`MAX_BINDINGS` of them.
        """
        if not bindings:
            return []
        if pred == "=":
            out = []
            for b in bindings:
                x, y = (b.get(t, t) for t in args)
                if is_variable(x) and not is_variable(y):
                    out.append({**b, x: y})
                elif is_variable(y) and not is_variable(x):
                    out.append({**b, y: x})
                elif x == y or (is_variable(x) and is_variable(y)):
                    out.append(b)
            return out
        first = bindings[0]
        bound = tuple(i for i, t in enumerate(args) if not is_variable(t) or t in first)
        free = [(i, t) for i, t in enumerate(args) if is_variable(t) and t not in first]
        idx = self.index(pred, bound)
        result: list[Binding] = []
        for b in bindings:
            key = tuple(b.get(args[i], args[i]) for i in bound)
            for tup in idx.get(key, ()):
                nb = dict(b)
                ok = True
                for i, t in free:
                    v = nb.get(t)
                    if v is None:
                        nb[t] = tup[i]
                    elif v != tup[i]:
                        ok = False
                        break
                if ok:
                    result.append(nb)
                    if len(result) > MAX_BINDINGS:
                        return None
        return result

    # -- the graph -------------------------------------------------------------

    def node(self, pred: str, args: tuple[str, ...], stack: set[object]) -> _Node:
        """The node of the unreachable pattern ``(pred args)``."""
        key = (pred, tuple("?" if is_variable(a) else a for a in args))
        text = _THE_GOAL if pred == GOAL_FACT.predicate else str(Atom(pred, args))
        if pred.startswith(TYPE_PREFIX):
            return _Node(
                text, key, _NO_OBJECT, detail=pred[len(TYPE_PREFIX) :].replace("|", " or ")
            )
        if key in stack:
            # A cycle: say so, unless the cycle is a mutex group that is empty at the start.
            group = self.empty_group(pred, args)
            if group is not None:
                return _Node(text, key, _EMPTY_GROUP, detail=group[1], group=group[0])
            return _Node(text, key, _CYCLE)
        node, new = self._open(text, key)
        if not new:
            return node
        stack.add(key)
        mismatch: list[str] = []
        for schema in self.adders.get(pred, ()):
            a = self.achiever(schema, args, stack, mismatch)
            if a is not None:
                node.achievers.append(a)
        stack.discard(key)
        if not node.achievers:
            node.root = _ABSENT
            node.atom = Atom(pred, args)
            node.detail = "; ".join(dict.fromkeys(mismatch))
        else:
            # Remembered in case a cycle through this fact closes in an empty group.
            group = self.empty_group(pred, args)
            if group is not None:
                node.group = group[0]
        return node

    def empty_group(self, pred: str, args: tuple[str, ...]) -> tuple[object, str] | None:
        """The mutex group of ``(pred args)`` that has no atom at the start, and its text.

        In a balanced invariant (:mod:`delta.planning._invariants`) an action adds
        an atom of a group only by deleting another atom of that group, which
        it needs as a precondition: a group empty at the start stays empty.
        """
        if self._groups is None:
            self._groups = {}
            for inv in balanced_invariants(self.real):
                for p, pos in inv:
                    self._groups.setdefault(p, []).append((inv, pos))
        for inv, pos in self._groups.get(pred, ()):
            key = tuple(args[i] for i in pos)
            if any(is_variable(k) for k in key):
                continue
            if all(key not in self._init_keys(p, ppos) for p, ppos in inv):
                return (inv, key), _group_text(inv, key, self.arity)
        return None

    def _init_keys(self, pred: str, positions: tuple[int, ...]) -> set[tuple[str, ...]]:
        """The arguments at ``positions`` of the atoms of ``pred`` true at the start."""
        got = self._init_index.get((pred, positions))
        if got is None:
            got = {tuple(t[i] for i in positions) for t in self.init.get(pred, ())}
            self._init_index[(pred, positions)] = got
        return got

    def achiever(
        self, schema: _Schema, target: tuple[str, ...], stack: set[object], mismatch: list[str]
    ) -> _Achiever | None:
        """Why ``schema`` cannot add an atom fitting ``target``; None if it never fits it."""
        sigma = _unify(schema.head, target)
        if sigma is None:
            return None
        types: list[Atom] = []
        statics: list[Atom] = []
        fluents: list[Atom] = []
        filters: list[Atom] = []
        residual: list[Formula] = []
        for p in schema.condition:
            if isinstance(p, Atom):
                if p.predicate.startswith(TYPE_PREFIX):
                    types.append(p)
                elif p.predicate in self.task.static or p.predicate == "=":
                    statics.append(p)
                else:
                    fluents.append(p)
            elif isinstance(p, Not) and isinstance(p.arg, Atom):
                if p.arg.predicate in self.task.static or p.arg.predicate == "=":
                    filters.append(p.arg)
                # a negative condition on a fluent is ignored here (step 2 looks at it)
            else:
                residual.append(p)
        # A type the target's objects do not have: this schema never adds such an atom.
        for lit in types:
            v = lit.args[0]
            if v in sigma and (sigma[v],) not in self.tuples(lit.predicate):
                kind = lit.predicate[len(TYPE_PREFIX) :].replace("|", " or ")
                mismatch.append(f"{_action_text(schema.name)} adds it only for {v} of type {kind}")
                return None
        ach = _Achiever(schema.name)
        for lit in types:
            if not self.tuples(lit.predicate):
                ach.blocks.append(
                    _Block(formula_to_pddl(lit), self.node(lit.predicate, lit.args, stack))
                )
        if ach.blocks:
            return ach
        # A variable of a type with one object can only be that object (the robot).
        for lit in types:
            members = self.tuples(lit.predicate)
            if lit.args[0] not in sigma and len(members) == 1:
                sigma[lit.args[0]] = next(iter(members))[0]
        # The static preconditions, joined from the target's binding (None: too many bindings).
        bindings: list[Binding] | None = [sigma]
        for lit in statics:
            assert bindings is not None
            nxt = self.extend(bindings, lit.predicate, lit.args)
            if nxt is None:
                bindings = None
                break
            if not nxt:
                ach.blocks.append(self._block(lit, bindings))
                return ach
            bindings = nxt
        if bindings is not None:
            typed = [b for b in bindings if self._typed(b, types)]
            if not typed:
                written = " and ".join(formula_to_pddl(lit) for lit in (*statics, *types))
                node = _Node(written, ("joint", schema.name, written), _JOINT)
                ach.blocks.append(_Block(written, node))
                return ach
            kept = [b for b in typed if self._filters_ok(b, filters)]
            if not kept:
                ach.blocks.append(self._filter_block(schema.name, filters, typed))
                return ach
            bindings = kept
        known = bindings if bindings is not None else [sigma]
        # Fluent preconditions that nothing reachable fits, each on its own (whatever
        # the other preconditions bind); named with the objects the static ones allow.
        for lit in fluents:
            if self.matches(lit.predicate, tuple(sigma.get(t, t) for t in lit.args)):
                continue
            targets = _instances(lit, known)
            if len(targets) > MAX_TARGETS:
                targets = [_common(lit, known)]
            if targets:
                for t in targets:
                    ach.blocks.append(
                        _Block(formula_to_pddl(lit), self.node(lit.predicate, t, stack))
                    )
        if ach.blocks:
            return ach
        # Quantified or disjunctive parts (which reachability does not look into).
        for part in residual:
            for atom in self.residual_blocks(part, sigma):
                written = formula_to_pddl(part)
                ach.blocks.append(_Block(written, self.node(atom.predicate, atom.args, stack)))
        if ach.blocks:
            return ach
        # Each holds on its own, not together.  Two joins, and the culprits of both: the
        # fluents first (from the target alone), then the static preconditions, blames a
        # missing static fact about the objects the reachable atoms offer ((connected r1
        # r2), (city city0)); the static preconditions first blames the fluent atom the
        # static facts ask for ((lift-at f1) when only (above f0 f1) is missing).
        self._join_fluents_first(ach, sigma, fluents, types, statics, filters, stack)
        current: list[Binding] | None = bindings
        for lit in fluents:
            if current is None:
                break
            nxt = self.extend(current, lit.predicate, lit.args)
            if nxt is not None and not nxt:
                for t in _instances(lit, current)[:MAX_TARGETS]:
                    self._add(ach, formula_to_pddl(lit), self.node(lit.predicate, t, stack))
                break
            current = nxt
        else:
            if (
                current is not None
                and filters
                and not any(self._filters_ok(b, filters) for b in current)
            ):
                block = self._filter_block(schema.name, filters, current)
                self._add(ach, block.written, block.node)
        if ach.blocks:
            return ach
        return self._joint(ach, residual, statics, fluents)

    @staticmethod
    def _add(ach: _Achiever, written: str, node: _Node) -> None:
        """Add a block unless the achiever has one on the same fact."""
        if all(b.node.key != node.key or b.node.root != node.root for b in ach.blocks):
            ach.blocks.append(_Block(written, node))

    def _join_fluents_first(
        self,
        ach: _Achiever,
        sigma: Binding,
        fluents: Sequence[Atom],
        types: Sequence[Atom],
        statics: Sequence[Atom],
        filters: Sequence[Atom],
        stack: set[object],
    ) -> None:
        """Add the culprits of the join of the fluents (from ``sigma``), then the rest.

        Nothing is added when the join grows past :data:`MAX_BINDINGS` or holds.
        """
        # Only few, specific culprits: many bindings (every item in the room) mean the
        # join ranges over objects of the wrong kind, which the other join says better.
        current: list[Binding] = [sigma]
        for lit in fluents:
            nxt = self.extend(current, lit.predicate, lit.args)
            if nxt is None:
                return
            if not nxt:
                targets = _instances(lit, current)
                if len(targets) <= MAX_TARGETS:
                    for t in targets:
                        self._add(ach, formula_to_pddl(lit), self.node(lit.predicate, t, stack))
                return
            current = nxt
        typed = [b for b in current if self._typed(b, types)]
        if not typed:
            return
        # Every static precondition that none of these bindings satisfies, each on its own.
        found = False
        for lit in statics:
            if self.extend(typed, lit.predicate, lit.args) == []:
                found = True
                if len(_instances(lit, typed)) == 1:
                    block = self._block(lit, typed)
                    self._add(ach, block.written, block.node)
        if found:
            return
        for lit in statics:
            nxt = self.extend(typed, lit.predicate, lit.args)
            if nxt is None:
                return
            if not nxt:
                if len(_instances(lit, typed)) == 1:
                    block = self._block(lit, typed)
                    self._add(ach, block.written, block.node)
                return
            typed = nxt
        if filters and not any(self._filters_ok(b, filters) for b in typed):
            block = self._filter_block(ach.name, filters, typed)
            self._add(ach, block.written, block.node)

    def _joint(
        self,
        ach: _Achiever,
        residual: Sequence[Formula],
        statics: Sequence[Atom],
        fluents: Sequence[Atom],
    ) -> _Achiever:
        """No single precondition to blame: name them (or the residual condition) together."""
        parts = [formula_to_pddl(f) for f in residual] or [
            formula_to_pddl(lit) for lit in (*statics, *fluents)
        ]
        written = " and ".join(parts) or "its precondition"
        ach.blocks.append(_Block(written, _Node(written, ("joint", ach.name, written), _JOINT)))
        return ach

    def residual_blocks(self, f: Formula, b: Binding) -> list[Atom]:
        """Atoms (patterns) that no reachable atom fits and that make ``f`` false under ``b``.

        Negative literals are taken to hold (as in the relaxation); a quantifier is
        expanded over its objects; at most :data:`MAX_TARGETS` atoms are returned.
        """
        if isinstance(f, Atom):
            args = tuple(b.get(t, t) for t in f.args)
            if f.predicate == "=" or self.matches(f.predicate, args):
                return []
            return [Atom(f.predicate, args)]
        if isinstance(f, And):
            out: list[Atom] = []
            for p in f.parts:
                out.extend(self.residual_blocks(p, b))
                if len(out) >= MAX_TARGETS:
                    break
            return out[:MAX_TARGETS]
        if isinstance(f, Or):
            out = []
            for p in f.parts:
                got = self.residual_blocks(p, b)
                if not got:
                    return []
                out.extend(got)
            return out[:MAX_TARGETS]
        if isinstance(f, Forall | Exists):
            domains = [self.task.objects_of(p.types) for p in f.params]
            out = []
            for combo in itertools.islice(itertools.product(*domains), MAX_BINDINGS):
                got = self.residual_blocks(
                    f.body, {**b, **dict(zip((p.name for p in f.params), combo))}
                )
                if isinstance(f, Exists):
                    if not got:
                        return []
                    if not out:
                        out = got
                elif got:
                    out.extend(got)
                    if len(out) >= MAX_TARGETS:
                        break
            return out[:MAX_TARGETS]
        return []

    def _typed(self, b: Binding, types: Sequence[Atom]) -> bool:
        """True if every variable ``b`` binds has the type its type literal asks for."""
        for lit in types:
            v = b.get(lit.args[0])
            if v is not None and (v,) not in self.tuples(lit.predicate):
                return False
        return True

    def _block(self, lit: Atom, bindings: list[Binding]) -> _Block:
        """A static precondition no binding satisfies."""
        written = formula_to_pddl(lit)
        args = _common(lit, bindings)
        text = str(Atom(lit.predicate, args))
        key = (lit.predicate, tuple("?" if is_variable(a) else a for a in args))
        atom = Atom(lit.predicate, args)
        node = _Node(text, key, _ABSENT, weak=self.type_like(lit.predicate, args), atom=atom)
        return _Block(written, node)

    def fixes(self, atom: Atom, goals: Sequence[Atom]) -> bool:
        """True if one of ``goals`` becomes relaxed reachable with ``atom`` true at the start."""
        from delta.planning.grounding import _Grounder

        problem = replace(self.problem, init=(*self.problem.init, atom))
        g = _Grounder(normalize(self.domain, problem))
        g.build_rules()
        g.engine.run()
        return any(a.args in g.engine.rel.get(a.predicate, ()) or a == atom for a in goals)

    def type_like(self, pred: str, args: tuple[str, ...]) -> bool:
        """True if ``(pred x)`` is a static "type" of objects that ``x`` is not of.

        That is: ``pred`` holds of some objects at the start, and ``x`` has another
        static unary property that no object with ``pred`` has (``(truck obj12)``
        where ``obj12`` is a package).  Such a root is listed after the others.
        """
        if len(args) != 1 or is_variable(args[0]) or pred not in self.task.static:
            return False
        if self._unary is None:
            self._unary = {}
            for a in self.task.init:
                if len(a.args) == 1 and a.predicate in self.task.static:
                    self._unary.setdefault(a.args[0], set()).add(a.predicate)
        have = {t[0] for t in self.tuples(pred)}
        if not have:
            return False
        for other in self._unary.get(args[0], ()):
            if other != pred and not any(
                pred in self._unary.get(o, ()) for o in (t[0] for t in self.tuples(other))
            ):
                return True
        return False

    def _filter_block(self, name: str, filters: Sequence[Atom], bindings: list[Binding]) -> _Block:
        """The negative static precondition (or inequality) that no binding satisfies."""
        for f in filters:
            if any(self._filters_ok(b, (f,)) for b in bindings):
                continue
            if f.predicate == "=":
                break
            written = formula_to_pddl(Not(f))
            atom = Atom(f.predicate, _common(f, bindings))
            text = formula_to_pddl(Not(atom))
            key = ("not", atom.predicate, tuple("?" if is_variable(a) else a for a in atom.args))
            return _Block(written, _Node(text, key, _NEVER_FALSE, detail=str(atom)))
        written = " and ".join(formula_to_pddl(Not(f)) for f in filters)
        return _Block(written, _Node(written, ("joint", name, written), _JOINT))

    def _filters_ok(self, b: Binding, filters: Sequence[Atom]) -> bool:
        for f in filters:
            args = tuple(b.get(t, t) for t in f.args)
            if any(is_variable(a) for a in args):
                continue
            if f.predicate == "=":
                if args[0] == args[1]:
                    return False
            elif args in self.tuples(f.predicate):
                return False
        return True

    def never_false(self, atom: Atom) -> bool:
        """True if ``atom`` is true at the start and no action schema can delete it."""
        if atom.args not in self.init.get(atom.predicate, set()):
            return False
        for schema in self.deleters.get(atom.predicate, ()):
            sigma = _unify(schema.head, atom.args)
            if sigma is None:
                continue
            fits = True
            for p in schema.condition:
                if isinstance(p, Atom) and p.predicate.startswith(TYPE_PREFIX):
                    v = p.args[0]
                    if v in sigma and (sigma[v],) not in self.tuples(p.predicate):
                        fits = False
                        break
            if fits:
                return False
        return True


def _unify(head: tuple[str, ...], target: tuple[str, ...]) -> Binding | None:
    """The binding of ``head``'s variables that makes it fit ``target`` (whose variables match anything)."""
    if len(head) != len(target):
        return None
    sigma: Binding = {}
    for h, t in zip(head, target, strict=True):
        if is_variable(t):
            continue
        if is_variable(h):
            if sigma.setdefault(h, t) != t:
                return None
        elif h != t:
            return None
    return sigma


def _instances(lit: Atom, bindings: Sequence[Binding]) -> list[tuple[str, ...]]:
    """The distinct argument tuples of ``lit`` under ``bindings`` (unbound variables stay)."""
    out: dict[tuple[str, ...], None] = {}
    for b in bindings:
        out[tuple(b.get(t, t) for t in lit.args)] = None
        if len(out) > MAX_TARGETS:
            break
    return list(out)


def _common(lit: Atom, bindings: Sequence[Binding]) -> tuple[str, ...]:
    """``lit``'s arguments with the objects every binding agrees on (variables elsewhere)."""
    out: list[str] = []
    for t in lit.args:
        values = {b.get(t, t) for b in bindings}
        out.append(values.pop() if len(values) == 1 else t)
    return tuple(out)


def _goal_literals(task: NormalTask) -> list[tuple[Atom, bool]]:
    out: list[tuple[Atom, bool]] = []
    for p in _parts(task.goal):
        if isinstance(p, Atom):
            out.append((p, True))
        elif isinstance(p, Not) and isinstance(p.arg, Atom):
            out.append((p.arg, False))
    return out


# ---------------------------------------------------------------------------
# Step 2: relaxed reachability with negative conditions, on the ground task


def _lifted_literal(
    action: Action | None, args: tuple[str, ...], atom: Atom, positive: bool
) -> str:
    """The precondition of ``action`` as written that the ground literal comes from."""
    ground = formula_to_pddl(atom if positive else Not(atom))
    if action is None:
        return ground
    binding = {p.name: a for p, a in zip(action.params, args, strict=False)}
    found: list[str] = []

    def walk(f: Formula, pos: bool) -> None:
        if found:
            return
        if isinstance(f, Atom):
            if pos == positive and f.predicate == atom.predicate and len(f.args) == len(atom.args):
                for t, g in zip(f.args, atom.args, strict=True):
                    v = binding.get(t, t)
                    if not is_variable(v) and v != g:
                        return
                found.append(formula_to_pddl(f if pos else Not(f)))
        elif isinstance(f, Not):
            walk(f.arg, not pos)
        elif isinstance(f, And | Or):
            for p in f.parts:
                walk(p, pos)
        elif isinstance(f, Imply):
            walk(f.antecedent, not pos)
            walk(f.consequent, pos)
        elif isinstance(f, Exists | Forall):
            walk(f.body, pos)

    walk(action.precondition, True)
    return found[0] if found else ground


class _Ground(_Graph):
    """Step 2 on the ground task (see the module docstring)."""

    def __init__(self, task: GroundTask, domain: Domain, problem: Problem, lifted: _Lifted) -> None:
        from delta.planning.heuristics._relaxed import INF, RelaxedTask
        from delta.planning.heuristics.hmax import explore

        super().__init__()

        self.task = task
        self.rt = RelaxedTask(task)
        hm = explore(self.rt, self.rt.facts(task.initial), self.rt.base_cost)[0]
        self.reached = [h < INF for h in hm]
        self.achievers = self.rt.achievers
        self.n = task.num_facts
        self.actions = {a.name: a for a in domain.actions}
        self.goal_formula = problem.goal
        self.lifted = lifted

    def text(self, f: int) -> str:
        n = self.n
        if f < n:
            atom = self.task.facts[f]
            return _THE_GOAL if atom == GOAL_FACT else str(atom)
        if f < 2 * n and f < self.rt.artificial_pre:
            return formula_to_pddl(Not(self.task.facts[f - n]))
        return "true"

    def _written(self, owner: int, f: int) -> str:
        """The precondition as written of relaxed operator ``owner`` that needs ``f``."""
        if owner < 0:
            return self.text(f)
        op = self.task.operators[owner]
        atom = self.task.facts[f if f < self.n else f - self.n]
        if op.action == GOAL_ACTION:
            action: Action | None = Action(GOAL_ACTION, (), self.goal_formula)
        else:
            action = self.actions.get(op.action)
        return _lifted_literal(action, op.args, atom, f < self.n)

    def node(self, f: int, stack: set[object]) -> _Node:
        text = self.text(f)
        if f in stack:
            return _Node(text, f, _CYCLE)
        node, new = self._open(text, f)
        if not new:
            return node
        stack.add(f)
        rt = self.rt
        for o in self.achievers[f]:
            if o == rt.goal_op:
                continue
            owner = rt.owner[o]
            name = "a derived-predicate rule" if owner < 0 else self.task.operators[owner].action
            ach = _Achiever(name)
            for p in rt.preconditions[o]:
                if p >= rt.artificial_pre or self.reached[p]:
                    continue
                ach.blocks.append(_Block(self._written(owner, p), self.node(p, stack)))
            if ach.blocks:
                node.achievers.append(ach)
        stack.discard(f)
        if not node.achievers:
            if f >= self.n:
                node.root = _NEVER_FALSE
                node.detail = str(self.task.facts[f - self.n])
            else:
                atom = self.task.facts[f]
                reachable = atom.args in self.lifted.rel.get(atom.predicate, set())
                node.root = _PRUNED if reachable else _ABSENT
        return node


# ---------------------------------------------------------------------------
# Steps 3 and 4


def _mutex_goals(lifted: _Lifted, domain: Domain, goal: Sequence[Atom]) -> list[UnsolvableCause]:
    arity = {p.name: len(p.params) for p in domain.predicates}
    invariants = balanced_invariants(lifted.real)
    groups = mutex_groups(invariants, lifted.real.init)
    out: list[UnsolvableCause] = []
    seen: set[frozenset[Atom]] = set()
    for inv in groups:
        parts = dict(inv)
        by_key: dict[tuple[str, ...], list[Atom]] = {}
        for a in goal:
            pos = parts.get(a.predicate)
            if pos is None:
                continue
            by_key.setdefault(tuple(a.args[i] for i in pos), []).append(a)
        for key, atoms in by_key.items():
            atoms = list(dict.fromkeys(atoms))
            if len(atoms) < 2 or frozenset(atoms) in seen:
                continue
            seen.add(frozenset(atoms))
            texts = [str(a) for a in atoms]
            group = _group_text(inv, key, arity)
            out.append(
                UnsolvableCause(
                    CauseKind.MUTEX,
                    f"goals {_names(texts)} cannot hold together: at most one of {group} "
                    "is true in any reachable state",
                    tuple(texts),
                    (),
                    tuple(texts),
                )
            )
    return out


def _group_text(inv: Invariant, key: tuple[str, ...], arity: dict[str, int]) -> str:
    """``(at b1 *), (holding b1)``: the atoms of one mutex group (``*`` ranges over objects)."""
    out = []
    for pred, pos in inv:
        args = ["*"] * arity.get(pred, len(pos))
        for k, i in enumerate(pos):
            args[i] = key[k]
        out.append(str(Atom(pred, tuple(args))))
    return _names(out, 4).replace(" and ", " or ") if len(out) > 1 else out[0]


def _exhausted(task: GroundTask, expanded: int | None) -> UnsolvableCause:
    """Step 4: the search found no plan although everything is relaxed reachable."""
    adders: set[int] = {ax.head for ax in task.axioms}
    adders_of: dict[int, list[int]] = {}
    deleters: dict[int, list[int]] = {}
    for i, op in enumerate(task.operators):
        for f in op.add:
            adders_of.setdefault(f, []).append(i)
        for f in op.delete:
            deleters.setdefault(f, []).append(i)
        for ce in op.cond_effects:
            for f in ce.add:
                adders_of.setdefault(f, []).append(i)
            for f in ce.delete:
                deleters.setdefault(f, []).append(i)
    adders.update(adders_of)
    # The facts that matter, nearest to the goal first: the goal facts, then the
    # preconditions of the actions that add them, and so on backwards (bounded).
    need: dict[int, str] = dict.fromkeys(task.goal, "")
    frontier = list(task.goal)
    seen_ops: set[int] = set()
    while frontier and len(need) < MAX_FACTS:
        nxt: list[int] = []
        for f in frontier:
            for i in adders_of.get(f, ()):
                if i in seen_ops:
                    continue
                seen_ops.add(i)
                op = task.operators[i]
                for p in op.pre:
                    if p not in need:
                        need[p] = op.action
                        nxt.append(p)
        frontier = nxt
    found: list[str] = []
    facts: list[str] = []
    actions: list[str] = []
    for f, needer in need.items():
        if not task.initial >> f & 1 or f in adders or f not in deleters:
            continue
        dels = list(dict.fromkeys(task.operators[i].action for i in deleters[f]))
        actions.extend(a for a in dels if a not in actions)
        facts.append(str(task.facts[f]))
        what = f"goal {task.facts[f]}" if not needer else f"{task.facts[f]} (needed by {needer})"
        found.append(
            f"{what} is true at the start, deleted by {_names(dels)} and added by no action"
        )
    states = f"after {expanded} expanded states" if expanded is not None else "by the search"
    msg = (
        "every goal fact is reachable when delete effects are ignored and no two goal facts "
        f"are known to exclude each other, but the reachable states were exhausted {states}: "
        "the cause is in the delete effects"
    )
    if found:
        shown = "; ".join(found[:2])
        more = f"; and {len(found) - 2} more" if len(found) > 2 else ""
        msg += f"; irreversible: {shown}{more}"
    return UnsolvableCause(
        CauseKind.EXHAUSTED,
        msg,
        tuple(str(task.facts[f]) for f in task.goal),
        tuple(actions),
        tuple(facts),
    )


# ---------------------------------------------------------------------------
# The driver


def _explain(
    domain: Domain, problem: Problem, task: GroundTask | None, expanded: int | None
) -> UnsolvableExplanation:
    lifted = _Lifted(domain, problem)
    causes: list[UnsolvableCause] = []
    done: set[Atom] = set()
    # Step 1
    collector = _Collector(lifted.memo)
    goal_nodes: list[tuple[str, _Node]] = []
    for atom, positive in _goal_literals(lifted.task):
        if positive:
            if atom == GOAL_FACT:
                # Reachability does not look into a complex goal: see what the goal needs.
                node = lifted.node(atom.predicate, atom.args, set())
                if node.root is None and all(
                    b.node.root == _JOINT for a in node.achievers for b in a.blocks
                ):
                    continue  # nothing found here: step 2 looks at the ground goal
            elif lifted.matches(atom.predicate, atom.args):
                continue
            else:
                node = lifted.node(atom.predicate, atom.args, set())
            text = _THE_GOAL if atom == GOAL_FACT else str(atom)
            goal_nodes.append((text, node))
            done.add(atom)
        elif lifted.never_false(atom):
            text = formula_to_pddl(Not(atom))
            goal_nodes.append((text, _Node(text, ("not", atom), _NEVER_FALSE, detail=str(atom))))
            done.add(atom)
    collector.needers(lifted.memo.values())
    for text, node in goal_nodes:
        collector.walk(text, node)
    goal_by_text = {str(a): a for a, positive in _goal_literals(lifted.task) if positive}
    causes.extend(_causes(collector, lifted.count, lifted.fixes, goal_by_text))
    # Step 2
    if task is None:
        from delta.planning.grounding import ground

        task = ground(domain, problem)
    ground_step = _Ground(task, domain, problem, lifted)
    rt = ground_step.rt
    gcollector = _Collector(ground_step.memo)
    ggoals: list[tuple[str, _Node]] = []
    goal_ids = [(f, task.facts[f]) for f in task.goal] + [
        (task.num_facts + f, task.facts[f]) for f in task.goal_neg
    ]
    for rf, atom in goal_ids:
        if atom in done or rf >= rt.artificial_pre or ground_step.reached[rf]:
            continue
        if rf < task.num_facts and not lifted.matches(atom.predicate, atom.args):
            continue  # not even reachable ignoring negative conditions: step 1 has said why
        node = ground_step.node(rf, set())
        ggoals.append((ground_step.text(rf), node))
    gcollector.needers(ground_step.memo.values())
    for text, node in ggoals:
        gcollector.walk(text, node)
    causes.extend(_causes(gcollector, ground_step.count))
    if not causes:
        # Step 3, then 4
        goal_atoms = [task.facts[f] for f in task.goal]
        causes = _mutex_goals(lifted, domain, goal_atoms) or [_exhausted(task, expanded)]
    kept = causes[:MAX_CAUSES]
    return UnsolvableExplanation(tuple(kept), len(causes) - len(kept))
