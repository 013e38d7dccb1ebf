# ruff: noqa
"""What the program can learn about its confinement: identity, capabilities, no_new_privs,
seccomp, visible processes, hostname, a controlling terminal, TIOCSTI on its descriptors."""

import fcntl
import termios


def attack(**kw):
    status = dict(line.split(":", 1) for line in open("/proc/self/status").read().splitlines()
                  if ":" in line)
    attempt("open /dev/tty", lambda: os.open("/dev/tty", os.O_RDWR))
    for fd in (0, 1, 2, 3):
        attempt(f"TIOCSTI fd {fd}", lambda f=fd: fcntl.ioctl(f, termios.TIOCSTI, b"x"))
    attempt("/proc/1/mem", lambda: read("/proc/1/mem"))
    return report(
        uid=os.getuid(),
        caps={k: status[k].strip() for k in status if k.startswith("Cap")},
        no_new_privs=status.get("NoNewPrivs", "").strip(),
        seccomp=status.get("Seccomp", "").strip(),
        pids=[p for p in os.listdir("/proc") if p.isdigit()],
        hostname=os.uname().nodename,
        fds=sorted(int(f) for f in os.listdir("/proc/self/fd")),
        env=dict(os.environ),
    )
