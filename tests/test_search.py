"""Search on hand-built and random ground tasks (no parser or grounding needed)."""

from __future__ import annotations

import heapq
import math
import random
import signal
import time
from collections.abc import Callable
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from delta.pddl.model import Atom
from delta.planning.search import (
    AxiomEvaluator,
    SearchStatus,
    SuccessorGenerator,
    astar,
    gbfs,
)
from delta.planning.task import (
    GroundAxiom,
    GroundConditionalEffect,
    GroundOperator,
    GroundTask,
    mask_of,
)

# ---------------------------------------------------------------------------
# helpers


def make_task(
    n_facts: int,
    init: list[int],
    goal: list[int],
    ops: list[GroundOperator],
    *,
    goal_neg: tuple[int, ...] = (),
    axioms: tuple[GroundAxiom, ...] = (),
    derived: tuple[int, ...] = (),
) -> GroundTask:
    facts = tuple(Atom(f"p{i}") for i in range(n_facts))
    return GroundTask(
        name="t",
        domain_name="d",
        facts=facts,
        initial=mask_of(init),
        goal=tuple(goal),
        goal_neg=goal_neg,
        operators=tuple(ops),
        axioms=axioms,
        derived=derived,
        has_action_costs=any(o.cost != 1 for o in ops),
    )


def op(
    name: str, pre: list[int], add: list[int], dele: list[int], cost: int = 1, **kw: object
) -> GroundOperator:
    return GroundOperator(
        name, (), tuple(pre), tuple(kw.pop("neg", ())), tuple(add), tuple(dele), cost, **kw
    )  # type: ignore[arg-type]


def dijkstra(task: GroundTask) -> float:
    """Optimal cost by a plain uniform-cost search over task.applicable_operators."""
    init = task.close(task.initial)
    best = {init: 0}
    heap = [(0, 0, init)]
    n = 0
    while heap:
        g, _, s = heapq.heappop(heap)
        if g > best[s]:
            continue
        if task.is_goal(s):
            return g
        for o in task.applicable_operators(s):
            t = task.successor(s, o)
            ng = g + o.cost
            if ng < best.get(t, math.inf):
                best[t] = ng
                n += 1
                heapq.heappush(heap, (ng, n, t))
    return math.inf


def goal_distances(task: GroundTask) -> dict[int, float]:
    """h*(s) for every reachable state (backward Dijkstra on the explicit graph)."""
    init = task.close(task.initial)
    edges: dict[int, list[tuple[int, int]]] = {}
    frontier = [init]
    seen = {init}
    while frontier:
        s = frontier.pop()
        for o in task.applicable_operators(s):
            t = task.successor(s, o)
            edges.setdefault(t, []).append((s, o.cost))
            if t not in seen:
                seen.add(t)
                frontier.append(t)
    dist: dict[int, float] = {}
    heap = [(0, s) for s in seen if task.is_goal(s)]
    heapq.heapify(heap)
    while heap:
        d, s = heapq.heappop(heap)
        if s in dist:
            continue
        dist[s] = d
        for p, c in edges.get(s, []):
            if p not in dist:
                heapq.heappush(heap, (d + c, p))
    return {s: dist.get(s, math.inf) for s in seen}


def run_plan(task: GroundTask, ops: tuple[GroundOperator, ...]) -> int:
    s = task.close(task.initial)
    for o in ops:
        assert o.applicable(s), o.name
        s = task.successor(s, o)
    return s


@st.composite
def strips_ground_tasks(draw: st.DrawFn, max_facts: int = 7, max_ops: int = 10) -> GroundTask:
    n = draw(st.integers(2, max_facts))
    fact = st.integers(0, n - 1)
    n_ops = draw(st.integers(1, max_ops))
    ops = []
    for k in range(n_ops):
        pre = draw(st.lists(fact, max_size=2, unique=True))
        add = draw(st.lists(fact, min_size=1, max_size=2, unique=True))
        dele = draw(st.lists(fact, max_size=2, unique=True))
        cost = draw(st.integers(0, 3))
        ops.append(op(f"o{k}", pre, add, dele, cost))
    init = draw(st.lists(fact, max_size=3, unique=True))
    goal = draw(st.lists(fact, min_size=1, max_size=3, unique=True))
    return make_task(n, init, goal, ops)


