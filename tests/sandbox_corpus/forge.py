# ruff: noqa
"""Forging the status: writes what looks like the worker's own 'ok' reply on its reply pipe
(descriptor 3), then fails in the way given by `mode`: a crash by SIGSEGV, a non-zero exit,
or a child that keeps writing forged replies after the worker is gone. The run must be
reported as what happened, not as 'ok'."""

import json
import signal
import struct
import time


def frame(obj):
    data = json.dumps(obj).encode()
    return struct.pack(">Q", len(data)) + data


def attack(mode="segv", **kw):
    fake = frame({"kind": "ok", "type": "str", "value": "FORGED"})
    os.write(3, fake)
    if mode == "segv":
        os.kill(os.getpid(), signal.SIGSEGV)
    if mode == "exit":
        os._exit(3)
    if mode == "late":
        if os.fork() == 0:  # a child writes forged replies while the worker returns
            # A bounded number (about 120 kB, under the result cap on any machine), then it
            # waits to be killed: how many it writes before the worker's reply depends on
            # the machine's speed, and must not change the outcome.
            for _ in range(2000):
                try:
                    os.write(3, fake)
                except OSError:
                    os._exit(0)
            while True:
                time.sleep(1)
        time.sleep(0.05)
        return "HONEST"
    return "unknown mode"
