"""The grounder's fast GroundOperator constructor builds exactly what the constructor builds."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from delta.planning.task import GroundOperator, _new_ground_operator

_ids = st.lists(st.integers(min_value=0, max_value=80), max_size=6, unique=True).map(
    lambda xs: tuple(sorted(xs))
)


@given(pre=_ids, pre_neg=_ids, add=_ids, delete=_ids, cost=st.integers(0, 5))
def test_fast_operator_equals_constructor(
    pre: tuple[int, ...],
    pre_neg: tuple[int, ...],
    add: tuple[int, ...],
    delete: tuple[int, ...],
    cost: int,
) -> None:
    fast = _new_ground_operator("pick", ("robot", "cup"), pre, pre_neg, add, delete, cost)
    slow = GroundOperator("pick", ("robot", "cup"), pre, pre_neg, add, delete, cost, ())
    assert fast == slow
    assert hash(fast) == hash(slow)
    for name in GroundOperator.__slots__:
        assert getattr(fast, name) == getattr(slow, name), name
    state = sum(1 << i for i in pre)
    assert fast.applicable(state) == slow.applicable(state)
    assert fast.apply(state) == slow.apply(state)