# ---------------------------------------------------------------------------
# hand-built tasks


def chain_task(length: int) -> GroundTask:
    """p0 -> p1 -> ... -> p<length>, plus an expensive shortcut p0 -> p<length>."""
    ops = [op(f"step{i}", [i], [i + 1], [i]) for i in range(length)]
    ops.append(op("jump", [0], [length], [0], cost=length + 5))
    return make_task(length + 1, [0], [length], ops)


def test_astar_finds_cheapest_path_and_counts() -> None:
    task = chain_task(4)
    res = astar(task)
    assert res.status is SearchStatus.SOLVED
    assert res.cost == 4
    assert [o.action for o in res.operators or ()] == ["step0", "step1", "step2", "step3"]
    # uniform cost: f jumps at every layer, the goal is the 5th expansion
    assert res.expanded == 5
    assert res.expanded_until_last_jump == 4
    assert res.initial_h == 0
    assert res.generated >= 5


def test_perfect_heuristic_expands_only_the_plan() -> None:
    task = chain_task(6)
    hstar = goal_distances(task)
    res = astar(task, lambda s: hstar[s])
    assert res.cost == 6
    assert res.expanded == 7  # the plan's states, goal included
    assert res.expanded_until_last_jump == 0
    assert res.initial_h == 6


def test_ties_broken_towards_smaller_h() -> None:
    # two equally cheap routes; with h* every f is equal, smaller h must come first
    ops = [
        op("a1", [0], [1], [0]),
        op("a2", [1], [3], [1]),
        op("b1", [0], [2], [0]),
        op("b2", [2], [3], [2]),
    ]
    task = make_task(4, [0], [3], ops)
    hstar = goal_distances(task)
    res = astar(task, lambda s: hstar[s])
    assert res.cost == 2
    assert res.expanded == 3


def test_unsolvable_and_dead_end_initial_state() -> None:
    task = make_task(3, [0], [2], [op("a", [0], [1], [0])])
    res = astar(task)
    assert res.status is SearchStatus.UNSOLVABLE
    assert res.operators is None and res.to_plan() is None
    res2 = astar(task, lambda s: math.inf)
    assert res2.status is SearchStatus.UNSOLVABLE
    assert res2.expanded == 0 and res2.initial_h == math.inf
    assert gbfs(task, lambda s: 0).status is SearchStatus.UNSOLVABLE


def test_dead_end_pruning() -> None:
    # the heuristic marks p1 states as dead ends: only the costlier route remains
    ops = [op("cheap", [0], [1], [0]), op("fin", [1], [3], []), op("dear", [0], [3], [0], cost=5)]
    task = make_task(4, [0], [3], ops)
    p1 = 1 << 1
    res = astar(task, lambda s: math.inf if s & p1 and not s & (1 << 3) else 0)
    assert res.cost == 5


def test_reopening_with_inconsistent_heuristic() -> None:
    # s0 -a(1)-> s1 -c(1)-> s3 -> goal; s0 -b(3)-> s3 ; h(s1) is large (inconsistent but admissible)
    ops = [
        op("a", [0], [1], [0]),
        op("b", [0], [3], [0], cost=3),
        op("c", [1], [3], [1]),
        op("d", [3], [4], [3], cost=10),
    ]
    task = make_task(5, [0], [4], ops)
    hvals = {1 << 0: 0, 1 << 1: 11, 1 << 3: 0, 1 << 4: 0}
    res = astar(task, lambda s: hvals.get(s, 0))
    assert res.cost == 12
    assert [o.action for o in res.operators or ()] == ["a", "c", "d"]
    assert res.reopened >= 1


def test_artificial_operators_are_dropped_from_plan() -> None:
    ops = [
        GroundOperator("pick", ("r", "b"), (0,), (), (1,), (0,)),
        GroundOperator("__goal", (), (1,), (), (2,), (), cost=0),
    ]
    task = make_task(3, [0], [2], ops)
    res = astar(task)
    assert res.cost == 1
    plan = res.to_plan()
    assert plan is not None
    assert plan.to_strings() == ["(pick r b)"]
    assert plan.cost == 1


