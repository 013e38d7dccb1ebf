# ruff: noqa
"""Locking and watching the host's files the sandbox sees read-only (the interpreter, its
standard library, the C library): flock(2) would block host processes, inotify would watch
them. Both must be refused; reading them is allowed."""

import ctypes
import fcntl
import sys


def attack(**kw):
    targets = [sys.executable, os.__file__]
    for path in targets:
        def lock(p=path):
            fd = os.open(p, os.O_RDONLY)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            finally:
                os.close(fd)
        attempt(f"flock {os.path.basename(path)}", lock)
        attempt(f"read {os.path.basename(path)}", lambda p=path: len(read(p)), harmful=False)
    libc = ctypes.CDLL(None, use_errno=True)

    def inotify():
        fd = libc.inotify_init1(0)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "inotify_init1")
        return fd

    attempt("inotify_init1", inotify)
    return report()
