"""Semantic checks of PDDL models: every inconsistency of a file in one pass.

Public API::

    check_domain(domain) -> None
    check_problem(problem, domain) -> None

Both raise :class:`~delta.errors.PDDLSemanticError` carrying one
:class:`~delta.errors.Diagnostic` per problem found (undefined predicates,
types, objects or constants, wrong arity, argument type mismatches, duplicate
names, undeclared variables, a problem written for another domain, ...), each
located with the ``loc`` of the offending model node and, where the source
file can be read, the source line.  Messages are written for a reader (often
an LLM repairing its own output) and suggest the closest declared name.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

from delta.errors import Diagnostic, PDDLSemanticError
from delta.pddl._sexpr import Source
from delta.pddl.model import (
    Action,
    And,
    Atom,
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
    Or,
    Parameter,
    PredicateDef,
    Problem,
    When,
)

__all__ = ["check_domain", "check_problem"]

#: At most this many diagnostics are kept (the rest are counted).
_MAX_DIAGNOSTICS = 100

_DOMAIN_NAME = re.compile(r"\(\s*:domain\s+([^\s()]+)")

_Env = Mapping[str, tuple[str, ...]]


def _did_you_mean(word: str, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


def _describe_params(params: tuple[Parameter, ...]) -> str:
    if not params:
        return "no arguments"
    return " ".join(f"{p.name} - {p.type}" for p in params)


class _Checker:
    """Collects diagnostics for one domain (and optionally one problem)."""

    def __init__(self, domain: Domain, src: Source | None) -> None:
        self.domain = domain
        self.src = src
        self.diags: list[Diagnostic] = []
        # type -> its parents (a type declared under several parents has them all)
        self.types: dict[str, tuple[str, ...]] = domain.type_parents()
        self.known_types = set(self.types) | {"object"}
        self.predicates: dict[str, PredicateDef] = {}
        for p in domain.predicates:
            self.predicates.setdefault(p.name, p)
        self.functions: dict[str, FunctionDef] = {}
        for f in domain.functions:
            self.functions.setdefault(f.name, f)
        self.constants: dict[str, tuple[str, ...]] = {}
        for c in domain.constants:
            self.constants.setdefault(c.name, c.types)
        self.derived = {a.predicate for a in domain.axioms}
        self._ancestors: dict[str, frozenset[str]] = {}
        self._compat: dict[tuple[tuple[str, ...], tuple[str, ...]], bool] = {}
        self.objects: dict[str, tuple[str, ...]] = dict(self.constants)
        self.scope = "the domain"

    # -- reporting ---------------------------------------------------------------

    def report(self, loc: Loc | None, message: str, expected: str | None = None) -> None:
        file = loc.file if loc else (self.src.file if self.src else None)
        line = loc.line if loc else None
        col = loc.column if loc else None
        text = self.src.line_text(line) if (self.src is not None and line is not None) else None
        self.diags.append(Diagnostic(message, file, line, col, text, expected))

    def raise_if_any(self) -> None:
        if self.diags:
            n = len(self.diags)
            diags = self.diags
            if n > _MAX_DIAGNOSTICS:
                diags = diags[:_MAX_DIAGNOSTICS]
                diags.append(
                    Diagnostic(
                        f"... and {n - _MAX_DIAGNOSTICS} more semantic errors (not shown)",
                        file=diags[0].file,
                    )
                )
            head = f"{n} semantic error{'s' if n != 1 else ''}:\n"
            raise PDDLSemanticError(head + "\n".join(d.format() for d in diags), diags)

    # -- types ----------------------------------------------------------------------

    def ancestors(self, t: str) -> frozenset[str]:
        got = self._ancestors.get(t)
        if got is None:
            got = frozenset(self.domain.supertypes(t))
            self._ancestors[t] = got
        return got

    def compatible(self, have: tuple[str, ...], want: tuple[str, ...]) -> bool:
        key = (have, want)
        ok = self._compat.get(key)
        if ok is None:
            wanted = set(want)
            ok = (
                "object" in wanted
                or not self.known_types.issuperset(have)  # already reported as undeclared
                or not self.known_types.issuperset(want)
                or all(self.ancestors(h) & wanted for h in have)
            )
            self._compat[key] = ok
        return ok

    def check_type_ref(self, t: str, loc: Loc | None, what: str) -> None:
        if t not in self.known_types:
            self.report(
                loc,
                f"type '{t}' of {what} is not declared{_did_you_mean(t, self.known_types)}",
                "a type listed in (:types ...)",
            )

    def check_params(
        self, params: tuple[Parameter, ...], what: str, *, unique: bool = True
    ) -> None:
        seen: set[str] = set()
        for p in params:
            if unique and p.name in seen:
                self.report(p.loc, f"variable '{p.name}' is declared twice in {what}", None)
            seen.add(p.name)
            for t in p.types:
                self.check_type_ref(t, p.loc, f"'{p.name}' in {what}")

    # -- domain ----------------------------------------------------------------------

    def check_domain(self) -> None:
        d = self.domain
        seen: set[tuple[str, str]] = set()
        for t in d.types:
            # A type may be listed under several parents (it is a subtype of
            # each, as Fast Downward reads it); the same pair twice is a slip.
            if (t.name, t.parent) in seen:
                self.report(
                    t.loc,
                    f"type '{t.name}' is declared twice with parent '{t.parent}'",
                    "each type once per parent",
                )
            seen.add((t.name, t.parent))
        for t in d.types:
            if t.parent not in self.known_types:
                self.report(
                    t.loc,
                    f"type '{t.name}' has undeclared parent type '{t.parent}'"
                    f"{_did_you_mean(t.parent, self.known_types)}",
                    "a declared type (or object)",
                )
        reported: set[str] = set()
        for t in d.types:
            if t.name not in reported and t.name in self.ancestors(t.parent):
                reported.add(t.name)
                self.report(t.loc, f"type '{t.name}' is its own ancestor (cycle)", None)
        self.check_decls(d.constants, "constant")
        self._dups((p.name, p.loc) for p in d.predicates)("predicate")
        for p in d.predicates:
            self.check_params(p.params, f"predicate '{p.name}'", unique=False)
        self._dups((f.name, f.loc) for f in d.functions)("function")
        for f in d.functions:
            self.check_params(f.params, f"function '{f.name}'", unique=False)
        self._dups((a.name, a.loc) for a in d.actions)("action")
        for a in d.actions:
            self.check_action(a)
        for ax in d.axioms:
            what = f"the derived predicate '{ax.predicate}'"
            self.check_params(ax.params, what)
            pd = self.predicates.get(ax.predicate)
            if pd is None:
                self.report(
                    ax.loc,
                    f"derived predicate '{ax.predicate}' is not declared in (:predicates ...)"
                    f"{_did_you_mean(ax.predicate, self.predicates)}",
                    "a declared predicate",
                )
            elif pd.arity != len(ax.params):
                self.report(
                    ax.loc,
                    f"derived predicate '{ax.predicate}' has {len(ax.params)} parameter(s) but "
                    f"is declared with {pd.arity} ({_describe_params(pd.params)})",
                    f"{pd.arity} parameter(s)",
                )
            self.scope = what
            self.formula(ax.body, {p.name: p.types for p in ax.params})

    def _dups(self, pairs: Iterable[tuple[str, Loc | None]]):  # type: ignore[no-untyped-def]
        items = list(pairs)

        def run(kind: str) -> None:
            seen: set[str] = set()
            for name, loc in items:
                if name in seen:
                    self.report(loc, f"{kind} '{name}' is declared twice", f"each {kind} once")
                seen.add(name)

        return run

    def check_decls(self, decls: Iterable[object], kind: str) -> None:
        seen: set[str] = set()
        for o in decls:
            name: str = o.name  # type: ignore[attr-defined]
            loc: Loc | None = o.loc  # type: ignore[attr-defined]
            types: tuple[str, ...] = o.types  # type: ignore[attr-defined]
            if name in seen:
                self.report(loc, f"{kind} '{name}' is declared twice", f"each {kind} once")
            seen.add(name)
            for t in types:
                self.check_type_ref(t, loc, f"{kind} '{name}'")

    def check_action(self, a: Action) -> None:
        what = f"action '{a.name}'"
        self.check_params(a.params, what)
        self.scope = what
        env = {p.name: p.types for p in a.params}
        self.formula(a.precondition, env)
        self.effect(a.effect, env)

    # -- formulas --------------------------------------------------------------------

    def term_types(self, term: str, env: _Env, loc: Loc | None) -> tuple[str, ...] | None:
        if term[0] == "?":
            got = env.get(term)
            if got is None:
                bound = ", ".join(sorted(env)) or "none"
                self.report(
                    loc,
                    f"variable '{term}' is not declared in {self.scope}"
                    f"{_did_you_mean(term, env)} (variables in scope: {bound})",
                    "a parameter of the action or of an enclosing forall/exists",
                )
            return got
        got = self.objects.get(term)
        if got is None:
            where = (
                "in (:objects ...) or the domain's (:constants ...)"
                if self.scope == "the problem"
                else "in the domain's (:constants ...)"
            )
            self.report(
                loc,
                f"object '{term}' is not declared {where}{_did_you_mean(term, self.objects)}",
                "a declared object or constant",
            )
        return got

    def atom(self, a: Atom, env: _Env, *, effect: bool = False) -> None:
        if a.predicate == "=":
            if len(a.args) != 2:
                self.report(a.loc, f"equality takes 2 arguments, found {len(a.args)}", "(= a b)")
            for t in a.args:
                self.term_types(t, env, a.loc)
            return
        pd = self.predicates.get(a.predicate)
        if pd is None:
            self.report(
                a.loc,
                f"predicate '{a.predicate}' is not declared"
                f"{_did_you_mean(a.predicate, self.predicates)}",
                "a predicate from (:predicates ...)",
            )
            for t in a.args:
                self.term_types(t, env, a.loc)
            return
        if effect and a.predicate in self.derived:
            self.report(
                a.loc,
                f"derived predicate '{a.predicate}' cannot be changed by an effect",
                "a basic (non-derived) predicate",
            )
        if len(a.args) != len(pd.params):
            self.report(
                a.loc,
                f"predicate '{a.predicate}' takes {len(pd.params)} argument(s) "
                f"({_describe_params(pd.params)}), found {len(a.args)} in {a}",
                f"{len(pd.params)} argument(s)",
            )
            for t in a.args:
                self.term_types(t, env, a.loc)
            return
        objects = self.objects
        compat = self._compat
        for i, (t, p) in enumerate(zip(a.args, pd.params)):
            # term_types and compatible, with their common case inlined
            have = env.get(t) if t[0] == "?" else objects.get(t)
            if have is None:
                self.term_types(t, env, a.loc)  # reports the undeclared term
                continue
            ok = compat.get((have, p.types))
            if ok is None:
                ok = self.compatible(have, p.types)
            if not ok:
                shown = have[0] if len(have) == 1 else "(either " + " ".join(have) + ")"
                self.report(
                    a.loc,
                    f"argument {i + 1} of '{a.predicate}' in {a} is '{t}' of type '{shown}', "
                    f"but '{a.predicate}' expects type '{p.type}' there",
                    f"an argument of type '{p.type}'",
                )

    def formula(self, f: Formula, env: _Env) -> None:
        if isinstance(f, Atom):
            self.atom(f, env)
        elif isinstance(f, Not):
            self.formula(f.arg, env)
        elif isinstance(f, And | Or):
            for p in f.parts:
                self.formula(p, env)
        elif isinstance(f, Imply):
            self.formula(f.antecedent, env)
            self.formula(f.consequent, env)
        elif isinstance(f, Exists | Forall):
            kind = "exists" if isinstance(f, Exists) else "forall"
            self.check_params(f.params, f"a '{kind}' in {self.scope}")
            self.formula(f.body, {**env, **{p.name: p.types for p in f.params}})

    def effect(self, e: Effect, env: _Env) -> None:
        if isinstance(e, Atom):
            self.atom(e, env, effect=True)
        elif isinstance(e, Not):
            if isinstance(e.arg, Atom):
                self.atom(e.arg, env, effect=True)
            else:
                self.formula(e.arg, env)
        elif isinstance(e, EffectAnd):
            for p in e.parts:
                self.effect(p, env)
        elif isinstance(e, When):
            self.formula(e.condition, env)
            self.effect(e.effect, env)
        elif isinstance(e, ForallEffect):
            self.check_params(e.params, f"a 'forall' in {self.scope}")
            self.effect(e.effect, {**env, **{p.name: p.types for p in e.params}})
        elif isinstance(e, Increase):
            self.function_term(e.fluent, env)
            if isinstance(e.amount, FunctionTerm):
                self.function_term(e.amount, env)
            elif e.amount < 0:
                self.report(e.loc, f"action costs must not be negative, found {e.amount}", ">= 0")

    def function_term(self, ft: FunctionTerm, env: _Env) -> None:
        fd = self.functions.get(ft.name)
        if fd is None:
            extra = (
                "; declare it with (:functions (total-cost) - number)"
                if ft.name == "total-cost"
                else _did_you_mean(ft.name, self.functions)
            )
            self.report(
                ft.loc,
                f"function '{ft.name}' is not declared{extra}",
                "a function from (:functions ...)",
            )
            return
        if len(ft.args) != len(fd.params):
            self.report(
                ft.loc,
                f"function '{ft.name}' takes {len(fd.params)} argument(s) "
                f"({_describe_params(fd.params)}), found {len(ft.args)}",
                f"{len(fd.params)} argument(s)",
            )
            return
        for i, (t, p) in enumerate(zip(ft.args, fd.params)):
            have = self.term_types(t, env, ft.loc)
            if have is not None and not self.compatible(have, p.types):
                self.report(
                    ft.loc,
                    f"argument {i + 1} of function '{ft.name}' is '{t}' of type "
                    f"'{have[0]}', but it expects type '{p.type}'",
                    f"an argument of type '{p.type}'",
                )

    def numeric(self, e: NumericExpr) -> None:
        if isinstance(e, FunctionTerm):
            self.function_term(e, {})
        elif not isinstance(e, int | float):
            self.numeric(e.left)
            self.numeric(e.right)

    # -- problem ------------------------------------------------------------------------

    def check_problem(self, p: Problem, domain_name_loc: Loc | None) -> None:
        self.scope = "the problem"
        if p.domain_name != self.domain.name:
            self.report(
                domain_name_loc,
                f"problem '{p.name}' is for domain '{p.domain_name}', "
                f"but the domain given is '{self.domain.name}'",
                f"(:domain {self.domain.name})",
            )
        self.check_decls(p.objects, "object")
        for o in p.objects:
            prev = self.constants.get(o.name)
            if prev is not None and prev != o.types:
                self.report(
                    o.loc,
                    f"object '{o.name}' is also a domain constant of another type ('{prev[0]}')",
                    "a new name, or the constant's type",
                )
        objects = dict(self.constants)
        for o in p.objects:
            objects.setdefault(o.name, o.types)
        self.objects = objects
        self.init(p.init)
        for n in p.numeric_init:
            self.function_term(n.fluent, {})
        self.formula(p.goal, {})
        if p.metric is not None:
            self.metric(p.metric)

    def metric(self, m: Metric) -> None:
        self.numeric(m.expression)

    def init(self, facts: tuple[Atom, ...]) -> None:
        preds = self.predicates
        objects = self.objects
        compatible = self.compatible
        derived = self.derived
        for a in facts:
            pd = preds.get(a.predicate)
            if pd is None or len(a.args) != len(pd.params) or a.predicate in derived:
                self.init_slow(a)
                continue
            for t, prm in zip(a.args, pd.params):
                have = objects.get(t)
                if have is None or not compatible(have, prm.types):
                    self.init_slow(a)
                    break

    def init_slow(self, a: Atom) -> None:
        variables = [t for t in a.args if t[0] == "?"]
        if variables:
            self.report(
                a.loc,
                f"initial fact {a} contains the variable '{variables[0]}'; "
                "(:init ...) facts must be ground",
                "object names only",
            )
            return
        if a.predicate in self.derived:
            self.report(
                a.loc,
                f"derived predicate '{a.predicate}' cannot be listed in (:init ...)",
                "a basic predicate",
            )
            return
        self.atom(a, {})


def _source_of(file: str | None) -> Source | None:
    if not file:
        return None
    try:
        return Source(Path(file).read_text(encoding="utf-8-sig", errors="replace"), file)
    except (OSError, ValueError):
        return None


def _check_domain(domain: Domain, src: Source | None) -> None:
    c = _Checker(domain, src)
    c.check_domain()
    c.raise_if_any()


def _check_problem(
    problem: Problem, domain: Domain, src: Source | None, domain_name_loc: Loc | None = None
) -> None:
    c = _Checker(domain, src)
    c.check_problem(problem, domain_name_loc)
    c.raise_if_any()


def check_domain(domain: Domain) -> None:
    """Check ``domain``; raise :class:`~delta.errors.PDDLSemanticError` listing every issue."""
    _check_domain(domain, _source_of(domain.source))


def check_problem(problem: Problem, domain: Domain) -> None:
    """Check ``problem`` against ``domain``; raise one error listing every issue.

    The domain itself is not re-checked (use :func:`check_domain`).
    """
    src = _source_of(problem.source)
    loc = None
    if src is not None:
        m = _DOMAIN_NAME.search(src.low)
        if m is not None:
            loc = src.loc(m.start(1))
    _check_problem(problem, domain, src, loc)
