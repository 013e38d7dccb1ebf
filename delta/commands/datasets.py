"""Browse the built-in dataset: houses, domains and tasks.

``delta datasets list`` shows every scene (rooms, items, floors), domain
(actions) and task (the scenes it applies to); ``--json`` prints one JSON
object instead.  ``delta datasets show SCENE TASK`` prints one task
instance: the goal, the reference sub-goals and the relevant items;
``--problem`` prints the compiled PDDL problem (pruned to the relevant
items unless ``--full``), ``--domain`` the PDDL domain, ``--knowledge`` the
natural-language domain knowledge.  ``--data DIR`` reads a folder laid out as
the DELTA authors' release instead: ``list`` shows its scenes, tasks and the
pairs with a ground truth (and whether each has the authors' problem),
``show SCENE TASK`` one pair.  ``delta datasets building --template SCENE
--copies N --out FILE`` writes a building made of N copies of a scene.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from delta import datasets
from delta.pddl import to_pddl
from delta.scene import SceneGraph

__all__ = ["configure", "overview", "run"]


_DATA_HELP = (
    "a folder laid out as the DELTA authors' release (domains/, problems/, scenes/, tasks/) "
    "instead of the built-in dataset"
)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``delta datasets``."""
    parser.add_argument("--data", default=None, metavar="DIR", help=_DATA_HELP)
    sub = parser.add_subparsers(dest="datasets_command", metavar="ACTION")
    p_list = sub.add_parser("list", help="list scenes, domains and tasks")
    p_list.add_argument("--json", action="store_true", help="print one JSON object")
    p_list.add_argument("--data", default=argparse.SUPPRESS, metavar="DIR", help=_DATA_HELP)
    p_show = sub.add_parser("show", help="show one task on one scene")
    p_show.add_argument("--data", default=argparse.SUPPRESS, metavar="DIR", help=_DATA_HELP)
    p_show.add_argument("scene", help="scene name (or a scene file)")
    p_show.add_argument("task", help="task name")
    p_show.add_argument("--problem", action="store_true", help="print the compiled PDDL problem")
    p_show.add_argument(
        "--full", action="store_true", help="with --problem: do not prune the scene"
    )
    p_show.add_argument("--domain", action="store_true", help="print the PDDL domain")
    p_show.add_argument(
        "--knowledge", action="store_true", help="print the natural-language domain knowledge"
    )
    p_show.add_argument("--json", action="store_true", help="print one JSON object")
    p_build = sub.add_parser(
        "building",
        help="write a building made of copies of a scene (to try delta at scale)",
        description="Join COPIES copies of a scene into one building: copy 0 is the template, "
        "copy k has its rooms and items suffixed _c<k> and its first room joined to copy "
        "k-1's first room, so a task on the template plans the same in the building.",
    )
    p_build.add_argument(
        "--template", required=True, help="a built-in scene name or a scene file (any format)"
    )
    p_build.add_argument("--copies", required=True, type=int, metavar="N", help="copies (>= 1)")
    p_build.add_argument("--out", required=True, metavar="FILE", help="the scene file to write")
    p_build.add_argument(
        "--format",
        choices=("delta", "authors"),
        default="authors",
        help="our JSON format or the authors' nested format (default)",
    )


def _scene_summary(name: str, s: SceneGraph) -> dict[str, Any]:
    return {
        "name": name,
        "rooms": len(s.rooms),
        "items": len(s.item_names()),
        "floors": list(s.floors),
    }


def overview(registry: datasets.Registry | None = None) -> dict[str, Any]:
    """The data ``delta datasets list --json`` prints."""
    reg = registry or datasets.default_registry()
    scenes = [_scene_summary(name, reg.scene(name)) for name in reg.list_scenes()]
    domains = []
    for name in reg.list_domains():
        spec = reg.domain_spec(name)
        d = reg.domain(name)
        domains.append(
            {
                "name": name,
                "title": spec.title,
                "actions": [a.name for a in d.actions],
            }
        )
    tasks = []
    for name in reg.list_tasks():
        t = reg.task(name)
        tasks.append(
            {
                "name": name,
                "title": t.title,
                "domain": t.domain,
                "scenes": reg.scenes_for(name),
            }
        )
    return {"scenes": scenes, "domains": domains, "tasks": tasks}


def _print_list(data: dict[str, Any]) -> None:
    print("Scenes:")
    for s in data["scenes"]:
        floors = f", floors: {', '.join(s['floors'])}" if s["floors"] else ""
        print(f"  {s['name']:<14} {s['rooms']:>2} rooms {s['items']:>3} items{floors}")
    print("Domains:")
    for d in data["domains"]:
        print(f"  {d['name']:<14} {len(d['actions']):>2} actions: {' '.join(d['actions'])}")
    print("Tasks:")
    for t in data["tasks"]:
        print(f"  {t['name']:<14} domain {t['domain']:<9} scenes: {', '.join(t['scenes']) or '-'}")


def release_overview(release: datasets.Release) -> dict[str, Any]:
    """The data ``delta datasets --data DIR list --json`` prints."""
    scenes = []
    for name in release.scene_names():
        s = release.scene(name)
        scenes.append({**_scene_summary(name, s), "warnings": list(s.warnings)})
    tasks = []
    for name in release.task_names():
        t = release.task(name)
        tasks.append(
            {
                "name": name,
                "goal": t.goal,
                "scenes": list(t.scenes),
                "gt_cost": dict(t.gt_cost),
                "subgoals": len(t.subgoal_pddl),
                "domain": str(release.domain_file(name)) if release.domain_file(name) else None,
                "unknown_keys": sorted(t.extra),
            }
        )
    pairs = [
        {
            "scene": p.scene,
            "task": p.task,
            "gt_length": p.gt_length,
            "problem": "release" if p.problem_file else ("compiled" if p.ok else None),
            "missing": list(p.missing),
        }
        for p in release.pairs()
    ]
    return {"data": str(release.root), "scenes": scenes, "tasks": tasks, "pairs": pairs}


