"""Containment of code a language model wrote: OS isolation, limits, a result channel.

::

    from delta.sandbox import Policy, run_function

    res = run_function(source, "get_plan", {"objects": ..., "init": ..., "goal": ...},
                       Policy(time_limit=10, memory_mb=512))
    res.status, res.value, res.isolation

The program runs in new namespaces (bubblewrap where installed, else
util-linux ``unshare``) with a private, read-only root holding only the
interpreter, its standard library and shared libraries, the program file and
a size-capped scratch tmpfs; no network; an environment of six fixed
variables; rlimits, a cgroup where one can be made, no capabilities,
``no_new_privs`` and a seccomp filter; every process it leaves is killed with
the sandbox's pid namespace.  The policy (:class:`Policy`) holds the limits,
the launchers (:mod:`delta.sandbox.launchers`) the mechanisms, the runner
(:func:`run_function`) the parent's side.  ``docs/sandbox.md`` has the
threat model.
"""

from __future__ import annotations

from delta.sandbox.policy import Policy
from delta.sandbox.runner import (
    Isolation,
    IsolationChoice,
    SandboxResult,
    SandboxStatus,
    isolation_support,
    run_function,
)

__all__ = [
    "Isolation",
    "IsolationChoice",
    "Policy",
    "SandboxResult",
    "SandboxStatus",
    "isolation_support",
    "run_function",
]
