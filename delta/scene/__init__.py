"""Scene graphs: model, loaders/writers, pruning and compilation into PDDL problems.

Public API::

    from delta.scene import SceneGraph, load_scene, save_scene, AttributeMapping
    scene = load_scene("house.json")          # our JSON or the DELTA authors' format
    small = scene.prune(["mop", "sink_1"])    # keep items (and their containers)
    problem = compile_problem(small, domain, goal, mapping)
"""

from delta.scene.compile import compile_problem
from delta.scene.io import (
    dumps_scene,
    from_delta_dict,
    load_scene,
    loads_scene,
    save_scene,
    to_delta_dict,
    to_prompt_text,
)
from delta.scene.mapping import AttributeMapping
from delta.scene.model import (
    Agent,
    Human,
    Item,
    ItemLocation,
    Room,
    SceneGraph,
    SceneGraphWarning,
    default_kind,
)
from delta.scene.prune import (
    CollapsedView,
    PruneReport,
    connecting_rooms,
    count_tokens,
    prune,
    prune_report,
)
from delta.scene.render import render, to_dot

__all__ = [
    "Agent",
    "AttributeMapping",
    "CollapsedView",
    "Human",
    "Item",
    "ItemLocation",
    "PruneReport",
    "Room",
    "SceneGraph",
    "SceneGraphWarning",
    "compile_problem",
    "connecting_rooms",
    "count_tokens",
    "default_kind",
    "dumps_scene",
    "from_delta_dict",
    "load_scene",
    "loads_scene",
    "prune",
    "prune_report",
    "render",
    "save_scene",
    "to_delta_dict",
    "to_dot",
    "to_prompt_text",
]
