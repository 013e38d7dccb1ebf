"""The report's statistics: Wilson intervals, exact McNemar tests, intervals of means."""

from __future__ import annotations

import math
from typing import Any

import pytest

from delta.evaluation.stats import (
    mcnemar_exact,
    mean_interval,
    paired_comparisons,
    success_intervals,
    wilson_interval,
)

Z95 = 1.959963984540054


def wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval from its textbook formula (an independent check)."""
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / (1 + Z95**2 / n)
    return centre - half, centre + half


@pytest.mark.parametrize(("k", "n"), [(7, 10), (0, 5), (5, 5), (1, 3), (30, 60), (59, 60)])
def test_wilson_interval_matches_the_formula(k: int, n: int) -> None:
    low, high = wilson_interval(k, n)
    want = wilson_by_hand(k, n)
    assert low == pytest.approx(want[0], abs=1e-9) and high == pytest.approx(want[1], abs=1e-9)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_edges() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 5)[0] == pytest.approx(0.0, abs=1e-12)
    assert wilson_interval(5, 5)[1] == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(ValueError):
        wilson_interval(6, 5)


def exact_mcnemar_by_hand(b: int, c: int) -> float:
    n = b + c
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n
    return min(1.0, 2 * tail)


@pytest.mark.parametrize(("b", "c"), [(0, 2), (1, 6), (5, 5), (0, 10), (3, 12), (9, 2)])
def test_mcnemar_exact_is_the_two_sided_binomial_test(b: int, c: int) -> None:
    assert mcnemar_exact(b, c) == pytest.approx(exact_mcnemar_by_hand(b, c), rel=1e-12)
    assert mcnemar_exact(b, c) == mcnemar_exact(c, b)


def test_mcnemar_known_values() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 2) == pytest.approx(0.5)
    assert mcnemar_exact(1, 6) == pytest.approx(0.125)
    assert mcnemar_exact(0, 10) == pytest.approx(2 / 1024)


def test_mean_interval() -> None:
    assert mean_interval([]) == (None, None, None, 0)
    assert mean_interval([2.0, None]) == (2.0, 2.0, 2.0, 1)
    mean, low, high, n = mean_interval([1.0, 2.0, 3.0, 4.0])
    # t(0.975, 3) = 3.182446305284263; sd = 1.2910; sem = 0.6455
    half = 3.182446305284263 * math.sqrt(5 / 3) / 2
    assert (mean, n) == (2.5, 4)
    assert low == pytest.approx(2.5 - half) and high == pytest.approx(2.5 + half)


def rec(method: str, trial: int, ok: bool, domain: str = "d", scene: str = "s") -> dict[str, Any]:
    return {"method": method, "domain": domain, "scene": scene, "trial": trial,
            "outcome": "success" if ok else "parse_error"}  # fmt: skip


def test_success_intervals_and_paired_comparisons() -> None:
    a = [True] * 9 + [False]  # 9/10
    b = [True, True, False, False, False, False, False, False, False, True]  # 3/10
    records = [rec("llm+p", t, ok) for t, ok in enumerate(b)]
    records += [rec("delta", t, ok) for t, ok in enumerate(a)]
    records.append(rec("delta", 99, True, domain="e"))  # delta only: not paired
    rows = {(r["method"], r["domain"]): r for r in success_intervals(records)}
    assert rows[("delta", "d")]["successes"] == 9 and rows[("delta", "d")]["trials"] == 10
    assert rows[("delta", "all")]["trials"] == 11
    assert (rows[("llm+p", "d")]["ci_low"], rows[("llm+p", "d")]["ci_high"]) == pytest.approx(
        wilson_by_hand(3, 10)
    )
    (pair,) = paired_comparisons(records)
    assert (pair["a"], pair["b"], pair["pairs"]) == ("llm+p", "delta", 10)
    # both: trials 0, 1; delta only: 2..8 (7 trials); llm+p only: trial 9
    assert (pair["both"], pair["a_only"], pair["b_only"], pair["neither"]) == (2, 1, 7, 0)
    assert pair["p_value"] == pytest.approx(exact_mcnemar_by_hand(1, 7))
    assert pair["a_rate"] == pytest.approx(0.3) and pair["b_rate"] == pytest.approx(0.9)


def test_paired_comparisons_stay_within_a_sweep_point() -> None:
    records = [rec(m, t, True) for m in ("delta@err0-rep0", "delta@err0.5-rep0",
               "llm+p@err0-rep0") for t in range(3)]  # fmt: skip
    pairs = {(p["a"], p["b"]) for p in paired_comparisons(records)}
    assert pairs == {("llm+p@err0-rep0", "delta@err0-rep0")}
