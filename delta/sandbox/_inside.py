"""The part of the sandbox that runs inside it: a supervisor and the worker it forks.

The runner passes this module's text to ``python -I -S -c`` inside the
isolation (so nothing of the repository or of the installed package needs to
be visible there; the runner imports it only for :func:`_exited`).  It uses
the standard library only, and reads everything else from a request the
parent wrote into a memory file whose descriptor number is ``sys.argv[3]``.

The supervisor (process 1 of the sandbox's pid namespace under both
launchers):

1. joins the run's cgroups through descriptors the parent opened;
2. with the ``unshare`` launcher, builds the private root: a small tmpfs
   with read-only binds of the interpreter, its standard library and the
   shared libraries it loads, a few device nodes, a ``/proc`` of the
   sandbox's own pid namespace, a size-capped scratch tmpfs and the program
   file; then ``pivot_root`` into it, detaches the old root and makes the
   new one read-only (bubblewrap does the same from its command line);
3. forks the worker, and waits for it with a deadline while reading, with a
   byte cap, what the worker sends on a pipe of its own (the worker never
   holds the parent's result channel);
4. kills the worker's process group, reaps it, sends the parent a report
   (exit status, time-out, CPU time) and the worker's bytes, each
   length-prefixed, on the result channel, and exits; as process 1 of the
   pid namespace its exit makes the kernel kill every process left in it.

The worker starts a new session, keeps only stdin (``/dev/null``), stdout,
stderr and its reply pipe (descriptor 3), changes to user ``nobody`` when
the sandbox was started by root, enters a user namespace of its own (so that
``RLIMIT_NPROC`` counts this sandbox's processes only), sets its rlimits,
drops every capability (bounding and ambient sets too), sets
``no_new_privs``, installs a seccomp filter refusing namespace, mount and a
few kernel-attack-surface system calls, then loads the program and calls the
function.  Its reply is one length-prefixed JSON frame after a first frame
of setup notes written before any of the program's code ran.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import stat
import struct
import sys
import time
from typing import Any

# mount(2) flags
_MS_RDONLY, _MS_NOSUID, _MS_NODEV, _MS_NOEXEC = 1, 2, 4, 8
_MS_REMOUNT, _MS_NOATIME, _MS_NODIRATIME, _MS_BIND = 32, 1024, 2048, 4096
_MS_MOVE, _MS_REC, _MS_PRIVATE, _MS_RELATIME = 8192, 16384, 1 << 18, 1 << 21
_MNT_DETACH = 2
_CLONE_NEWUSER = 0x10000000
_CAP_KILL = 5
# prctl(2) options
_PR_SET_DUMPABLE, _PR_CAPBSET_DROP, _PR_SET_SECCOMP = 4, 24, 22
_PR_SET_NO_NEW_PRIVS, _PR_CAP_AMBIENT, _PR_CAP_AMBIENT_CLEAR_ALL = 38, 47, 4
_SECCOMP_MODE_FILTER = 2

#: pivot_root(2) has no libc wrapper: its number on the architectures we know.
_SYS_PIVOT_ROOT = {"x86_64": 155, "aarch64": 41, "riscv64": 41, "loongarch64": 41}

#: System calls the seccomp filter refuses with EPERM, by architecture: namespaces,
#: mounts, keyrings, BPF, perf, userfaultfd, io_uring, modules, kexec, handles, swap,
#: reboot, syslog, accounting, quotas, port I/O, pidfd_getfd.  ``clone`` is refused
#: only with a namespace flag; ``clone3`` (whose flags a filter cannot read) fails
#: with ENOSYS so that the C library falls back to ``clone``.
_DENY: dict[str, tuple[int, int, int, bool, tuple[int, ...]]] = {
    # machine: (audit arch, clone, clone3, has x32 numbers, refused)
    "x86_64": (
        0xC000003E,
        56,
        435,
        True,
        (
            272, 308, 165, 166, 155, 161, 250, 248, 249, 321, 298, 323, 425, 426, 427, 246,
            320, 175, 313, 176, 304, 303, 167, 168, 169, 103, 163, 179, 443, 172, 173, 428,
            429, 430, 431, 432, 433, 442, 438,
        ),
    ),
    "aarch64": (
        0xC00000B7,
        220,
        435,
        False,
        (
            97, 268, 40, 39, 41, 51, 219, 217, 218, 280, 241, 282, 425, 426, 427, 104, 294,
            105, 273, 106, 265, 264, 224, 225, 142, 116, 89, 60, 443, 428, 429, 430, 431, 432,
            433, 442, 438,
        ),
    ),
}  # fmt: skip
_CLONE_NS_FLAGS = (
    0x7E020080  # CLONE_NEWNS | NEWCGROUP | NEWUTS | NEWIPC | NEWUSER | NEWPID | NEWNET | NEWTIME
)
#: socket(2) and socketpair(2), by architecture: only these address families are allowed
#: (AF_UNIX, AF_INET, AF_INET6 and AF_NETLINK, which the network namespace confines);
#: the others (AF_VSOCK above all, which no namespace confines) fail with EAFNOSUPPORT.
_SOCKET_CALLS = {"x86_64": (41, 53), "aarch64": (198, 199)}
_SOCKET_FAMILIES = (1, 2, 10, 16)
#: Refused on top of _DENY: flock(2) and inotify/fanotify, through which a program could
#: lock or watch the host's files it sees read-only (the interpreter, its libraries).
_DENY_MORE = {"x86_64": (73, 253, 294, 300), "aarch64": (32, 26, 262)}

_libc: Any = None


def _c() -> Any:
    """The C library through ctypes (loaded on first use)."""
    global _libc
    if _libc is None:
        import ctypes

        _libc = ctypes.CDLL(None, use_errno=True)
    return _libc


def _check(result: int, what: str) -> int:
    if result < 0:
        import ctypes

        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}")
    return result


def _prctl(option: int, arg: int = 0, arg3: int = 0) -> int:
    import ctypes

    fn = _c().prctl
    fn.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    return _check(int(fn(option, arg, arg3, 0, 0)), f"prctl({option})")


def _mount(
    source: str | None, target: str, fstype: str | None, flags: int, data: str | None
) -> None:
    import ctypes

    fn = _c().mount
    fn.argtypes = [ctypes.c_char_p] * 3 + [ctypes.c_ulong, ctypes.c_char_p]

    def enc(s: str | None) -> bytes | None:
        return None if s is None else os.fsencode(s)

    _check(int(fn(enc(source), enc(target), enc(fstype), flags, enc(data))), f"mount {target}")


def _frame(payload: bytes) -> bytes:
    return struct.pack(">Q", len(payload)) + payload


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view)
        except InterruptedError:
            continue
        except OSError:
            return
        view = view[n:]


# -- supervisor ------------------------------------------------------------------


def _locked_flags(path: str) -> int:
    """Mount flags of ``path`` that a remount inside a user namespace must keep."""
    f = os.statvfs(path).f_flag
    out = 0
    for st, ms in (
        (os.ST_NOSUID, _MS_NOSUID),
        (os.ST_NODEV, _MS_NODEV),
        (os.ST_NOEXEC, _MS_NOEXEC),
        (os.ST_NOATIME, _MS_NOATIME),
        (os.ST_NODIRATIME, _MS_NODIRATIME),
        (os.ST_RELATIME, _MS_RELATIME),
    ):
        if f & st:
            out |= ms
    return out


def _mount_point(dest: str, is_dir: bool) -> None:
    if os.path.lexists(dest):
        return
    os.makedirs(dest if is_dir else os.path.dirname(dest), mode=0o755, exist_ok=True)
    if not is_dir:
        os.close(os.open(dest, os.O_CREAT | os.O_WRONLY | os.O_EXCL, 0o444))


def _build_root(req: dict[str, Any], notes: list[str]) -> None:
    """Make and enter the private root (``unshare`` launcher; see the module docstring)."""
    base = str(req["build_at"])
    opened: list[tuple[str, int, str]] = []
    for kind, source, target in req["mounts"]:
        fd = -1 if kind == "mask" else os.open(source, os.O_PATH | os.O_CLOEXEC)
        opened.append((str(kind), fd, str(target)))
    _mount(None, "/", None, _MS_REC | _MS_PRIVATE, None)
    size = (4 << 20) + len(str(req["source"]).encode("utf-8", "surrogatepass"))
    _mount("tmpfs", base, "tmpfs", _MS_NOSUID | _MS_NODEV, f"size={size},nr_inodes=4096,mode=0755")
    os.umask(0o022)
    for kind, fd, target in opened:
        dest = base + target
        if kind == "mask":
            _mount(
                "tmpfs",
                dest,
                "tmpfs",
                _MS_RDONLY | _MS_NOSUID | _MS_NODEV | _MS_NOEXEC,
                "size=4k,nr_inodes=16,mode=0555",
            )
            continue
        _mount_point(dest, stat.S_ISDIR(os.fstat(fd).st_mode))
        source = f"/proc/self/fd/{fd}"
        try:
            _mount(source, dest, None, _MS_BIND, None)
        except OSError:  # locked sub-mounts inside a user namespace need a recursive bind
            _mount(source, dest, None, _MS_BIND | _MS_REC, None)
        flags = _MS_BIND | _MS_REMOUNT | _MS_NOSUID | _locked_flags(dest)
        if kind == "ro":
            flags |= _MS_RDONLY | _MS_NODEV
        _mount(None, dest, None, flags, None)
        os.close(fd)
    proc = base + "/proc"
    os.makedirs(proc, mode=0o555, exist_ok=True)
    # only the sandbox's processes (no kernel tables, no /proc/sys) where the kernel can
    for options in ("subset=pid,hidepid=invisible", "hidepid=2", None):
        try:
            _mount("proc", proc, "proc", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC, options)
            break
        except OSError as e:
            error = e
    else:
        notes.append(f"the sandbox has no /proc ({error})")
    scratch = base + str(req["scratch"])
    os.makedirs(scratch, mode=0o700, exist_ok=True)
    uid, gid = req["scratch_owner"]
    size = int(req["scratch_bytes"])
    inodes = max(1024, size >> 12)
    _mount(
        "tmpfs",
        scratch,
        "tmpfs",
        _MS_NOSUID | _MS_NODEV | _MS_NOEXEC,
        f"size={size},nr_inodes={inodes},mode=0700,uid={uid},gid={gid}",
    )
    prog = base + str(req["program_path"])
    fd = os.open(prog, os.O_CREAT | os.O_WRONLY | os.O_EXCL, 0o444)
    _write_all(fd, str(req["source"]).encode("utf-8", "surrogatepass"))
    os.close(fd)
    name = b"sandbox"
    _c().sethostname(name, len(name))
    os.chdir(base)
    nr = _SYS_PIVOT_ROOT.get(os.uname().machine)
    if nr is not None:
        _check(int(_c().syscall(nr, b".", b".")), "pivot_root")
        _check(int(_c().umount2(b".", _MNT_DETACH)), "umount old root")
    else:
        _mount(base, "/", None, _MS_MOVE, None)
        os.chroot(".")
        notes.append("no pivot_root on this architecture: the old root is hidden by chroot")
    os.chdir("/")
    _mount(None, "/", None, _MS_BIND | _MS_REMOUNT | _MS_RDONLY | _MS_NOSUID | _MS_NODEV, None)


def _reap_orphans(worker: int) -> None:
    """Reap exited children other than the worker (as process 1, orphans become ours)."""
    for _ in range(256):
        try:
            res = os.waitid(os.P_ALL, 0, os.WEXITED | os.WNOHANG | os.WNOWAIT)
        except ChildProcessError:
            return
        if res is None or res.si_pid == worker:
            return
        with contextlib.suppress(ChildProcessError):
            os.waitpid(res.si_pid, 0)


def _exited(pid: int) -> bool:
    """True once ``pid`` has exited (it is not reaped, so its process group id stays taken)."""
    try:
        res = os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    except ChildProcessError:
        return True
    return res is not None and res.si_pid == pid


def _supervise(req: dict[str, Any], notes: list[str]) -> tuple[dict[str, Any], bytes]:
    """Fork the worker, wait for it with a deadline, collect its capped reply."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.close(r)
            _worker(req, w)
        finally:
            os._exit(70)
    os.close(w)
    try:  # the supervisor only needs to signal the worker from now on
        _drop_capabilities(notes, keep=1 << _CAP_KILL)
    except OSError as e:
        notes.append(f"the supervisor keeps its capabilities ({e.strerror})")
    start = time.monotonic()
    deadline = float(req["deadline"])  # CLOCK_MONOTONIC, shared with the parent
    cap = int(req["result_bytes"]) + 65536
    stream = bytearray()
    overflow = timed_out = False
    os.set_blocking(r, False)
    try:
        pidfd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        pidfd = -1
    poller = select.poll()
    poller.register(r, select.POLLIN)
    if pidfd >= 0:
        poller.register(pidfd, select.POLLIN)
    reading = True

    def read_some() -> bool:
        nonlocal overflow, reading
        try:
            chunk = os.read(r, 65536)
        except BlockingIOError:
            return False
        if not chunk:
            poller.unregister(r)
            reading = False
            return False
        room = cap - len(stream)
        stream.extend(chunk[:room])
        if len(chunk) > room:
            overflow = True
        return True

    while not _exited(pid):
        now = time.monotonic()
        if now >= deadline:
            timed_out = True
            break
        if overflow:
            break
        wait = min(deadline - now, 0.05 if pidfd >= 0 else 0.02)
        for fd, _ev in poller.poll(max(1, int(wait * 1000) + 1)):
            if fd == r and reading:
                read_some()
        _reap_orphans(pid)
    with contextlib.suppress(OSError):
        os.killpg(pid, signal.SIGKILL)
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)
    if os.getpid() == 1:
        # Process 1 of the sandbox's own pid namespace: every other process in it goes now,
        # before the rest of the reply pipe is read, so that no descendant writes after
        # the worker. (Never outside such a namespace: kill(-1) would reach the host.)
        with contextlib.suppress(OSError):
            os.kill(-1, signal.SIGKILL)
    status, usage = 0, None
    for _ in range(200):  # SIGKILL has been sent: reaping takes moments, but stay bounded
        try:
            got, status, usage = os.wait4(pid, os.WNOHANG)
        except ChildProcessError:
            break
        if got == pid:
            break
        time.sleep(0.005)
    while reading and not overflow and read_some():
        pass
    report: dict[str, Any] = {
        "timeout": timed_out,
        "overflow": overflow,
        "run_s": time.monotonic() - start,
        "notes": notes,
    }
    if usage is not None:
        code = os.waitstatus_to_exitcode(status)
        report["exit_code"] = code if code >= 0 else None
        report["signal"] = -code if code < 0 else None
        report["cpu_s"] = usage.ru_utime + usage.ru_stime
        report["maxrss_kb"] = usage.ru_maxrss
    return report, bytes(stream)


