"""The :class:`Stage` contract, the per-run :class:`StageContext` and the repair loop.

A stage is a plain class with a typed ``run()``, generic in its output::

    class MyPruning(Stage[PruningOutput]):
        name = "scene_graph_pruning"

        def run(self, ctx: StageContext, *, scene: SceneGraph, goal: str) -> PruningOutput:
            ...

* The keyword-only parameters of ``run`` (after ``ctx``) are the stage's
  *inputs*; those without a default are required.
* The return annotation is a dataclass whose fields are the stage's
  *outputs*; ``Stage[PruningOutput]`` declares the same for type checkers
  (mypy flags a ``run`` that returns something else; a bare ``Stage`` means
  ``Stage[Any]``).
* The pipeline reads both from the signature, so it checks that the stages
  fit (every required input is produced by an earlier stage or is an input
  of the pipeline, with compatible types) when it is built, before any LLM
  call is paid for.

Constructors are light: they store their keyword parameters unchanged (as
scikit-learn estimators do) and :meth:`Stage.get_params` returns them.
"""

from __future__ import annotations

import dataclasses
import inspect
import time
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Generic, TypeVar

from delta.errors import (
    DeltaError,
    InputError,
    LLMBadResponseError,
    LLMDeadlineError,
    LLMError,
    PDDLSemanticError,
    PipelineError,
    PipelineWiringError,
    StageError,
)
from delta.llm.base import (
    BaseBackend,
    CallRecord,
    Completion,
    Deadline,
    LLMBackend,
    Message,
    Request,
    as_messages,
    now_iso,
)
from delta.llm.transcript import Transcript
from delta.outcomes import Outcome
from delta.planning.planner import Planner

if TYPE_CHECKING:
    import typing_extensions

    #: The output dataclass of a stage (``Stage`` alone means ``Stage[Any]``).
    OutT = typing_extensions.TypeVar("OutT", default=Any)
else:
    OutT = TypeVar("OutT")

__all__ = [
    "CheckFailure",
    "LLMAttempt",
    "Stage",
    "StageContext",
    "StageSpec",
    "check_stage",
]

T = TypeVar("T")


@dataclass(frozen=True)
class CheckFailure:
    """One failed check of an LLM output: which check (an :class:`Outcome`) and why.

    ``message`` is written for the LLM: it goes back verbatim in the repair
    prompt.
    """

    check: Outcome
    message: str


@dataclass
class LLMAttempt:
    """One attempt of a stage's repair loop: the answer and what was wrong with it."""

    attempt: int
    response: str
    failures: list[CheckFailure] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "attempt": self.attempt,
            "response": self.response,
            "failures": [{"check": f.check.value, "message": f.message} for f in self.failures],
        }


@dataclass(frozen=True)
class StageSpec:
    """The inputs and outputs a stage declares through its ``run()`` signature.

    ``required`` and ``optional`` map input names to their annotated types,
    ``outputs`` the output dataclass's field names to theirs; ``output_type``
    is that dataclass (``None`` when ``run`` is not annotated with one).
    """

    name: str
    required: dict[str, Any]
    optional: dict[str, Any]
    outputs: dict[str, Any]
    output_type: type | None = None


