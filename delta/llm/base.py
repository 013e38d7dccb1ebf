"""The LLM protocol and its records: :class:`Message`, :class:`Completion`, :class:`CallRecord`.

Every backend implements one method::

    complete(messages, *, stage=None, trial=0, attempt=0, **options) -> Completion

``options`` are provider options (``temperature``, ``max_tokens``, ``seed``,
``stop``, ...).  ``stage``, ``trial`` and ``attempt`` do not reach the
provider: they label the call for traces, scripted answers and replay keys.

The backends shipped with ``delta`` derive from :class:`BaseBackend`, which
times each call and appends a :class:`CallRecord` to ``backend.calls``; a
backend written elsewhere only needs ``complete`` (and, ideally, ``model``)
and can be wrapped in :class:`RecordingBackend` to get the same log.

A :class:`CallRecord` is also one line of a transcript (``transcript.jsonl``,
see :mod:`delta.llm.transcript`): the one format in which runs record their
calls and from which :class:`~delta.llm.ReplayBackend` replays them.  A
:class:`Deadline` bounds every wait of a run.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from dataclasses import replace as dataclasses_replace
from datetime import datetime, timezone
from typing import Any, Literal, Protocol, runtime_checkable

from delta import errors
from delta.errors import LLMError
from delta.llm._redact import redact_url, scrub, url_secrets

__all__ = [
    "NON_KEY_OPTIONS",
    "TRANSCRIPT_VERSION",
    "BaseBackend",
    "CallRecord",
    "Completion",
    "Deadline",
    "LLMBackend",
    "Message",
    "RecordingBackend",
    "Request",
    "Role",
    "as_messages",
    "start_run",
]

#: The version written in every transcript line (version 1 was the replay-only format).
TRANSCRIPT_VERSION = 2

Role = Literal["system", "user", "assistant"]
_ROLES = ("system", "user", "assistant")


@dataclass(frozen=True, slots=True)
class Message:
    """One chat message: ``role`` is ``"system"``, ``"user"`` or ``"assistant"``."""

    role: Role
    content: str

    def __post_init__(self) -> None:
        if self.role not in _ROLES:
            raise LLMError(f"unknown message role {self.role!r} (expected one of {_ROLES})")
        if not isinstance(self.content, str):
            raise LLMError(f"message content must be a string, not {type(self.content).__name__}")

    def to_dict(self) -> dict[str, str]:
        """``{"role": ..., "content": ...}`` (the chat-completions wire format)."""
        return {"role": self.role, "content": self.content}


def as_messages(messages: Sequence[Message | Mapping[str, Any]]) -> tuple[Message, ...]:
    """Messages as :class:`Message` objects; ``{"role", "content"}`` dictionaries are accepted."""
    out: list[Message] = []
    for i, m in enumerate(messages):
        if isinstance(m, Message):
            out.append(m)
        elif isinstance(m, Mapping) and "role" in m and "content" in m:
            out.append(Message(m["role"], m["content"]))
        else:
            raise LLMError(f"message {i} is not a Message or a {{role, content}} mapping: {m!r}")
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Completion:
    """The answer to one request.

    ``cost`` is in US dollars and ``None`` where the provider's price is not
    known; token counts are ``None`` where the provider does not report them.
    ``cached`` is true when the answer came from a recording, not a provider.
    """

    text: str
    model: str
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    cost: float | None = None
    latency_s: float = 0.0
    finish_reason: str | None = None
    """The provider's raw finish reason (``"stop"``, ``"length"``, ...)."""
    cached: bool = False
    tries: int = 1
    """Requests sent to get this answer (1 plus the retries)."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Completion:
        """Inverse of :meth:`to_dict` (unknown keys are ignored)."""
        names = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in names})


#: Options that configure the transport, not the answer: never part of a replay key
#: (``api_key`` above all), and not recorded.
NON_KEY_OPTIONS: frozenset[str] = frozenset(
    {
        "api_key",
        "api_base",
        "base_url",
        "api_version",
        "organization",
        "headers",
        "extra_headers",
        "timeout",
        "request_timeout",
        "num_retries",
        "max_retries",
        "mock_response",
        "metadata",
        "stream",
        "api_key_env",
        "deadline",
    }
)


class Deadline:
    """A point in time by which something must end: ``Deadline(30.0)`` ends 30 s from now.

    Share one object between the backend and the pipeline of a run to bound
    the whole run (every request, retry and back-off wait); ``clock`` is
    injectable for tests.
    """

    def __init__(self, seconds: float, *, clock: Callable[[], float] = time.monotonic) -> None:
        if isinstance(seconds, bool) or not isinstance(seconds, int | float):
            raise errors.LLMConfigurationError(
                f"a deadline must be a number of seconds, not {type(seconds).__name__} {seconds!r}"
            )
        if math.isnan(seconds) or not seconds > 0:
            raise errors.LLMConfigurationError(f"a deadline must be > 0 seconds, not {seconds!r}")
        self.seconds = float(seconds)
        self._clock = clock
        self.end = clock() + self.seconds
        """The clock's reading at which the deadline is reached."""

    def remaining(self) -> float:
        """Seconds left (negative once the deadline has passed)."""
        return self.end - self._clock()

    @property
    def expired(self) -> bool:
        """True once the deadline has passed."""
        return self.remaining() <= 0

    def __repr__(self) -> str:
        return f"Deadline({self.seconds:g} s, {self.remaining():.1f} s left)"

    @staticmethod
    def earliest(*deadlines: Deadline | None) -> Deadline | None:
        """The deadline that ends first (``None`` entries are ignored)."""
        given = [d for d in deadlines if d is not None]
        return min(given, key=lambda d: d.remaining()) if given else None

    @staticmethod
    def for_run(deadline: Deadline | float | None, llm: object = None) -> Deadline | None:
        """The deadline of a run that starts now.

        ``deadline`` (seconds from now, or a shared :class:`Deadline`) and the
        backend's own per-run deadline (``llm.start_run()``, see
        :meth:`BaseBackend.start_run`), whichever ends first; ``None`` when
        neither is set.  Call it once at the start of each run.
        """
        given = Deadline(deadline) if isinstance(deadline, int | float) else deadline
        return Deadline.earliest(given, start_run(llm))


