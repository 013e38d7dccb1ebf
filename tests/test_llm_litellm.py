"""LiteLLMBackend against litellm's own ``mock_response`` (never the network)."""

from __future__ import annotations

import os
import random
import sys
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from delta.errors import LLMConfigurationError, LLMRateLimitError, LLMServiceError
from delta.llm import LiteLLMBackend, Message, ReplayBackend

HI = [Message("system", "Be brief."), Message("user", "Say hi")]

# litellm warns about its own pydantic models on import; not ours to fix
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def litellm() -> Any:
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    return pytest.importorskip("litellm")


@pytest.fixture
def scripted_mocks(litellm: Any, monkeypatch: pytest.MonkeyPatch) -> Callable[[list[Any]], None]:
    """Make successive ``litellm.completion`` calls use successive ``mock_response`` values."""
    real = litellm.completion

    def install(mocks: list[Any]) -> None:
        it: Iterator[Any] = iter(mocks)

        def completion(**kwargs: Any) -> Any:
            assert kwargs["max_retries"] == 0  # no hidden SDK retries
            return real(**{**kwargs, "mock_response": next(it)})

        monkeypatch.setattr(litellm, "completion", completion)

    return install


def _rate_limit(litellm: Any) -> Any:
    return litellm.RateLimitError("slow down", llm_provider="openai", model="gpt-4o-mini")


def test_mock_response_gives_a_full_completion(litellm: Any) -> None:
    llm = LiteLLMBackend("gpt-4o-mini", mock_response="hello there", temperature=0)
    out = llm.complete(HI, stage="domain", max_tokens=20, seed=1)
    assert out.text == "hello there"
    assert out.model.startswith("gpt-4o-mini")
    assert out.finish_reason == "stop"
    assert out.prompt_tokens is not None and out.prompt_tokens > 0
    assert out.completion_tokens is not None and out.completion_tokens > 0
    assert out.cost is not None and out.cost > 0
    assert out.latency_s > 0 and not out.cached
    rec = llm.calls[0]
    assert (rec.stage, rec.text, rec.cost) == ("domain", "hello there", out.cost)
    assert os.environ["LITELLM_LOCAL_MODEL_COST_MAP"]


def test_unknown_price_is_none(litellm: Any) -> None:
    llm = LiteLLMBackend("openai/delta-no-such-model", mock_response="x")
    assert llm.complete(HI).cost is None


def test_rate_limit_is_retried_with_backoff_then_succeeds(
    litellm: Any, scripted_mocks: Callable[[list[Any]], None]
) -> None:
    scripted_mocks([_rate_limit(litellm), "litellm.InternalServerError", "finally"])
    sleeps: list[float] = []
    llm = LiteLLMBackend("gpt-4o-mini", backoff=0.5, jitter=0.0, sleep=sleeps.append)
    assert llm.complete(HI, stage="problem").text == "finally"
    assert sleeps == [0.5, 1.0]
    assert len(llm.calls) == 1


def test_jitter_and_cap(litellm: Any, scripted_mocks: Callable[[list[Any]], None]) -> None:
    scripted_mocks([_rate_limit(litellm)] * 4 + ["ok"])
    sleeps: list[float] = []
    llm = LiteLLMBackend(
        "gpt-4o-mini",
        backoff=1.0,
        max_backoff=3.0,
        jitter=0.5,
        sleep=sleeps.append,
        rng=random.Random(0),
    )
    llm.complete(HI)
    bases = [1.0, 2.0, 3.0, 3.0]
    assert all(b <= s <= 1.5 * b for b, s in zip(bases, sleeps, strict=True))
    assert sleeps != bases


def test_retries_exhausted_raise_llm_service_error(
    litellm: Any, scripted_mocks: Callable[[list[Any]], None]
) -> None:
    timeout = litellm.Timeout("too slow", model="gpt-4o-mini", llm_provider="openai")
    scripted_mocks([_rate_limit(litellm), timeout, _rate_limit(litellm)])
    sleeps: list[float] = []
    llm = LiteLLMBackend("gpt-4o-mini", max_retries=2, sleep=sleeps.append)
    with pytest.raises(LLMServiceError) as info:
        llm.complete(HI, stage="decomposition")
    err = info.value
    assert err.attempts == 3 and err.cause_type == "RateLimitError" and err.model == "gpt-4o-mini"
    assert "decomposition" in str(err) and "after 3 requests" in str(err)
    assert isinstance(err, LLMRateLimitError)
    assert len(sleeps) == 2
    assert llm.calls == []


