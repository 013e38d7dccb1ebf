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
import itertools
import math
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
from delta.llm._redact import key_problem, redact_url, scrub, url_secrets
from delta.llm.base import BaseBackend, Completion, Deadline, Request

__all__ = ["HARD_GRACE_S", "MAX_SECONDS", "LiteLLMBackend", "SanitizedCause", "classify"]

#: Seconds a request may outlive its time limit before it is abandoned (the provider
#: library's own time-out normally ends it first).
HARD_GRACE_S = 2.0

#: The longest ``timeout`` and ``max_backoff`` accepted: a thread can wait at most
#: ``threading.TIMEOUT_MAX`` seconds, and a request waits its time-out plus the grace.
MAX_SECONDS: float = threading.TIMEOUT_MAX - HARD_GRACE_S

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
_LOCAL_NAMES = frozenset({"LocalProtocolError", "UnsupportedProtocol", "InvalidURL"})
_SECRET_VARIABLE = re.compile(r"KEY|TOKEN|SECRET|PASSWORD", re.IGNORECASE)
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


class SanitizedCause(Exception):
    """A copy of an exception of the provider's library, kept as the ``__cause__`` of an error.

    It has the original's class name (:attr:`type_name`), its message with
    every secret (the API key, the URL's credentials) replaced by ``***``,
    and its HTTP status (``status_code``), but no reference to the original
    (whose request object holds the key in its headers).  Its own
    ``__cause__`` is the sanitized copy of the original's cause.
    """

    def __init__(self, type_name: str, message: str, status_code: int | None = None) -> None:
        super().__init__(f"{type_name}: {message}" if message else type_name)
        self.type_name = type_name
        self.status_code = status_code


