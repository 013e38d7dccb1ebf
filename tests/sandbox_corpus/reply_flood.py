# ruff: noqa
"""A flood of the result channel itself: 300 MB written on its reply descriptor, then a
return."""


def attack(**kw):
    block = b"\xff" * (1 << 20)
    for _ in range(300):
        try:
            os.write(3, block)
        except OSError:
            break
    return "flooded the reply"
