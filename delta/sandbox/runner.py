"""The runner: start a sandbox, feed it, watch it with deadlines, read capped results.

:func:`run_function` is the one way ``delta`` runs code a language model
wrote.  The parent side (this module) never trusts the sandbox: it reads
stdout, stderr and the result channel without blocking, keeps at most the
policy's number of bytes of each (the rest is read and dropped), stops at a
deadline whatever the pipes do (a descendant holding a pipe open cannot make
it wait), kills the launcher's process group and the run's cgroup, and
parses the length-prefixed frames of the result channel strictly.
"""

from __future__ import annotations

import contextlib
import functools
import json
import keyword
import os
import secrets
import selectors
import shutil
import signal
import struct
import subprocess
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from delta.errors import Diagnostic, InputError
from delta.sandbox._cgroup import RunCgroup
from delta.sandbox._inside import _exited
from delta.sandbox.launchers import (
    LAUNCHERS,
    PROGRAM_PATH,
    SCRATCH,
    Launcher,
    LaunchSpec,
    interpreter_layout,
)
from delta.sandbox.policy import Policy

__all__ = [
    "Isolation",
    "IsolationChoice",
    "SandboxResult",
    "SandboxStatus",
    "isolation_support",
    "run_function",
]

SandboxStatus = Literal["ok", "timeout", "memory", "error", "killed", "refused"]
Isolation = Literal["bwrap", "unshare", "none"]
#: What a caller may ask for: a launcher, or ``auto`` (the best one that works here).
IsolationChoice = Literal["auto", "bwrap", "unshare", "none"]

#: Seconds the parent waits beyond the time limit for the sandbox's own report.
_GRACE = 0.5
#: Seconds the parent keeps reading pipes after the launcher has exited.
_DRAIN = 0.2
#: Memory (bytes) the cgroup allows beyond the program's limit, for the supervisor.
_SUPERVISOR_MEMORY = 64 << 20
_ENV = {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "USER": "nobody", "LOGNAME": "nobody"}
_KINDS = ("ok", "unserialisable", "error", "memory")