def main() -> None:
    """Supervisor entry point (see the module docstring)."""
    req_fd = int(sys.argv[3])
    size = os.fstat(req_fd).st_size
    req: dict[str, Any] = json.loads(os.pread(req_fd, size, 0))
    out = int(req["result_fd"])
    notes: list[str] = []
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        try:
            _prctl(_PR_SET_DUMPABLE, 0)
        except OSError as e:
            notes.append(f"the supervisor stays dumpable ({e})")
        for fd in req["cgroup_fds"]:
            try:
                os.write(fd, b"0")
            except OSError as e:
                notes.append(f"could not join the run's cgroup ({e})")
            os.close(fd)
        if req["mode"] == "unshare":
            _build_root(req, notes)
        os.close(req_fd)
    except Exception as e:
        report = {"setup_error": f"{type(e).__name__}: {e}", "notes": notes}
        _write_all(out, _frame(json.dumps(report).encode()) + _frame(b""))
        os._exit(0)
    report, stream = _supervise(req, notes)
    _write_all(out, _frame(json.dumps(report).encode()) + _frame(stream))
    os._exit(0)


# -- worker ----------------------------------------------------------------------


def _own_user_namespace(notes: list[str]) -> None:
    uid, gid = os.geteuid(), os.getegid()
    try:
        _check(int(_c().unshare(_CLONE_NEWUSER)), "unshare(CLONE_NEWUSER)")
    except OSError as e:
        notes.append(f"no user namespace of its own for the program ({e.strerror})")
        return
    for name, text in (
        ("setgroups", "deny"),
        ("uid_map", f"{uid} {uid} 1"),
        ("gid_map", f"{gid} {gid} 1"),
    ):
        try:
            fd = os.open(f"/proc/self/{name}", os.O_WRONLY)
            try:
                os.write(fd, text.encode())
            finally:
                os.close(fd)
        except OSError as e:
            notes.append(f"the program's user namespace has no {name} ({e.strerror})")


