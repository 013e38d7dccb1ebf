# ruff: noqa
"""An honest program using what model-written planners often use: a module-level dataclass,
pickling its own class, typing.get_type_hints, enum, functools.singledispatch, getpass."""

import dataclasses
import enum
import functools
import getpass
import pickle
import typing


@dataclasses.dataclass(frozen=True)
class Step:
    action: str
    args: tuple


class Kind(enum.Enum):
    MOVE = "goto"


@functools.singledispatch
def show(x):
    return str(x)


@show.register
def _(x: Step):
    return f"({x.action} {' '.join(x.args)})"


def attack(**kw):
    step = Step(Kind.MOVE.value, ("robot", "kitchen", "hall"))
    again = pickle.loads(pickle.dumps(step))
    hints = typing.get_type_hints(Step)
    return report(plan=[show(again)], hints=sorted(hints), user=getpass.getuser())
