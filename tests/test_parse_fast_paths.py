"""The reader's fast paths agree with the plain definitions they replace."""

from __future__ import annotations

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from delta.errors import PDDLSyntaxError
from delta.pddl._sexpr import _BAD, Source, new_loc
from delta.pddl.model import Loc


@given(
    file=st.one_of(st.none(), st.text(max_size=5)),
    line=st.integers(1, 10**6),
    column=st.integers(1, 10**4),
)
def test_new_loc_equals_the_constructor(file: str | None, line: int, column: int) -> None:
    fast, slow = new_loc(file, line, column), Loc(file, line, column)
    assert fast == slow
    assert hash(fast) == hash(slow)
    assert (fast.file, fast.line, fast.column) == (file, line, column)


def _first_bad(low: str) -> int | None:
    """The offset the character check must report (the plain regular-expression scan)."""
    for m in _BAD.finditer(low):
        if m.group()[0] != ";":
            return m.start()
    return None


_CHARS = st.text(alphabet=st.sampled_from("ab?-:;()\n\t \x00\x1c$%{é€"), max_size=40)


@given(_CHARS)
def test_character_check_reports_the_first_bad_character(text: str) -> None:
    src = Source(text, None)
    want = _first_bad(src.low)
    if want is None:
        src.check_characters()
        return
    with pytest.raises(PDDLSyntaxError) as info:
        src.check_characters()
    d = info.value.diagnostics[0]
    assert (d.line, d.column) == src.line_col(want)


def _closing_reference(low: str, start: int) -> int | None:
    depth = 0
    for m in re.finditer(r"[()]", low[start:]):
        if m.group() == "(":
            depth += 1
        elif depth == 0:
            return start + m.start()
        else:
            depth -= 1
    return None


@given(st.text(alphabet="() a;\n", max_size=30), st.data())
def test_closing_finds_the_matching_parenthesis(text: str, data: st.DataObject) -> None:
    src = Source(text, None)
    start = data.draw(st.integers(0, len(text)))
    want = _closing_reference(src.low, start)
    if want is None:
        with pytest.raises(PDDLSyntaxError):
            src.closing(start)
    else:
        assert src.closing(start) == want
