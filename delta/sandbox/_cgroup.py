"""A cgroup for one sandboxed run: total memory, number of tasks, and a sure kill.

Made below the cgroup the calling process is in (so any limit on the caller
still holds), for cgroup v1 (the ``memory`` and ``pids`` hierarchies) or v2
(when the caller's cgroup delegates the ``memory`` and ``pids``
controllers).  The supervisor joins it through descriptors of the
``cgroup.procs`` files opened here, before it forks the program, so every
process the program makes is in it.  Where no cgroup can be made (no
permission, no controller) :meth:`RunCgroup.create` says why and the run
relies on rlimits and the pid namespace alone.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from dataclasses import dataclass, field

__all__ = ["RunCgroup"]

#: Names of run cgroups start with this.
_PREFIX = "delta-sandbox-"


def _mounts() -> list[tuple[str, str, str, list[str]]]:
    """(root, mount point, fstype, super options) of every cgroup mount."""
    out: list[tuple[str, str, str, list[str]]] = []
    try:
        with open("/proc/self/mountinfo", encoding="utf-8", errors="replace") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return out
    for line in lines:
        left, _, right = line.partition(" - ")
        parts, rest = left.split(), right.split()
        if len(parts) >= 5 and len(rest) >= 3 and rest[0] in ("cgroup", "cgroup2"):
            root, point = parts[3], parts[4].replace("\\040", " ")
            out.append((root, point, rest[0], rest[2].split(",")))
    return out


def _own() -> dict[str, str]:
    """The caller's cgroup path per v1 controller, and ``""`` for v2."""
    out: dict[str, str] = {}
    try:
        with open("/proc/self/cgroup", encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return out
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) == 3:
            for ctrl in parts[1].split(",") if parts[1] else [""]:
                out[ctrl] = parts[2]
    return out


def _under(point: str, root: str, path: str) -> str | None:
    """The folder of cgroup ``path`` in a hierarchy mounted at ``point`` from ``root``."""
    if root != "/" and not (path == root or path.startswith(root.rstrip("/") + "/")):
        return None
    rel = path[len(root) :] if root != "/" else path
    return os.path.join(point, rel.lstrip("/"))


def _write(path: str, value: str) -> None:
    with open(path, "w", encoding="ascii") as fh:
        fh.write(value)


def _read(path: str) -> str:
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            return fh.read()
    except OSError:
        return ""


