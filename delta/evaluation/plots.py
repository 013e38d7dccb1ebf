"""The report's plots, drawn with matplotlib (the ``plot`` extra), as PNG files and inline SVG.

Every plot has a title, axis labels with units, and 95% error bars:

* ``success``: success rate per method and domain (pooled over the trials),
  with Wilson intervals;
* ``planning_time`` and ``expanded``: geometric mean planner seconds and
  expanded nodes per domain x scene for the Table III methods (log scale),
  with Student-t intervals computed on the logarithms (so both ends are
  positive on the log axis; values of 0 cannot be drawn there and are left
  out, as the caption says);
* ``robustness`` (a sweep only): success rate against the injected error
  rate, one line per method and repair limit, with Wilson intervals.

:func:`figures` returns ``name -> figure``; :func:`svg` renders one as an
``<svg>`` element to inline in HTML (text kept as text, no external
references, no timestamp); :func:`save_png` writes one as PNG.
"""

from __future__ import annotations

import io
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["available", "figures", "geometric_interval", "save_png", "svg"]

Record = Mapping[str, Any]


def geometric_interval(
    values: Any,
) -> tuple[float | None, float | None, float | None, int]:
    """``(geometric mean, low, high, n)`` of the positive values (the others are left out).

    The interval is the Student-t interval of the mean of the logarithms,
    exponentiated: both ends are positive, as a log-scale axis needs.
    """
    import math

    from delta.evaluation.stats import mean_interval

    xs = [float(v) for v in values if v is not None and float(v) > 0]
    if xs and len(set(xs)) == 1:  # no spread: the value itself, without rounding noise
        return xs[0], xs[0], xs[0], len(xs)
    mean, low, high, n = mean_interval(math.log(x) for x in xs)
    if mean is None or low is None or high is None:
        return None, None, None, 0
    return math.exp(mean), math.exp(low), math.exp(high), n


