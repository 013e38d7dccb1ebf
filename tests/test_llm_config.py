"""LLMConfig, Deadline, the error classification and the transcript format (no server)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from delta import errors
from delta.errors import (
    InputError,
    LLMAuthenticationError,
    LLMConfigurationError,
    LLMRateLimitError,
    LLMServiceError,
)
from delta.llm import (
    CallRecord,
    Deadline,
    LiteLLMBackend,
    LLMConfig,
    Message,
    ReplayBackend,
    ScriptedBackend,
    Transcript,
    classify,
    read_transcript,
)

HI = [Message("user", "Say hi")]


def test_config_builds_the_backend_with_every_setting() -> None:
    config = LLMConfig(
        "openai/qwen",
        api_base="http://localhost:8000/v1",
        api_key_env="VLLM_KEY",
        temperature=0.2,
        max_tokens=500,
        timeout=7.5,
        max_retries=1,
        deadline=60.0,
    )
    llm = config.backend()
    assert (llm.model, llm.url, llm.api_key_env) == ("openai/qwen", config.api_base, "VLLM_KEY")
    assert (llm.timeout, llm.max_retries) == (7.5, 1)
    assert llm.defaults == {"temperature": 0.2, "max_tokens": 500} == config.options
    # the deadline is kept as seconds and started per run, not when the backend is built
    assert llm.deadline_seconds == 60.0 and llm.deadline is None
    started = llm.start_run()
    assert started is not None and started.seconds == 60.0 and llm.deadline is started
    assert LLMConfig("m").options == {} and LLMConfig("m").backend().deadline is None
    assert LLMConfig("m").backend().start_run() is None
    shared = Deadline(30.0)
    factory = config.factory(deadline=shared)
    first, second = factory(), factory("trial", "instance")
    assert first is not second and first.deadline is shared and second.deadline is shared


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"temperature": 2.5}, "temperature must be between 0 and 2"),
        ({"max_tokens": 0}, "max_tokens must be >= 1"),
        ({"timeout": 0.0}, "timeout must be > 0"),
        ({"max_retries": -1}, "max_retries must be >= 0"),
        ({"deadline": -1.0}, "deadline must be > 0"),
        ({"api_base": "localhost:8000"}, "api_base must be an http(s) URL"),
        ({"api_key_env": " "}, "api_key_env must name"),
        # the wrong type is a configuration error too, never a bare TypeError
        ({"timeout": "60"}, "timeout must be > 0 seconds (a number), not str '60'"),
        ({"max_tokens": "100"}, "max_tokens must be >= 1 (an integer), not '100'"),
        ({"max_tokens": 1.5}, "max_tokens must be >= 1 (an integer)"),
        ({"max_retries": 2.0}, "max_retries must be >= 0 (an integer)"),
        ({"temperature": "0"}, "temperature must be between 0 and 2"),
        ({"api_base": 5}, "api_base must be an http(s) URL, not 5"),
        ({"api_key_env": 7}, "api_key_env must name"),
        ({"deadline": "60"}, "deadline must be > 0 seconds (a number)"),
        ({"backoff": "1"}, "backoff must be >= 0 seconds (a number)"),
        # every wait is finite, and short enough for threading's time-outs
        ({"timeout": float("inf")}, "timeout must be > 0 seconds (a finite number)"),
        ({"timeout": 1e12}, "timeout must be at most"),
        ({"max_backoff": float("inf")}, "max_backoff must be >= 0 seconds (a finite number)"),
        ({"max_backoff": 1e12}, "max_backoff must be at most"),
        ({"deadline": float("nan")}, "deadline must be > 0 seconds (a finite number)"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict[str, Any], needle: str) -> None:
    with pytest.raises(LLMConfigurationError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        LLMConfig("openai/gpt-4o", **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"timeout": float("inf")}, "timeout must be > 0 seconds (a finite number)"),
        ({"timeout": None}, "timeout must be > 0 seconds (a number), not NoneType"),
        ({"timeout": 1e12}, "timeout must be at most"),
        ({"timeout": "60"}, "timeout must be > 0 seconds (a number)"),
        ({"max_backoff": 1e12}, "max_backoff must be at most"),
        ({"jitter": float("nan")}, "jitter must be >= 0 (a finite fraction of each wait)"),
        ({"max_retries": "2"}, "max_retries must be >= 0 (an integer)"),
        ({"deadline": float("inf")}, "deadline must be > 0 seconds (a finite number)"),
        ({"api_base": 5}, "api_base must be a URL string, not int"),
    ],
)
def test_the_backend_rejects_bad_values(kwargs: dict[str, Any], needle: str) -> None:
    with pytest.raises(LLMConfigurationError) as info:
        LiteLLMBackend("openai/tiny", **kwargs)
    assert needle in str(info.value)


def test_a_call_without_a_per_request_bound_is_refused_before_any_request() -> None:
    llm = LiteLLMBackend("openai/tiny", api_base="http://127.0.0.1:9/v1")
    for bad in (None, float("inf"), 1e12):
        with pytest.raises(LLMConfigurationError, match="timeout must be"):
            llm.complete(HI, timeout=bad)
    assert llm.calls == []


def test_a_deadline_of_the_wrong_type_is_a_configuration_error() -> None:
    with pytest.raises(LLMConfigurationError, match="a number of seconds, not str"):
        Deadline("60")  # type: ignore[arg-type]
    with pytest.raises(LLMConfigurationError, match="> 0 seconds"):
        Deadline(float("nan"))


def test_the_backend_deadline_starts_per_run_not_when_built() -> None:
    now = [0.0]
    llm = LiteLLMBackend(
        "openai/tiny", api_base="http://127.0.0.1:9/v1", deadline=60, clock=lambda: now[0]
    )
    assert llm.deadline is None  # nothing started yet
    now[0] = 1000.0  # long after the backend was built
    first = llm.start_run()
    assert first is not None and first.end == 1060.0 and first.remaining() == 60.0
    now[0] = 5000.0  # the next run of the same backend gets its own 60 s
    second = llm.start_run()
    assert second is not None and second is not first and second.end == 5060.0
    assert llm.deadline is second and not second.expired
    # Deadline.for_run (what a pipeline run asks at its start): the earlier of the two
    assert Deadline.for_run(None, llm) is llm.deadline and llm.deadline.end == 5060.0
    short = Deadline(10.0, clock=lambda: now[0])
    assert Deadline.for_run(short, llm) is short
    assert Deadline.for_run(None, ScriptedBackend(["x"])) is None
    # a shared Deadline is kept as it is: start_run does not restart it
    shared = Deadline(30.0, clock=lambda: now[0])
    with_shared = LiteLLMBackend("openai/tiny", deadline=shared, clock=lambda: now[0])
    now[0] = 6000.0
    assert with_shared.start_run() is shared and shared.expired


@pytest.mark.filterwarnings("ignore::UserWarning")  # litellm's pydantic models on import
def test_without_start_run_the_first_call_starts_the_deadline(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("litellm")
    now = [0.0]
    llm = LiteLLMBackend(
        "gpt-4o-mini", deadline=5, clock=lambda: now[0], mock_response="hello", max_retries=0
    )
    now[0] = 100.0  # built long ago: with the old behaviour the deadline had passed
    assert llm.complete(HI).text == "hello"
    assert llm.deadline is not None and llm.deadline.end == 105.0


def test_pipeline_delta_with_a_config_starts_no_deadline_when_built() -> None:
    from delta.pipeline import Pipeline

    pipe = Pipeline.delta(LLMConfig("openai/x", deadline=60.0, api_base="http://h:1/v1"))
    assert isinstance(pipe.llm, LiteLLMBackend)
    assert pipe.llm.deadline is None and pipe.llm.deadline_seconds == 60.0
    first = Deadline.for_run(None, pipe.llm)
    second = Deadline.for_run(None, pipe.llm)
    assert first is not None and second is not None and first is not second
    assert second.end >= first.end and pipe.llm.deadline is second


def test_deadline() -> None:
    now = [100.0]
    d = Deadline(10.0, clock=lambda: now[0])
    assert d.remaining() == 10.0 and not d.expired
    now[0] = 111.0
    assert d.expired and d.remaining() == -1.0
    e = Deadline(5.0, clock=lambda: now[0])
    assert Deadline.earliest(None, d, e) is d and Deadline.earliest(None) is None
    with pytest.raises(LLMConfigurationError):
        Deadline(0)


def test_an_expired_deadline_sends_no_request() -> None:
    now = [0.0]
    llm = LiteLLMBackend(
        "openai/tiny", api_base="http://127.0.0.1:9/v1", deadline=Deadline(1, clock=lambda: now[0])
    )
    now[0] = 2.0
    with pytest.raises(errors.LLMDeadlineError, match="deadline of 1 s was reached after 0"):
        llm.complete(HI)


def test_an_unset_key_variable_fails_without_a_request(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DELTA_NO_SUCH_KEY", raising=False)
    llm = LiteLLMBackend(
        "openai/tiny", api_base="http://127.0.0.1:9/v1", api_key_env="DELTA_NO_SUCH_KEY"
    )
    with pytest.raises(LLMAuthenticationError, match=r"DELTA_NO_SUCH_KEY .* is not set") as info:
        llm.complete(HI)
    assert info.value.attempts == 0


def _chain(outer: BaseException, inner: BaseException) -> BaseException:
    try:
        try:
            raise inner
        except BaseException as e:
            raise outer from e
    except BaseException as e:
        return e


class _Status(Exception):
    def __init__(self, status: int, text: str = "") -> None:
        super().__init__(text)
        self.status_code = status


class InternalServerError(_Status):
    """Named as litellm names it: the name alone says little, the cause says more."""


class LocalProtocolError(Exception):
    """Named as h11 and httpx name it."""


@pytest.mark.parametrize(
    ("exc", "kind"),
    [
        (_Status(401), errors.LLMAuthenticationError),
        (_Status(403), errors.LLMAuthenticationError),
        (_Status(429), errors.LLMRateLimitError),
        (_Status(408), errors.LLMTimeoutError),
        (_Status(503), errors.LLMServerError),
        (_Status(404, "model not found"), errors.LLMRequestError),
        (_Status(400, "maximum context length is 8192 tokens"), errors.LLMContextLengthError),
        (_chain(InternalServerError(500, "Connection error."), ConnectionRefusedError()),
         errors.LLMConnectionError),
        (_chain(InternalServerError(500, "error"), json.JSONDecodeError("Expecting value", "x", 0)),
         errors.LLMBadResponseError),
        (InternalServerError(500, "Missing credentials. Please pass an `api_key`"),
         errors.LLMAuthenticationError),
        (TimeoutError("slow"), errors.LLMTimeoutError),
        # a header the HTTP client refuses to send: not a connection error, not retried
        (_chain(InternalServerError(500, "Connection error."),
                LocalProtocolError("Illegal header value b'Bearer sk-x\\r'")),
         errors.LLMRequestError),
        (_chain(InternalServerError(500, "Connection error."), UnicodeEncodeError(
            "ascii", "\u00e9", 0, 1, "ordinal not in range")), errors.LLMRequestError),
        (ValueError("a bug somewhere"), LLMServiceError),
    ],
)  # fmt: skip
def test_classify(exc: BaseException, kind: type[LLMServiceError]) -> None:
    assert classify(exc) is kind


def test_every_error_class_is_in_the_tree_and_a_service_error() -> None:
    names = [
        "LLMAuthenticationError",
        "LLMRateLimitError",
        "LLMTimeoutError",
        "LLMDeadlineError",
        "LLMConnectionError",
        "LLMServerError",
        "LLMBadResponseError",
        "LLMEmptyAnswerError",
        "LLMContextLengthError",
        "LLMRequestError",
    ]
    for name in names:
        cls = getattr(errors, name)
        assert issubclass(cls, LLMServiceError) and name in errors.__all__
        assert name in (errors.__doc__ or "")
    assert issubclass(errors.LLMDeadlineError, errors.LLMTimeoutError)
    assert issubclass(errors.PipelineWiringError, TypeError)


# -- the transcript --------------------------------------------------------------------------


def test_a_call_record_round_trips_through_its_line(tmp_path: Path) -> None:
    llm = ScriptedBackend(["hello"], model="m")
    llm.complete(HI, stage="domain", trial=2, attempt=1, temperature=0.5, api_key="sk-secret")
    rec = llm.calls[0]
    line = rec.to_dict()
    assert line["options"] == {"temperature": 0.5} and "sk-secret" not in json.dumps(line)
    assert CallRecord.from_dict(json.loads(json.dumps(line))) == rec
    with Transcript(tmp_path) as t:
        t.add(rec)
        t.add(rec)
    back = read_transcript(tmp_path)
    assert [r.call for r in back] == [1, 2] and back[0].text == "hello"


def test_version_1_recordings_are_still_read(tmp_path: Path) -> None:
    req = ScriptedBackend(["x"], model="m").request(HI, stage="domain")
    v1 = {
        "version": 1,
        "key": req.key,
        "recorded_at": "2025-01-01T00:00:00+00:00",
        "request": req.to_dict(),
        "completion": {"text": "old answer", "model": "m", "prompt_tokens": 3},
    }
    (tmp_path / "llm_calls.jsonl").write_text(json.dumps(v1) + "\n")
    replay = ReplayBackend(tmp_path, mode="replay", model="m")
    assert replay.file.name == "llm_calls.jsonl"
    assert replay.complete(HI, stage="domain").text == "old answer"


def test_a_broken_transcript_line_names_file_and_line(tmp_path: Path) -> None:
    f = tmp_path / "transcript.jsonl"
    f.write_text('{"version": 2}\n{"key": 1}\n')
    with pytest.raises(InputError) as info:
        read_transcript(f)
    assert info.value.file == str(f) and info.value.line == 1


def test_from_recording_takes_model_and_options(tmp_path: Path) -> None:
    inner = ScriptedBackend(["a", "b"], model="openai/x")
    rec = ReplayBackend(tmp_path, inner=inner, mode="record")
    rec.complete(HI, stage="s", temperature=0.1)
    rec.complete([Message("user", "more")], stage="s", temperature=0.1)
    replay = ReplayBackend.from_recording(tmp_path)
    assert replay.model == "openai/x" and replay.defaults == {"temperature": 0.1}
    assert [replay.complete(HI, stage="s").text] == ["a"]
    with pytest.raises(LLMConfigurationError, match="does not exist"):
        ReplayBackend.from_recording(tmp_path / "nothing")


def test_a_recorded_failure_is_raised_again_in_replay_and_retried_in_auto(tmp_path: Path) -> None:
    inner = ScriptedBackend(
        [LLMRateLimitError("m at u: rate limited", model="m", attempts=5), "ok"]
    )
    rec = ReplayBackend(tmp_path, inner=inner, mode="record")
    with pytest.raises(LLMRateLimitError):
        rec.complete(HI, stage="s")
    (line,) = (tmp_path / "transcript.jsonl").read_text().splitlines()
    assert json.loads(line)["error"]["type"] == "LLMRateLimitError"
    with pytest.raises(LLMRateLimitError, match="m at u: rate limited") as info:
        ReplayBackend(tmp_path, mode="replay", model="scripted").complete(HI, stage="s")
    assert info.value.attempts == 5
    auto = ReplayBackend(tmp_path, inner=inner, mode="auto")
    assert auto.complete(HI, stage="s").text == "ok"  # a failure is no answer: asked again


def test_urls_and_config_dicts_hide_credentials() -> None:
    from delta.llm._redact import redact_url

    url = "https://user:pw-123456@h.example/v1?api-version=2024&api_key=sk-secret-9&x=1"
    shown = redact_url(url)
    assert "pw-123456" not in shown and "sk-secret-9" not in shown and "user" not in shown
    assert shown.startswith("https://***@h.example/v1?") and "api-version=2024" in shown
    assert "x=1" in shown and "api_key=***" in shown
    config = LLMConfig("openai/x", api_base=url)
    assert "sk-secret-9" not in json.dumps(config.to_dict())
    assert "sk-secret-9" not in repr(config) and "sk-secret-9" not in repr(config.factory())
    assert repr(config).startswith("LLMConfig(model='openai/x', api_base='https://***@")
    llm = config.backend()
    assert "sk-secret-9" not in repr(llm) and "pw-123456" not in str(llm.url)
    assert llm.api_base == url  # the real URL is still what the requests go to


def test_pipeline_delta_takes_a_config() -> None:
    from delta.pipeline import Pipeline

    pipe = Pipeline.delta(LLMConfig("openai/x", temperature=0.1, api_base="http://h:1/v1"))
    assert isinstance(pipe.llm, LiteLLMBackend)
    assert pipe.llm.defaults == {"temperature": 0.1} and pipe.llm.url == "http://h:1/v1"


@pytest.mark.filterwarnings("ignore::UserWarning")  # litellm's pydantic models on import
def test_every_run_of_a_pipeline_gets_the_whole_deadline() -> None:
    pytest.importorskip("litellm")
    from delta.datasets import load
    from delta.pipeline import Pipeline

    now = [0.0]
    llm = LiteLLMBackend(
        "gpt-4o-mini", deadline=60, clock=lambda: now[0], mock_response="x", max_retries=0
    )
    pipe = Pipeline.delta(llm, repair_attempts=0)
    inst = load(scene="ashgrove", task="laundry")
    outcomes = []
    for t in (0.0, 1000.0, 5000.0):  # each run starts long after the last one's deadline
        now[0] = t
        outcomes.append(pipe.run(task=inst).outcome.value)
    # the answer is no PDDL: every run fails parsing it, none on a deadline
    assert outcomes == ["parse_error"] * 3