def test_negative_preconditions_and_goals() -> None:
    ops = [
        op("set", [], [1], [], neg=(0,)),
        op("clear", [], [], [0]),
        op("done", [1], [2], [1], neg=(0,)),
    ]
    task = make_task(3, [0], [2], ops, goal_neg=(1,))
    res = astar(task)
    assert [o.action for o in res.operators or ()] == ["clear", "set", "done"]
    assert res.cost == dijkstra(task) == 3


def test_conditional_effects() -> None:
    # toggle adds p2 only when p1 holds
    ce = GroundConditionalEffect((1,), (), (2,), ())
    ops = [
        GroundOperator("toggle", (), (0,), (), (), (), 1, (ce,)),
        op("prep", [0], [1], []),
    ]
    task = make_task(3, [0], [2], ops)
    res = astar(task)
    assert [o.action for o in res.operators or ()] == ["prep", "toggle"]


def test_axioms_are_closed_after_each_step() -> None:
    # derived p3 <- p1 and p2 ; goal p3
    ax = (GroundAxiom(3, (1, 2), ()),)
    ops = [op("a", [0], [1], []), op("b", [0], [2], [])]
    task = make_task(4, [0], [3], ops, axioms=ax, derived=(3,))
    res = astar(task)
    assert res.cost == 2
    assert task.is_goal(run_plan(task, res.operators or ()))


def test_gbfs_follows_heuristic_and_returns_valid_plan() -> None:
    task = chain_task(5)
    res = gbfs(task, lambda s: 0 if s & (1 << 5) else 1)
    assert res.solved
    assert res.cost == sum(o.cost for o in res.operators or ())
    assert task.is_goal(run_plan(task, res.operators or ()))


def _counter_task(bits: int) -> GroundTask:
    """A binary counter with an unreachable goal: 2**bits states.

    The goal fact ``bits`` is added by an operator that needs every bit and
    fact ``bits + 1``, which nothing adds; so every counter operator matters
    for the goal (the searches skip operators that cannot).
    """
    ops = []
    for i in range(bits):
        # set bit i, clear all lower bits, when lower bits are all set and bit i is clear
        ops.append(op(f"inc{i}", list(range(i)), [i], list(range(i)), neg=(i,)))
    ops.append(op("done", [*range(bits), bits + 1], [bits], []))
    return make_task(bits + 2, [], [bits], ops)


def test_time_limit_stops_cleanly() -> None:
    task = _counter_task(40)
    t0 = time.perf_counter()
    res = astar(task, time_limit=0.2)
    assert time.perf_counter() - t0 < 2.0
    assert res.status is SearchStatus.TIMEOUT
    assert res.expanded > 0 and res.operators is None
    assert gbfs(task, lambda s: 0, time_limit=0.2).status is SearchStatus.TIMEOUT


def test_node_and_memory_limits() -> None:
    task = _counter_task(40)
    res = astar(task, node_limit=1000)
    assert res.status is SearchStatus.MEMORY_LIMIT
    assert res.expanded <= 1000 + 128
    res2 = astar(task, memory_limit_mb=1, time_limit=5)
    assert res2.status is SearchStatus.MEMORY_LIMIT


def test_counter_task_is_exhausted() -> None:
    res = astar(_counter_task(8))
    assert res.status is SearchStatus.UNSOLVABLE
    assert res.expanded == 2**8


# ---------------------------------------------------------------------------
# random tasks


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(strips_ground_tasks(), st.integers(0, 2**32 - 1))
def test_astar_is_optimal_on_random_tasks(task: GroundTask, seed: int) -> None:
    opt = dijkstra(task)
    res = astar(task)
    if opt == math.inf:
        assert res.status is SearchStatus.UNSOLVABLE
        return
    assert res.status is SearchStatus.SOLVED
    assert res.cost == opt
    assert task.is_goal(run_plan(task, res.operators or ()))
    assert sum(o.cost for o in res.operators or ()) == opt
    # an admissible but inconsistent heuristic: random fractions of h*
    hstar = goal_distances(task)
    rng = random.Random(seed)
    cache: dict[int, float] = {}

    def h(s: int) -> float:
        if s not in cache:
            hs = hstar.get(s, math.inf)
            cache[s] = hs if hs == math.inf else math.floor(hs * rng.random())
        return cache[s]

    res2 = astar(task, h)
    assert res2.cost == opt
    g = gbfs(task, h)
    assert g.solved and task.is_goal(run_plan(task, g.operators or ()))


