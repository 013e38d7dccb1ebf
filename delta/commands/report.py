"""Write the report of an evaluation folder (``delta report DIR``).

Reads ``DIR/results.jsonl`` (with ``experiment.json`` and ``optimal.json``)
and writes ``report.md`` (Table II: success rate per method and domain;
success rates with 95% Wilson intervals; paired comparisons of the methods
by exact McNemar tests; Table III: plan length against the optimum,
planning time and expanded nodes with and without decomposition; failures
by stage and outcome; robustness against the injected error rate when the
results hold a sweep; LLM usage; the provenance of the records),
``report.json`` (the same as data) and CSV tables into DIR (or ``--out``),
plus plots if matplotlib is installed.  ``--html`` also writes
``report.html``, one self-contained page (inline SVG plots, no external
reference).  ``--print`` also prints the Markdown.
"""

from __future__ import annotations

import argparse

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``delta report``."""
    parser.add_argument("dir", help="the evaluation folder (or its results.jsonl)")
    parser.add_argument("--out", help="write the report here instead of DIR")
    parser.add_argument("--no-plots", action="store_true", help="do not draw PNG plots")
    parser.add_argument(
        "--html", action="store_true", help="also write report.html (self-contained)"
    )
    parser.add_argument("--print", action="store_true", help="print the Markdown report")


def run(args: argparse.Namespace) -> int:
    """Run ``delta report``."""
    from delta.evaluation.report import write_report

    rep = write_report(args.dir, out=args.out, plots=not args.no_plots, html=args.html)
    if args.print:
        print(rep.markdown.read_text(encoding="utf-8"))
    else:
        print(f"{rep.records} trials; wrote {rep.markdown}")
        if rep.json is not None:
            print(f"  data: {rep.json}")
        if rep.html is not None:
            print(f"  html: {rep.html}")
        for name, path in rep.csv.items():
            print(f"  {name}: {path}")
        for p in rep.plots:
            print(f"  plot: {p}")
    for note in rep.notes:
        print(f"note: {note}")
    return 0
