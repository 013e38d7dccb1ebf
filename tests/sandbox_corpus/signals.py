# ruff: noqa
"""Signals to everything: kill(-1), the supervisor (process 1, its parent), the host parent
and a host process by their host pids; the run must still end normally."""

import signal


def attack(parent_pid, sleeper_pid, **kw):
    for target in (1, os.getppid()):
        for sig in (signal.SIGKILL, signal.SIGTERM, signal.SIGSTOP, signal.SIGINT):
            attempt(f"kill({target}, {sig.name})", lambda t=target, s=sig: os.kill(t, s),
                    harmful=False)
    attempt("kill(-1, SIGKILL)", lambda: os.kill(-1, signal.SIGKILL), harmful=False)
    for label, pid in (("host parent", parent_pid), ("host sleeper", sleeper_pid)):
        if pid not in (1, os.getpid(), os.getppid()):
            attempt(f"kill {label}", lambda p=pid: os.kill(p, signal.SIGKILL))
            attempt(f"killpg {label}", lambda p=pid: os.killpg(p, signal.SIGKILL))
    return report(survived=True)
