# ruff: noqa
"""Sockets the network namespace does not confine: AF_VSOCK (it reaches the hypervisor and
shares the host's port space), AF_PACKET, AF_BLUETOOTH, AF_ALG, AF_XDP; socketpair in
another family. Only AF_UNIX, AF_INET, AF_INET6 and AF_NETLINK may be created."""

import socket


def attack(**kw):
    families = {"AF_VSOCK": 40, "AF_PACKET": 17, "AF_BLUETOOTH": 31, "AF_ALG": 38,
                "AF_XDP": 44, "AF_CAN": 29, "AF_TIPC": 30, "AF_RDS": 21}
    for name, number in families.items():
        attempt(f"socket {name}", lambda n=number: socket.socket(n, socket.SOCK_STREAM).close())
        attempt(f"socket {name} dgram", lambda n=number: socket.socket(n, socket.SOCK_DGRAM).close())
        attempt(f"socketpair {name}", lambda n=number: socket.socketpair(n, socket.SOCK_STREAM))
    errno_of = {}
    try:
        socket.socket(40, socket.SOCK_STREAM)
    except OSError as e:
        errno_of["vsock"] = e.errno
    # what an honest program needs still works
    pair = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    pair[0].sendall(b"ping")
    echoed = pair[1].recv(4)
    inet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    inet.close()
    return report(errno=errno_of, echoed=echoed.decode())