def _print_release(data: dict[str, Any]) -> None:
    print(f"Release: {data['data']}")
    print("Scenes:")
    for s in data["scenes"]:
        floors = f", floors: {', '.join(s['floors'])}" if s["floors"] else ""
        print(f"  {s['name']:<14} {s['rooms']:>3} rooms {s['items']:>4} items{floors}")
    print("Tasks:")
    for t in data["tasks"]:
        print(f"  {t['name']:<10} {t['subgoals']:>2} sub-goals, scenes: {', '.join(t['scenes'])}")
    print("Pairs with a ground truth (problem: release = the authors', compiled = from the scene):")
    for p in data["pairs"]:
        where = p["problem"] or "missing " + " and ".join(p["missing"])
        print(f"  {p['scene'] + '/' + p['task']:<24} GT {p['gt_length']:>3}  problem: {where}")


def _run_release(args: argparse.Namespace) -> int:
    release = datasets.Release(args.data)
    cmd = getattr(args, "datasets_command", None)
    if cmd in (None, "list"):
        data = release_overview(release)
        if getattr(args, "json", False):
            print(json.dumps(data, indent=2))
        else:
            _print_release(data)
        return 0
    inst = release.instance(args.scene, args.task)
    subgoals = inst.subgoals
    problem = inst.problem(prune=not args.full) if args.problem else None
    if args.json:
        out: dict[str, Any] = {
            "scene": inst.scene_name,
            "task": inst.task.name,
            "domain": inst.domain.name,
            "problem_source": inst.problem_source,
            "gt_length": inst.gt_length,
            "goal": {"nl": inst.goal_nl, "pddl": inst.goal_pddl},
            "subgoals": subgoals.model_dump()["subgoals"],
            "relevant_items": inst.relevant_items,
            "notes": list(inst.notes),
        }
        if problem is not None:
            out["problem"] = to_pddl(problem)
        if args.domain:
            out["domain_pddl"] = to_pddl(inst.domain)
        if args.knowledge:
            out["knowledge"] = inst.domain_knowledge
        print(json.dumps(out, indent=2))
        return 0
    print(f"{inst.name} (domain {inst.domain.name}, problem: {inst.problem_source})")
    print(f"Goal: {inst.goal_nl}")
    print(f"  {inst.goal_pddl}")
    print(f"Ground truth: {inst.gt_length}")
    print("Sub-goals (each sub-problem keeps the earlier ones):")
    for i, sg in enumerate(subgoals, 1):
        print(f"  {i}. {sg.nl}")
        print(f"     {sg.pddl}")
    print(f"Relevant items (item_keep): {', '.join(inst.relevant_items)}")
    if args.knowledge:
        print()
        print(inst.domain_knowledge)
    if args.domain:
        print()
        print(to_pddl(inst.domain), end="")
    if problem is not None:
        print()
        print(to_pddl(problem), end="")
    return 0


def _run_building(args: argparse.Namespace) -> int:
    from pathlib import Path

    from delta.datasets.building import make_building
    from delta.errors import DatasetError, Diagnostic
    from delta.scene import save_scene

    template = datasets.load_scene(args.template)
    building = make_building(template, args.copies)
    out = Path(args.out)
    try:
        save_scene(building, out, fmt=args.format)
    except OSError as e:
        raise DatasetError(
            diagnostics=[Diagnostic(f"cannot write the building: {e.strerror or e}", file=str(out))]
        ) from None
    items = len(building.item_names())
    print(f"{out}: {len(building.rooms)} rooms, {items} items ({args.copies} x {template.name})")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run ``delta datasets``."""
    if getattr(args, "datasets_command", None) == "building":
        return _run_building(args)
    if getattr(args, "data", None) is not None:
        return _run_release(args)
    cmd = getattr(args, "datasets_command", None)
    if cmd in (None, "list"):
        data = overview()
        if getattr(args, "json", False):
            print(json.dumps(data, indent=2))
        else:
            _print_list(data)
        return 0
    inst = datasets.load(scene=args.scene, task=args.task)
    if args.json:
        out: dict[str, Any] = {
            "scene": inst.scene.name,
            "task": inst.task.name,
            "domain": inst.domain.name,
            "goal": {"nl": inst.goal_nl, "pddl": inst.goal_pddl},
            "subgoals": inst.subgoals.model_dump()["subgoals"],
            "relevant_items": inst.relevant_items,
        }
        if args.problem:
            out["problem"] = to_pddl(inst.problem(prune=not args.full))
        if args.domain:
            out["domain_pddl"] = to_pddl(inst.domain)
        if args.knowledge:
            out["knowledge"] = inst.domain_knowledge
        print(json.dumps(out, indent=2))
        return 0
    print(f"{inst.name} (domain {inst.domain.name})")
    print(f"Goal: {inst.goal_nl}")
    print(f"  {inst.goal_pddl}")
    print("Sub-goals:")
    for i, sg in enumerate(inst.subgoals, 1):
        print(f"  {i}. {sg.nl}")
        print(f"     {sg.pddl}")
    print(f"Relevant items: {', '.join(inst.relevant_items)}")
    if args.knowledge:
        print()
        print(inst.domain_knowledge)
    if args.domain:
        print()
        print(to_pddl(inst.domain), end="")
    if args.problem:
        print()
        print(to_pddl(inst.problem(prune=not args.full)), end="")
    return 0
