"""Scene graphs: loading the reference scenes, both formats, validation, queries, views."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import networkx as nx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from delta.errors import SceneGraphError
from delta.scene import (
    Agent,
    Human,
    Item,
    Room,
    SceneGraph,
    SceneGraphWarning,
    default_kind,
    dumps_scene,
    from_delta_dict,
    load_scene,
    loads_scene,
    save_scene,
    to_dot,
)
from delta.scene.render import SceneRenderError, render

SCENES = ["allensville", "kemblesville", "parole"]


def _raw_counts(data: dict[str, Any]) -> tuple[int, int, dict[str, int]]:
    """Rooms, items (nested too) and items per room, straight from the raw JSON."""

    def count(items: dict[str, Any]) -> int:
        return sum(1 + count(v.get("content", {})) for v in items.values())

    per_room = {r: count(v["items"]) for r, v in data["rooms"].items()}
    return len(data["rooms"]), sum(per_room.values()), per_room


@pytest.mark.parametrize("name", SCENES)
def test_reference_scenes_load_with_their_counts(reference_dir: Path, name: str) -> None:
    path = reference_dir / "scenes" / f"{name}.json"
    raw = json.loads(path.read_text())
    n_rooms, n_items, per_room = _raw_counts(raw)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneGraphWarning)
        scene = load_scene(path)
    assert scene.name == raw["name"]
    assert len(scene.rooms) == n_rooms
    assert len(scene.item_names()) == n_items
    assert {r: len(scene.items_in(r)) for r in scene.room_names()} == per_room
    assert scene.agent is not None and scene.agent.position == raw["agent"]["position"]
    assert scene.warnings == []


@pytest.mark.parametrize("name", SCENES)
def test_reference_scenes_round_trip(reference_dir: Path, name: str, tmp_path: Path) -> None:
    path = reference_dir / "scenes" / f"{name}.json"
    raw = json.loads(path.read_text())
    scene = load_scene(path)
    # The authors' format is written back exactly (no extension keys are added).
    assert scene.to_delta_dict() == raw
    assert from_delta_dict(scene.to_delta_dict()) == scene
    ours = save_scene(scene, tmp_path / "ours.json")
    assert json.loads(ours.read_text())["format"] == "delta-scene"
    assert load_scene(ours) == scene
    authors = save_scene(scene, tmp_path / "authors.json", fmt="authors")
    assert load_scene(authors) == scene
    assert SceneGraph.model_validate_json(scene.model_dump_json()) == scene


def test_parole_human_and_nested_contents(reference_dir: Path) -> None:
    scene = load_scene(reference_dir / "scenes" / "parole.json")
    assert [h.name for h in scene.humans] == ["Tom"]
    assert scene.humans[0].position == "bedroom"
    loc = scene.locate("book")
    assert loc.room == "bedroom" and loc.containers == ("shelf",)
    assert scene.item("shelf").contents[0].name == "book"
    assert "book" in [i.name for i in scene.items_in("bedroom")]
    assert "book" not in [i.name for i in scene.items_in("bedroom", nested=False)]
    assert scene.item("oven").states == ["closed", "off"]


# ---------------------------------------------------------------------- queries


def _house() -> SceneGraph:
    return load_scene(
        {
            "name": "house",
            "floors": [{"name": "ground", "rooms": ["hall", "kitchen"]}, "upstairs"],
            "rooms": {
                "hall": {"items": {}, "neighbor": ["kitchen", "stairs"]},
                "kitchen": {
                    "items": {
                        "cupboard": {
                            "accessible": True,
                            "affordance": ["open"],
                            "state": "closed",
                            "content": {
                                "box": {
                                    "accessible": True,
                                    "affordance": [],
                                    "state": "",
                                    "content": {"plate_1": {"kind": "plate"}},
                                }
                            },
                        },
                        "table": {"content": {"cup_2": {"relation": "on", "affordance": ["pick"]}}},
                    },
                    "neighbor": ["hall"],
                },
                "stairs": {"items": {}, "neighbor": ["hall", "bedroom"], "floor": "upstairs"},
                "bedroom": {
                    "items": {"bed": {"accessible": False}},
                    "neighbor": ["stairs"],
                    "floor": "upstairs",
                },
            },
            "agent": {"position": "bedroom", "state": "hand-free", "name": "spot"},
            "humans": {"ann": {"position": "kitchen"}},
        }
    )


def test_queries() -> None:
    s = _house()
    assert s.floors == ["ground", "upstairs"]
    assert s.floor_of("kitchen") == "ground" and s.rooms_on("upstairs") == ["stairs", "bedroom"]
    assert s.locate("plate_1").containers == ("cupboard", "box")
    assert s.item("cup_2").relation == "on"
    assert s.path("bedroom", "kitchen") == ["bedroom", "stairs", "hall", "kitchen"]
    assert s.distance("bedroom", "kitchen") == 3
    assert s.distances("hall") == {"hall": 0, "kitchen": 1, "stairs": 1, "bedroom": 2}
    assert s.item("plate_1").category == "plate" and s.item("cup_2").category == "cup"
    assert default_kind("sink_12") == "sink" and default_kind("mop") == "mop"
    with pytest.raises(SceneGraphError, match="did you mean 'kitchen'"):
        s.room("kitchn")
    with pytest.raises(SceneGraphError, match="unknown item"):
        s.locate("nothing")


def test_networkx_view() -> None:
    s = _house()
    g = s.graph()
    assert isinstance(g, nx.Graph)
    assert g.nodes["kitchen"]["type"] == "room" and g.nodes["box"]["type"] == "item"
    assert g.edges["box", "plate_1"]["relation"] == "in"
    assert g.edges["table", "cup_2"]["relation"] == "on"
    assert g.edges["kitchen", "cupboard"]["relation"] == "contains"
    assert g.nodes["bedroom"]["agents"] == ["spot"] and g.nodes["kitchen"]["humans"] == ["ann"]
    rooms = s.graph(items=False)
    assert set(rooms.nodes) == set(s.room_names())
    assert nx.shortest_path_length(rooms, "bedroom", "kitchen") == s.distance("bedroom", "kitchen")


def test_unreachable_room() -> None:
    s = load_scene({"rooms": {"a": {"neighbor": []}, "b": {"neighbor": []}}})
    with pytest.raises(SceneGraphError, match="cannot be reached"):
        s.path("a", "b")


def test_prompt_text_and_dot() -> None:
    s = _house()
    text = s.to_prompt_text()
    assert "kitchen: {floor: ground, items: {cupboard:" in text
    assert "content: {box:" in text and "content_on: {cup_2:" in text
    assert "agent: {name: spot, position: bedroom, state: hand-free}" in text
    dot = to_dot(s)
    assert dot.startswith('graph "house" {') and dot.rstrip().endswith("}")
    assert '"hall" -- "kitchen";' in dot and '"kitchen" -- "hall";' not in dot
    assert '"table" -- "cup_2" [style=dashed, label="on"];' in dot
    assert s.to_dot() == dot


def test_render(tmp_path: Path) -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        with pytest.raises(SceneRenderError, match=r"delta-planning\[plot\]"):
            render(_house(), tmp_path / "house.png")
    else:
        out = render(_house(), tmp_path / "house.png")
        assert out.stat().st_size > 0


# ---------------------------------------------------------------------- validation


def _write(tmp_path: Path, data: Any) -> Path:
    p = tmp_path / "scene.json"
    p.write_text(data if isinstance(data, str) else json.dumps(data, indent=2))
    return p


def _error(tmp_path: Path, data: Any) -> SceneGraphError:
    path = _write(tmp_path, data)
    with pytest.raises(SceneGraphError) as info:
        load_scene(path)
    assert info.value.file == str(path)
    assert all(d.file == str(path) for d in info.value.diagnostics)
    return info.value


def test_bad_json(tmp_path: Path) -> None:
    err = _error(tmp_path, '{\n  "rooms": {\n    "a": {"items": {},}\n  }\n}\n')
    assert err.line == 3 and err.column is not None and err.column > 20
    assert err.first is not None and err.first.text is not None and '"items"' in err.first.text


def test_missing_rooms_key(tmp_path: Path) -> None:
    err = _error(tmp_path, {"name": "x", "agent": {"position": "a"}})
    assert err.first is not None and err.first.path == "rooms"
    ours = _error(tmp_path, {"format": "delta-scene", "name": "x"})
    assert ours.first is not None and ours.first.path == "rooms"


def test_neighbour_to_nowhere(tmp_path: Path) -> None:
    err = _error(
        tmp_path,
        {
            "rooms": {
                "kitchen": {"items": {}, "neighbor": ["hall", "attic"]},
                "hall": {"neighbor": ["kitchen"]},
            }
        },
    )
    assert err.first is not None and err.first.path == "rooms.kitchen.neighbor[1]"
    assert "attic" in str(err)


def test_item_in_two_rooms(tmp_path: Path) -> None:
    err = _error(
        tmp_path,
        {
            "rooms": {
                "a": {"items": {"cup": {}}, "neighbor": ["b"]},
                "b": {"items": {"box": {"content": {"cup": {}}}}, "neighbor": ["a"]},
            }
        },
    )
    assert err.first is not None and err.first.path == "rooms.b.items.box.content.cup"
    assert "rooms.a.items.cup" in err.first.message


def test_content_cycle(tmp_path: Path) -> None:
    err = _error(
        tmp_path,
        {"rooms": {"a": {"items": {"box": {"content": {"bag": {"content": {"box": {}}}}}}}}},
    )
    assert err.first is not None and err.first.path == "rooms.a.items.box.content.bag.content.box"
    assert "cycle" in err.first.message
    # A real cycle through shared dictionaries (only possible in Python data) is caught too.
    box: dict[str, Any] = {}
    box["content"] = {"lid": box}
    with pytest.raises(SceneGraphError, match="cycle"):
        load_scene({"rooms": {"a": {"items": {"box": box}}}})
    # And in our own format, by name.
    inner = Item(name="bag", contents=[Item(name="box")])
    with pytest.raises(SceneGraphError, match="cycle"):
        SceneGraph(name="x", rooms=[Room(name="a", items=[Item(name="box", contents=[inner])])])


def test_agent_in_unknown_room(tmp_path: Path) -> None:
    err = _error(tmp_path, {"rooms": {"a": {}}, "agent": {"position": "b"}})
    assert err.first is not None and err.first.path == "agent.position"
    err = _error(tmp_path, {"rooms": {"a": {}}, "agent": {"state": "free"}})
    assert err.first is not None and err.first.path == "agent.position"


def test_wrong_value_types(tmp_path: Path) -> None:
    err = _error(
        tmp_path,
        {
            "rooms": {
                "a": {
                    "items": {"x": {"accessible": "yes", "affordance": "pick", "state": 3}},
                    "neighbor": "b",
                }
            }
        },
    )
    paths = {d.path for d in err.diagnostics}
    assert paths == {
        "rooms.a.neighbor",
        "rooms.a.items.x.accessible",
        "rooms.a.items.x.affordance",
        "rooms.a.items.x.state",
    }
    # an unknown key is kept and reported, never refused (with a hint for a typo)
    with pytest.warns(
        SceneGraphWarning, match=r"'itemz' \(did you mean 'items'\?\) \(at rooms.a.itemz\)"
    ):
        typo = load_scene({"rooms": {"a": {"itemz": {"x": {}}}}})
    assert typo.rooms[0].attributes == {"itemz": {"x": {}}} and typo.rooms[0].items == []
    err = _error(
        tmp_path, {"format": "delta-scene", "name": "x", "rooms": [{"name": "a", "neighbors": "b"}]}
    )
    assert err.first is not None and err.first.path == "rooms[0].neighbors"
    err = _error(tmp_path, [1, 2])
    assert err.first is not None and err.first.path == "<root>"


def test_own_format_cross_references(tmp_path: Path) -> None:
    err = _error(
        tmp_path,
        {"format": "delta-scene", "name": "x", "rooms": [{"name": "a", "neighbors": ["b"]}]},
    )
    assert err.first is not None and err.first.path == "rooms[0].neighbors[0]"


def test_one_sided_neighbours_are_repaired_with_a_warning(tmp_path: Path) -> None:
    path = _write(tmp_path, {"rooms": {"a": {"neighbor": ["b"]}, "b": {"neighbor": []}}})
    with pytest.warns(SceneGraphWarning, match="did not list 'a'"):
        scene = load_scene(path)
    assert scene.adjacency() == {"a": ["b"], "b": ["a"]}
    assert len(scene.warnings) == 1 and str(path) in scene.warnings[0]


def test_other_cross_reference_errors() -> None:
    with pytest.raises(SceneGraphError, match="same name as a room"):
        load_scene({"rooms": {"a": {"items": {"a": {}}}}})
    with pytest.raises(SceneGraphError, match="unknown floor"):
        load_scene({"floors": ["g"], "rooms": {"a": {"floor": "h"}}})
    with pytest.raises(SceneGraphError, match="lists unknown room"):
        load_scene({"floors": [{"name": "g", "rooms": ["zz"]}], "rooms": {"a": {}}})
    with pytest.raises(SceneGraphError, match="holds unknown item"):
        load_scene({"rooms": {"a": {}}, "agent": {"position": "a", "holding": ["cup"]}})
    with pytest.raises(SceneGraphError, match="human 'bo' is in unknown room"):
        load_scene({"rooms": {"a": {}}, "human": {"name": "bo", "position": "q", "state": ""}})
    with pytest.raises(SceneGraphError, match="itself as a neighbour"):
        load_scene({"rooms": {"a": {"neighbor": ["a"]}}})
    with pytest.raises(SceneGraphError, match="cannot read"):
        load_scene(Path("/nonexistent/scene.json"))


def test_json_text_and_dict_sources() -> None:
    s = _house()
    assert loads_scene(dumps_scene(s)) == s
    assert load_scene(dumps_scene(s, fmt="authors")) == s
    assert load_scene(s.to_delta_dict()) == s
    assert load_scene(json.loads(s.to_json())) == s


# ---------------------------------------------------------------------- hypothesis

_names = st.from_regex(r"[a-z][a-z0-9_]{0,7}", fullmatch=True)
_words = st.lists(st.from_regex(r"[a-z][a-z_]{0,6}", fullmatch=True), max_size=3)


@st.composite
def scene_graphs(draw: st.DrawFn) -> SceneGraph:
    """Random valid scene graphs (symmetric neighbours, unique names, nested contents)."""
    names = draw(st.lists(_names, min_size=1, max_size=30, unique=True))
    n_rooms = draw(st.integers(1, min(6, len(names))))
    room_names, item_names = names[:n_rooms], names[n_rooms:]
    edges = draw(
        st.sets(st.tuples(st.sampled_from(room_names), st.sampled_from(room_names)), max_size=8)
    )
    adj: dict[str, list[str]] = {r: [] for r in room_names}
    for a, b in edges:
        if a != b and b not in adj[a]:
            adj[a].append(b)
            adj[b].append(a)
    floors = draw(st.sampled_from([[], ["ground"], ["ground", "first"]]))

    def make_item(name: str, kids: list[Item]) -> Item:
        return Item(
            name=name,
            kind=draw(st.none() | _names),
            accessible=draw(st.booleans()),
            affordances=draw(_words),
            states=draw(_words),
            relation=draw(st.sampled_from(["in", "on"])),
            contents=kids,
        )

    rooms_items: dict[str, list[Item]] = {r: [] for r in room_names}
    pool = list(item_names)
    while pool:
        name = pool.pop()
        n_kids = draw(st.integers(0, min(2, len(pool))))
        kids = [make_item(pool.pop(), []) for _ in range(n_kids)]
        rooms_items[draw(st.sampled_from(room_names))].append(make_item(name, kids))
    rooms = [
        Room(
            name=r,
            floor=draw(st.sampled_from(floors)) if floors else None,
            neighbors=adj[r],
            items=rooms_items[r],
            states=draw(_words),
        )
        for r in room_names
    ]
    agent = draw(
        st.none()
        | st.builds(
            Agent,
            name=st.just("agent_x"),
            position=st.sampled_from(room_names),
            state=st.none() | st.sampled_from(["hand-free", "loaded"]),
        )
    )
    humans = draw(
        st.lists(
            st.builds(
                Human, name=st.sampled_from(["tom", "ann"]), position=st.sampled_from(room_names)
            ),
            max_size=2,
            unique_by=lambda h: h.name,
        )
    )
    return SceneGraph(name=draw(_names), floors=floors, rooms=rooms, agent=agent, humans=humans)


@settings(max_examples=60, deadline=None)
@given(scene_graphs())
def test_random_scenes_round_trip(scene: SceneGraph) -> None:
    assert scene.warnings == []
    assert loads_scene(scene.model_dump_json()) == scene
    assert from_delta_dict(json.loads(json.dumps(scene.to_delta_dict()))) == scene
    assert load_scene(dumps_scene(scene, fmt="authors")) == scene
    assert len(scene.graph().nodes) == len(scene.rooms) + len(scene.item_names())


def test_repair_does_not_touch_shared_rooms() -> None:
    a = Room(name="a", neighbors=["b", "b"])
    b = Room(name="b")
    with pytest.warns(SceneGraphWarning):
        scene = SceneGraph(name="x", rooms=[a, b])
    assert scene.adjacency() == {"a": ["b"], "b": ["a"]}
    assert a.neighbors == ["b", "b"] and b.neighbors == []


def test_load_from_package_resource() -> None:
    from importlib.resources import files

    scenes = files("delta.datasets") / "data" / "scenes"
    if not scenes.is_dir():
        pytest.skip("no built-in scenes yet")
    for res in scenes.iterdir():
        if res.name.endswith(".json"):
            scene = load_scene(res)
            assert scene.rooms and scene.name
            assert load_scene(scene.to_json()) == scene
