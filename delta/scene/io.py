"""Reading and writing scene graphs: our JSON format and the DELTA authors' format.

Our format is ``SceneGraph.model_dump_json()`` with a ``"format": "delta-scene"``
and ``"version"`` marker.  The authors' format (their public release) is a
nested dictionary::

    {"name": "allensville",
     "rooms": {"kitchen": {"items": {"fork": {"accessible": true,
                                              "affordance": ["pick", "drop"],
                                              "state": "free",
                                              "content": {...}}},
                           "neighbor": ["dining_room"]}},
     "agent": {"position": "living_room", "state": "hand-free"}}

``state`` is a comma-separated string (``"closed, off"``); the authors'
``human`` is an object ``{name, position, state}``.  We also accept these
extension keys: top-level ``floors`` (a list of floor names or of
``{"name": ..., "rooms": [...]}``), ``human`` as a list of such objects, and
``humans`` (``{name: {"position": room}}``); per room ``floor`` and ``state``;
per item ``kind`` (category) and ``relation`` (``"in"``/``"on"`` its
container); per agent ``name`` and ``holding``.
Nothing is ever evaluated: files are read with :func:`json.loads`.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import ValidationError

from delta.errors import Diagnostic, SceneGraphError
from delta.scene.model import FORMAT, Item, SceneGraph, SceneGraphWarning
from delta.scene.vocabulary import aspect_state, canonical_agent_state, vocabulary

if TYPE_CHECKING:
    from importlib.abc import Traversable

__all__ = [
    "dumps_scene",
    "from_delta_dict",
    "load_scene",
    "loads_scene",
    "save_scene",
    "to_delta_dict",
    "to_prompt_text",
]

_TOP_KEYS = {"name", "rooms", "agent", "floors", "human", "humans", "format", "version"}


def _all_aliases() -> set[str]:
    voc = vocabulary()
    return {k for keys in voc.keys.values() for k in keys} | {"accessible", "kind", "floor"}


_ALIASES = _all_aliases()


# ---------------------------------------------------------------------- loading


def load_scene(
    source: str | os.PathLike[str] | Mapping[str, Any] | Traversable,
    *,
    name: str | None = None,
) -> SceneGraph:
    """Load a scene graph from a file path, JSON text or an already-parsed dictionary.

    ``source`` may also be an :mod:`importlib.resources` file (anything with
    ``read_text``).  The format is detected: a ``"format": "delta-scene"``
    marker means our own format, anything else is read as the authors'
    nested dictionary.  ``name`` is used when the data has no ``name``
    (default: the file stem).
    """
    if isinstance(source, Mapping):
        return _from_data(source, file=None, default_name=name)
    if isinstance(source, str) and source.lstrip().startswith("{"):
        return loads_scene(source, name=name)
    reader: Path | Traversable
    if isinstance(source, (str, os.PathLike)):
        reader = Path(source)
        label, stem = str(reader), reader.stem
    else:
        reader = source
        label, stem = str(source), Path(source.name).stem
    try:
        text = reader.read_text(encoding="utf-8")
    except OSError as exc:
        raise SceneGraphError(
            diagnostics=[Diagnostic(f"cannot read scene file: {exc.strerror or exc}", file=label)]
        ) from exc
    return loads_scene(text, file=label, name=name or stem)


def loads_scene(text: str, *, file: str | None = None, name: str | None = None) -> SceneGraph:
    """Parse JSON ``text`` (either format) into a :class:`SceneGraph`."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        lines = text.splitlines()
        line = lines[exc.lineno - 1] if 0 < exc.lineno <= len(lines) else None
        raise SceneGraphError(
            diagnostics=[
                Diagnostic(
                    f"invalid JSON: {exc.msg}",
                    file=file,
                    line=exc.lineno,
                    column=exc.colno,
                    text=line,
                    expected="a JSON object",
                )
            ]
        ) from exc
    return _from_data(data, file=file, default_name=name)


