"""Fast located S-expression reader shared by the PDDL parser (private).

The reader scans the (lower-cased) text with one compiled regular expression
and builds the nested lists with an explicit stack, so it never recurses and
cannot hit Python's recursion limit.  Every list and symbol keeps the offset
of its first character; :class:`Source` turns offsets into
:class:`~delta.pddl.model.Loc` values and into :class:`~delta.errors.Diagnostic`
records with the offending source line.
"""

from __future__ import annotations

import re
from bisect import bisect_right

from delta.errors import Diagnostic, PDDLSyntaxError
from delta.pddl.model import Loc

#: Deepest nesting accepted; deeper input is refused with a syntax error.
MAX_DEPTH = 200

_TOKEN = re.compile(r"(\s*)([()]|;[^\n]*|\??[^\s();?]+|\?)")
#: The characters PDDL text may contain (a regular-expression class).
_CHARS = r"\s\w()\-:?.=<>+*/!@;"
#: Characters that cannot appear in PDDL outside comments (comments are matched to skip them).
_BAD = re.compile(rf";[^\n]*|[^{_CHARS}]")
#: The ASCII characters of ``_CHARS``, as bytes (for a fast whole-text check).
_ASCII_OK = bytes(i for i in range(128) if re.match(f"[{_CHARS}]", chr(i)))
_COMMENT = re.compile(r";[^\n]*")

_new_object = object.__new__
_SET_FILE = vars(Loc)["file"].__set__
_SET_LINE = vars(Loc)["line"].__set__
_SET_COLUMN = vars(Loc)["column"].__set__


def new_loc(file: str | None, line: int, column: int) -> Loc:
    """``Loc(file, line, column)``, built faster (the parser makes one per model object).

    Sets the slots directly, skipping the frozen dataclass's ``__init__``; the
    result equals (and hashes like) the one of the constructor.
    """
    loc: Loc = _new_object(Loc)
    _SET_FILE(loc, file)
    _SET_LINE(loc, line)
    _SET_COLUMN(loc, column)
    return loc


_NEWLINE = re.compile(r"\n")


class SList:
    """A parenthesised list: ``items`` (``str`` or :class:`SList`), their offsets."""

    __slots__ = ("end", "ipos", "items", "pos")

    def __init__(self, pos: int) -> None:
        self.pos = pos
        self.end = -1
        self.items: list[str | SList] = []
        self.ipos: list[int] = []

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"SList({self.pos}, {self.items!r})"


