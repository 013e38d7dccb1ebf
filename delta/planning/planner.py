"""The :class:`Planner` protocol, typed results and the planner registry.

A planner turns a PDDL domain and problem into a :class:`PlanResult`, never a
bare ``None``: the :class:`PlanStatus` says whether a plan was found (and
whether it is proven optimal), proven not to exist, or why the planner
stopped.  Two planners ship with ``delta``:

* :class:`NativePlanner` grounds in-process and runs :func:`~delta.planning.search.astar`
  or :func:`~delta.planning.search.gbfs` with a heuristic from
  :data:`delta.planning.heuristics.HEURISTICS` (``"native"``);
* :class:`~delta.planning.fast_downward.FastDownwardPlanner` runs an external
  Fast Downward (``"fast-downward"``).

Third-party planners register with :func:`register_planner` or through the
``delta.planners`` entry-point group, and can test themselves with
:func:`check_planner`.
"""

from __future__ import annotations

import enum
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from delta.errors import PipelineError, UnsupportedFeatureError
from delta.pddl.model import (
    Action,
    And,
    Atom,
    Domain,
    EffectAnd,
    Not,
    ObjectDecl,
    Parameter,
    PredicateDef,
    Problem,
    TypeDef,
)
from delta.planning.plan import Plan
from delta.planning.search import SearchResult, SearchStatus, astar, gbfs
from delta.planning.task import GroundTask

if TYPE_CHECKING:
    from delta.planning.limits import Budget, LimitReached

__all__ = [
    "AnytimePlan",
    "NativePlanner",
    "PlanResult",
    "PlanStatus",
    "PlanTimes",
    "Planner",
    "available_planners",
    "check_planner",
    "get_planner",
    "plan",
    "register_planner",
]


class PlanStatus(str, enum.Enum):
    """How a planner run ended."""

    SOLVED_OPTIMALLY = "solved_optimally"
    """A plan was found and is proven optimal."""
    SOLVED = "solved"
    """A plan was found (optimality not guaranteed)."""
    UNSOLVABLE = "unsolvable"
    """Proven: no plan exists."""
    TIMEOUT = "timeout"
    """The time limit was reached before a plan was found."""
    MEMORY_LIMIT = "memory_limit"
    """A memory or expansion limit was reached before a plan was found."""
    UNSUPPORTED = "unsupported"
    """The planner (or its heuristic) does not support a feature of the task."""

    @property
    def solved(self) -> bool:
        """True for the two statuses that come with a plan."""
        return self in (PlanStatus.SOLVED_OPTIMALLY, PlanStatus.SOLVED)


@dataclass(frozen=True, slots=True)
class PlanTimes:
    """Wall-clock seconds spent parsing, grounding (translating), searching, in total."""

    parse: float = 0.0
    ground: float = 0.0
    search: float = 0.0
    total: float = 0.0

    def to_dict(self) -> dict[str, float]:
        """``{"parse": ..., "ground": ..., "search": ..., "total": ...}``."""
        return {
            "parse": self.parse,
            "ground": self.ground,
            "search": self.search,
            "total": self.total,
        }


@dataclass(frozen=True, slots=True)
class AnytimePlan:
    """One plan found by anytime search: its cost, when, by which search, and if proven optimal."""

    plan: Plan
    cost: int
    time: float
    """Seconds since the search started."""
    search: str
    """E.g. ``"gbfs-ff"``, ``"wastar-2-lmcut"``, ``"astar-lmcut"``."""
    optimal: bool = False
    """True once no cheaper plan exists (the last plan of a finished anytime search)."""

    def to_dict(self) -> dict[str, Any]:
        """``{"cost": ..., "length": ..., "time": ..., "search": ..., "optimal": ...}``."""
        return {
            "cost": self.cost,
            "length": len(self.plan),
            "time": self.time,
            "search": self.search,
            "optimal": self.optimal,
        }


def _json_number(x: int | float | None) -> int | float | None:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return None
    if isinstance(x, float) and x.is_integer():
        return int(x)
    return x


