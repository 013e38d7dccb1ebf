"""Where a number came from: the provenance fields of every trial record and of the report.

:func:`provenance` describes the process it is called in::

    {"delta_version": "0.1.0", "git_commit": "3f2a...", "git_dirty": False,
     "python": "CPython 3.11.7", "platform": "Linux-6.1-x86_64-with-glibc2.36",
     "compiled_planner": True}

``git_commit`` is the commit of the checkout ``delta`` was imported from, or
``"unknown"`` when it is not a git checkout (an installed wheel) or git is
not there; ``git_dirty`` says whether tracked files differ from that commit
(``None`` when unknown).  ``compiled_planner`` is whether the planner's hot
modules run compiled (see :mod:`delta._native`).  The runner adds
``model``, ``model_parameters``, ``seed`` and ``executor`` to each record.
"""

from __future__ import annotations

import functools
import platform
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["PROVENANCE_KEYS", "compiled_planner", "git_state", "provenance"]

#: The provenance keys of every trial record.
PROVENANCE_KEYS: tuple[str, ...] = (
    "delta_version",
    "git_commit",
    "python",
    "platform",
    "compiled_planner",
    "model",
    "model_parameters",
    "seed",
    "executor",
)

_ROOT = Path(__file__).resolve().parents[2]
_GIT_TIMEOUT_S = 10.0


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(_ROOT), *args],
            capture_output=True,
            text=True,
            timeout=_GIT_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def git_state() -> tuple[str, bool | None]:
    """``(commit, dirty)`` of the checkout ``delta`` runs from (``("unknown", None)`` if none).

    Only a work tree whose top level holds this very package counts, so an
    installed copy inside some other repository says ``unknown``.
    """
    top = _git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != _ROOT:
        return "unknown", None
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return "unknown", None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit, (None if status is None else bool(status))


def compiled_planner() -> bool:
    """True if every compiled planner module runs compiled in this process."""
    from delta import _native

    return all(v == "compiled" for v in _native.status().values())


def provenance(*, git: bool = True) -> dict[str, Any]:
    """The provenance of this process (see the module docstring); ``git=False`` skips git."""
    from delta import __version__

    commit, dirty = git_state() if git else ("unknown", None)
    return {
        "delta_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "platform": platform.platform(),
        "compiled_planner": compiled_planner(),
    }
