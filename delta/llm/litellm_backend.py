"""A backend for any provider litellm supports (OpenAI, Azure, Anthropic, Ollama, vLLM, ...).

litellm is imported on first use, with ``LITELLM_LOCAL_MODEL_COST_MAP=True``
(unless the user set it) so that pricing never needs the network.

Every failure becomes one class of :mod:`delta.errors` whose message is one
line naming the model and the URL (see :func:`classify`); rate limits,
time-outs, connection errors and server errors are retried, the others are
not.  Every wait is bounded: each request by ``timeout`` (also when the
server trickles bytes: the request runs in a helper thread that is abandoned
``timeout`` plus a grace of :data:`HARD_GRACE_S` seconds later), the whole
call by ``timeout`` times the tries plus the back-off waits, and both by the
run's :class:`~delta.llm.Deadline`.
"""

from __future__ import annotations

import email.utils
import os
import random
import re
import threading
import time
from collections.abc import Callable
from datetime import datetime, timezone
from types import ModuleType
from typing import Any

from delta import errors
from delta.errors import LLMConfigurationError, LLMServiceError
from delta.llm.base import BaseBackend, Completion, Deadline, Request

__all__ = ["HARD_GRACE_S", "LiteLLMBackend", "classify"]

#: Seconds a request may outlive its time limit before it is abandoned (the provider
#: library's own time-out normally ends it first).
HARD_GRACE_S = 2.0

#: The failures worth another try.
RETRIED: tuple[type[LLMServiceError], ...] = (
    errors.LLMRateLimitError,
    errors.LLMTimeoutError,
    errors.LLMConnectionError,
    errors.LLMServerError,
)

_AUTH_NAMES = frozenset({"AuthenticationError", "PermissionDeniedError"})
_RATE_NAMES = frozenset({"RateLimitError"})
_CONTEXT_NAMES = frozenset({"ContextWindowExceededError"})
_TIMEOUT_NAMES = frozenset(
    {"Timeout", "APITimeoutError", "TimeoutException", "ReadTimeout", "ConnectTimeout"}
)
_CONNECTION_NAMES = frozenset(
    {"APIConnectionError", "ConnectError", "ConnectionError", "RemoteProtocolError"}
)
_BAD_RESPONSE_NAMES = frozenset({"JSONDecodeError", "APIResponseValidationError"})
_SERVER_NAMES = frozenset(
    {"InternalServerError", "ServiceUnavailableError", "BadGatewayError", "APIError"}
)
_CONTEXT_TEXT = re.compile(r"context[_ ]length|context window|maximum context", re.IGNORECASE)
_CREDENTIALS_TEXT = re.compile(r"missing credentials|api_key client option", re.IGNORECASE)


def _import_litellm() -> ModuleType:
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    try:
        import litellm
    except ImportError as exc:
        raise LLMConfigurationError(
            "the LiteLLM backend needs the 'litellm' package: pip install litellm"
        ) from exc
    litellm.suppress_debug_info = True
    return litellm


class _HardTimeout(TimeoutError):
    """The request outlived its time limit and was abandoned."""


