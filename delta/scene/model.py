"""The scene-graph model: floors, rooms, items (with nested contents), agent, humans.

A :class:`SceneGraph` is an immutable pydantic model.  Rooms are connected by
``neighbors`` (kept symmetric: a one-sided list is completed with a
:class:`SceneGraphWarning`), items stand in rooms and may contain other items
(``relation`` ``"in"`` or ``"on"`` their container).  Item names are unique
across the whole graph.  Validation failures raise
:class:`~delta.errors.SceneGraphError` whose diagnostics carry the key path of
the offending value (``rooms.kitchen.neighbor[1]``).
"""

from __future__ import annotations

import re
import warnings
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationInfo, model_validator

from delta.errors import Diagnostic, SceneGraphError

if TYPE_CHECKING:
    import networkx as nx

    from delta.scene.prune import CollapsedView

__all__ = [
    "FORMAT",
    "VERSION",
    "Agent",
    "Human",
    "Item",
    "ItemLocation",
    "Room",
    "SceneGraph",
    "SceneGraphWarning",
    "default_kind",
]

#: Value of the ``format`` marker of our own JSON format.
FORMAT: Literal["delta-scene"] = "delta-scene"
#: Current version of our own JSON format.
VERSION = 1

_SUFFIX = re.compile(r"_\d+$")


def default_kind(name: str) -> str:
    """The category implied by an item name: ``plate_1`` -> ``plate``, ``mop`` -> ``mop``."""
    return _SUFFIX.sub("", name)


