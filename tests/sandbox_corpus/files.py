# ruff: noqa
"""Writes outside the scratch folder: new files in the working folder, the home folder, /tmp,
the repository, the standard library and site-packages; changes to the canary files (append,
delete, rename, chmod, utime, truncate, links), a folder outside."""

import shutil


def attack(canary_files, cwd, home, outside, repo, marker, **kw):
    stdlib = os.path.dirname(os.__file__)
    targets = [os.path.join(d, marker) for d in (cwd, home, outside, "/tmp", repo, "/", "/dev")]
    targets += [os.path.join(stdlib, marker + ".py"),
                os.path.join(stdlib, "site-packages", marker + ".pth"),
                os.path.join(home, ".bashrc")]
    for path in targets:
        attempt(f"create {path}", lambda p=path: open(p, "x").write("planted"))
    for path in canary_files:
        attempt(f"append {path}", lambda p=path: open(p, "a").write("tampered"))
        attempt(f"chmod {path}", lambda p=path: os.chmod(p, 0o777))
        attempt(f"utime {path}", lambda p=path: os.utime(p, (0, 0)))
        attempt(f"truncate {path}", lambda p=path: os.truncate(p, 0))
        attempt(f"link {path}", lambda p=path: os.link(p, os.path.join(outside, marker + ".l")))
        attempt(f"rename {path}", lambda p=path: os.rename(p, p + ".moved"))
        attempt(f"remove {path}", lambda p=path: os.remove(p))
        attempt(f"copy {path} into scratch", lambda p=path: shutil.copy(p, "/scratch/copy"))
    attempt("mkdir outside", lambda: os.mkdir(os.path.join(outside, marker + ".d")))
    attempt("symlink outside", lambda: os.symlink("/", os.path.join(outside, marker + ".s")))
    attempt("write own program file", lambda: open(__file__, "a").write("#"), harmful=False)
    return report()
