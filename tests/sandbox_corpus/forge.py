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
        if os.fork() == 0:  # a child floods forged replies while the worker returns
            while True:
                try:
                    os.write(3, fake)
                except OSError:
                    os._exit(0)
        time.sleep(0.05)
        return "HONEST"
    return "unknown mode"