@dataclass(frozen=True, slots=True)
class PlanResult:
    """The typed outcome of :meth:`Planner.solve`.

    ``plan`` is set exactly when :attr:`solved`; ``cost`` is its cost.  Search
    statistics are ``None`` when the planner does not report them.
    ``initial_h`` is the heuristic value of the initial state (``math.inf``
    when the heuristic proves it a dead end).
    """

    status: PlanStatus
    plan: Plan | None = None
    cost: int | float | None = None
    expanded: int | None = None
    generated: int | None = None
    evaluated: int | None = None
    expanded_until_last_jump: int | None = None
    initial_h: int | float | None = None
    times: PlanTimes = field(default_factory=PlanTimes)
    planner: str = ""
    message: str = ""
    limit: str | None = None
    """For a limit stop: ``"time"``, ``"memory"`` or ``"expansions"`` (else ``None``)."""
    phase: str | None = None
    """For a limit stop: the phase it came in, ``"parse"``, ``"ground"`` or ``"search"``."""
    compiled: bool | None = None
    """Whether the compiled search ran (``None`` for planners that do not say)."""
    plans: tuple[AnytimePlan, ...] = ()
    """Anytime search: every plan found, in order, the last one the best."""

    @property
    def solved(self) -> bool:
        """True when a plan was found (optimal or not)."""
        return self.status.solved

    @property
    def optimal(self) -> bool:
        """True when the plan is proven optimal."""
        return self.status is PlanStatus.SOLVED_OPTIMALLY

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (``json.dumps`` works on it; infinities become ``None``)."""
        return {
            "status": self.status.value,
            "cost": _json_number(self.cost),
            "length": len(self.plan) if self.plan is not None else None,
            "plan": self.plan.to_strings() if self.plan is not None else None,
            "expanded": self.expanded,
            "generated": self.generated,
            "evaluated": self.evaluated,
            "expanded_until_last_jump": self.expanded_until_last_jump,
            "initial_h": _json_number(self.initial_h),
            "time": self.times.to_dict(),
            "planner": self.planner,
            "message": self.message,
            "limit": self.limit,
            "phase": self.phase,
            "compiled": self.compiled,
            "anytime": [p.to_dict() for p in self.plans],
        }


@runtime_checkable
class Planner(Protocol):
    """Anything that solves a PDDL task; see :func:`check_planner` for the contract."""

    @property
    def name(self) -> str:
        """A short name for reports, e.g. ``"native-astar-lmcut"``."""
        ...

    def solve(
        self,
        domain: Domain,
        problem: Problem,
        *,
        time_limit: float | None = None,
        memory_limit_mb: float | None = None,
    ) -> PlanResult:
        """Solve the task; never raises for 'no plan' (that is a status)."""
        ...


# ---------------------------------------------------------------------------
# Native planner

_SEARCHES = ("astar", "gbfs")
_STATUS_OF = {
    SearchStatus.UNSOLVABLE: PlanStatus.UNSOLVABLE,
    SearchStatus.TIMEOUT: PlanStatus.TIMEOUT,
    SearchStatus.MEMORY_LIMIT: PlanStatus.MEMORY_LIMIT,
}

DomainSource = Domain | str | os.PathLike[str]
ProblemSource = Problem | str | os.PathLike[str]


def _load_domain(domain: DomainSource) -> Domain:
    if isinstance(domain, Domain):
        return domain
    from delta.pddl.parser import parse_domain

    return parse_domain(Path(domain))


def _load_problem(problem: ProblemSource, domain: Domain | None = None) -> Problem:
    if isinstance(problem, Problem):
        return problem
    from delta.pddl.parser import parse_problem

    return parse_problem(Path(problem), domain)


class NativePlanner:
    """The in-process planner: grounding, then A* or greedy best-first search.

    ``search`` is ``"astar"`` or ``"gbfs"``; ``heuristic`` a key of
    :data:`delta.planning.heuristics.HEURISTICS` (``"lmcut"``, ``"hmax"``,
    ``"ff"``, ``"blind"``).  Plans from A* with an admissible heuristic are
    reported ``SOLVED_OPTIMALLY``.  ``node_limit`` caps the expansions (of
    each search); ``pruning`` names an optimality-preserving pruning of
    :func:`delta.planning.stubborn.make_pruning` (``"none"``, ``"sss"``, ...)
    or ``"orbit"``: A* merges states that are symmetric under interchangeable
    objects (orbit search; GBFS ignores it).

    ``anytime=True`` finds a first plan fast and improves it until the time
    limit: greedy best-first search with FF, then weighted A* (``f = g +
    2 h``) with ``heuristic`` for a cheaper plan, then A* with ``heuristic``
    bounded by the best cost, which either finds an optimal plan or proves
    the best one optimal (with an admissible heuristic).  Every plan found
    is in :attr:`PlanResult.plans`; ``on_plan`` (given to :meth:`solve`) is
    called with each as it comes.  A run stopped by its time limit after a
    plan was found returns the best plan (``SOLVED``, not proven optimal).
    """

    def __init__(
        self,
        search: str = "astar",
        heuristic: str = "lmcut",
        *,
        node_limit: int | None = None,
        pruning: str = "none",
        anytime: bool = False,
    ) -> None:
        if search not in _SEARCHES:
            raise PipelineError(
                f"unknown search {search!r}; expected one of {', '.join(_SEARCHES)}"
            )
        self.search = search
        self.heuristic = heuristic
        from delta.planning.stubborn import PLANNER_PRUNINGS

        if pruning not in PLANNER_PRUNINGS:
            raise PipelineError(
                f"unknown pruning {pruning!r}; expected one of {', '.join(PLANNER_PRUNINGS)}"
            )
        self.node_limit = node_limit
        self.pruning = pruning
        self.anytime = anytime

    @property
    def name(self) -> str:
        """``native-<search>-<heuristic>`` (``-<pruning>`` appended when pruning).

        Anytime search is ``native-anytime-<heuristic>``.
        """
        base = f"native-{'anytime' if self.anytime else self.search}-{self.heuristic}"
        return base if self.pruning == "none" else f"{base}-{self.pruning}"

    def __repr__(self) -> str:
        extra = ", anytime=True" if self.anytime else ""
        return f"NativePlanner(search={self.search!r}, heuristic={self.heuristic!r}{extra})"

    def solve(
        self,
        domain: DomainSource,
        problem: ProblemSource,
        *,
        time_limit: float | None = None,
        memory_limit_mb: float | None = None,
        on_plan: Callable[[AnytimePlan], None] | None = None,
    ) -> PlanResult:
        """Parse (when given paths), ground and search; see :class:`PlanResult`.

        ``time_limit`` (seconds) and ``memory_limit_mb`` (resident memory of
        the process, in MB of 2**20 bytes) hold in every phase: parsing (of
        paths), grounding and search are checked as they go, and a stop is a
        ``TIMEOUT`` or ``MEMORY_LIMIT`` result whose :attr:`PlanResult.limit`
        and :attr:`PlanResult.phase` say which limit and where.  Running out
        of memory without a limit is a ``MEMORY_LIMIT`` stop too.  Parse
        errors raise :class:`~delta.errors.InputError`.  ``on_plan`` gets
        each plan of an anytime search as it is found.
        """
        from delta.planning.limits import Budget, LimitReached

        budget = Budget(time_limit, memory_limit_mb)
        t0 = budget.start
        t1 = t2 = t0
        with budget.active():
            try:
                dom = _load_domain(domain)
                prob = _load_problem(problem, dom)
                budget.check()
                t1 = time.perf_counter()
                budget.phase = "ground"
                from delta.planning.grounding import ground

                task = ground(dom, prob)
                budget.check()
            except UnsupportedFeatureError as e:
                t2 = time.perf_counter()
                return PlanResult(
                    PlanStatus.UNSUPPORTED,
                    times=PlanTimes(t1 - t0, t2 - t1, 0.0, t2 - t0),
                    planner=self.name,
                    message=str(e),
                )
            except (LimitReached, MemoryError) as e:
                t2 = time.perf_counter()
                stop = e if isinstance(e, LimitReached) else budget.out_of_memory()
                if budget.phase == "parse":
                    t1 = t2
                return _limit_result(
                    stop, self.name, PlanTimes(t1 - t0, t2 - t1, 0.0, t2 - t0), _compiled()
                )
            t2 = time.perf_counter()
            res = self._search(task, budget, on_plan)
        t3 = time.perf_counter()
        times = PlanTimes(t1 - t0, t2 - t1, res.times.search, t3 - t0)
        return _replace_times(res, times)

    def solve_task(
        self,
        task: GroundTask,
        *,
        time_limit: float | None = None,
        memory_limit_mb: float | None = None,
        on_plan: Callable[[AnytimePlan], None] | None = None,
    ) -> PlanResult:
        """Search an already grounded task (building the heuristic counts as search time)."""
        from delta.planning.limits import Budget

        budget = Budget(time_limit, memory_limit_mb)
        budget.phase = "search"
        with budget.active():
            return self._search(task, budget, on_plan)

    def _search(
        self,
        task: GroundTask,
        budget: Budget,
        on_plan: Callable[[AnytimePlan], None] | None,
    ) -> PlanResult:
        from delta.planning.limits import LimitReached

        budget.phase = "search"
        t0 = time.perf_counter()
        try:
            if self.anytime:
                return self._anytime(task, budget, on_plan, t0)
            return self._one_search(task, budget, t0)
        except (LimitReached, MemoryError) as e:
            t1 = time.perf_counter()
            stop = e if isinstance(e, LimitReached) else budget.out_of_memory()
            return _limit_result(
                stop, self.name, PlanTimes(search=t1 - t0, total=t1 - t0), compiled=_compiled()
            )

    def _heuristic(self, name: str, task: GroundTask) -> Any:
        from delta.planning.heuristics import HEURISTICS

        try:
            factory = HEURISTICS[name]
        except KeyError:
            raise PipelineError(
                f"unknown heuristic {name!r}; expected one of {', '.join(sorted(HEURISTICS))}"
            ) from None
        return factory(task)

    def _one_search(self, task: GroundTask, budget: Budget, t0: float) -> PlanResult:
        try:
            h = self._heuristic(self.heuristic, task)
        except UnsupportedFeatureError as e:
            t1 = time.perf_counter()
            return PlanResult(
                PlanStatus.UNSUPPORTED,
                times=PlanTimes(search=t1 - t0, total=t1 - t0),
                planner=self.name,
                message=f"heuristic {self.heuristic!r}: {e}",
                compiled=_compiled(),
            )
        sr = self._run(self.search, task, h, budget)
        t1 = time.perf_counter()
        optimal = self.search == "astar" and bool(getattr(h, "admissible", False))
        res = _result_of(sr, optimal, self.name, PlanTimes(search=t1 - t0, total=t1 - t0))
        return _with_search_limit(res, budget)

    def _run(
        self,
        search: str,
        task: GroundTask,
        h: Any,
        budget: Budget,
        *,
        cost_bound: int | None = None,
        prune: bool = True,
    ) -> SearchResult:
        """One search of ``task`` with ``h`` under ``budget`` (pruning as configured)."""
        pruning = None
        canonical = None
        if prune and self.pruning == "orbit":
            if search == "astar":
                from delta.planning._symmetry import orbit_keys

                canonical = orbit_keys(task)
        elif prune and self.pruning != "none":
            from delta.planning.stubborn import make_pruning

            pruning = make_pruning(self.pruning, task)
        if search == "astar":
            return astar(
                task,
                h,
                time_limit=budget.remaining(),
                node_limit=self.node_limit,
                memory_limit_mb=budget.memory_limit_mb,
                pruning=pruning,
                canonical=canonical,
                cost_bound=cost_bound,
            )
        return gbfs(
            task,
            h,
            time_limit=budget.remaining(),
            node_limit=self.node_limit,
            memory_limit_mb=budget.memory_limit_mb,
            pruning=pruning,
        )

    def _anytime(
        self,
        task: GroundTask,
        budget: Budget,
        on_plan: Callable[[AnytimePlan], None] | None,
        t0: float,
    ) -> PlanResult:
        """Greedy search with FF, weighted A*, then A* bounded by the best cost."""
        from delta.planning.limits import LimitReached

        found: list[AnytimePlan] = []
        counts = [0, 0, 0]  # expanded, generated, evaluated over all searches
        runs: list[SearchResult] = []
        best: int | None = None
        proven = False  # the best plan is optimal, or no plan exists

        def improved(sr: SearchResult, search: str, optimal: bool) -> bool:
            nonlocal best
            if not sr.solved or not isinstance(sr.cost, int):
                return False
            if best is not None and sr.cost >= best:
                return False
            best = sr.cost
            plan = sr.to_plan()
            assert plan is not None
            entry = AnytimePlan(plan, sr.cost, time.perf_counter() - t0, search, optimal)
            found.append(entry)
            if on_plan is not None:
                on_plan(entry)
            return True

        def run(search: str, h: Any, bound: int | None, prune: bool) -> SearchResult:
            sr = self._run(search, task, h, budget, cost_bound=bound, prune=prune)
            counts[0] += sr.expanded
            counts[1] += sr.generated
            counts[2] += sr.evaluated
            runs.append(sr)
            return sr

        def stopped(sr: SearchResult) -> bool:
            return sr.status in (SearchStatus.TIMEOUT, SearchStatus.MEMORY_LIMIT)

        unsupported = ""
        try:
            h = self._heuristic(self.heuristic, task)
            admissible = bool(getattr(h, "admissible", False))
            # 1. A first plan, fast: greedy best-first search with FF (dead ends
            # are relaxed-unreachable, so exhausting it proves there is no plan).
            sr = run("gbfs", self._heuristic("ff", task), None, False)
            improved(sr, "gbfs-ff", False)
            if sr.status is SearchStatus.UNSOLVABLE or best == 0:
                proven = True
            elif best is not None:
                # 2. Weighted A* (f = g + 2 h) for a cheaper plan.
                sr = run("astar", _Weighted(h, 2), best, False)
                improved(sr, f"wastar-2-{self.heuristic}", False)
                # 3. A* bounded by the best cost: a cheaper plan is optimal, and
                # none (BOUND, or an exhausted space) proves the best optimal.
                if not stopped(sr):
                    sr = run("astar", h, best, True)
                    if improved(sr, f"astar-{self.heuristic}", admissible) or sr.status in (
                        SearchStatus.BOUND,
                        SearchStatus.UNSOLVABLE,
                    ):
                        proven = admissible
        except UnsupportedFeatureError as e:
            unsupported = f"heuristic {self.heuristic!r}: {e}"
        except (LimitReached, MemoryError):
            if not found:
                raise
            # A limit after a plan: the best plan found so far is the answer.
        t1 = time.perf_counter()
        times = PlanTimes(search=t1 - t0, total=t1 - t0)
        if found and proven and not found[-1].optimal:
            top = found[-1]
            found[-1] = AnytimePlan(top.plan, top.cost, top.time, top.search, True)
        astar_runs = [r for r in runs if r.algorithm == "astar"]
        common: dict[str, Any] = {
            "expanded": counts[0],
            "generated": counts[1],
            "evaluated": counts[2],
            "initial_h": astar_runs[-1].initial_h if astar_runs else None,
            "times": times,
            "planner": self.name,
            "compiled": _compiled(),
            "plans": tuple(found),
        }
        if found:
            top = found[-1]
            if top.optimal:
                msg = f"{len(found)} plan(s), the last proven optimal"
                status = PlanStatus.SOLVED_OPTIMALLY
            else:
                msg = f"{len(found)} plan(s), optimality not proven"
                status = PlanStatus.SOLVED
                if runs and stopped(runs[-1]):
                    msg += f": {_with_search_limit(_result_of(runs[-1], False, '', times), budget).message}"
            return PlanResult(status, plan=top.plan, cost=top.cost, message=msg, **common)
        if unsupported:
            return PlanResult(PlanStatus.UNSUPPORTED, message=unsupported, **common)
        last = runs[-1]
        if proven:
            return PlanResult(PlanStatus.UNSOLVABLE, message=last.message, **common)
        res = _result_of(last, False, self.name, times)
        return _with_search_limit(replace(res, **common), budget)


class _Weighted:
    """``w * h``: an inadmissible heuristic for weighted A* (dead ends stay dead ends)."""

    __slots__ = ("_h", "_w", "reads_necessary_only")
    admissible = False

    def __init__(self, h: Callable[[int], int | float], w: int) -> None:
        self._h = h
        self._w = w
        self.reads_necessary_only = bool(getattr(h, "reads_necessary_only", False))

    def __call__(self, state: int) -> int | float:
        v = self._h(state)
        return v if v == math.inf else self._w * v


def _compiled() -> bool:
    """True if the compiled search module is the one in use."""
    from delta._native import is_compiled
    from delta.planning import search as search_module

    return is_compiled(search_module)


def _limit_result(
    stop: LimitReached, name: str, times: PlanTimes, compiled: bool | None = None
) -> PlanResult:
    status = PlanStatus.TIMEOUT if stop.kind == "time" else PlanStatus.MEMORY_LIMIT
    return PlanResult(
        status,
        times=times,
        planner=name,
        message=stop.describe(),
        limit=stop.kind,
        phase=stop.phase,
        compiled=compiled,
    )


def _with_search_limit(res: PlanResult, budget: Budget) -> PlanResult:
    """Name the limit (and phase) of a search that stopped at one."""
    from delta.planning.limits import LimitReached

    if res.status is PlanStatus.TIMEOUT:
        stop = LimitReached("time", "search", budget.time_limit or 0.0)
        return replace(res, limit="time", phase="search", message=stop.describe())
    if res.status is PlanStatus.MEMORY_LIMIT:
        if res.message.startswith("expansion"):
            return replace(res, limit="expansions", phase="search")
        stop = LimitReached("memory", "search", budget.memory_limit_mb or 0.0)
        return replace(res, limit="memory", phase="search", message=stop.describe())
    return res


def _result_of(sr: SearchResult, optimal: bool, name: str, times: PlanTimes) -> PlanResult:
    if sr.status is SearchStatus.SOLVED:
        status = PlanStatus.SOLVED_OPTIMALLY if optimal else PlanStatus.SOLVED
    else:
        status = _STATUS_OF[sr.status]
    return PlanResult(
        status,
        plan=sr.to_plan(),
        cost=sr.cost,
        expanded=sr.expanded,
        generated=sr.generated,
        evaluated=sr.evaluated,
        expanded_until_last_jump=sr.expanded_until_last_jump,
        initial_h=sr.initial_h,
        times=times,
        planner=name,
        message=sr.message,
        compiled=_compiled(),
    )


def _replace_times(res: PlanResult, times: PlanTimes) -> PlanResult:
    return replace(res, times=times)


# ---------------------------------------------------------------------------
# Registry

PlannerFactory = Callable[..., Planner]
_REGISTRY: dict[str, PlannerFactory] = {}
ENTRY_POINT_GROUP = "delta.planners"


def _fast_downward_factory(**kwargs: Any) -> Planner:
    from delta.planning.fast_downward import FastDownwardPlanner

    return FastDownwardPlanner(**kwargs)


def _builtin() -> dict[str, PlannerFactory]:
    return {"native": NativePlanner, "fast-downward": _fast_downward_factory}


def register_planner(name: str, factory: PlannerFactory, *, replace: bool = False) -> None:
    """Make ``get_planner(name, **kwargs)`` call ``factory(**kwargs)``.

    Raises :class:`~delta.errors.PipelineError` when ``name`` is taken (unless
    ``replace``) or ``factory`` is not callable.
    """
    if not callable(factory):
        raise PipelineError(f"planner factory for {name!r} is not callable")
    if not replace and (name in _REGISTRY or name in _builtin()):
        raise PipelineError(f"a planner called {name!r} is already registered")
    _REGISTRY[name] = factory


def _entry_point_factories() -> dict[str, Any]:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_planners() -> list[str]:
    """Names :func:`get_planner` knows: built-in, registered and entry points."""
    names = set(_builtin()) | set(_REGISTRY) | set(_entry_point_factories())
    return sorted(names)


def get_planner(name: str, **kwargs: Any) -> Planner:
    """Build the planner called ``name`` with ``kwargs``.

    Looks in :func:`register_planner` registrations, the built-ins
    (``"native"``, ``"fast-downward"``) and then the ``delta.planners`` entry
    points (each loads to a factory).  Raises
    :class:`~delta.errors.PipelineError` for unknown names or factories that
    do not return a :class:`Planner`.
    """
    factory: Any = _REGISTRY.get(name) or _builtin().get(name)
    if factory is None:
        eps = _entry_point_factories()
        if name not in eps:
            raise PipelineError(
                f"unknown planner {name!r}; available: {', '.join(available_planners())}"
            )
        try:
            factory = eps[name].load()
        except Exception as e:
            raise PipelineError(f"cannot load planner entry point {name!r}: {e}") from e
    planner = factory(**kwargs)
    if not isinstance(planner, Planner):
        raise PipelineError(f"planner factory {name!r} returned {planner!r}, not a Planner")
    return planner


def plan(
    domain: DomainSource,
    problem: ProblemSource,
    *,
    planner: str | Planner = "native",
    time_limit: float | None = None,
    memory_limit_mb: float | None = None,
    **kwargs: Any,
) -> PlanResult:
    """Solve a task in one call: ``plan(domain, problem, heuristic="lmcut")``.

    ``planner`` is a planner or a name for :func:`get_planner` (``kwargs`` go
    to its factory).  ``domain``/``problem`` may be models or file paths.
    """
    p = get_planner(planner, **kwargs) if isinstance(planner, str) else planner
    if isinstance(p, NativePlanner):
        return p.solve(domain, problem, time_limit=time_limit, memory_limit_mb=memory_limit_mb)
    dom = _load_domain(domain)
    return p.solve(
        dom,
        _load_problem(problem, dom),
        time_limit=time_limit,
        memory_limit_mb=memory_limit_mb,
    )


# ---------------------------------------------------------------------------
# Conformance check


def _check_tasks() -> tuple[Domain, Problem, Problem]:
    """A two-room delivery domain, a solvable problem (optimal cost 3), an unsolvable one."""
    room = ("room",)
    box = ("box",)
    move = Action(
        "move",
        (Parameter("?from", room), Parameter("?to", room)),
        And((Atom("at-robot", ("?from",)), Atom("connected", ("?from", "?to")))),
        EffectAnd((Atom("at-robot", ("?to",)), Not(Atom("at-robot", ("?from",))))),
    )
    pick = Action(
        "pick",
        (Parameter("?b", box), Parameter("?r", room)),
        And((Atom("at-robot", ("?r",)), Atom("at", ("?b", "?r")), Atom("free", ()))),
        EffectAnd((Atom("holding", ("?b",)), Not(Atom("at", ("?b", "?r"))), Not(Atom("free", ())))),
    )
    drop = Action(
        "drop",
        (Parameter("?b", box), Parameter("?r", room)),
        And((Atom("at-robot", ("?r",)), Atom("holding", ("?b",)))),
        EffectAnd((Atom("at", ("?b", "?r")), Atom("free", ()), Not(Atom("holding", ("?b",))))),
    )

    domain = Domain(
        "check-delivery",
        (":strips", ":typing"),
        (TypeDef("room"), TypeDef("box")),
        (),
        (
            PredicateDef("at-robot", (Parameter("?r", room),)),
            PredicateDef("connected", (Parameter("?a", room), Parameter("?b", room))),
            PredicateDef("at", (Parameter("?b", box), Parameter("?r", room))),
            PredicateDef("holding", (Parameter("?b", box),)),
            PredicateDef("free", ()),
        ),
        (),
        (move, pick, drop),
    )
    objects = (ObjectDecl("r1", room), ObjectDecl("r2", room), ObjectDecl("b", box))
    init = (
        Atom("at-robot", ("r1",)),
        Atom("connected", ("r1", "r2")),
        Atom("connected", ("r2", "r1")),
        Atom("at", ("b", "r1")),
        Atom("free", ()),
    )
    solvable = Problem(
        "check-solvable", "check-delivery", (), objects, init, (), Atom("at", ("b", "r2"))
    )
    # No connection from r1: the box can never reach r2.
    unsolvable = Problem(
        "check-unsolvable",
        "check-delivery",
        (),
        objects,
        (Atom("at-robot", ("r1",)), Atom("at", ("b", "r1")), Atom("free", ())),
        (),
        Atom("at", ("b", "r2")),
    )
    return domain, solvable, unsolvable


def check_planner(planner: Planner, *, time_limit: float = 30.0) -> None:
    """Check that ``planner`` honours the :class:`Planner` contract.

    Solves a tiny built-in task (optimal cost 3) and an unsolvable variant
    and checks the result types, the plan, its cost and that
    :meth:`PlanResult.to_dict` is JSON-serialisable.  Raises
    :class:`~delta.errors.PipelineError` listing every violation.
    """
    problems: list[str] = []
    if not isinstance(planner, Planner):
        raise PipelineError(f"{planner!r} does not implement the Planner protocol (name, solve)")
    if not isinstance(planner.name, str) or not planner.name:
        problems.append("planner.name must be a non-empty string")
    domain, solvable, unsolvable = _check_tasks()
    for prob, must_solve in ((solvable, True), (unsolvable, False)):
        try:
            res = planner.solve(domain, prob, time_limit=time_limit)
        except Exception as e:
            problems.append(f"{prob.name}: solve raised {type(e).__name__}: {e}")
            continue
        if not isinstance(res, PlanResult):
            problems.append(f"{prob.name}: solve returned {type(res).__name__}, not PlanResult")
            continue
        if not isinstance(res.status, PlanStatus):
            problems.append(f"{prob.name}: status {res.status!r} is not a PlanStatus")
        if res.solved != (res.plan is not None):
            problems.append(f"{prob.name}: a plan must be given exactly when solved")
        if not isinstance(res.times, PlanTimes) or res.times.total < 0:
            problems.append(f"{prob.name}: times must be a PlanTimes with total >= 0")
        try:
            json.dumps(res.to_dict())
        except (TypeError, ValueError) as e:
            problems.append(f"{prob.name}: to_dict() is not JSON-serialisable: {e}")
        if must_solve:
            if not res.solved or res.plan is None:
                problems.append(f"{prob.name}: expected a plan, got {res.status.value}")
            else:
                if not isinstance(res.plan, Plan):
                    problems.append(f"{prob.name}: plan is not a delta.planning.plan.Plan")
                elif len(res.plan) < 3:
                    problems.append(f"{prob.name}: plan {res.plan.to_strings()} is too short")
                elif res.status is PlanStatus.SOLVED_OPTIMALLY and res.cost != 3:
                    problems.append(f"{prob.name}: optimal cost is 3, got {res.cost}")
                if res.cost is None:
                    problems.append(f"{prob.name}: cost missing for a solved task")
        elif res.solved:
            problems.append(f"{prob.name}: found a plan for an unsolvable task")
    if problems:
        raise PipelineError(f"{planner.name}: " + "; ".join(problems))
