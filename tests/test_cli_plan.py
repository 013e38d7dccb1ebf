"""``delta plan``: output formats and exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delta.cli import main
from delta.planning.fast_downward import find_fast_downward
from delta.planning.plan import read_plan

DOMAIN = """(define (domain delivery)
  (:requirements :strips :typing)
  (:types room box)
  (:predicates (at-robot ?r - room) (connected ?a ?b - room) (at ?b - box ?r - room)
               (holding ?b - box) (free))
  (:action move :parameters (?from ?to - room)
    :precondition (and (at-robot ?from) (connected ?from ?to))
    :effect (and (at-robot ?to) (not (at-robot ?from))))
  (:action pick :parameters (?b - box ?r - room)
    :precondition (and (at-robot ?r) (at ?b ?r) (free))
    :effect (and (holding ?b) (not (at ?b ?r)) (not (free))))
  (:action drop :parameters (?b - box ?r - room)
    :precondition (and (at-robot ?r) (holding ?b))
    :effect (and (at ?b ?r) (free) (not (holding ?b)))))
"""


def _problem(n_boxes: int = 1, connected: bool = True) -> str:
    boxes = " ".join(f"b{i}" for i in range(n_boxes))
    at = " ".join(f"(at b{i} r1)" for i in range(n_boxes))
    goal = " ".join(f"(at b{i} r2)" for i in range(n_boxes))
    conn = "(connected r1 r2) (connected r2 r1)" if connected else ""
    return f"""(define (problem p) (:domain delivery)
  (:objects r1 r2 - room {boxes} - box)
  (:init (at-robot r1) (free) {conn} {at})
  (:goal (and {goal})))
"""


@pytest.fixture
def files(tmp_path: Path) -> tuple[str, str]:
    d = tmp_path / "domain.pddl"
    p = tmp_path / "problem.pddl"
    d.write_text(DOMAIN)
    p.write_text(_problem())
    return str(d), str(p)


def test_plan_prints_ipc_plan(files: tuple[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", *files]) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert lines == ["(pick b0 r1)", "(move r1 r2)", "(drop b0 r2)", "; cost = 3 (unit cost)"]
    assert read_plan(out).cost == 3


@pytest.mark.parametrize(
    ("search", "heuristic"), [("astar", "hmax"), ("astar", "blind"), ("gbfs", "ff")]
)
def test_plan_json(
    files: tuple[str, str], capsys: pytest.CaptureFixture[str], search: str, heuristic: str
) -> None:
    code = main(["plan", *files, "--search", search, "--heuristic", heuristic, "--json"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert {
        "status",
        "cost",
        "length",
        "plan",
        "expanded",
        "generated",
        "initial_h",
        "time",
    } <= set(d)
    assert d["cost"] == 3 and d["length"] == 3 and len(d["plan"]) == 3
    assert d["status"] == ("solved" if search == "gbfs" else "solved_optimally")
    assert set(d["time"]) == {"parse", "ground", "search", "total"}
    assert d["time"]["total"] >= d["time"]["parse"] > 0
    assert d["expanded"] >= 1 and d["generated"] >= d["expanded"] - 1


def test_plan_unsolvable_exit_10(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "d.pddl"
    p = tmp_path / "p.pddl"
    d.write_text(DOMAIN)
    p.write_text(_problem(connected=False))
    assert main(["plan", str(d), str(p)]) == 10
    captured = capsys.readouterr()
    assert "unsolvable" in captured.err
    assert main(["plan", str(d), str(p), "--json"]) == 10
    assert json.loads(capsys.readouterr().out)["status"] == "unsolvable"


def _files(tmp_path: Path, problem: str) -> tuple[str, str]:
    d = tmp_path / "d.pddl"
    p = tmp_path / "p.pddl"
    d.write_text(DOMAIN)
    p.write_text(problem)
    return str(d), str(p)


def test_plan_unsolvable_names_the_cause(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d, p = _files(tmp_path, _problem(connected=False))
    cause = (
        "goal (at b0 r2) is unreachable: (connected ?from r2) is needed by move but is "
        "neither true at the start nor added by any action [(at b0 r2) <- drop <- "
        "(at-robot r2) <- move <- (connected ?from r2)]"
    )
    assert main(["plan", d, p, "--json"]) == 10
    out = json.loads(capsys.readouterr().out)
    assert out["unsolvable_because"] == [cause]
    (record,) = out["unsolvable_causes"]
    assert record["kind"] == "unreachable" and record["message"] == cause
    assert record["missing"] == ["(connected ?from r2)"] and record["actions"] == ["move"]
    assert record["preconditions"] == ["move: (connected ?from ?to)"]
    assert main(["plan", d, p]) == 10
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [
        f"; no plan: unsolvable (the heuristic proves the initial state a dead end): {cause}"
    ]


def test_plan_unsolvable_lists_every_cause(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    problem = _problem(connected=False).replace("(:goal (and", "(:goal (and (connected r2 r2)")
    assert main(["plan", *_files(tmp_path, problem)]) == 10
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 3 and lines[0].endswith("(and 1 more cause)")
    # In the order of the goal.
    assert lines[1] == (
        "; because goal (connected r2 r2) is neither true at the start nor added by any action"
    )
    assert lines[2].startswith("; because goal (at b0 r2) is unreachable: (connected ?from r2)")


def test_plan_solved_has_no_cause(
    files: tuple[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", *files, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unsolvable_because"] == [] and out["unsolvable_causes"] == []


def test_plan_timeout_exit_23(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "d.pddl"
    p = tmp_path / "p.pddl"
    d.write_text(DOMAIN)
    p.write_text(_problem(n_boxes=14))
    code = main(["plan", str(d), str(p), "--heuristic", "blind", "--timeout", "0.3", "--json"])
    assert code == 23  # Fast Downward's "search out of time"
    got = json.loads(capsys.readouterr().out)
    assert got["status"] == "timeout"
    assert (got["limit"], got["phase"]) == ("time", "search")
    assert got["message"] == "time limit of 0.3 s reached while searching"


def test_plan_bad_input_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "d.pddl"
    p = tmp_path / "p.pddl"
    d.write_text(DOMAIN.replace("(:action move", "(:action move (", 1))
    p.write_text(_problem())
    assert main(["plan", str(d), str(p)]) == 2
    err = capsys.readouterr().err
    assert f"{d}:" in err
    missing = tmp_path / "missing.pddl"
    assert main(["plan", str(missing), str(p)]) == 2


def test_plan_with_fast_downward(
    files: tuple[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    if find_fast_downward() is None:
        pytest.skip("Fast Downward not installed")
    assert main(["plan", *files, "--planner", "fast-downward", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cost"] == 3 and d["status"] == "solved_optimally"
