"""The planning core on every input: several type parents, exact costs, limits in every
phase, plan files, the ``compiled`` flag, anytime search.

Every limit here is an expansion or memory limit, except in the tests of
``--timeout`` itself, which use a task whose grounding cannot finish and
check the stop against generous upper bounds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_cli_plan import DOMAIN, _problem

from delta._native import is_compiled
from delta.cli import main
from delta.errors import CostRangeError, PDDLSemanticError
from delta.pddl.parser import parse_domain, parse_problem
from delta.planning import search as search_module
from delta.planning.grounding import ground
from delta.planning.limits import EXIT_CODES, Budget, LimitReached, poll, rss_mb
from delta.planning.plan import read_plan
from delta.planning.planner import AnytimePlan, NativePlanner, PlanStatus
from delta.planning.validate import validate

ROOT = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------------------
# Types with several parents (IPC 2006 Storage declares `area` under `object`
# and under `surface`), and `either`.

STORE_DOMAIN = """(define (domain store)
  (:requirements :typing)
  (:types hoist surface place area - object
          depot - place
          storearea transitarea - area
          area crate - surface)
  (:predicates (clear ?s - storearea) (in ?x - (either storearea crate) ?p - place)
               (at ?h - hoist ?a - area) (on ?c - crate ?s - surface)
               (connected ?a1 ?a2 - area) (lifting ?h - hoist ?c - crate)
               (available ?h - hoist))
  (:action lift
    :parameters (?h - hoist ?c - crate ?a1 - storearea ?a2 - area ?p - place)
    :precondition (and (connected ?a1 ?a2) (at ?h ?a2) (available ?h) (on ?c ?a1) (in ?a1 ?p))
    :effect (and (not (on ?c ?a1)) (clear ?a1) (not (available ?h)) (lifting ?h ?c)
                 (not (in ?c ?p))))
  (:action drop
    :parameters (?h - hoist ?c - crate ?a1 - storearea ?a2 - area ?p - place)
    :precondition (and (connected ?a1 ?a2) (at ?h ?a2) (lifting ?h ?c) (clear ?a1) (in ?a1 ?p))
    :effect (and (not (lifting ?h ?c)) (available ?h) (not (clear ?a1)) (on ?c ?a1)
                 (in ?c ?p)))
  (:action move
    :parameters (?h - hoist ?from ?to - storearea)
    :precondition (and (at ?h ?from) (clear ?to) (connected ?from ?to))
    :effect (and (not (at ?h ?from)) (at ?h ?to) (not (clear ?to)) (clear ?from))))
"""

STORE_PROBLEM = """(define (problem store-1) (:domain store)
  (:objects a1 a2 a3 - storearea h - hoist c - crate dep src - depot)
  (:init (connected a1 a2) (connected a2 a1) (connected a2 a3) (connected a3 a2)
         (in a1 src) (in a3 dep) (on c a1) (in c src) (at h a2) (available h) (clear a3))
  (:goal (in c dep)))
"""


def test_a_type_with_two_parents_is_a_subtype_of_both() -> None:
    domain = parse_domain(STORE_DOMAIN)
    assert domain.type_parents()["area"] == ("object", "surface")
    assert domain.supertypes("storearea") == ("storearea", "area", "surface", "object")
    assert domain.supertypes("object") == ("object",)


def test_a_task_with_two_type_parents_solves_optimally() -> None:
    domain = parse_domain(STORE_DOMAIN)
    problem = parse_problem(STORE_PROBLEM, domain)
    # `on ?c - crate ?s - surface` holds storeareas: they are surfaces through `area`.
    task = ground(domain, problem)
    assert any(str(f) == "(on c a3)" for f in task.facts)
    res = NativePlanner().solve(domain, problem)
    assert res.status is PlanStatus.SOLVED_OPTIMALLY
    assert res.cost == 2  # lift at a1 from a2, drop at a3 from a2
    assert res.plan is not None and validate(domain, problem, res.plan).valid


def test_a_cycle_through_a_second_parent_is_reported() -> None:
    text = STORE_DOMAIN.replace("area crate - surface)", "area crate - surface\n surface - area)")
    with pytest.raises(PDDLSemanticError, match="its own ancestor"):
        parse_domain(text)


def test_the_same_parent_twice_is_reported() -> None:
    text = STORE_DOMAIN.replace("depot - place", "depot - place\n depot - place")
    with pytest.raises(PDDLSemanticError, match="declared twice with parent 'place'"):
        parse_domain(text)


# ---------------------------------------------------------------------------
# Exact cost arithmetic

COST_DOMAIN = """(define (domain c)
  (:requirements :strips :action-costs)
  (:predicates (a) (b) (g))
  (:functions (total-cost) - number (k) - number)
  (:action x :parameters () :precondition (a) :effect (and (b) (increase (total-cost) (k))))
  (:action y :parameters () :precondition (b) :effect (and (g) (increase (total-cost) 1))))
