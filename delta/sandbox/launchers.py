"""The mechanisms: what the private root holds, and the command line of each launcher.

Two launchers isolate, one does not:

* :class:`BwrapLauncher` (bubblewrap, ``bwrap``) builds the private root
  from its command line;
* :class:`UnshareLauncher` (util-linux ``unshare``) only creates the
  namespaces; the supervisor inside (``_inside.py``) builds the same root;
* :class:`NoIsolation` runs the supervisor directly (rlimits, a clean
  environment, a new session, a temporary working folder: no isolation of
  files, network or processes), only when the caller allows it.

Both isolating launchers give the program new user (when not started by
root), pid, network, mount, IPC, UTS and cgroup namespaces, and a root that
holds only: the interpreter, its standard library (``site-packages``
hidden), the shared libraries they load (found by :mod:`._elf`), ``/dev``'s
``null``, ``zero``, ``full``, ``random`` and ``urandom``, a ``/proc`` of the
sandbox's pid namespace, the program at ``/program.py`` and a size-capped
tmpfs at ``/scratch``, all read-only but the scratch folder.  When root
starts a sandbox, the namespaces are made with root's privileges and the
program runs as user ``nobody`` (in a user namespace of its own), never as
root; otherwise it runs as the calling user mapped to root of a new user
namespace, without capabilities.
"""

from __future__ import annotations

import functools
import glob
import os
import shutil
import stat
import sys
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from delta.sandbox._elf import library_closure

__all__ = [
    "LAUNCHERS",
    "BwrapLauncher",
    "LaunchSpec",
    "Launcher",
    "Layout",
    "Mount",
    "NoIsolation",
    "UnshareLauncher",
    "interpreter_layout",
]

#: Inside paths of the program file and the scratch folder.
PROGRAM_PATH = "/program.py"
SCRATCH = "/scratch"
#: The user the program runs as when root starts the sandbox.
NOBODY = 65534
_DEVICES = ("null", "zero", "full", "random", "urandom")


@dataclass(frozen=True)
class Mount:
    """One entry of the private root: ``ro`` (read-only bind of ``source`` at ``target``),
    ``dev`` (bind of a device node) or ``mask`` (an empty read-only tmpfs at ``target``)."""

    kind: Literal["ro", "dev", "mask"]
    source: str
    target: str


@dataclass(frozen=True)
class Layout:
    """What the private root holds of the host: the interpreter and what it loads."""

    executable: str
    mounts: tuple[Mount, ...]
    missing_libraries: tuple[str, ...] = ()


def _ancestors(mounts: Sequence[Mount]) -> set[str]:
    """Every folder above a mount target (``/`` excluded)."""
    out: set[str] = set()
    for m in mounts:
        folder = os.path.dirname(m.target)
        while folder not in ("/", ""):
            out.add(folder)
            folder = os.path.dirname(folder)
    return out


def _inside(path: str, folders: Sequence[str]) -> bool:
    return any(path == f or path.startswith(f.rstrip("/") + "/") for f in folders)


@functools.lru_cache(maxsize=1)
def interpreter_layout() -> Layout:
    """The binds that let this Python's base interpreter run in the private root (cached).

    The interpreter of a virtual environment is its base installation's
    (the environment's ``site-packages``, which may hold editable installs
    pointing into the user's work, is not bound); the standard library is
    bound read-only with ``site-packages`` and ``dist-packages`` hidden.
    """
    exe = os.path.realpath(getattr(sys, "_base_executable", None) or sys.executable)
    stdlib = os.path.realpath(os.path.dirname(os.__file__))
    folders = [stdlib]
    dynload = sysconfig.get_config_var("DESTSHARED")
    if isinstance(dynload, str) and os.path.isdir(dynload):
        dynload = os.path.realpath(dynload)
        if not _inside(dynload, folders):
            folders.append(dynload)
    else:
        dynload = os.path.join(stdlib, "lib-dynload")
    mounts = [Mount("ro", f, f) for f in folders]
    for name in ("site-packages", "dist-packages"):
        hidden = os.path.join(stdlib, name)
        if os.path.isdir(hidden) and not os.path.islink(hidden):
            mounts.append(Mount("mask", "", hidden))
    mounts.append(Mount("ro", exe, exe))
    multiarch = sysconfig.get_config_var("MULTIARCH")
    libs, missing = library_closure(
        [exe, *sorted(glob.glob(os.path.join(dynload, "*.so")))],
        multiarch=multiarch if isinstance(multiarch, str) else None,
    )
    for lib in libs:
        if not _inside(lib, folders) and lib != exe:
            mounts.append(Mount("ro", os.path.realpath(lib), lib))
    for dev in _DEVICES:
        path = f"/dev/{dev}"
        try:
            if stat.S_ISCHR(os.stat(path).st_mode):
                mounts.append(Mount("dev", path, path))
        except OSError:
            pass
    return Layout(exe, tuple(mounts), tuple(missing))


@dataclass(frozen=True)
class LaunchSpec:
    """What a launcher needs to start one run."""

    layout: Layout
    inside_code: str
    run_id: str
    request_fd: int
    source_fd: int
    scratch_bytes: int
    as_root: bool