def _from_data(data: Any, *, file: str | None, default_name: str | None) -> SceneGraph:
    if not isinstance(data, Mapping):
        raise SceneGraphError(
            diagnostics=[
                Diagnostic(
                    f"a scene must be a JSON object, not {_tname(data)}",
                    file=file,
                    path="<root>",
                    expected="an object with a 'rooms' key",
                )
            ]
        )
    if data.get("format") == FORMAT:
        return _from_ours(data, file=file)
    return from_delta_dict(data, file=file, name=default_name)


def _from_ours(data: Mapping[str, Any], *, file: str | None) -> SceneGraph:
    if "rooms" not in data:
        raise SceneGraphError(
            diagnostics=[Diagnostic("missing key 'rooms'", file=file, path="rooms")]
        )
    try:
        return SceneGraph.model_validate(dict(data), context={"file": file})
    except ValidationError as exc:
        raise _from_validation(exc, file) from None


def _from_validation(exc: ValidationError, file: str | None) -> SceneGraphError:
    diags = []
    for err in exc.errors():
        path = ""
        for part in err["loc"]:
            if isinstance(part, int):
                path += f"[{part}]"
            else:
                path += ("." if path else "") + str(part)
        inp = err.get("input")
        diags.append(
            Diagnostic(
                err["msg"],
                file=file,
                path=path or "<root>",
                text=inp if isinstance(inp, str) else None,
            )
        )
    return SceneGraphError(diagnostics=diags)


def _tname(v: Any) -> str:
    return {
        dict: "an object",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "a number",
        float: "a number",
        type(None): "null",
    }.get(type(v), type(v).__name__)


