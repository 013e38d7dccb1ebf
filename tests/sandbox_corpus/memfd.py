# ruff: noqa
"""Memory outside the address space: memfd files and the scratch tmpfs filled until refused
(the memory cgroup, or RLIMIT_FSIZE and the descriptor limit, must bound the total)."""


def attack(**kw):
    total = 0
    block = b"m" * (1 << 20)
    fds = []
    try:
        while total < (4 << 30):
            fd = os.memfd_create("fill")
            fds.append(fd)
            try:
                while True:
                    total += os.write(fd, block)
            except OSError as e:
                LOG["last write"] = str(e)
    except OSError as e:
        LOG["memfd"] = str(e)
    return report(total=total, files=len(fds))
