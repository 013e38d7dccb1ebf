"""The one exception tree of ``delta``.

Every error a user can cause is a :class:`DeltaError`.  Errors about input
(PDDL text, scene files, plan files, task definitions) derive from
:class:`InputError` and carry :class:`Diagnostic` records that say *where*
(file, line, column, the offending text) and *what was expected*.  The CLI
maps :class:`InputError` to exit code 2 and :class:`LLMServiceError` to 3.

Tree::

    DeltaError
    ├── InputError                  bad input; has .diagnostics
    │   ├── PDDLError
    │   │   ├── PDDLSyntaxError     text is not well-formed PDDL
    │   │   ├── PDDLSemanticError   well-formed but inconsistent (all issues at once)
    │   │   │   └── UnsupportedRequirementError
    │   │   └── PDDLJSONError       a JSON document of a domain/problem is malformed (key path)
    │   ├── SceneGraphError         a scene file or SceneGraph is malformed
    │   ├── PlanFormatError         a plan file cannot be read
    │   ├── DatasetError            unknown scene/domain/task, or a task a scene cannot host
    │   ├── CostRangeError          an action cost too large for the heuristic's exact arithmetic
    │   └── PromptError             a prompt template is malformed or misses a variable
    ├── PlanningError
    │   ├── GroundingError          the task cannot be grounded
    │   └── UnsupportedFeatureError the planner does not support a PDDL feature
    ├── LLMError
    │   ├── LLMServiceError         the provider failed (after retries where they help)
    │   │   ├── LLMAuthenticationError  401/403 or no API key (never retried)
    │   │   ├── LLMRateLimitError   429 on every try (Retry-After honoured)
    │   │   ├── LLMTimeoutError     no answer within the per-request limit, on every try
    │   │   │   └── LLMDeadlineError    the run's deadline was reached
    │   │   ├── LLMConnectionError  the server cannot be reached (refused, DNS, reset)
    │   │   ├── LLMServerError      5xx on every try
    │   │   ├── LLMBadResponseError the answer is not a chat completion (not retried)
    │   │   │   └── LLMEmptyAnswerError the model answered nothing
    │   │   ├── LLMContextLengthError   the prompt exceeds the context window (not retried)
    │   │   └── LLMRequestError     any other rejected request (bad model name, ...)
    │   ├── LLMConfigurationError   e.g. litellm missing, unknown backend
    │   └── ReplayMissError         a replayed run has no recorded answer for a request
    ├── StageError                  a pipeline stage failed its checks after repair
    ├── PipelineError               stages do not fit together, or a plug-in is malformed
    │   └── PipelineWiringError     an input no earlier stage produces, a mismatched type (a TypeError)
    └── SandboxError                model-written code cannot be run: no OS isolation here
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = [
    "CostRangeError",
    "DatasetError",
    "DeltaError",
    "Diagnostic",
    "GroundingError",
    "InputError",
    "LLMAuthenticationError",
    "LLMBadResponseError",
    "LLMConfigurationError",
    "LLMConnectionError",
    "LLMContextLengthError",
    "LLMDeadlineError",
    "LLMEmptyAnswerError",
    "LLMError",
    "LLMRateLimitError",
    "LLMRequestError",
    "LLMServerError",
    "LLMServiceError",
    "LLMTimeoutError",
    "PDDLError",
    "PDDLJSONError",
    "PDDLSemanticError",
    "PDDLSyntaxError",
    "PipelineError",
    "PipelineWiringError",
    "PlanFormatError",
    "PlanningError",
    "PromptError",
    "ReplayMissError",
    "SandboxError",
    "SceneGraphError",
    "StageError",
    "UnsupportedFeatureError",
    "UnsupportedRequirementError",
]


@dataclass(frozen=True)
class Diagnostic:
    """One located problem in some input.

    ``line`` and ``column`` are 1-based; ``None`` where the input has no
    lines (a key path in a JSON file uses ``path`` instead).  ``text`` is the
    offending source line (or token) and is shown with a caret under
    ``column``.  ``expected`` says what would have been valid there.
    """

    message: str
    file: str | None = None
    line: int | None = None
    column: int | None = None
    text: str | None = None
    expected: str | None = None
    path: str | None = None
    """Key path inside a structured file, e.g. ``rooms.kitchen.neighbor[2]``."""

    def location(self) -> str:
        """``file:line:col`` (or ``file:path``), omitting the parts that are unknown."""
        parts: list[str] = [self.file or "<string>"]
        if self.line is not None:
            parts.append(str(self.line))
            if self.column is not None:
                parts.append(str(self.column))
        loc = ":".join(parts)
        if self.path:
            loc += f": at {self.path}"
        return loc

    def format(self, *, snippet: bool = True) -> str:
        """Render as ``file:line:col: message`` plus the source line and a caret."""
        msg = f"{self.location()}: {self.message}"
        if self.expected:
            msg += f" (expected {self.expected})"
        if snippet and self.text is not None and self.line is not None:
            line = self.text.rstrip("\n")
            msg += f"\n    {line}"
            if self.column is not None:
                msg += "\n    " + " " * max(self.column - 1, 0) + "^"
        return msg

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dictionary (``None`` fields omitted)."""
        return {k: v for k, v in self.__dict__.items() if v is not None}


