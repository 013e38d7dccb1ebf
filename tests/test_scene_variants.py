"""Every variant of the authors' scene format loads without loss.

The shared release has three house scenes (rooms with items); the other
variants are scenes written for these tests: the office-building variant
(rooms with assets holding items, each with its relation to the asset),
agent states in other vocabularies, rooms as a list, and unknown keys at
every level, which are kept as attributes and reported, never refused.
"""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path
from typing import Any

import pytest
from conftest import REFERENCE, require_shared

from delta.cli import main
from delta.pddl.model import Atom
from delta.pddl.parser import parse_domain
from delta.scene import AttributeMapping, SceneGraphWarning, compile_problem, load_scene
from delta.scene.compile import compile_facts
from delta.scene.io import to_delta_dict
from delta.scene.vocabulary import canonical_agent_state, implied_agent_states

BUILDING = Path(__file__).parent / "scenes" / "office_building.json"
MINI = Path(__file__).parent / "data" / "release_mini"


def _quiet(source: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scene(source)


def test_the_authors_house_scenes_load_without_warnings() -> None:
    ref = require_shared(REFERENCE)
    for name in ("allensville", "kemblesville", "parole"):
        with warnings.catch_warnings():
            warnings.simplefilter("error", SceneGraphWarning)
            scene = load_scene(ref / "scenes" / f"{name}.json")
        assert scene.name == name and scene.rooms and scene.agent is not None
        assert scene.agent.states == ["hand-free", "battery-full"]


def test_the_building_variant_keeps_assets_relations_and_attributes() -> None:
    with pytest.warns(SceneGraphWarning) as caught:
        scene = load_scene(BUILDING)
    messages = [str(w.message) for w in caught]
    for key in ("'building'", "'lighting'", "'expiry'", "'color'"):
        assert any(key in m and "kept as an attribute" in m for m in messages), key
    assert scene.floors == ["floor_1", "floor_2"]
    assert scene.floor_of("office_201") == "floor_2"
    desk = scene.item("desk_201")
    assert desk.asset and [c.name for c in desk.contents] == ["laptop", "stapler"]
    assert {c.relation for c in desk.contents} == {"on"}
    fridge = scene.item("fridge")
    assert fridge.asset and fridge.states == ["closed"] and fridge.contents[0].relation == "in"
    assert scene.locate("milk").containers == ("fridge",)
    assert scene.item("milk").attributes == {"expiry": "2026-12-30"}
    assert scene.item("coffee_mug").attributes == {"color": "blue"}
    assert scene.room("lobby").attributes == {"lighting": "dim"}
    assert scene.attributes == {"building": "Robotics Institute, block C"}
    assert not scene.item("rubbish_bin").asset
    # the agent: 'location' for its room, a state that says nothing about the hand
    assert scene.agent is not None and scene.agent.position == "lobby"
    assert scene.agent.states == ["battery-full", "hand-free"]
    assert len(scene.warnings) == len(messages)


def test_the_building_variant_round_trips_in_the_authors_format() -> None:
    scene = _quiet(BUILDING)
    data = to_delta_dict(scene)
    assert set(data["rooms"]["office_201"]["assets"]) == {"desk_201", "cabinet_201"}
    laptop = data["rooms"]["office_201"]["assets"]["desk_201"]["items"]["laptop"]
    assert laptop["relation"] == "on"
    assert data["rooms"]["kitchen"]["assets"]["counter"]["items"]["coffee_mug"]["color"] == "blue"
    assert data["building"] == "Robotics Institute, block C"
    again = _quiet(data)
    assert again == scene
    # our own format keeps everything too
    assert load_scene(scene.to_json()) == scene


def test_relations_become_facts_where_the_domain_has_a_predicate() -> None:
    scene = _quiet(BUILDING)
    domain = parse_domain(MINI / "domains" / "fetch_domain.pddl")  # item_on, no item_in
    mapping = AttributeMapping(
        contents={"on": "item_on", "in": "item_in"},
        affordances={"pick": "item_pickable"},
        agent_states={"hand-free": "agent_free"},
    )
    with pytest.warns(SceneGraphWarning, match=r"relation 'in'.*milk, folder placed in"):
        facts = set(compile_facts(scene, mapping, domain))
    assert Atom("item_on", ("laptop", "desk_201")) in facts
    assert Atom("item_on", ("visitor_badge", "reception_desk")) in facts
    assert Atom("item_at", ("laptop", "office_201")) not in facts
    # no item_in in this domain: the milk is where its fridge is, and the relation stays
    assert Atom("item_at", ("milk", "kitchen")) in facts
    assert scene.item("milk").relation == "in"
    # the hand-free default
    assert Atom("agent_free", ("robot",)) in facts


@pytest.mark.parametrize(
    ("state", "expected"),
    [
        ("battery-full", ["battery-full", "hand-free"]),
        ("hand-free", ["hand-free", "battery-full"]),
        ("free, battery_low", ["hand-free", "battery-low"]),
        (["Hand_Free", "charged"], ["hand-free", "battery-full"]),
        ({"battery": "low", "hand": "free"}, ["battery-low", "hand-free"]),
        ({"hand": "occupied"}, ["loaded", "battery-full"]),
        ("loaded", ["loaded", "battery-full"]),
    ],
)
def test_agent_states_in_any_vocabulary(state: Any, expected: list[str]) -> None:
    scene = _quiet({"rooms": {"a": {}}, "agent": {"position": "a", "state": state}})
    assert scene.agent is not None and scene.agent.states == expected


def test_an_agent_holding_something_is_loaded_by_default() -> None:
    scene = _quiet(
        {"rooms": {"a": {"items": {"cup": {}}}}, "agent": {"position": "a", "holding": ["cup"]}}
    )
    assert scene.agent is not None and scene.agent.states == ["loaded", "battery-full"]
    assert implied_agent_states([], holding=False) == ["hand-free", "battery-full"]


def test_unknown_agent_state_words_are_kept_and_reported() -> None:
    with pytest.warns(SceneGraphWarning, match=r"agent state 'dizzy' is not in the scene vocab"):
        scene = load_scene({"rooms": {"a": {}}, "agent": {"room": "a", "state": "dizzy, free"}})
    assert scene.agent is not None and scene.agent.states == ["dizzy", "hand-free", "battery-full"]
    assert canonical_agent_state("Empty_Handed") == ("hand-free", True)
    assert canonical_agent_state("dizzy") == ("dizzy", False)


def test_unknown_keys_at_every_level_become_attributes() -> None:
    data = {
        "name": "s",
        "season": "winter",
        "rooms": {
            "a": {
                "items": {"box": {"weight_kg": 2, "content": {"pen": {"ink": "blue"}}}},
                "neighbor": ["b"],
                "area_m2": 12,
            },
            "b": {"neighbors": ["a"]},
        },
        "agent": {"position": "a", "model": "tiago"},
        "human": {"name": "ann", "position": "b", "mood": "busy"},
    }
    with pytest.warns(SceneGraphWarning) as caught:
        scene = load_scene(copy.deepcopy(data))
    assert len(caught) == 6
    assert scene.attributes == {"season": "winter"}
    assert scene.room("a").attributes == {"area_m2": 12}
    assert scene.item("box").attributes == {"weight_kg": 2}
    assert scene.item("pen").attributes == {"ink": "blue"}
    assert scene.agent is not None and scene.agent.attributes == {"model": "tiago"}
    assert scene.humans[0].attributes == {"mood": "busy"}
    assert scene.room("b").neighbors == ["a"]  # 'neighbors' is a spelling of 'neighbor'
    assert _quiet(to_delta_dict(scene)) == scene


def test_rooms_given_as_a_list() -> None:
    scene = _quiet(
        {
            "rooms": [
                {"name": "a", "items": {"cup": {}}, "neighbor": ["b"]},
                {"name": "b", "neighbor": ["a"]},
            ],
            "agent": {"position": "b"},
        }
    )
    assert scene.room_names() == ["a", "b"] and scene.item_names() == ["cup"]


def test_wrong_types_are_still_errors_with_paths() -> None:
    from delta.errors import SceneGraphError

    with pytest.raises(SceneGraphError) as info:
        load_scene({"rooms": {"a": {"assets": {"desk": {"items": {"pen": {"relation": 3}}}}}}})
    d = info.value.first
    assert d is not None and d.path == "rooms.a.assets.desk.items.pen.relation"


def test_a_builtin_task_plans_on_a_scene_that_says_only_battery_full(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The hand-free default: such a scene used to make every built-in task unsolvable."""
    from delta.datasets import DATA_DIR

    data = json.loads((DATA_DIR / "scenes" / "ashgrove.json").read_text())
    data["agent"]["state"] = "battery-full"
    path = tmp_path / "ashgrove_battery.json"
    path.write_text(json.dumps(data))
    code = main(["run", "--scene", str(path), "--task", "laundry", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["valid"] is True and out["status"] == "success"


def test_compile_problem_with_the_vocabulary_keeps_builtin_results() -> None:
    """Built-in scenes say 'hand-free' explicitly: the defaults change nothing there."""
    from delta.datasets import load

    inst = load(scene="cloverdale", task="pc")
    problem = compile_problem(inst.pruned_scene(), inst.domain, inst.goal, inst.mapping)
    assert Atom("agent_free", ("robot",)) in problem.init
