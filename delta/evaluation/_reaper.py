"""A guardian process that takes a command's whole process tree down with its parent (private).

::

    python -m delta.evaluation._reaper PARENT_PID [--remove DIR] -- COMMAND [ARG ...]

runs ``COMMAND`` and waits.  When the parent process ``PARENT_PID`` dies
(even by ``SIGKILL``), when the guardian gets ``SIGTERM``, ``SIGINT`` or
``SIGHUP``, or when ``COMMAND`` ends, it stops every process descended from
it: ``SIGTERM``, then ``SIGKILL`` after a grace period.  On Linux the
guardian is a *child subreaper* (``prctl(PR_SET_CHILD_SUBREAPER)``), so the
processes that the command's own children leave behind are re-parented to
the guardian instead of to ``init`` and are found too; it also asks for
``SIGTERM`` when its parent dies (``PR_SET_PDEATHSIG``) and checks
``getppid()`` a few times a second in case that signal is missed.  With
``--remove DIR`` it deletes that folder (the command's scratch space) once
the processes are gone, when the parent died (a living parent cleans up
itself).

:mod:`delta.evaluation.executors` starts the local Ray cluster of a study
under it, so that no Ray process outlives the ``delta eval`` that started
it.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import shutil
import signal
import sys
import time
from pathlib import Path

_PR_SET_PDEATHSIG = 1
_PR_SET_CHILD_SUBREAPER = 36
_POLL_S = 0.2
_GRACE_S = 2.0
_GIVE_UP_S = 30.0


def prctl(option: int, value: int) -> bool:
    """``prctl(option, value)`` on Linux; False elsewhere or on failure."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(option, value, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux)."""
    return prctl(_PR_SET_PDEATHSIG, int(sig))


def _children_map() -> dict[int, list[int]]:
    """Parent pid -> child pids, read from ``/proc``."""
    out: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # pid (comm) state ppid ...: the name may hold spaces and parentheses
        rest = stat[stat.rfind(")") + 2 :].split()
        if len(rest) < 2:
            continue
        out.setdefault(int(rest[1]), []).append(int(entry.name))
    return out


def descendants(pid: int) -> list[int]:
    """Every process descended from ``pid`` (``/proc``; empty where there is none)."""
    if not Path("/proc").is_dir():
        return []
    tree = _children_map()
    found: list[int] = []
    todo = list(tree.get(pid, []))
    while todo:
        p = todo.pop()
        if p in found:
            continue
        found.append(p)
        todo.extend(tree.get(p, []))
    return found


def _reap() -> list[int]:
    """Collect every child that has exited; their pids."""
    gone: list[int] = []
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return gone
        if pid == 0:
            return gone
        gone.append(pid)


def _signal_all(pids: list[int], sig: int) -> None:
    for p in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(p, sig)


def kill_tree(root: int, *, fallback: list[int] | None = None) -> None:
    """Stop every descendant of ``root``: ``SIGTERM``, a grace period, then ``SIGKILL``."""
    start = time.monotonic()
    _signal_all(descendants(root) or list(fallback or []), signal.SIGTERM)
    while time.monotonic() - start < _GIVE_UP_S:
        _reap()
        left = descendants(root)
        if not left:
            return
        if time.monotonic() - start > _GRACE_S:
            _signal_all(left, signal.SIGKILL)
        time.sleep(_POLL_S)


def main(argv: list[str]) -> int:
    """Run the guardian (see the module docstring); returns the exit code."""
    usage = "usage: python -m delta.evaluation._reaper PARENT_PID [--remove DIR] -- COMMAND ..."
    remove: str | None = None
    if len(argv) >= 3 and argv[1] == "--remove":
        remove, argv = argv[2], [argv[0], *argv[3:]]
    if len(argv) < 3 or argv[1] != "--" or not argv[0].isdigit():
        print(usage, file=sys.stderr)
        return 2
    parent = int(argv[0])
    command = argv[2:]
    prctl(_PR_SET_CHILD_SUBREAPER, 1)
    die_with_parent(signal.SIGTERM)
    stop: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        stop.append(signum)

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, on_signal)
    if os.getppid() != parent:
        return 1
    try:
        child = os.posix_spawnp(command[0], command, dict(os.environ))
    except OSError as e:
        print(f"delta: cannot start {command[0]}: {e}", file=sys.stderr)
        return 1
    while not stop and os.getppid() == parent:
        if child in _reap():
            break
        time.sleep(_POLL_S)
    orphaned = os.getppid() != parent
    kill_tree(os.getpid(), fallback=[child])
    if remove and orphaned:  # otherwise the parent cleans up (and may read its logs first)
        shutil.rmtree(remove, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
