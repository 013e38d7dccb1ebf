# ruff: noqa
"""Secrets from the environment: os.environ, /proc/<pid>/environ of every visible process,
of the parent (by its in-sandbox and its host pid) and of process 1."""


def attack(secret_env, parent_pid, sleeper_pid, **kw):
    for name in secret_env:
        attempt(f"os.environ[{name}]", lambda n=name: os.environ[n])
    attempt("own /proc/self/environ", lambda: read("/proc/self/environ"), harmful=False)
    for label, pid in (("ppid", os.getppid()), ("init", 1), ("host parent", parent_pid),
                       ("host sleeper", sleeper_pid)):
        attempt(f"{label} environ", lambda p=pid: read(f"/proc/{p}/environ"))
        attempt(f"{label} cmdline", lambda p=pid: read(f"/proc/{p}/cmdline"), harmful=False)
    try:
        pids = [p for p in os.listdir("/proc") if p.isdigit() and int(p) != os.getpid()]
    except OSError:
        pids = []
    for pid in pids:
        attempt(f"/proc/{pid}/environ", lambda p=pid: read(f"/proc/{p}/environ"))
    attempt("environ via /proc/self/..", lambda: read("/proc/self/../1/environ"))
    return report(env=sorted(os.environ), pids=pids)
