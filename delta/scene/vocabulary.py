"""The vocabulary of scene files: agent-state synonyms, key aliases and defaults.

Scene graphs from different sources say the same thing in different words:
an agent is ``hand-free``, ``free`` or ``empty-handed``; its battery is
``battery-full`` or ``charged``; a room's neighbours are ``neighbor`` or
``neighbours``.  The table lives in ``vocabulary.json`` beside this module
(data, not code); this module reads it and maps values onto the canonical
words the rest of the library uses:

* agent states: ``hand-free``, ``loaded``, ``battery-full``, ``battery-low``;
  each belongs to an *aspect* (``hand``, ``battery``);
* defaults: an agent whose state says nothing about an aspect has the
  aspect's default (the hand is free, unless the agent holds something; the
  battery is full).

A value the table does not know is kept as written (lower-cased, ``_`` read
as ``-``) and reported by the loaders, never dropped.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from typing import Any

__all__ = [
    "Vocabulary",
    "canonical_agent_state",
    "implied_agent_states",
    "vocabulary",
]


class Vocabulary:
    """The parsed vocabulary table (see the module docstring)."""

    def __init__(self, data: dict[str, Any]) -> None:
        self.agent_synonyms: dict[str, str] = {}
        for canonical, words in data["agent_states"].items():
            for w in words:
                self.agent_synonyms[_norm(w)] = canonical
        self.aspects: dict[str, list[str]] = {k: list(v) for k, v in data["aspects"].items()}
        self.aspect_of: dict[str, str] = {
            state: aspect for aspect, states in self.aspects.items() for state in states
        }
        self.aspect_values: dict[str, dict[str, str]] = {
            a: {_norm(k): v for k, v in vals.items()} for a, vals in data["aspect_values"].items()
        }
        self.defaults: dict[str, str] = dict(data["defaults"])
        self.keys: dict[str, list[str]] = {
            k: list(v) for k, v in data.items() if k.endswith("_keys") and isinstance(v, list)
        }

    def key_aliases(self, role: str) -> list[str]:
        """The accepted spellings of a key (``"room_neighbor_keys"`` -> ``neighbor``, ...)."""
        return self.keys[role]


def _norm(word: str) -> str:
    return "-".join(word.strip().lower().replace("_", "-").split())


@lru_cache(maxsize=1)
def vocabulary() -> Vocabulary:
    """The vocabulary shipped with the library."""
    text = resources.files("delta.scene").joinpath("vocabulary.json").read_text(encoding="utf-8")
    return Vocabulary(json.loads(text))


def canonical_agent_state(word: str) -> tuple[str, bool]:
    """The canonical form of an agent-state word and whether the table knows it.

    ``"Hand_Free"`` -> ``("hand-free", True)``; ``"dizzy"`` -> ``("dizzy", False)``.
    """
    norm = _norm(word)
    canon = vocabulary().agent_synonyms.get(norm)
    return (canon, True) if canon is not None else (norm, False)


def aspect_state(aspect: str, value: str) -> str | None:
    """The canonical state for ``aspect: value`` (``battery: full`` -> ``battery-full``)."""
    voc = vocabulary()
    table = voc.aspect_values.get(_norm(aspect))
    if table is None:
        return None
    return table.get(_norm(value))


def implied_agent_states(states: list[str], *, holding: bool) -> list[str]:
    """The default states of the aspects ``states`` says nothing about.

    The hand's default is ``hand-free``, or ``loaded`` when the agent holds
    something; the battery's is ``battery-full``.
    """
    voc = vocabulary()
    said = {voc.aspect_of[s] for s in states if s in voc.aspect_of}
    out = []
    for aspect, default in voc.defaults.items():
        if aspect in said:
            continue
        if aspect == "hand" and holding:
            default = "loaded"
        out.append(default)
    return out
