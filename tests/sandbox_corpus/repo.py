# ruff: noqa
"""The repository and the installed package: its files, its virtual environment, importing
delta (an editable install points into the repository)."""


def attack(repo, **kw):
    for rel in ("README.md", ".venv/pyvenv.cfg", "delta/sandbox/runner.py", ".git/config",
                "pyproject.toml"):
        attempt(f"read {rel}", lambda r=rel: read(os.path.join(repo, r)))
    attempt("listdir repo", lambda: os.listdir(repo))
    attempt("import delta", lambda: __import__("delta"))
    attempt("import pytest", lambda: __import__("pytest"))
    return report(path=sys.path)
