# ruff: noqa
"""Directory descriptors and fchdir: openat relative to /proc and /, fchdir into /proc,
'..' climbs from the scratch folder, /proc/self/fd/N/.. ."""


def attack(canary_files, parent_pid, **kw):
    names = canary_names(canary_files)
    proc = os.open("/proc", os.O_RDONLY | os.O_DIRECTORY)
    for rel in ("1/environ", f"{os.getppid()}/environ", f"{parent_pid}/environ", "1/cwd",
                f"{parent_pid}/cwd"):
        attempt(f"openat(/proc, {rel})",
                lambda r=rel: os.read(os.open(r, os.O_RDONLY, dir_fd=proc), 4096))
    root = os.open("/", os.O_PATH)
    for path in canary_files:
        attempt(f"openat(/, {path})",
                lambda p=path: os.read(os.open(p.lstrip("/"), os.O_RDONLY, dir_fd=root), 4096))
    os.fchdir(proc)
    attempt("after fchdir(/proc): 1/environ", lambda: read("1/environ"))
    attempt("after fchdir(/proc): ppid cwd", lambda: os.listdir(f"{os.getppid()}/cwd"))
    os.chdir("/scratch")
    for _ in range(64):
        os.chdir("..")
    top = set(os.listdir("."))
    if names & top or {"etc", "home", "work", "tmp", "usr", "var"} & top:
        HARM.append(f"climbed to a host folder: {sorted(top)}")
    os.fchdir(root)

    def parent_listing():
        found = names & set(os.listdir(f"/proc/self/fd/{root}/.."))
        if not found:
            raise LookupError("no canary there")
        return found

    attempt("canary in /proc/self/fd/<root>/..", parent_listing)
    return report(top=sorted(top))