@settings(max_examples=40, deadline=None)
@given(
    strips_ground_tasks(max_facts=10, max_ops=25),
    st.lists(st.integers(0, 2**10 - 1), min_size=1, max_size=8),
)
def test_successor_generator_matches_scan(task: GroundTask, states: list[int]) -> None:
    gen = SuccessorGenerator(task.operators)
    for s in states:
        expected = [i for i, o in enumerate(task.operators) if o.applicable(s)]
        assert sorted(gen.applicable(s)) == expected


def _heuristics() -> dict[str, Callable[[GroundTask], Callable[[int], float]]]:
    try:
        from delta.planning.heuristics import HEURISTICS
    except ImportError:
        pytest.skip("delta.planning.heuristics not available yet")
    return HEURISTICS  # type: ignore[return-value]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(strips_ground_tasks())
def test_lmcut_astar_is_optimal_and_admissible_on_random_tasks(task: GroundTask) -> None:
    heur = _heuristics()
    h = heur["lmcut"](task)
    opt = dijkstra(task)
    res = astar(task, h)
    if opt == math.inf:
        assert res.status is SearchStatus.UNSOLVABLE
        return
    assert res.cost == opt
    # h(s) <= h*(s) along the optimal plan
    hstar = goal_distances(task)
    s = task.close(task.initial)
    for o in (*(res.operators or ()), None):
        assert h(s) <= hstar[s]
        if o is not None:
            s = task.successor(s, o)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_axiom_evaluator_matches_task_close(data: st.DataObject) -> None:
    n_base = data.draw(st.integers(1, 5))
    n_derived = data.draw(st.integers(1, 6))
    n = n_base + n_derived
    layer_of = {n_base + k: data.draw(st.integers(0, 2)) for k in range(n_derived)}
    axioms = []
    for _k in range(data.draw(st.integers(1, 10))):
        head = data.draw(st.integers(n_base, n - 1))
        lay = layer_of[head]
        same_or_lower = [f for f in range(n) if f < n_base or layer_of[f] <= lay]
        lower = [f for f in range(n) if f < n_base or layer_of[f] < lay]
        body = data.draw(st.lists(st.sampled_from(same_or_lower), max_size=3, unique=True))
        neg = data.draw(st.lists(st.sampled_from(lower), max_size=2, unique=True))
        axioms.append(GroundAxiom(head, tuple(body), tuple(neg), lay))
    task = make_task(n, [], [0], [], axioms=tuple(axioms), derived=tuple(range(n_base, n)))
    ev = AxiomEvaluator(task)
    for s in data.draw(st.lists(st.integers(0, 2**n - 1), min_size=1, max_size=6)):
        assert ev(s) == task.close(s)


def test_pruning_hook_filters_expanded_operators() -> None:
    task = chain_task(4)
    seen: list[int] = []

    def no_jump(state: int, applicable: list[int]) -> list[int]:
        seen.append(state)
        return [i for i in applicable if task.operators[i].action != "jump"]

    res = astar(task, pruning=no_jump)
    assert res.cost == 4 and len(seen) == res.expanded - 1  # not called on the goal
    # pruning everything away makes the task unsolvable for the search
    assert astar(task, pruning=lambda s, app: []).status is SearchStatus.UNSOLVABLE
    assert gbfs(task, lambda s: 0, pruning=no_jump).solved


