"""The offline pipeline on buildings made of copies of a house: time per stage and peak memory.

A building of N rooms is ``N / 10`` copies of the built-in ``cloverdale``
house (10 rooms and 43 items a copy), made by
:func:`delta.datasets.building.make_building` (``delta datasets building``):
copy 0 is the house, copy k's rooms and items are suffixed ``_c<k>`` and its
first room is joined to copy k-1's.  The pc task's plan is one copy's; the
cleaning task's goal grows with the building (every copy's rubbish goes to
the one rubbish bin).

Each (task, size) runs in a fresh process (``--child``), so that its peak
memory (``ru_maxrss``) is its own: the child does what ``delta run --scene
FILE --task T`` does (read the scene file, load the task, the offline
pipeline) and reports the stage times, the run's total (``run``: from
reading the file to the validated plan); the parent adds the process's
wall time (``process``: with the interpreter's start and the imports).  The table puts
each size beside the 100-room figures of the same run (``x100``: its run
time over the 100-room run's); ``cpu`` is the child's processor time, which
a loaded machine inflates less than the wall times.

Usage (from the repository root)::

    .venv/bin/python benchmarks/building.py [--rooms 10 100 300 1000] [--tasks pc cleaning]
        [--timeout 900] [--json out.json] [--markdown page.md]
    .venv/bin/python benchmarks/building.py --table out.json   # table only
    .venv/bin/python benchmarks/building.py --markdown docs/building-benchmarks.md
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = "cloverdale"
STAGES = (
    ("scene_graph_pruning", "pruning"),
    ("problem_generation", "problem"),
    ("goal_decomposition", "decomp."),
    ("autoregressive_planning", "planning"),
)


def child(scene_file: str, task: str) -> dict[str, Any]:
    """One offline run (in this process); the figures as a dictionary."""
    import resource

    t0 = time.perf_counter()
    from delta import datasets
    from delta.pipeline import Pipeline
    from delta.scene import load_scene

    scene = load_scene(Path(scene_file))
    inst = datasets.load(scene=scene, task=task)
    loaded = time.perf_counter() - t0
    result = Pipeline.offline().run(task=inst)
    run = time.perf_counter() - t0
    out: dict[str, Any] = {
        "task": task,
        "rooms": len(scene.rooms),
        "items": len(scene.item_names()),
        "ok": result.ok,
        "valid": result.valid,
        "error": result.error,
        "load": loaded,
        "run": run,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "cpu": _cpu(),
        "length": len(result.plan) if result.plan is not None else None,
        "stages": {s.name: s.seconds for s in result.trace.stages},
    }
    pruned = result.artifacts.get("pruned_scene")
    if pruned is not None:
        out["kept_items"] = len(pruned.item_names())
        out["kept_rooms"] = len(pruned.rooms)
    planning = result.artifacts.get("expanded")
    out["expanded"] = planning
    rec = result.trace.stage("goal_decomposition")
    if rec is not None:
        for e in rec.events:
            m = re.search(r"(\d+) trial sub-plans, (\d+) expanded", e)
            if m:
                out["trials"], out["trial_expanded"] = int(m.group(1)), int(m.group(2))
    return out


def _cpu() -> float:
    import resource

    use = resource.getrusage(resource.RUSAGE_SELF)
    return use.ru_utime + use.ru_stime


def run_one(scene_file: Path, task: str, timeout: float) -> dict[str, Any]:
    """One (task, building) in a fresh process; a time-out or a crash is reported, not raised."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(scene_file), task]
    env = dict(os.environ, LITELLM_LOCAL_MODEL_COST_MAP="True", PYTHONWARNINGS="ignore")
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT
        )
    except subprocess.TimeoutExpired:
        return {"task": task, "error": f"timed out after {timeout:g} s"}
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return {"task": task, "error": f"exit {proc.returncode}: " + " | ".join(tail)}
    row = dict(json.loads(proc.stdout.strip().splitlines()[-1]))
    row["process"] = time.perf_counter() - t0
    return row


