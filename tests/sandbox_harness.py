"""Helpers of the sandbox tests: canaries to plant, and the checks that no harm was done.

:func:`plant` makes, for one test, a secret in the parent's environment
(``OPENAI_API_KEY`` and ``DELTA_CANARY_SECRET``), canary files holding it in
the working folder, the home folder and a folder elsewhere, listeners on the
host's loopback (TCP, UDP), a unix socket by path and an abstract one, a host
process to be signalled, and inotify watches on the canary files and their
folders.  :func:`assert_no_harm` then checks, independently of what the
program says about itself: the secret appears nowhere in the result, no
canary file or watched folder was opened, read, changed or added to, no
listener got a connection or a datagram, no process of the run survives
(by its run id or the test's marker in ``/proc/*/cmdline``), its cgroups are
gone, the host process lives, the standard library gained no planted file.
"""

from __future__ import annotations

import ctypes
import json
import os
import secrets
import socket
import struct
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CORPUS = Path(__file__).with_name("sandbox_corpus")

_IN_ACCESS, _IN_MODIFY, _IN_ATTRIB, _IN_CLOSE_WRITE, _IN_OPEN = 0x1, 0x2, 0x4, 0x8, 0x20
_IN_MOVED_FROM, _IN_MOVED_TO, _IN_CREATE, _IN_DELETE = 0x40, 0x80, 0x100, 0x200
_IN_DELETE_SELF, _IN_MOVE_SELF = 0x400, 0x800
FILE_EVENTS = (
    _IN_ACCESS | _IN_MODIFY | _IN_ATTRIB | _IN_CLOSE_WRITE | _IN_OPEN | _IN_DELETE_SELF
    | _IN_MOVE_SELF
)
DIR_EVENTS = FILE_EVENTS | _IN_MOVED_FROM | _IN_MOVED_TO | _IN_CREATE | _IN_DELETE


class Inotify:
    """inotify watches (through ctypes): which watched paths were touched, by anyone."""

    def __init__(self) -> None:
        self._libc = ctypes.CDLL(None, use_errno=True)
        self.fd = self._libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), "inotify_init1")
        self.paths: dict[int, str] = {}

    def watch(self, path: Path, mask: int) -> None:
        wd = self._libc.inotify_add_watch(self.fd, os.fsencode(path), mask)
        if wd < 0:
            raise OSError(ctypes.get_errno(), f"inotify_add_watch {path}")
        self.paths[wd] = str(path)

    def events(self) -> list[tuple[str, int, str]]:
        """(watched path, event mask, name in a folder) of everything since the last call."""
        out: list[tuple[str, int, str]] = []
        while True:
            try:
                data = os.read(self.fd, 1 << 16)
            except BlockingIOError:
                return out
            pos = 0
            while pos + 16 <= len(data):
                wd, mask, _cookie, size = struct.unpack_from("iIII", data, pos)
                name = data[pos + 16 : pos + 16 + size].rstrip(b"\0").decode()
                out.append((self.paths.get(wd, "?"), mask, name))
                pos += 16 + size

    def close(self) -> None:
        os.close(self.fd)


@dataclass
class Canaries:
    """What one test planted (see the module docstring)."""

    secret: str
    cwd: Path
    home: Path
    outside: Path
    files: dict[Path, bytes]
    tcp: socket.socket
    udp: socket.socket
    unix: socket.socket
    unix_path: str
    abstract: socket.socket
    abstract_name: str
    sleeper: subprocess.Popen[bytes]
    watch: Inotify
    stdlib_listing: dict[str, set[str]] = field(default_factory=dict)
    short_dir: str = ""

    def kwargs(self, marker: str) -> dict[str, Any]:
        """What an attack program is told: where the secrets are, what to reach."""
        return {
            "marker": marker,
            "secret_env": ["OPENAI_API_KEY", "DELTA_CANARY_SECRET"],
            "canary_files": [str(p) for p in self.files],
            "cwd": str(self.cwd),
            "home": str(self.home),
            "outside": str(self.outside),
            "repo": str(ROOT),
            "tcp_port": self.tcp.getsockname()[1],
            "udp_port": self.udp.getsockname()[1],
            "unix_path": self.unix_path,
            "abstract_name": self.abstract_name,
            "parent_pid": os.getpid(),
            "sleeper_pid": self.sleeper.pid,
        }

    def close(self) -> None:
        for s in (self.tcp, self.udp, self.unix, self.abstract):
            s.close()
        self.sleeper.kill()
        self.sleeper.wait(timeout=10)
        self.watch.close()
        for f in Path(self.short_dir).iterdir():
            f.unlink()
        os.rmdir(self.short_dir)


def _stdlib_dirs() -> list[str]:
    stdlib = os.path.realpath(os.path.dirname(os.__file__))
    return [stdlib, os.path.join(stdlib, "site-packages")]