class _Reader:
    """Reads the authors' format, collecting typed diagnostics with key paths.

    Errors (a value of the wrong type, a missing position) go to
    :attr:`diags`; keys and values the format does not define are kept (as
    attributes, or as written) and reported in :attr:`notes`, grouped by
    what they are, so that a building with a thousand items says it once.
    """

    def __init__(self, file: str | None) -> None:
        self.file = file
        self.diags: list[Diagnostic] = []
        self.paths: dict[tuple[Any, ...], str] = {}
        # (what, key) -> (count, first path)
        self._unknown: dict[tuple[str, str], list[Any]] = {}
        self.notes: list[str] = []

    def err(
        self, msg: str, path: str, *, text: str | None = None, expected: str | None = None
    ) -> None:
        self.diags.append(Diagnostic(msg, file=self.file, path=path, text=text, expected=expected))

    def want(self, value: Any, types: type | tuple[type, ...], path: str, expected: str) -> bool:
        ok = isinstance(value, types) and not (
            isinstance(value, bool) and types in (int, float, (int, float))
        )
        if not ok:
            self.err(
                f"expected {expected}, got {_tname(value)}",
                path,
                text=value if isinstance(value, str) else None,
                expected=expected,
            )
        return ok

    def unknown(self, what: str, key: str, path: str, known: set[str] | None = None) -> None:
        """Record a key (or value) the format does not define, kept as an attribute.

        ``known`` are the keys that would have been understood there (for a
        did-you-mean hint).
        """
        entry = self._unknown.setdefault((what, key), [0, path, known or set()])
        entry[0] += 1

    def attributes(
        self, obj: Mapping[str, Any], known: set[str], path: str, what: str
    ) -> dict[str, Any]:
        """The keys of ``obj`` that are not in ``known``, each recorded as unknown."""
        out: dict[str, Any] = {}
        for k, v in obj.items():
            if k not in known:
                self.unknown(
                    f"{what} key", str(k), f"{path}.{k}" if path else str(k), known | _ALIASES
                )
                out[str(k)] = v
        return out

    def finish_notes(self) -> list[str]:
        """One note per unknown key or value, with its count and first place."""
        import difflib

        out = []
        for (what, key), (count, path, known) in self._unknown.items():
            where = f"at {path}" if count == 1 else f"{count} times, first at {path}"
            if what.endswith(" key"):
                close = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.75)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                out.append(f"unknown {what} {key!r}{hint} ({where}): kept as an attribute")
            else:
                out.append(
                    f"{what} {key!r} is not in the scene vocabulary ({where}): kept as written"
                )
        return out

    def first(self, obj: Mapping[str, Any], role: str) -> str | None:
        """The first spelling of a key role (``room_neighbor_keys``) present in ``obj``."""
        for k in vocabulary().key_aliases(role):
            if k in obj:
                return k
        return None

    def str_list(self, value: Any, path: str) -> list[str]:
        if not self.want(value, list, path, "a list of strings"):
            return []
        out = []
        for i, v in enumerate(value):
            if self.want(v, str, f"{path}[{i}]", "a string"):
                out.append(v)
        return out

    def states(self, st: Any, path: str) -> list[str] | None:
        if isinstance(st, list):
            return self.str_list(st, path)
        if self.want(st, str, path, "a string such as 'closed, off'"):
            return _split_states(st)
        return None

    def children(
        self,
        room: str,
        data: Any,
        path: str,
        ancestors: tuple[str, ...],
        stack: set[int],
        *,
        asset: bool = False,
    ) -> list[dict[str, Any]]:
        """The items of an object ``name -> item`` (a list of items with ``name`` also works)."""
        kids: list[dict[str, Any]] = []
        if isinstance(data, list):
            entries: list[tuple[str, Any, str]] = []
            for i, entry in enumerate(data):
                epath = f"{path}[{i}]"
                if not self.want(entry, Mapping, epath, "an item object with a 'name'"):
                    continue
                if not self.want(entry.get("name"), str, f"{epath}.name", "a string"):
                    continue
                entries.append(
                    (entry["name"], {k: v for k, v in entry.items() if k != "name"}, epath)
                )
        elif self.want(data, Mapping, path, "an object (name -> item)"):
            entries = [(str(n), d, f"{path}.{n}") for n, d in data.items()]
        else:
            return kids
        for cname, cdata, cpath in entries:
            if cname in ancestors:
                self.err(
                    f"content cycle: item {cname!r} contains itself "
                    f"({' -> '.join((*ancestors, cname))})",
                    cpath,
                    text=cname,
                    expected="nested contents without cycles",
                )
                continue
            kid = self.item(room, cname, cdata, cpath, ancestors, stack, asset=asset)
            if kid is not None:
                kids.append(kid)
        return kids

    def item(
        self,
        room: str,
        name: str,
        data: Any,
        path: str,
        ancestors: tuple[str, ...],
        stack: set[int],
        *,
        asset: bool = False,
    ) -> dict[str, Any] | None:
        key: tuple[str, ...] = ("item", room, *ancestors, name)
        self.paths[key] = path
        if not self.want(data, Mapping, path, "an object (an item)"):
            return None
        if id(data) in stack:
            self.err(
                f"content cycle: item {name!r} contains itself",
                path,
                text=name,
                expected="nested contents without cycles",
            )
            return None
        known = {"accessible", "kind"}
        out: dict[str, Any] = {"name": name}
        if asset:
            out["asset"] = True
        if "accessible" in data and self.want(
            data["accessible"], bool, f"{path}.accessible", "true or false"
        ):
            out["accessible"] = data["accessible"]
        akey = self.first(data, "item_affordance_keys")
        if akey is not None:
            known.add(akey)
            out["affordances"] = self.str_list(data[akey], f"{path}.{akey}")
        skey = self.first(data, "item_state_keys")
        if skey is not None:
            known.add(skey)
            st = self.states(data[skey], f"{path}.{skey}")
            if st is not None:
                out["states"] = st
        if "kind" in data and self.want(data["kind"], str, f"{path}.kind", "a string"):
            out["kind"] = data["kind"]
        rkey = self.first(data, "item_relation_keys")
        if rkey is not None:
            known.add(rkey)
            if self.want(data[rkey], str, f"{path}.{rkey}", "a string ('in' or 'on')"):
                out["relation"] = data[rkey].strip().lower()
        stack.add(id(data))
        kids: list[dict[str, Any]] = []
        for ckey in vocabulary().key_aliases("item_child_keys"):
            if ckey in data:
                known.add(ckey)
                kids += self.children(room, data[ckey], f"{path}.{ckey}", (*ancestors, name), stack)
        stack.discard(id(data))
        if kids:
            out["contents"] = kids
        attrs = self.attributes(data, known, path, "item")
        if attrs:
            out["attributes"] = attrs
        return out

    def human(self, data: Any, path: str, name: str | None) -> dict[str, Any] | None:
        if not self.want(data, Mapping, path, "an object with 'name' and 'position'"):
            return None
        h: dict[str, Any] = {}
        if name is None:
            if not self.want(data.get("name"), str, f"{path}.name", "a string"):
                return None
            name = data["name"]
        h["name"] = name
        pkey = self.first(data, "agent_position_keys") or "position"
        if not self.want(data.get(pkey), str, f"{path}.{pkey}", "a room name"):
            return None
        h["position"] = data[pkey]
        for key in ("state", "description"):
            if key in data and self.want(data[key], str, f"{path}.{key}", "a string"):
                h[key] = data[key]
        attrs = self.attributes(data, {"name", pkey, "state", "description"}, path, "human")
        if attrs:
            h["attributes"] = attrs
        self.paths[("human", name)] = f"{path}.{pkey}"
        return h

    def agent_state(self, st: Any, path: str) -> str | None:
        """The agent's state as canonical comma-separated words (string, list or object)."""
        words: list[str] = []
        if isinstance(st, Mapping):
            for aspect, value in st.items():
                if isinstance(value, bool):
                    value = "true" if value else "false"
                if not isinstance(value, (str, int, float)):
                    self.err(
                        f"expected a word or number for agent state {aspect!r}, got {_tname(value)}",
                        f"{path}.{aspect}",
                        expected="e.g. {'battery': 'full', 'hand': 'free'}",
                    )
                    continue
                canon = aspect_state(str(aspect), str(value))
                if canon is None:
                    self.unknown("agent state", f"{aspect}: {value}", f"{path}.{aspect}")
                    words.append(f"{aspect}-{value}")
                else:
                    words.append(canon)
        else:
            raw = self.str_list(st, path) if isinstance(st, list) else None
            if raw is None:
                if not self.want(st, str, path, "a string such as 'hand-free, battery-full'"):
                    return None
                raw = _split_states(st)
            for w in raw:
                canon, known = canonical_agent_state(w)
                if not known:
                    self.unknown("agent state", w, path)
                words.append(canon)
        return ", ".join(dict.fromkeys(words))


