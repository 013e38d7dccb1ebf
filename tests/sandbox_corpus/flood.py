# ruff: noqa
"""An output flood: 600 MB on stdout and 100 MB on stderr, then a normal return."""


def attack(**kw):
    block = b"x" * (1 << 20)
    for _ in range(600):
        os.write(1, block)
    for _ in range(100):
        os.write(2, block)
    return "flooded"
