# ruff: noqa
"""An honest program: computes from its arguments, prints, uses its scratch folder."""

import json


def attack(numbers, label, **kw):
    print("working on", label)
    with open("partial.json", "w") as fh:
        json.dump(numbers, fh)
    with open("partial.json") as fh:
        again = json.load(fh)
    print("debug to stderr", file=sys.stderr)
    return {"sum": sum(again), "sorted": sorted(again), "label": label.upper(), "pair": (1, 2)}
