"""The compiled planner modules (mypyc) and their pure-Python fallback (delta._native)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import delta._native as native

# Runs in a fresh interpreter: plans and heuristic values of small built-in
# tasks, printed as JSON, so that two module sets can be compared exactly.
_PROBE = textwrap.dedent(
    """
    import json, sys
    import delta._native as native
    import delta.datasets as ds
    from delta.planning.grounding import ground
    from delta.planning.heuristics import HEURISTICS
    from delta.planning.search import astar, gbfs
    from delta.planning.heuristics.lmcut import LMCutHeuristic
    from delta.planning.heuristics.ff import FFHeuristic
    out = {"status": native.status(), "runs": []}
    for scene, task in [("cloverdale", "cleaning"), ("ashgrove", "laundry"),
                        ("brackenfield", "office"), ("dunmore", "pc")]:
        try:
            ti = ds.load(scene=scene, task=task)
        except Exception as exc:  # a scene without this task
            continue
        for sub in ti.subgoals.subgoals[:2]:
            gt = ground(ti.domain, ti.problem(goal=sub.pddl))
            res = astar(gt, LMCutHeuristic(gt))
            g = gbfs(gt, FFHeuristic(gt))
            states = [gt.initial]
            for op in res.operators or ():
                states.append(gt.successor(states[-1], op))
            hs = {name: [cls(gt)(s) for s in states] for name, cls in HEURISTICS.items()}
            out["runs"].append({
                "task": f"{scene}/{task}/{sub.pddl}",
                "cost": res.cost, "expanded": res.expanded, "generated": res.generated,
                "plan": [op.name for op in res.operators or ()],
                "gbfs": [op.name for op in g.operators or ()],
                "h": {k: [str(v) for v in vs] for k, vs in hs.items()},
            })
    json.dump(out, sys.stdout)
    """
)


def _probe(pure: bool) -> dict[str, object]:
    env = dict(os.environ)
    env.pop(native.ENV_VAR, None)
    if pure:
        env[native.ENV_VAR] = "1"
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, env=env, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(proc.stdout)
    assert isinstance(data, dict)
    return data


def test_status_names_every_compiled_module() -> None:
    st = native.status()
    assert tuple(st) == native.COMPILED_MODULES
    for how in st.values():
        assert how == "compiled" or how.startswith("source (")


def test_pure_python_switch_loads_the_sources() -> None:
    data = _probe(pure=True)
    status = data["status"]
    assert isinstance(status, dict)
    for name in native.COMPILED_MODULES:
        assert status[name].startswith("source ("), (name, status[name])


def test_compiled_and_pure_python_modules_agree_exactly() -> None:
    compiled = _probe(pure=False)
    status = compiled["status"]
    assert isinstance(status, dict)
    if any(v != "compiled" for v in status.values()):
        pytest.skip(f"planner modules are not compiled here: {status}")
    pure = _probe(pure=True)
    assert compiled["runs"], "no probe task ran"
    assert compiled["runs"] == pure["runs"]


def _fake_tree(tmp_path: Path, newer_source: bool) -> Path:
    import importlib.machinery

    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    for name in native.COMPILED_MODULES:
        base = tmp_path.joinpath(*name.split("."))
        base.parent.mkdir(parents=True, exist_ok=True)
        src = base.with_suffix(".py")
        so = base.with_name(base.name + suffix)
        src.write_text("VALUE = 'source'\n")
        so.write_bytes(b"")
        os.utime(so, (1_000_000, 1_000_000))
        when = 1_000_000 + (100 if newer_source else 0)
        os.utime(src, (when, when))
    return tmp_path


def test_a_source_edited_after_the_build_is_detected(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(native, "_ROOT", _fake_tree(tmp_path, newer_source=True))
    assert native._stale() == list(native.COMPILED_MODULES)
    # an incremental rebuild rewrites only the group's shared library
    group = tmp_path / f"{native._GROUP}__mypyc.so"
    group.write_bytes(b"")
    os.utime(group, (1_000_500, 1_000_500))
    assert native._stale() == []
    monkeypatch.setattr(native, "_ROOT", _fake_tree(tmp_path / "b", newer_source=False))
    assert native._stale() == []


def test_source_finder_serves_only_the_listed_modules(tmp_path: Path) -> None:
    finder = native._SourceFinder(["delta.planning.search"])
    spec = finder.find_spec("delta.planning.search", None)
    assert spec is not None and spec.origin is not None
    assert spec.origin.endswith(os.path.join("delta", "planning", "search.py"))
    assert finder.find_spec("delta.planning.grounding", None) is None


_VECS_PROBE = textwrap.dedent(
    """
    import json, sys
    import delta
    from delta.planning.heuristics import _relaxed, lmcut
    import delta._vecs as shim
    before = sys.modules.get("librt.vecs")
    import librt.vecs as real
    print(json.dumps({
        "lmcut_uses_shim": lmcut.vec is shim.vec,
        "relaxed_uses_shim": _relaxed.vec is shim.vec,
        "left_in_sys_modules": before is not None and before is shim,
        "real_is_librt": real is not shim,
    }))
    """
)


def test_source_modules_get_list_vectors_and_nothing_else_does() -> None:
    env = dict(os.environ)
    env[native.ENV_VAR] = "1"
    proc = subprocess.run(
        [sys.executable, "-c", _VECS_PROBE], capture_output=True, text=True, env=env, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(proc.stdout)
    assert data == {
        "lmcut_uses_shim": True,
        "relaxed_uses_shim": True,
        "left_in_sys_modules": False,
        "real_is_librt": True,
    }


def test_list_vectors_behave_like_the_calls_the_planner_makes() -> None:
    from delta import _vecs

    v = _vecs.vec[int]([1, 2, 3])
    w = v[:]
    w[0] = 9
    assert v == [1, 2, 3] and w == [9, 2, 3]
    assert _vecs.append(_vecs.vec[int](), 4) == [4]
    assert list(_vecs.vec[int](range(3))) == [0, 1, 2] and len(v) == 3
