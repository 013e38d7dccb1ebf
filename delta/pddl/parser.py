"""Read PDDL domains and problems into the :mod:`delta.pddl.model`.

Public API::

    parse_domain(source, *, filename=None, check=True) -> Domain
    parse_problem(source, domain=None, *, filename=None) -> Problem

``source`` is PDDL text, an :class:`os.PathLike`, or a ``str`` without ``(``
that names an existing file.  Errors are typed (:mod:`delta.errors`):
:class:`~delta.errors.PDDLSyntaxError` for text that is not PDDL (with file,
line, column, the source line and what was expected),
:class:`~delta.errors.UnsupportedRequirementError` for features ``delta``
does not handle, and :class:`~delta.errors.PDDLSemanticError` (from
:mod:`delta.pddl.checker`) listing every inconsistency at once.  Nothing else
escapes: deep nesting, binary junk or truncated text all give located errors.

How it works: a pyparsing grammar (:mod:`delta.pddl._grammar`) recognises the
skeleton of a file (``(define (domain NAME) (:section ...) ...)``), and a fast
regular-expression reader (:mod:`delta.pddl._sexpr`) reads the section bodies
(actions, formulas, typed lists, ``:init``, ``:objects``, goals) as located
nested lists, which this module turns into model objects (checking, with
located messages, the structure inside sections such as an action's keywords).

Normal form of the result (what the writer and round-trip tests rely on):

* every name is lower-case; keywords are case-insensitive;
* the model is *faithful* to the text: ``(and x)`` stays ``And((x,))``, a bare
  literal precondition stays that literal, nothing is flattened or reordered;
* a missing or empty (``()``) precondition is ``And(())``, a missing or empty
  effect is ``EffectAnd(())``; ``(and ...)`` in an effect is an
  :class:`~delta.pddl.model.EffectAnd`, ``(not atom)`` a delete effect;
* untyped names have type ``("object",)``; ``(either a b)`` gives
  ``("a", "b")``; a declared type ``object`` is dropped (it is implicit);
* ``:init`` facts keep their first-occurrence order, duplicates removed;
  ``(= (f ...) n)`` goes to ``Problem.numeric_init``;
* numbers are ``int`` when written without a decimal point, else ``float``;
* n-ary ``(+ a b c)`` in a metric folds left into :class:`BinaryOp`.
"""

from __future__ import annotations

import difflib
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Literal, NoReturn, TypeVar

import pyparsing as pp

from delta.errors import (
    Diagnostic,
    InputError,
    PDDLSyntaxError,
    UnsupportedRequirementError,
)
from delta.pddl._grammar import BulkInit, number_value, parse_skeleton
from delta.pddl._sexpr import MAX_DEPTH, SList, Source, read
from delta.pddl.checker import _check_domain, _check_problem
from delta.pddl.model import (
    REQUIREMENTS,
    Action,
    And,
    Atom,
    Axiom,
    BinaryOp,
    Domain,
    Effect,
    EffectAnd,
    Exists,
    Forall,
    ForallEffect,
    Formula,
    FunctionDef,
    FunctionTerm,
    Imply,
    Increase,
    Loc,
    Metric,
    Not,
    NumericExpr,
    NumericInit,
    ObjectDecl,
    Or,
    Parameter,
    PredicateDef,
    Problem,
    TypeDef,
    When,
)

__all__ = ["parse_domain", "parse_problem"]

Node = str | SList
_M = TypeVar("_M", Domain, Problem)

#: Requirements refused outright, and the feature each one stands for.
_UNSUPPORTED = {
    ":durative-actions": "durative actions",
    ":duration-inequalities": "duration inequalities",
    ":continuous-effects": "continuous effects",
    ":timed-initial-literals": "timed initial literals",
    ":preferences": "preferences",
    ":constraints": "state trajectory constraints",
    ":object-fluents": "object fluents",
    ":time": "continuous time",
    ":timed-initial-fluents": "timed initial fluents",
}
#: Requirements tolerated as long as only action costs are used.
_NUMERIC = frozenset({":numeric-fluents", ":fluents"})

_DOMAIN_SECTIONS = (
    ":requirements",
    ":types",
    ":constants",
    ":predicates",
    ":functions",
    ":action",
    ":derived",
)
_PROBLEM_SECTIONS = (":domain", ":requirements", ":objects", ":init", ":goal", ":metric")
_ACTION_KEYS = (":parameters", ":precondition", ":effect")
_NUMERIC_COMPARISONS = frozenset({"<", ">", "<=", ">="})
_NUMERIC_EFFECTS = frozenset({"decrease", "assign", "scale-up", "scale-down"})
#: Heads of :meth:`_Builder.formula` lists that are not simply atoms.
_FORMULA_HEADS = frozenset(
    {"and", "or", "not", "imply", "exists", "forall", "=", "preference"} | _NUMERIC_COMPARISONS
)
#: Heads of :meth:`_Builder.effect` lists that are not simply add effects.
_EFFECT_HEADS = frozenset(
    {"and", "not", "when", "forall", "increase", "or", "exists", "imply", "="} | _NUMERIC_EFFECTS
)
_FLOAT = re.compile(r"[-+]?(\d+\.\d*|\.\d+|\d+)$")
_NAME_ERR_CHARS = frozenset("?:")


