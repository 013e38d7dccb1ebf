"""Typed, immutable, hashable PDDL model.

Conventions (shared by the parser, the writer, grounding and the validator):

* Names are stored lower-case (PDDL is case-insensitive).
* A *term* is a plain ``str``: a variable starts with ``?`` (``"?r"``), anything
  else is an object or constant name (``"kitchen"``).
* Equality ``(= ?a ?b)`` is an :class:`Atom` with predicate ``"="``.
* The empty conjunction ``And(())`` is *true*; an action without
  ``:precondition`` has ``And(())`` as its precondition.
* Types: a declared type has one parent (``object`` when not given); ``object``
  itself is implicit and never listed in :attr:`Domain.types`.  Where PDDL
  allows ``(either a b)``, a :class:`Parameter`/:class:`ObjectDecl` stores the
  alternatives in ``types`` (one element in the common case).
* Locations (:class:`Loc`) are carried for error messages and never take part
  in equality or hashing, so ``parse(to_pddl(x)) == x`` holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, TypeAlias

__all__ = [
    "REQUIREMENTS",
    "Action",
    "And",
    "Atom",
    "Axiom",
    "BinaryOp",
    "Domain",
    "Effect",
    "EffectAnd",
    "Exists",
    "Forall",
    "ForallEffect",
    "Formula",
    "FunctionDef",
    "FunctionTerm",
    "Imply",
    "Increase",
    "Loc",
    "Metric",
    "Not",
    "NumericExpr",
    "NumericInit",
    "ObjectDecl",
    "Or",
    "Parameter",
    "PredicateDef",
    "Problem",
    "TypeDef",
    "When",
    "is_variable",
]

#: Requirements the model (and parser) accept.  ``:derived-predicates`` is
#: modelled; planners may refuse it with :class:`~delta.errors.UnsupportedFeatureError`.
REQUIREMENTS: frozenset[str] = frozenset(
    {
        ":strips",
        ":typing",
        ":negative-preconditions",
        ":disjunctive-preconditions",
        ":equality",
        ":existential-preconditions",
        ":universal-preconditions",
        ":quantified-preconditions",
        ":conditional-effects",
        ":adl",
        ":action-costs",
        ":derived-predicates",
    }
)


def is_variable(term: str) -> bool:
    """True for a variable term (``?x``)."""
    return term.startswith("?")


@dataclass(frozen=True, slots=True)
class Loc:
    """A source location: file (or ``None`` for a string), 1-based line and column."""

    file: str | None
    line: int
    column: int


def _loc() -> Loc | None:
    """A ``loc`` field: kept for messages, ignored by ``==`` and ``hash``."""
    return field(default=None, compare=False, repr=False, hash=False)


# ---------------------------------------------------------------------------
# Declarations


@dataclass(frozen=True, slots=True)
class TypeDef:
    """A declared type and its parent type (``object`` when none is given).

    A type declared under several parents has one :class:`TypeDef` per parent.
    """

    name: str
    parent: str = "object"
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Parameter:
    """A typed variable of an action, predicate, quantifier or axiom (``?r - robot``).

    ``types`` has one element unless the declaration used ``(either ...)``.
    """

    name: str
    types: tuple[str, ...] = ("object",)
    loc: Loc | None = _loc()

    @property
    def type(self) -> str:
        """The single type, or ``"(either a b)"`` when there are several."""
        if len(self.types) == 1:
            return self.types[0]
        return "(either " + " ".join(self.types) + ")"


@dataclass(frozen=True, slots=True)
class ObjectDecl:
    """A typed object (problem ``:objects``) or constant (domain ``:constants``)."""

    name: str
    types: tuple[str, ...] = ("object",)
    loc: Loc | None = _loc()

    @property
    def type(self) -> str:
        """The single type, or ``"(either a b)"`` when there are several."""
        if len(self.types) == 1:
            return self.types[0]
        return "(either " + " ".join(self.types) + ")"


@dataclass(frozen=True, slots=True)
class PredicateDef:
    """A predicate declaration ``(name ?a - t ...)``."""

    name: str
    params: tuple[Parameter, ...] = ()
    loc: Loc | None = _loc()

    @property
    def arity(self) -> int:
        """Number of parameters."""
        return len(self.params)


@dataclass(frozen=True, slots=True)
class FunctionDef:
    """A function declaration, e.g. ``(total-cost) - number``."""

    name: str
    params: tuple[Parameter, ...] = ()
    type: str = "number"
    loc: Loc | None = _loc()


# ---------------------------------------------------------------------------
# Formulas


@dataclass(frozen=True, slots=True)
class Atom:
    """An atomic formula ``(predicate arg ...)``; predicate ``"="`` is equality."""

    predicate: str
    args: tuple[str, ...] = ()
    loc: Loc | None = _loc()

    def __str__(self) -> str:
        if not self.args:
            return f"({self.predicate})"
        return f"({self.predicate} {' '.join(self.args)})"


@dataclass(frozen=True, slots=True)
class Not:
    """Negation.  In effects, ``Not(Atom)`` is a delete effect."""

    arg: Formula
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class And:
    """Conjunction; ``And(())`` is *true*."""

    parts: tuple[Formula, ...] = ()
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Or:
    """Disjunction; ``Or(())`` is *false*."""

    parts: tuple[Formula, ...] = ()
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Imply:
    """Implication ``(imply antecedent consequent)``."""

    antecedent: Formula
    consequent: Formula
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Exists:
    """Existential quantification over typed variables."""

    params: tuple[Parameter, ...]
    body: Formula
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Forall:
    """Universal quantification over typed variables."""

    params: tuple[Parameter, ...]
    body: Formula
    loc: Loc | None = _loc()


Formula: TypeAlias = Atom | Not | And | Or | Imply | Exists | Forall

# ---------------------------------------------------------------------------
# Numeric expressions (action costs only)


@dataclass(frozen=True, slots=True)
class FunctionTerm:
    """A function application ``(total-cost)`` or ``(road-length ?a ?b)``."""

    name: str
    args: tuple[str, ...] = ()
    loc: Loc | None = _loc()

    def __str__(self) -> str:
        if not self.args:
            return f"({self.name})"
        return f"({self.name} {' '.join(self.args)})"


@dataclass(frozen=True, slots=True)
class BinaryOp:
    """An arithmetic expression ``(op left right)``, op in ``+ - * /`` (metrics only)."""

    op: Literal["+", "-", "*", "/"]
    left: NumericExpr
    right: NumericExpr
    loc: Loc | None = _loc()


NumericExpr: TypeAlias = int | float | FunctionTerm | BinaryOp

# ---------------------------------------------------------------------------
# Effects


@dataclass(frozen=True, slots=True)
class EffectAnd:
    """A conjunction of effects; ``EffectAnd(())`` is the empty effect."""

    parts: tuple[Effect, ...] = ()
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class When:
    """A conditional effect ``(when condition effect)``."""

    condition: Formula
    effect: Effect
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class ForallEffect:
    """A universally quantified effect ``(forall (?x - t) effect)``."""

    params: tuple[Parameter, ...]
    effect: Effect
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Increase:
    """``(increase (total-cost) amount)``: the only numeric effect supported."""

    fluent: FunctionTerm
    amount: int | float | FunctionTerm
    loc: Loc | None = _loc()


#: An add effect is an :class:`Atom`; a delete effect is ``Not(Atom)``.
Effect: TypeAlias = Atom | Not | EffectAnd | When | ForallEffect | Increase

# ---------------------------------------------------------------------------
# Domain and problem


@dataclass(frozen=True, slots=True)
class Action:
    """An action schema."""

    name: str
    params: tuple[Parameter, ...] = ()
    precondition: Formula = And(())
    effect: Effect = EffectAnd(())
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Axiom:
    """A derived predicate rule ``(:derived (p ?x - t) body)``."""

    predicate: str
    params: tuple[Parameter, ...]
    body: Formula
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Domain:
    """A PDDL domain."""

    name: str
    requirements: tuple[str, ...] = ()
    types: tuple[TypeDef, ...] = ()
    constants: tuple[ObjectDecl, ...] = ()
    predicates: tuple[PredicateDef, ...] = ()
    functions: tuple[FunctionDef, ...] = ()
    actions: tuple[Action, ...] = ()
    axioms: tuple[Axiom, ...] = ()
    source: str | None = field(default=None, compare=False, repr=False, hash=False)
    """File the domain was read from (``None`` for a string)."""

    def predicate(self, name: str) -> PredicateDef | None:
        """The predicate declaration called ``name``, if any."""
        for p in self.predicates:
            if p.name == name:
                return p
        return None

    def action(self, name: str) -> Action | None:
        """The action schema called ``name``, if any."""
        for a in self.actions:
            if a.name == name:
                return a
        return None

    def type_parents(self) -> dict[str, tuple[str, ...]]:
        """Each declared type and its parents, in declaration order.

        A type listed more than once under different parents (IPC 2006
        Storage declares ``area - object`` and ``area - surface``) is a
        subtype of all of them, as Fast Downward's translator reads it.
        """
        out: dict[str, tuple[str, ...]] = {}
        for t in self.types:
            got = out.get(t.name, ())
            if t.parent not in got:
                out[t.name] = (*got, t.parent)
        return out

    def supertypes(self, type_name: str) -> tuple[str, ...]:
        """``type_name`` and all its ancestors, nearest first, ending in ``object``."""
        parents = self.type_parents()
        chain = [type_name]
        seen = {type_name}
        i = 0
        while i < len(chain):
            for p in parents.get(chain[i], ()):
                if p not in seen:
                    seen.add(p)
                    chain.append(p)
            i += 1
        if "object" in seen:
            chain.remove("object")
        chain.append("object")
        return tuple(chain)

    @property
    def uses_action_costs(self) -> bool:
        """True if the domain declares ``:action-costs`` or a ``total-cost`` function."""
        return ":action-costs" in self.requirements or any(
            f.name == "total-cost" for f in self.functions
        )


@dataclass(frozen=True, slots=True)
class NumericInit:
    """A numeric initial value ``(= (total-cost) 0)``."""

    fluent: FunctionTerm
    value: int | float
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Metric:
    """``(:metric minimize|maximize expression)``."""

    direction: Literal["minimize", "maximize"]
    expression: NumericExpr
    loc: Loc | None = _loc()


@dataclass(frozen=True, slots=True)
class Problem:
    """A PDDL problem."""

    name: str
    domain_name: str
    requirements: tuple[str, ...] = ()
    objects: tuple[ObjectDecl, ...] = ()
    init: tuple[Atom, ...] = ()
    numeric_init: tuple[NumericInit, ...] = ()
    goal: Formula = And(())
    metric: Metric | None = None
    source: str | None = field(default=None, compare=False, repr=False, hash=False)
    """File the problem was read from (``None`` for a string)."""

    def object_types(self) -> dict[str, tuple[str, ...]]:
        """Mapping of object name to its declared type(s)."""
        return {o.name: o.types for o in self.objects}
