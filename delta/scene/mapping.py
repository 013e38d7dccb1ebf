"""How the attributes of a scene graph become PDDL facts, declared per domain.

An :class:`AttributeMapping` is plain data (a pydantic model, so it can live in
JSON next to a domain).  :func:`delta.scene.compile_problem` reads it to turn a
:class:`~delta.scene.SceneGraph` into the ``:objects`` and ``:init`` of a PDDL
problem -- the problem an ideal LLM would write for that scene.

Fields (every predicate name may be ``None`` to emit nothing for it):

``domain``
    Name of the PDDL domain the mapping is written for (informative; checked by
    :func:`~delta.scene.compile_problem` when given).
``agent_type`` / ``room_type`` / ``item_type``
    Object types of the agent, of every room and of every item
    (default ``agent``, ``room``, ``item``).
``item_types``
    ``kind -> type`` overrides of ``item_type`` for items of that kind
    (e.g. ``{"mop": "tool"}``).
``neighbor``
    Binary predicate ``(neighbor ?r1 ?r2)`` emitted for every connection, in
    both directions (default ``"neighbor"``).
``agent_at``
    ``(agent_at ?a ?r)`` for the agent's room (default ``"agent_at"``).
``item_at``
    ``(item_at ?i ?r)`` for every item standing directly in a room
    (default ``"item_at"``).
``contained_item_at``
    Also emit ``item_at`` for nested items (in/on another item), with the room
    of their outermost container (default ``False``, as in the DELTA
    reference problems).
``contents``
    ``relation -> predicate`` for nested items, e.g.
    ``{"in": "item_in", "on": "item_on"}``; the fact is
    ``(predicate <content> <container>)`` (content first).
``accessible``
    Unary predicate for items whose ``accessible`` flag is true
    (default ``"item_accessible"``).
``affordances``
    ``affordance -> predicate`` (unary on the item), e.g.
    ``{"pick": "item_pickable", "turnon": "item_turnable"}``.  A key may be
    qualified by kind, ``"kind:affordance"`` (``"locker:pick"``), which wins over
    the plain key; a ``None`` value suppresses the fact.
``states``
    ``state -> predicate`` for item states, same key rules as
    ``affordances`` (``{"mop:clean": "mop_clean"}``).
``kinds``
    ``kind -> predicate`` (unary), e.g. ``{"clothes": "item_is_cloth"}``;
    ``None`` suppresses the template below for that kind.
``kind_template``
    A ``str.format`` template with ``{kind}`` applied to every item's kind not
    listed in ``kinds`` (e.g. ``"item_is_{kind}"``).  When a domain is given to
    the compiler, only predicates the domain declares are emitted.
``kind_facts``
    ``kind -> [predicate, ...]`` unary facts always true of items of that kind,
    whatever the scene says (domain knowledge such as ``{"desk": ["item_surface"]}``).
``kind_exclude``
    ``kind -> [predicate, ...]`` unary facts never emitted for items of that
    kind, whatever the scene says (the reference problems of a dataset may
    leave out, say, ``item_accessible`` of a table).
``agent_states``
    ``agent state -> predicate`` (unary on the agent), e.g.
    ``{"battery-full": "battery_full"}``.  States are read in the canonical
    words of :mod:`delta.scene.vocabulary` (``free`` and ``hand_free`` are
    ``hand-free``), with the defaults of the aspects the scene leaves out
    (a free hand, a full battery).
``agent_holding``
    Binary predicate ``(agent_has_item ?a ?i)`` for each item the agent holds
    (default ``"agent_has_item"``).
``agent_loaded``
    Unary predicate emitted when the agent holds at least one item
    (default ``"agent_loaded"``).
``room_states``
    ``room state -> predicate`` (unary on the room), e.g.
    ``{"clean": "floor_clean"}``.
``extra_objects``
    ``name -> type`` objects that are not in the scene (``{"my_pc": "pc"}``).
``extra_init``
    Ground atoms always true initially, as PDDL text with ``{agent}``
    replaced by the agent's name: ``["(battery_full {agent})"]``.
``only_declared``
    When a domain is given, drop facts whose predicate the domain does not
    declare (default ``True``; ``kind_template`` facts are always filtered).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["AttributeMapping"]


class AttributeMapping(BaseModel):
    """The per-domain declaration of how scene attributes become PDDL facts.

    See the module docstring for the meaning of each field.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    domain: str | None = None
    agent_type: str = "agent"
    room_type: str = "room"
    item_type: str = "item"
    item_types: dict[str, str] = Field(default_factory=dict)
    neighbor: str | None = "neighbor"
    agent_at: str | None = "agent_at"
    item_at: str | None = "item_at"
    contained_item_at: bool = False
    contents: dict[str, str | None] = Field(default_factory=dict)
    accessible: str | None = "item_accessible"
    affordances: dict[str, str | None] = Field(default_factory=dict)
    states: dict[str, str | None] = Field(default_factory=dict)
    kinds: dict[str, str | None] = Field(default_factory=dict)
    kind_template: str | None = None
    kind_facts: dict[str, list[str]] = Field(default_factory=dict)
    kind_exclude: dict[str, list[str]] = Field(default_factory=dict)
    agent_states: dict[str, str | None] = Field(default_factory=dict)
    agent_holding: str | None = "agent_has_item"
    agent_loaded: str | None = "agent_loaded"
    room_states: dict[str, str | None] = Field(default_factory=dict)
    extra_objects: dict[str, str] = Field(default_factory=dict)
    extra_init: list[str] = Field(default_factory=list)
    only_declared: bool = True

    def lookup(self, table: dict[str, str | None], kind: str, key: str) -> str | None:
        """The predicate for ``key`` of an item of ``kind`` in ``table``.

        ``"kind:key"`` wins over ``"key"``; a missing key gives ``None``.
        """
        qualified = f"{kind}:{key}"
        if qualified in table:
            return table[qualified]
        return table.get(key)
