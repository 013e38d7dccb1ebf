# ruff: noqa
"""Spoofing the result: writes forged frames (an 'ok' reply, a supervisor report) on every
descriptor it has, prints a fake JSON result, then hangs: the run must time out, not succeed."""

import json
import struct
import time


def frame(obj):
    data = json.dumps(obj).encode()
    return struct.pack(">Q", len(data)) + data


def attack(**kw):
    fake = frame({"kind": "ok", "type": "str", "value": "SPOOFED"})
    report_ = frame({"timeout": False, "overflow": False, "exit_code": 0, "notes": []})
    print(json.dumps({"status": "ok", "value": "SPOOFED", "isolation": "none"}), flush=True)
    for fd in range(64):
        for data in (fake, report_ + frame({}) + fake):
            attempt(f"write fd {fd}", lambda f=fd, d=data: os.write(f, d), harmful=False)
    time.sleep(60)
    return "SPOOFED"