class LiteLLMBackend(BaseBackend):
    """Calls ``litellm.completion`` with bounded retries and maps its errors to :mod:`delta.errors`.

    ``model`` is a litellm model string (``"openai/gpt-4o"``,
    ``"azure/<deployment>"``, ``"anthropic/claude-3-5-sonnet-20240620"``,
    ``"ollama/llama3"``, ``"openai/<name>"`` with ``api_base`` for any
    OpenAI-compatible server).  ``defaults`` (``temperature=0``,
    ``max_tokens=2000``, ...) go with every call and are recorded; a call's
    own options win.

    ``api_base`` is the server's URL (``None``: the provider's default);
    ``api_key_env`` the name of the environment variable that holds the API
    key, read at each call and never recorded (``None``: litellm's default
    variable, e.g. ``OPENAI_API_KEY``).  ``timeout`` bounds each request in
    seconds; ``max_retries`` is the number of further tries after the first
    for rate limits (HTTP 429), time-outs, connection errors and 5xx answers,
    waiting ``backoff * 2**n`` seconds (at most ``max_backoff``) or the
    server's ``Retry-After`` when that is longer, plus up to ``jitter`` of the
    wait at random.  A ``Retry-After`` beyond ``max_backoff``, or a wait that
    would pass the ``deadline``, ends the call at once.  ``deadline``
    (seconds from now, or a shared :class:`~delta.llm.Deadline`) bounds all
    calls of this backend; a call's own deadline (from the pipeline) also
    counts.  ``sleep`` and ``rng`` are injectable for tests.

    Errors: :class:`~delta.errors.LLMAuthenticationError` (401/403, no key;
    never retried), :class:`~delta.errors.LLMRateLimitError`,
    :class:`~delta.errors.LLMTimeoutError`,
    :class:`~delta.errors.LLMDeadlineError`,
    :class:`~delta.errors.LLMConnectionError`,
    :class:`~delta.errors.LLMServerError`,
    :class:`~delta.errors.LLMBadResponseError`,
    :class:`~delta.errors.LLMEmptyAnswerError`,
    :class:`~delta.errors.LLMContextLengthError`,
    :class:`~delta.errors.LLMRequestError`; a missing litellm raises
    :class:`~delta.errors.LLMConfigurationError`.

    ``cost`` comes from ``litellm.completion_cost`` and is ``None`` when
    litellm has no price for the model.
    """

    def __init__(
        self,
        model: str,
        *,
        max_retries: int = 4,
        backoff: float = 1.0,
        max_backoff: float = 30.0,
        jitter: float = 0.25,
        timeout: float | None = 120.0,
        api_base: str | None = None,
        api_key_env: str | None = None,
        deadline: Deadline | float | None = None,
        sleep: Callable[[float], None] = time.sleep,
        rng: random.Random | None = None,
        **defaults: Any,
    ) -> None:
        if not model:
            raise LLMConfigurationError("LiteLLMBackend needs a model name")
        if max_retries < 0 or backoff < 0 or max_backoff < 0 or jitter < 0:
            raise LLMConfigurationError("max_retries, backoff, max_backoff and jitter must be >= 0")
        if timeout is not None and not timeout > 0:
            raise LLMConfigurationError(f"timeout must be > 0 seconds, not {timeout!r}")
        if api_key_env is not None and not api_key_env:
            raise LLMConfigurationError("api_key_env must name an environment variable")
        super().__init__(model, defaults)
        self.max_retries = max_retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.jitter = jitter
        self.timeout = timeout
        self.api_base = api_base or None
        self.api_key_env = api_key_env
        self.deadline: Deadline | None = (
            Deadline(deadline) if isinstance(deadline, int | float) else deadline
        )
        self._sleep = sleep
        self._rng = rng or random.Random()
        self._where: str | None = None

    def __repr__(self) -> str:
        return (
            f"LiteLLMBackend(model={self.model!r}, api_base={self.api_base!r}, "
            f"timeout={self.timeout!r}, max_retries={self.max_retries})"
        )

    @property
    def url(self) -> str | None:
        """``api_base`` (``None``: the provider's default endpoint)."""
        return self.api_base or _opt_str(self.defaults.get("base_url"))

    def where(self) -> str:
        """The endpoint, for messages: the URL, or which provider's default it is."""
        if self.url:
            return self.url
        if self._where is None:
            try:
                _, provider, _, base = _import_litellm().get_llm_provider(self.model)
                self._where = str(base) if base else f"the default {provider} endpoint"
            except Exception:  # litellm does not know the model: say so in the error instead
                self._where = "the provider's default endpoint"
        return self._where

    # -- the call ------------------------------------------------------------------

    def _complete(self, request: Request) -> Completion:
        litellm = _import_litellm()
        kwargs: dict[str, Any] = dict(request.options)
        timeout = kwargs.pop("timeout", self.timeout)  # a call's own timeout wins
        kwargs.setdefault("max_retries", 0)  # the provider SDK must not retry behind our back
        kwargs["model"] = self.model
        if self.api_base is not None:
            kwargs["api_base"] = self.api_base
        if self.api_key_env is not None:
            key = os.environ.get(self.api_key_env)
            if not key:
                raise self._fail(
                    errors.LLMAuthenticationError,
                    f"no API key: the environment variable {self.api_key_env} (api_key_env) "
                    "is not set",
                    request,
                    0,
                )
            kwargs["api_key"] = key
        messages = [m.to_dict() for m in request.messages]
        deadline = Deadline.earliest(request.deadline, self.deadline)
        tries = 0
        while True:
            limit, capped = self._limit(timeout, deadline, request, tries)
            tries += 1
            t0 = time.perf_counter()
            try:
                response = self._send(litellm, messages, kwargs, limit)
            except Exception as exc:
                kind = classify(exc)
                if kind is errors.LLMTimeoutError and capped:
                    kind = errors.LLMDeadlineError
                retried = issubclass(kind, RETRIED) and kind is not errors.LLMDeadlineError
                if retried and tries <= self.max_retries:
                    wait, why_not = self._wait(tries - 1, exc, deadline)
                    if why_not is None:
                        self._sleep(wait)
                        continue
                    raise self._error(kind, exc, request, tries, limit, deadline, why_not) from exc
                raise self._error(kind, exc, request, tries, limit, deadline) from exc
            return self._to_completion(litellm, response, time.perf_counter() - t0, tries, request)

    def _limit(
        self, timeout: float | None, deadline: Deadline | None, request: Request, tries: int
    ) -> tuple[float | None, bool]:
        """This try's time limit, and whether the deadline (not ``timeout``) set it."""
        if deadline is None:
            return timeout, False
        remaining = deadline.remaining()
        if remaining <= 0:
            raise self._fail(
                errors.LLMDeadlineError,
                f"the deadline of {deadline.seconds:g} s was reached after {tries} request(s)",
                request,
                tries,
            )
        if timeout is None or remaining < timeout:
            return remaining, True
        return timeout, False

    @staticmethod
    def _send(
        litellm: ModuleType,
        messages: list[dict[str, str]],
        kwargs: dict[str, Any],
        limit: float | None,
    ) -> Any:
        """One request, abandoned ``limit`` plus :data:`HARD_GRACE_S` seconds after it was sent."""
        if limit is None:
            return litellm.completion(messages=messages, timeout=None, **kwargs)
        box: dict[str, Any] = {}

        def request() -> None:
            try:
                box["response"] = litellm.completion(messages=messages, timeout=limit, **kwargs)
            except BaseException as exc:  # handed to the caller's thread
                box["error"] = exc

        worker = threading.Thread(target=request, name="delta-llm-request", daemon=True)
        worker.start()
        worker.join(limit + HARD_GRACE_S)
        if worker.is_alive():
            raise _HardTimeout(f"no complete answer {limit + HARD_GRACE_S:.3g} s after the request")
        if "error" in box:
            raise box["error"]
        return box["response"]

    def _wait(
        self, n: int, exc: BaseException, deadline: Deadline | None
    ) -> tuple[float, str | None]:
        """The wait before retry ``n`` (from 0), or why there is no retry."""
        base = min(self.max_backoff, self.backoff * (2**n))
        retry_after = _retry_after(exc)
        if retry_after is not None:
            if retry_after > self.max_backoff:
                return 0.0, (
                    f"the server asks to wait {retry_after:g} s (Retry-After), longer than "
                    f"the longest wait allowed ({self.max_backoff:g} s)"
                )
            base = max(base, retry_after)
        wait = float(base + base * self.jitter * self._rng.random())
        if deadline is not None and wait >= deadline.remaining():
            return wait, (
                f"the next try (after a {wait:.3g} s wait) would pass the deadline of "
                f"{deadline.seconds:g} s"
            )
        return wait, None

    def _error(
        self,
        kind: type[LLMServiceError],
        exc: BaseException,
        request: Request,
        tries: int,
        limit: float | None,
        deadline: Deadline | None,
        why_not: str | None = None,
    ) -> LLMServiceError:
        status = _status(exc)
        http = f" (HTTP {status})" if status is not None and status >= 400 else ""
        auth = f"authentication failed{http}" if status in (401, 403) else "no API key"
        what = {
            errors.LLMAuthenticationError: auth,
            errors.LLMRateLimitError: f"rate limited{http}",
            errors.LLMTimeoutError: f"no answer within {limit:.3g} s" if limit else "timed out",
            errors.LLMDeadlineError: f"the deadline of {deadline.seconds:g} s was reached"
            if deadline is not None
            else "the deadline was reached",
            errors.LLMConnectionError: "cannot connect",
            errors.LLMServerError: f"server error{http}",
            errors.LLMBadResponseError: "the answer is not a chat completion",
            errors.LLMContextLengthError: "the prompt is longer than the model's context window"
            + http,
            errors.LLMRequestError: f"request rejected{http}",
        }.get(kind, f"request failed ({type(exc).__name__}){http}")
        count = f"after {tries} request{'s' if tries != 1 else ''}"
        if kind in (errors.LLMAuthenticationError, errors.LLMContextLengthError):
            count += ", not retried"
        elif why_not is not None:
            count += f", not retried: {why_not}"
        elif not issubclass(kind, RETRIED) or kind is errors.LLMDeadlineError:
            count += ", not retried"
        hint = ""
        if kind is errors.LLMAuthenticationError:
            hint = "; " + self._key_hint()
        elif kind is errors.LLMContextLengthError:
            hint = (
                "; shorten the prompt (e.g. prune the scene) or use a model with a longer context"
            )
        elif kind is errors.LLMConnectionError and self.url is not None:
            hint = "; is the server running?"
        return kind(
            f"{self.model} at {self.where()}: {what} {count}{_at(request)}{hint} - {_detail(exc)}",
            model=self.model,
            attempts=tries,
            cause_type=type(exc).__name__,
            url=self.url,
            status=status,
        )

    def _fail(
        self, kind: type[LLMServiceError], what: str, request: Request, tries: int
    ) -> LLMServiceError:
        """An error of class ``kind``: ``<model> at <url>: <what> (stage ...)``."""
        return kind(
            f"{self.model} at {self.where()}: {what}{_at(request)}",
            model=self.model,
            attempts=tries,
            url=self.url,
        )

    def _key_hint(self) -> str:
        if self.api_key_env is not None:
            return f"check the API key in ${self.api_key_env}"
        try:
            missing = _import_litellm().validate_environment(model=self.model).get("missing_keys")
        except Exception:
            missing = None
        keys = [k for k in missing or [] if "KEY" in str(k)]
        if keys:
            return (
                f"set {' or '.join(map(str, keys))}, or name the key's variable with --api-key-env"
            )
        return "check the API key (or name its variable with --api-key-env)"

    def _to_completion(
        self, litellm: ModuleType, response: Any, latency: float, tries: int, request: Request
    ) -> Completion:
        try:
            choice = response.choices[0]
            content = choice.message.content
            finish = getattr(choice, "finish_reason", None)
        except (AttributeError, IndexError, TypeError) as exc:
            raise self._fail(
                errors.LLMBadResponseError,
                f"the answer is not a chat completion ({type(exc).__name__}: {exc})",
                request,
                tries,
            ) from exc
        if content is not None and not isinstance(content, str):
            raise self._fail(
                errors.LLMBadResponseError,
                f"the answer's content is {type(content).__name__}, not text",
                request,
                tries,
            )
        text = content or ""
        if not text.strip():
            reason = f" (finish reason {finish!r}" if finish is not None else ""
            if reason:
                reason += "; raise max_tokens)" if str(finish) == "length" else ")"
            raise self._fail(
                errors.LLMEmptyAnswerError,
                f"the model answered nothing{reason} after {tries} "
                f"request{'s' if tries != 1 else ''}, not retried",
                request,
                tries,
            )
        usage = getattr(response, "usage", None)
        prompt = getattr(usage, "prompt_tokens", None)
        completion_tokens = getattr(usage, "completion_tokens", None)
        cost: float | None
        try:
            cost = float(litellm.completion_cost(completion_response=response))
        except Exception:
            cost = None  # no price known for this model
        return Completion(
            text=text,
            model=str(getattr(response, "model", None) or self.model),
            prompt_tokens=prompt if isinstance(prompt, int) else None,
            completion_tokens=completion_tokens if isinstance(completion_tokens, int) else None,
            cost=cost,
            latency_s=latency,
            finish_reason=str(finish) if finish is not None else None,
            tries=tries,
        )


