"""Pruning, the collapsed (SayPlan) view and token counts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from delta.errors import SceneGraphError
from delta.scene import SceneGraph, connecting_rooms, count_tokens, load_scene, prune_report
from delta.scene.prune import _approx_tokens

TASKS = ["clean", "dining", "laundry", "office", "pc"]


def _task(reference_dir: Path, task: str) -> tuple[list[str], list[str]]:
    data = json.loads((reference_dir / "tasks" / f"{task}.json").read_text())
    scenes = [s for s in data["scene"] if (reference_dir / "scenes" / f"{s}.json").exists()]
    return data["item_keep"], scenes


def _containers_needed(scene: SceneGraph, keep: list[str]) -> set[str]:
    return {c for name in keep for c in scene.locate(name).containers}


@pytest.mark.parametrize("task", TASKS)
def test_prune_reference_tasks(reference_dir: Path, task: str) -> None:
    keep, scenes = _task(reference_dir, task)
    for name in scenes:
        scene = load_scene(reference_dir / "scenes" / f"{name}.json")
        present = [k for k in keep if k in scene.item_names()]
        if len(present) < len(keep):
            continue  # e.g. laundry items are not in every scene
        pruned = scene.prune(keep)
        assert set(pruned.item_names()) == set(keep) | _containers_needed(scene, keep)
        assert pruned.room_names() == scene.room_names()
        assert pruned.adjacency() == scene.adjacency()
        assert pruned.agent == scene.agent and pruned.humans == scene.humans
        for it in keep:
            assert pruned.locate(it) == scene.locate(it)
            kept, orig = pruned.item(it), scene.item(it)
            assert (kept.affordances, kept.states, kept.accessible) == (
                orig.affordances,
                orig.states,
                orig.accessible,
            )
        report = prune_report(scene, pruned)
        assert report.tokens_after < report.tokens_before
        assert report.items_after == len(pruned.item_names()) < report.items_before
        assert 0 < report.token_ratio < 1
        assert report.to_dict()["rooms"] == len(scene.rooms)


def test_prune_keeps_containers_but_not_their_other_contents() -> None:
    scene = load_scene(
        {
            "rooms": {
                "a": {
                    "items": {
                        "shelf": {
                            "content": {"book": {}, "box": {"content": {"pen": {}, "clip": {}}}}
                        },
                        "lamp": {},
                    },
                    "neighbor": [],
                }
            }
        }
    )
    pruned = scene.prune(["pen"])
    assert pruned.item_names() == ["shelf", "box", "pen"]
    assert pruned.locate("pen").containers == ("shelf", "box")
    assert scene.item_names() == ["shelf", "book", "box", "pen", "clip", "lamp"]  # unchanged
    assert scene.prune(["shelf"]).item_names() == ["shelf"]
    assert scene.prune([]).item_names() == []


def test_prune_unknown_names_are_listed_with_suggestions() -> None:
    scene = load_scene({"rooms": {"a": {"items": {"sink_1": {}, "mop": {}}}}})
    with pytest.raises(SceneGraphError) as info:
        scene.prune(["mop", "sink1", "zebra"])
    msgs = [d.message for d in info.value.diagnostics]
    assert len(msgs) == 2
    assert "'sink1'" in msgs[0] and "did you mean 'sink_1'" in msgs[0]
    assert "'zebra'" in msgs[1]


def test_prune_keeps_held_items() -> None:
    scene = load_scene(
        {
            "rooms": {"a": {"items": {"cup": {}, "mop": {}}}},
            "agent": {"position": "a", "holding": ["cup"]},
        }
    )
    assert scene.prune(["mop"]).item_names() == ["cup", "mop"]


def test_collapse_expand_contract(reference_dir: Path) -> None:
    scene = load_scene(reference_dir / "scenes" / "allensville.json")
    view = scene.collapse()
    assert view.expanded == frozenset() and view.hidden == frozenset(scene.room_names())
    assert view.visible_items() == []
    collapsed = view.to_scene()
    assert collapsed.item_names() == [] and collapsed.adjacency() == scene.adjacency()
    kitchen = view.expand("kitchen")
    assert kitchen.expanded == {"kitchen"} and view.expanded == frozenset()  # views are immutable
    assert set(kitchen.visible_items()) == {i.name for i in scene.items_in("kitchen")}
    assert kitchen.to_scene().items_in("kitchen") == scene.items_in("kitchen")
    both = kitchen.expand("bedroom_1")
    assert set(both.to_scene().item_names()) == {
        i.name for r in ("kitchen", "bedroom_1") for i in scene.items_in(r)
    }
    back = both.contract("kitchen")
    assert back.expanded == {"bedroom_1"}
    assert back.contract("bedroom_1").to_scene() == collapsed
    with pytest.raises(SceneGraphError):
        view.expand("garage")
    # Prompt text: hidden rooms show only their neighbours and an item count.
    t_collapsed = count_tokens(view.to_prompt_text(), method="approx")
    t_kitchen = count_tokens(kitchen.to_prompt_text(), method="approx")
    t_full = count_tokens(scene.to_prompt_text(), method="approx")
    assert t_collapsed < t_kitchen < t_full
    assert "kitchen: {items: {" in kitchen.to_prompt_text()
    assert "kitchen: {items: {" not in view.to_prompt_text()
    assert "hidden" in view.to_prompt_text()


def test_approximate_token_count() -> None:
    assert _approx_tokens("") == 0
    assert _approx_tokens("kitchen") == 2  # 7 letters -> 2 chunks of <= 4
    assert _approx_tokens("{a: [b, c]}") == 9
    assert _approx_tokens("12345 x") == 3
    assert count_tokens("hello world", method="approx") == _approx_tokens("hello world")


def test_default_token_count_is_offline_and_fast() -> None:
    pytest.importorskip("tiktoken")
    text = "kitchen: {items: {fork: {accessible: true}}, neighbor: [hall]}"
    n = count_tokens(text)
    assert 5 < n < len(text)
    assert count_tokens(text + " more words here") > n
    assert count_tokens("") == 0


@pytest.mark.slow
def test_litellm_token_count_matches_default() -> None:
    """``litellm.token_counter`` (imports litellm: ~10 s) agrees with the fast default."""
    pytest.importorskip("litellm")
    from delta.scene.prune import _bundled_encoding

    text = "kitchen: {items: {fork: {accessible: true}}, neighbor: [hall]}"
    n = count_tokens(text, method="litellm")
    enc = _bundled_encoding()
    assert enc is not None and n == len(enc.encode(text))
    assert count_tokens(text, "gpt-4o", method="litellm") > 5


# -- rooms: connecting_rooms and prune(rooms=...) ------------------------------------


def _graph(edges: list[tuple[str, str]], lone: tuple[str, ...] = ()) -> SceneGraph:
    rooms: dict[str, dict[str, object]] = {}
    for a, b in edges:
        rooms.setdefault(a, {"items": {}, "neighbor": []})
        rooms.setdefault(b, {"items": {}, "neighbor": []})
        rooms[a]["neighbor"].append(b)  # type: ignore[union-attr]
        rooms[b]["neighbor"].append(a)  # type: ignore[union-attr]
    for r in lone:
        rooms[r] = {"items": {}, "neighbor": []}
    return load_scene({"rooms": rooms})


def test_connecting_rooms_drops_dead_ends_and_keeps_cycles() -> None:
    # a cycle a-b-c-d-a, a tail d-e-f, a branch b-g with a cycle g-h-i-g
    scene = _graph(
        [("a", "b"), ("b", "c"), ("c", "d"), ("d", "a"), ("d", "e"), ("e", "f"),
         ("b", "g"), ("g", "h"), ("h", "i"), ("i", "g")]
    )  # fmt: skip
    assert connecting_rooms(scene, {"a", "c"}) == ["a", "b", "c", "d"]
    # a terminal at the end of the tail keeps the tail and the cycle it hangs off
    assert connecting_rooms(scene, {"a", "f"}) == ["a", "b", "c", "d", "e", "f"]
    # a terminal inside the far cycle keeps the way there (both ways round the first cycle)
    assert connecting_rooms(scene, {"e", "h"}) == ["a", "b", "c", "d", "e", "g", "h", "i"]
    # one terminal: just its block (here the lone room), nothing hanging off it
    assert connecting_rooms(scene, {"f"}) == ["f"]
    assert connecting_rooms(scene, set()) == []
    assert connecting_rooms(scene, {"nowhere"}) == []


def test_connecting_rooms_keeps_every_shortest_path() -> None:
    """Rooms on any path between terminals stay: every shortest walk is still possible."""
    scene = _graph([("s", "x"), ("x", "t"), ("s", "y"), ("y", "t"), ("t", "z")], lone=("w",))
    kept = connecting_rooms(scene, {"s", "t", "w"})
    assert kept == ["s", "x", "t", "y", "w"]  # z is a dead end; w is a terminal on its own
    pruned = scene.prune([], rooms=kept)
    for a in ("s", "t"):
        for b in ("s", "t"):
            assert pruned.distance(a, b) == scene.distance(a, b)


def test_prune_with_rooms_keeps_only_them() -> None:
    scene = load_scene(
        {
            "rooms": {
                "a": {"items": {"mop": {}}, "neighbor": ["b"]},
                "b": {"items": {"cup": {}}, "neighbor": ["a", "c"]},
                "c": {"items": {"pen": {}}, "neighbor": ["b"]},
            },
            "agent": {"position": "a"},
            "humans": {"ann": {"position": "c"}},
        }
    )
    pruned = scene.prune(["mop", "cup"], rooms=["a", "b"])
    assert pruned.room_names() == ["a", "b"]
    assert pruned.adjacency() == {"a": ["b"], "b": ["a"]}
    assert pruned.item_names() == ["mop", "cup"]
    assert pruned.humans == []  # ann's room went
    assert scene.room_names() == ["a", "b", "c"]  # unchanged


def test_prune_with_rooms_refuses_an_item_outside_them() -> None:
    scene = load_scene(
        {
            "rooms": {
                "a": {"items": {"mop": {}}, "neighbor": ["b"]},
                "b": {"items": {"cup": {}}, "neighbor": ["a"]},
            },
            "agent": {"position": "a"},
        }
    )
    with pytest.raises(SceneGraphError) as info:
        scene.prune(["cup"], rooms=["a", "x"])
    text = " ".join(d.message for d in info.value.diagnostics)
    assert "unknown room 'x'" in text and "item 'cup' is kept but its room 'b' is not" in text
    with pytest.raises(SceneGraphError, match="agent's room"):
        scene.prune([], rooms=["b"])


def test_lookups_follow_the_rooms_of_a_copy() -> None:
    scene = load_scene(
        {
            "rooms": {
                "a": {"items": {"shelf": {"content": {"book": {}}}}, "neighbor": ["b"]},
                "b": {"items": {"cup": {}}, "neighbor": ["a"]},
            }
        }
    )
    assert scene.has_item("book") and scene.locate("book").containers == ("shelf",)
    assert scene.item("cup").name == "cup" and scene.has_room("b")
    copy = scene.model_copy(update={"rooms": scene.rooms[:1]})
    assert not copy.has_item("cup") and not copy.has_room("b")
    with pytest.raises(SceneGraphError, match="unknown item 'cup'"):
        copy.item("cup")
    assert scene.has_item("cup")  # the original's index is its own