"""


def _cost_problem(value: str) -> str:
    return (
        "(define (problem p) (:domain c) (:init (a) (= (total-cost) 0) "
        f"(= (k) {value})) (:goal (g)) (:metric minimize (total-cost)))"
    )


@pytest.mark.parametrize("value", [2**60, 2**63, 10**23, 10**40])
@pytest.mark.parametrize("heuristic", ["blind", "ff"])
def test_huge_costs_give_the_exact_optimum(value: int, heuristic: str) -> None:
    domain = parse_domain(COST_DOMAIN)
    problem = parse_problem(_cost_problem(str(value)), domain)
    search = "gbfs" if heuristic == "ff" else "astar"
    res = NativePlanner(search, heuristic).solve(domain, problem)
    assert res.solved
    assert res.cost == value + 1
    assert res.plan is not None and [str(s) for s in res.plan] == ["(x)", "(y)"]


def test_costs_below_the_native_range_stay_exact_with_lmcut() -> None:
    domain = parse_domain(COST_DOMAIN)
    problem = parse_problem(_cost_problem(str(2**59)), domain)
    res = NativePlanner().solve(domain, problem)
    assert res.status is PlanStatus.SOLVED_OPTIMALLY
    assert res.cost == 2**59 + 1
    assert res.initial_h == 2**59 + 1


@pytest.mark.parametrize("heuristic", ["lmcut", "hmax"])
def test_costs_past_the_native_range_are_refused_naming_action_and_value(heuristic: str) -> None:
    domain = parse_domain(COST_DOMAIN)
    problem = parse_problem(_cost_problem(str(10**23)), domain)
    with pytest.raises(CostRangeError) as err:
        NativePlanner(heuristic=heuristic).solve(domain, problem)
    text = str(err.value)
    assert "(x)" in text and str(10**23) in text and heuristic in text


def test_a_huge_cost_is_exit_2_on_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d, p = tmp_path / "d.pddl", tmp_path / "p.pddl"
    d.write_text(COST_DOMAIN)
    p.write_text(_cost_problem(str(2**60)))
    assert main(["plan", str(d), str(p)]) == 2
    assert str(2**60) in capsys.readouterr().err
    assert main(["plan", str(d), str(p), "--heuristic", "blind"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"; cost = {2**60 + 1} (general cost)"


def test_integral_decimals_stay_exact_and_fractions_are_refused() -> None:
    domain = parse_domain(COST_DOMAIN)
    exact = parse_problem(_cost_problem("100000000000000000000000.000"), domain)
    assert exact.numeric_init[1].value == 10**23
    res = NativePlanner(heuristic="blind").solve(domain, exact)
    assert res.cost == 10**23 + 1
    rounded = parse_problem(_cost_problem("100000000000000000000000.5"), domain)
    res = NativePlanner(heuristic="blind").solve(domain, rounded)
    assert res.status is PlanStatus.UNSUPPORTED
    assert "not an integer" in res.message
    small = parse_problem(_cost_problem("1.5"), domain)
    assert NativePlanner().solve(domain, small).status is PlanStatus.UNSUPPORTED


def test_plan_files_keep_huge_costs_exact() -> None:
    assert read_plan(f"(x)\n; cost = {10**23} (general cost)\n").cost == 10**23
    assert read_plan("(x)\n; cost = 12.0\n").cost == 12
    assert read_plan("(x)\n; cost = 2.5\n").cost == 2.5


# ---------------------------------------------------------------------------
# Limits in every phase

WIDE_DOMAIN = """(define (domain wide)
  (:requirements :strips)
  (:predicates (p ?a) (q ?a ?b ?c ?d ?e ?f))
  (:action a :parameters (?a ?b ?c ?d ?e ?f)
    :precondition (and (p ?a) (p ?b) (p ?c) (p ?d) (p ?e) (p ?f))
    :effect (q ?a ?b ?c ?d ?e ?f)))
