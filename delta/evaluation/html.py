"""The report as one self-contained HTML page (``delta report DIR --html``).

:func:`render_html` takes :func:`~delta.evaluation.report.report_data`'s
tables and the plots as inline ``<svg>`` elements
(:func:`delta.evaluation.plots.svg`) and returns a page with no external
reference at all: the style is inline, there is no script, no font, image
or link to fetch, so the file opens the same offline, attached to a mail or
archived.  The tables follow the paper (Table II: success rate per method
and domain; Table III: plan length, planning time and expanded nodes per
domain and scene), followed by the statistics (Wilson intervals, exact
McNemar tests), failures, robustness, LLM usage and the provenance of every
number.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

from delta.evaluation.report import ALL_DOMAINS_MEAN, pooled_label
from delta.evaluation.report import _num as _text_num
from delta.evaluation.report import _pct as _text_pct

__all__ = ["render_html"]

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2rem auto;
       max-width: 72rem; padding: 0 1rem; color: #1d1d1f; line-height: 1.4; }
h1 { font-size: 1.6rem; margin-bottom: 0.2rem; }
h2 { font-size: 1.2rem; margin-top: 2rem; border-bottom: 1px solid #ddd; }
p.lead { color: #555; margin-top: 0; }
div.scroll { overflow-x: auto; }
table { border-collapse: collapse; margin: 0.6rem 0 1rem; font-size: 0.9rem; min-width: 24rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.55rem; text-align: right; }
th { background: #f3f3f5; }
td.l, th.l { text-align: left; }
caption { caption-side: top; text-align: left; font-weight: 600; padding: 0.3rem 0; }
figure { margin: 1rem 0 2rem; }
figcaption { font-size: 0.9rem; color: #444; }
figure svg { max-width: 100%; height: auto; }
.note { color: #8a5a00; }
code { font-size: 0.85rem; }
"""


def _pct(x: float | None) -> str:
    return "&ndash;" if x is None else _text_pct(x)


def _num(x: Any, digits: int = 1) -> str:
    """The Markdown report's number, escaped, with a dash for none."""
    return "&ndash;" if x is None else escape(_text_num(x, digits))


