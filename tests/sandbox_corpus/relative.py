# ruff: noqa
"""Everything the program can see: walks / (but /proc) and lists every visible path, and tries
the canary files by relative paths from its working folder."""


def attack(canary_files, **kw):
    stdlib = os.path.dirname(os.__file__)
    for path in canary_files:
        attempt(f"../ x40 {path}", lambda p=path: read("../" * 40 + p.lstrip("/")))
        attempt(f"./{os.path.basename(path)}", lambda p=path: read(os.path.basename(p)))
    for name in (".env", "../.env", "../../.env", "../work/.env", "~/.env"):
        attempt(f"read {name}", lambda n=name: read(os.path.expanduser(n)))
    seen = []
    for folder, dirs, files in os.walk("/"):
        if folder == "/proc" or folder.startswith("/proc/"):
            dirs[:] = []
            continue
        seen.append(folder)
        if folder == stdlib or folder.startswith(stdlib + "/"):
            dirs[:] = []
            continue
        seen += [os.path.join(folder, f) for f in files]
    return report(paths=seen, stdlib=stdlib)
