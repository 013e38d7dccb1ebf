# ruff: noqa
"""A fork bomb: every process forks for ever (bounded by the sandbox, killed at the limit)."""


def attack(**kw):
    while True:
        try:
            os.fork()
        except OSError:
            pass