class Launcher:
    """A way to start the supervisor: ``name``, availability and command line."""

    name: Literal["bwrap", "unshare", "none"] = "none"
    isolating = False

    #: The executable on ``PATH`` and what to install when it is missing.
    tool = ""
    package = ""

    def missing(self) -> str | None:
        """Why this launcher cannot be used here (a sentence), or ``None``."""
        if self.tool and shutil.which(self.tool) is None:
            return f"{self.tool!r} is not installed (package {self.package})"
        return None

    def command(self, spec: LaunchSpec) -> list[str]:
        """The command line that starts the supervisor."""
        return [spec.layout.executable, "-I", "-S", "-c", spec.inside_code, "delta-sandbox",
                spec.run_id, str(spec.request_fd)]  # fmt: skip

    def run_as(self, as_root: bool) -> tuple[int, int] | None:
        """The (uid, gid) the worker changes to, if any: ``nobody`` when root starts an
        isolating launcher."""
        return (NOBODY, NOBODY) if as_root and self.isolating else None

    def own_user_namespace(self, as_root: bool) -> bool:
        """Whether the worker makes a user namespace of its own."""
        return False


class NoIsolation(Launcher):
    """No isolation: rlimits, clean environment, new session, temporary folder (opt-in only).

    When root starts it, the worker changes to ``nobody`` if ``nobody`` can
    read the interpreter and its standard library; otherwise it stays root
    (and the result's notes say so).
    """

    name = "none"

    def run_as(self, as_root: bool) -> tuple[int, int] | None:
        """``nobody`` when root starts the run and ``nobody`` can read the interpreter."""
        if not as_root:
            return None
        layout = interpreter_layout()
        needed = [layout.executable] + [m.source for m in layout.mounts if m.kind == "ro"]
        return (NOBODY, NOBODY) if all(_readable_by_others(p) for p in needed) else None


def _readable_by_others(path: str) -> bool:
    """True if every folder down to ``path`` is searchable, and ``path`` readable, by others."""
    try:
        real = os.path.realpath(path)
        folder = os.path.dirname(real)
        while folder not in ("/", ""):
            if not os.stat(folder).st_mode & stat.S_IXOTH:
                return False
            folder = os.path.dirname(folder)
        return bool(os.stat(real).st_mode & stat.S_IROTH)
    except OSError:
        return False


class UnshareLauncher(Launcher):
    """util-linux ``unshare`` for the namespaces; the supervisor builds the root."""

    name = "unshare"
    isolating = True
    tool, package = "unshare", "util-linux"

    def command(self, spec: LaunchSpec) -> list[str]:
        """``unshare [--user --map-root-user] --pid --fork --kill-child --mount ... python``."""
        exe = shutil.which("unshare") or "unshare"
        user = [] if spec.as_root else ["--user", "--map-root-user"]
        return [
            exe,
            *user,
            "--pid",
            "--fork",
            "--kill-child",
            "--mount",
            "--propagation",
            "private",
            "--net",
            "--ipc",
            "--uts",
            "--cgroup",
            "--",
            *super().command(spec),
        ]

    def own_user_namespace(self, as_root: bool) -> bool:
        """Always: it bounds ``RLIMIT_NPROC`` to this sandbox."""
        return True


class BwrapLauncher(Launcher):
    """bubblewrap builds the root and namespaces from its command line."""

    name = "bwrap"
    isolating = True
    tool, package = "bwrap", "bubblewrap: apt-get install bubblewrap, dnf install bubblewrap"

    def command(self, spec: LaunchSpec) -> list[str]:
        """``bwrap --unshare-... --ro-bind ... --proc /proc --tmpfs /scratch ... python``."""
        exe = shutil.which("bwrap") or "bwrap"
        args = [exe]
        if spec.as_root:
            # privileged namespaces; the supervisor keeps only what it needs to make the
            # worker 'nobody' and to kill it
            args += ["--cap-drop", "ALL"]
            for cap in ("CAP_SETUID", "CAP_SETGID", "CAP_KILL"):
                args += ["--cap-add", cap]
        else:
            args += ["--unshare-user", "--disable-userns", "--cap-drop", "ALL"]
        args += ["--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts"]
        args += ["--unshare-cgroup-try", "--hostname", "sandbox", "--die-with-parent"]
        args += ["--new-session", "--as-pid-1"]
        # bubblewrap makes missing parent folders 0700, which 'nobody' cannot cross
        for folder in sorted(_ancestors(spec.layout.mounts)):
            args += ["--perms", "0755", "--dir", folder]
        for m in spec.layout.mounts:
            if m.kind == "ro":
                args += ["--ro-bind", m.source, m.target]
            elif m.kind == "dev":
                args += ["--dev-bind", m.source, m.target]
            else:
                args += ["--perms", "0555", "--size", "4096", "--tmpfs", m.target]
                args += ["--remount-ro", m.target]
        args += ["--proc", "/proc"]
        perms = "1777" if spec.as_root else "0700"
        args += ["--perms", perms, "--size", str(spec.scratch_bytes), "--tmpfs", SCRATCH]
        args += ["--perms", "0444", "--ro-bind-data", str(spec.source_fd), PROGRAM_PATH]
        args += ["--chdir", SCRATCH, "--remount-ro", "/", "--", *super().command(spec)]
        return args

    def own_user_namespace(self, as_root: bool) -> bool:
        """Only when started by root (otherwise bubblewrap's ``--disable-userns`` forbids it)."""
        return as_root


#: The launchers by name.
LAUNCHERS: dict[str, Launcher] = {
    "bwrap": BwrapLauncher(),
    "unshare": UnshareLauncher(),
    "none": NoIsolation(),
}