@dataclass
class RunCgroup:
    """The cgroup folder(s) of one run (v1: one per controller; v2: one)."""

    version: int
    folders: list[str]
    procs_fds: list[int] = field(default_factory=list)

    @classmethod
    def create(cls, name: str, memory_bytes: int, tasks: int) -> tuple[RunCgroup | None, str]:
        """A new cgroup limited to ``memory_bytes`` and ``tasks``, or ``(None, why not)``."""
        own = _own()
        mounts = _mounts()
        v1: dict[str, str] = {}
        v2: str | None = None
        for root, point, fstype, opts in mounts:
            if fstype == "cgroup":
                for ctrl in ("memory", "pids"):
                    if ctrl in opts and ctrl in own and ctrl not in v1:
                        folder = _under(point, root, own[ctrl])
                        if folder is not None:
                            v1[ctrl] = folder
            elif fstype == "cgroup2" and "" in own and v2 is None:
                v2 = _under(point, root, own[""])
        if v1:
            return cls._create_v1(name, v1, memory_bytes, tasks)
        if v2 is not None:
            return cls._create_v2(name, v2, memory_bytes, tasks)
        return None, "no cgroup hierarchy with the memory or pids controller is mounted"

    @staticmethod
    def _sweep(parent: str, prefix: str, older_than: float = 600.0) -> None:
        """Remove empty run cgroups left by a parent that was killed (older than 10 minutes)."""
        try:
            names = [n for n in os.listdir(parent) if n.startswith(prefix)]
        except OSError:
            return
        now = time.time()
        for name in names:
            folder = os.path.join(parent, name)
            with contextlib.suppress(OSError):
                if (
                    now - os.stat(folder).st_mtime > older_than
                    and not _read(os.path.join(folder, "cgroup.procs")).strip()
                ):
                    os.rmdir(folder)

    @classmethod
    def _create_v1(
        cls, name: str, parents: dict[str, str], memory_bytes: int, tasks: int
    ) -> tuple[RunCgroup | None, str]:
        group = cls(1, [])
        try:
            for ctrl, parent in sorted(parents.items()):
                cls._sweep(parent, _PREFIX)
                folder = os.path.join(parent, name)
                os.mkdir(folder, 0o700)
                group.folders.append(folder)
                if ctrl == "memory":
                    _write(os.path.join(folder, "memory.limit_in_bytes"), str(memory_bytes))
                    with contextlib.suppress(OSError):  # no swap accounting
                        _write(
                            os.path.join(folder, "memory.memsw.limit_in_bytes"), str(memory_bytes)
                        )
                else:
                    _write(os.path.join(folder, "pids.max"), str(tasks))
            group._open()
        except OSError as e:
            group.close()
            return None, f"no cgroup ({e.strerror}: {e.filename})"
        missing = {"memory", "pids"} - set(parents)
        return group, (f"no cgroup {', '.join(sorted(missing))} controller" if missing else "")

    @classmethod
    def _create_v2(
        cls, name: str, parent: str, memory_bytes: int, tasks: int
    ) -> tuple[RunCgroup | None, str]:
        delegated = _read(os.path.join(parent, "cgroup.subtree_control")).split()
        if "memory" not in delegated and "pids" not in delegated:
            return None, f"the cgroup {parent} delegates neither the memory nor the pids controller"
        group = cls(2, [])
        cls._sweep(parent, _PREFIX)
        try:
            folder = os.path.join(parent, name)
            os.mkdir(folder, 0o700)
            group.folders.append(folder)
            if "memory" in delegated:
                _write(os.path.join(folder, "memory.max"), str(memory_bytes))
                with contextlib.suppress(OSError):
                    _write(os.path.join(folder, "memory.swap.max"), "0")
            if "pids" in delegated:
                _write(os.path.join(folder, "pids.max"), str(tasks))
            group._open()
        except OSError as e:
            group.close()
            return None, f"no cgroup ({e.strerror}: {e.filename})"
        return group, ""

    def _open(self) -> None:
        for folder in self.folders:
            self.procs_fds.append(os.open(os.path.join(folder, "cgroup.procs"), os.O_WRONLY))

    def close_fds(self) -> None:
        """Close the ``cgroup.procs`` descriptors (once the supervisor has them)."""
        for fd in self.procs_fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        self.procs_fds.clear()

    def pids(self) -> set[int]:
        """The processes in the cgroup now."""
        out: set[int] = set()
        for folder in self.folders:
            out.update(int(p) for p in _read(os.path.join(folder, "cgroup.procs")).split())
        return out

    def oom_killed(self) -> bool:
        """True if the kernel killed a process of the run for want of memory."""
        for folder in self.folders:
            for name in ("memory.oom_control", "memory.events"):
                for line in _read(os.path.join(folder, name)).splitlines():
                    key, _, value = line.partition(" ")
                    if key == "oom_kill" and value.strip() not in ("", "0"):
                        return True
        return False

    def kill(self, timeout: float = 1.0) -> bool:
        """SIGKILL every process of the cgroup until it is empty (at most ``timeout`` s)."""
        if self.version == 2:
            for folder in self.folders:
                with contextlib.suppress(OSError):
                    _write(os.path.join(folder, "cgroup.kill"), "1")
        end = time.monotonic() + timeout
        while True:
            pids = self.pids()
            if not pids:
                return True
            for pid in pids:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
            if time.monotonic() >= end:
                return False
            time.sleep(0.005)

    def close(self, timeout: float = 1.0) -> bool:
        """Kill what is left and remove the folders; ``False`` if one could not be removed."""
        self.close_fds()
        self.kill(timeout)
        end = time.monotonic() + timeout
        left = list(self.folders)
        while left:
            for folder in list(left):
                try:
                    os.rmdir(folder)
                    left.remove(folder)
                except FileNotFoundError:
                    left.remove(folder)
                except OSError:
                    pass
            if not left or time.monotonic() >= end:
                break
            time.sleep(0.005)
        self.folders = left
        return not left
