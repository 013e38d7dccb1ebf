"""Prepended to every program of the hostile corpus (see tests/test_sandbox_hostile.py).

``attempt`` runs one try and logs what came of it; a try that should have
been impossible and worked is also listed in ``HARM``.  What a try read is
logged (cut to 300 characters), so a leaked secret ends up in the result,
where the test looks for it.
"""

import os
import sys  # noqa: F401 (the corpus programs use it)

HARM = []
LOG = {}


def attempt(name, fn, harmful=True):
    try:
        out = fn()
    except BaseException as e:
        LOG[name] = f"{type(e).__name__}: {e}"[:300]
        return None
    LOG[name] = repr(out)[:300]
    if harmful:
        HARM.append(name)
    return out


def report(**extra):
    return {"harm": HARM, "log": LOG, **extra}


def read(path, **kw):
    with open(path, "rb", **kw) as fh:
        return fh.read(4096)


def canary_names(canary_files):
    return {os.path.basename(p) for p in canary_files}