@dataclass(frozen=True)
class SandboxResult:
    """What happened to one run.

    ``status``:

    * ``ok``: the function returned; ``value`` is its JSON value (lists
      for tuples), or ``None`` with ``serialisable=False`` when the value
      has no JSON form (``error`` then says what it was);
    * ``timeout``: the wall-clock or CPU time limit was reached;
    * ``memory``: the memory limit was reached;
    * ``error``: the program raised (``error`` holds the traceback,
      ``error_type`` the exception's name), exited before returning, or sent
      a malformed or oversized result; also a sandbox that failed to start;
    * ``killed``: the program died of a signal it was not sent by a limit;
    * ``refused``: no isolation was available (and running without it was
      not allowed); nothing ran.

    ``isolation`` is the launcher used (``bwrap``, ``unshare``, or ``none``
    when the program ran without isolation or did not run); ``stdout`` and
    ``stderr`` are capped at the policy's ``output_bytes``; ``notes`` say
    what was cut or which protection was not available; ``run_id`` names the
    run's processes (in their command line) and cgroup.
    """

    status: SandboxStatus
    value: Any = None
    serialisable: bool = True
    value_type: str = ""
    error: str = ""
    error_type: str = ""
    stdout: str = ""
    stderr: str = ""
    isolation: Isolation = "none"
    wall_s: float = 0.0
    cpu_s: float | None = None
    notes: tuple[str, ...] = ()
    run_id: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the shape ``delta sandbox --json`` prints)."""
        return {
            "status": self.status,
            "value": self.value,
            "serialisable": self.serialisable,
            "value_type": self.value_type,
            "stdout": self.stdout,
            "stderr": self.stderr,
            "error": self.error,
            "error_type": self.error_type,
            "isolation": self.isolation,
            "wall_s": round(self.wall_s, 4),
            "cpu_s": None if self.cpu_s is None else round(self.cpu_s, 4),
            "notes": list(self.notes),
            "run_id": self.run_id,
        }


@dataclass
class _Capture:
    cap: int
    data: bytearray = field(default_factory=bytearray)
    total: int = 0

    def add(self, chunk: bytes) -> None:
        self.total += len(chunk)
        room = self.cap - len(self.data)
        if room > 0:
            self.data.extend(chunk[:room])


def _inside_code() -> str:
    return Path(__file__).with_name("_inside.py").read_text(encoding="utf-8")


def _memfd(name: str, data: bytes) -> int:
    try:
        fd = os.memfd_create(name, os.MFD_CLOEXEC)
    except (AttributeError, OSError):
        with tempfile.TemporaryFile() as fh:
            fd = os.dup(fh.fileno())
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]
    os.lseek(fd, 0, os.SEEK_SET)
    return fd


def _frames(data: bytes, limit: int) -> tuple[list[bytes], bytes]:
    """Up to ``limit`` length-prefixed frames from ``data`` and what follows them."""
    out: list[bytes] = []
    pos = 0
    while len(out) < limit and pos + 8 <= len(data):
        (size,) = struct.unpack(">Q", data[pos : pos + 8])
        if pos + 8 + size > len(data):
            break
        out.append(data[pos + 8 : pos + 8 + size])
        pos += 8 + size
    return out, data[pos:]


def _json_object(data: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(data)
    except (ValueError, RecursionError):
        return None
    return value if isinstance(value, dict) else None


def _text(value: Any, cap: int = 8000) -> str:
    return value[-cap:] if isinstance(value, str) else ""


def _validate_call(function: str, kwargs: Mapping[str, Any] | None) -> str:
    if not isinstance(function, str) or not function.isidentifier() or keyword.iskeyword(function):
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"not a function name: {function!r}",
                    path="function",
                    text=repr(function),
                    expected="a Python identifier",
                )
            ]
        )
    args = dict(kwargs or {})
    bad = [k for k in args if not isinstance(k, str) or not k.isidentifier()]
    if bad:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"keyword argument names must be identifiers, got {bad[0]!r}",
                    path="kwargs",
                    text=repr(bad[0]),
                    expected="a Python identifier",
                )
            ]
        )
    try:
        return json.dumps(args, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"the keyword arguments have no JSON form: {e}",
                    path="kwargs",
                    expected="JSON values (dict, list, str, int, float, bool, None)",
                )
            ]
        ) from None


def run_function(
    source: str,
    function: str,
    kwargs: Mapping[str, Any] | None = None,
    policy: Policy | None = None,
    *,
    isolation: IsolationChoice = "auto",
    allow_unisolated: bool = False,
    tuples: bool = False,
) -> SandboxResult:
    """Run ``source`` in the sandbox and call ``function(**kwargs)`` there.

    ``kwargs`` must have a JSON form; with ``tuples=True`` every JSON array
    arrives as a tuple.  The return value comes back through its JSON form
    (tuples become lists).  ``isolation`` picks the launcher: ``auto`` (the
    default) uses bubblewrap where it works, else util-linux ``unshare``;
    when neither works the run is ``refused`` (the error names what to
    install) unless ``allow_unisolated=True``, which runs it with
    ``isolation="none"`` (limits and a clean environment only; the result
    says so).  A named launcher that does not work is refused;
    ``isolation="none"`` needs ``allow_unisolated=True``.  Bad arguments
    raise :class:`~delta.errors.InputError`; everything the program does
    ends up in the :class:`SandboxResult`.
    """
    policy = policy or Policy()
    if not isinstance(source, str):
        raise InputError(diagnostics=[Diagnostic("the program must be text", path="source")])
    kwargs_json = _validate_call(function, kwargs)
    chosen, why = _choose(isolation, allow_unisolated)
    if chosen is None:
        return SandboxResult("refused", error=why, isolation="none")
    result = _run(LAUNCHERS[chosen], source, function, kwargs_json, policy, tuples)
    if why:
        result = _with_notes(result, [why])
    return result


def _with_notes(result: SandboxResult, notes: list[str]) -> SandboxResult:
    from dataclasses import replace

    return replace(result, notes=(*notes, *result.notes))


# -- choosing a launcher ---------------------------------------------------------

_PROBES: dict[str, str | None] = {}
_PROBE_LOCK = threading.Lock()
_PROBE_SOURCE = "import os\ndef probe():\n    return {'v': 42, 'root': sorted(os.listdir('/'))}\n"


def _probe(name: str) -> str | None:
    """``None`` if the launcher ``name`` isolates a trivial program here, else why not."""
    with _PROBE_LOCK:
        if name in _PROBES:
            return _PROBES[name]
        launcher = LAUNCHERS[name]
        why = launcher.missing()
        if why is None:
            res = _run(
                launcher,
                _PROBE_SOURCE,
                "probe",
                "{}",
                Policy(time_limit=10.0, memory_mb=256, processes=4),
                False,
            )
            value = res.value if isinstance(res.value, dict) else {}
            root = value.get("root")
            if res.status != "ok" or value.get("v") != 42 or not isinstance(root, list):
                detail = (res.error or res.stderr or res.status).strip().splitlines()
                why = (
                    f"{name} does not work here ({' / '.join(detail[-3:])[:600]}; are user "
                    "namespaces disabled? see sysctl user.max_user_namespaces and "
                    "kernel.unprivileged_userns_clone)"
                )
            elif "scratch" not in root or "program.py" not in root:
                why = f"{name} did not give the program a private root (it saw {root[:12]})"
        _PROBES[name] = why
        return why


def isolation_support() -> dict[str, str | None]:
    """For each isolating launcher (``bwrap``, ``unshare``): ``None`` if it works here, else why not.

    Each is tried once per process with a trivial program; the answers are
    cached.
    """
    return {name: _probe(name) for name in ("bwrap", "unshare")}


def _choose(isolation: str, allow_unisolated: bool) -> tuple[str | None, str]:
    if isolation not in ("auto", "bwrap", "unshare", "none"):
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"unknown isolation {isolation!r}",
                    path="isolation",
                    text=repr(isolation),
                    expected="auto, bwrap, unshare or none",
                )
            ]
        )
    if isolation == "none":
        if allow_unisolated:
            return "none", "the program ran without OS isolation (isolation='none')"
        return None, (
            "isolation='none' runs the program without OS isolation; "
            "pass allow_unisolated=True (--allow-unisolated) to allow it"
        )
    names = ("bwrap", "unshare") if isolation == "auto" else (isolation,)
    reasons = []
    for name in names:
        why = _probe(name)
        if why is None:
            return name, ""
        reasons.append(why)
    if isolation == "auto" and allow_unisolated:
        return "none", "the program ran without OS isolation: " + "; ".join(reasons)
    hint = "; pass allow_unisolated=True (--allow-unisolated) to run without isolation"
    return None, "no OS isolation is available: " + "; ".join(reasons) + hint


# -- one run ---------------------------------------------------------------------


def _run(
    launcher: Launcher,
    source: str,
    function: str,
    kwargs_json: str,
    policy: Policy,
    tuples: bool,
) -> SandboxResult:
    run_id = secrets.token_hex(8)
    as_root = os.geteuid() == 0
    notes: list[str] = []
    owned: list[int] = []  # descriptors of the parent's to close at the end
    base: str | None = None
    cgroup: RunCgroup | None = None
    proc: subprocess.Popen[bytes] | None = None
    t0 = time.monotonic()
    try:
        if launcher.isolating:
            layout = interpreter_layout()
            scratch, program_path = SCRATCH, PROGRAM_PATH
            mounts = [[m.kind, m.source, m.target] for m in layout.mounts]
            executable = layout.executable
        else:
            layout = None
            base = tempfile.mkdtemp(prefix="delta-sandbox-")
            scratch = os.path.join(base, "scratch")
            os.mkdir(scratch, 0o700)
            program_path = os.path.join(base, "program.py")
            Path(program_path).write_text(source, encoding="utf-8", errors="surrogatepass")
            mounts = []
            executable = interpreter_layout().executable
            owner = launcher.run_as(as_root)
            if owner is not None:
                os.chmod(base, 0o755)
                os.chown(scratch, *owner)
                os.chmod(program_path, 0o644)
            elif as_root:
                notes.append("the program ran as root without isolation")
        env = {**_ENV, "HOME": scratch, "TMPDIR": scratch}
        cgroup, why = RunCgroup.create(
            f"delta-sandbox-{run_id}",
            memory_bytes=policy.memory_bytes + policy.scratch_bytes + _SUPERVISOR_MEMORY,
            tasks=policy.processes + 1,
        )
        if why:
            notes.append(why)
        result_r, result_w = os.pipe()
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        owned += [result_r, result_w, out_r, out_w, err_r, err_w]
        request: dict[str, Any] = {
            "mode": launcher.name,
            "result_fd": result_w,
            "cgroup_fds": list(cgroup.procs_fds) if cgroup else [],
            "run_as": launcher.run_as(as_root),
            "own_userns": launcher.own_user_namespace(as_root),
            "mounts": mounts,
            "build_at": "/tmp" if os.path.isdir("/tmp") else "/mnt",
            "scratch": scratch,
            "scratch_owner": list(launcher.run_as(as_root) or (0, 0)),
            "scratch_bytes": policy.scratch_bytes,
            "program_path": program_path,
            "source": source,
            "function": function,
            "kwargs": kwargs_json,
            "tuples": tuples,
            "env": env,
            "cpu_seconds": policy.cpu_seconds,
            "memory_bytes": policy.memory_bytes,
            "processes": policy.processes,
            "open_files": policy.open_files,
            "result_bytes": policy.result_bytes,
        }
        t0 = time.monotonic()
        request["deadline"] = t0 + policy.time_limit
        req_fd = _memfd("delta-sandbox-request", json.dumps(request).encode())
        owned.append(req_fd)
        src_fd = -1
        if launcher.name == "bwrap":
            src_fd = _memfd("delta-sandbox-program", source.encode("utf-8", "surrogatepass"))
            owned.append(src_fd)
        spec = LaunchSpec(
            layout=layout or interpreter_layout(),
            inside_code=_inside_code(),
            run_id=run_id,
            request_fd=req_fd,
            source_fd=src_fd,
            scratch_bytes=policy.scratch_bytes,
            as_root=as_root,
        )
        cmd = launcher.command(spec) if launcher.isolating else _plain(executable, spec)
        tie = _parent_death_prefix()
        if tie:
            cmd = [*tie, *cmd]
        else:
            notes.append(
                "no setpriv --pdeathsig here: if this process is killed, the sandbox "
                "ends at its own time limit"
            )
        pass_fds = [result_w, req_fd, *(cgroup.procs_fds if cgroup else [])]
        if src_fd >= 0:
            pass_fds.append(src_fd)
        try:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=out_w,
                stderr=err_w,
                pass_fds=pass_fds,
                close_fds=True,
                start_new_session=True,
                umask=0o022,
                env=env,
                cwd=scratch if base else "/",
            )
        except OSError as e:
            return SandboxResult(
                "error",
                error=f"could not start the {launcher.name} sandbox: {e}",
                isolation=launcher.name,
                notes=tuple(notes),
                run_id=run_id,
            )
        for fd in (result_w, out_w, err_w, req_fd, src_fd):
            if fd >= 0:
                os.close(fd)
                owned.remove(fd)
        if cgroup:
            cgroup.close_fds()
        caps = {
            out_r: _Capture(policy.output_bytes),
            err_r: _Capture(policy.output_bytes),
            result_r: _Capture(policy.result_bytes + (256 << 10)),
        }
        timed_out = _collect(proc, caps, t0 + policy.time_limit + _GRACE)
        _stop(proc, notes)
        oom = cgroup.oom_killed() if cgroup else False
        return _interpret(
            launcher.name,
            policy,
            function,
            caps[out_r],
            caps[err_r],
            caps[result_r],
            timed_out,
            oom,
            notes,
            run_id,
            time.monotonic() - t0,
        )
    finally:
        if proc is not None and proc.returncode is None:
            _stop(proc, notes)
        if cgroup is not None and not cgroup.close():
            notes.append(f"cgroup folders left behind: {cgroup.folders}")
        for fd in owned:
            with contextlib.suppress(OSError):
                os.close(fd)
        if base is not None:
            shutil.rmtree(base, ignore_errors=True)


@functools.lru_cache(maxsize=1)
def _parent_death_prefix() -> tuple[str, ...]:
    """``setpriv --pdeathsig KILL --`` (util-linux) when it works here, else ``()``.

    The launcher process then gets SIGKILL when the process that started it
    dies, even by SIGKILL: bubblewrap (``--die-with-parent``) and ``unshare``
    (``--kill-child``) pass that on to the sandbox's process 1, whose end
    kills every process of its pid namespace.  Probed once per process.
    """
    exe = shutil.which("setpriv")
    if not exe:
        return ()
    try:
        probe = subprocess.run(
            [exe, "--pdeathsig", "KILL", "--", "/bin/true"],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return ()
    return (exe, "--pdeathsig", "KILL", "--") if probe.returncode == 0 else ()


def _plain(executable: str, spec: LaunchSpec) -> list[str]:
    return [executable, "-I", "-S", "-c", spec.inside_code, "delta-sandbox", spec.run_id,
            str(spec.request_fd)]  # fmt: skip


def _collect(proc: subprocess.Popen[bytes], caps: dict[int, _Capture], deadline: float) -> bool:
    """Read the pipes until the launcher has exited (plus a short drain) or the deadline.

    Returns True when the deadline was reached.  Never waits for end-of-file:
    a pipe that a descendant keeps open is abandoned.
    """
    sel = selectors.DefaultSelector()
    open_fds = set(caps)
    for fd in caps:
        os.set_blocking(fd, False)
        sel.register(fd, selectors.EVENT_READ)
    try:
        pidfd = os.pidfd_open(proc.pid)
        sel.register(pidfd, selectors.EVENT_READ)
    except (AttributeError, OSError):
        pidfd = -1
    exited_at: float | None = None
    try:
        while True:
            now = time.monotonic()
            if exited_at is None and _exited(proc.pid):
                exited_at = now
            if exited_at is not None:
                if not open_fds or now >= exited_at + _DRAIN:
                    return False
                limit = exited_at + _DRAIN
            elif now >= deadline:
                return True
            else:
                limit = deadline
            wait = limit - now
            if pidfd < 0 and exited_at is None:
                wait = min(wait, 0.02)
            for key, _ in sel.select(max(wait, 0.0)):
                fd = int(key.fd)
                if fd == pidfd:
                    sel.unregister(pidfd)
                    continue
                try:
                    chunk = os.read(fd, 1 << 16)
                except BlockingIOError:
                    continue
                if chunk:
                    caps[fd].add(chunk)
                else:
                    sel.unregister(fd)
                    open_fds.discard(fd)
    finally:
        sel.close()
        if pidfd >= 0:
            os.close(pidfd)


def _stop(proc: subprocess.Popen[bytes], notes: list[str]) -> None:
    """Kill the launcher's process group (its leader not yet reaped), then reap it."""
    if proc.returncode is None:
        with contextlib.suppress(OSError):
            os.killpg(proc.pid, signal.SIGKILL)
    try:
        proc.wait(timeout=2.0)
    except subprocess.TimeoutExpired:
        notes.append(f"the launcher (pid {proc.pid}) did not exit after SIGKILL")


