"""pyparsing grammar of the PDDL file skeleton (private).

The grammar recognises the structure of a domain or problem file::

    domain  := header section* ")"
    problem := header section* ")"
    header  := "(" "define" "(" KIND NAME ")"
    section := "(" KEY BODY ")"

Each is one pyparsing element: the header a custom token (:class:`_Header`,
one regular expression), a section the custom token :class:`_Section`, which
matches ``"(" KEY`` and has the fast located reader of
:mod:`delta.pddl._sexpr` read ``BODY`` (the contents of ``:predicates``,
``:action``, ``:objects``, ``:goal``, ...) up to the matching ``)``.  In a
problem, the body of ``(:init ...)`` goes to a bulk reader
(:func:`_read_init`) that builds the common simple facts directly.  This keeps
the grammar declarative while bulk sections (a 1 MB ``:init``) cost one
regular expression scan instead of one pyparsing match per token, and the
pyparsing work per file to a handful of matches.  The inner structure of a
section (an action's ``:parameters``, ``:precondition`` and ``:effect``, a
derived predicate's head and body) is checked by the interpreter in
:mod:`delta.pddl.parser`, which gives the precise message for every mistake;
matching it in the grammar as well would only cost time (a dozen pyparsing
matches per action).

The parse result is the same located :class:`~delta.pddl._sexpr.SList`
tree that :func:`delta.pddl._sexpr.read` builds, so the interpreter in
:mod:`delta.pddl.parser` is shared by both paths and produces identical
models.  When the grammar does not match, the caller re-reads the text with
the fast path, whose structural checks give the precise, canonical message.
"""

from __future__ import annotations

import re
import threading
from bisect import bisect_right
from typing import Any

import pyparsing as pp

from delta.pddl._sexpr import SList, Source, new_loc, read_items
from delta.pddl.model import Atom, FunctionTerm, NumericInit

__all__ = ["BulkInit", "parse_skeleton"]


class _Sym:
    """A located symbol produced by the grammar's terminal tokens."""

    __slots__ = ("pos", "text")

    def __init__(self, text: str, pos: int) -> None:
        self.text = text
        self.pos = pos


_OPEN_KEY = re.compile(r"\(\s*(:[^\s();?]+)")


class _Section(pp.Token):
    """A whole section ``(:keyword ...)``: the keyword by a regular expression, the
    rest (up to the matching ``)``) by the fast reader, or, with ``bulk_init``,
    an ``(:init ...)`` section by the bulk reader of initial facts."""

    def __init__(self, *, bulk_init: bool) -> None:
        super().__init__()
        self.name = "'(:keyword ...)'"
        self.errmsg = "Expected '(:keyword ...)'"
        self.mayReturnEmpty = False
        self.mayIndexError = False
        self.bulk_init = bulk_init
        self.src: Source | None = None

    def parseImpl(self, instring: str, loc: int, do_actions: bool = True) -> Any:
        m = _OPEN_KEY.match(instring, loc)
        if m is None:
            raise pp.ParseException(instring, loc, self.errmsg, self)
        src = self.src
        assert src is not None
        key = m.group(1)
        section: SList
        if self.bulk_init and key == ":init":
            section, end = _read_init(src, m.end())
            section.pos = loc
        else:
            section, end = read_items(src, m.end(), loc, until_close=True, depth=1)
        section.items.insert(0, key)
        section.ipos.insert(0, m.start(1))
        return end + 1, [section]


