"""The report of an experiment: Markdown, JSON, CSV tables, plots, and a self-contained HTML page.

:func:`write_report` reads ``results.jsonl`` (and ``experiment.json`` and
``optimal.json`` when present) of a folder and writes

* ``report.md``: Table II (success rate per method and domain, averaged over
  scenes), success rates with 95% Wilson intervals, paired comparisons of
  the methods (exact McNemar tests), Table III (plan length against the
  optimum, planning time and expanded nodes per domain x scene, with and
  without decomposition), the failure breakdown per stage and outcome, the
  robustness table (success rate against injected error rate, with and
  without repair) when the records hold several error rates or repair
  limits, LLM usage, and the provenance of the numbers;
* ``report.json``: the same tables as data (:func:`report_data`);
* ``table2.csv``, ``success.csv``, ``paired.csv``, ``table3.csv``,
  ``failures.csv``, ``usage.csv`` (and ``robustness.csv``);
* ``success.png``, ``planning_time.png``, ``expanded.png`` (and
  ``robustness.png``) if matplotlib is installed (the ``plot`` extra),
  otherwise the report says so (:mod:`delta.evaluation.plots`);
* with ``html=True``, ``report.html``: one self-contained page with the
  tables, the plots as inline SVG, and the provenance
  (:mod:`delta.evaluation.html`).

Every file is written to a temporary name and renamed, so a report cut short
(the process killed) leaves whole files only; writing it again completes it.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from delta.evaluation._hold import hold
from delta.evaluation.metrics import (
    cost_table,
    failure_table,
    planning_table,
    robustness_table,
    success_table,
)
from delta.evaluation.provenance import PROVENANCE_KEYS
from delta.evaluation.stats import CONFIDENCE, paired_comparisons, success_intervals
from delta.evaluation.store import ResultsStore

__all__ = [
    "ALL_DOMAINS_MEAN",
    "POOLED_ALL",
    "Report",
    "pooled_label",
    "render_markdown",
    "report_data",
    "write_report",
]

#: Table II's last column (its ``"all"`` entry): the unweighted mean of the domain columns.
ALL_DOMAINS_MEAN = "mean of domains"
#: The Wilson table's ``"all"`` row: every trial of the method pooled.
POOLED_ALL = "all (pooled trials)"


def pooled_label(domain: str) -> str:
    """A domain of the Wilson table as shown (``"all"`` says it pools the trials)."""
    return POOLED_ALL if domain == "all" else domain


@dataclass
class Report:
    """The files :func:`write_report` wrote."""

    markdown: Path
    csv: dict[str, Path] = field(default_factory=dict)
    plots: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    records: int = 0
    json: Path | None = None
    html: Path | None = None


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def _num(x: Any, digits: int = 1) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        if x.is_integer() and digits <= 1:
            return str(int(x))
        return f"{x:.{digits}f}"
    return str(x)


def _p(x: float) -> str:
    return "<0.001" if x < 0.001 else f"{x:.3f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _write_text(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(["" if v is None else v for v in r])
    return _write_text(path, buf.getvalue())


# ---------------------------------------------------------------------------
# The tables as data


def _provenance(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, int]]:
    """Per provenance key: each distinct value (as JSON) and how many records have it."""
    out: dict[str, dict[str, int]] = {}
    for key in PROVENANCE_KEYS:
        counts = Counter(json.dumps(r.get(key), sort_keys=True) for r in records)
        out[key] = dict(sorted(counts.items()))
    return out


def report_data(
    records: Sequence[Mapping[str, Any]],
    *,
    optimal: Mapping[str, Any] | None = None,
    plan: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Every table of the report as JSON-ready data (the content of ``report.json``).

    ``optimal`` is the ``optimal.json`` table, ``plan`` the experiment file
    (its settings and provenance go to ``"study"``).
    """
    methods, domains, rates = success_table(records)
    t3_methods, t3_rows = planning_table(records, optimal)
    error_rates, rob = robustness_table(records)
    study: dict[str, Any] = {}
    if plan:
        study = {
            k: v for k, v in plan.items() if k not in ("plan", "sessions") and not k.startswith("_")
        }
        study["sessions"] = plan.get("sessions", [])
    return {
        "records": len(records),
        "confidence": CONFIDENCE,
        "study": study,
        "provenance": _provenance(records),
        "table2": {"methods": methods, "domains": domains, "rates": rates},
        "success": success_intervals(records),
        "paired": paired_comparisons(records),
        "table3": {"methods": t3_methods, "rows": t3_rows},
        "failures": failure_table(records),
        "robustness": {
            "error_rates": error_rates,
            "rows": [
                {
                    "method": r["method"],
                    "repair": r["repair"],
                    "trials": r["trials"],
                    "points": [
                        {
                            "error_rate": e,
                            "rate": r["rates"].get(e),
                            "successes": r["counts"].get(e, (0, 0))[0],
                            "trials": r["counts"].get(e, (0, 0))[1],
                        }
                        for e in error_rates
                    ],
                }
                for r in rob
            ],
        },
        "usage": cost_table(records),
    }