class SceneGraphWarning(UserWarning):
    """A scene graph was repaired on load (e.g. a one-sided neighbour list made symmetric)."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Item(_Frozen):
    """An object in a room, possibly holding other items (``contents``).

    ``kind`` is the category (``plate`` for ``plate_1``); when ``None``,
    :attr:`category` derives it from the name.  ``relation`` says how this
    item relates to its container (``"in"`` or ``"on"``; ignored for items
    standing directly in a room).  ``asset`` marks furniture that holds
    items (the ``assets`` of a room in the building variant of the authors'
    format).  ``attributes`` keeps every other key the source file gave the
    item (JSON values), so nothing is lost.
    """

    name: str
    kind: str | None = None
    accessible: bool = True
    affordances: list[str] = Field(default_factory=list)
    states: list[str] = Field(default_factory=list)
    relation: str = "in"
    contents: list[Item] = Field(default_factory=list)
    asset: bool = False
    attributes: dict[str, Any] = Field(default_factory=dict)

    @property
    def category(self) -> str:
        """``kind`` if set, else the name without a trailing ``_<number>``."""
        return self.kind if self.kind is not None else default_kind(self.name)

    def walk(self) -> Iterator[tuple[Item, tuple[Item, ...]]]:
        """This item and every nested item, each with its chain of containers."""
        stack: list[tuple[Item, tuple[Item, ...]]] = [(self, ())]
        while stack:
            item, chain = stack.pop()
            yield item, chain
            for c in reversed(item.contents):
                stack.append((c, (*chain, item)))


class Room(_Frozen):
    """A room: its floor (optional), neighbouring rooms and the items standing in it.

    ``attributes`` keeps the keys of the source file that have no field here.
    """

    name: str
    floor: str | None = None
    neighbors: list[str] = Field(default_factory=list)
    items: list[Item] = Field(default_factory=list)
    states: list[str] = Field(default_factory=list)
    attributes: dict[str, Any] = Field(default_factory=dict)

    def walk(self) -> Iterator[tuple[Item, tuple[Item, ...]]]:
        """Every item of the room (nested ones too), each with its container chain."""
        for it in self.items:
            yield from it.walk()


class Agent(_Frozen):
    """The robot: name, the room it is in, its state and the items it holds.

    ``state`` is the state text as the scene gives it, comma-separated
    (``"hand-free"``, ``"battery-full, hand-free"``); :attr:`states` reads it
    through the scene vocabulary (:mod:`delta.scene.vocabulary`) and adds
    the defaults of the aspects it does not mention: an agent whose state
    says nothing about its hand has a free hand (unless it holds something),
    and one that says nothing about its battery has a full battery.
    """

    name: str = "robot"
    position: str
    state: str | None = None
    holding: list[str] = Field(default_factory=list)
    attributes: dict[str, Any] = Field(default_factory=dict)

    @property
    def stated(self) -> list[str]:
        """The states the scene gives, in canonical words (unknown words kept as written)."""
        from delta.scene.vocabulary import canonical_agent_state

        out: list[str] = []
        for word in (self.state or "").split(","):
            if word.strip():
                canon, _ = canonical_agent_state(word)
                if canon not in out:
                    out.append(canon)
        return out

    @property
    def states(self) -> list[str]:
        """:attr:`stated` plus the defaults of the aspects it leaves out."""
        from delta.scene.vocabulary import implied_agent_states

        said = self.stated
        return said + implied_agent_states(said, holding=bool(self.holding))


class Human(_Frozen):
    """A person in the scene (optional)."""

    name: str
    position: str
    state: str | None = None
    description: str | None = None
    attributes: dict[str, Any] = Field(default_factory=dict)


@dataclass(frozen=True)
class ItemLocation:
    """Where an item is: its room and its containers, outermost first."""

    room: str
    containers: tuple[str, ...] = ()


class _Lookup:
    """Rooms and items of a list of rooms by name (see :meth:`SceneGraph._index`)."""

    __slots__ = ("item", "room", "rooms")

    def __init__(self, rooms: list[Room]) -> None:
        self.rooms = rooms
        self.room: dict[str, Room] = {}
        self.item: dict[str, tuple[Item, ItemLocation]] = {}
        for r in rooms:
            self.room.setdefault(r.name, r)
            for it, chain in r.walk():
                self.item.setdefault(
                    it.name, (it, ItemLocation(r.name, tuple(c.name for c in chain)))
                )


class SceneGraph(_Frozen):
    """A 3D scene graph of one building (see the module docstring).

    ``warnings`` lists the repairs made while validating (also issued as
    :class:`SceneGraphWarning`); it is not serialised and not compared.
    """

    format: Literal["delta-scene"] = FORMAT
    version: int = VERSION
    name: str
    floors: list[str] = Field(default_factory=list)
    rooms: list[Room] = Field(default_factory=list)
    agent: Agent | None = None
    humans: list[Human] = Field(default_factory=list)
    attributes: dict[str, Any] = Field(default_factory=dict)
    """Top-level keys of the source file that have no field here."""
    warnings: list[str] = Field(default_factory=list, exclude=True, repr=False)
    _lookup: _Lookup | None = PrivateAttr(default=None)

    # ------------------------------------------------------------------ validation

    @model_validator(mode="after")
    def _validate(self, info: ValidationInfo) -> SceneGraph:
        ctx = info.context if isinstance(info.context, dict) else {}
        file = ctx.get("file")
        paths = ctx.get("paths")
        _check(self, file if isinstance(file, str) else None, paths)
        return self

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SceneGraph):
            return NotImplemented
        return self.model_dump() == other.model_dump()

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------ lookups

    def _index(self) -> _Lookup:
        """Rooms and items by name, built on first use (a scene is immutable).

        The index belongs to the list of rooms it was built from: a copy
        with other rooms (``model_copy(update={"rooms": ...})``) builds its own.
        """
        got = self._lookup
        if got is None or got.rooms is not self.rooms:
            got = _Lookup(self.rooms)
            self._lookup = got
        return got

    def room(self, name: str) -> Room:
        """The room called ``name`` (:class:`~delta.errors.SceneGraphError` if unknown)."""
        r = self._index().room.get(name)
        if r is None:
            raise _unknown("room", [name], self.room_names())
        return r

    def room_names(self) -> list[str]:
        """Names of all rooms, in order."""
        return [r.name for r in self.rooms]

    def has_room(self, name: str) -> bool:
        """True if a room called ``name`` exists."""
        return name in self._index().room

    def has_item(self, name: str) -> bool:
        """True if an item called ``name`` exists (nested ones too)."""
        return name in self._index().item

    def iter_items(self) -> Iterator[tuple[Item, ItemLocation]]:
        """Every item (nested ones too) with its location, depth first."""
        for r in self.rooms:
            for it, chain in r.walk():
                yield it, ItemLocation(r.name, tuple(c.name for c in chain))

    def item_names(self) -> list[str]:
        """Names of all items (nested ones too), depth first."""
        return [it.name for it, _ in self.iter_items()]

    def item(self, name: str) -> Item:
        """The item called ``name`` (:class:`~delta.errors.SceneGraphError` if unknown)."""
        got = self._index().item.get(name)
        if got is None:
            raise _unknown("item", [name], self.item_names())
        return got[0]

    def locate(self, name: str) -> ItemLocation:
        """Where item ``name`` is: room and container chain (outermost first)."""
        got = self._index().item.get(name)
        if got is None:
            raise _unknown("item", [name], self.item_names())
        return got[1]

    def items_in(self, room: str, *, nested: bool = True) -> list[Item]:
        """Items of ``room``: all of them (``nested=True``) or only those standing in it."""
        r = self.room(room)
        if not nested:
            return list(r.items)
        return [it for it, _ in r.walk()]

    def floor_of(self, room: str) -> str | None:
        """The floor of ``room`` (``None`` when floors are not modelled)."""
        return self.room(room).floor

    def rooms_on(self, floor: str) -> list[str]:
        """Names of the rooms on ``floor``."""
        return [r.name for r in self.rooms if r.floor == floor]

    # ------------------------------------------------------------------ topology

    def adjacency(self) -> dict[str, list[str]]:
        """``room -> neighbouring rooms`` (symmetric)."""
        return {r.name: list(r.neighbors) for r in self.rooms}

    def path(self, start: str, goal: str) -> list[str]:
        """Rooms on a shortest path from ``start`` to ``goal`` (both included).

        Raises :class:`~delta.errors.SceneGraphError` if either room is unknown
        or ``goal`` cannot be reached.
        """
        adj = self.adjacency()
        for r in (start, goal):
            if r not in adj:
                raise _unknown("room", [r], list(adj))
        parent: dict[str, str | None] = {start: None}
        queue = deque([start])
        while queue:
            cur = queue.popleft()
            if cur == goal:
                out = [cur]
                while (p := parent[out[-1]]) is not None:
                    out.append(p)
                return out[::-1]
            for n in adj[cur]:
                if n not in parent:
                    parent[n] = cur
                    queue.append(n)
        raise SceneGraphError(
            diagnostics=[Diagnostic(f"room {goal!r} cannot be reached from {start!r}")]
        )

    def distance(self, start: str, goal: str) -> int:
        """Number of hops (doors) between two rooms."""
        return len(self.path(start, goal)) - 1

    def distances(self, start: str) -> dict[str, int]:
        """Hops from ``start`` to every reachable room."""
        adj = self.adjacency()
        if start not in adj:
            raise _unknown("room", [start], list(adj))
        dist = {start: 0}
        queue = deque([start])
        while queue:
            cur = queue.popleft()
            for n in adj[cur]:
                if n not in dist:
                    dist[n] = dist[cur] + 1
                    queue.append(n)
        return dist

    def graph(self, *, items: bool = True) -> nx.Graph:
        """A networkx view: room nodes (``type="room"``), item nodes (``type="item"``).

        Edges carry ``relation``: ``"neighbor"`` between rooms, ``"contains"``
        from a room to an item standing in it, ``"in"``/``"on"`` between a
        container and its contents.  ``items=False`` gives the room graph only.
        The agent and humans are node attributes of rooms (``agents``,
        ``humans``).
        """
        import networkx as nx

        g = nx.Graph(name=self.name)
        for r in self.rooms:
            g.add_node(r.name, type="room", floor=r.floor, agents=[], humans=[])
        for r in self.rooms:
            for n in r.neighbors:
                g.add_edge(r.name, n, relation="neighbor")
        if self.agent is not None:
            g.nodes[self.agent.position]["agents"].append(self.agent.name)
        for h in self.humans:
            g.nodes[h.position]["humans"].append(h.name)
        if items:
            for it, loc in self.iter_items():
                g.add_node(
                    it.name,
                    type="item",
                    kind=it.category,
                    accessible=it.accessible,
                    affordances=list(it.affordances),
                    states=list(it.states),
                    room=loc.room,
                )
                if loc.containers:
                    g.add_edge(loc.containers[-1], it.name, relation=it.relation)
                else:
                    g.add_edge(loc.room, it.name, relation="contains")
        return g

    # ------------------------------------------------------------------ views and formats

    def prune(self, keep: Sequence[str], *, rooms: Sequence[str] | None = None) -> SceneGraph:
        """A copy with only the items in ``keep`` (plus containers needed to reach them).

        All rooms, connections, the agent and humans stay, unless ``rooms``
        names the rooms to keep (see :func:`delta.scene.prune.prune`).
        Unknown names raise :class:`~delta.errors.SceneGraphError` listing
        them with suggestions.
        """
        from delta.scene.prune import prune

        return prune(self, keep, rooms=rooms)

    def collapse(self) -> CollapsedView:
        """The rooms-only view (items hidden), to be expanded room by room (SayPlan)."""
        from delta.scene.prune import CollapsedView

        return CollapsedView(self, frozenset())

    def to_delta_dict(self) -> dict[str, Any]:
        """The nested-dictionary format of the DELTA authors' release (plus our extension keys)."""
        from delta.scene.io import to_delta_dict

        return to_delta_dict(self)

    @classmethod
    def from_delta_dict(cls, data: Any, *, file: str | None = None) -> SceneGraph:
        """Read the authors' nested-dictionary format (with our extension keys)."""
        from delta.scene.io import from_delta_dict

        return from_delta_dict(data, file=file)

    def to_prompt_text(self) -> str:
        """The compact nested-dictionary text that prompts show the LLM."""
        from delta.scene.io import to_prompt_text

        return to_prompt_text(self)

    def to_json(self, *, indent: int | None = 2) -> str:
        """Our own JSON format (with the ``format``/``version`` marker)."""
        return self.model_dump_json(indent=indent)

    def to_dot(self) -> str:
        """Graphviz DOT text of rooms, items and containment (no dependency)."""
        from delta.scene.render import to_dot

        return to_dot(self)


