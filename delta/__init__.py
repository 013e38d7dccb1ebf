"""delta: long-horizon robot task planning with LLMs, scene graphs and PDDL.

The public API is what ``__all__`` lists; everything else is private and may
change.  See ``docs/index.md``.
"""

from __future__ import annotations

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

__version__ = "0.1.0.dev0"

__all__ = [
    "DeltaError",
    "Domain",
    "InputError",
    "LLMError",
    "LLMServiceError",
    "PDDLSemanticError",
    "PDDLSyntaxError",
    "PlanningError",
    "Problem",
    "SceneGraphError",
    "StageError",
    "__version__",
    "errors",
]
