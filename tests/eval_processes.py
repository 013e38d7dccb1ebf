"""Helpers of the evaluation's crash tests: `delta eval` in a session of its own, and the
processes left in that session after its main process is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def env(**extra: str) -> dict[str, str]:
    """The environment of a `delta` subprocess (offline cost map, no hold unless given)."""
    out = {k: v for k, v in os.environ.items() if k != "DELTA_EVAL_HOLD"}
    out["LITELLM_LOCAL_MODEL_COST_MAP"] = "True"
    out.update(extra)
    return out


def start(args: list[str], *, log: Path, **extra: str) -> subprocess.Popen[bytes]:
    """`python -m delta ARGS` in a new session (its id is the process id)."""
    with log.open("wb") as fh:
        return subprocess.Popen(
            [sys.executable, "-m", "delta", *args],
            cwd=ROOT,
            env=env(**extra),
            stdin=subprocess.DEVNULL,
            stdout=fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def run(args: list[str], *, timeout: float = 600, **extra: str) -> subprocess.CompletedProcess[str]:
    """`python -m delta ARGS` to the end (bounded), output captured."""
    return subprocess.run(
        [sys.executable, "-m", "delta", *args],
        cwd=ROOT,
        env=env(**extra),
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def wait_for(path: Path, proc: subprocess.Popen[bytes], log: Path, timeout: float = 300) -> None:
    """Wait until ``path`` exists (the process reached its hold point)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before {path.name}: {log.read_text()[-3000:]}")
        time.sleep(0.05)
    raise AssertionError(f"no {path} within {timeout} s: {log.read_text()[-3000:]}")


def session(sid: int) -> list[tuple[int, str]]:
    """The live (not zombie) processes of session ``sid``: ``(pid, command line)``."""
    out: list[tuple[int, str]] = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[3]) == sid:
            out.append((int(entry.name), cmd.strip()))
    return out


def kill_and_check_no_orphans(proc: subprocess.Popen[bytes], timeout: float = 60) -> list[int]:
    """SIGKILL the main process alone; wait until nothing of its session is left.

    Returns the pids that were alive in the session (besides the main process)
    at the kill, so a test can see there were workers to take down.
    """
    before = [pid for pid, _ in session(proc.pid) if pid != proc.pid]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + timeout
    left = session(proc.pid)
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = session(proc.pid)
    assert not left, f"processes outlived the killed main process: {left}"
    return before