class Stage(Generic[OutT]):
    """Base class of pipeline stages, generic in the output dataclass; see the module docstring."""

    name: ClassVar[str] = "stage"
    """The slot the stage fills (stages that can replace each other share it)."""
    uses_llm: ClassVar[bool] = False
    """True if :meth:`run` calls the LLM (the pipeline then requires a backend)."""

    #: ``run(self, ctx, *, inputs...) -> OutT``: defined by every subclass.
    run: Callable[..., OutT]

    def get_params(self) -> dict[str, Any]:
        """The constructor's keyword parameters, as stored on the instance."""
        sig = inspect.signature(type(self).__init__)
        return {
            n: getattr(self, n)
            for n, p in sig.parameters.items()
            if n != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and hasattr(self, n)
        }

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({params})"

    @classmethod
    def spec(cls) -> StageSpec:
        """Read the stage's inputs and outputs from the signature of :meth:`run`.

        Raises :class:`~delta.errors.PipelineError` when ``run`` is missing or
        its annotations cannot be resolved, and
        :class:`~delta.errors.PipelineWiringError` (a ``TypeError``) when it
        returns something other than the class's ``Stage[...]`` parameter.
        """
        fn = getattr(cls, "run", None)
        if fn is None or not callable(fn):
            raise PipelineError(f"stage {cls.__name__} does not define run()")
        try:
            hints = typing.get_type_hints(fn)
        except Exception as e:  # unresolvable annotation: a plug-in bug worth a clear message
            raise PipelineError(
                f"stage {cls.__name__}: cannot resolve the annotations of run(): {e}"
            ) from None
        sig = inspect.signature(fn)
        required: dict[str, Any] = {}
        optional: dict[str, Any] = {}
        for pname, p in sig.parameters.items():
            if p.kind is not inspect.Parameter.KEYWORD_ONLY:
                continue
            target = required if p.default is inspect.Parameter.empty else optional
            target[pname] = hints.get(pname, Any)
        ret = hints.get("return")
        declared = declared_output(cls)
        if declared is not None:
            if ret is None:
                ret = declared
            elif not (_is_class(ret) and issubclass(ret, declared)):
                raise PipelineWiringError(
                    f"stage {cls.__name__} is a Stage[{declared.__name__}] but its run() "
                    f"returns {getattr(ret, '__name__', ret)}"
                )
        outputs: dict[str, Any] = {}
        output_type: type | None = None
        if _is_class(ret) and dataclasses.is_dataclass(ret):
            output_type = ret
            out_hints = typing.get_type_hints(ret)
            outputs = {f.name: out_hints.get(f.name, Any) for f in dataclasses.fields(ret)}
        return StageSpec(cls.name, required, optional, outputs, output_type)


def declared_output(cls: type) -> type | None:
    """The ``X`` of the nearest ``Stage[X]`` base of ``cls`` (``None``: none, or ``Any``)."""
    for klass in cls.__mro__:
        for base in getattr(klass, "__orig_bases__", ()):
            if typing.get_origin(base) is Stage:
                args = typing.get_args(base)
                if args and _is_class(args[0]):
                    return args[0]
                return None
    return None


def _is_class(t: Any) -> typing.TypeGuard[type]:
    """A class, not a generic alias (on Python 3.10 ``isinstance(list[str], type)`` is true)."""
    return isinstance(t, type) and typing.get_origin(t) is None