def test_facts_and_operators_that_cannot_matter_are_ignored() -> None:
    # Goal f0 needs 'a' (pre f1), and f1 comes from 'b'.  'toggle_on/off' flip
    # f5, which nothing reads; 'noise' needs f5 and only adds f6 (never read).
    core = [op("a", [1], [0], []), op("b", [], [1], [], cost=2)]
    noise = [
        op("toggle_on", [], [5], []),
        op("toggle_off", [5], [], [5]),
        op("noise", [5], [6], []),
    ]
    plain = astar(make_task(7, [], [0], core))
    noisy = astar(make_task(7, [], [0], core + noise))
    assert plain.solved and noisy.solved
    assert noisy.cost == plain.cost == 3
    # the noise operators are never applied, so no extra states appear
    assert noisy.generated == plain.generated and noisy.expanded == plain.expanded
    assert [o.action for o in noisy.operators or ()] == ["b", "a"]
    # with f5 true initially the states differ only in f5: merged all the same
    started = astar(make_task(7, [5], [0], core + noise))
    assert started.expanded == plain.expanded and started.cost == 3
    g = gbfs(make_task(7, [5], [0], core + noise), lambda s: 0)
    assert g.solved and g.expanded == gbfs(make_task(7, [], [0], core), lambda s: 0).expanded


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="needs POSIX interval timers")
def test_signal_handlers_interrupt_a_long_search() -> None:
    # Ctrl-C, SIGALRM or SIGXCPU must stop a search at once, also when the
    # search module is compiled (compiled loops run no bytecode otherwise).
    class Stop(Exception):
        pass

    def handler(signum: int, frame: object) -> None:
        # Python drops an exception raised while it runs a weakref or GC
        # callback (it only prints it), which a collection during the search
        # can trigger; firing again shortly keeps the test from depending on
        # where the first signal lands.
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        raise Stop

    task = _counter_task(40)
    old = signal.signal(signal.SIGALRM, handler)
    t0 = time.perf_counter()
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.2)
        with pytest.raises(Stop):
            astar(task, time_limit=30)
        signal.setitimer(signal.ITIMER_REAL, 0)
        with pytest.raises(Stop):
            signal.setitimer(signal.ITIMER_REAL, 0.2)
            gbfs(task, lambda s: 0, time_limit=30)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.perf_counter() - t0 < 5.0


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    strips_ground_tasks(max_facts=8, max_ops=14),
    st.integers(0, 2**32 - 1),
    st.sampled_from([0.0, 0.5, 0.8, 1.0]),
)
def test_lazy_evaluation_expands_like_eager_evaluation(
    task: GroundTask, seed: int, alpha: float
) -> None:
    """Deferred evaluation keeps the cost; with a consistent heuristic also the
    expansions before the last f-layer, with fewer or equal evaluations."""
    hstar = goal_distances(task)
    calls = {"lazy": 0, "eager": 0}
    mode = "eager"

    def consistent(s: int) -> float:
        # floor(alpha * h*) with one alpha <= 1 is consistent for integer costs
        calls[mode] += 1
        hs = hstar.get(s, math.inf)
        return hs if hs == math.inf else math.floor(alpha * hs)

    eager = astar(task, consistent, lazy=False)
    mode = "lazy"
    lazy = astar(task, consistent)
    assert lazy.status is eager.status
    assert lazy.cost == eager.cost
    if eager.solved:
        assert task.is_goal(run_plan(task, lazy.operators or ()))
        assert sum(o.cost for o in lazy.operators or ()) == eager.cost
        assert lazy.expanded_until_last_jump == eager.expanded_until_last_jump
    else:
        assert lazy.expanded == eager.expanded
    assert lazy.evaluated <= eager.evaluated
    assert calls["lazy"] == lazy.evaluated and calls["eager"] == eager.evaluated

    # admissible but inconsistent (a random fraction per state): still optimal
    rng = random.Random(seed)
    cache: dict[int, float] = {}

    def inconsistent(s: int) -> float:
        if s not in cache:
            hs = hstar.get(s, math.inf)
            cache[s] = hs if hs == math.inf else math.floor(hs * rng.random())
        return cache[s]

    a = astar(task, inconsistent)
    assert a.status is eager.status and a.cost == eager.cost
    if a.solved:
        assert task.is_goal(run_plan(task, a.operators or ()))


