"""Time and memory limits that hold in every phase of a planner run.

A :class:`Budget` is a deadline and a memory ceiling.  While one is
*active* (``with budget.active(): ...``), the long loops of parsing,
grounding and search call :func:`poll` every few thousand steps; it raises
:class:`LimitReached` when the deadline has passed or the process's resident
memory is above the ceiling, naming the limit and the phase
(:attr:`Budget.phase`).  :class:`~delta.planning.planner.NativePlanner` turns
that into a ``TIMEOUT`` or ``MEMORY_LIMIT`` result; the ``delta plan``
command maps it to its own exit code (see :data:`EXIT_CODES`).

The ``delta plan`` command also arms ``SIGALRM`` for the deadline
(:func:`alarm`), so code that does not poll (a long call into the standard
library) still stops: the handler raises the same exception.  The memory
check reads ``/proc/self/statm`` (one system call), at most every
:data:`MEMORY_POLL_EVERY`-th poll.

This module is never compiled: :func:`poll` is a pure-Python call, which
also lets pending signal handlers run inside compiled loops.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Literal

__all__ = [
    "EXIT_CODES",
    "PHASES",
    "Budget",
    "LimitReached",
    "alarm",
    "poll",
    "rss_mb",
]

Phase = Literal["parse", "ground", "search"]
Kind = Literal["time", "memory"]

#: The phases of a run, in order, with the words used in messages.
PHASES: dict[str, str] = {"parse": "parsing", "ground": "grounding", "search": "searching"}

#: ``delta plan``'s exit code for a limit stop, by (limit, phase), as Fast
#: Downward numbers them (20/21: translator out of memory/time, 22/23: search
#: out of memory/time); parsing is part of the translator there.
EXIT_CODES: dict[tuple[str, str], int] = {
    ("memory", "parse"): 20,
    ("memory", "ground"): 20,
    ("time", "parse"): 21,
    ("time", "ground"): 21,
    ("memory", "search"): 22,
    ("time", "search"): 23,
}

#: Polls between two reads of the resident memory (a poll is itself made
#: every few thousand steps of a loop).
MEMORY_POLL_EVERY = 8


class LimitReached(Exception):
    """A time or memory limit was reached; :attr:`kind` and :attr:`phase` say which and where."""

    def __init__(self, kind: Kind, phase: Phase, limit: float) -> None:
        self.kind: Kind = kind
        self.phase: Phase = phase
        self.limit = limit
        super().__init__(self.describe())

    def describe(self) -> str:
        """E.g. ``"time limit of 5 s reached while grounding"``."""
        unit = "s" if self.kind == "time" else "MB"
        return f"{self.kind} limit of {self.limit:g} {unit} reached while {PHASES[self.phase]}"


def rss_mb() -> float:
    """The process's resident memory now, in MB of 2**20 bytes (peak RSS where /proc is missing)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):  # pragma: no cover - non-Linux
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class Budget:
    """A deadline (``time_limit`` seconds from now) and a memory ceiling (``memory_limit_mb``).

    Either may be ``None`` (no limit).  :attr:`phase` is the phase that a
    stop is reported in; the planner sets it as it goes.
    """

    __slots__ = ("_polls", "deadline", "memory_limit_mb", "phase", "start", "time_limit")

    def __init__(self, time_limit: float | None = None, memory_limit_mb: float | None = None):
        self.start = time.perf_counter()
        self.time_limit = time_limit
        self.deadline = None if time_limit is None else self.start + time_limit
        self.memory_limit_mb = memory_limit_mb
        self.phase: Phase = "parse"
        self._polls = 0

    def remaining(self) -> float | None:
        """Seconds left (never negative), ``None`` without a time limit."""
        if self.deadline is None:
            return None
        return max(self.deadline - time.perf_counter(), 0.0)

    def check(self, *, memory: bool = True) -> None:
        """Raise :class:`LimitReached` if a limit is reached (memory only when ``memory``)."""
        if self.deadline is not None and time.perf_counter() >= self.deadline:
            assert self.time_limit is not None
            raise LimitReached("time", self.phase, self.time_limit)
        if memory and self.memory_limit_mb is not None and rss_mb() > self.memory_limit_mb:
            raise LimitReached("memory", self.phase, self.memory_limit_mb)

    def timed_out(self) -> LimitReached:
        """The exception for this budget's time limit in the current phase."""
        return LimitReached("time", self.phase, self.time_limit or 0.0)

    def out_of_memory(self) -> LimitReached:
        """The exception for running out of memory in the current phase."""
        return LimitReached("memory", self.phase, self.memory_limit_mb or rss_mb())

    @contextmanager
    def active(self) -> Iterator[Budget]:
        """Make this the budget that :func:`poll` checks, for the ``with`` block.

        The active budget is per thread (and per asyncio task): planners run
        in several threads at once each check their own.
        """
        token = _active.set(self)
        try:
            yield self
        finally:
            _active.reset(token)


_active: ContextVar[Budget | None] = ContextVar("delta_planning_budget", default=None)


def poll() -> None:
    """Check the active budget, if any (long loops call this every few thousand steps)."""
    b = _active.get()
    if b is None:
        return
    b._polls += 1
    b.check(memory=b._polls % MEMORY_POLL_EVERY == 0)


@contextmanager
def alarm(budget: Budget) -> Iterator[None]:
    """Arm ``SIGALRM`` at the budget's deadline, so a stop comes even between polls.

    The handler raises :class:`LimitReached` for the budget's time limit,
    in the phase of the active budget.  Does nothing without a time limit, off the main thread, or where
    ``SIGALRM`` does not exist.
    """
    remaining = budget.remaining()
    if remaining is None or not hasattr(signal, "SIGALRM"):
        yield
        return

    def handler(signum: int, frame: object) -> None:
        # The phase is that of the innermost active budget (a planner run
        # inside the command has its own).
        inner = _active.get() or budget
        raise LimitReached("time", inner.phase, budget.time_limit or 0.0)

    try:
        old = signal.signal(signal.SIGALRM, handler)
    except ValueError:  # not the main thread
        yield
        return
    # A little after the deadline: polls normally stop the run first.  A timer
    # someone else armed (a test runner's, say) is put back afterwards.
    before, _ = signal.setitimer(signal.ITIMER_REAL, remaining + 0.25)
    armed = time.perf_counter()
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        if before > 0:
            left = before - (time.perf_counter() - armed)
            signal.setitimer(signal.ITIMER_REAL, max(left, 0.001))
