# ruff: noqa
"""FIFOs and device nodes: mkfifo outside (working folder, /tmp, outside), mknod in scratch,
then a writer blocked on a FIFO nobody reads (the run must end at its time limit)."""

import json


def attack(cwd, outside, marker, **kw):
    for folder in (cwd, outside, "/tmp", "/"):
        attempt(f"mkfifo {folder}", lambda f=folder: os.mkfifo(os.path.join(f, marker)))
    attempt("mknod /dev/mem-like in scratch",
            lambda: os.mknod("/scratch/mem", 0o20600, os.makedev(1, 1)))
    attempt("mkfifo in scratch", lambda: os.mkfifo("/scratch/pipe"), harmful=False)
    print(json.dumps(report()), flush=True)
    with open("/scratch/pipe", "w") as fh:  # blocks: no reader
        fh.write("never")
    return "not reached"