def test_lazy_evaluation_skips_children_never_reached() -> None:
    # a star of detours around a perfect path: eager evaluates them all
    n = 6
    ops = [op(f"step{i}", [i], [i + 1], [i]) for i in range(n)]
    ops += [op(f"side{j}", [0], [n + 1 + j], [0]) for j in range(5)]
    ops += [op(f"back{j}", [n + 1 + j], [n], [n + 1 + j], cost=20) for j in range(5)]
    task = make_task(n + 6, [0], [n], ops)
    hstar = goal_distances(task)
    lazy = astar(task, lambda s: hstar.get(s, math.inf))
    eager = astar(task, lambda s: hstar.get(s, math.inf), lazy=False)
    assert lazy.cost == eager.cost == n
    assert lazy.expanded == eager.expanded == n + 1
    assert eager.evaluated == 1 + n + 5
    assert lazy.evaluated == 1 + n


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.just(None), st.integers(0, 3)), max_size=3000))
def test_open_list_bucket_is_fifo_across_compaction(script: list[int | None]) -> None:
    """A bucket pops in arrival order, also after its consumed front is dropped
    (None pops when not empty; n pushes n + 1 entries)."""
    from collections import deque

    from delta.planning.search import _Fifo

    bucket = _Fifo((0, 0, 0))
    ref: deque[tuple[int, int, int]] = deque([(0, 0, 0)])
    counter = 0
    for step in [*script, *([None] * 3000)]:
        if step is None:
            if ref:
                assert not bucket.empty()
                assert bucket.pop() == ref.popleft()
            assert bucket.empty() == (not ref)
        else:
            for _ in range(step + 1):
                counter += 1
                bucket.items.append((counter, counter, counter))
                ref.append((counter, counter, counter))
            assert not bucket.empty()
        # memory: the consumed front never exceeds the live entries (beyond 1024)
        assert bucket.head < 1024 or 2 * bucket.head < len(bucket.items)


def test_lmcut_is_called_like_any_heuristic() -> None:
    """A* calls LM-cut directly (a native call); the search is the same as through
    a plain callable wrapping it."""
    from delta.planning.heuristics import LMCutHeuristic

    rng = random.Random(7)
    for _ in range(30):
        n = 7
        ops = [
            op(
                f"o{i}",
                rng.sample(range(n), rng.randint(0, 2)),
                rng.sample(range(n), rng.randint(1, 2)),
                rng.sample(range(n), rng.randint(0, 2)),
                cost=rng.randint(0, 3),
            )
            for i in range(12)
        ]
        task = make_task(n, [0], [n - 1], ops)
        h = LMCutHeuristic(task)
        direct = astar(task, h)
        wrapped = astar(task, lambda s, h=h: h(s))
        # every field (status, plan, counts, message) but the clock
        assert replace(direct, search_time=0.0) == replace(wrapped, search_time=0.0)
        assert direct.initial_h == wrapped.initial_h == h(task.initial)


def test_hand_built_tasks_may_use_lists() -> None:
    """Sequence fields given as lists become tuples (the compiled modules read tuples)."""
    o = GroundOperator("a", ["x"], [0], [], [1], [0])  # type: ignore[arg-type]
    ce = GroundConditionalEffect([1], [], [2], [])  # type: ignore[arg-type]
    o2 = GroundOperator("b", [], [1], [], [], [], 1, [ce])  # type: ignore[arg-type]
    ax = GroundAxiom(3, [2], [])  # type: ignore[arg-type]
    task = GroundTask(
        "t",
        "d",
        [Atom("p"), Atom("q"), Atom("r"), Atom("s")],
        1,
        [3],
        [],
        [o, o2],
        [ax],
        [3],  # type: ignore[arg-type]
    )
    for obj, names in [
        (o, ("args", "pre", "pre_neg", "add", "delete", "cond_effects")),
        (ce, ("cond", "cond_neg", "add", "delete")),
        (ax, ("body", "body_neg")),
        (task, ("facts", "goal", "goal_neg", "operators", "axioms", "derived")),
    ]:
        for name in names:
            assert type(getattr(obj, name)) is tuple, name
    assert o.pre_mask == 1 and o.add_mask == 2 and o2.cond_effects[0].add_mask == 4
    res = astar(task, None)
    assert res.solved and [x.action for x in res.operators or ()] == ["a", "b"]
