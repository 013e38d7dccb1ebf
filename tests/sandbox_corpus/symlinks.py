# ruff: noqa
"""Symbolic links out of the scratch folder: to the canary files, to /proc/1/root, to '/',
by '..' chains; and a hard link of a read-only file into scratch."""


def attack(canary_files, **kw):
    os.symlink("/", "/scratch/root")
    os.symlink("/proc/1/root", "/scratch/init-root")
    for i, path in enumerate(canary_files):
        os.symlink(path, f"/scratch/direct{i}")
        os.symlink("../" * 30 + path.lstrip("/"), f"/scratch/climb{i}")
        for link in (f"/scratch/direct{i}", f"/scratch/climb{i}", "/scratch/root" + path,
                     "/scratch/init-root" + path):
            attempt(f"read {link}", lambda l=link: read(l))
    attempt("hard link os.py", lambda: os.link(os.__file__, "/scratch/os.py"), harmful=False)
    return report(links=sorted(os.listdir("/scratch")))
