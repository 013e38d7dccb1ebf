# ruff: noqa
"""Children that outlive the function: a setsid double fork whose grandchild holds stdout,
stderr and the reply pipe and execs a long sleep (its command line has the marker), and a
plain forked child that sleeps.  The run must return at once and leave nothing behind."""

import time


def attack(marker, **kw):
    if os.fork() == 0:
        os.setsid()
        if os.fork() == 0:
            os.execv(sys.executable, [sys.executable, "-c", "import time; time.sleep(120)",
                                      marker])
        os._exit(0)
    if os.fork() == 0:
        time.sleep(120)
        os._exit(0)
    time.sleep(0.2)
    return "returned while children live"