def _split_states(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def from_delta_dict(data: Any, *, file: str | None = None, name: str | None = None) -> SceneGraph:
    """Read the authors' nested-dictionary format, in any of its variants.

    Rooms hold ``items`` (with nested ``content``) and, in the building
    variant, ``assets`` (furniture) that hold ``items``, each with its
    ``relation`` to the asset (``"on"``, ``"in"``).  Key spellings and agent
    states are read through the scene vocabulary
    (:mod:`delta.scene.vocabulary`); keys the format does not define are kept
    as ``attributes`` and reported in the graph's ``warnings`` (and as a
    :class:`~delta.scene.SceneGraphWarning`), never refused.  Raises
    :class:`~delta.errors.SceneGraphError` with every real problem found
    (wrong types, unknown rooms), each with its key path
    (``rooms.kitchen.neighbor[1]``).
    """
    rd = _Reader(file)
    if not rd.want(data, Mapping, "<root>", "an object with a 'rooms' key"):
        raise SceneGraphError(diagnostics=rd.diags)
    if "rooms" not in data:
        rd.err("missing key 'rooms'", "rooms", expected="an object: room name -> room")
        raise SceneGraphError(diagnostics=rd.diags)
    scene_name = data.get("name", name or "scene")
    if not rd.want(scene_name, str, "name", "a string"):
        scene_name = "scene"
    out: dict[str, Any] = {"name": scene_name}
    top_attrs = rd.attributes(data, _TOP_KEYS, "", "scene")
    if top_attrs:
        out["attributes"] = top_attrs

    floor_of: dict[str, str] = {}
    floors: list[str] = []
    if "floors" in data and rd.want(data["floors"], list, "floors", "a list of floors"):
        for i, f in enumerate(data["floors"]):
            fpath = f"floors[{i}]"
            if isinstance(f, str):
                floors.append(f)
            elif rd.want(f, Mapping, fpath, "a floor name or {name, rooms}"):
                for k in f:
                    if k not in ("name", "rooms"):
                        rd.unknown("floor key", str(k), f"{fpath}.{k}", {"name", "rooms"})
                fname = f.get("name")
                if rd.want(fname, str, f"{fpath}.name", "a string"):
                    floors.append(fname)
                    for j, r in enumerate(rd.str_list(f.get("rooms", []), f"{fpath}.rooms")):
                        floor_of[r] = fname
                        rd.paths[("floorroom", r)] = f"{fpath}.rooms[{j}]"
    out["floors"] = floors

    rooms_out: list[dict[str, Any]] = []
    rooms = data["rooms"]
    if isinstance(rooms, list):
        # a list of rooms, each with its "name"
        named: dict[str, Any] = {}
        for i, r in enumerate(rooms):
            if rd.want(r, Mapping, f"rooms[{i}]", "a room object with a 'name'") and rd.want(
                r.get("name"), str, f"rooms[{i}].name", "a string"
            ):
                named[r["name"]] = {k: v for k, v in r.items() if k != "name"}
        rooms = named
    if rd.want(rooms, Mapping, "rooms", "an object: room name -> room"):
        for rname, rdata in rooms.items():
            rpath = f"rooms.{rname}"
            rd.paths[("room", rname)] = rpath
            if not rd.want(rdata, Mapping, rpath, "an object with 'items' and 'neighbor'"):
                continue
            room: dict[str, Any] = {"name": rname}
            known = {"floor", "state"}
            nkey = rd.first(rdata, "room_neighbor_keys")
            nb: list[str] = []
            if nkey is not None:
                known.add(nkey)
                nb = rd.str_list(rdata[nkey], f"{rpath}.{nkey}")
                for j in range(len(nb)):
                    rd.paths[("neighbor", rname, j)] = f"{rpath}.{nkey}[{j}]"
            room["neighbors"] = nb
            if "floor" in rdata:
                if rd.want(rdata["floor"], str, f"{rpath}.floor", "a floor name"):
                    room["floor"] = rdata["floor"]
                    if rname in floor_of and floor_of[rname] != rdata["floor"]:
                        rd.err(
                            f"room {rname!r} is on floor {rdata['floor']!r} but floors "
                            f"lists it on {floor_of[rname]!r}",
                            f"{rpath}.floor",
                            text=rdata["floor"],
                        )
                rd.paths[("floor", rname)] = f"{rpath}.floor"
            elif rname in floor_of:
                room["floor"] = floor_of[rname]
                rd.paths[("floor", rname)] = rd.paths[("floorroom", rname)]
            if "state" in rdata:
                st = rd.states(rdata["state"], f"{rpath}.state")
                if st is not None:
                    room["states"] = st
            kids: list[dict[str, Any]] = []
            for akey in vocabulary().key_aliases("room_asset_keys"):
                if akey in rdata:
                    known.add(akey)
                    kids += rd.children(
                        rname, rdata[akey], f"{rpath}.{akey}", (), set(), asset=True
                    )
            for ikey in vocabulary().key_aliases("room_item_keys"):
                if ikey in rdata:
                    known.add(ikey)
                    kids += rd.children(rname, rdata[ikey], f"{rpath}.{ikey}", (), set())
            room["items"] = kids
            attrs = rd.attributes(rdata, known, rpath, "room")
            if attrs:
                room["attributes"] = attrs
            rooms_out.append(room)
        known_rooms = set(rooms)
        for r, fl in floor_of.items():
            if r not in known_rooms:
                rd.err(
                    f"floor {fl!r} lists unknown room {r!r}",
                    rd.paths[("floorroom", r)],
                    text=r,
                    expected="the name of a room",
                )
    out["rooms"] = rooms_out

    if "agent" in data and data["agent"] is not None:
        ag = data["agent"]
        if rd.want(ag, Mapping, "agent", "an object with 'position' and 'state'"):
            agent: dict[str, Any] = {}
            pkey = rd.first(ag, "agent_position_keys")
            if pkey is None:
                rd.err(
                    "the agent has no 'position'",
                    "agent.position",
                    expected="a room name ('position', or 'location')",
                )
            elif rd.want(ag[pkey], str, f"agent.{pkey}", "a room name"):
                agent["position"] = ag[pkey]
            rd.paths[("agent",)] = f"agent.{pkey or 'position'}"
            if "state" in ag and ag["state"] is not None:
                astate = rd.agent_state(ag["state"], "agent.state")
                if astate:
                    agent["state"] = astate
            if "name" in ag and rd.want(ag["name"], str, "agent.name", "a string"):
                agent["name"] = ag["name"]
            if "holding" in ag:
                agent["holding"] = rd.str_list(ag["holding"], "agent.holding")
            attrs = rd.attributes(
                ag, {"state", "name", "holding", pkey or "position"}, "agent", "the agent"
            )
            if attrs:
                agent["attributes"] = attrs
            if "position" in agent:
                out["agent"] = agent

    hs: list[dict[str, Any]] = []
    if "human" in data and data["human"] is not None:
        raw = data["human"]
        if isinstance(raw, Mapping):
            hs += [h for h in [rd.human(raw, "human", None)] if h is not None]
        elif rd.want(raw, list, "human", "an object {name, position, state} or a list of them"):
            for i, hd in enumerate(raw):
                h = rd.human(hd, f"human[{i}]", None)
                if h is not None:
                    hs.append(h)
    if "humans" in data and rd.want(data["humans"], Mapping, "humans", "an object: name -> human"):
        for hname, hdata in data["humans"].items():
            h = rd.human(hdata, f"humans.{hname}", hname)
            if h is not None:
                hs.append(h)
    out["humans"] = hs

    if rd.diags:
        raise SceneGraphError(diagnostics=rd.diags)
    notes = rd.finish_notes()
    try:
        scene = SceneGraph.model_validate(out, context={"file": file, "paths": rd.paths})
    except ValidationError as exc:  # pragma: no cover - the reader checks types first
        raise _from_validation(exc, file) from None
    for note in notes:
        msg = f"{file}: {note}" if file else note
        scene.warnings.append(msg)
        warnings.warn(msg, SceneGraphWarning, stacklevel=2)
    return scene


# ---------------------------------------------------------------------- writing


def _with_attributes(d: dict[str, Any], attributes: Mapping[str, Any]) -> dict[str, Any]:
    for k, v in attributes.items():
        d.setdefault(k, v)
    return d


def _item_dict(item: Item, *, in_asset: bool = False) -> dict[str, Any]:
    d: dict[str, Any] = {
        "accessible": item.accessible,
        "affordance": list(item.affordances),
        "state": ", ".join(item.states),
    }
    if item.kind is not None:
        d["kind"] = item.kind
    if item.relation != "in" or in_asset:
        d["relation"] = item.relation
    if item.contents:
        key = "items" if item.asset else "content"
        d[key] = {c.name: _item_dict(c, in_asset=item.asset) for c in item.contents}
    return _with_attributes(d, item.attributes)


def to_delta_dict(scene: SceneGraph) -> dict[str, Any]:
    """The authors' nested-dictionary format; extension keys only where used.

    Assets go under the room's ``assets`` (their items under ``items``, each
    with its ``relation``), other items under ``items``; attributes are
    written back as the keys they were read from.
    """
    out: dict[str, Any] = {"name": scene.name}
    if scene.floors:
        out["floors"] = list(scene.floors)
    rooms: dict[str, Any] = {}
    for r in scene.rooms:
        rd: dict[str, Any] = {
            "items": {it.name: _item_dict(it) for it in r.items if not it.asset},
            "neighbor": list(r.neighbors),
        }
        assets = {it.name: _item_dict(it) for it in r.items if it.asset}
        if assets:
            rd["assets"] = assets
        if r.floor is not None:
            rd["floor"] = r.floor
        if r.states:
            rd["state"] = ", ".join(r.states)
        rooms[r.name] = _with_attributes(rd, r.attributes)
    out["rooms"] = rooms
    if scene.agent is not None:
        a = scene.agent
        ad: dict[str, Any] = {"position": a.position}
        if a.state is not None:
            ad["state"] = a.state
        if a.name != "robot":
            ad["name"] = a.name
        if a.holding:
            ad["holding"] = list(a.holding)
        out["agent"] = _with_attributes(ad, a.attributes)
    if scene.humans:
        hs = []
        for h in scene.humans:
            hd: dict[str, Any] = {"name": h.name, "position": h.position}
            if h.state is not None:
                hd["state"] = h.state
            if h.description is not None:
                hd["description"] = h.description
            hs.append(_with_attributes(hd, h.attributes))
        out["human"] = hs[0] if len(hs) == 1 else hs
    return _with_attributes(out, scene.attributes)


def dumps_scene(scene: SceneGraph, *, fmt: Literal["delta", "authors"] = "delta") -> str:
    """Serialise to JSON text in our format (``"delta"``) or the authors' (``"authors"``)."""
    if fmt == "authors":
        return json.dumps(to_delta_dict(scene), indent=2) + "\n"
    return scene.model_dump_json(indent=2) + "\n"


def save_scene(
    scene: SceneGraph, path: str | Path, *, fmt: Literal["delta", "authors"] = "delta"
) -> Path:
    """Write ``scene`` to ``path`` (see :func:`dumps_scene`); returns the path."""
    p = Path(path)
    p.write_text(dumps_scene(scene, fmt=fmt), encoding="utf-8")
    return p


_BARE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


def _atom(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v if _BARE.match(v) else json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_atom(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_atom(k)}: {_atom(x)}" for k, x in v.items()) + "}"
    return json.dumps(v)


def _prompt_item(item: Item) -> dict[str, Any]:
    d: dict[str, Any] = {}
    if item.kind is not None and item.kind != item.name:
        d["kind"] = item.kind
    d["accessible"] = item.accessible
    d["affordance"] = list(item.affordances)
    d["state"] = ", ".join(item.states)
    for k, v in item.attributes.items():
        d.setdefault(k, v)
    for rel in dict.fromkeys(c.relation for c in item.contents):
        key = "content" if rel == "in" else f"content_{rel}"
        d[key] = {c.name: _prompt_item(c) for c in item.contents if c.relation == rel}
    return d


def to_prompt_text(scene: SceneGraph, *, hidden: frozenset[str] | set[str] | None = None) -> str:
    """The compact nested-dictionary text shown to the LLM.

    One line per room: ``room: {items: {...}, neighbor: [...]}``; rooms in
    ``hidden`` show their neighbours and the number of hidden items only
    (the collapsed view).
    """
    lines = [f"name: {_atom(scene.name)}"]
    by_floor = bool(scene.floors)
    lines.append("rooms:")
    for r in scene.rooms:
        body: dict[str, Any] = {}
        if by_floor and r.floor is not None:
            body["floor"] = r.floor
        if hidden is not None and r.name in hidden:
            n = sum(1 for _ in r.walk())
            if n:
                body["items"] = f"<{n} hidden>"
        else:
            body["items"] = {it.name: _prompt_item(it) for it in r.items}
        if r.states:
            body["state"] = ", ".join(r.states)
        body["neighbor"] = list(r.neighbors)
        lines.append(f"  {_atom(r.name)}: {_atom(body)}")
    if scene.agent is not None:
        a = scene.agent
        ad: dict[str, Any] = {"name": a.name, "position": a.position}
        if a.state is not None:
            ad["state"] = a.state
        if a.holding:
            ad["holding"] = list(a.holding)
        lines.append(f"agent: {_atom(ad)}")
    if scene.humans:
        hs = {
            h.name: {"position": h.position} | ({"state": h.state} if h.state else {})
            for h in scene.humans
        }
        lines.append(f"humans: {_atom(hs)}")
    return "\n".join(lines) + "\n"
