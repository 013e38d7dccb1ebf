"""Building-size scene graphs made of copies of a house, for trying delta at scale.

:func:`make_building` joins ``copies`` copies of a template scene: copy 0 is
the template itself (names unchanged, the agent where the template puts it),
copy ``k >= 1`` has every room and item name suffixed ``_c<k>`` and its first
room joined to copy ``k - 1``'s first room.  A task that applies to the
template therefore applies to the building unchanged, with the same optimal
plan, while the scene grows linearly: ``delta datasets building --template
cloverdale --copies 100 --out building.json`` writes a 1,000-room building.
"""

from __future__ import annotations

from typing import Any

from delta.errors import DatasetError, Diagnostic
from delta.scene.model import Item, Room, SceneGraph

__all__ = ["make_building"]


def _suffixed_item(item: Item, suffix: str) -> Item:
    # Only the name changes: an explicit kind stays, a kind taken from the name follows it
    # (mainboard_c3 is no mainboard, so a copy's items are distractors, not alternatives).
    return item.model_copy(
        update={
            "name": item.name + suffix,
            "contents": [_suffixed_item(c, suffix) for c in item.contents],
        }
    )


def make_building(template: SceneGraph, copies: int, *, name: str | None = None) -> SceneGraph:
    """``copies`` copies of ``template`` joined into one building (see the module docstring)."""
    if copies < 1:
        raise DatasetError(
            diagnostics=[
                Diagnostic("--copies must be at least 1", text=str(copies), expected=">= 1")
            ]
        )
    if not template.rooms:
        raise DatasetError(
            diagnostics=[Diagnostic(f"template scene {template.name!r} has no rooms")]
        )
    first = template.rooms[0].name
    rooms: list[Room] = []
    floors: list[str] = []
    for k in range(copies):
        suffix = "" if k == 0 else f"_c{k}"
        for r in template.rooms:
            neighbors = [n + suffix for n in r.neighbors]
            if r.name == first:
                if k > 0:
                    neighbors.append(first + ("" if k == 1 else f"_c{k - 1}"))
                if k + 1 < copies:
                    neighbors.append(first + f"_c{k + 1}")
            rooms.append(
                Room(
                    name=r.name + suffix,
                    floor=None if r.floor is None else r.floor + suffix,
                    neighbors=neighbors,
                    items=[_suffixed_item(it, suffix) if k else it for it in r.items],
                    states=list(r.states),
                    attributes=dict(r.attributes),
                )
            )
        floors += [f + suffix for f in template.floors]
    data: dict[str, Any] = {
        "name": name or f"{template.name}_x{copies}",
        "floors": floors,
        "rooms": rooms,
        "agent": template.agent,
        "humans": list(template.humans),
        "attributes": dict(template.attributes),
    }
    return SceneGraph.model_validate(data)
