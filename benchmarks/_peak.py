"""Child process of ``benchmarks/memory.py``: one native run, its peak memory as JSON.

Usage: ``python benchmarks/_peak.py DOMAIN PROBLEM TIME_LIMIT [--anytime]``.  Prints one
JSON object: status, cost, expanded, expanded_until_last_jump, the phase
times, whether the compiled search ran, the resident memory after the
imports (``baseline_kb``) and the process's peak (``peak_kb``, ``ru_maxrss``).
"""

from __future__ import annotations

import json
import resource
import sys


def main(argv: list[str]) -> int:
    """Run the task given on the command line and print the figures."""
    from delta.planning.limits import rss_mb
    from delta.planning.planner import NativePlanner

    baseline_kb = rss_mb() * 1024
    domain, problem, limit = argv[0], argv[1], float(argv[2])
    res = NativePlanner(anytime="--anytime" in argv).solve(domain, problem, time_limit=limit)
    out = {
        "status": res.status.value,
        "cost": res.cost,
        "expanded": res.expanded,
        "expanded_until_last_jump": res.expanded_until_last_jump,
        "time": res.times.to_dict(),
        "compiled": res.compiled,
        "baseline_kb": baseline_kb,
        "peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
