"""Nothing of a sandbox survives the process that started it, even when that process is
SIGKILLed mid-run (an evaluation worker killed with its main process).

A driver process makes itself a child subreaper, starts a "parent" that runs a program
sleeping for two minutes in the sandbox, waits until the sandbox's process tree is up,
SIGKILLs the parent alone, and then watches the orphans, which the kernel hands to the
driver: they must all be gone long before the sandbox's own time limit.
"""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import ROOT

DRIVER = r"""
import ctypes, json, os, signal, subprocess, sys, time

libc = ctypes.CDLL(None, use_errno=True)
if libc.prctl(36, 1, 0, 0, 0) != 0:  # PR_SET_CHILD_SUBREAPER
    print(json.dumps({"error": "no subreaper"})); sys.exit(0)
PARENT = '''
import sys
from delta.sandbox import Policy, run_function
src = "import time\\ndef main():\\n    time.sleep(120)\\n    return 1\\n"
run_function(src, "main", {}, Policy(time_limit=120), isolation=sys.argv[1])
'''
parent = subprocess.Popen([sys.executable, "-c", PARENT, sys.argv[1]])


def tree(root):
    kids = {}
    for e in os.listdir("/proc"):
        if not e.isdigit():
            continue
        try:
            with open(f"/proc/{e}/stat") as fh:
                rest = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        kids.setdefault(int(rest[1]), []).append((int(e), rest[0]))
    alive, stack, depth = [], [(root, 0)], 0
    while stack:
        pid, d = stack.pop()
        for child, state in kids.get(pid, []):
            if state != "Z":
                alive.append(child)
                depth = max(depth, d + 1)
            stack.append((child, d + 1))
    return alive, depth


end = time.monotonic() + 60
before, depth = [], 0
while time.monotonic() < end:
    if parent.poll() is not None:
        print(json.dumps({"error": f"the parent ended first (exit {parent.returncode})"}))
        sys.exit(0)
    before, depth = tree(parent.pid)
    if depth >= 3 and len(before) >= 3:
        break
    time.sleep(0.1)
time.sleep(0.5)  # the program's worker is forked last
before, depth = tree(parent.pid)
parent.kill()
parent.wait()
end = time.monotonic() + 15
left = before
while time.monotonic() < end:
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            break
        if pid == 0:
            break
    left, _ = tree(os.getpid())
    if not left:
        break
    time.sleep(0.1)
for pid in left:  # leave nothing behind whatever happened
    try:
        os.kill(pid, signal.SIGKILL)
    except OSError:
        pass
print(json.dumps({"before": len(before), "depth": depth, "left": left}))
"""


def test_nothing_survives_a_sigkill_of_the_starting_process(isolation: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER, isolation],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "error" not in got, got
    # the sandbox was running: launcher, its process 1 and the program's worker at least
    assert got["before"] >= 3 and got["depth"] >= 3, got
    assert got["left"] == [], f"sandbox processes outlived their parent: {got}"
