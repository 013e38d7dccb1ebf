"""A pause point for the crash tests of the runner (private).

``DELTA_EVAL_HOLD=POINT`` (``planned``, ``optimal:N``, ``record:N``,
``report``) makes the process stop at that point of a run: it writes
``.hold`` (holding the point's name) into the run folder and sleeps, so that
a test can ``SIGKILL`` it at a known moment: after the plan is written, after
the ``N``-th optimal plan (both before the first record), after the ``N``-th
record of this session, or in the middle of writing the report.
The pause is bounded (:data:`HOLD_S`); without the variable nothing happens.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["ENV_VAR", "HOLD_S", "hold"]

ENV_VAR = "DELTA_EVAL_HOLD"
#: The longest pause, seconds (the run then goes on).
HOLD_S = 300.0


def hold(point: str, folder: Path) -> None:
    """Pause at ``point`` if ``DELTA_EVAL_HOLD`` names it (see the module docstring)."""
    if os.environ.get(ENV_VAR) != point:
        return
    (folder / ".hold").write_text(point, encoding="utf-8")
    deadline = time.monotonic() + HOLD_S
    while time.monotonic() < deadline:
        time.sleep(0.05)