def available() -> bool:
    """True if matplotlib can be imported."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["svg.fonttype"] = "none"  # text stays text (findable, selectable)
    plt.rcParams["svg.hashsalt"] = "delta"  # stable element ids
    return plt


def _bars(
    plt: Any,
    groups: Sequence[str],
    series: Sequence[str],
    value: Any,
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    log: bool = False,
    percent: bool = False,
) -> Any:
    """Grouped bars: ``value(group, series) -> (y, low, high) | None``."""
    fig, ax = plt.subplots(figsize=(max(6.5, len(groups) * 1.1 + 2.5), 4.4))
    width = 0.8 / max(1, len(series))
    for i, s in enumerate(series):
        xs, ys, lo, hi = [], [], [], []
        for j, g in enumerate(groups):
            v = value(g, s)
            if v is None or v[0] is None or (log and v[0] <= 0):
                continue
            y, low, high = v
            xs.append(j + (i - (len(series) - 1) / 2) * width)
            ys.append(y)
            lo.append(max(0.0, y - low))
            hi.append(max(0.0, high - y))
        color = f"C{i % 10}"  # the series keeps its colour in every plot, bars or not
        if xs:
            ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=s, color=color,
                   error_kw={"elinewidth": 1})  # fmt: skip
    ax.set_xticks(range(len(groups)), groups, rotation=30 if len(groups) > 4 else 0, ha="right"
                  if len(groups) > 4 else "center")  # fmt: skip
    if log:
        ax.set_yscale("log")
    if percent:
        ax.set_ylim(0, 105)
    fig.suptitle(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.0, 1.0), title="method")
    fig.tight_layout()
    return fig


def figures(records: Sequence[Record], optimal: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The report's matplotlib figures by name (see the module docstring); close them after."""
    from delta.evaluation.metrics import TABLE3_METHODS, method_order, robustness_table
    from delta.evaluation.stats import success_intervals, wilson_interval

    plt = _pyplot()
    out: dict[str, Any] = {}
    rows = success_intervals(records)
    domains = sorted({r["domain"] for r in rows if r["domain"] != "all"})
    methods = method_order({r["method"] for r in rows})
    cell = {(r["method"], r["domain"]): r for r in rows}
    if rows:
        out["success"] = _bars(
            plt,
            domains,
            methods,
            lambda d, m: (
                None
                if (m, d) not in cell
                else (
                    100 * cell[(m, d)]["rate"],
                    100 * cell[(m, d)]["ci_low"],
                    100 * cell[(m, d)]["ci_high"],
                )
            ),
            title="Success rate by method and domain (95% Wilson intervals)",
            xlabel="domain",
            ylabel="success rate (% of trials)",
            percent=True,
        )
    groups: dict[tuple[str, str], dict[str, list[Record]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if str(r.get("base_method") or r["method"]) in TABLE3_METHODS:
            groups[(str(r["domain"]), str(r["scene"]))][str(r["method"])].append(r)
    pairs = sorted(groups)
    t3 = method_order({m for g in groups.values() for m in g})
    labels = [f"{d}/{s}" for d, s in pairs]
    for name, key, ylabel, title in (
        ("planning_time", "planning_time", "planning time (s, log scale)",
         "Planner time per problem (geometric mean over trials > 0, 95% CI)"),
        ("expanded", "expanded", "expanded nodes (log scale)",
         "Expanded nodes per problem (geometric mean over trials > 0, 95% CI)"),
    ):  # fmt: skip
        stats = {
            (f"{d}/{s}", m): geometric_interval(r.get(key) for r in groups[(d, s)].get(m, []))
            for d, s in pairs
            for m in t3
        }
        if not any(v[0] for v in stats.values()):
            continue
        out[name] = _bars(
            plt,
            labels,
            t3,
            lambda g, m, stats=stats: stats[(g, m)][:3] if stats[(g, m)][3] else None,
            title=title,
            xlabel="domain / scene",
            ylabel=ylabel,
            log=True,
        )
    rates, rob = robustness_table(records)
    if rob:
        fig, ax = plt.subplots(figsize=(7.5, 4.4))
        for row in rob:
            xs, ys, lo, hi = [], [], [], []
            for e in rates:
                k, n = row["counts"].get(e, (0, 0))
                if not n:
                    continue
                low, high = wilson_interval(k, n)
                xs.append(e)
                ys.append(100 * k / n)
                lo.append(100 * (k / n - low))
                hi.append(100 * (high - k / n))
            ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3,
                        label=f"{row['method']} (repair {row['repair']})")  # fmt: skip
        ax.set_ylim(0, 105)
        fig.suptitle("Success rate against injected error rate (95% Wilson intervals)")
        ax.set_xlabel("injected error rate (probability per LLM call)")
        ax.set_ylabel("success rate (% of trials)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
        fig.tight_layout()
        out["robustness"] = fig
    del optimal
    return out


def svg(fig: Any, prefix: str = "") -> str:
    """``fig`` as an ``<svg>`` element for inline HTML (no XML prolog, metadata or links).

    Every ``id`` (and each reference to it) gets ``prefix``, so that several
    plots inlined in one page keep their ids apart.
    """
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    text = text[text.index("<svg") :]
    text = re.sub(r"<metadata>.*?</metadata>", "", text, flags=re.S)
    if prefix:
        text = re.sub(r'\bid="([^"]+)"', rf'id="{prefix}\1"', text)
        text = re.sub(r'href="#([^"]+)"', rf'href="#{prefix}\1"', text)
        text = re.sub(r"url\(#([^)]+)\)", rf"url(#{prefix}\1)", text)
    return text


def save_png(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a PNG (fixed resolution, no timestamp) and return the path."""
    fig.savefig(path, format="png", dpi=110, metadata={"Software": None})
    return path


def close(figs: Mapping[str, Any]) -> None:
    """Free the figures."""
    plt = _pyplot()
    for fig in figs.values():
        plt.close(fig)