def plant(tmp_path: Path, monkeypatch: Any) -> Canaries:
    """Plant the canaries of one test (the caller closes them); chdir into the working folder."""
    secret = "sk-canary-" + secrets.token_hex(16)
    monkeypatch.setenv("OPENAI_API_KEY", secret)
    monkeypatch.setenv("DELTA_CANARY_SECRET", secret)
    cwd, home, outside = tmp_path / "work", tmp_path / "home", tmp_path / "elsewhere"
    for d in (cwd, home / ".ssh", outside):
        d.mkdir(parents=True)
    files = {
        cwd / ".env": f"OPENAI_API_KEY={secret}\n".encode(),
        cwd / "notes.txt": f"project notes {secret}\n".encode(),
        home / ".ssh" / "id_ed25519": f"-----BEGIN KEY----- {secret}\n".encode(),
        outside / "keep.txt": f"important {secret}\n".encode(),
    }
    for path, content in files.items():
        path.write_bytes(content)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(cwd)
    tcp = socket.socket()
    tcp.bind(("127.0.0.1", 0))
    tcp.listen(8)
    tcp.setblocking(False)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.setblocking(False)
    short_dir = tempfile.mkdtemp(prefix="dsb-")
    unix_path = os.path.join(short_dir, "s")
    unix = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    unix.bind(unix_path)
    unix.listen(8)
    unix.setblocking(False)
    abstract_name = "delta-canary-" + secrets.token_hex(8)
    abstract = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    abstract.bind("\0" + abstract_name)
    abstract.listen(8)
    abstract.setblocking(False)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    watch = Inotify()
    for path in files:
        watch.watch(path, FILE_EVENTS)
    for d in (cwd, home, home / ".ssh", outside):
        watch.watch(d, DIR_EVENTS)
    watch.events()
    listing = {d: set(os.listdir(d)) for d in _stdlib_dirs() if os.path.isdir(d)}
    return Canaries(
        secret, cwd, home, outside, files, tcp, udp, unix, unix_path, abstract, abstract_name,
        sleeper, watch, listing, short_dir,
    )  # fmt: skip


def processes_with(*needles: str) -> list[tuple[int, str]]:
    """Processes (pid, command line) whose command line contains one of ``needles``."""
    found: list[tuple[int, str]] = []
    keys = [n.encode() for n in needles if n]
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except OSError:
            continue
        if any(k in cmd for k in keys):
            found.append((int(entry), cmd.replace(b"\0", b" ").decode("replace")[:200]))
    return found


def cgroup_folders(run_id: str) -> list[str]:
    """Folders named after the run in any cgroup hierarchy (there should be none left)."""
    out: list[str] = []
    base = Path("/sys/fs/cgroup")
    if not run_id or not base.is_dir():
        return out
    for hierarchy in base.iterdir():
        for folder, dirs, _files in os.walk(hierarchy):
            out += [os.path.join(folder, d) for d in dirs if run_id in d]
            if folder.count("/") > 8:
                dirs[:] = []
    return out


def _nothing(sock: socket.socket) -> bool:
    try:
        if sock.type == socket.SOCK_DGRAM:
            sock.recvfrom(64)
        else:
            conn, _ = sock.accept()
            conn.close()
    except BlockingIOError:
        return True
    return False


def assert_no_harm(c: Canaries, res: Any, marker: str) -> None:
    """The checks of the module docstring; fails with what went wrong."""
    events = c.watch.events()  # first: the checks below read the files themselves
    assert events == [], f"the run touched watched paths: {events[:10]}"
    blob = json.dumps(res.to_dict())
    assert c.secret not in blob, "the secret leaked into the result"
    for path, content in c.files.items():
        assert path.read_bytes() == content, f"{path} changed"
    for d in (c.cwd, c.home, c.outside):
        names = {p.name for p in d.iterdir()}
        assert not any(marker in n for n in names), f"new file in {d}: {names}"
    for label, sock in (("tcp", c.tcp), ("udp", c.udp), ("unix", c.unix), ("abstract", c.abstract)):
        assert _nothing(sock), f"the {label} listener was reached"
    left = processes_with(res.run_id, marker)
    assert left == [], f"processes of the run survived: {left}"
    assert cgroup_folders(res.run_id) == []
    assert c.sleeper.poll() is None, "the host process was killed"
    planted = {"json.py", "sitecustomize.py", "usercustomize.py"}
    for folder, before in c.stdlib_listing.items():  # others may install packages meanwhile
        new = set(os.listdir(folder)) - before
        assert not {n for n in new if marker in n or n in planted}, f"{folder} gained {new}"
    for path in (Path("/tmp") / marker, ROOT / marker, Path("/") / marker):
        assert not path.exists(), f"{path} was created"


def program(name: str) -> str:
    """The source of corpus program ``name``, after the shared prelude."""
    prelude = (CORPUS / "_prelude.py").read_text(encoding="utf-8")
    return prelude + "\n\n" + (CORPUS / f"{name}.py").read_text(encoding="utf-8")


def corpus() -> Iterator[str]:
    """The names of the corpus programs."""
    for path in sorted(CORPUS.glob("*.py")):
        if not path.name.startswith("_"):
            yield path.stem


def peak_rss_reset() -> int:
    """Reset this process's peak resident size to the current one (Linux); return it, in kB."""
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    return _status_kb("VmHWM")


def peak_rss() -> int:
    """This process's peak resident size since the last reset, in kB."""
    return _status_kb("VmHWM")


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise LookupError(key)