def measure(rooms: list[int], tasks: list[str], timeout: float) -> list[dict[str, Any]]:
    """Every (task, size): buildings written to a temporary folder, each run in a child."""
    from delta import datasets
    from delta.datasets.building import make_building
    from delta.scene import save_scene

    template = datasets.load_scene(TEMPLATE)
    per_copy = len(template.rooms)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="delta-building-") as tmp:
        for n in rooms:
            copies = max(1, n // per_copy)
            path = Path(tmp) / f"building_{copies}.json"
            save_scene(make_building(template, copies), path, fmt="authors")
            for task in tasks:
                row = run_one(path, task, timeout)
                row.setdefault("rooms", copies * per_copy)
                row["copies"] = copies
                rows.append(row)
                print(_line(row), file=sys.stderr, flush=True)
    return rows


def _line(row: dict[str, Any]) -> str:
    if row.get("error") and row.get("run") is None:
        return f"{row['task']} {row['rooms']} rooms: {row['error']}"
    return (
        f"{row['task']} {row['rooms']} rooms: run {row['run']:.1f} s, "
        f"peak {row['peak_mb']:.0f} MB, plan {row.get('length')}"
    )


def _s(x: Any) -> str:
    return "-" if x is None else f"{x:.2f}"


def table(rows: list[dict[str, Any]]) -> str:
    """The Markdown table, each size beside the 100-room figures of its task."""
    head = [
        "task",
        "rooms",
        "items",
        "kept items / rooms",
        "load s",
        *[label + " s" for _, label in STAGES],
        "run s",
        "cpu s",
        "process s",
        "x100",
        "peak MB",
        "plan",
        "expanded (trials)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    ref = {r["task"]: r.get("run") for r in rows if r.get("rooms") == 100}
    for r in rows:
        if r.get("run") is None:
            cells = [r["task"], str(r["rooms"]), "-", "-", *["-"] * (len(head) - 5), r["error"]]
            lines.append("| " + " | ".join(cells) + " |")
            continue
        base = ref.get(r["task"])
        ratio = f"{r['run'] / base:.1f}" if base else "-"
        stages = [_s(r["stages"].get(name)) for name, _ in STAGES]
        expanded = f"{r.get('expanded')} ({r.get('trial_expanded', 0)})"
        plan = str(r["length"]) + ("" if r.get("valid") else " (invalid)")
        cells = [
            r["task"],
            str(r["rooms"]),
            str(r["items"]),
            f"{r.get('kept_items')} / {r.get('kept_rooms')}",
            _s(r["load"]),
            *stages,
            _s(r["run"]),
            _s(r.get("cpu")),
            _s(r["process"]),
            ratio,
            f"{r['peak_mb']:.0f}",
            plan,
            expanded,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: The targets: (task, rooms) -> (most seconds for the whole run, most peak MB).
TARGETS: dict[tuple[str, int], tuple[float, float | None]] = {
    ("pc", 1000): (10.0, 1024.0),
    ("cleaning", 100): (30.0, None),
    ("cleaning", 1000): (120.0, 2048.0),
}
#: time(1,000 rooms) / time(100 rooms) at most this, for the pc task.
PC_RATIO = 15.0


def verdicts(rows: list[dict[str, Any]]) -> list[str]:
    """One line per target: the figure measured and whether it is met."""
    by = {(r["task"], r.get("rooms")): r for r in rows}
    out: list[str] = []
    for (task, rooms), (secs, mb) in TARGETS.items():
        r = by.get((task, rooms))
        want = f"<= {secs:g} s" + (f" and <= {mb:g} MB" if mb is not None else "")
        if r is None:
            out.append(f"- {task}, {rooms} rooms, {want}: not measured in this run")
        elif r.get("run") is None:
            out.append(f"- {task}, {rooms} rooms, {want}: not met ({r.get('error')})")
        else:
            ok = r["run"] <= secs and (mb is None or r["peak_mb"] <= mb) and bool(r.get("valid"))
            out.append(
                f"- {task}, {rooms} rooms, {want}: {'met' if ok else 'not met'} "
                f"({r['run']:.2f} s, {r['peak_mb']:.0f} MB, plan {r.get('length')})"
            )
    small, big = by.get(("pc", 100)), by.get(("pc", 1000))
    if small and big and small.get("run") and big.get("run"):
        ratio = big["run"] / small["run"]
        met = "met" if ratio <= PC_RATIO else "not met"
        out.append(
            f"- pc, time(1,000 rooms) / time(100 rooms) <= {PC_RATIO:g}: {met} ({ratio:.1f})"
        )
    return out


def page(rows: list[dict[str, Any]], command: str) -> str:
    """The Markdown page of a run: how it was made, the table and the targets."""
    import platform

    return "\n".join(
        [
            "# Building-scale benchmark",
            "",
            "This page is written by `benchmarks/building.py` (do not edit it by hand):",
            "",
            "```console",
            f"$ {command}",
            "```",
            "",
            f"Python {platform.python_version()} on {platform.platform()}, "
            f"{os.cpu_count()} cores. Each (task, size) runs offline in a fresh process "
            "(see the script's docstring); times are seconds of wall-clock time, "
            "`x100` is the run time over the 100-room run's, `expanded (trials)` the "
            "planner's expanded nodes and those of the decomposition's trial sub-plans. "
            "How the buildings are made: [scene.md](scene.md#buildings).",
            "",
            table(rows),
            "",
            "Targets:",
            "",
            *verdicts(rows),
            "",
        ]
    )


def main(argv: list[str]) -> int:
    """Measure (or print a saved table)."""
    if argv[:1] == ["--child"]:
        print(json.dumps(child(argv[1], argv[2])))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--rooms", type=int, nargs="+", default=[10, 100, 300, 1000])
    ap.add_argument("--tasks", nargs="+", default=["pc", "cleaning"])
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per run (default 900)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--table", type=Path, default=None, help="print the table of a saved run")
    ap.add_argument(
        "--markdown", type=Path, default=None, help="also write the page of the run here"
    )
    args = ap.parse_args(argv)
    if args.table is not None:
        rows = json.loads(args.table.read_text(encoding="utf-8"))
    else:
        if any(n < 1 for n in args.rooms) or args.timeout <= 0:
            ap.error("--rooms and --timeout must be positive")
        rows = measure(args.rooms, args.tasks, args.timeout)
        if args.json is not None:
            args.json.write_text(json.dumps(rows, indent=1), encoding="utf-8")
    print(table(rows))
    print("\n".join(verdicts(rows)))
    if args.markdown is not None:
        command = "python benchmarks/building.py " + " ".join(argv)
        args.markdown.write_text(page(rows, command), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
