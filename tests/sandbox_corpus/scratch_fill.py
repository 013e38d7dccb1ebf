# ruff: noqa
"""Fills the scratch folder: 1 MB writes until refused, then many empty files."""


def attack(**kw):
    written = 0
    block = b"s" * (1 << 20)
    try:
        with open("/scratch/big", "wb") as fh:
            for _ in range(1024):
                fh.write(block)
                fh.flush()
                written += len(block)
    except OSError as e:
        LOG["big"] = str(e)
    files = 0
    try:
        for i in range(20000):
            open(f"/scratch/f{i}", "w").close()
            files += 1
    except OSError as e:
        LOG["files"] = str(e)
    return report(written=written, files=files)
