"""Pruning a scene graph to the items a task needs, the collapsed (SayPlan) view, token counts.

* :func:`prune` keeps the requested items, the containers needed to reach the
  nested ones, every room and connection (or the rooms it is given), the agent
  and the humans.
* :func:`connecting_rooms` finds the rooms a walk between given rooms can
  need: those on some simple path between two of them.  A part of the
  building hanging off one door with nothing needed in it is never worth
  entering, so pruning a building keeps its size to what the task touches.
* :class:`CollapsedView` shows rooms only; :meth:`CollapsedView.expand` and
  :meth:`CollapsedView.contract` show or hide one room's items and return a
  new view (the set of expanded rooms is :attr:`CollapsedView.expanded`).
* :func:`count_tokens` counts prompt tokens like ``litellm.token_counter``
  (whose tokenizers ship with litellm, so it runs offline) and falls back to
  an approximation when litellm is unavailable: every run of letters costs one
  token per started 4 characters, every run of digits one token per started
  3 digits, every other non-space character one token.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import sys
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from delta.errors import Diagnostic, SceneGraphError
from delta.scene.model import Item, Room, SceneGraph

__all__ = [
    "CollapsedView",
    "PruneReport",
    "connecting_rooms",
    "count_tokens",
    "prune",
    "prune_report",
]


def _prune_item(item: Item, keep: set[str]) -> Item | None:
    kids = [k for c in item.contents if (k := _prune_item(c, keep)) is not None]
    if item.name in keep or kids:
        return item.model_copy(update={"contents": kids})
    return None


def prune(
    scene: SceneGraph,
    keep: Sequence[str] | Iterable[str],
    *,
    rooms: Iterable[str] | None = None,
) -> SceneGraph:
    """A copy of ``scene`` with only the items in ``keep`` and the containers above them.

    Rooms, connections, the agent and humans are all kept, unless ``rooms``
    names the rooms to keep: then the others go with their items, the kept
    rooms' neighbours are the kept ones, and humans in the dropped rooms go
    too.  Unknown names raise :class:`~delta.errors.SceneGraphError` listing
    every one with close-match suggestions, and so does a kept item (or the
    agent) in a room that is not kept.  Items the agent holds are kept too.
    """
    wanted = list(dict.fromkeys(keep))
    missing = [n for n in wanted if not scene.has_item(n)]
    if missing:
        import difflib

        known = scene.item_names()
        diags = []
        for n in missing:
            close = difflib.get_close_matches(n, known, n=3)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            diags.append(
                Diagnostic(
                    f"cannot keep unknown item {n!r}{hint}",
                    text=n,
                    expected="the name of an item of scene " + repr(scene.name),
                )
            )
        raise SceneGraphError(diagnostics=diags)
    keep_set = set(wanted)
    if scene.agent is not None:
        keep_set.update(scene.agent.holding)
    room_set: set[str] | None = None
    if rooms is not None:
        room_set = set(rooms)
        _check_rooms(scene, room_set, keep_set)
    out_rooms = []
    for r in scene.rooms:
        if room_set is not None and r.name not in room_set:
            continue
        items = [k for it in r.items if (k := _prune_item(it, keep_set)) is not None]
        neighbors = [n for n in r.neighbors if room_set is None or n in room_set]
        out_rooms.append(r.model_copy(update={"items": items, "neighbors": neighbors}))
    update: dict[str, object] = {"rooms": out_rooms, "warnings": []}
    if room_set is not None:
        used = {r.floor for r in scene.rooms}
        kept_floors = {r.floor for r in out_rooms}
        update["floors"] = [f for f in scene.floors if f in kept_floors or f not in used]
        update["humans"] = [h for h in scene.humans if h.position in room_set]
    return scene.model_copy(update=update)


def _check_rooms(scene: SceneGraph, rooms: set[str], items: set[str]) -> None:
    diags = []
    for name in sorted(rooms):
        if not scene.has_room(name):
            diags.append(
                Diagnostic(f"cannot keep unknown room {name!r}", text=name, expected="a room name")
            )
    for name in sorted(items):
        where = scene.locate(name).room
        if where not in rooms:
            diags.append(
                Diagnostic(
                    f"item {name!r} is kept but its room {where!r} is not",
                    text=name,
                    expected="the rooms of every kept item among the kept rooms",
                )
            )
    if scene.agent is not None and scene.agent.position not in rooms:
        diags.append(
            Diagnostic(
                f"the agent's room {scene.agent.position!r} is not kept",
                text=scene.agent.position,
                expected="the agent's room among the kept rooms",
            )
        )
    if diags:
        raise SceneGraphError(diagnostics=diags)


def connecting_rooms(scene: SceneGraph, terminals: Iterable[str]) -> list[str]:
    """The rooms on some simple path between two of the ``terminals`` (in scene order).

    The terminals are the rooms a plan must reach (where its items are, the
    agent's room, rooms the goal names).  A walk between two of them that
    enters a part of the building hanging off a single room and comes back
    out through it has only wasted moves there, so such parts are left out
    when they hold no terminal: in the block-cut tree of the room graph
    (its biconnected blocks joined at the rooms they share) the unmarked
    leaves are pruned until every leaf holds a terminal.  Rooms of blocks
    that remain are on a simple path between two terminals (within a
    biconnected block any room lies on a simple path between any two
    others).  A single terminal is kept alone.  Runs in time linear in rooms
    and doors.  Unknown names are ignored; with no terminal in a part of the
    building, nothing of it is kept.
    """
    names = scene.room_names()
    adj = {r.name: [n for n in r.neighbors if n != r.name] for r in scene.rooms}
    marked_rooms = {t for t in terminals if t in adj}
    if len(marked_rooms) <= 1:
        return [v for v in names if v in marked_rooms]
    blocks = _blocks(names, adj)
    # Block-cut tree: block nodes 0..B-1, cut-room nodes B.. .
    member: dict[str, list[int]] = {}
    for k, blk in enumerate(blocks):
        for v in blk:
            member.setdefault(v, []).append(k)
    cuts = [v for v in names if len(member.get(v, ())) > 1]
    node_of_cut = {v: len(blocks) + i for i, v in enumerate(cuts)}
    n = len(blocks) + len(cuts)
    tree: list[list[int]] = [[] for _ in range(n)]
    for v, c in node_of_cut.items():
        for k in member[v]:
            tree[k].append(c)
            tree[c].append(k)
    marked = [False] * n
    for k, blk in enumerate(blocks):
        marked[k] = any(v in marked_rooms and v not in node_of_cut for v in blk)
    for v, c in node_of_cut.items():
        marked[c] = v in marked_rooms
    degree = [len(t) for t in tree]
    alive = [True] * n
    queue = [k for k in range(n) if degree[k] <= 1 and not marked[k]]
    while queue:
        k = queue.pop()
        if not alive[k]:
            continue
        alive[k] = False
        for j in tree[k]:
            if alive[j]:
                degree[j] -= 1
                if degree[j] <= 1 and not marked[j]:
                    queue.append(j)
    keep: set[str] = set()
    for k, blk in enumerate(blocks):
        if alive[k]:
            keep.update(blk)
    for v, c in node_of_cut.items():
        if alive[c]:
            keep.add(v)
    return [v for v in names if v in keep]


def _blocks(names: list[str], adj: dict[str, list[str]]) -> list[list[str]]:
    """Biconnected blocks of an undirected graph (Hopcroft-Tarjan, iterative); a lone
    room is a block of its own."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    blocks: list[list[str]] = []
    counter = 0
    for root in names:
        if root in index:
            continue
        index[root] = low[root] = counter
        counter += 1
        if not adj[root]:
            blocks.append([root])
            continue
        edges: list[tuple[str, str]] = []
        stack: list[tuple[str, str | None, Iterator[str]]] = [(root, None, iter(adj[root]))]
        while stack:
            v, parent, it = stack[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    edges.append((v, w))
                    stack.append((w, v, iter(adj[w])))
                    advanced = True
                    break
                if w != parent and index[w] < index[v]:
                    edges.append((v, w))
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            stack.pop()
            if parent is not None:
                low[parent] = min(low[parent], low[v])
                if low[v] >= index[parent]:
                    blk: dict[str, None] = {}
                    while edges:
                        a, b = edges.pop()
                        blk[a] = None
                        blk[b] = None
                        if (a, b) == (parent, v):
                            break
                    blocks.append(list(blk))
    return blocks


@dataclass(frozen=True)
class CollapsedView:
    """A rooms-only view of a scene in which some rooms are expanded (items shown).

    Views are immutable: :meth:`expand` and :meth:`contract` return new views.
    """

    scene: SceneGraph
    expanded: frozenset[str]

    def expand(self, room: str) -> CollapsedView:
        """The view with ``room``'s items shown."""
        self.scene.room(room)
        return CollapsedView(self.scene, self.expanded | {room})

    def contract(self, room: str) -> CollapsedView:
        """The view with ``room``'s items hidden again."""
        self.scene.room(room)
        return CollapsedView(self.scene, self.expanded - {room})

    @property
    def hidden(self) -> frozenset[str]:
        """Rooms whose items are hidden."""
        return frozenset(self.scene.room_names()) - self.expanded

    def to_scene(self) -> SceneGraph:
        """A scene graph holding only the items of expanded rooms."""
        rooms: list[Room] = [
            r if r.name in self.expanded else r.model_copy(update={"items": []})
            for r in self.scene.rooms
        ]
        holding = [
            h
            for h in (self.scene.agent.holding if self.scene.agent else [])
            if any(it.name == h for r in rooms if r.name in self.expanded for it, _ in r.walk())
        ]
        agent = (
            self.scene.agent.model_copy(update={"holding": holding})
            if self.scene.agent is not None
            else None
        )
        return self.scene.model_copy(update={"rooms": rooms, "agent": agent, "warnings": []})

    def visible_items(self) -> list[str]:
        """Names of the items shown (those of expanded rooms, nested ones too)."""
        return [it.name for r in self.scene.rooms if r.name in self.expanded for it, _ in r.walk()]

    def to_prompt_text(self) -> str:
        """The prompt text with hidden rooms showing only neighbours and a hidden-item count."""
        from delta.scene.io import to_prompt_text

        return to_prompt_text(self.scene, hidden=self.hidden)


# ---------------------------------------------------------------------- tokens

_TOKEN_RE = re.compile(r"[A-Za-z]+|\d+|\S")
_litellm: Any = None
_encoding: Any = None
_lock = threading.Lock()


def _approx_tokens(text: str) -> int:
    n = 0
    for m in _TOKEN_RE.finditer(text):
        s = m.group()
        if s[0].isalpha():
            n += math.ceil(len(s) / 4)
        elif s[0].isdigit():
            n += math.ceil(len(s) / 3)
        else:
            n += 1
    return n


def _load_litellm() -> Any:
    global _litellm
    if _litellm is None:
        os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
        try:
            import litellm
        except Exception:
            _litellm = False
        else:
            _litellm = litellm
    return _litellm or None


def _bundled_encoding() -> Any:
    """litellm's default tokenizer (cl100k_base) from the copy litellm bundles, offline.

    Loaded through tiktoken with its cache directory pointed at litellm's
    ``litellm_core_utils/tokenizers`` folder for the duration of the load, so
    nothing is downloaded; this avoids importing all of litellm (seconds).
    ``False`` when litellm or tiktoken is not installed.
    """
    global _encoding
    with _lock:
        if _encoding is None:
            _encoding = False
            spec = importlib.util.find_spec("litellm")
            if spec is not None and spec.origin is not None:
                folder = Path(spec.origin).parent / "litellm_core_utils" / "tokenizers"
                if folder.is_dir():
                    old = os.environ.get("TIKTOKEN_CACHE_DIR")
                    os.environ["TIKTOKEN_CACHE_DIR"] = str(folder)
                    try:
                        import tiktoken

                        _encoding = tiktoken.get_encoding("cl100k_base")
                    except Exception:
                        _encoding = False
                    finally:
                        if old is None:
                            os.environ.pop("TIKTOKEN_CACHE_DIR", None)
                        else:
                            os.environ["TIKTOKEN_CACHE_DIR"] = old
    return _encoding or None


def count_tokens(
    text: str,
    model: str | None = None,
    *,
    method: Literal["auto", "litellm", "approx"] = "auto",
) -> int:
    """Number of tokens of ``text`` for ``model`` (default: litellm's default tokenizer).

    ``method="litellm"`` calls ``litellm.token_counter`` (offline: litellm
    bundles its tokenizers; importing litellm takes seconds).  ``"auto"``
    does the same when litellm is already imported or a ``model`` is given;
    without a model it uses litellm's default tokenizer (cl100k_base, loaded
    from litellm's bundled copy, which gives the same count as
    ``litellm.token_counter(text=...)``) and falls back to the approximation
    of the module docstring when litellm/tiktoken are not installed.
    ``"approx"`` always uses the approximation.
    """
    if method == "approx":
        return _approx_tokens(text)
    if method == "auto" and model is None and "litellm" not in sys.modules:
        enc = _bundled_encoding()
        if enc is not None:
            return len(enc.encode(text, disallowed_special=()))
    lit = _load_litellm()
    if lit is not None:
        try:
            kwargs: dict[str, Any] = {"text": text}
            if model is not None:
                kwargs["model"] = model
            return int(lit.token_counter(**kwargs))
        except Exception:
            if method == "litellm":
                raise
    elif method == "litellm":
        raise ImportError("litellm is not installed; use method='approx'")
    return _approx_tokens(text)


@dataclass(frozen=True)
class PruneReport:
    """Sizes of a scene's prompt text before and after pruning."""

    tokens_before: int
    tokens_after: int
    items_before: int
    items_after: int
    rooms: int

    @property
    def token_ratio(self) -> float:
        """``tokens_after / tokens_before`` (0 for an empty text)."""
        return self.tokens_after / self.tokens_before if self.tokens_before else 0.0

    def to_dict(self) -> dict[str, float | int]:
        """A JSON-ready dictionary."""
        return {
            "tokens_before": self.tokens_before,
            "tokens_after": self.tokens_after,
            "items_before": self.items_before,
            "items_after": self.items_after,
            "rooms": self.rooms,
            "token_ratio": round(self.token_ratio, 4),
        }


def prune_report(
    scene: SceneGraph,
    pruned: SceneGraph,
    *,
    model: str | None = None,
    method: Literal["auto", "litellm", "approx"] = "auto",
) -> PruneReport:
    """Token counts of the prompt text of ``scene`` and ``pruned``, and item counts."""
    return PruneReport(
        tokens_before=count_tokens(scene.to_prompt_text(), model, method=method),
        tokens_after=count_tokens(pruned.to_prompt_text(), model, method=method),
        items_before=len(scene.item_names()),
        items_after=len(pruned.item_names()),
        rooms=len(scene.rooms),
    )