def _hint(word: str, choices: Iterable[str]) -> str:
    """`` did you mean 'x'?`` for the closest choice, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


# ---------------------------------------------------------------------------
# Reading the source


def _read_text(source: object, filename: str | None) -> tuple[str, str | None]:
    """The text of ``source`` and the file name to report."""
    path: Path | None = None
    if isinstance(source, os.PathLike):
        path = Path(os.fspath(source))
    elif isinstance(source, bytes | bytearray):
        return _decode(bytes(source), filename), filename
    elif isinstance(source, str):
        if "(" not in source and "\n" not in source and source.strip():
            candidate = Path(source.strip())
            try:
                if candidate.is_file():
                    path = candidate
                elif candidate.suffix.lower() == ".pddl":
                    raise InputError(
                        diagnostics=[
                            Diagnostic(
                                f"no such file: {source!r}",
                                file=source,
                                expected="an existing PDDL file or PDDL text",
                            )
                        ]
                    )
            except (OSError, ValueError):
                path = None
        if path is None:
            return source, filename
    else:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"cannot read PDDL from a {type(source).__name__}",
                    file=filename,
                    expected="a str of PDDL text or a path",
                )
            ]
        )
    name = filename if filename is not None else str(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"cannot read file: {e.strerror or e}",
                    file=name,
                    expected="a readable PDDL file",
                )
            ]
        ) from None
    return _decode(data, name), name


def _decode(data: bytes, name: str | None) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        head = data[: e.start].decode("utf-8", "replace")
        line = head.count("\n") + 1
        col = len(head) - (head.rfind("\n") + 1) + 1
        text = data.decode("utf-8", "replace").split("\n")[line - 1].rstrip("\r")
        raise PDDLSyntaxError(
            diagnostics=[
                Diagnostic(
                    f"the input is not UTF-8 text (byte 0x{data[e.start]:02x} at offset "
                    f"{e.start}); is it a binary file?",
                    file=name,
                    line=line,
                    column=col,
                    text=text,
                    expected="PDDL text",
                )
            ]
        ) from None


# ---------------------------------------------------------------------------
# The interpreter from located nested lists to the model


class _Builder:
    """Turns the located nested lists of one file into model objects."""

    def __init__(self, src: Source) -> None:
        self.src = src
        self.loc = src.loc
        #: Offset of the name in ``(:domain NAME)`` of a problem.
        self.domain_name_pos = 0

    # -- errors ------------------------------------------------------------

    def fail(self, offset: int, message: str, expected: str | None = None) -> NoReturn:
        raise self.src.syntax_error(offset, message, expected)

    def unsupported(self, offset: int, requirement: str, what: str) -> NoReturn:
        raise UnsupportedRequirementError(
            diagnostics=[
                self.src.diagnostic(
                    offset,
                    f"{what} need {requirement}, which delta does not support",
                    "STRIPS/ADL with action costs only",
                )
            ]
        )

    def show(self, node: Node, offset: int) -> str:
        return self.src.snippet(node, offset)

    # -- tokens ------------------------------------------------------------

    def name(self, node: Node, offset: int, what: str) -> str:
        """A plain name (not a keyword, variable, number or list)."""
        if isinstance(node, SList):
            self.fail(offset, f"expected {what}, found a list '{self.show(node, offset)}'", what)
        if node[0] in _NAME_ERR_CHARS or node == "-":
            self.fail(offset, f"expected {what}, found '{self.show(node, offset)}'", what)
        return node

    def variable(self, node: Node, offset: int) -> str:
        if isinstance(node, SList) or node[0] != "?" or len(node) < 2:
            self.fail(
                offset,
                f"expected a ?variable, found '{self.show(node, offset)}'",
                "a variable such as ?x",
            )
        return node

    def term(self, node: Node, offset: int) -> str:
        """An object, constant or ?variable."""
        if isinstance(node, SList):
            self.fail(
                offset,
                f"expected an object or ?variable, found '{self.show(node, offset)}'",
                "an object name or a ?variable",
            )
        if node[0] == ":" or node == "-" or node == "?":
            self.fail(
                offset,
                f"expected an object or ?variable, found '{self.show(node, offset)}'",
                "an object name or a ?variable",
            )
        return node

    def number(self, node: Node, offset: int) -> int | float:
        if isinstance(node, str) and _FLOAT.match(node):
            return number_value(node)
        self.fail(offset, f"expected a number, found '{self.show(node, offset)}'", "a number")

    def slist(self, node: Node, offset: int, what: str) -> SList:
        if not isinstance(node, SList):
            self.fail(offset, f"expected {what}, found '{self.show(node, offset)}'", what)
        return node

    # -- typed lists ---------------------------------------------------------

    def typed_list(
        self, lst: SList, start: int, *, variables: bool, what: str
    ) -> list[tuple[str, tuple[str, ...], int]]:
        """``a b - t c`` as ``[(name, types, offset), ...]`` (untyped -> object)."""
        out: list[tuple[str, tuple[str, ...], int]] = []
        pending: list[tuple[str, int]] = []
        items, ipos = lst.items, lst.ipos
        i, n = start, len(items)
        while i < n:
            it = items[i]
            if it == "-":
                if i + 1 >= n:
                    self.fail(
                        lst.end if lst.end >= 0 else ipos[i],
                        "a '-' must be followed by a type",
                        "a type name or (either ...)",
                    )
                types = self.type_spec(items[i + 1], ipos[i + 1])
                out.extend((nm, types, p) for nm, p in pending)
                pending = []
                i += 2
                continue
            if variables:
                pending.append((self.variable(it, ipos[i]), ipos[i]))
            else:
                pending.append((self.name(it, ipos[i], what), ipos[i]))
            i += 1
        out.extend((nm, ("object",), p) for nm, p in pending)
        return out

    def type_spec(self, node: Node, offset: int) -> tuple[str, ...]:
        if isinstance(node, SList):
            if not node.items or node.items[0] != "either":
                self.fail(
                    offset,
                    f"expected a type name or (either ...), found '{self.show(node, offset)}'",
                    "a type name or (either t1 t2 ...)",
                )
            if len(node.items) < 2:
                self.fail(offset, "(either) needs at least one type", "(either t1 t2 ...)")
            return tuple(
                self.name(t, p, "a type name") for t, p in zip(node.items[1:], node.ipos[1:])
            )
        return (self.name(node, offset, "a type name"),)

    def params(self, node: Node, offset: int) -> tuple[Parameter, ...]:
        lst = self.slist(node, offset, "a parameter list '(?x - type ...)'")
        loc = self.loc
        return tuple(
            Parameter(nm, t, loc(p))
            for nm, t, p in self.typed_list(lst, 0, variables=True, what="")
        )

    # -- formulas -------------------------------------------------------------

    def formula(self, node: Node, offset: int, depth: int = 0) -> Formula:
        """A goal description (precondition, goal, axiom body)."""
        if depth > MAX_DEPTH:  # pragma: no cover - the reader refuses deeper input
            self.fail(offset, "formula nested too deeply")
        if not isinstance(node, SList):
            self.fail(
                offset,
                f"expected a formula '(...)', found '{self.show(node, offset)}'",
                "a formula such as (pred ?x) or (and ...)",
            )
        items, ipos = node.items, node.ipos
        loc = self.loc(node.pos)
        if not items:
            return And((), loc)
        head = items[0]
        n = len(items)
        if isinstance(head, SList):
            self.fail(
                ipos[0],
                f"expected a predicate name or connective, found '{self.show(head, ipos[0])}'",
                "a predicate name, and, or, not, imply, exists, forall or =",
            )
        if head not in _FORMULA_HEADS:  # the common case: a plain atom
            return self.atom(node, loc)
        d = depth + 1
        if head == "and":
            return And(tuple([self.formula(items[i], ipos[i], d) for i in range(1, n)]), loc)
        if head == "or":
            return Or(tuple([self.formula(items[i], ipos[i], d) for i in range(1, n)]), loc)
        if head == "not":
            self.arity(node, 1, "(not FORMULA)")
            return Not(self.formula(items[1], ipos[1], d), loc)
        if head == "imply":
            self.arity(node, 2, "(imply FORMULA FORMULA)")
            return Imply(
                self.formula(items[1], ipos[1], d), self.formula(items[2], ipos[2], d), loc
            )
        if head in ("exists", "forall"):
            self.arity(node, 2, f"({head} (?x - type ...) FORMULA)")
            params = self.params(items[1], ipos[1])
            body = self.formula(items[2], ipos[2], d)
            return Exists(params, body, loc) if head == "exists" else Forall(params, body, loc)
        if head == "=":
            if n == 3 and (isinstance(items[1], SList) or isinstance(items[2], SList)):
                self.unsupported(node.pos, ":numeric-fluents", "numeric comparisons")
            self.arity(node, 2, "(= TERM TERM)")
        elif head in _NUMERIC_COMPARISONS:
            self.unsupported(node.pos, ":numeric-fluents", f"numeric comparisons ('{head}')")
        elif head == "preference":
            self.unsupported(node.pos, ":preferences", "preferences")
        return self.atom(node, loc)

    def arity(self, node: SList, k: int, form: str) -> None:
        if len(node.items) - 1 != k:
            head = node.items[0]
            got = len(node.items) - 1
            off = node.ipos[k + 1] if got > k else (node.end if node.end >= 0 else node.pos)
            self.fail(
                off,
                f"'{head}' takes {k} argument{'s' if k != 1 else ''}, found {got}",
                form,
            )

    def atom(self, node: SList, loc: Loc | None = None) -> Atom:
        """``(pred term ...)``; ``loc`` is the location of ``node`` when already known."""
        items, ipos = node.items, node.ipos
        pred = self.name(items[0], ipos[0], "a predicate name") if items[0] != "=" else "="
        for i in range(1, len(items)):
            t = items[i]
            if type(t) is not str or t[0] == ":" or t == "-" or t == "?":
                self.term(t, ipos[i])  # raises the located error
        args: tuple[str, ...] = tuple(items[1:])  # type: ignore[arg-type]
        return Atom(pred, args, self.loc(node.pos) if loc is None else loc)

    # -- effects ----------------------------------------------------------------

    def effect(self, node: Node, offset: int, depth: int = 0) -> Effect:
        if not isinstance(node, SList):
            self.fail(
                offset,
                f"expected an effect '(...)', found '{self.show(node, offset)}'",
                "an effect such as (pred ?x), (not (pred ?x)) or (and ...)",
            )
        items, ipos = node.items, node.ipos
        loc = self.loc(node.pos)
        if not items:
            return EffectAnd((), loc)
        head = items[0]
        n = len(items)
        d = depth + 1
        if isinstance(head, SList):
            self.fail(
                ipos[0],
                f"expected a predicate name or effect keyword, found '{self.show(head, ipos[0])}'",
                "a predicate name, and, not, when, forall or increase",
            )
        if head not in _EFFECT_HEADS:  # the common case: an add effect
            return self.atom(node, loc)
        if head == "and":
            return EffectAnd(tuple([self.effect(items[i], ipos[i], d) for i in range(1, n)]), loc)
        if head == "not":
            self.arity(node, 1, "(not (pred ...))")
            inner = self.slist(items[1], ipos[1], "an atom '(pred ...)' after 'not'")
            if not inner.items or inner.items[0] in (
                "and",
                "or",
                "not",
                "imply",
                "exists",
                "forall",
                "when",
                "=",
            ):
                self.fail(
                    ipos[1],
                    f"a delete effect negates one atom, found '{self.show(inner, ipos[1])}'",
                    "(not (pred ...))",
                )
            return Not(self.atom(inner), loc)
        if head == "when":
            self.arity(node, 2, "(when CONDITION EFFECT)")
            return When(self.formula(items[1], ipos[1], d), self.effect(items[2], ipos[2], d), loc)
        if head == "forall":
            self.arity(node, 2, "(forall (?x - type ...) EFFECT)")
            return ForallEffect(
                self.params(items[1], ipos[1]), self.effect(items[2], ipos[2], d), loc
            )
        if head == "increase":
            self.arity(node, 2, "(increase (total-cost) AMOUNT)")
            fl = self.function_term(items[1], ipos[1])
            if fl.name != "total-cost":
                self.unsupported(
                    node.pos,
                    ":numeric-fluents",
                    f"numeric effects on '{fl.name}' (only (increase (total-cost) ...) is allowed)",
                )
            amount_node = items[2]
            amount: int | float | FunctionTerm
            if isinstance(amount_node, SList):
                if amount_node.items and amount_node.items[0] in ("+", "-", "*", "/"):
                    self.unsupported(
                        ipos[2], ":numeric-fluents", "arithmetic in an increase amount"
                    )
                amount = self.function_term(amount_node, ipos[2])
            else:
                amount = self.number(amount_node, ipos[2])
            return Increase(fl, amount, loc)
        if head in _NUMERIC_EFFECTS:
            self.unsupported(node.pos, ":numeric-fluents", f"numeric effects ('{head}')")
        if head in ("or", "exists", "imply", "="):
            self.fail(
                node.pos,
                f"'{head}' cannot appear in an effect",
                "an effect: (pred ...), (not (pred ...)), and, when, forall or increase",
            )
        return self.atom(node, loc)

    def function_term(self, node: Node, offset: int) -> FunctionTerm:
        lst = self.slist(node, offset, "a function term such as (total-cost)")
        if not lst.items:
            self.fail(offset, "expected a function term, found '()'", "(function-name args...)")
        name = self.name(lst.items[0], lst.ipos[0], "a function name")
        args = tuple(self.term(lst.items[i], lst.ipos[i]) for i in range(1, len(lst.items)))
        return FunctionTerm(name, args, self.loc(lst.pos))

    def numeric_expr(self, node: Node, offset: int, depth: int = 0) -> NumericExpr:
        if isinstance(node, str):
            return self.number(node, offset)
        if not node.items:
            self.fail(offset, "expected a numeric expression, found '()'", "(total-cost)")
        head = node.items[0]
        if head in ("+", "-", "*", "/") and len(node.items) >= 3:
            exprs = [
                self.numeric_expr(node.items[i], node.ipos[i], depth + 1)
                for i in range(1, len(node.items))
            ]
            acc = exprs[0]
            for e in exprs[1:]:
                acc = BinaryOp(head, acc, e, self.loc(node.pos))  # type: ignore[arg-type]
            return acc
        if head in ("total-time", "is-violated"):
            req = ":durative-actions" if head == "total-time" else ":preferences"
            self.unsupported(offset, req, f"'{head}' in a metric")
        return self.function_term(node, offset)

    # -- requirements -------------------------------------------------------

    def requirements_of(self, lst: SList) -> tuple[str, ...]:
        out: list[str] = []
        for it, p in zip(lst.items[1:], lst.ipos[1:]):
            if isinstance(it, SList) or not it.startswith(":"):
                self.fail(
                    p,
                    f"expected a requirement such as :strips, found '{self.show(it, p)}'",
                    "a requirement keyword (:strips, :typing, ...)",
                )
            if it in _UNSUPPORTED:
                self.unsupported(p, it, _UNSUPPORTED[it].capitalize())
            if it not in REQUIREMENTS and it not in _NUMERIC:
                known = sorted(REQUIREMENTS | _NUMERIC)
                self.fail(
                    p,
                    f"unknown requirement '{it}'{_hint(it, known)}",
                    "one of " + ", ".join(sorted(REQUIREMENTS)),
                )
            out.append(it)
        return tuple(out)

    # -- file skeleton --------------------------------------------------------

    def define(self, top: SList, kind: str) -> tuple[SList, str, int]:
        """The ``(define (kind NAME) ...)`` list, its name and name offset."""
        other = "problem" if kind == "domain" else "domain"
        form = f"(define ({kind} NAME) ...)"
        if not top.items:
            self.fail(0, f"empty input: no PDDL {kind} found", form)
        first, fpos = top.items[0], top.ipos[0]
        if isinstance(first, str):
            self.fail(
                fpos,
                f"unexpected text '{self.show(first, fpos)}' before the {kind}; "
                "PDDL must start with '(define'",
                form,
            )
        if not first.items or first.items[0] != "define":
            got = first.items[0] if first.items else ""
            off = first.ipos[0] if first.items else first.pos
            hint = _hint(got, ["define"]) if isinstance(got, str) else ""
            self.fail(
                off,
                f"expected 'define' after '(', found '{self.show(got, off)}'{hint}",
                form,
            )
        if len(top.items) > 1:
            p = top.ipos[1]
            self.fail(
                p,
                f"unexpected text after the end of the {kind}: '{self.show(top.items[1], p)}'",
                "end of input (is a ')' closing the define too early?)",
            )
        if len(first.items) < 2:
            self.fail(first.end, f"missing '({kind} NAME)' after 'define'", form)
        header, hpos = first.items[1], first.ipos[1]
        if not isinstance(header, SList) or not header.items:
            self.fail(hpos, f"expected '({kind} NAME)' after 'define'", f"({kind} NAME)")
        if header.items[0] != kind:
            if header.items[0] == other:
                self.fail(
                    header.ipos[0],
                    f"this is a PDDL {other}, not a {kind}",
                    f"({kind} NAME)",
                )
            word = header.items[0]
            hint = _hint(word, [kind]) if isinstance(word, str) else ""
            self.fail(
                header.ipos[0],
                f"expected '{kind}', found '{self.show(word, header.ipos[0])}'{hint}",
                f"({kind} NAME)",
            )
        if len(header.items) != 2:
            off = header.ipos[2] if len(header.items) > 2 else header.end
            self.fail(off, f"expected exactly one {kind} name", f"({kind} NAME)")
        name = self.name(header.items[1], header.ipos[1], f"a {kind} name")
        return first, name, header.ipos[1]

    def sections(
        self, define: SList, known: Sequence[str], kind: str
    ) -> list[tuple[str, SList, int]]:
        out: list[tuple[str, SList, int]] = []
        for it, p in zip(define.items[2:], define.ipos[2:]):
            if not isinstance(it, SList) or not it.items or not isinstance(it.items[0], str):
                self.fail(
                    p,
                    f"expected a section '(:keyword ...)', found '{self.show(it, p)}'",
                    "a section such as " + ", ".join(f"({k} ...)" for k in known[:4]),
                )
            key = it.items[0]
            assert isinstance(key, str)
            if key not in known:
                if key in (":durative-action", ":process", ":event"):
                    self.unsupported(p, ":durative-actions", f"'{key}' sections")
                if key == ":constraints":
                    self.unsupported(p, ":constraints", "'(:constraints ...)' sections")
                if key == ":timed-initial-literals":
                    self.unsupported(p, key, "timed initial literals")
                other = _PROBLEM_SECTIONS if kind == "domain" else _DOMAIN_SECTIONS
                extra = (
                    f" ('{key}' belongs in a {'problem' if kind == 'domain' else 'domain'})"
                    if key in other and key not in known
                    else ""
                )
                self.fail(
                    it.ipos[0],
                    f"unknown {kind} section '{key}'{_hint(key, known)}{extra}",
                    "one of " + ", ".join(known),
                )
            out.append((key, it, p))
        return out

    # -- domain -------------------------------------------------------------

    def domain(self, top: SList) -> Domain:
        define, name, _ = self.define(top, "domain")
        requirements: tuple[str, ...] = ()
        types: list[TypeDef] = []
        constants: list[ObjectDecl] = []
        predicates: list[PredicateDef] = []
        functions: list[FunctionDef] = []
        actions: list[Action] = []
        axioms: list[Axiom] = []
        loc = self.loc
        for key, sec, _pos in self.sections(define, _DOMAIN_SECTIONS, "domain"):
            if key == ":requirements":
                requirements += self.requirements_of(sec)
            elif key == ":types":
                for nm, ts, p in self.typed_list(sec, 1, variables=False, what="a type name"):
                    if len(ts) != 1:
                        self.fail(p, f"type '{nm}' cannot have an (either ...) parent", "one type")
                    if nm != "object":
                        types.append(TypeDef(nm, ts[0], loc(p)))
            elif key == ":constants":
                constants.extend(
                    ObjectDecl(nm, ts, loc(p))
                    for nm, ts, p in self.typed_list(sec, 1, variables=False, what="a constant")
                )
            elif key == ":predicates":
                for it, p in zip(sec.items[1:], sec.ipos[1:]):
                    lst = self.slist(it, p, "a predicate declaration '(name ?x - type ...)'")
                    if not lst.items:
                        self.fail(p, "empty predicate declaration '()'", "(name ?x - type ...)")
                    pn = self.name(lst.items[0], lst.ipos[0], "a predicate name")
                    params = tuple(
                        Parameter(v, t, loc(q))
                        for v, t, q in self.typed_list(lst, 1, variables=True, what="")
                    )
                    predicates.append(PredicateDef(pn, params, loc(lst.pos)))
            elif key == ":functions":
                functions.extend(self.functions_of(sec))
            elif key == ":action":
                actions.append(self.action(sec))
            else:  # ":derived"
                axioms.append(self.axiom(sec))
        return Domain(
            name,
            requirements,
            tuple(types),
            tuple(constants),
            tuple(predicates),
            tuple(functions),
            tuple(actions),
            tuple(axioms),
        )

    def functions_of(self, sec: SList) -> list[FunctionDef]:
        out: list[FunctionDef] = []
        pending: list[tuple[str, tuple[Parameter, ...], int]] = []
        items, ipos = sec.items, sec.ipos
        i, n = 1, len(items)
        while i < n:
            it = items[i]
            if it == "-":
                if i + 1 >= n:
                    self.fail(ipos[i], "a '-' must be followed by a type", "number")
                ftype = self.name(items[i + 1], ipos[i + 1], "a function type")
                if ftype != "number":
                    self.unsupported(ipos[i + 1], ":object-fluents", f"functions of type '{ftype}'")
                out.extend(FunctionDef(nm, ps, "number", self.loc(p)) for nm, ps, p in pending)
                pending = []
                i += 2
                continue
            lst = self.slist(it, ipos[i], "a function declaration '(name ?x - type ...)'")
            if not lst.items:
                self.fail(ipos[i], "empty function declaration '()'", "(name ?x - type ...)")
            fname = self.name(lst.items[0], lst.ipos[0], "a function name")
            params = tuple(
                Parameter(v, t, self.loc(q))
                for v, t, q in self.typed_list(lst, 1, variables=True, what="")
            )
            pending.append((fname, params, lst.pos))
            i += 1
        out.extend(FunctionDef(nm, ps, "number", self.loc(p)) for nm, ps, p in pending)
        return out

    def action(self, sec: SList) -> Action:
        items, ipos = sec.items, sec.ipos
        if len(items) < 2:
            self.fail(
                sec.end, "missing action name after ':action'", "(:action NAME :parameters ...)"
            )
        name = self.name(items[1], ipos[1], "an action name")
        params: tuple[Parameter, ...] = ()
        pre: Formula = And(())
        eff: Effect = EffectAnd(())
        seen: set[str] = set()
        i, n = 2, len(items)
        while i < n:
            key, kp = items[i], ipos[i]
            if isinstance(key, SList) or not key.startswith(":"):
                self.fail(
                    kp,
                    f"expected an action keyword, found '{self.show(key, kp)}'",
                    "one of " + ", ".join(_ACTION_KEYS),
                )
            if key not in _ACTION_KEYS:
                self.fail(
                    kp,
                    f"unknown action keyword '{key}'{_hint(key, _ACTION_KEYS)}",
                    "one of " + ", ".join(_ACTION_KEYS),
                )
            if key in seen:
                self.fail(kp, f"'{key}' given twice in action '{name}'", "each keyword once")
            seen.add(key)
            if i + 1 >= n:
                self.fail(
                    sec.end if sec.end >= 0 else kp,
                    f"'{key}' of action '{name}' has no value",
                    "a parameter list" if key == ":parameters" else "a '(...)' formula",
                )
            val, vp = items[i + 1], ipos[i + 1]
            if key == ":parameters":
                params = self.params(val, vp)
            elif key == ":precondition":
                pre = self.formula(val, vp)
            else:
                eff = self.effect(val, vp)
            i += 2
        return Action(name, params, pre, eff, self.loc(sec.pos))

    def axiom(self, sec: SList) -> Axiom:
        items, ipos = sec.items, sec.ipos
        if len(items) != 3:
            self.fail(
                ipos[3] if len(items) > 3 else (sec.end if sec.end >= 0 else sec.pos),
                f"':derived' takes a head and a body, found {len(items) - 1} part(s)",
                "(:derived (pred ?x - type ...) FORMULA)",
            )
        head = self.slist(items[1], ipos[1], "a head '(pred ?x - type ...)'")
        if not head.items:
            self.fail(ipos[1], "empty ':derived' head '()'", "(pred ?x - type ...)")
        pred = self.name(head.items[0], head.ipos[0], "a predicate name")
        params = tuple(
            Parameter(v, t, self.loc(q))
            for v, t, q in self.typed_list(head, 1, variables=True, what="")
        )
        body = self.formula(items[2], ipos[2])
        return Axiom(pred, params, body, self.loc(sec.pos))

    # -- problem ----------------------------------------------------------------

    def problem(self, top: SList) -> Problem:
        define, name, _ = self.define(top, "problem")
        domain_name: str | None = None
        requirements: tuple[str, ...] = ()
        objects: list[ObjectDecl] = []
        init: list[Atom] = []
        numeric: list[NumericInit] = []
        goal: Formula | None = None
        metric: Metric | None = None
        seen: dict[str, int] = {}
        for key, sec, pos in self.sections(define, _PROBLEM_SECTIONS, "problem"):
            if key in seen and key not in (":requirements", ":objects", ":init"):
                self.fail(pos, f"section '{key}' given twice", "each section once")
            seen[key] = pos
            if key == ":domain":
                if len(sec.items) != 2:
                    self.fail(sec.pos, "expected exactly one domain name", "(:domain NAME)")
                domain_name = self.name(sec.items[1], sec.ipos[1], "a domain name")
                self.domain_name_pos = sec.ipos[1]
            elif key == ":requirements":
                requirements += self.requirements_of(sec)
            elif key == ":objects":
                objects.extend(self.objects_of(sec))
            elif key == ":init":
                self.init_of(sec, init, numeric)
            elif key == ":goal":
                if len(sec.items) != 2:
                    off = sec.ipos[2] if len(sec.items) > 2 else sec.end
                    self.fail(off, "':goal' takes exactly one formula", "(:goal FORMULA)")
                goal = self.formula(sec.items[1], sec.ipos[1])
            else:  # ":metric"
                if len(sec.items) != 3 or sec.items[1] not in ("minimize", "maximize"):
                    self.fail(
                        sec.pos,
                        "malformed metric",
                        "(:metric minimize|maximize EXPRESSION)",
                    )
                direction: Literal["minimize", "maximize"] = (
                    "minimize" if sec.items[1] == "minimize" else "maximize"
                )
                metric = Metric(
                    direction, self.numeric_expr(sec.items[2], sec.ipos[2]), self.loc(sec.pos)
                )
        if domain_name is None:
            self.fail(define.ipos[1], f"problem '{name}' has no '(:domain NAME)'", "(:domain NAME)")
        if goal is None:
            self.fail(
                define.end if define.end >= 0 else define.pos,
                f"problem '{name}' has no '(:goal ...)'",
                "(:goal FORMULA)",
            )
        return Problem(
            name,
            domain_name,
            requirements,
            tuple(objects),
            tuple(dict.fromkeys(init)),
            tuple(numeric),
            goal,
            metric,
        )

    def objects_of(self, sec: SList) -> list[ObjectDecl]:
        loc = self.loc
        return [
            ObjectDecl(nm, ts, loc(p))
            for nm, ts, p in self.typed_list(sec, 1, variables=False, what="an object name")
        ]

    def init_of(self, sec: SList, init: list[Atom], numeric: list[NumericInit]) -> None:
        """Bulk path for ``:init``: plain atoms are built inline."""
        if isinstance(sec, BulkInit):
            for e, p in zip(sec.entries, sec.entry_pos):
                if type(e) is Atom:
                    init.append(e)
                elif type(e) is NumericInit:
                    numeric.append(e)
                else:
                    self.init_item(e, p, init, numeric)  # type: ignore[arg-type]
            return
        loc = self.loc
        append = init.append
        items, ipos = sec.items, sec.ipos
        for k in range(1, len(items)):
            it = items[k]
            if type(it) is SList:
                its = it.items
                if its:
                    head = its[0]
                    if type(head) is str and head not in _INIT_SPECIAL and head[0] not in "?:-":
                        for a in its[1:]:
                            if type(a) is not str or a[0] == ":" or a == "-" or a == "?":
                                break
                        else:
                            append(Atom(head, tuple(its[1:]), loc(it.pos)))  # type: ignore[arg-type]
                            continue
            self.init_item(it, ipos[k], init, numeric)

    def init_item(self, it: Node, p: int, init: list[Atom], numeric: list[NumericInit]) -> None:
        lst = self.slist(it, p, "an initial fact '(pred obj ...)'")
        if not lst.items:
            self.fail(p, "empty initial fact '()'", "(pred obj ...)")
        head = lst.items[0]
        if head == "=":
            if len(lst.items) != 3:
                self.arity(lst, 2, "(= (function obj ...) NUMBER)")
            if not isinstance(lst.items[1], SList):
                self.fail(
                    lst.ipos[1],
                    "equality facts are not allowed in ':init'",
                    "(= (function obj ...) NUMBER)",
                )
            fl = self.function_term(lst.items[1], lst.ipos[1])
            value = self.number(lst.items[2], lst.ipos[2])
            numeric.append(NumericInit(fl, value, self.loc(lst.pos)))
            return
        if head == "at" and len(lst.items) == 3 and _FLOAT.match(str(lst.items[1])):
            self.unsupported(p, ":timed-initial-literals", "timed initial literals")
        if head == "not":
            # Closed-world assumption: a negative initial fact says nothing new.
            self.arity(lst, 1, "(not (pred obj ...))")
            self.slist(lst.items[1], lst.ipos[1], "an atom after 'not'")
            return
        if head in ("and", "or", "forall", "exists", "when", "imply"):
            self.fail(p, f"'{head}' is not allowed in ':init'", "ground atoms (pred obj ...)")
        init.append(self.atom(lst))


_INIT_SPECIAL = frozenset({"=", "not", "at", "and", "or", "forall", "exists", "when", "imply"})


# ---------------------------------------------------------------------------
# Public API


def _tree(src: Source, kind: str, reader_only: bool) -> SList:
    """The located tree of ``src``: pyparsing skeleton, or the fast reader.

    Any failure of the skeleton grammar falls back to the fast reader, whose
    checks (and the interpreter's) produce the canonical located error, so
    both paths report the same message at the same place.
    """
    _check_prose(src, kind)
    if not reader_only:
        try:
            return parse_skeleton(src, kind)
        except (pp.ParseBaseException, PDDLSyntaxError):
            pass
    try:
        return read(src)
    except PDDLSyntaxError:
        _check_trailing(src, kind)
        raise


_LEADING = re.compile(r"(?:\s+|;[^\n]*)*")
_DEFINE = re.compile(r"\(\s*define\b", re.IGNORECASE)
_WRAPPED = (
    "; the PDDL seems to be wrapped in prose or a Markdown code fence: give only the "
    "'(define ...)' block (delta.pddl.extract_pddl does this)"
)


def _check_prose(src: Source, kind: str) -> None:
    """Refuse text before the first ``(`` (prose or a code fence around the PDDL)."""
    m = _LEADING.match(src.text)
    start = m.end() if m else 0
    if start >= len(src.text) or src.text[start] == "(":
        return
    word = src.text[start:].split(None, 1)[0][:30]
    extra = _WRAPPED if _DEFINE.search(src.text, start) else ""
    raise src.syntax_error(
        start,
        f"unexpected text '{word}' before the {kind}; PDDL must start with '(define'{extra}",
        f"(define ({kind} NAME) ...)",
    )


def _check_trailing(src: Source, kind: str) -> None:
    """Refuse text after the end of a complete ``(define ...)`` block."""
    from delta.pddl.extract import _block_end

    m = _LEADING.match(src.text)
    start = m.end() if m else 0
    end = _block_end(src.text, start)
    if end is None:
        return
    m = _LEADING.match(src.text, end)
    rest = m.end() if m else end
    if rest < len(src.text) and src.text[rest] not in "()":
        word = src.text[rest:].split(None, 1)[0][:30]
        raise src.syntax_error(
            rest,
            f"unexpected text '{word}' after the end of the {kind}{_WRAPPED}",
            "end of input",
        )


def _source(source: object, filename: str | None) -> Source:
    text, name = _read_text(source, filename)
    return Source(text, name)


def parse_domain(
    source: str | os.PathLike[str], *, filename: str | None = None, check: bool = True
) -> Domain:
    """Parse a PDDL domain (text or file) into a :class:`~delta.pddl.model.Domain`.

    With ``check`` (the default) the domain is also checked by
    :func:`~delta.pddl.checker.check_domain`, so the result is consistent.
    Raises :class:`~delta.errors.PDDLSyntaxError`,
    :class:`~delta.errors.PDDLSemanticError` (all issues at once) or
    :class:`~delta.errors.UnsupportedRequirementError`; ``InputError`` when a
    file cannot be read.
    """
    return _parse_domain(source, filename, check=check, reader_only=False)


def parse_problem(
    source: str | os.PathLike[str],
    domain: Domain | None = None,
    *,
    filename: str | None = None,
) -> Problem:
    """Parse a PDDL problem (text or file) into a :class:`~delta.pddl.model.Problem`.

    When ``domain`` is given the problem is checked against it
    (:func:`~delta.pddl.checker.check_problem`): undeclared objects,
    predicates, wrong arity, type mismatches, a different domain name, ...
    are all reported in one :class:`~delta.errors.PDDLSemanticError`.
    """
    return _parse_problem(source, domain, filename, reader_only=False)


def _parse_domain(
    source: object, filename: str | None, *, check: bool, reader_only: bool
) -> Domain:
    """:func:`parse_domain`; ``reader_only`` skips the pyparsing skeleton (tests)."""
    src = _source(source, filename)
    builder = _Builder(src)
    domain = builder.domain(_tree(src, "domain", reader_only))
    domain = _with_source(domain, src.file)
    if check:
        _check_domain(domain, src)
    return domain


def _parse_problem(
    source: object, domain: Domain | None, filename: str | None, *, reader_only: bool
) -> Problem:
    """:func:`parse_problem`; ``reader_only`` skips the pyparsing skeleton (tests)."""
    src = _source(source, filename)
    builder = _Builder(src)
    problem = builder.problem(_tree(src, "problem", reader_only))
    problem = _with_source(problem, src.file)
    if domain is not None:
        _check_problem(problem, domain, src, src.loc(builder.domain_name_pos))
    return problem


def _with_source(model: _M, file: str | None) -> _M:
    object.__setattr__(model, "source", file)
    return model