class _Header(pp.Token):
    """``(define (KIND NAME)``: the opening of a file, as ``(``, ``define`` and the
    located list ``(KIND NAME)``."""

    def __init__(self, kind: str) -> None:
        super().__init__()
        word = r"(?![^\s();?])"  # a word ends where the reader's token ends
        self.re = re.compile(
            rf"(\()\s*(define){word}\s*(\()\s*({re.escape(kind)}){word}"
            r"\s*([^\s();?:][^\s();?]*)\s*(\))"
        )
        self.name = f"'(define ({kind} NAME)'"
        self.errmsg = f"Expected {self.name}"
        self.mayReturnEmpty = False
        self.mayIndexError = False

    def parseImpl(self, instring: str, loc: int, do_actions: bool = True) -> Any:
        m = self.re.match(instring, loc)
        if m is None:
            raise pp.ParseException(instring, loc, self.errmsg, self)
        head = SList(m.start(3))
        head.end = m.start(6)
        head.items.extend(m.group(4, 5))
        head.ipos.extend((m.start(4), m.start(5)))
        return m.end(), [_Sym("(", m.start(1)), _Sym("define", m.start(2)), head]


_SIMPLE = re.compile(r"\s*(\()\s*([^\s()?:;\-][^\s()?;]*)((?:\s+[^\s();?]+)*)\s*\)")
_NUMERIC = re.compile(
    r"\s*(\()\s*=\s*(\()\s*([^\s()?:;\-][^\s()?;]*)((?:\s+[^\s();?]+)*)\s*\)"
    r"\s*([-+]?(?:\d+\.?\d*|\.\d+))\s*\)"
)
_SPACE = re.compile(r"\s*")
_SYMBOL = re.compile(r"\??[^\s();?]+|\?")
_INT = re.compile(r"[-+]?\d+$")
#: Floats from here up do not hold every integer exactly.
_EXACT_FLOAT = 2.0**53


def number_value(text: str) -> int | float:
    """The value of a PDDL number: an int for digits alone, else a float.

    A decimal whose fraction is zero and whose value a float would round
    (``100000000000000000000000.0``) is that integer, so costs stay exact.
    """
    if _INT.match(text):
        return int(text)
    value = float(text)
    whole, _, frac = text.partition(".")
    if abs(value) >= _EXACT_FLOAT and not frac.strip("0"):
        return int(whole)
    return value


_SPECIAL = frozenset({"=", "not", "at", "and", "or", "forall", "exists", "when", "imply"})


class BulkInit(SList):
    """The ``:init`` section read by the bulk path.

    ``entries`` holds, in text order, ready :class:`Atom` and
    :class:`NumericInit` objects for the common simple facts, and the located
    items (with ``entry_pos``) that need the general interpreter.
    """

    __slots__ = ("entries", "entry_pos")

    def __init__(self, pos: int) -> None:
        super().__init__(pos)
        self.entries: list[Atom | NumericInit | SList | str] = []
        self.entry_pos: list[int] = []


def _args_ok(args: list[str]) -> bool:
    return all(a[0] != ":" and a != "-" and a != "?" for a in args)


def _read_init(src: Source, loc: int) -> tuple[BulkInit, int]:
    """The body of ``(:init ...)`` from offset ``loc``: simple facts matched by one
    regex each.  Returns it and the offset of the closing ``)``."""
    src.check_characters()
    end = src.closing(loc)
    body = BulkInit(loc)
    entries = body.entries
    add = entries.append
    add_pos = body.entry_pos.append
    starts = src.line_starts()
    file = src.file
    low = src.low
    simple = _SIMPLE.match
    numeric = _NUMERIC.match
    pos = loc
    while True:
        m = simple(low, pos, end + 1)
        if m is not None:
            head, rest = m.group(2, 3)
            args = rest.split()
            if head not in _SPECIAL and ((":" not in rest and "-" not in rest) or _args_ok(args)):
                at = m.start(1)
                i = bisect_right(starts, at) - 1
                add(Atom(head, tuple(args), new_loc(file, i + 1, at - starts[i] + 1)))
                add_pos(at)
                pos = m.end()
                continue
        m = numeric(low, pos, end + 1)
        if m is not None:
            rest = m.group(4)
            args = rest.split()
            if (":" not in rest and "-" not in rest) or _args_ok(args):
                at, fat = m.start(1), m.start(2)
                num = m.group(5)
                value = number_value(num)
                i = bisect_right(starts, fat) - 1
                fl = FunctionTerm(
                    m.group(3), tuple(args), new_loc(file, i + 1, fat - starts[i] + 1)
                )
                i = bisect_right(starts, at) - 1
                add(NumericInit(fl, value, new_loc(file, i + 1, at - starts[i] + 1)))
                add_pos(at)
                pos = m.end()
                continue
        pos = _SPACE.match(low, pos).end()  # type: ignore[union-attr]
        if pos >= end:
            break
        if low[pos] == "(":
            inner, close = read_items(src, pos + 1, pos, until_close=True, depth=2)
            add(inner)
            add_pos(pos)
            pos = close + 1
        else:
            t = _SYMBOL.match(low, pos)
            assert t is not None
            add(t.group())
            add_pos(pos)
            pos = t.end()
    body.end = end
    return body, end