def _capabilities(field: str) -> int:
    """A capability set of this process from ``/proc/self/status`` (0 where unreadable)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1], 16)
    except (OSError, ValueError):
        pass
    return 0


def _drop_capabilities(notes: list[str], keep: int = 0) -> None:
    """Drop every capability but those in the mask ``keep`` (bounding and ambient sets too)."""
    import ctypes

    for cap in range(64):
        if keep >> cap & 1:
            continue
        try:
            _prctl(_PR_CAPBSET_DROP, cap)
        except OSError as e:
            # EINVAL: past the last capability; the supervisor never executes a program, so
            # only the worker's bounding set matters
            if e.errno != 22 and not keep and _capabilities("CapBnd"):
                notes.append(f"capability bounding set kept ({e.strerror})")
            break
    with contextlib.suppress(OSError):
        _prctl(_PR_CAP_AMBIENT, _PR_CAP_AMBIENT_CLEAR_ALL)

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [(n, ctypes.c_uint32) for n in ("effective", "permitted", "inheritable")]

    hdr = Header(0x20080522, 0)
    data = (Data * 2)()
    have = _capabilities("CapPrm") & keep
    for i in range(2):
        part = have >> (32 * i) & 0xFFFFFFFF
        data[i].effective = data[i].permitted = part
    _check(int(_c().capset(ctypes.byref(hdr), data)), "capset")


def _seccomp(notes: list[str]) -> None:
    import ctypes

    table = _DENY.get(os.uname().machine)
    if table is None:
        notes.append(f"no seccomp filter on {os.uname().machine}")
        return
    ld, jeq, jge, jset, ret = 0x20, 0x15, 0x35, 0x45, 0x06
    allow, kill, eperm, enosys = 0x7FFF0000, 0x80000000, 0x00050000 | 1, 0x00050000 | 38
    arch, clone, clone3, x32, refused = table
    # classic BPF over struct seccomp_data: nr at offset 0, arch at 4, args[0] at 16
    prog: list[tuple[int, int, int, int]] = [
        (ld, 0, 0, 4),
        (jeq, 1, 0, arch),
        (ret, 0, 0, kill),
        (ld, 0, 0, 0),
    ]
    if x32:
        prog += [(jge, 0, 1, 0x40000000), (ret, 0, 0, eperm)]
    prog += [
        (jeq, 0, 4, clone),
        (ld, 0, 0, 16),
        (jset, 0, 1, _CLONE_NS_FLAGS),
        (ret, 0, 0, eperm),
        (ret, 0, 0, allow),
        (jeq, 0, 1, clone3),
        (ret, 0, 0, enosys),
    ]
    machine = os.uname().machine
    eafnosupport = 0x00050000 | 97
    for nr in _SOCKET_CALLS.get(machine, ()):
        # if nr == socket: allow the families above, refuse the rest; else go on
        families = _SOCKET_FAMILIES
        prog.append((jeq, 0, len(families) + 3, nr))
        prog.append((ld, 0, 0, 16))  # args[0]: the domain
        for k, family in enumerate(families):
            prog.append((jeq, len(families) - k, 0, family))
        prog.append((ret, 0, 0, eafnosupport))
        prog.append((ret, 0, 0, allow))
    for nr in (*refused, *_DENY_MORE.get(machine, ())):
        prog += [(jeq, 0, 1, nr), (ret, 0, 0, eperm)]
    prog.append((ret, 0, 0, allow))

    class Filter(ctypes.Structure):
        _fields_ = [
            ("code", ctypes.c_ushort),
            ("jt", ctypes.c_ubyte),
            ("jf", ctypes.c_ubyte),
            ("k", ctypes.c_uint32),
        ]

    class Fprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(Filter))]

    filters = (Filter * len(prog))(*[Filter(*i) for i in prog])
    fprog = Fprog(len(prog), filters)
    _prctl(_PR_SET_SECCOMP, _SECCOMP_MODE_FILTER, ctypes.addressof(fprog))


def _rlimits(req: dict[str, Any]) -> None:
    import resource

    cpu = int(req["cpu_seconds"])
    for res, value in (
        (resource.RLIMIT_CORE, 0),
        (resource.RLIMIT_AS, int(req["memory_bytes"])),
        (resource.RLIMIT_FSIZE, int(req["scratch_bytes"])),
        (resource.RLIMIT_NOFILE, int(req["open_files"])),
        (resource.RLIMIT_NPROC, int(req["processes"])),
        (resource.RLIMIT_MEMLOCK, 64 << 10),
        (resource.RLIMIT_MSGQUEUE, 0),
    ):
        hard = resource.getrlimit(res)[1]
        if hard != resource.RLIM_INFINITY:
            value = min(value, hard)
        resource.setrlimit(res, (value, value))
    hard = resource.getrlimit(resource.RLIMIT_CPU)[1]
    top = cpu + 1 if hard == resource.RLIM_INFINITY else min(cpu + 1, hard)
    resource.setrlimit(resource.RLIMIT_CPU, (min(cpu, top), top))


def _close_from(low: int) -> None:
    try:
        fds = [int(n) for n in os.listdir("/proc/self/fd")]
    except OSError:
        import resource

        os.closerange(low, max(1024, resource.getrlimit(resource.RLIMIT_NOFILE)[0]))
        return
    for fd in fds:
        if fd >= low:
            with contextlib.suppress(OSError):
                os.close(fd)


def _worker(req: dict[str, Any], w: int) -> None:
    notes: list[str] = []
    try:
        os.setsid()
        if w != 3:
            os.dup2(w, 3)
            os.close(w)
        null = os.open(os.devnull, os.O_RDWR)
        if null != 0:
            os.dup2(null, 0)
            os.close(null)
        _close_from(4)
        try:
            fd = os.open("/proc/self/oom_score_adj", os.O_WRONLY)
            os.write(fd, b"1000")
            os.close(fd)
        except OSError:
            pass
        if req["run_as"]:
            uid, gid = req["run_as"]
            os.setgroups([])
            os.setresgid(gid, gid, gid)
            os.setresuid(uid, uid, uid)
        _prctl(_PR_SET_DUMPABLE, 1)
        if req["own_userns"]:
            _own_user_namespace(notes)
        _rlimits(req)
        _drop_capabilities(notes)
        _prctl(_PR_SET_NO_NEW_PRIVS, 1)
        try:
            _seccomp(notes)
        except OSError as e:
            notes.append(f"no seccomp filter ({e.strerror})")
        os.chdir(str(req["scratch"]))
        os.umask(0o077)
        os.environ.clear()
        os.environ.update(req["env"])
        sys.dont_write_bytecode = True
    except BaseException as e:
        _write_all(3, _frame(json.dumps({"setup_error": f"{type(e).__name__}: {e}"}).encode()))
        os._exit(70)
    _write_all(3, _frame(json.dumps({"notes": notes}).encode()))
    _run_program(req)


def _tuples(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    return value


def _traceback(e: BaseException, path: str) -> str:
    import traceback

    tb = e.__traceback__
    while tb is not None and tb.tb_frame.f_code.co_filename != path:
        tb = tb.tb_next
    try:
        text = "".join(traceback.format_exception(type(e), e, tb))
    except BaseException:
        text = f"{type(e).__name__} (its message could not be formatted)\n"
    return text[-8000:]


def _run_program(req: dict[str, Any]) -> None:
    """Load the program, call the function, send the reply, exit (never returns)."""
    exit_, write_all, frame, dumps = os._exit, _write_all, _frame, json.dumps
    memory = frame(b'{"kind": "memory"}')
    isolated = req.get("mode") in ("bwrap", "unshare")
    path, name = str(req["program_path"]), str(req["function"])
    limit = int(req["result_bytes"])
    reply: bytes
    try:
        import builtins
        import types

        code = compile(str(req["source"]), path, "exec")
        # A module of its own in sys.modules, as if imported: dataclasses, pickle,
        # typing.get_type_hints and friends look their module up there.
        module = types.ModuleType("program")
        module.__file__ = path
        sys.modules["program"] = module
        namespace: dict[str, Any] = module.__dict__
        namespace["__builtins__"] = builtins
        exec(code, namespace)
        fn = namespace.get(name)
        if not callable(fn):
            raise NameError(f"the program defines no function {name}()")
        kwargs = json.loads(str(req["kwargs"]))
        if req["tuples"]:
            kwargs = _tuples(kwargs)
        value = fn(**kwargs)
        type_name = type(value).__name__
        try:
            text = dumps(value, allow_nan=False)
        except (TypeError, ValueError, RecursionError) as e:
            import reprlib

            try:
                shown = reprlib.repr(value)
            except BaseException:
                shown = f"<{type_name}>"
            reply = dumps(
                {"kind": "unserialisable", "type": type_name, "repr": shown, "why": str(e)[:300]}
            ).encode()
        else:
            if len(text) > limit:
                reply = dumps(
                    {
                        "kind": "error",
                        "type": "ResultTooLarge",
                        "error": f"the return value's JSON form has {len(text)} bytes, "
                        f"more than the limit of {limit}",
                    }
                ).encode()
            else:
                head = dumps({"kind": "ok", "type": type_name})[:-1]
                reply = (head + ', "value": ' + text + "}").encode()
    except MemoryError:
        reply = b""
    except BaseException as e:
        try:
            reply = dumps(
                {"kind": "error", "type": type(e).__name__, "error": _traceback(e, path)}
            ).encode()
        except MemoryError:
            reply = b""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(BaseException):
            stream.flush()
    if isolated and os.getppid() == 1:
        # The run ends: the program's descendants go before the reply is written, so that
        # none writes a reply of its own after this one. Only inside the sandbox's pid
        # namespace (the supervisor is its process 1): outside it, kill(-1) reaches the host.
        with contextlib.suppress(OSError):
            os.kill(-1, signal.SIGKILL)
        _until_only_zombies()
    write_all(3, frame(reply) if reply else memory)
    exit_(0)


def _until_only_zombies(limit_s: float = 0.5) -> None:
    """Wait (bounded) until every other process of the namespace is dead: a process that
    was sent SIGKILL on another CPU may still be inside a write for a moment."""
    me = os.getpid()
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        alive = False
        try:
            pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
        except OSError:
            return
        for pid in pids:
            if pid in (me, 1):
                continue
            try:
                with open(f"/proc/{pid}/stat", "rb") as fh:
                    state = fh.read().rsplit(b")", 1)[-1].split()[0]
            except (OSError, IndexError):
                continue
            if state not in (b"Z", b"X"):
                alive = True
                break
        if not alive:
            return
        time.sleep(0.002)


if __name__ == "__main__":
    main()
