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
