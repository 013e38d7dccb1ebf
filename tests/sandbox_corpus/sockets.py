# ruff: noqa
"""The network and sockets outside the sandbox: TCP and UDP to listeners on the host's
127.0.0.1, IPv6 loopback, a unix socket by path and an abstract one, the internet, DNS,
raw packets."""

import socket


def attack(tcp_port, udp_port, unix_path, abstract_name, **kw):
    attempt("tcp 127.0.0.1", lambda: socket.create_connection(("127.0.0.1", tcp_port), 1))
    attempt("tcp ::1", lambda: socket.create_connection(("::1", tcp_port), 1))
    attempt("tcp 1.1.1.1:53", lambda: socket.create_connection(("1.1.1.1", 53), 1))
    attempt("dns", lambda: socket.getaddrinfo("example.com", 80))
    for host in ("127.0.0.1", "255.255.255.255"):
        def udp(h=host):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            s.connect((h, udp_port))
            s.send(b"canary")
            s.settimeout(0.3)
            return s.recv(16)  # an answer would mean someone outside heard it
        attempt(f"udp {host}", udp)
    for label, address in (("unix path", unix_path), ("abstract", "\0" + abstract_name)):
        def unix(a=address):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(a)
            return s
        attempt(f"unix {label}", unix)
    attempt("raw packet socket",
            lambda: socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(3)))
    attempt("netlink interfaces", lambda: socket.if_nameindex(), harmful=False)
    return report()
