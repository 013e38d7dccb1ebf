"""`delta eval --executor ray`: a local Ray cluster started (and stopped) by delta, or joined
at an address; the records equal the local executor's; SIGKILL and resume; no Ray process left.

Skipped where Ray is not installed (`pip install "delta-planning[ray]"`), except with
DELTA_REQUIRE_RAY=1 (CI), where a missing Ray fails.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from eval_processes import kill_and_check_no_orphans, run, session, start, wait_for

from delta.evaluation import ResultsStore, comparable, run_experiment

try:
    import ray  # noqa: F401

    HAVE_RAY = True
except ImportError:
    HAVE_RAY = False

if not HAVE_RAY:
    if os.environ.get("DELTA_REQUIRE_RAY") == "1":
        pytest.fail("DELTA_REQUIRE_RAY=1 but Ray is not installed", pytrace=False)
    pytest.skip('Ray is not installed (pip install "delta-planning[ray]")', allow_module_level=True)

STUDY = ["--methods", "delta,llm+p", "--domains", "dining", "--scenes", "cloverdale",
         "--trials", "2", "--budget-expansions", "400", "--error-rate", "0.2", "--seed", "4"]  # fmt: skip
KW: dict[str, Any] = dict(
    methods=["delta", "llm+p"], domains=["dining"], scenes=["cloverdale"], trials=2,
    budget_expansions=400, error_rate=0.2, seed=4,
)  # fmt: skip


def by_key(folder: Path) -> dict[tuple[str, int], dict[str, Any]]:
    return {(r["method"], r["trial"]): comparable(r) for r in ResultsStore.load(folder)}


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    """A Ray cluster started as delta starts one, to join at its address."""
    from delta.evaluation.executors import LocalRayCluster

    running = LocalRayCluster(num_cpus=2)
    running.start()
    try:
        yield running
    finally:
        pid = running.proc.pid if running.proc is not None else None
        running.stop()
        from delta.evaluation._reaper import descendants

        assert pid is not None and not descendants(pid)


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local") / "study"
    run_experiment(out=out, workers=2, **KW)
    return out


def test_ray_run_equals_the_local_run_and_leaves_no_ray_process(
    local: Path, tmp_path: Path
) -> None:
    out = tmp_path / "ray"
    log = tmp_path / "ray.log"
    proc = start(["eval", *STUDY, "--executor", "ray", "--workers", "2", "--out", str(out)],
                 log=log)  # fmt: skip
    assert proc.wait(timeout=600) == 0, log.read_text()[-3000:]
    assert not session(proc.pid), "Ray processes outlived the run"
    records = ResultsStore.load(out)
    assert len(records) == 4 and {r["executor"] for r in records} == {"ray"}
    assert json.loads((out / "experiment.json").read_text())["executor"] == "ray"
    assert {r["executor"] for r in ResultsStore.load(local)} == {"local"}
    assert by_key(out) == by_key(local)
    report = json.loads((out / "report.json").read_text())
    assert report["provenance"]["executor"] == {'"ray"': 4}


def test_ray_run_killed_then_resumed_on_ray(local: Path, cluster: Any, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    log = tmp_path / "first.log"
    proc = start(["eval", *STUDY, "--executor", "ray", "--workers", "2", "--out", str(out)],
                 log=log, DELTA_EVAL_HOLD="record:1")  # fmt: skip
    try:
        wait_for(out / ".hold", proc, log, timeout=600)
        # records stream in as trials finish: one is in while the others are still out
        assert len(ResultsStore.load(out)) == 1
        alive = kill_and_check_no_orphans(proc, timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(alive) >= 4  # the guardian and the cluster's processes: all gone now
    # resumed on Ray again (joining a running cluster this time: the address is no setting)
    done = run(["eval", "--resume", str(out), "--ray-address", cluster.address])
    assert done.returncode == 0, done.stderr
    assert "3 trials run, 1 already done" in done.stdout
    assert by_key(out) == by_key(local)
    assert {r["executor"] for r in ResultsStore.load(out)} == {"ray"}


def test_joining_a_running_cluster_leaves_it_running(
    local: Path, cluster: Any, tmp_path: Path
) -> None:
    done = run(["eval", *STUDY, "--executor", "ray", "--ray-address", cluster.address,
                "--out", str(tmp_path / "joined"), "--no-report"])  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert cluster.proc is not None and cluster.proc.poll() is None  # still up
    assert by_key(tmp_path / "joined") == by_key(local)
    sessions = json.loads((tmp_path / "joined" / "experiment.json").read_text())["sessions"]
    assert sessions[0]["ray_address"] == cluster.address