def start_run(llm: object) -> Deadline | None:
    """Tell ``llm`` that a run starts (its ``start_run()``, if it has one); its run deadline."""
    start = getattr(llm, "start_run", None)
    if not callable(start):
        return None
    started = start()
    return started if isinstance(started, Deadline) else None


def _key_options(options: Mapping[str, Any]) -> dict[str, Any]:
    return {k: options[k] for k in sorted(options) if k not in NON_KEY_OPTIONS}


@dataclass(frozen=True)
class Request:
    """What identifies a call: model, messages, answer-shaping options and labels.

    :attr:`key` is a SHA-256 over the JSON of these fields with sorted keys;
    transport options (:data:`NON_KEY_OPTIONS`, e.g. the API key) are left out.
    """

    model: str
    messages: tuple[Message, ...]
    options: Mapping[str, Any] = field(default_factory=dict)
    stage: str | None = None
    trial: int = 0
    attempt: int = 0
    deadline: Deadline | None = field(default=None, compare=False, repr=False)
    """The run's deadline, if any: bounds the call, not part of the key."""

    @property
    def key_options(self) -> dict[str, Any]:
        """The options that shape the answer (sorted; transport settings left out)."""
        return _key_options(self.options)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (options without transport settings)."""
        return {
            "model": self.model,
            "messages": [m.to_dict() for m in self.messages],
            "options": _key_options(self.options),
            "stage": self.stage,
            "trial": self.trial,
            "attempt": self.attempt,
        }

    @property
    def key(self) -> str:
        """The hex SHA-256 of the canonical request (stable across runs and machines)."""
        text = json.dumps(self.to_dict(), sort_keys=True, ensure_ascii=False, default=repr)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CallRecord:
    """One LLM call: a line of a transcript and an entry of ``backend.calls``.

    A failed call has ``error`` (``{"type", "message", "status"}``, ``type``
    the name of a :mod:`delta.errors` class) and an empty ``text``.
    ``model`` is the model asked (what a replay is keyed on) and
    ``response_model`` the one the provider says answered.  ``options`` are
    the answer-shaping options (``temperature``, ``max_tokens``, ...); the API
    key and other transport settings are never recorded, the URL is
    (``url``, ``None`` for the provider's default).  ``call`` numbers the calls
    of a run from 1 (``0`` outside a transcript).
    """

    stage: str | None
    trial: int
    attempt: int
    model: str
    messages: tuple[Message, ...]
    text: str
    prompt_tokens: int | None
    completion_tokens: int | None
    cost: float | None
    latency_s: float
    finish_reason: str | None
    cached: bool
    key: str
    """The request's :attr:`Request.key` (what a replay is looked up by)."""
    options: Mapping[str, Any] = field(default_factory=dict)
    url: str | None = None
    tries: int = 1
    error: Mapping[str, Any] | None = None
    response_model: str | None = None
    call: int = 0
    started_at: str | None = None
    """UTC time the call started (ISO 8601)."""

    @property
    def ok(self) -> bool:
        """True if the call was answered."""
        return self.error is None

    @property
    def tokens(self) -> int:
        """Prompt plus completion tokens (``0`` where not reported)."""
        return (self.prompt_tokens or 0) + (self.completion_tokens or 0)

    @classmethod
    def of(
        cls,
        request: Request,
        completion: Completion,
        *,
        url: str | None = None,
        call: int = 0,
        started_at: str | None = None,
    ) -> CallRecord:
        """The record of ``request`` answered by ``completion``."""
        return cls._for(
            request,
            url=url,
            call=call,
            started_at=started_at,
            text=completion.text,
            prompt_tokens=completion.prompt_tokens,
            completion_tokens=completion.completion_tokens,
            cost=completion.cost,
            latency_s=completion.latency_s,
            finish_reason=completion.finish_reason,
            cached=completion.cached,
            tries=completion.tries,
            response_model=completion.model or None,
        )

    @classmethod
    def failed(
        cls,
        request: Request,
        error: BaseException,
        *,
        latency_s: float = 0.0,
        url: str | None = None,
        call: int = 0,
        started_at: str | None = None,
    ) -> CallRecord:
        """The record of ``request`` that ended with ``error``."""
        status = getattr(error, "status", None)
        attempts = getattr(error, "attempts", None)
        return cls._for(
            request,
            url=url if url is not None else getattr(error, "url", None),
            call=call,
            started_at=started_at,
            text="",
            prompt_tokens=None,
            completion_tokens=None,
            cost=None,
            latency_s=latency_s,
            finish_reason=None,
            cached=False,
            tries=attempts if isinstance(attempts, int) else 1,
            error={
                "type": type(error).__name__,
                "message": scrub(str(error), url_secrets(url or getattr(error, "url", None))),
                "status": status if isinstance(status, int) else None,
            },
        )

    @classmethod
    def _for(
        cls,
        request: Request,
        *,
        url: str | None,
        call: int,
        started_at: str | None,
        **answer: Any,
    ) -> CallRecord:
        return cls(
            stage=request.stage,
            trial=request.trial,
            attempt=request.attempt,
            model=request.model,
            messages=request.messages,
            key=request.key,
            options=request.key_options,
            url=redact_url(url),
            call=call,
            started_at=started_at or now_iso(),
            **answer,
        )

    def numbered(self, call: int) -> CallRecord:
        """The same record with call number ``call``."""
        return dataclasses_replace(self, call=call)

    def completion(self) -> Completion:
        """The recorded answer as a :class:`Completion` with ``cached=True``."""
        return Completion(
            self.text,
            self.response_model or self.model,
            self.prompt_tokens,
            self.completion_tokens,
            self.cost,
            self.latency_s,
            self.finish_reason,
            True,
            self.tries,
        )

    def exception(self) -> LLMError:
        """The recorded error as an exception of its recorded class (for replay)."""
        if self.error is None:
            raise LLMError(f"call {self.call} (stage {self.stage!r}) was answered, not failed")
        name = str(self.error.get("type") or "LLMServiceError")
        message = str(self.error.get("message") or "")
        cls = getattr(errors, name, None)
        if isinstance(cls, type) and issubclass(cls, errors.LLMServiceError):
            status = self.error.get("status")
            return cls(
                message,
                model=self.model,
                attempts=self.tries,
                cause_type=name,
                url=self.url,
                status=status if isinstance(status, int) else None,
            )
        if (
            isinstance(cls, type)
            and issubclass(cls, LLMError)
            and cls is not errors.ReplayMissError
        ):
            return cls(message)
        return errors.LLMServiceError(message, model=self.model, cause_type=name, url=self.url)

    def to_dict(self) -> dict[str, Any]:
        """The transcript line: a JSON-ready dictionary (messages as ``{"role", "content"}``)."""
        return {
            "version": TRANSCRIPT_VERSION,
            "call": self.call,
            "stage": self.stage,
            "trial": self.trial,
            "attempt": self.attempt,
            "model": self.model,
            "url": redact_url(self.url),
            "options": dict(self.options),
            "messages": [m.to_dict() for m in self.messages],
            "response": self.text if self.error is None else None,
            "finish_reason": self.finish_reason,
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "cost": self.cost,
            "latency_s": self.latency_s,
            "tries": self.tries,
            "cached": self.cached,
            "error": dict(self.error) if self.error is not None else None,
            "response_model": self.response_model,
            "key": self.key,
            "started_at": self.started_at,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CallRecord:
        """Read a transcript line (also the version-1 lines of older recordings).

        Raises ``KeyError``, ``TypeError`` or ``ValueError`` when ``d`` is not one.
        """
        if not isinstance(d, Mapping):
            raise TypeError(f"a JSON object is expected, not {type(d).__name__}")
        if "request" in d and "completion" in d:  # version 1: {"key", "request", "completion"}
            return cls._from_v1(d)
        if not isinstance(d["key"], str):
            raise TypeError('"key" must be a string')
        error = d.get("error")
        if error is not None and not isinstance(error, Mapping):
            raise TypeError('"error" must be null or an object')
        options = d.get("options") or {}
        if not isinstance(options, Mapping):
            raise TypeError('"options" must be an object')
        return cls(
            stage=_opt_str(d.get("stage")),
            trial=int(d.get("trial") or 0),
            attempt=int(d.get("attempt") or 0),
            model=str(d["model"]),
            messages=as_messages(_message_list(d["messages"])),
            text=str(d.get("response") or ""),
            prompt_tokens=_opt_int(d.get("prompt_tokens")),
            completion_tokens=_opt_int(d.get("completion_tokens")),
            cost=_opt_float(d.get("cost")),
            latency_s=float(d.get("latency_s") or 0.0),
            finish_reason=_opt_str(d.get("finish_reason")),
            cached=bool(d.get("cached", False)),
            key=d["key"],
            options=dict(options),
            url=_opt_str(d.get("url")),
            tries=int(d.get("tries") or 1),
            error=dict(error) if error is not None else None,
            response_model=_opt_str(d.get("response_model")),
            call=int(d.get("call") or 0),
            started_at=_opt_str(d.get("started_at")),
        )

    @classmethod
    def _from_v1(cls, d: Mapping[str, Any]) -> CallRecord:
        req, comp = d["request"], d["completion"]
        if not isinstance(req, Mapping) or not isinstance(comp, Mapping):
            raise TypeError('"request" and "completion" must be objects')
        if not isinstance(d["key"], str):
            raise TypeError('"key" must be a string')
        c = Completion.from_dict(comp)
        return cls(
            stage=_opt_str(req.get("stage")),
            trial=int(req.get("trial") or 0),
            attempt=int(req.get("attempt") or 0),
            model=str(req["model"]),
            messages=as_messages(_message_list(req["messages"])),
            text=c.text,
            prompt_tokens=c.prompt_tokens,
            completion_tokens=c.completion_tokens,
            cost=c.cost,
            latency_s=c.latency_s,
            finish_reason=c.finish_reason,
            cached=c.cached,
            key=d["key"],
            options=dict(req.get("options") or {}),
            response_model=c.model or None,
            started_at=_opt_str(d.get("recorded_at")),
        )


def now_iso() -> str:
    """The current UTC time, ISO 8601 with milliseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def _opt_str(v: Any) -> str | None:
    return None if v is None else str(v)


def _opt_int(v: Any) -> int | None:
    return None if v is None else int(v)


def _opt_float(v: Any) -> float | None:
    return None if v is None else float(v)


def _message_list(v: Any) -> list[Mapping[str, Any]]:
    if not isinstance(v, list):
        raise TypeError('"messages" must be a list')
    return v


@runtime_checkable
class LLMBackend(Protocol):
    """Anything that answers chat requests."""

    def complete(
        self,
        messages: Sequence[Message],
        *,
        stage: str | None = None,
        trial: int = 0,
        attempt: int = 0,
        **options: Any,
    ) -> Completion:
        """Answer ``messages``; ``options`` go to the provider, the labels do not."""
        ...


class BaseBackend(ABC):
    """Shared plumbing: message checks, timing and the :attr:`calls` log.

    Subclasses implement :meth:`_complete`.  :attr:`defaults` are options
    merged under each call's options (the call wins); they are part of the
    request, so they take part in replay keys.
    """

    model: str

    def __init__(self, model: str, defaults: Mapping[str, Any] | None = None) -> None:
        self.model = model
        self.defaults: dict[str, Any] = dict(defaults or {})
        self.calls: list[CallRecord] = []
        """Every call answered so far, in order (append-only; slice it to get a stage's calls)."""
        self._lock = threading.Lock()

    @property
    def url(self) -> str | None:
        """The endpoint the calls go to, for records and messages (``None``: not a URL)."""
        return None

    def start_run(self) -> Deadline | None:
        """Called when a run starts; the run's deadline of this backend (``None``: none).

        Backends with a per-run deadline (:class:`~delta.llm.LiteLLMBackend`
        built with ``deadline=seconds``) start a fresh one here; wrappers pass
        the call on to the backend they wrap.
        """
        return None

    def request(
        self,
        messages: Sequence[Message | Mapping[str, Any]],
        *,
        stage: str | None = None,
        trial: int = 0,
        attempt: int = 0,
        deadline: Deadline | None = None,
        **options: Any,
    ) -> Request:
        """The :class:`Request` that :meth:`complete` would send for these arguments."""
        return Request(
            self.model,
            as_messages(messages),
            {**self.defaults, **options},
            stage,
            trial,
            attempt,
            deadline,
        )

    def complete(
        self,
        messages: Sequence[Message | Mapping[str, Any]],
        *,
        stage: str | None = None,
        trial: int = 0,
        attempt: int = 0,
        deadline: Deadline | None = None,
        **options: Any,
    ) -> Completion:
        """Answer ``messages`` and log the call in :attr:`calls`.

        ``deadline`` bounds the call (backends that wait, such as
        :class:`~delta.llm.LiteLLMBackend`, give up when it is reached).
        """
        req = self.request(
            messages, stage=stage, trial=trial, attempt=attempt, deadline=deadline, **options
        )
        if not req.messages:
            raise LLMError(f"no messages to send (stage {stage!r})")
        started = now_iso()
        t0 = time.perf_counter()
        completion = self._complete(req)
        if not completion.cached and completion.latency_s == 0.0:
            completion = dataclasses_replace(completion, latency_s=time.perf_counter() - t0)
        with self._lock:
            self.calls.append(CallRecord.of(req, completion, url=self.url, started_at=started))
        return completion

    @abstractmethod
    def _complete(self, request: Request) -> Completion:
        """Answer one request (options already merged with :attr:`defaults`)."""


class RecordingBackend(BaseBackend):
    """Wraps any :class:`LLMBackend` and logs its calls in :attr:`calls`.

    Use it for a third-party backend that keeps no log of its own.
    """

    def __init__(self, inner: LLMBackend, *, model: str | None = None) -> None:
        super().__init__(model or str(getattr(inner, "model", type(inner).__name__)))
        self.inner = inner

    def start_run(self) -> Deadline | None:
        """The wrapped backend's :meth:`start_run`."""
        return start_run(self.inner)

    def _complete(self, request: Request) -> Completion:
        return forward(self.inner, request)


def forward(inner: LLMBackend, request: Request) -> Completion:
    """Send ``request`` to another backend (its deadline too, when that one is a :class:`BaseBackend`)."""
    if isinstance(inner, BaseBackend):
        return inner.complete(
            request.messages,
            stage=request.stage,
            trial=request.trial,
            attempt=request.attempt,
            deadline=request.deadline,
            **dict(request.options),
        )
    return inner.complete(
        request.messages,
        stage=request.stage,
        trial=request.trial,
        attempt=request.attempt,
        **dict(request.options),
    )
