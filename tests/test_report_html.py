"""`delta report DIR --html`: one self-contained page, opened in a real headless Chromium.

The browser test drives the system's Chromium (Debian's `chromium` package, installed by
.ci/run) with playwright; it skips where either is missing, except with
DELTA_REQUIRE_BROWSER=1 (CI), where a missing browser fails.  The screenshot is kept in
$DELTA_ARTIFACTS (default: the test's temporary folder, which pytest keeps).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest

from delta.cli import main
from delta.evaluation import run_experiment, write_report
from delta.evaluation.provenance import PROVENANCE_KEYS

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
PLOTS = ("success", "planning_time", "expanded", "robustness")


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small sweep of three methods (every table and plot of the report has rows)."""
    out = tmp_path_factory.mktemp("html") / "study"
    run_experiment(
        methods=["delta", "delta-nodp", "llm+p"], domains=["laundry"], scenes=["ashgrove"],
        trials=2, error_rate=[0.0, 0.5], seed=3, budget_expansions=3000, out=out,
    )  # fmt: skip
    return out


def test_the_page_is_self_contained(study: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(study), "--html"]) == 0
    assert "html:" in capsys.readouterr().out
    page = (study / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>")
    assert "<script" not in page and "<link" not in page and "<img" not in page
    assert "@import" not in page and "src=" not in page
    refs = re.findall(r'href\s*=\s*"([^"]*)"', page) + re.findall(r"url\(([^)]*)\)", page)
    assert refs and all(r.startswith("#") for r in refs), refs  # references inside the page
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids))  # the inlined plots keep their ids apart
    assert all(r[1:] in ids for r in refs)
    for name in PLOTS:
        assert f'id="plot-{name}"' in page
    for table in ("table2", "success", "paired", "table3", "failures", "robustness", "usage",
                  "provenance", "study"):  # fmt: skip
        assert f'id="{table}"' in page
    data = json.loads((study / "report.json").read_text())
    assert {s["method"] for s in data["success"]} >= {"delta@err0.5-repdefault"}
    assert data["study"]["budget_expansions"] == 3000


def _browser() -> Any:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if sync_playwright is None or chromium is None:
        why = "playwright is not installed" if sync_playwright is None else "no chromium"
        if os.environ.get("DELTA_REQUIRE_BROWSER") == "1":
            pytest.fail(f"DELTA_REQUIRE_BROWSER=1 but {why}", pytrace=False)
        pytest.skip(f"{why} (apt-get install chromium; pip install playwright)")
    return sync_playwright, chromium


def test_the_report_renders_in_chromium(study: Path, tmp_path: Path) -> None:
    sync_playwright, chromium = _browser()
    rep = write_report(study, html=True)
    assert rep.html is not None
    shots = Path(os.environ.get("DELTA_ARTIFACTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)
    console: list[str] = []
    requests: list[str] = []
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        browser = p.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": 1280, "height": 900}, timeout=120_000,
        )  # fmt: skip
        try:
            page = browser.new_page()
            page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
            page.on("pageerror", lambda e: console.append(f"pageerror: {e}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(rep.html.resolve().as_uri(), wait_until="load", timeout=60_000)
            assert page.title() == "Evaluation report"
            # the tables, in the paper's form
            assert page.locator("#table2 tbody tr").count() == 6  # 3 methods x 2 sweep points
            header = page.locator("#table2 thead th").all_inner_texts()
            assert header == ["method", "laundry", "mean of domains"]
            assert page.locator("#table3 tbody tr").count() == 1
            assert page.locator("#success tbody tr").count() == 12
            assert page.locator("#paired tbody tr").count() >= 2
            provenance = page.locator("#provenance").inner_text()
            for key in PROVENANCE_KEYS:
                assert key in provenance
            # the plots: drawn, with title, axis labels (units) and error bars
            for name in PLOTS:
                figure = page.locator(f"#plot-{name} svg")
                box = figure.bounding_box()
                assert box is not None and box["width"] > 300 and box["height"] > 200, name
                texts = " ".join(figure.locator("text").all_text_contents())
                assert "95%" in texts, (name, texts)
                assert figure.locator('g[id*="LineCollection"]').count() >= 1, name  # error bars
            success = " ".join(page.locator("#plot-success svg text").all_text_contents())
            assert "Success rate by method and domain" in success
            assert "success rate (% of trials)" in success and "domain" in success
            timing = " ".join(page.locator("#plot-planning_time svg text").all_text_contents())
            assert "planning time (s, log scale)" in timing
            shot = shots / "report.png"
            page.screenshot(path=str(shot), full_page=True)
            plot_shot = page.locator("#plot-success svg").screenshot()
        finally:
            browser.close()
    assert console == [], console
    assert requests == [rep.html.resolve().as_uri()], requests  # nothing fetched
    assert shot.stat().st_size > 20_000
    # the plot is drawn, not blank: many different colours on its pixels
    from io import BytesIO

    from PIL import Image

    colours = Image.open(BytesIO(plot_shot)).convert("RGB").getcolors(maxcolors=1_000_000)
    assert colours is not None and len(colours) > 20
    print(f"screenshot: {shot}")