@pytest.mark.parametrize(
    ("mock", "needle"),
    [
        ("auth", "authentication failed .*not retried; set OPENAI_API_KEY"),
        ("litellm.ContextWindowExceededError", "context window .*not retried"),
        (ValueError("boom"), "server error"),
    ],
)
def test_errors_that_are_not_retried(litellm: Any, mock: Any, needle: str) -> None:
    if mock == "auth":
        mock = litellm.AuthenticationError("bad key", llm_provider="openai", model="gpt-4o-mini")
    sleeps: list[float] = []
    llm = LiteLLMBackend("gpt-4o-mini", max_retries=1, sleep=sleeps.append, mock_response=mock)
    with pytest.raises(LLMServiceError, match=needle) as info:
        llm.complete(HI)
    # litellm turns a plain exception into a 500, which *is* retried
    assert len(sleeps) == (1 if isinstance(mock, ValueError) else 0)
    assert info.value.__cause__ is not None


def test_missing_litellm_is_a_configuration_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "litellm", None)
    with pytest.raises(LLMConfigurationError, match="pip install litellm"):
        LiteLLMBackend("gpt-4o-mini").complete(HI)


def test_cost_map_env_is_set_unless_the_user_chose(
    litellm: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("LITELLM_LOCAL_MODEL_COST_MAP")
    LiteLLMBackend("gpt-4o-mini", mock_response="x").complete(HI)
    assert os.environ["LITELLM_LOCAL_MODEL_COST_MAP"] == "True"
    monkeypatch.setenv("LITELLM_LOCAL_MODEL_COST_MAP", "False")
    LiteLLMBackend("gpt-4o-mini", mock_response="x").complete(HI)
    assert os.environ["LITELLM_LOCAL_MODEL_COST_MAP"] == "False"


def test_bad_configuration() -> None:
    with pytest.raises(LLMConfigurationError):
        LiteLLMBackend("")
    with pytest.raises(LLMConfigurationError):
        LiteLLMBackend("gpt-4o-mini", max_retries=-1)


def test_replay_of_a_litellm_recording(litellm: Any, tmp_path: Any) -> None:
    llm = LiteLLMBackend("gpt-4o-mini", mock_response="recorded", temperature=0)
    ReplayBackend(tmp_path, inner=llm, mode="record").complete(HI, stage="domain")
    offline = LiteLLMBackend("gpt-4o-mini", temperature=0)  # never called: no mock, no key
    out = ReplayBackend(tmp_path, inner=offline, mode="replay").complete(HI, stage="domain")
    assert out.text == "recorded" and out.cached and out.cost is not None


# -- back-off: the cap holds after the jitter, and Retry-After is read robustly ---------------


class _MaxRandom(random.Random):
    """The largest jitter there is."""

    def random(self) -> float:
        return 0.999999


class _Headers(Exception):
    def __init__(self, headers: Any) -> None:
        super().__init__("rate limited")
        self.headers = headers


def _waits(exc: BaseException, **kwargs: Any) -> tuple[float, str | None]:
    llm = LiteLLMBackend("openai/tiny", rng=_MaxRandom(), **kwargs)
    return llm._wait(0, exc, None)


def test_no_wait_exceeds_max_backoff_even_with_jitter() -> None:
    # the server asks for exactly the longest wait: the jitter must not push past it
    wait, why_not = _waits(_Headers({"Retry-After": "30"}), max_backoff=30.0, jitter=0.25)
    assert why_not is None and wait == 30.0
    llm = LiteLLMBackend("openai/tiny", rng=_MaxRandom(), backoff=1.0, max_backoff=3.0, jitter=0.5)
    waits = [llm._wait(n, _Headers({}), None)[0] for n in range(6)]
    assert max(waits) <= 3.0 and waits[0] > 1.0  # jittered, and capped after the jitter


@pytest.mark.parametrize(
    ("headers", "seconds"),
    [
        ({"Retry-After": "7"}, 7.0),  # a plain dict, in title case
        ({"RETRY-AFTER": "7"}, 7.0),
        ({"retry-after": "7, 7"}, 7.0),  # a repeated header, joined by the HTTP client
        ({"retry-after": "3, 9"}, 9.0),  # never earlier than any of them
        ({"retry-after-ms": "garbage", "Retry-After": "7"}, 7.0),  # a bad ms hides nothing
        ({"retry-after-ms": "nan", "retry-after": "7"}, 7.0),
        ({"retry-after-ms": "2500", "retry-after": "7"}, 2.5),
        ({"retry-after": "soon"}, None),
    ],
)
def test_retry_after_headers_are_read_case_insensitively_and_each_on_its_own(
    headers: dict[str, str], seconds: float | None
) -> None:
    from delta.llm.litellm_backend import _retry_after

    assert _retry_after(_Headers(headers)) == seconds
    # and with httpx's own header class, which joins repeated headers with ", "
    httpx = pytest.importorskip("httpx")
    assert _retry_after(_Headers(httpx.Headers(list(headers.items())))) == seconds


def test_a_retry_after_date_is_read() -> None:
    import email.utils
    import time

    from delta.llm.litellm_backend import _retry_after

    when = email.utils.formatdate(time.time() + 3600, usegmt=True)
    seconds = _retry_after(_Headers({"Retry-After": when}))
    assert seconds is not None and 3000 < seconds <= 3600  # generous: the clock moves on
