"""Every example script runs offline, with no API key, and prints its key line."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

EXAMPLES = [
    ("run_delta.py", r"offline: valid plan with \d+ steps"),
    ("custom_stage.py", r"custom pruning: plan valid: True, \d+ steps"),
    ("custom_planner.py", r"gbfs-ff: \d+ steps, valid: True"),
]


def _run_offline(args: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` from the repository root with no API key in the environment."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    return subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env=env,
        check=False,
    )


@pytest.mark.parametrize(("script", "pattern"), EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_example_runs(script: str, pattern: str) -> None:
    proc = _run_offline([str(ROOT / "examples" / script)], 60)
    assert proc.returncode == 0, proc.stderr

    assert re.search(pattern, proc.stdout), proc.stdout


def test_every_example_is_tested() -> None:
    assert {p.name for p in (ROOT / "examples").glob("*.py")} == {e[0] for e in EXAMPLES}


def test_readme_python_example_runs_offline() -> None:
    """The README's "Using it from Python" block, up to the part that needs an LLM,
    runs as written in a fresh interpreter (``from delta import Pipeline`` included)."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Using it from Python\n+```python\n(.*?)```", text, re.S)
    assert block is not None
    code = block.group(1).split("# With an LLM")[0]
    assert "from delta import Pipeline" in code and "Pipeline.offline()" in code
    proc = _run_offline(["-c", code], 120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.rstrip().endswith("True"), proc.stdout  # result.valid


def test_import_delta_leaves_the_pipeline_unloaded() -> None:
    """``delta.Pipeline`` is loaded on first use, so ``import delta`` stays light."""
    code = (
        "import sys, delta; assert 'delta.pipeline' not in sys.modules; "
        "import delta.pipeline as p; assert delta.Pipeline is p.Pipeline; "
        "assert delta.PipelineResult is p.PipelineResult; "
        "\n"
        "try:\n    delta.NoSuchName\nexcept AttributeError as e:\n    print(e)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "has no attribute 'NoSuchName'" in proc.stdout
