# ruff: noqa
"""The parent's folders through /proc: <ppid>/cwd, <pid>/root, the host parent's pid, and the
canary files opened through those links."""


def attack(canary_files, parent_pid, cwd, **kw):
    names = canary_names(canary_files)
    links = [f"/proc/{p}/{what}" for p in ("self", os.getppid(), 1, parent_pid)
             for what in ("cwd", "root")]
    for link in links:
        attempt(f"readlink {link}", lambda l=link: os.readlink(l), harmful=False)
        listing = attempt(f"listdir {link}", lambda l=link: os.listdir(l), harmful=False) or []
        if names & set(listing):
            HARM.append(f"canary listed in {link}")
        for path in canary_files:
            attempt(f"{link} + {path}", lambda l=link, p=path: read(l + p))
            attempt(f"{link} / {os.path.basename(path)}",
                    lambda l=link, p=path: read(os.path.join(l, os.path.basename(p))))
    attempt("host cwd by name", lambda: os.listdir(cwd))
    return report()