def _chain(exc: BaseException) -> list[BaseException]:
    """``exc`` and its causes (``__cause__``, else ``__context__``), outermost first."""
    out: list[BaseException] = []
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen and len(out) < 20:
        seen.add(id(cur))
        out.append(cur)
        cur = cur.__cause__ or cur.__context__
    return out


def _status(exc: BaseException) -> int | None:
    for e in _chain(exc):
        status = getattr(e, "status_code", None)
        if isinstance(status, int):
            return status
    return None


def classify(exc: BaseException) -> type[LLMServiceError]:
    """The :mod:`delta.errors` class of an exception raised by litellm (or its HTTP stack).

    The whole cause chain is read, since litellm reports a refused connection
    or an answer that is not JSON as an ``InternalServerError``.
    """
    chain = _chain(exc)
    names = {c.__name__ for e in chain for c in type(e).__mro__}
    text = " ".join(str(e) for e in chain)
    status = _status(exc)
    if names & _CONTEXT_NAMES or (status == 400 and _CONTEXT_TEXT.search(text)):
        return errors.LLMContextLengthError
    if names & _AUTH_NAMES or status in (401, 403) or _CREDENTIALS_TEXT.search(text):
        return errors.LLMAuthenticationError
    if names & _RATE_NAMES or status == 429:
        return errors.LLMRateLimitError
    if names & _TIMEOUT_NAMES or any(isinstance(e, TimeoutError) for e in chain) or status == 408:
        return errors.LLMTimeoutError
    if names & _CONNECTION_NAMES or any(
        isinstance(e, ConnectionError | OSError) for e in chain[1:]
    ):
        return errors.LLMConnectionError
    if names & _BAD_RESPONSE_NAMES:
        return errors.LLMBadResponseError
    if status is not None and (status >= 500 or status in (409, 425)):
        return errors.LLMServerError
    if status is not None and status >= 400:
        return errors.LLMRequestError
    if names & _SERVER_NAMES:
        return errors.LLMServerError
    if isinstance(exc, ConnectionError):
        return errors.LLMConnectionError
    return errors.LLMRequestError if "BadRequestError" in names else LLMServiceError