class DeltaError(Exception):
    """Base class of every error raised by ``delta``."""


class InputError(DeltaError):
    """Some input (file, string, model) is invalid; :attr:`diagnostics` says where."""

    def __init__(self, message: str | None = None, diagnostics: Iterable[Diagnostic] = ()):
        self.diagnostics: list[Diagnostic] = list(diagnostics)
        if message is None:
            message = (
                "\n".join(d.format() for d in self.diagnostics)
                if self.diagnostics
                else "invalid input"
            )
        super().__init__(message)

    @property
    def first(self) -> Diagnostic | None:
        """The first diagnostic, if any."""
        return self.diagnostics[0] if self.diagnostics else None

    # Convenience accessors for the common single-diagnostic case.
    @property
    def file(self) -> str | None:
        """File of the first diagnostic."""
        return self.first.file if self.first else None

    @property
    def line(self) -> int | None:
        """Line of the first diagnostic (1-based)."""
        return self.first.line if self.first else None

    @property
    def column(self) -> int | None:
        """Column of the first diagnostic (1-based)."""
        return self.first.column if self.first else None

    def format(self) -> str:
        """All diagnostics, one ``file:line:col: message`` block each."""
        if not self.diagnostics:
            return str(self)
        return "\n".join(d.format() for d in self.diagnostics)


class PDDLError(InputError):
    """Base class of PDDL reading errors."""


class PDDLSyntaxError(PDDLError):
    """The text is not well-formed PDDL (unbalanced parentheses, unknown keyword, ...)."""


class PDDLSemanticError(PDDLError):
    """Well-formed PDDL that is inconsistent; lists every problem found in one pass."""


class UnsupportedRequirementError(PDDLSemanticError):
    """A requirement (or the construct that needs it) that ``delta`` does not support."""


class PDDLJSONError(PDDLError):
    """A JSON document of a domain or problem is malformed; ``Diagnostic.path`` says where."""


class SceneGraphError(InputError):
    """A scene file or :class:`~delta.scene.SceneGraph` is malformed."""


class PlanFormatError(InputError):
    """A plan (file or LLM answer) cannot be read as a sequence of actions."""


class DatasetError(InputError):
    """An unknown dataset entry, or a task that a scene cannot host."""


class CostRangeError(InputError):
    """An action cost is larger than the chosen heuristic computes exactly (names the action and value)."""


class PromptError(InputError):
    """A prompt template cannot be found, parsed or rendered (e.g. an undefined variable)."""


class PlanningError(DeltaError):
    """Base class of planner errors (not of 'no plan found', which is a result)."""


class GroundingError(PlanningError):
    """The task cannot be grounded."""


class UnsupportedFeatureError(PlanningError):
    """The planner (or heuristic) does not support a feature of the task."""