class Source:
    """A source text with its file name; converts offsets to locations."""

    __slots__ = ("_checked", "_starts", "file", "low", "text")

    def __init__(self, text: str, file: str | None) -> None:
        self.text = text
        low = text.lower()
        if len(low) != len(text):  # a few characters lower-case to two; keep offsets
            low = "".join(c if len(c.lower()) != 1 else c.lower() for c in text)
        if ";" in low:  # blank comments out, keeping every offset
            low = _COMMENT.sub(lambda m: " " * len(m.group()), low)
        self.low = low
        """The text lower-cased, with comments replaced by spaces (same offsets)."""
        self.file = file
        self._starts: list[int] | None = None
        self._checked = False

    def check_characters(self) -> None:
        """Raise a syntax error at the first character that cannot appear in PDDL."""
        if self._checked:
            return
        low = self.low
        # Fast path: ASCII text made only of accepted characters has nothing to
        # report; otherwise the scan below finds the first offending character.
        if low.isascii() and not low.encode("ascii").translate(None, _ASCII_OK):
            self._checked = True
            return
        for m in _BAD.finditer(low):
            ch = m.group()
            if ch[0] != ";":
                raise self.syntax_error(
                    m.start(),
                    f"unexpected character {ch!r}",
                    "a name, a ?variable, a number, '(' or ')'",
                )
        self._checked = True

    def tokens(self, start: int = 0, end: int | None = None) -> tuple[list[str], list[int]]:
        """The tokens (comments dropped) of ``text[start:end]`` and their offsets."""
        toks: list[str] = []
        offs: list[int] = []
        add_tok = toks.append
        add_off = offs.append
        at = start
        found = (
            _TOKEN.findall(self.low, start) if end is None else _TOKEN.findall(self.low, start, end)
        )
        for ws, tok in found:
            at += len(ws)
            if tok[0] != ";":
                add_tok(tok)
                add_off(at)
            at += len(tok)
        return toks, offs

    def closing(self, start: int) -> int:
        """Offset of the ``)`` closing the list whose contents start at ``start``."""
        low = self.low
        depth = 0  # lists opened and not yet closed since ``start``
        pos = start
        while True:
            close = low.find(")", pos)
            if close < 0:
                raise self.syntax_error(len(self.text), "unbalanced parentheses", "')'")
            depth += low.count("(", pos, close)
            if depth == 0:
                return close
            depth -= 1
            pos = close + 1

    def line_starts(self) -> list[int]:
        """Offsets at which each line starts."""
        return self._line_starts()

    def _line_starts(self) -> list[int]:
        if self._starts is None:
            self._starts = [0] + [m.end() for m in _NEWLINE.finditer(self.text)]
        return self._starts

    def line_col(self, offset: int) -> tuple[int, int]:
        """1-based line and column of ``offset``."""
        starts = self._line_starts()
        i = bisect_right(starts, offset) - 1
        return i + 1, offset - starts[i] + 1

    def loc(self, offset: int) -> Loc:
        """The :class:`Loc` of ``offset``."""
        starts = self._starts
        if starts is None:
            starts = self._line_starts()
        i = bisect_right(starts, offset) - 1
        return new_loc(self.file, i + 1, offset - starts[i] + 1)

    def line_text(self, line: int) -> str:
        """The text of 1-based ``line`` (without its newline)."""
        starts = self._line_starts()
        if not 1 <= line <= len(starts):
            return ""
        begin = starts[line - 1]
        end = starts[line] - 1 if line < len(starts) else len(self.text)
        return self.text[begin:end].rstrip("\r")

    def diagnostic(self, offset: int, message: str, expected: str | None = None) -> Diagnostic:
        """A :class:`Diagnostic` at ``offset`` with the source line as text."""
        offset = max(0, min(offset, len(self.text)))
        line, col = self.line_col(offset)
        return Diagnostic(
            message,
            file=self.file,
            line=line,
            column=col,
            text=self.line_text(line),
            expected=expected,
        )

    def syntax_error(
        self, offset: int, message: str, expected: str | None = None
    ) -> PDDLSyntaxError:
        """A :class:`PDDLSyntaxError` with one diagnostic at ``offset``."""
        return PDDLSyntaxError(diagnostics=[self.diagnostic(offset, message, expected)])

    def snippet(self, node: str | SList, offset: int, limit: int = 40) -> str:
        """A short excerpt of the original text of ``node`` for messages."""
        if isinstance(node, SList):
            end = node.end + 1 if node.end >= 0 else offset + limit
            s = self.text[node.pos : min(end, node.pos + limit)]
            s = " ".join(s.split())
            return s + ("..." if end - node.pos > limit else "")
        return self.text[offset : offset + len(node)]


def read(src: Source) -> SList:
    """Read every top-level form of ``src``; returns a pseudo-list holding them.

    Raises :class:`~delta.errors.PDDLSyntaxError` for unbalanced parentheses,
    characters that cannot appear in PDDL, and nesting deeper than
    :data:`MAX_DEPTH`.
    """
    top, _ = read_items(src, 0, -1, until_close=False)
    return top