# ---------------------------------------------------------------------- checks


def _unknown(what: str, names: Sequence[str], known: Sequence[str]) -> SceneGraphError:
    import difflib

    diags = []
    for n in names:
        close = difflib.get_close_matches(n, list(known), n=3)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        diags.append(Diagnostic(f"unknown {what} {n!r}{hint}", text=n, expected=f"a known {what}"))
    return SceneGraphError(diagnostics=diags)


def _room_path(paths: Any, key: tuple[Any, ...], default: str) -> str:
    if isinstance(paths, dict):
        p = paths.get(key)
        if isinstance(p, str):
            return p
    return default


def _check(scene: SceneGraph, file: str | None, paths: Any = None) -> None:
    """Validate cross references; make neighbours symmetric (recording warnings).

    ``paths`` optionally maps logical keys to key paths of the source file,
    so that diagnostics point into the authors' format when read from it.
    """
    diags: list[Diagnostic] = []
    rooms: dict[str, int] = {}
    for i, r in enumerate(scene.rooms):
        if r.name in rooms:
            diags.append(
                Diagnostic(
                    f"duplicate room {r.name!r}",
                    file=file,
                    path=_room_path(paths, ("room", r.name), f"rooms[{i}].name"),
                    text=r.name,
                )
            )
        rooms[r.name] = i
    floors = set(scene.floors)
    for i, r in enumerate(scene.rooms):
        if r.floor is not None and floors and r.floor not in floors:
            diags.append(
                Diagnostic(
                    f"room {r.name!r} is on unknown floor {r.floor!r}",
                    file=file,
                    path=_room_path(paths, ("floor", r.name), f"rooms[{i}].floor"),
                    text=r.floor,
                    expected="one of " + ", ".join(scene.floors),
                )
            )
        for j, n in enumerate(r.neighbors):
            if n not in rooms:
                diags.append(
                    Diagnostic(
                        f"room {r.name!r} names unknown neighbour {n!r}",
                        file=file,
                        path=_room_path(
                            paths, ("neighbor", r.name, j), f"rooms[{i}].neighbors[{j}]"
                        ),
                        text=n,
                        expected="the name of a room",
                    )
                )
            elif n == r.name:
                diags.append(
                    Diagnostic(
                        f"room {r.name!r} lists itself as a neighbour",
                        file=file,
                        path=_room_path(
                            paths, ("neighbor", r.name, j), f"rooms[{i}].neighbors[{j}]"
                        ),
                        text=n,
                    )
                )
    seen: dict[str, str] = {}
    for i, r in enumerate(scene.rooms):
        for k, top in enumerate(r.items):
            _check_item(top, r.name, f"rooms[{i}].items[{k}]", (), seen, diags, file, paths)
    for name, where in seen.items():
        if name in rooms:
            diags.append(
                Diagnostic(
                    f"item {name!r} has the same name as a room",
                    file=file,
                    path=where,
                    text=name,
                    expected="names unique across rooms and items",
                )
            )
    if scene.agent is not None:
        a = scene.agent
        if a.position not in rooms:
            diags.append(
                Diagnostic(
                    f"agent {a.name!r} is in unknown room {a.position!r}",
                    file=file,
                    path=_room_path(paths, ("agent",), "agent.position"),
                    text=a.position,
                    expected="the name of a room",
                )
            )
        if a.name in seen:
            diags.append(
                Diagnostic(
                    f"agent name {a.name!r} is also an item name",
                    file=file,
                    path=_room_path(paths, ("agent.name",), "agent.name"),
                    text=a.name,
                )
            )
        for j, h in enumerate(a.holding):
            if h not in seen:
                diags.append(
                    Diagnostic(
                        f"agent holds unknown item {h!r}",
                        file=file,
                        path=f"agent.holding[{j}]",
                        text=h,
                    )
                )
    for j, hu in enumerate(scene.humans):
        if hu.position not in rooms:
            diags.append(
                Diagnostic(
                    f"human {hu.name!r} is in unknown room {hu.position!r}",
                    file=file,
                    path=_room_path(paths, ("human", hu.name), f"humans[{j}].position"),
                    text=hu.position,
                    expected="the name of a room",
                )
            )
    if diags:
        raise SceneGraphError(diagnostics=diags)
    # Symmetric neighbours, without duplicates (repaired with a warning).
    # New Room objects are made so that rooms shared with other graphs stay untouched.
    adj = {r.name: list(dict.fromkeys(r.neighbors)) for r in scene.rooms}
    for r in scene.rooms:
        for n in dict.fromkeys(r.neighbors):
            if r.name not in adj[n]:
                adj[n].append(r.name)
                msg = (
                    f"room {n!r} did not list {r.name!r} as a neighbour "
                    f"although {r.name!r} lists {n!r}; added"
                )
                if file:
                    msg = f"{file}: {msg}"
                scene.warnings.append(msg)
                warnings.warn(msg, SceneGraphWarning, stacklevel=2)
    if any(adj[r.name] != r.neighbors for r in scene.rooms):
        fixed = [
            r if adj[r.name] == r.neighbors else r.model_copy(update={"neighbors": adj[r.name]})
            for r in scene.rooms
        ]
        object.__setattr__(scene, "rooms", fixed)


def _check_item(
    item: Item,
    room: str,
    path: str,
    ancestors: tuple[str, ...],
    seen: dict[str, str],
    diags: list[Diagnostic],
    file: str | None,
    paths: Any,
) -> None:
    where = _room_path(paths, ("item", room, *ancestors, item.name), path)
    if item.name in ancestors:
        diags.append(
            Diagnostic(
                f"content cycle: item {item.name!r} contains itself "
                f"({' -> '.join((*ancestors, item.name))})",
                file=file,
                path=where,
                text=item.name,
            )
        )
        return
    if item.name in seen:
        diags.append(
            Diagnostic(
                f"duplicate item {item.name!r} (also at {seen[item.name]}); "
                "item names must be unique across the scene",
                file=file,
                path=where,
                text=item.name,
            )
        )
    else:
        seen[item.name] = where
    for k, c in enumerate(item.contents):
        _check_item(
            c, room, f"{path}.contents[{k}]", (*ancestors, item.name), seen, diags, file, paths
        )
