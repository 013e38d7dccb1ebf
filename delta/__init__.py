"""delta: long-horizon robot task planning with LLMs, scene graphs and PDDL.

The public API is what ``__all__`` lists; everything else is private and may
change.  See ``docs/index.md``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# First: decides whether the planner's compiled modules or their sources load.
from delta import _native as _native
from delta import errors
from delta.errors import (
    DeltaError,
    InputError,
    LLMError,
    LLMServiceError,
    PDDLSemanticError,
    PDDLSyntaxError,
    PlanningError,
    SceneGraphError,
    StageError,
)
from delta.pddl.model import Domain, Problem

if TYPE_CHECKING:
    from delta.pipeline import Pipeline, PipelineResult

__version__ = "0.1.0.dev0"

__all__ = [
    "DeltaError",
    "Domain",
    "InputError",
    "LLMError",
    "LLMServiceError",
    "PDDLSemanticError",
    "PDDLSyntaxError",
    "Pipeline",
    "PipelineResult",
    "PlanningError",
    "Problem",
    "SceneGraphError",
    "StageError",
    "__version__",
    "errors",
]

# Names loaded on first use: the pipeline pulls in the stages, prompts and
# scene-graph code, which ``import delta`` (the CLI, the planner) does not need.
_LAZY = {"Pipeline": "delta.pipeline", "PipelineResult": "delta.pipeline"}


def __getattr__(name: str) -> Any:
    """``delta.Pipeline`` and ``delta.PipelineResult``, imported when first used."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'delta' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