@dataclass
class StageContext:
    """What a stage gets besides its inputs: LLM backend, planner, options and the trace.

    Built by the pipeline for each stage run; stages should not keep it.
    """

    stage: str
    llm: LLMBackend | None = None
    """The :class:`~delta.llm.LLMBackend`, or ``None`` for an offline run."""
    planner: Planner | None = None
    """The :class:`~delta.planning.Planner` for planning stages (``None``: the built-in one)."""
    repair_attempts: int = 2
    """How many times a failed LLM output is sent back for repair."""
    trial: int = 0
    run_dir: Path | None = None
    llm_options: Mapping[str, Any] = field(default_factory=dict)
    attempts: list[LLMAttempt] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    """Notes for the trace (policy decisions such as merged sub-goals)."""
    llm_calls: list[dict[str, Any]] = field(default_factory=list)
    """This stage's calls, answered or failed, as transcript lines (:meth:`CallRecord.to_dict`)."""
    deadline: Deadline | None = None
    """The run's deadline: no LLM call starts after it, and each call ends by it."""
    transcript: Transcript | None = None
    """The run's transcript: every call is numbered and written there as it ends."""

    def note(self, message: str) -> None:
        """Record an event in the trace."""
        self.events.append(message)

    def complete(self, messages: Sequence[Message | Mapping[str, Any]], *, attempt: int = 0) -> str:
        """One LLM call for this stage, recorded in the trace (also when it fails); the text.

        Raises the backend's :class:`~delta.errors.LLMError` (after recording
        it) and :class:`~delta.errors.LLMDeadlineError` once the run's
        deadline has passed, without calling the backend.
        """
        llm = self.llm
        if llm is None:
            raise StageError(
                f"stage {self.stage!r} needs an LLM backend but the pipeline has none",
                stage=self.stage,
                check=Outcome.LLM_ERROR.value,
            )
        request = self._request(llm, messages, attempt)
        url = _url_of(llm)
        started = now_iso()
        t0 = time.perf_counter()
        try:
            if self.deadline is not None and self.deadline.expired:
                at = f" at {url}" if url else ""
                raise LLMDeadlineError(
                    f"{request.model}{at}: the deadline of {self.deadline.seconds:g} s was "
                    f"reached before an LLM call of stage {self.stage!r}",
                    model=request.model,
                    attempts=0,
                    url=url,
                )
            if isinstance(llm, BaseBackend):
                answer: Any = llm.complete(
                    request.messages,
                    stage=self.stage,
                    trial=self.trial,
                    attempt=attempt,
                    deadline=self.deadline,
                    **dict(self.llm_options),
                )
            else:
                answer = llm.complete(
                    list(messages),  # type: ignore[arg-type]  # dicts are accepted too
                    stage=self.stage,
                    trial=self.trial,
                    attempt=attempt,
                    **dict(self.llm_options),
                )
            completion = _as_completion(answer, request, time.perf_counter() - t0)
        except LLMError as e:
            failed = CallRecord.failed(
                request, e, latency_s=time.perf_counter() - t0, url=url, started_at=started
            )
            self._log(failed)
            raise
        self._log(CallRecord.of(request, completion, url=url, started_at=started))
        return completion.text

    def _request(
        self, llm: LLMBackend, messages: Sequence[Message | Mapping[str, Any]], attempt: int
    ) -> Request:
        if isinstance(llm, BaseBackend):
            return llm.request(
                messages, stage=self.stage, trial=self.trial, attempt=attempt, **self.llm_options
            )
        model = getattr(llm, "model", None)
        return Request(
            model if isinstance(model, str) else type(llm).__name__,
            as_messages(messages),
            dict(self.llm_options),
            self.stage,
            self.trial,
            attempt,
        )

    def _log(self, record: CallRecord) -> None:
        if self.transcript is not None:
            record = self.transcript.add(record)
        self.llm_calls.append(record.to_dict())

    def ask(
        self,
        messages: Sequence[Message | Mapping[str, Any]],
        parse: Callable[[str], T],
        *,
        checks: Sequence[Callable[[T], Sequence[CheckFailure]]] = (),
        repair_message: Callable[[str, Sequence[CheckFailure]], Any] | None = None,
    ) -> T:
        """Ask the LLM, parse and check the answer, and repair it in a bounded loop.

        ``parse`` turns the text into a value and may raise an
        :class:`~delta.errors.InputError` (a PDDL syntax error becomes
        ``parse_error``, a semantic error ``undefined_symbol``); each check
        returns the failures it finds.  On failure the answer and the
        failures go back to the LLM (``repair_message`` builds the user
        message; the default lists the problems) up to
        :attr:`repair_attempts` times.  When repair fails,
        :class:`~delta.errors.StageError` names the check of the last
        attempt's first failure and carries every attempt.  An
        :class:`~delta.errors.LLMError` (the service failed) is not repaired:
        it ends the stage at once.
        """
        convo: list[Message | Mapping[str, Any]] = list(messages)
        last_failures: list[CheckFailure] = []
        for attempt in range(self.repair_attempts + 1):
            text = self.complete(convo, attempt=attempt)
            failures: list[CheckFailure] = []
            try:
                value = parse(text)
            except PDDLSemanticError as e:
                failures = [CheckFailure(Outcome.UNDEFINED_SYMBOL, _diag_text(e))]
            except InputError as e:
                failures = [CheckFailure(Outcome.PARSE_ERROR, _diag_text(e))]
            except DeltaError as e:
                failures = [CheckFailure(Outcome.PARSE_ERROR, str(e))]
            else:
                for check in checks:
                    failures.extend(check(value))
                if not failures:
                    self.attempts.append(LLMAttempt(attempt, text, []))
                    return value
            self.attempts.append(LLMAttempt(attempt, text, list(failures)))
            last_failures = failures
            if attempt < self.repair_attempts:
                convo.append(_assistant(text))
                if repair_message is not None:
                    convo.append(repair_message(text, failures))
                else:
                    convo.append(_user(default_repair_text(failures)))
        first = last_failures[0]
        raise StageError(
            f"stage {self.stage!r} failed check {first.check.value!r} after "
            f"{self.repair_attempts + 1} attempt(s): {first.message}",
            stage=self.stage,
            check=first.check.value,
            attempts=list(self.attempts),
        )


