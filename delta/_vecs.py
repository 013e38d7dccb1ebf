"""A list-backed stand-in for ``librt.vecs``, used when the planner runs from source.

The compiled planner modules keep their arrays in ``librt.vecs.vec[i64]``:
native-int vectors that mypyc indexes as plain memory.  Interpreted, such a
vector is slower than a Python list, so when those modules are executed from
their ``.py`` files (no compiler at install time, ``DELTA_PURE_PYTHON=1``, or
a source edited after the build), :mod:`delta._native` has their
``from librt.vecs import ...`` resolve to this module instead: ``vec[T](...)``
makes a list and ``append`` appends in place.  The modules only use what both
provide (construction, indexing, slicing, ``len``, iteration, ``append``), so
results are identical.  This module is never compiled.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, TypeVar

__all__ = ["append", "vec"]

T = TypeVar("T")


class vec:  # the name of the type it stands in for
    """``vec[T](items=())`` -> ``list(items)`` (the item type is not checked)."""

    def __class_getitem__(cls, item: Any) -> type[list[Any]]:
        return list

    def __new__(cls, items: Iterable[Any] = (), *, capacity: int = 0) -> list[Any]:  # type: ignore[misc]
        return list(items)


def append(v: list[T], o: T) -> list[T]:
    """Append ``o`` to ``v`` in place and return ``v`` (``librt.vecs.append`` returns the vector)."""
    v.append(o)
    return v