def read_items(
    src: Source, start: int, pos: int, *, until_close: bool, depth: int = 0
) -> tuple[SList, int]:
    """Read items from offset ``start``; returns them as an :class:`SList` at ``pos``.

    With ``until_close`` reading stops at the ``)`` that closes the enclosing
    list (its offset is returned, and stored as ``end``); otherwise at the end
    of the text (a stray ``)`` is an error).  ``depth`` is the nesting level
    of the enclosing list, counted against :data:`MAX_DEPTH`.
    """
    top = SList(pos)
    cur = top
    stack: list[SList] = []
    push = stack.append
    pop = stack.pop
    limit = MAX_DEPTH - depth
    src.check_characters()
    low = src.low
    if until_close:
        end = src.closing(start)
        found = _TOKEN.findall(low, start, end + 1)
    else:
        found = _TOKEN.findall(low)
    items = cur.items
    ipos = cur.ipos
    # One pass over (whitespace, token) pairs; ``at`` is the offset of ``tok``.
    at = start
    for ws, tok in found:
        at += len(ws)
        if tok == "(":
            new = SList(at)
            items.append(new)
            ipos.append(at)
            push(cur)
            cur = new
            items = new.items
            ipos = new.ipos
            if len(stack) > limit:
                raise src.syntax_error(
                    at,
                    f"parentheses nested more than {MAX_DEPTH} levels deep",
                    "a shallower formula",
                )
        elif tok == ")":
            if not stack:
                if until_close:
                    top.end = at
                    return top, at
                raise _stray_close(src, top, at)
            cur.end = at
            cur = pop()
            items = cur.items
            ipos = cur.ipos
        elif tok[0] != ";":  # comments are blanked in ``low``; kept for safety
            items.append(tok)
            ipos.append(at)
        at += len(tok)
    if stack and not until_close:
        misplaced = _misplaced_section(stack[1] if len(stack) > 1 else cur)
        if misplaced is not None:
            owner, inner = misplaced
            oline, ocol = src.line_col(owner.pos)
            raise src.syntax_error(
                inner.pos,
                f"unbalanced parentheses: '{src.snippet(inner, inner.pos, 24)}' starts inside "
                f"'{src.snippet(owner, owner.pos, 24)}' (line {oline}, column {ocol}), "
                "which is never closed; a ')' is probably missing before this point",
                "')' closing the previous section",
            )
    if stack or until_close:
        opened = cur if stack else top
        if opened.pos < 0:  # pragma: no cover - until_close always has a real list
            opened = top
        line, col = src.line_col(max(opened.pos, 0))
        raise src.syntax_error(
            len(src.text),
            f"unbalanced parentheses: end of input reached with {len(stack) + until_close} "
            f"list(s) still open; the innermost, '{src.snippet(opened, opened.pos, 30)}' at "
            f"line {line}, column {col}, is never closed",
            "')'",
        )
    return top, len(src.text)


#: Keywords that open a top-level section of a domain or problem.
SECTION_KEYWORDS = frozenset(
    {
        ":requirements",
        ":types",
        ":constants",
        ":predicates",
        ":functions",
        ":action",
        ":derived",
        ":durative-action",
        ":domain",
        ":objects",
        ":init",
        ":goal",
        ":metric",
    }
)


def _misplaced_section(define: SList) -> tuple[SList, SList] | None:
    """The first section nested inside another section of ``define`` (a missing ')')."""
    for sec in define.items:
        if not isinstance(sec, SList):
            continue
        for inner in sec.items[1:]:
            if isinstance(inner, SList) and inner.items and inner.items[0] in SECTION_KEYWORDS:
                return sec, inner
    return None


def _stray_close(src: Source, top: SList, at: int) -> PDDLSyntaxError:
    """The error for a ``)`` that closes nothing, located where the text went wrong."""
    first = next((it for it in top.items if isinstance(it, SList)), None)
    if first is not None and first.end >= 0 and first.end < at and len(top.items) > 1:
        line, col = src.line_col(first.pos)
        return src.syntax_error(
            first.end,
            f"unbalanced parentheses: '{src.snippet(first, first.pos, 24)}' (line {line}, "
            f"column {col}) is closed here, but more text follows; there is probably one "
            "')' too many before this point",
            "no ')' here, or one fewer ')' earlier",
        )
    return src.syntax_error(
        at,
        "unbalanced parentheses: this ')' closes nothing",
        "'(' before it, or no ')' here",
    )