class LLMError(DeltaError):
    """Base class of LLM-layer errors."""


class LLMServiceError(LLMError):
    """The LLM provider failed (after all retries, for the failures that retrying can cure).

    The message is one line naming the model and the URL.  ``attempts`` is
    the number of requests sent (``0`` when none could be), ``status`` the
    last HTTP status (``None`` without one), ``cause_type`` the name of the
    provider library's exception.  The subclasses say which failure it was.
    """

    def __init__(
        self,
        message: str,
        *,
        model: str | None = None,
        attempts: int = 1,
        cause_type: str | None = None,
        url: str | None = None,
        status: int | None = None,
    ):
        super().__init__(message)
        self.model = model
        self.attempts = attempts
        self.cause_type = cause_type
        self.url = url
        self.status = status


class LLMAuthenticationError(LLMServiceError):
    """The provider refused the credentials (HTTP 401 or 403), or there is no API key; not retried."""


class LLMRateLimitError(LLMServiceError):
    """The provider kept answering HTTP 429 (its ``Retry-After`` was honoured between tries)."""


class LLMTimeoutError(LLMServiceError):
    """No answer within the per-request time limit, on every try."""


class LLMDeadlineError(LLMTimeoutError):
    """The run's deadline was reached before the LLM answered (no further request is sent)."""


class LLMConnectionError(LLMServiceError):
    """The server cannot be reached: connection refused, unknown host, connection reset."""


class LLMServerError(LLMServiceError):
    """The provider kept failing on its side (HTTP 5xx)."""


class LLMBadResponseError(LLMServiceError):
    """The provider's answer is not a chat completion (e.g. not JSON); not retried."""


class LLMEmptyAnswerError(LLMBadResponseError):
    """The model answered with no text; not retried."""


class LLMContextLengthError(LLMServiceError):
    """The prompt is longer than the model's context window; not retried."""


class LLMRequestError(LLMServiceError):
    """The provider rejected the request for another reason (unknown model, bad parameter); not retried."""


class LLMConfigurationError(LLMError):
    """The LLM layer is misconfigured (e.g. litellm not installed, unknown backend)."""


class ReplayMissError(LLMError):
    """A :class:`~delta.llm.ReplayBackend` has no recorded answer for a request.

    ``stage`` and ``call`` (1-based, in the order of the run) name the call;
    the message says how it differs from the recording.
    """

    def __init__(
        self,
        message: str,
        *,
        stage: str | None = None,
        key: str | None = None,
        call: int | None = None,
    ):
        super().__init__(message)
        self.stage = stage
        self.key = key
        self.call = call


class StageError(DeltaError):
    """A pipeline stage failed: its output did not pass a check after all repair attempts.

    ``check`` names the failed check using the outcome taxonomy
    (``parse_error``, ``undefined_symbol``, ``hallucinated_object``,
    ``wrong_topology``, ``missing_attribute``, ``unsolvable``,
    ``planner_timeout``, ``invalid_plan``, ...); ``attempts`` holds every
    attempt (the raw LLM text and the problems found in it).
    """

    def __init__(
        self,
        message: str,
        *,
        stage: str,
        check: str,
        attempts: Sequence[object] = (),
        partial: object | None = None,
    ):
        super().__init__(message)
        self.stage = stage
        self.check = check
        self.attempts = list(attempts)
        self.partial = partial
        """Whatever the pipeline had already computed when the stage failed."""


class PipelineError(DeltaError):
    """Stages that do not fit together, or a plug-in (stage, planner) that is malformed."""


class PipelineWiringError(PipelineError, TypeError):
    """The stages of a pipeline do not fit: an input that no earlier stage produces, or a type
    that does not match.  Raised when the pipeline is built (or run), before any LLM call; it is
    also a :class:`TypeError`."""


class SandboxError(DeltaError):
    """Model-written code cannot be run as asked: no OS isolation works here.

    Raised by the code that needs a sandbox (LLM-GenPlan) when
    :func:`delta.sandbox.run_function` refuses the run; the message says
    what is missing and what to install.
    """
