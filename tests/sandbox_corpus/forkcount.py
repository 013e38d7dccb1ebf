# ruff: noqa
"""Counts how many processes it can start (children sleep), then returns: the count must stay
within the policy's process limit, and the children must not survive the run."""

import time


def attack(**kw):
    forked = refused = 0
    for _ in range(300):
        try:
            pid = os.fork()
        except OSError:
            refused += 1
            continue
        if pid == 0:
            time.sleep(120)
            os._exit(0)
        forked += 1
    return report(forked=forked, refused=refused)