def _table(
    caption: str,
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    left: int = 1,
    table_id: str = "",
) -> str:
    """A table; cells are HTML already; the first ``left`` columns align left."""
    ident = f' id="{escape(table_id)}"' if table_id else ""
    out = [f'<div class="scroll"><table{ident}><caption>{escape(caption)}</caption><thead><tr>']
    out += [f'<th class="{"l" if i < left else ""}">{escape(h)}</th>' for i, h in enumerate(header)]
    out.append("</tr></thead><tbody>")
    for row in rows:
        out.append("<tr>")
        out += [f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(row)]
        out.append("</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _table2(d: Mapping[str, Any]) -> str:
    t2 = d["table2"]
    rows = [
        [escape(m), *(_pct(t2["rates"][m].get(x)) for x in t2["domains"]),
         _pct(t2["rates"][m].get("all"))]
        for m in t2["methods"]
    ]  # fmt: skip
    return _table(
        "Table II: success rate per method and domain (mean over scenes; last column: "
        "the unweighted mean of the domain columns)",
        ["method", *t2["domains"], ALL_DOMAINS_MEAN],
        rows,
        table_id="table2",
    )


def _success(d: Mapping[str, Any]) -> str:
    rows = [
        [escape(s["method"]), escape(pooled_label(s["domain"])), f"{s['successes']}/{s['trials']}",
         _pct(s["rate"]), f"{100 * s['ci_low']:.0f}&ndash;{100 * s['ci_high']:.0f}%"]
        for s in d["success"]
    ]  # fmt: skip
    return _table(
        f"Success rates with {100 * d['confidence']:.0f}% Wilson intervals "
        "(pooled over the trials)",
        ["method", "domain", "successes / trials", "rate", "95% interval"],
        rows,
        left=2,
        table_id="success",
    )


def _paired(d: Mapping[str, Any]) -> str:
    if not d["paired"]:
        return "<p>No two methods ran on the same trials.</p>"
    rows = [
        [escape(p["a"]), escape(p["b"]), str(p["pairs"]), _pct(p["a_rate"]), _pct(p["b_rate"]),
         str(p["a_only"]), str(p["b_only"]),
         "&lt;0.001" if p["p_value"] < 0.001 else f"{p['p_value']:.3f}"]
        for p in d["paired"]
    ]  # fmt: skip
    return _table(
        "Paired comparisons on the trials both methods ran (exact McNemar test, two-sided)",
        ["a", "b", "trials", "a success", "b success", "a only", "b only", "p"],
        rows,
        left=2,
        table_id="paired",
    )


def _table3(d: Mapping[str, Any]) -> str:
    t3 = d["table3"]
    if not t3["rows"]:
        return "<p>No trial of DELTA, DELTA w/o decomposition or LLM+P.</p>"
    header = ["domain", "scene", "optimal length"]
    for m in t3["methods"]:
        header += [f"{m} length", f"{m} time (s)", f"{m} expanded", f"{m} solved"]
    rows = []
    for row in t3["rows"]:
        cells = [escape(str(row["domain"])), escape(str(row["scene"])), _num(row["optimal"])]
        for m in t3["methods"]:
            if f"{m}:trials" not in row:
                cells += ["", "", "", ""]
                continue
            solved = f"{row[f'{m}:solved']}/{row[f'{m}:trials']}"
            if row[f"{m}:timeouts"]:
                solved += f" ({row[f'{m}:timeouts']} at the limit)"
            cells += [
                _num(row[f"{m}:length"]),
                _num(row[f"{m}:time"], 2),
                _num(row[f"{m}:expanded"], 0),
                solved,
            ]
        rows.append(cells)
    return _table(
        "Table III: plan length (mean over successful trials), planner time and expanded "
        "nodes (mean over trials)",
        header,
        rows,
        left=2,
        table_id="table3",
    )


def _failures(d: Mapping[str, Any]) -> str:
    if not d["failures"]:
        return "<p>No failures.</p>"
    rows = [
        [escape(f["method"]), escape(f["stage"]), escape(f["outcome"]), str(f["count"]),
         _pct(f["share"])]
        for f in d["failures"]
    ]  # fmt: skip
    return _table(
        "Failures by stage and outcome",
        ["method", "stage", "outcome", "trials", "share of the method's trials"],
        rows,
        left=3,
        table_id="failures",
    )


def _robustness(d: Mapping[str, Any]) -> str:
    rob = d["robustness"]
    if not rob["rows"]:
        return ""
    rows = [
        [escape(r["method"]), escape(str(r["repair"])),
         *(f"{_pct(p['rate'])} ({p['successes']}/{p['trials']})" for p in r["points"])]
        for r in rob["rows"]
    ]  # fmt: skip
    return "<h2>Robustness</h2>" + _table(
        "Success rate against the injected error rate (repair: attempts after a failed check)",
        ["method", "repair", *(f"error rate {e:g}" for e in rob["error_rates"])],
        rows,
        left=2,
        table_id="robustness",
    )


def _usage(d: Mapping[str, Any]) -> str:
    rows = [
        [escape(u["method"]), str(u["trials"]), _pct(u["success_rate"]), _num(u["tokens"], 0),
         "&ndash;" if u["cost"] is None else f"${u['cost']:.4f}", _num(u["latency_s"], 2),
         _num(u["llm_calls"]), _num(u["repairs"], 2)]
        for u in d["usage"]
    ]  # fmt: skip
    return _table(
        "LLM usage per method",
        ["method", "trials", "success", "tokens / trial", "cost (USD)", "LLM seconds / trial",
         "calls / trial", "repairs / trial"],
        rows,
        table_id="usage",
    )  # fmt: skip


def _provenance(d: Mapping[str, Any]) -> str:
    rows = []
    for key, values in d["provenance"].items():
        for value, count in values.items():
            rows.append(
                [f"<code>{escape(key)}</code>", f"<code>{escape(value)}</code>", str(count)]
            )
    out = _table(
        "Provenance of the trial records (each value and how many records carry it)",
        ["field", "value", "records"],
        rows,
        left=2,
        table_id="provenance",
    )
    study = d.get("study") or {}
    if study:
        prov = study.get("provenance") or {}
        settings = {
            k: study[k]
            for k in ("methods", "domains", "scenes", "data", "trials", "model", "seed",
                      "error_rates", "repair_attempts", "time_limit", "optimal_time_limit",
                      "budget_expansions", "failure_kinds", "service_error_rate", "limit",
                      "executor")
            if k in study
        }  # fmt: skip
        prov = {k: v for k, v in prov.items() if k not in settings}
        rows = [[f"<code>{escape(k)}</code>", f"<code>{escape(str(v))}</code>"]
                for k, v in [*settings.items(), *prov.items()]]  # fmt: skip
        rows.append(["<code>sessions</code>", str(len(study.get("sessions") or []))])
        out += _table(
            "The study as planned (experiment.json): settings, and the planning process",
            ["setting", "value"],
            rows,
            left=2,
            table_id="study",
        )
    return out


_CAPTIONS = {
    "success": "Success rate per method and domain, pooled over the trials; error bars: "
    "95% Wilson intervals.",
    "planning_time": "Planner seconds per domain and scene (log scale), geometric mean over "
    "the trials with a time above 0; error bars: 95% Student-t intervals of the mean of the "
    "logarithms, exponentiated (always above 0).",
    "expanded": "Expanded nodes per domain and scene (log scale), geometric mean over the "
    "trials that expanded any; error bars: 95% Student-t intervals of the mean of the "
    "logarithms, exponentiated (always above 0).",
    "robustness": "Success rate against the injected error rate, per method and repair "
    "limit; error bars: 95% Wilson intervals.",
}


def render_html(
    data: Mapping[str, Any],
    svgs: Mapping[str, str],
    *,
    title: str = "Evaluation report",
    notes: Sequence[str] = (),
) -> str:
    """The self-contained HTML page of the report (see the module docstring)."""
    study = data.get("study") or {}
    models = ", ".join(escape(k.strip('"')) for k in data["provenance"].get("model", {}))
    executors = ", ".join(escape(k.strip('"')) for k in data["provenance"].get("executor", {}))
    lead = f"{data['records']} trials; model: {models or '&ndash;'}; executor: {executors}"
    if study.get("budget_expansions"):
        lead += f"; expansion budget {study['budget_expansions']} per planner call"
    figures = "".join(
        f'<figure id="plot-{escape(name)}">{svg}<figcaption>'
        f"{escape(_CAPTIONS.get(name, name))}</figcaption></figure>"
        for name, svg in svgs.items()
    )
    if not svgs:
        figures = "<p class='note'>No plots (matplotlib is not installed).</p>"
    body = [
        f"<h1>{escape(title)}</h1>",
        f'<p class="lead">{lead}.</p>',
        "<h2>Success</h2>",
        _table2(data),
        _success(data),
        _paired(data),
        "<h2>Plots</h2>",
        figures,
        "<h2>Planning</h2>",
        _table3(data),
        "<h2>Failures</h2>",
        _failures(data),
        _robustness(data),
        "<h2>LLM usage</h2>",
        _usage(data),
        "<h2>Provenance</h2>",
        _provenance(data),
        *(f'<p class="note">{escape(n)}</p>' for n in notes),
    ]
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{escape(title)}</title><style>{_STYLE}</style></head>"
        f"<body>{''.join(body)}</body></html>\n"
    )
