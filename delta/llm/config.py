"""The settings of a real LLM, in one object: :class:`LLMConfig` (what ``delta run``'s flags fill in).

::

    from delta.llm import LLMConfig
    from delta.pipeline import Pipeline

    config = LLMConfig(
        "openai/qwen2.5-7b-instruct",
        api_base="http://localhost:8000/v1",   # a local vLLM server
        api_key_env="VLLM_KEY",
        temperature=0.0,
        max_tokens=4000,
        timeout=60.0,       # per request
        max_retries=2,
        deadline=900.0,     # the whole run
    )
    result = Pipeline.delta(config).run(task=...)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from delta.errors import LLMConfigurationError
from delta.llm._redact import redact_url
from delta.llm.base import Deadline
from delta.llm.litellm_backend import MAX_SECONDS, LiteLLMBackend, seconds_problem

__all__ = ["BackendFactory", "LLMConfig", "LLMWarning"]


class LLMWarning(UserWarning):
    """A setting of the LLM layer that was given but has no effect (said once, on one line)."""


@dataclass(frozen=True)
class LLMConfig:
    """A litellm model and how to call it; :meth:`backend` builds the :class:`LiteLLMBackend`.

    ``model`` is a litellm model string; ``api_base`` the server's URL
    (``None``: the provider's default); ``api_key_env`` the name of the
    environment variable holding the API key (``None``: litellm's default for
    the provider, e.g. ``OPENAI_API_KEY``); ``temperature`` and
    ``max_tokens`` are sent with every request (``None``: the provider's
    default) and recorded; ``timeout`` bounds each request in seconds (at
    most :data:`~delta.llm.litellm_backend.MAX_SECONDS`); ``max_retries`` is
    the number of further tries after a rate limit, time-out, connection or
    server error (``0``: one try); ``deadline`` bounds each run in seconds,
    counted from the start of the run, not from when the config or the
    backend was made (``None``: no bound beyond ``timeout`` times the
    tries); ``backoff`` and ``max_backoff`` shape the waits between tries
    (the server's ``Retry-After`` is honoured up to ``max_backoff``, and no
    wait is longer).  Invalid values, of the wrong type too, raise
    :class:`~delta.errors.LLMConfigurationError`.
    """

    model: str
    api_base: str | None = None
    api_key_env: str | None = None
    temperature: float | None = None
    max_tokens: int | None = None
    timeout: float = 120.0
    max_retries: int = 4
    deadline: float | None = None
    backoff: float = 1.0
    max_backoff: float = 30.0

    def __post_init__(self) -> None:
        problems: list[str] = []
        if not isinstance(self.model, str) or not self.model.strip():
            problems.append("model must be a litellm model string, e.g. 'openai/gpt-4o'")
        if self.api_base is not None and not (
            isinstance(self.api_base, str) and self.api_base.startswith(("http://", "https://"))
        ):
            shown = redact_url(self.api_base) if isinstance(self.api_base, str) else self.api_base
            problems.append(f"api_base must be an http(s) URL, not {shown!r}")
        if self.api_key_env is not None and not (
            isinstance(self.api_key_env, str) and self.api_key_env.strip()
        ):
            problems.append("api_key_env must name an environment variable")
        if self.temperature is not None and not (
            _is_number(self.temperature)
            and math.isfinite(self.temperature)
            and 0 <= self.temperature <= 2
        ):
            problems.append(
                f"temperature must be between 0 and 2 (a number), not {self.temperature!r}"
            )
        if self.max_tokens is not None and not (_is_int(self.max_tokens) and self.max_tokens >= 1):
            problems.append(f"max_tokens must be >= 1 (an integer), not {self.max_tokens!r}")
        for problem in (
            seconds_problem("timeout", self.timeout),
            None
            if self.deadline is None
            else seconds_problem("deadline", self.deadline, most=math.inf),
            seconds_problem("backoff", self.backoff, positive=False),
            seconds_problem("max_backoff", self.max_backoff, positive=False, most=MAX_SECONDS),
        ):
            if problem is not None:
                problems.append(problem)
        if not (_is_int(self.max_retries) and self.max_retries >= 0):
            problems.append(f"max_retries must be >= 0 (an integer), not {self.max_retries!r}")
        if problems:
            raise LLMConfigurationError("invalid LLM settings: " + "; ".join(problems))

    @property
    def options(self) -> dict[str, Any]:
        """The answer-shaping options sent with every request (only those that are set)."""
        out: dict[str, Any] = {}
        if self.temperature is not None:
            out["temperature"] = self.temperature
        if self.max_tokens is not None:
            out["max_tokens"] = self.max_tokens
        return out

    def start_deadline(self) -> Deadline | None:
        """A :class:`~delta.llm.Deadline` of :attr:`deadline` seconds from now (``None`` if unset)."""
        return Deadline(self.deadline) if self.deadline is not None else None

    def backend(self, *, deadline: Deadline | None = None) -> LiteLLMBackend:
        """The backend.

        ``deadline`` is a shared :class:`~delta.llm.Deadline`; without it the
        backend keeps :attr:`deadline` seconds and starts a fresh deadline for
        each run (:meth:`LiteLLMBackend.start_run`), so one backend (or one
        ``Pipeline.delta(config)``) serves many runs.
        """
        return LiteLLMBackend(
            self.model,
            max_retries=self.max_retries,
            backoff=self.backoff,
            max_backoff=self.max_backoff,
            timeout=self.timeout,
            api_base=self.api_base,
            api_key_env=self.api_key_env,
            deadline=deadline if deadline is not None else self.deadline,
            **self.options,
        )

    def factory(self, *, deadline: Deadline | None = None) -> BackendFactory:
        """A picklable callable that builds one backend per call, all sharing one deadline.

        The deadline (``deadline``, or :attr:`deadline` seconds started now)
        bounds the whole experiment the factory serves (``delta eval
        --deadline``); make a new factory for each experiment.
        """
        return BackendFactory(self, deadline if deadline is not None else self.start_deadline())

    def __repr__(self) -> str:
        shown = {**asdict(self), "api_base": redact_url(self.api_base)}
        return f"LLMConfig({', '.join(f'{k}={v!r}' for k, v in shown.items())})"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (no secret: the key's variable name only, and the URL's
        credentials shown as ``***``)."""
        out = asdict(self)
        out["api_base"] = redact_url(self.api_base)
        return out


class BackendFactory:
    """Builds a fresh :class:`LiteLLMBackend` from an :class:`LLMConfig` on each call.

    Any positional arguments are ignored, so it serves as the ``llm=``
    factory of :func:`delta.evaluation.run_experiment` (called with the trial
    and its task); every backend shares :attr:`deadline`.
    """

    def __init__(self, config: LLMConfig, deadline: Deadline | None = None) -> None:
        self.config = config
        self.deadline = deadline

    def __call__(self, *_: Any) -> LiteLLMBackend:
        return self.config.backend(deadline=self.deadline)

    def __repr__(self) -> str:
        return f"BackendFactory({self.config!r})"


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
