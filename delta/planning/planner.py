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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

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

__all__ = [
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
    reported ``SOLVED_OPTIMALLY``.  ``node_limit`` caps the expansions;
    ``pruning`` names an optimality-preserving pruning of
    :func:`delta.planning.stubborn.make_pruning` (``"none"``, ``"sss"``, ...)
    or ``"orbit"``: A* merges states that are symmetric under interchangeable
    objects (orbit search; GBFS ignores it).
    """

    def __init__(
        self,
        search: str = "astar",
        heuristic: str = "lmcut",
        *,
        node_limit: int | None = None,
        pruning: str = "none",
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

    @property
    def name(self) -> str:
        """``native-<search>-<heuristic>`` (``-<pruning>`` appended when pruning)."""
        base = f"native-{self.search}-{self.heuristic}"
        return base if self.pruning == "none" else f"{base}-{self.pruning}"

    def __repr__(self) -> str:
        return f"NativePlanner(search={self.search!r}, heuristic={self.heuristic!r})"

    def solve(
        self,
        domain: DomainSource,
        problem: ProblemSource,
        *,
        time_limit: float | None = None,
        memory_limit_mb: float | None = None,
    ) -> PlanResult:
        """Parse (when given paths), ground and search; see :class:`PlanResult`.

        ``time_limit`` (seconds) covers grounding and search; parse errors
        raise :class:`~delta.errors.InputError`.
        """
        t0 = time.perf_counter()
        dom = _load_domain(domain)
        prob = _load_problem(problem, dom)
        t1 = time.perf_counter()
        from delta.planning.grounding import ground

        try:
            task = ground(dom, prob)
        except UnsupportedFeatureError as e:
            t2 = time.perf_counter()
            return PlanResult(
                PlanStatus.UNSUPPORTED,
                times=PlanTimes(t1 - t0, t2 - t1, 0.0, t2 - t0),
                planner=self.name,
                message=str(e),
            )
        t2 = time.perf_counter()
        remaining = None if time_limit is None else max(time_limit - (t2 - t0), 0.0)
        res = self.solve_task(task, time_limit=remaining, memory_limit_mb=memory_limit_mb)
        t3 = time.perf_counter()
        times = PlanTimes(t1 - t0, t2 - t1, res.times.search, t3 - t0)
        return _replace_times(res, times)

    def solve_task(
        self,
        task: GroundTask,
        *,
        time_limit: float | None = None,
        memory_limit_mb: float | None = None,
    ) -> PlanResult:
        """Search an already grounded task (building the heuristic counts as search time)."""
        from delta.planning.heuristics import HEURISTICS

        t0 = time.perf_counter()
        try:
            factory = HEURISTICS[self.heuristic]
        except KeyError:
            raise PipelineError(
                f"unknown heuristic {self.heuristic!r}; expected one of {', '.join(sorted(HEURISTICS))}"
            ) from None
        try:
            h = factory(task)
        except UnsupportedFeatureError as e:
            t1 = time.perf_counter()
            return PlanResult(
                PlanStatus.UNSUPPORTED,
                times=PlanTimes(search=t1 - t0, total=t1 - t0),
                planner=self.name,
                message=f"heuristic {self.heuristic!r}: {e}",
            )
        pruning = None
        canonical = None
        if self.pruning == "orbit":
            if self.search == "astar":
                from delta.planning._symmetry import orbit_keys

                canonical = orbit_keys(task)
        elif self.pruning != "none":
            from delta.planning.stubborn import make_pruning

            pruning = make_pruning(self.pruning, task)
        remaining = None if time_limit is None else max(time_limit - (time.perf_counter() - t0), 0)
        if self.search == "astar":
            sr = astar(
                task,
                h,
                time_limit=remaining,
                node_limit=self.node_limit,
                memory_limit_mb=memory_limit_mb,
                pruning=pruning,
                canonical=canonical,
            )
        else:
            sr = gbfs(
                task,
                h,
                time_limit=remaining,
                node_limit=self.node_limit,
                memory_limit_mb=memory_limit_mb,
                pruning=pruning,
            )
        t1 = time.perf_counter()
        optimal = self.search == "astar" and bool(getattr(h, "admissible", False))
        return _result_of(sr, optimal, self.name, PlanTimes(search=t1 - t0, total=t1 - t0))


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
    )


def _replace_times(res: PlanResult, times: PlanTimes) -> PlanResult:
    from dataclasses import replace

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