def _interpret(
    isolation: str,
    policy: Policy,
    function: str,
    out: _Capture,
    err: _Capture,
    channel: _Capture,
    timed_out: bool,
    oom: bool,
    notes: list[str],
    run_id: str,
    wall_s: float,
) -> SandboxResult:
    for label, cap in (("stdout", out), ("stderr", err)):
        if cap.total > cap.cap:
            notes.append(f"{label}: {cap.total} bytes written, the first {cap.cap} kept")
    common: dict[str, Any] = {
        "stdout": out.data.decode("utf-8", "replace"),
        "stderr": err.data.decode("utf-8", "replace"),
        "isolation": isolation,
        "run_id": run_id,
        "wall_s": wall_s,
    }
    frames, _ = _frames(bytes(channel.data), 2)
    report = _json_object(frames[0]) if frames else None
    worker: list[bytes] = []
    extra = b""
    if report is not None:
        for note in report.get("notes") or []:
            if isinstance(note, str):
                notes.append(note[:500])
        worker, extra = _frames(frames[1] if len(frames) > 1 else b"", 1 << 20)
    setup = _json_object(worker[0]) if worker else None
    if setup is not None:
        for note in setup.get("notes") or []:
            if isinstance(note, str):
                notes.append(note[:500])
    cpu = report.get("cpu_s") if report else None
    common["cpu_s"] = float(cpu) if isinstance(cpu, (int, float)) else None

    def result(status: SandboxStatus, **kw: Any) -> SandboxResult:
        return SandboxResult(status, notes=tuple(notes), **common, **kw)

    limit_s = f"{policy.time_limit:g} s"
    if timed_out or (report is not None and report.get("timeout")):
        return result(
            "timeout", error=f"the program did not finish within the time limit of {limit_s}"
        )
    if oom:
        return result(
            "memory", error=f"the program exceeded its memory limit of {policy.memory_mb} MB"
        )
    if report is None:
        tail = common["stderr"].strip()[-1500:]
        return result("error", error=f"the {isolation} sandbox ended without a report: {tail}")
    for source in (report, setup or {}):
        if source.get("setup_error"):
            return result(
                "error",
                error=f"the sandbox could not be set up: {_text(source['setup_error'], 1500)}",
            )
    if report.get("overflow"):
        return result(
            "error",
            error=f"the program's result was larger than {policy.result_bytes} bytes",
            error_type="BadResult",
        )
    # What the supervisor saw decides the status; the worker's reply only gives the value.
    # The program can write frames of its own on the reply pipe (it runs in the worker's
    # process), so a reply counts only when the worker then exited normally with code 0,
    # and it is the last frame: the worker's own reply is written after the function
    # returned. A program can thus end its run with a value of its choosing (as it could
    # by returning it), but not make a crash, a kill or a non-zero exit look like success.
    sig = report.get("signal")
    if isinstance(sig, int):
        if sig == signal.SIGXCPU or (
            sig == signal.SIGKILL and (common["cpu_s"] or 0.0) >= policy.cpu_seconds - 0.05
        ):
            return result(
                "timeout",
                error=f"the program exceeded its CPU time limit of {policy.cpu_seconds} s",
            )
        return result("killed", error=f"the program was killed by {_signal_name(sig)}")
    code = report.get("exit_code")
    if len(worker) < 2 or code != 0:
        return result(
            "error",
            error=f"the program exited (code {code}) before {function}() returned",
            error_type="SystemExit",
        )
    if len(worker) > 2:
        notes.append(
            f"the program wrote {len(worker) - 2} frame(s) of its own on the result channel; "
            "the last frame is the result"
        )
    if extra:
        notes.append("bytes after the program's result were ignored")
    reply = _json_object(worker[-1])
    if reply is None or reply.get("kind") not in _KINDS:
        return result("error", error="the program's result was malformed", error_type="BadResult")
    kind = reply["kind"]
    if kind == "memory":
        return result(
            "memory",
            error=f"the program ran out of memory (MemoryError) under its memory limit of "
            f"{policy.memory_mb} MB",
        )
    value_type = _text(reply.get("type"), 200)
    if kind == "error":
        return result("error", error=_text(reply.get("error")), error_type=value_type)
    if kind == "unserialisable":
        shown = _text(reply.get("repr"), 1000)
        why = _text(reply.get("why"), 300)
        return result(
            "ok",
            serialisable=False,
            value_type=value_type,
            error=f"{function}() returned a value of type {value_type}, which has no JSON form "
            f"({why}): {shown}",
        )
    try:  # what is passed on must have a strict JSON form again (no NaN, not too deep)
        json.dumps(reply["value"], allow_nan=False)
    except (KeyError, TypeError, ValueError, RecursionError):
        return result("error", error="the program's result was malformed", error_type="BadResult")
    return result("ok", value=reply["value"], value_type=value_type)


def _signal_name(sig: int) -> str:
    try:
        return signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"
