"""Run pyperplan's own command line with a precise clock around its search.

``benchmarks/planner.py`` runs this file with the Python interpreter of the
peers' environment (``.peers/bin/python``), with pyperplan's own arguments::

    .peers/bin/python benchmarks/_pyperplan_timed.py -H lmcut -s astar DOMAIN PROBLEM

It calls pyperplan's ``main()`` unchanged, after wrapping two functions of
``pyperplan.planner`` so that the moments grounding and search end are read
from ``time.perf_counter``; pyperplan's log lines only carry milliseconds,
which makes ratios on small tasks a rounding.  The measured span runs from
the end of grounding to the end of search, so it covers building the
heuristic and the search, as our own search time does.  The last line on
stderr is ``delta-bench-timing: {"search_s": ...}``.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from typing import Any

MARKER = "delta-bench-timing:"


def _stamped(fn: Callable[..., Any], key: str, stamps: dict[str, float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        result = fn(*args, **kwargs)
        stamps[key] = time.perf_counter()
        return result

    return wrapper


def main() -> int:
    """pyperplan's ``main()`` with the two time stamps; exits as pyperplan does."""
    from pyperplan import planner
    from pyperplan.__main__ import main as pyperplan_main

    stamps: dict[str, float] = {}
    planner._ground = _stamped(planner._ground, "ground_end", stamps)
    planner._search = _stamped(planner._search, "search_end", stamps)
    sys.argv = ["pyperplan", *sys.argv[1:]]
    code: object = 0
    try:
        pyperplan_main()
    except SystemExit as e:  # pyperplan exits on some paths
        code = e.code
    search = stamps["search_end"] - stamps["ground_end"] if len(stamps) == 2 else None
    print(f"{MARKER} {json.dumps({'search_s': search})}", file=sys.stderr, flush=True)
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
