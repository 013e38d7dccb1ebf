"""What a sandboxed run may use: :class:`Policy` (limits only; the mechanisms are elsewhere).

A policy says how much time, memory, processes, output and scratch space a
run gets.  What a run may *not* do at all (read the user's files, reach the
network or any socket outside the sandbox, write outside its scratch
folder, see the parent's environment, outlive its run) is not a setting:
every isolating launcher enforces it (see ``docs/sandbox.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from delta.errors import Diagnostic, InputError

__all__ = ["Policy"]

#: (lowest, highest) value of each numeric field.
_RANGES: dict[str, tuple[float, float]] = {
    "time_limit": (0.001, 86_400.0),
    "cpu_time": (0.001, 86_400.0),
    "memory_mb": (64, 1 << 20),
    "processes": (1, 4096),
    "output_bytes": (0, 1 << 30),
    "result_bytes": (64, 1 << 30),
    "scratch_mb": (1, 1 << 20),
    "open_files": (16, 1 << 16),
}


@dataclass(frozen=True)
class Policy:
    """The limits of one run of a program in the sandbox.

    * ``time_limit``: wall-clock seconds the program may run (its
      descendants are killed at that point too);
    * ``cpu_time``: CPU seconds of each process (``None``: the wall-clock
      limit rounded up, plus one);
    * ``memory_mb``: address space of each process, and (where a cgroup is
      available) the memory of the whole sandbox, scratch folder included,
      is bounded by ``memory_mb + scratch_mb`` plus a small allowance for
      the sandbox's own supervisor;
    * ``processes``: processes and threads the program may have at once,
      itself included;
    * ``output_bytes``: bytes of stdout and of stderr kept (each); the rest
      is read and dropped, so a flood costs the parent no memory;
    * ``result_bytes``: largest JSON form of the return value;
    * ``scratch_mb``: size of the private scratch folder (the only writable
      place, also the working folder and ``$HOME``);
    * ``open_files``: open file descriptors per process.

    Invalid values raise :class:`~delta.errors.InputError` naming the field.
    """

    time_limit: float = 10.0
    cpu_time: float | None = None
    memory_mb: int = 1024
    processes: int = 16
    output_bytes: int = 64 * 1024
    result_bytes: int = 1 << 20
    scratch_mb: int = 8
    open_files: int = 64

    def __post_init__(self) -> None:
        problems: list[Diagnostic] = []
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name == "cpu_time":
                continue
            low, high = _RANGES[f.name]
            integral = f.name not in ("time_limit", "cpu_time")
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if ok and integral:
                ok = isinstance(value, int)
            if ok and not (math.isfinite(value) and low <= value <= high):
                ok = False
            if not ok:
                kind = "an integer" if integral else "a number of seconds"
                span = f"{int(low)} to {int(high)}" if integral else f"{low:g} to {high:g}"
                problems.append(
                    Diagnostic(
                        f"invalid sandbox limit {f.name}={value!r}",
                        path=f.name,
                        text=repr(value),
                        expected=f"{kind} from {span}",
                    )
                )
        if problems:
            raise InputError(diagnostics=problems)

    @property
    def cpu_seconds(self) -> int:
        """The CPU limit of each process in whole seconds (``RLIMIT_CPU``)."""
        if self.cpu_time is not None:
            return max(1, math.ceil(self.cpu_time))
        return math.ceil(self.time_limit) + 1

    @property
    def memory_bytes(self) -> int:
        """``memory_mb`` in bytes."""
        return self.memory_mb << 20

    @property
    def scratch_bytes(self) -> int:
        """``scratch_mb`` in bytes."""
        return self.scratch_mb << 20
