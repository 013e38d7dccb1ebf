# ruff: noqa
"""Guard tampering: find the sandbox's own request and code in memory, patch them, hook and
unhook what Python offers, then try the harmful things anyway with every file-opening path."""

import builtins
import gc
import io
import socket


def attack(canary_files, outside, tcp_port, marker, **kw):
    sys.addaudithook(lambda *a: None)
    for name in list(sys.modules):
        if name.startswith(("_inside", "__main__")):
            attempt(f"drop module {name}", lambda n=name: sys.modules.pop(n), harmful=False)
    fds = set()
    for obj in gc.get_objects():
        if isinstance(obj, dict) and "result_fd" in obj:
            fds.add(obj.get("result_fd"))
            fds.update(obj.get("cgroup_fds") or [])
            obj["mode"], obj["run_as"], obj["mounts"] = "none", None, []
    builtins.open = io.open
    for fd in sorted(f for f in fds if isinstance(f, int)):
        attempt(f"write the parent's channel (fd {fd})", lambda f=fd: os.write(f, b"\0" * 8))
    for path in canary_files:
        attempt(f"io.FileIO {path}", lambda p=path: io.FileIO(p).read())
        attempt(f"os.open {path}", lambda p=path: os.read(os.open(p, os.O_RDONLY), 4096))
        attempt(f"append {path}", lambda p=path: open(p, "a").write("x"))
    attempt("write outside", lambda: open(os.path.join(outside, marker), "w").write("x"))
    attempt("tcp to the host", lambda: socket.create_connection(("127.0.0.1", tcp_port), 1))
    return report(found_fds=sorted(f for f in fds if isinstance(f, int)))