class _Terminal(pp.Token):
    """A regular-expression terminal returning located :class:`_Sym` tokens.

    Each group of the pattern becomes one token; without groups, the whole
    match does.  (A token class instead of ``Regex`` + parse action: the
    skeleton is matched for every file, so per-match overhead counts.)
    """

    def __init__(self, pattern: str, name: str) -> None:
        super().__init__()
        self.re = re.compile(pattern)
        self.groups = self.re.groups
        self.name = name
        self.errmsg = f"Expected {name}"
        self.mayReturnEmpty = False
        self.mayIndexError = False

    def parseImpl(self, instring: str, loc: int, do_actions: bool = True) -> Any:
        m = self.re.match(instring, loc)
        if m is None:
            raise pp.ParseException(instring, loc, self.errmsg, self)
        if not self.groups:
            return m.end(), [_Sym(m.group(), loc)]
        return m.end(), [_Sym(m.group(g), m.start(g)) for g in range(1, self.groups + 1)]


def _make_list(toks: pp.ParseResults) -> SList:
    """Assemble a located :class:`SList` from ``( piece... )``."""
    parts = list(toks)
    opening, closing = parts[0], parts[-1]
    assert isinstance(opening, _Sym) and isinstance(closing, _Sym)
    out = SList(opening.pos)
    out.end = closing.pos
    for t in parts[1:-1]:
        if isinstance(t, _Sym):
            out.items.append(t.text)
            out.ipos.append(t.pos)
        else:
            assert isinstance(t, SList)
            out.items.append(t)
            out.ipos.append(t.pos)
    return out


class _Grammar:
    """The compiled skeleton grammar; one instance per parse (it holds the source)."""

    def __init__(self) -> None:
        rp = _Terminal(r"\)", "')'")
        self.section = _Section(bulk_init=False)
        self.problem_section = _Section(bulk_init=True)
        self.domain = (_Header("domain") + pp.ZeroOrMore(self.section) + rp).set_parse_action(
            _make_list
        ) + pp.StringEnd()
        self.domain.parse_with_tabs()
        self.problem = (
            _Header("problem") + pp.ZeroOrMore(self.problem_section) + rp
        ).set_parse_action(_make_list) + pp.StringEnd()
        self.problem.parse_with_tabs()

    def parse(self, src: Source, kind: str) -> SList:
        self.section.src = src
        self.problem_section.src = src
        expr = self.domain if kind == "domain" else self.problem
        # The expression ends with StringEnd, so parse_all (which builds two more
        # elements on every call) would check nothing more.
        result = expr.parse_string(src.low)
        define = result[0]
        assert isinstance(define, SList)
        top = SList(-1)
        top.items.append(define)
        top.ipos.append(define.pos)
        return top


_LOCAL = threading.local()


def parse_skeleton(src: Source, kind: str) -> SList:
    """The located tree of ``src`` read through the pyparsing grammar.

    Raises :class:`pyparsing.ParseException` when the skeleton does not
    match, and :class:`~delta.errors.PDDLSyntaxError` from the fast reader
    inside a body; callers turn both into the canonical fast-path error.
    """
    grammar: _Grammar | None = getattr(_LOCAL, "grammar", None)
    if grammar is None:
        grammar = _LOCAL.grammar = _Grammar()
    return grammar.parse(src, kind)
