"""Statistics of an evaluation: Wilson intervals, exact McNemar tests, intervals of means.

The numbers come from :mod:`scipy.stats`, not from formulas of our own:

* :func:`wilson_interval`: the Wilson score interval of a success rate
  (``binomtest(k, n).proportion_ci(method="wilson")``), which stays inside
  [0, 1] and is sensible for small ``n`` and for rates of 0 or 1;
* :func:`mcnemar_exact`: the exact (binomial) McNemar test of two methods run
  on the same trials: under "no difference" each discordant trial (one method
  succeeds, the other fails) goes either way with probability 1/2, so the
  two-sided p-value is that of ``binomtest(b, b + c, 0.5)``;
* :func:`mean_interval`: a mean with its Student-t confidence interval (for
  planning times and expanded nodes).

:func:`success_intervals` and :func:`paired_comparisons` turn trial records
into the rows of the report (and of ``report.json``).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "CONFIDENCE",
    "mcnemar_exact",
    "mean_interval",
    "paired_comparisons",
    "success_intervals",
    "wilson_interval",
]

#: The confidence level of every interval in the report.
CONFIDENCE = 0.95

Record = Mapping[str, Any]


def wilson_interval(
    successes: int, trials: int, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """The Wilson score interval of ``successes`` out of ``trials`` (``(0, 1)`` for no trials)."""
    if trials < 0 or not 0 <= successes <= max(trials, 0):
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest

    ci = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """The two-sided p-value of the exact McNemar test on the discordant counts.

    ``only_a``: trials where the first method succeeded and the second did
    not; ``only_b`` the other way round.  No discordant trial gives 1.0.
    """
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_a} and {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(only_a, n, 0.5, alternative="two-sided").pvalue)


def mean_interval(
    values: Iterable[float | int | None], confidence: float = CONFIDENCE
) -> tuple[float | None, float | None, float | None, int]:
    """``(mean, low, high, n)`` of the values that are not ``None``.

    The interval is the Student-t interval of the mean; with fewer than two
    values, or no spread, ``low`` and ``high`` equal the mean (and all three
    are ``None`` without values).
    """
    xs = [float(v) for v in values if v is not None]
    n = len(xs)
    if n == 0:
        return None, None, None, 0
    mean = math.fsum(xs) / n
    if n < 2:
        return mean, mean, mean, n
    from scipy import stats

    sem = float(stats.sem(xs))
    if sem == 0.0 or not math.isfinite(sem):
        return mean, mean, mean, n
    low, high = stats.t.interval(confidence, n - 1, loc=mean, scale=sem)
    return mean, float(low), float(high), n


def _ok(r: Record) -> bool:
    return r.get("outcome") == "success"


def success_intervals(records: Iterable[Record]) -> list[dict[str, Any]]:
    """Per method and domain (and ``"all"`` domains): successes, trials, rate and Wilson interval.

    Rates here are pooled over the trials (successes / trials); the paper's
    Table II averages the per-scene rates, which is the same number when
    every scene has as many trials.
    """
    from delta.evaluation.metrics import method_order

    cells: dict[tuple[str, str], list[bool]] = defaultdict(list)
    for r in records:
        m, d = str(r["method"]), str(r["domain"])
        cells[(m, d)].append(_ok(r))
        cells[(m, "all")].append(_ok(r))
    order = {m: i for i, m in enumerate(method_order(m for m, _ in cells))}
    rows: list[dict[str, Any]] = []
    for (m, d), oks in sorted(
        cells.items(), key=lambda kv: (order[kv[0][0]], kv[0][1] == "all", kv[0][1])
    ):
        k, n = sum(oks), len(oks)
        low, high = wilson_interval(k, n)
        rows.append(
            {
                "method": m,
                "domain": d,
                "successes": k,
                "trials": n,
                "rate": k / n,
                "ci_low": low,
                "ci_high": high,
                "confidence": CONFIDENCE,
                "interval": "wilson",
            }
        )
    return rows


def _point(method: str) -> tuple[str, str]:
    """``(base label, sweep point)`` of a method label (``delta@err0.3-rep2``)."""
    base, _, point = method.partition("@")
    return base, point


def paired_comparisons(records: Iterable[Record]) -> list[dict[str, Any]]:
    """Every two methods (at the same sweep point) on the trials both ran: exact McNemar.

    A trial is identified by (domain, scene, trial); each row has ``a`` and
    ``b`` (method labels, in the paper's order), ``pairs`` (trials both
    ran), ``both``, ``a_only``, ``b_only``, ``neither``, the two success
    rates on those trials and ``p_value``.
    """
    from delta.evaluation.metrics import method_order

    by_method: dict[str, dict[tuple[str, str, int], bool]] = defaultdict(dict)
    for r in records:
        key = (str(r["domain"]), str(r["scene"]), int(r["trial"]))
        by_method[str(r["method"])][key] = _ok(r)
    methods: Sequence[str] = method_order(by_method)
    rows: list[dict[str, Any]] = []
    for i, a in enumerate(methods):
        for b in methods[i + 1 :]:
            if _point(a)[1] != _point(b)[1]:
                continue
            shared = sorted(set(by_method[a]) & set(by_method[b]))
            if not shared:
                continue
            both = sum(1 for k in shared if by_method[a][k] and by_method[b][k])
            a_only = sum(1 for k in shared if by_method[a][k] and not by_method[b][k])
            b_only = sum(1 for k in shared if by_method[b][k] and not by_method[a][k])
            n = len(shared)
            rows.append(
                {
                    "a": a,
                    "b": b,
                    "pairs": n,
                    "both": both,
                    "a_only": a_only,
                    "b_only": b_only,
                    "neither": n - both - a_only - b_only,
                    "a_rate": (both + a_only) / n,
                    "b_rate": (both + b_only) / n,
                    "p_value": mcnemar_exact(a_only, b_only),
                    "test": "exact McNemar (two-sided binomial on the discordant pairs)",
                }
            )
    return rows