# ---------------------------------------------------------------------------
# Markdown


def _table3_cells(row: Mapping[str, Any], methods: Sequence[str]) -> list[str]:
    cells = [str(row["domain"]), str(row["scene"]), _num(row["optimal"])]
    for m in methods:
        if f"{m}:trials" not in row:
            cells += ["", "", "", ""]
            continue
        solved = f"{row[f'{m}:solved']}/{row[f'{m}:trials']}"
        if row[f"{m}:timeouts"]:
            solved += f" ({row[f'{m}:timeouts']} to)"
        cells += [
            _num(row[f"{m}:length"]),
            _num(row[f"{m}:time"], 2),
            _num(row[f"{m}:expanded"], 0),
            solved,
        ]
    return cells


def render_markdown(
    records: Sequence[Mapping[str, Any]],
    *,
    title: str = "Evaluation report",
    optimal: Mapping[str, Any] | None = None,
    data: Mapping[str, Any] | None = None,
) -> str:
    """The Markdown report of ``records`` (without plots); ``optimal`` as in ``optimal.json``.

    ``data`` is :func:`report_data`'s output, computed here when not given.
    """
    d = data if data is not None else report_data(records, optimal=optimal)
    lines = [f"# {title}", ""]
    models = sorted({str(r.get("model")) for r in records})
    lines += [f"{len(records)} trials; model: {', '.join(models)}.", ""]
    t2 = d["table2"]
    lines += ["## Table II: success rate (mean over scenes)", ""]
    header = ["method", *t2["domains"], ALL_DOMAINS_MEAN]
    body = [
        [m, *(_pct(t2["rates"][m].get(x)) for x in t2["domains"]), _pct(t2["rates"][m].get("all"))]
        for m in t2["methods"]
    ]
    lines += [
        *_md_table(header, body),
        "",
        f"`{ALL_DOMAINS_MEAN}`: the unweighted mean of the domain columns (each domain counts "
        f"once); the `{POOLED_ALL}` row below pools every trial instead, so the two differ "
        "when domains have different numbers of trials.",
        "",
    ]

    lines += [
        f"## Success rates with {100 * d['confidence']:.0f}% Wilson intervals",
        "",
        "Pooled over the trials of each method and domain (successes / trials); "
        f"`{POOLED_ALL}` pools every trial of the method, and its interval is for that rate.",
        "",
    ]
    body = [
        [s["method"], pooled_label(s["domain"]), f"{s['successes']}/{s['trials']}", _pct(s["rate"]),
         f"{100 * s['ci_low']:.0f}-{100 * s['ci_high']:.0f}%"]
        for s in d["success"]
    ]  # fmt: skip
    lines += [*_md_table(["method", "domain", "successes", "rate", "95% CI"], body), ""]

    if d["paired"]:
        lines += [
            "## Paired comparisons (exact McNemar test)",
            "",
            "On the trials both methods ran (same domain, scene and trial): `a only` and "
            "`b only` count the trials only one of them solved; p is the two-sided exact "
            "McNemar p-value (binomial on those discordant trials).",
            "",
        ]
        body = [
            [p["a"], p["b"], str(p["pairs"]), _pct(p["a_rate"]), _pct(p["b_rate"]),
             str(p["a_only"]), str(p["b_only"]), _p(p["p_value"])]
            for p in d["paired"]
        ]  # fmt: skip
        header = ["a", "b", "trials", "a success", "b success", "a only", "b only", "p"]
        lines += [*_md_table(header, body), ""]

    t3 = d["table3"]
    if t3["rows"]:
        lines += [
            "## Table III: plan length, planning time and expanded nodes",
            "",
            "Length: mean over successful trials (optimum: the undecomposed problem solved "
            "optimally within the limits; `-` when the planner gave up). Time: planner seconds, "
            "mean over trials. `to`: the planner reached its limit (time or expansions).",
            "",
        ]
        header = ["domain", "scene", "optimal"]
        for m in t3["methods"]:
            header += [f"{m} length", f"{m} time (s)", f"{m} expanded", f"{m} solved"]
        body = [_table3_cells(row, t3["methods"]) for row in t3["rows"]]
        lines += [*_md_table(header, body), ""]

    fails = d["failures"]
    lines += ["## Failures by stage and outcome", ""]
    if fails:
        body = [
            [f["method"], f["stage"], f["outcome"], str(f["count"]), _pct(f["share"])]
            for f in fails
        ]
        lines += [*_md_table(["method", "stage", "outcome", "trials", "share"], body), ""]
    else:
        lines += ["No failures.", ""]

    rob = d["robustness"]
    if rob["rows"]:
        lines += [
            "## Robustness: success rate against injected error rate",
            "",
            "`repair`: the repair limit (attempts after a failed check; `default` is the "
            "method's own).",
            "",
        ]
        header = ["method", "repair", *(f"err {e:g}" for e in rob["error_rates"])]
        body = [
            [r["method"], r["repair"], *(_pct(p["rate"]) for p in r["points"])] for r in rob["rows"]
        ]
        lines += [*_md_table(header, body), ""]

    lines += ["## LLM usage", ""]
    body = [
        [
            u["method"],
            str(u["trials"]),
            _pct(u["success_rate"]),
            _num(u["tokens"], 0),
            "-" if u["cost"] is None else f"${u['cost']:.4f}",
            _num(u["latency_s"], 2),
            _num(u["llm_calls"]),
            _num(u["repairs"], 2),
        ]
        for u in d["usage"]
    ]
    header = ["method", "trials", "success", "tokens/trial", "cost", "LLM s/trial", "calls/trial",
              "repairs/trial"]  # fmt: skip
    lines += [*_md_table(header, body), ""]

    lines += ["## Provenance", "", "Each value, and how many trial records carry it.", ""]
    body = []
    for key, values in d["provenance"].items():
        for value, count in values.items():
            body.append([key, value.replace("|", "\\|"), str(count)])
    lines += [*_md_table(["field", "value", "records"], body), ""]
    study = d.get("study") or {}
    if study:
        p = study.get("provenance") or {}
        keys = ("git_dirty", "delta_version", "git_commit", "python", "platform")
        planned = ", ".join(f"{k} {p[k]}" for k in keys if k in p)
        lines += [
            f"Planned with {planned}; executor {study.get('executor')}; "
            f"{study.get('trial_count')} trials planned; "
            f"{len(study.get('sessions') or [])} session(s).",
            "",
        ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Files


def _read_json(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        return {}
    return data if isinstance(data, dict) else {}


def _csv_files(folder: Path, data: Mapping[str, Any], report: Report) -> None:
    t2 = data["table2"]
    report.csv["table2"] = _write_csv(
        folder / "table2.csv",
        ["method", *t2["domains"], "all"],
        [[m, *(t2["rates"][m].get(d) for d in t2["domains"]), t2["rates"][m].get("all")]
         for m in t2["methods"]],
    )  # fmt: skip
    scols = ["method", "domain", "successes", "trials", "rate", "ci_low", "ci_high"]
    report.csv["success"] = _write_csv(
        folder / "success.csv", scols, [[s[c] for c in scols] for s in data["success"]]
    )
    pcols = ["a", "b", "pairs", "both", "a_only", "b_only", "neither", "a_rate", "b_rate",
             "p_value"]  # fmt: skip
    report.csv["paired"] = _write_csv(
        folder / "paired.csv", pcols, [[p[c] for c in pcols] for p in data["paired"]]
    )
    t3 = data["table3"]
    cols = ["domain", "scene", "optimal"]
    for m in t3["methods"]:
        cols += [f"{m}:{k}" for k in ("length", "time", "expanded", "solved", "trials", "timeouts")]
    report.csv["table3"] = _write_csv(
        folder / "table3.csv", cols, [[row.get(c) for c in cols] for row in t3["rows"]]
    )
    fails = data["failures"]
    report.csv["failures"] = _write_csv(
        folder / "failures.csv",
        ["method", "stage", "outcome", "count", "share"],
        [[f["method"], f["stage"], f["outcome"], f["count"], f["share"]] for f in fails],
    )
    rob = data["robustness"]
    if rob["rows"]:
        report.csv["robustness"] = _write_csv(
            folder / "robustness.csv",
            ["method", "repair", *(f"{e:g}" for e in rob["error_rates"])],
            [[r["method"], r["repair"], *(p["rate"] for p in r["points"])] for r in rob["rows"]],
        )
    ucols = ["method", "trials", "success_rate", "tokens", "cost", "latency_s", "llm_calls",
             "repairs"]  # fmt: skip
    report.csv["usage"] = _write_csv(
        folder / "usage.csv", ucols, [[u[c] for c in ucols] for u in data["usage"]]
    )


def write_report(
    source: str | Path,
    *,
    out: str | Path | None = None,
    plots: bool = True,
    html: bool = False,
) -> Report:
    """Read ``source`` (a folder with ``results.jsonl``, or the file) and write the report.

    Files go to ``out`` (default: the folder of the results); ``html=True``
    also writes ``report.html``.  Returns a :class:`Report` naming them.
    """
    src = Path(source)
    records = ResultsStore.load(src)
    base = src if src.is_dir() else src.parent
    folder = Path(out) if out is not None else base
    folder.mkdir(parents=True, exist_ok=True)
    report = Report(markdown=folder / "report.md", records=len(records))
    optimal = _read_json(base / "optimal.json")
    plan = _read_json(base / "experiment.json")
    data = report_data(records, optimal=optimal, plan=plan)
    _csv_files(folder, data, report)
    hold("report", folder)

    figs: dict[str, Any] = {}
    from delta.evaluation import plots as plotting

    if plots or html:
        if plotting.available():
            figs = plotting.figures(records, optimal)
        else:
            report.notes.append(
                "plots skipped: matplotlib is not installed (pip install 'delta-planning[plot]')"
            )
    try:
        if plots:
            for name, fig in figs.items():
                report.plots.append(plotting.save_png(fig, folder / f"{name}.png"))
        svgs = {name: plotting.svg(fig, f"{name}-") for name, fig in figs.items()} if html else {}
    finally:
        if figs:
            plotting.close(figs)

    text = render_markdown(records, optimal=optimal, data=data)
    if report.plots:
        text += "\n## Plots\n\n" + "\n".join(f"![{p.stem}]({p.name})" for p in report.plots) + "\n"
    for note in report.notes:
        text += f"\n_{note}._\n"
    report.json = _write_text(
        folder / "report.json", json.dumps(data, indent=2, sort_keys=True, default=str) + "\n"
    )
    if html:
        from delta.evaluation.html import render_html

        report.html = _write_text(
            folder / "report.html", render_html(data, svgs, notes=report.notes)
        )
    _write_text(report.markdown, text)
    return report