"""


def _wide_problem(n: int = 60) -> str:
    """60**6 (4.7e10) relaxed-reachable actions: grounding cannot finish."""
    objs = " ".join(f"o{i}" for i in range(n))
    init = " ".join(f"(p o{i})" for i in range(n))
    return (
        f"(define (problem w) (:domain wide) (:objects {objs}) (:init {init}) "
        "(:goal (q o1 o2 o3 o4 o5 o6)))"
    )


@pytest.fixture
def wide(tmp_path: Path) -> tuple[str, str]:
    d, p = tmp_path / "wide-d.pddl", tmp_path / "wide-p.pddl"
    d.write_text(WIDE_DOMAIN)
    p.write_text(_wide_problem())
    return str(d), str(p)


def _delta(*args: str, timeout: float = 120.0) -> tuple[int, str, str, float]:
    env = {**os.environ, "LITELLM_LOCAL_MODEL_COST_MAP": "True"}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "delta", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )
    return proc.returncode, proc.stdout, proc.stderr, time.perf_counter() - t0


def test_timeout_stops_grounding(wide: tuple[str, str]) -> None:
    code, out, _, wall = _delta("plan", *wide, "--timeout", "2", "--json")
    assert code == EXIT_CODES[("time", "ground")] == 21
    got = json.loads(out)
    assert got["status"] == "timeout"
    assert (got["limit"], got["phase"]) == ("time", "ground")
    assert got["message"] == "time limit of 2 s reached while grounding"
    assert wall < 30  # generous: start-up, the stop and freeing what grounding built


def test_memory_limit_stops_grounding(wide: tuple[str, str]) -> None:
    code, out, _, _ = _delta("plan", *wide, "--memory-limit", "250", "--json")
    assert code == EXIT_CODES[("memory", "ground")] == 20
    got = json.loads(out)
    assert got["status"] == "memory_limit"
    assert (got["limit"], got["phase"]) == ("memory", "ground")
    assert got["message"] == "memory limit of 250 MB reached while grounding"


def test_memory_limit_stops_the_search() -> None:
    domain = parse_domain(STORE_DOMAIN)
    domain = parse_domain(DOMAIN)
    problem = parse_problem(_problem(n_boxes=24), domain)
    limit = rss_mb() + 40
    # Far too many states to finish; the expansion cap only guards against a
    # process whose freed memory is reused for a long time.
    planner = NativePlanner(heuristic="blind", node_limit=5_000_000)
    res = planner.solve(domain, problem, memory_limit_mb=limit)
    assert res.status is PlanStatus.MEMORY_LIMIT
    assert (res.limit, res.phase) == ("memory", "search")
    assert res.message == f"memory limit of {limit:g} MB reached while searching"
    assert res.expanded is not None and res.expanded > 1000


def test_expansion_limit_is_its_own_stop() -> None:
    domain = parse_domain(DOMAIN)
    problem = parse_problem(_problem(n_boxes=6), domain)
    res = NativePlanner(node_limit=10).solve(domain, problem)
    assert res.status is PlanStatus.MEMORY_LIMIT
    assert (res.limit, res.phase) == ("expansions", "search")
    assert res.expanded == 10


def test_memory_limit_while_parsing_is_named() -> None:
    budget = Budget(memory_limit_mb=1)
    with budget.active(), pytest.raises(LimitReached) as err:
        for _ in range(100):
            poll()
    assert (err.value.kind, err.value.phase) == ("memory", "parse")
    assert err.value.describe() == "memory limit of 1 MB reached while parsing"


def test_running_out_of_memory_while_grounding_is_a_memory_stop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import delta.planning.grounding as grounding

    def boom(domain: object, problem: object) -> None:
        raise MemoryError

    monkeypatch.setattr(grounding, "ground", boom)
    domain = parse_domain(STORE_DOMAIN)
    res = NativePlanner().solve(domain, parse_problem(STORE_PROBLEM, domain))
    assert res.status is PlanStatus.MEMORY_LIMIT
    assert (res.limit, res.phase) == ("memory", "ground")


def test_no_active_budget_means_no_check() -> None:
    poll()  # nothing active: returns at once
    with Budget(time_limit=0.0).active(), pytest.raises(LimitReached) as err:
        poll()
    assert err.value.kind == "time"


# ---------------------------------------------------------------------------
# Plan files, JSON


def test_plan_file_is_ipc_format_and_validates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d, p, out = tmp_path / "d.pddl", tmp_path / "p.pddl", tmp_path / "plan.txt"
    d.write_text(STORE_DOMAIN)
    p.write_text(STORE_PROBLEM)
    assert main(["plan", str(d), str(p), "--plan-file", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[-1] == "; cost = 2 (unit cost)"
    assert all(line.startswith("(") and line.endswith(")") for line in lines[:-1])
    assert capsys.readouterr().out == out.read_text()
    assert main(["validate", str(d), str(p), str(out)]) == 0
    validate_bin = ROOT / ".peers" / "bin" / "Validate"
    if validate_bin.is_file():
        proc = subprocess.run(
            [str(validate_bin), str(d), str(p), str(out)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "Plan valid" in proc.stdout


def test_plan_file_says_general_cost(tmp_path: Path) -> None:
    d, p, out = tmp_path / "d.pddl", tmp_path / "p.pddl", tmp_path / "plan.txt"
    d.write_text(COST_DOMAIN)
    p.write_text(_cost_problem("5"))
    assert main(["plan", str(d), str(p), "--plan-file", str(out), "--json"]) == 0
    assert out.read_text() == "(x)\n(y)\n; cost = 6 (general cost)\n"
    assert main(["validate", str(d), str(p), str(out)]) == 0


def test_json_says_whether_the_compiled_search_ran(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d, p = tmp_path / "d.pddl", tmp_path / "p.pddl"
    d.write_text(STORE_DOMAIN)
    p.write_text(STORE_PROBLEM)
    assert main(["plan", str(d), str(p), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["compiled"] is is_compiled(search_module)
    assert set(got["time"]) == {"parse", "ground", "search", "total"}
    assert got["limit"] is None and got["phase"] is None


def test_a_compiled_module_that_does_not_load_falls_back_with_one_warning(
    tmp_path: Path,
) -> None:
    if not is_compiled(search_module):
        pytest.skip("the planner is not compiled here")
    fake = tmp_path / "fake" / "librt"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "vecs.py").write_text("raise ImportError('simulated: librt built for another ABI')\n")
    d, p = tmp_path / "d.pddl", tmp_path / "p.pddl"
    d.write_text(STORE_DOMAIN)
    p.write_text(STORE_PROBLEM)
    env = {
        **os.environ,
        "LITELLM_LOCAL_MODEL_COST_MAP": "True",
        "PYTHONPATH": str(tmp_path / "fake"),
    }
    env.pop("DELTA_PURE_PYTHON", None)
    proc = subprocess.run(
        [sys.executable, "-m", "delta", "plan", str(d), str(p), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert got["status"] == "solved_optimally" and got["cost"] == 2
    assert got["compiled"] is False
    warnings = [line for line in proc.stderr.splitlines() if "RuntimeWarning" in line]
    assert len(warnings) == 1
    assert "does not load" in warnings[0] and "pure-Python planner" in warnings[0]


# ---------------------------------------------------------------------------
# Anytime search

DETOUR_DOMAIN = """(define (domain detour)
  (:requirements :strips :action-costs)
  (:predicates (s) (a) (b) (g))
  (:functions (total-cost) - number)
  (:action direct :parameters () :precondition (s) :effect (and (g) (increase (total-cost) 10)))
  (:action sa :parameters () :precondition (s) :effect (and (a) (increase (total-cost) 1)))
  (:action ab :parameters () :precondition (a) :effect (and (b) (increase (total-cost) 1)))
  (:action bg :parameters () :precondition (b) :effect (and (g) (increase (total-cost) 1))))