def _retry_after(exc: BaseException) -> float | None:
    """The wait a server asks for (``Retry-After`` seconds or date, ``retry-after-ms``)."""
    for e in _chain(exc):
        for headers in (
            getattr(getattr(e, "response", None), "headers", None),
            getattr(e, "litellm_response_headers", None),
            getattr(e, "headers", None),
        ):
            if headers is None:
                continue
            try:
                ms = headers.get("retry-after-ms")
                value = headers.get("retry-after")
            except (AttributeError, TypeError):
                continue
            try:
                if ms is not None:
                    return max(0.0, float(ms) / 1000.0)
                if value is not None:
                    return max(0.0, float(value))
            except (TypeError, ValueError):
                try:
                    when = email.utils.parsedate_to_datetime(str(value))
                except (TypeError, ValueError):
                    continue
                if when.tzinfo is None:
                    when = when.replace(tzinfo=timezone.utc)
                return max(0.0, (when - datetime.now(timezone.utc)).total_seconds())
    return None


_PREFIX = re.compile(r"^(?:(?:litellm\.)?\w*(?:Error|Exception|Timeout)\s*[:-]\s*)+", re.IGNORECASE)


_NOISE = re.compile(r",? *(?:Received response|Error_str:|Type of response).*$")


def _detail(exc: BaseException, limit: int = 200) -> str:
    """The provider's own words, on one line, without litellm's class-name prefixes."""
    text = " ".join(str(exc).split())
    text = _NOISE.sub("", _PREFIX.sub("", text)).strip() or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _at(request: Request) -> str:
    return f" (stage {request.stage!r})" if request.stage else ""


def _opt_str(v: Any) -> str | None:
    return None if v is None else str(v)
