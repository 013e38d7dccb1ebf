"""Compile a scene graph into a PDDL problem without an LLM.

:func:`compile_problem` writes the problem an ideal LLM would write for a
scene, a domain and a goal: one object per room, item and agent (typed by the
:class:`~delta.scene.AttributeMapping`), ``neighbor`` facts in both
directions, positions, containment and the attribute facts the mapping
derives from accessibility, affordances, states and kinds.
"""

from __future__ import annotations

import warnings

from delta.errors import Diagnostic, SceneGraphError
from delta.pddl.model import And, Atom, Domain, Formula, ObjectDecl, Problem
from delta.scene.mapping import AttributeMapping
from delta.scene.model import SceneGraph, SceneGraphWarning
from delta.scene.vocabulary import canonical_agent_state

__all__ = ["compile_facts", "compile_objects", "compile_problem"]


def compile_objects(scene: SceneGraph, mapping: AttributeMapping) -> tuple[ObjectDecl, ...]:
    """The ``:objects`` of ``scene``: agent, rooms, items, then the mapping's extra objects."""
    objs: list[ObjectDecl] = []
    if scene.agent is not None:
        objs.append(ObjectDecl(scene.agent.name.lower(), (mapping.agent_type,)))
    for r in scene.rooms:
        objs.append(ObjectDecl(r.name.lower(), (mapping.room_type,)))
    for it, _ in scene.iter_items():
        t = mapping.item_types.get(it.category, mapping.item_type)
        objs.append(ObjectDecl(it.name.lower(), (t,)))
    for name, t in mapping.extra_objects.items():
        objs.append(ObjectDecl(name.lower(), (t,)))
    return tuple(objs)


def _parse_atom(text: str) -> Atom:
    body = text.strip()
    if not (body.startswith("(") and body.endswith(")")):
        raise SceneGraphError(
            diagnostics=[
                Diagnostic(
                    "an extra_init entry must be a ground atom such as '(battery_full robot)'",
                    text=text,
                    path="extra_init",
                )
            ]
        )
    parts = body[1:-1].split()
    if not parts or any(p.startswith("?") or "(" in p or ")" in p for p in parts):
        raise SceneGraphError(
            diagnostics=[
                Diagnostic(
                    "an extra_init entry must be a ground atom", text=text, path="extra_init"
                )
            ]
        )
    return Atom(parts[0].lower(), tuple(p.lower() for p in parts[1:]))