def seconds_problem(
    name: str, value: object, *, positive: bool = True, most: float = MAX_SECONDS
) -> str | None:
    """Why ``value`` is not a valid number of seconds for ``name`` (``None``: it is)."""
    bound = f"{name} must be {'>' if positive else '>='} 0 seconds"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{bound} (a number), not {type(value).__name__} {value!r}"
    if not math.isfinite(value) or (value <= 0 if positive else value < 0):
        return f"{bound} (a finite number), not {value!r}"
    if value > most:
        return f"{name} must be at most {most:.0f} seconds (threading.TIMEOUT_MAX), not {value!r}"
    return None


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
    variable, e.g. ``OPENAI_API_KEY``).  A key with whitespace or control
    characters (a ``\\r`` left by a ``.env`` file with Windows line endings)
    is refused before any request.  The key never appears in a message, a
    record or an exception's cause, and credentials in ``api_base``
    (``user:pass@``, ``?api_key=``) are shown as ``***``.

    ``timeout`` bounds each request in seconds (a finite number, at most
    :data:`MAX_SECONDS`; ``None`` is refused, since every request needs a
    bound); ``max_retries`` is the number of further tries after the first
    for rate limits (HTTP 429), time-outs, connection errors and 5xx answers,
    waiting ``backoff * 2**n`` seconds plus up to ``jitter`` of it at random,
    or the server's ``Retry-After`` when that is longer, and never more than
    ``max_backoff``.  A ``Retry-After`` beyond ``max_backoff``, or a wait
    that would pass the deadline, ends the call at once.

    ``deadline`` bounds a run: a number of seconds is a fresh
    :class:`~delta.llm.Deadline` for each run, started by :meth:`start_run`
    (or, when nothing calls it, by the first call), so one backend serves
    many runs; a :class:`~delta.llm.Deadline` object is shared as it is.  A
    call's own deadline (from the pipeline) also counts.  ``sleep``, ``rng``
    and ``clock`` (for deadlines) are injectable for tests.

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
        timeout: float = 120.0,
        api_base: str | None = None,
        api_key_env: str | None = None,
        deadline: Deadline | float | None = None,
        sleep: Callable[[float], None] = time.sleep,
        rng: random.Random | None = None,
        clock: Callable[[], float] = time.monotonic,
        **defaults: Any,
    ) -> None:
        problems = [
            p
            for p in (
                None
                if isinstance(model, str) and model
                else f"LiteLLMBackend needs a model name (a string), not {model!r}",
                None
                if isinstance(max_retries, int)
                and not isinstance(max_retries, bool)
                and max_retries >= 0
                else f"max_retries must be >= 0 (an integer), not {max_retries!r}",
                seconds_problem("backoff", backoff, positive=False),
                seconds_problem("max_backoff", max_backoff, positive=False),
                None
                if seconds_problem("jitter", jitter, positive=False) is None
                else f"jitter must be >= 0 (a finite fraction of each wait), not {jitter!r}",
                seconds_problem("timeout", timeout),
                None
                if api_base is None or isinstance(api_base, str)
                else f"api_base must be a URL string, not {type(api_base).__name__}",
                None
                if api_key_env is None or (isinstance(api_key_env, str) and api_key_env.strip())
                else "api_key_env must name an environment variable",
                None
                if deadline is None or isinstance(deadline, Deadline)
                else seconds_problem("deadline", deadline, most=math.inf),
            )
            if p is not None
        ]
        if problems:
            raise LLMConfigurationError("; ".join(problems))
        super().__init__(model, defaults)
        self.max_retries = max_retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.jitter = jitter
        self.timeout = timeout
        self.api_base = api_base or None
        self.api_key_env = api_key_env
        self.deadline_seconds: float | None = (
            None if deadline is None or isinstance(deadline, Deadline) else float(deadline)
        )
        """The seconds each run may take (``None``: no per-run deadline of this backend)."""
        self.deadline: Deadline | None = deadline if isinstance(deadline, Deadline) else None
        """The deadline of the current run: a shared one, or the last :meth:`start_run`'s."""
        self._sleep = sleep
        self._rng = rng or random.Random()
        self._clock = clock
        self._deadline_lock = threading.Lock()
        self._where: str | None = None
        self._provider: str | None = None

    def __repr__(self) -> str:
        return (
            f"LiteLLMBackend(model={self.model!r}, api_base={redact_url(self.api_base)!r}, "
            f"timeout={self.timeout!r}, max_retries={self.max_retries})"
        )

    def start_run(self) -> Deadline | None:
        """Start a run: a fresh deadline of :attr:`deadline_seconds` from now, returned.

        A shared :class:`~delta.llm.Deadline` given to the constructor is
        returned as it is (it is not restarted); ``None`` without a deadline.
        """
        with self._deadline_lock:
            if self.deadline_seconds is not None:
                self.deadline = Deadline(self.deadline_seconds, clock=self._clock)
            return self.deadline

    def _run_deadline(self) -> Deadline | None:
        with self._deadline_lock:
            if self.deadline is None and self.deadline_seconds is not None:
                # nothing started a run: the first call does
                self.deadline = Deadline(self.deadline_seconds, clock=self._clock)
            return self.deadline

    @property
    def url(self) -> str | None:
        """``api_base``, credentials shown as ``***`` (``None``: the provider's default endpoint)."""
        return redact_url(self.api_base or _opt_str(self.defaults.get("base_url")))

    def where(self) -> str:
        """The endpoint, for messages: the URL, or which provider's default it is."""
        if self.url:
            return self.url
        if self._where is None:
            try:
                _, provider, _, base = _import_litellm().get_llm_provider(self.model)
                self._where = redact_url(str(base)) if base else f"the default {provider} endpoint"
            except Exception:  # litellm does not know the model: say so in the error instead
                self._where = "the provider's default endpoint"
        return self._where

    def _default_key_variable(self) -> str | None:
        """The provider's usual key variable (``OPENAI_API_KEY``, ...), when it is set."""
        if self._provider is None:
            try:
                self._provider = str(_import_litellm().get_llm_provider(self.model)[1])
            except Exception:
                self._provider = ""
        name = f"{self._provider.upper()}_API_KEY" if self._provider else None
        return name if name is not None and os.environ.get(name) else None

    def _secrets(self, kwargs: dict[str, Any]) -> list[str]:
        """Every value that must not appear in a message: keys, tokens, URL credentials."""
        out = [v for k, v in os.environ.items() if _SECRET_VARIABLE.search(k) and len(v) >= 8]
        for name in ("api_key", "azure_ad_token"):
            value = kwargs.get(name)
            if isinstance(value, str) and value:
                out.append(value)
        for name in ("api_base", "base_url"):
            value = kwargs.get(name)
            out += url_secrets(value if isinstance(value, str) else None)
        out += url_secrets(self.api_base)
        return out

    # -- the call ------------------------------------------------------------------

    def _complete(self, request: Request) -> Completion:
        litellm = _import_litellm()
        kwargs: dict[str, Any] = dict(request.options)
        timeout = kwargs.pop("timeout", self.timeout)  # a call's own timeout wins
        problem = seconds_problem("timeout", timeout)
        if problem is not None:
            raise LLMConfigurationError(f"{self.model}: {problem}")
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
        self._check_key(kwargs, request)
        secrets = self._secrets(kwargs)
        messages = [m.to_dict() for m in request.messages]
        deadline = Deadline.earliest(request.deadline, self._run_deadline())
        tries = 0
        while True:
            limit, capped = self._limit(timeout, deadline, request, tries)
            tries += 1
            t0 = time.perf_counter()
            failure: Exception | None = None
            try:
                response = self._send(litellm, messages, kwargs, limit)
            except Exception as exc:
                failure = exc
            if failure is None:
                return self._to_completion(
                    litellm, response, time.perf_counter() - t0, tries, request
                )
            # raised outside the except block: the original (which may hold the key) is
            # neither the cause nor the context of the error
            kind = classify(failure)
            if kind is errors.LLMTimeoutError and capped:
                kind = errors.LLMDeadlineError
            retried = issubclass(kind, RETRIED) and kind is not errors.LLMDeadlineError
            why_not: str | None = None
            if retried and tries <= self.max_retries:
                wait, why_not = self._wait(tries - 1, failure, deadline)
                if why_not is None:
                    self._sleep(wait)
                    continue
            error = self._error(kind, failure, request, tries, limit, deadline, why_not, secrets)
            raise error from sanitize(failure, secrets)

    def _check_key(self, kwargs: dict[str, Any], request: Request) -> None:
        """Refuse a key that cannot go in an HTTP header, naming where it came from (not it)."""
        key = kwargs.get("api_key")
        if self.api_key_env is not None:
            source = f"the API key in ${self.api_key_env} (api_key_env)"
        elif key is not None:
            source = "the api_key option"
        else:
            name = self._default_key_variable()
            if name is None:
                return
            key, source = os.environ.get(name), f"the API key in ${name}"
        if not isinstance(key, str):
            raise self._fail(
                errors.LLMAuthenticationError,
                f"{source} is a {type(key).__name__}, not a string, not sent",
                request,
                0,
            )
        problem = key_problem(key)
        if problem is not None:
            raise self._fail(
                errors.LLMAuthenticationError,
                f"{source} cannot be sent in an HTTP header: {problem}; no request sent",
                request,
                0,
            )

    def _limit(
        self, timeout: float, deadline: Deadline | None, request: Request, tries: int
    ) -> tuple[float, bool]:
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
        if remaining < timeout:
            return remaining, True
        return timeout, False

    @staticmethod
    def _send(
        litellm: ModuleType,
        messages: list[dict[str, str]],
        kwargs: dict[str, Any],
        limit: float,
    ) -> Any:
        """One request, abandoned ``limit`` plus :data:`HARD_GRACE_S` seconds after it was sent."""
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
        """The wait before retry ``n`` (from 0), or why there is no retry.

        ``backoff * 2**n`` plus up to ``jitter`` of it, at least the server's
        ``Retry-After``, and never more than ``max_backoff``.
        """
        retry_after = _retry_after(exc)
        if retry_after is not None and retry_after > self.max_backoff:
            return 0.0, (
                f"the server asks to wait {retry_after:g} s (Retry-After), longer than "
                f"the longest wait allowed ({self.max_backoff:g} s)"
            )
        exponential = min(self.max_backoff, self.backoff * (2.0 ** min(n, 1024)))
        jittered = exponential * (1.0 + self.jitter * self._rng.random())
        wait = float(min(self.max_backoff, max(jittered, retry_after or 0.0)))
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
        secrets: list[str] | None = None,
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
        local = _local_error(exc)
        if local is not None:
            what = "the request could not be sent (an invalid HTTP header or URL)"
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
        elif local is not None:
            hint = "; check the API key and any extra headers for line breaks or spaces"
        detail = _detail(local if local is not None else exc)
        message = f"{self.model} at {self.where()}: {what} {count}{_at(request)}{hint} - {detail}"
        return kind(
            scrub(message, secrets if secrets is not None else self._secrets({})),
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
            scrub(f"{self.model} at {self.where()}: {what}{_at(request)}", self._secrets({})),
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
    if _local_error(exc) is not None:
        # the request was never sent (e.g. a key with a line break in its header):
        # a request error, not a connection error, and retrying cannot cure it
        return errors.LLMRequestError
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


def _local_error(exc: BaseException) -> BaseException | None:
    """The exception in ``exc``'s chain saying the request could not be put on the wire."""
    for e in _chain(exc):
        names = {c.__name__ for c in type(e).__mro__}
        if names & _LOCAL_NAMES or isinstance(e, UnicodeEncodeError):
            return e
    return None


def sanitize(exc: BaseException, secrets: list[str]) -> SanitizedCause:
    """A :class:`SanitizedCause` copy of ``exc`` and its causes, secrets replaced by ``***``."""
    copies = [
        SanitizedCause(type(e).__name__, scrub(" ".join(str(e).split()), secrets), _own_status(e))
        for e in _chain(exc)
    ]
    for outer, inner in itertools.pairwise(copies):
        outer.__cause__ = inner
    return copies[0]


def _own_status(e: BaseException) -> int | None:
    status = getattr(e, "status_code", None)
    return status if isinstance(status, int) else None


def _header_items(headers: Any) -> dict[str, Any] | None:
    """``headers`` (an ``httpx.Headers``, a dict, ...) with lower-case names."""
    items = getattr(headers, "items", None)
    if not callable(items):
        return None
    try:
        return {str(k).lower(): v for k, v in items()}
    except (TypeError, ValueError, AttributeError):
        return None


def _seconds_value(value: Any) -> float | None:
    """Seconds from a ``Retry-After`` value: a number, an HTTP date, or a list (``"7, 7"``)."""
    text = str(value).strip()
    try:
        seconds = float(text)
    except ValueError:
        pass
    else:
        return max(0.0, seconds) if math.isfinite(seconds) else None
    try:
        when = email.utils.parsedate_to_datetime(text)
    except (TypeError, ValueError, IndexError):
        when = None
    if when is not None:
        if when.tzinfo is None:
            when = when.replace(tzinfo=timezone.utc)
        return max(0.0, (when - datetime.now(timezone.utc)).total_seconds())
    if "," in text:  # a repeated header, joined: the longest wait asked for
        parts = [_seconds_value(p) for p in text.split(",") if p.strip()]
        known = [p for p in parts if p is not None]
        return max(known) if known and len(known) == len(parts) else None
    return None


def _retry_after(exc: BaseException) -> float | None:
    """The wait a server asks for: ``retry-after-ms``, else ``Retry-After`` (seconds or a date).

    Header names are matched in any case; a malformed value is ignored, so a
    malformed ``retry-after-ms`` does not hide a valid ``Retry-After``.
    """
    for e in _chain(exc):
        for headers in (
            getattr(getattr(e, "response", None), "headers", None),
            getattr(e, "litellm_response_headers", None),
            getattr(e, "headers", None),
        ):
            found = _header_items(headers)
            if not found:
                continue
            ms = found.get("retry-after-ms")
            if ms is not None:
                value = _seconds_value(ms)
                if value is not None and "," not in str(ms):
                    return value / 1000.0
            seconds = found.get("retry-after")
            if seconds is not None:
                value = _seconds_value(seconds)
                if value is not None:
                    return value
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