"""
DETOUR_PROBLEM = """(define (problem d) (:domain detour) (:init (s) (= (total-cost) 0))
  (:goal (g)) (:metric minimize (total-cost)))"""


def test_anytime_improves_the_first_plan_and_proves_the_last_optimal() -> None:
    domain = parse_domain(DETOUR_DOMAIN)
    problem = parse_problem(DETOUR_PROBLEM, domain)
    seen: list[AnytimePlan] = []
    res = NativePlanner(anytime=True).solve(domain, problem, on_plan=seen.append)
    assert res.status is PlanStatus.SOLVED_OPTIMALLY
    assert res.cost == 3
    assert [(p.search, p.cost) for p in res.plans] == [("gbfs-ff", 10), ("wastar-2-lmcut", 3)]
    assert [p.optimal for p in res.plans] == [False, True]
    assert [p.cost for p in seen] == [10, 3]
    assert seen[1].optimal is False  # proven only after the bounded A*
    assert res.to_dict()["anytime"][-1] == {
        "cost": 3,
        "length": 3,
        "time": res.plans[-1].time,
        "search": "wastar-2-lmcut",
        "optimal": True,
    }
    for p in res.plans:
        assert validate(domain, problem, p.plan).valid


def test_anytime_keeps_the_best_plan_at_a_limit() -> None:
    domain = parse_domain(DOMAIN)
    problem = parse_problem(_problem(n_boxes=5), domain)
    # GBFS finds a plan within the limit; the later searches stop at it.
    res = NativePlanner(anytime=True, node_limit=60).solve(domain, problem)
    assert res.status is PlanStatus.SOLVED
    assert res.plan is not None and res.plans and res.plans[-1].optimal is False
    assert validate(domain, problem, res.plan).valid
    assert "optimality not proven" in res.message
    optimal = NativePlanner().solve(domain, problem)
    assert res.cost is not None and optimal.cost is not None and res.cost >= optimal.cost


def test_anytime_proves_unsolvable() -> None:
    domain = parse_domain(DOMAIN)
    problem = parse_problem(_problem(connected=False), domain)
    res = NativePlanner(anytime=True).solve(domain, problem)
    assert res.status is PlanStatus.UNSOLVABLE
    assert res.plans == ()


def test_anytime_on_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d, p, out = tmp_path / "d.pddl", tmp_path / "p.pddl", tmp_path / "plan.txt"
    d.write_text(DETOUR_DOMAIN)
    p.write_text(DETOUR_PROBLEM)
    assert main(["plan", str(d), str(p), "--anytime", "--plan-file", str(out)]) == 0
    captured = capsys.readouterr()
    assert "; plan gbfs-ff: cost 10" in captured.err
    assert "; plan wastar-2-lmcut: cost 3" in captured.err
    assert captured.out.splitlines()[-1] == "; cost = 3 (general cost)"
    assert out.read_text() == captured.out
    assert main(["validate", str(d), str(p), str(out)]) == 0


def test_the_undecomposed_baseline_falls_back_to_anytime_search() -> None:
    from delta.pipeline import Pipeline
    from delta.planning.planner import PlanResult
    from delta.stages import AutoregressivePlanning, NoDecomposition

    class OutOfTime(NativePlanner):
        """Optimal search that always runs out of time (anytime search is real)."""

        def solve(self, domain, problem, **kwargs):  # type: ignore[no-untyped-def, override]
            if self.anytime:
                return super().solve(domain, problem, **kwargs)
            return PlanResult(PlanStatus.TIMEOUT, planner=self.name, message="time limit")

    domain = parse_domain(DETOUR_DOMAIN)
    problem = parse_problem(DETOUR_PROBLEM, domain)
    stage = AutoregressivePlanning(planner=OutOfTime(), time_limit=30)
    result = Pipeline([NoDecomposition(), stage]).run(domain=domain, problem=problem)
    assert result.plan is not None
    assert result.validation is not None and result.validation.valid
    assert result.validation.cost == 3
    off = AutoregressivePlanning(planner=OutOfTime(), time_limit=30, anytime=False)
    failed = Pipeline([NoDecomposition(), off]).run(domain=domain, problem=problem)
    assert failed.plan is None


def test_the_anytime_planner_honours_the_planner_contract() -> None:
    from delta.planning.planner import check_planner

    for heuristic in ("lmcut", "blind"):
        check_planner(NativePlanner(anytime=True, heuristic=heuristic))
    assert NativePlanner(anytime=True).name == "native-anytime-lmcut"


def test_a_compiled_install_pins_the_librt_it_was_built_with() -> None:
    from importlib.metadata import PackageNotFoundError, requires, version

    if not is_compiled(search_module):
        pytest.skip("the planner is not compiled here")
    try:
        wanted = requires("delta-planning") or []
    except PackageNotFoundError:
        pytest.skip("delta is not installed (running from a source tree)")
    pins = [r for r in wanted if r.replace(" ", "").startswith("librt")]
    assert pins == [f"librt=={version('librt')}"]
