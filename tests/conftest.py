"""Shared test fixtures: paths to the shared reference data (skipped where absent), and
the sandbox's launchers (skipped where they do not work)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")

ROOT = Path(__file__).resolve().parents[1]
SHARED = (ROOT / ".." / "shared").resolve()
REFERENCE = SHARED / "reference" / "delta"
IPC = SHARED / "benchmarks" / "ipc"


def require_shared(path: Path) -> Path:
    """Skip the calling test cleanly when a shared file or folder is absent."""
    if not path.exists():
        pytest.skip(f"shared data not available: {path}")
    return path


@pytest.fixture
def reference_dir() -> Path:
    """``../shared/reference/delta`` (skips where absent)."""
    return require_shared(REFERENCE)


@pytest.fixture
def ipc_dir() -> Path:
    """``../shared/benchmarks/ipc`` (skips where absent)."""
    return require_shared(IPC)


@pytest.fixture(params=["bwrap", "unshare"])
def isolation(request: pytest.FixtureRequest) -> str:
    """Each isolating launcher of the sandbox in turn (skipped, with the reason, where it
    does not work here)."""
    from delta.sandbox import isolation_support

    name: str = request.param
    why = isolation_support()[name]
    if why is not None:
        pytest.skip(f"{name} is not available here: {why}")
    return name


@pytest.fixture
def no_launchers(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """No bwrap or unshare on PATH, and the sandbox's probe cache emptied (then restored)."""
    from delta.sandbox import runner

    saved = dict(runner._PROBES)
    runner._PROBES.clear()
    monkeypatch.setenv("PATH", "/nonexistent")
    yield
    runner._PROBES.clear()
    runner._PROBES.update(saved)