def compile_facts(
    scene: SceneGraph, mapping: AttributeMapping, domain: Domain | None = None
) -> tuple[Atom, ...]:
    """The ``:init`` atoms of ``scene`` under ``mapping`` (duplicates removed, order kept).

    With a ``domain``, ``kind_template`` facts whose predicate the domain does
    not declare are dropped; so are all undeclared facts when
    ``mapping.only_declared``.
    """
    declared = {p.name for p in domain.predicates} if domain is not None else None
    facts: dict[Atom, None] = {}

    def add(pred: str | None, *args: str, templated: bool = False) -> None:
        if pred is None:
            return
        pred = pred.lower()
        if declared is not None and pred not in declared and (templated or mapping.only_declared):
            return
        facts.setdefault(Atom(pred, tuple(a.lower() for a in args)), None)

    for r in scene.rooms:
        for n in r.neighbors:
            add(mapping.neighbor, r.name, n)
            add(mapping.neighbor, n, r.name)
    agent = scene.agent
    if agent is not None:
        add(mapping.agent_at, agent.name, agent.position)
        # states in canonical words, with the defaults of unmentioned aspects (free hand)
        table = {canonical_agent_state(k)[0]: v for k, v in mapping.agent_states.items()}
        for st in agent.states:
            add(table.get(st), agent.name)
        for h in agent.holding:
            add(mapping.agent_holding, agent.name, h)
        if agent.holding:
            add(mapping.agent_loaded, agent.name)
    for r in scene.rooms:
        for st in r.states:
            add(mapping.room_states.get(st), r.name)
    held = set(agent.holding) if agent is not None else set()
    unmapped: dict[str, list[str]] = {}
    for it, loc in scene.iter_items():
        if it.name not in held:
            if not loc.containers:
                add(mapping.item_at, it.name, loc.room)
            else:
                pred = mapping.contents.get(it.relation)
                if pred is not None and (declared is None or pred.lower() in declared):
                    add(pred, it.name, loc.containers[-1])
                    if mapping.contained_item_at:
                        add(mapping.item_at, it.name, loc.room)
                elif it.relation in mapping.contents and pred is None:
                    pass  # the mapping says: no fact for this relation
                else:
                    # No predicate for the relation: the item is where its container is.
                    add(mapping.item_at, it.name, loc.room)
                    unmapped.setdefault(it.relation, []).append(it.name)
        kind = it.category
        excluded = {p.lower() for p in mapping.kind_exclude.get(kind, ())}
        attrs: list[tuple[str | None, bool]] = []
        if kind in mapping.kinds:
            attrs.append((mapping.kinds[kind], False))
        elif mapping.kind_template is not None:
            attrs.append((mapping.kind_template.format(kind=kind), True))
        if it.accessible:
            attrs.append((mapping.accessible, False))
        attrs += [(mapping.lookup(mapping.affordances, kind, af), False) for af in it.affordances]
        attrs += [(mapping.lookup(mapping.states, kind, st), False) for st in it.states]
        for pred, templated in attrs:
            if pred is not None and pred.lower() not in excluded:
                add(pred, it.name, templated=templated)
        for pred in mapping.kind_facts.get(kind, ()):
            add(pred, it.name)
    for rel, names in unmapped.items():
        shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        warnings.warn(
            f"no predicate for the relation {rel!r} of contained items"
            + (f" in domain {domain.name!r}" if domain is not None else "")
            + f": {shown} placed in their containers' rooms with {mapping.item_at!r}",
            SceneGraphWarning,
            stacklevel=3,
        )
    agent_name = agent.name if agent is not None else "robot"
    for text in mapping.extra_init:
        atom = _parse_atom(text.replace("{agent}", agent_name))
        add(atom.predicate, *atom.args)
    return tuple(facts)


def compile_problem(
    scene: SceneGraph,
    domain: Domain,
    goal: Formula | str,
    mapping: AttributeMapping,
    *,
    name: str | None = None,
) -> Problem:
    """The PDDL problem for ``scene`` in ``domain`` with ``goal``.

    ``goal`` is a :class:`~delta.pddl.model.Formula` or PDDL text (either a
    bare formula ``(and ...)`` or a ``(:goal ...)`` block).  ``name`` defaults
    to the scene's name.  Raises :class:`~delta.errors.SceneGraphError` when
    ``mapping.domain`` names another domain or an object type is not declared.
    """
    if mapping.domain is not None and mapping.domain.lower() != domain.name:
        raise SceneGraphError(
            diagnostics=[
                Diagnostic(
                    f"attribute mapping is for domain {mapping.domain!r}, not {domain.name!r}",
                    path="domain",
                    text=mapping.domain,
                    expected=domain.name,
                )
            ]
        )
    objects = compile_objects(scene, mapping)
    declared_types = {t.name for t in domain.types} | {"object"}
    bad = sorted({o.types[0] for o in objects} - declared_types)
    if domain.types and bad:
        raise SceneGraphError(
            diagnostics=[
                Diagnostic(
                    f"object type {t!r} is not declared by domain {domain.name!r}",
                    text=t,
                    expected="one of " + ", ".join(sorted(declared_types)),
                )
                for t in bad
            ]
        )
    init = compile_facts(scene, mapping, domain)
    goal_formula = _goal(goal, domain) if isinstance(goal, str) else goal
    return Problem(
        name=(name or scene.name).lower(),
        domain_name=domain.name,
        objects=objects,
        init=init,
        goal=goal_formula,
    )


def _goal(text: str, domain: Domain) -> Formula:
    """Parse a goal given as PDDL text (bare formula or ``(:goal ...)``)."""
    from delta.pddl import parser

    body = text.strip()
    if not body:
        return And(())
    if body.lower().startswith("(:goal"):
        wrapped = f"(define (problem _goal) (:domain {domain.name}) {body})"
    else:
        wrapped = f"(define (problem _goal) (:domain {domain.name}) (:goal {body}))"
    problem = parser.parse_problem(wrapped)
    return problem.goal