def _url_of(llm: object) -> str | None:
    url = getattr(llm, "url", None)
    return url if isinstance(url, str) else None


def _as_completion(answer: Any, request: Request, latency: float) -> Completion:
    """A backend's answer as a :class:`Completion` (third-party backends may return look-alikes)."""
    if isinstance(answer, Completion):
        return answer
    text = getattr(answer, "text", None)
    if not isinstance(text, str):
        raise LLMBadResponseError(
            f"{request.model}: the backend returned {type(answer).__name__}, not a Completion "
            f"with a text (stage {request.stage!r})",
            model=request.model,
        )

    def number(name: str) -> Any:
        v = getattr(answer, name, None)
        return v if isinstance(v, int | float) and not isinstance(v, bool) else None

    prompt, completion = number("prompt_tokens"), number("completion_tokens")
    return Completion(
        text=text,
        model=str(getattr(answer, "model", None) or request.model),
        prompt_tokens=int(prompt) if prompt is not None else None,
        completion_tokens=int(completion) if completion is not None else None,
        cost=number("cost"),
        latency_s=float(number("latency_s") or latency),
        finish_reason=_opt_str(getattr(answer, "finish_reason", None)),
    )


def _opt_str(v: Any) -> str | None:
    return None if v is None else str(v)


def default_repair_text(failures: Sequence[CheckFailure]) -> str:
    """The default repair request: the problems, one per line, and what to do."""
    lines = ["Your answer has the following problems:"]
    lines += [f"- [{f.check.value}] {f.message}" for f in failures]
    lines.append("Please correct them and answer again with the complete corrected output only.")
    return "\n".join(lines)


def _diag_text(e: InputError) -> str:
    if not e.diagnostics:
        return str(e)
    return "\n".join(d.format(snippet=True) for d in e.diagnostics[:20])


def _assistant(text: str) -> Message:
    return Message(role="assistant", content=text)


def _user(text: str) -> Message:
    return Message(role="user", content=text)


def check_stage(stage: Stage) -> StageSpec:
    """Conformance check for third-party stages (like scikit-learn's ``check_estimator``).

    Checks that the stage has a name, that ``run`` takes ``ctx`` and
    keyword-only inputs, that its return annotation is a dataclass of
    outputs, that :meth:`Stage.get_params` round-trips the constructor, and
    that the stage is picklable.  Returns the spec; raises
    :class:`~delta.errors.PipelineError` describing the first violation.
    """
    import pickle

    cls = type(stage)
    if not isinstance(stage, Stage):
        raise PipelineError(f"{cls.__name__} is not a delta.stages.Stage subclass")
    if not isinstance(cls.name, str) or not cls.name or cls.name == "stage":
        raise PipelineError(f"{cls.__name__} must set a class attribute `name`")
    sig = inspect.signature(cls.run)
    params = list(sig.parameters.values())
    if len(params) < 2 or params[1].name != "ctx":
        raise PipelineError(f"{cls.__name__}.run must be run(self, ctx, *, inputs...)")
    for p in params[2:]:
        if p.kind is not inspect.Parameter.KEYWORD_ONLY:
            raise PipelineError(
                f"{cls.__name__}.run: input {p.name!r} must be keyword-only (put it after *)"
            )
    spec = cls.spec()
    if not spec.outputs:
        raise PipelineError(
            f"{cls.__name__}.run must be annotated to return a dataclass of its outputs"
        )
    init_params = [
        n
        for n, p in inspect.signature(cls.__init__).parameters.items()
        if n != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)
    ]
    unstored = [n for n in init_params if not hasattr(stage, n)]
    if unstored:
        raise PipelineError(
            f"{cls.__name__}: constructor parameters must be stored unchanged as attributes "
            f"of the same name (missing: {', '.join(unstored)})"
        )
    try:
        clone = cls(**stage.get_params())
    except TypeError as e:
        raise PipelineError(
            f"{cls.__name__}: constructor parameters must be stored unchanged as attributes "
            f"of the same name ({e})"
        ) from None
    if clone.get_params().keys() != stage.get_params().keys():
        raise PipelineError(f"{cls.__name__}: get_params() does not round-trip")
    try:
        pickle.dumps(stage)
    except Exception as e:
        raise PipelineError(f"{cls.__name__} is not picklable: {e}") from None
    return spec
