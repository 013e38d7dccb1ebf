"""Records of the LLM layer, ScriptedBackend and RecordingBackend."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pytest

from delta.errors import LLMError, LLMServiceError
from delta.llm import (
    BaseBackend,
    CallRecord,
    Completion,
    LLMBackend,
    Message,
    RecordingBackend,
    Request,
    ScriptedBackend,
    as_messages,
)

HI = [Message("system", "Be brief."), Message("user", "Say hi")]


def test_message_checks_role_and_content() -> None:
    assert Message("user", "x").to_dict() == {"role": "user", "content": "x"}
    with pytest.raises(LLMError, match="role"):
        Message("robot", "x")  # type: ignore[arg-type]
    with pytest.raises(LLMError, match="string"):
        Message("user", 3)  # type: ignore[arg-type]
    assert as_messages([{"role": "user", "content": "a"}]) == (Message("user", "a"),)
    with pytest.raises(LLMError, match="message 0"):
        as_messages(["hello"])  # type: ignore[list-item]


def test_request_key_is_stable_and_ignores_transport_options() -> None:
    a = Request("m", tuple(HI), {"temperature": 0.0, "seed": 1}, "domain", 0, 0)
    b = Request("m", tuple(HI), {"seed": 1, "temperature": 0.0, "api_key": "sk-secret"}, "domain")
    assert a.key == b.key
    assert len(a.key) == 64
    assert "sk-secret" not in str(b.to_dict())
    # everything that shapes the answer changes the key
    variants = [
        Request("other", tuple(HI), a.options, "domain"),
        Request("m", tuple(HI[:1]), a.options, "domain"),
        Request("m", tuple(HI), {"temperature": 0.7, "seed": 1}, "domain"),
        Request("m", tuple(HI), a.options, "problem"),
        Request("m", tuple(HI), a.options, "domain", trial=1),
        Request("m", tuple(HI), a.options, "domain", attempt=1),
    ]
    assert len({a.key, *(v.key for v in variants)}) == 7


def test_scripted_list_answers_in_order_and_logs_calls() -> None:
    llm = ScriptedBackend(["one", "two"])
    assert isinstance(llm, LLMBackend)
    first = llm.complete(HI, stage="domain", temperature=0)
    second = llm.complete(HI, stage="problem", trial=2, attempt=1)
    assert (first.text, second.text) == ("one", "two")
    assert first.model == "scripted" and first.cost == 0.0 and first.finish_reason == "stop"
    assert first.prompt_tokens and first.prompt_tokens > 0
    assert [c.stage for c in llm.calls] == ["domain", "problem"]
    rec = llm.calls[1]
    assert isinstance(rec, CallRecord)
    assert (rec.trial, rec.attempt, rec.text, rec.messages) == (2, 1, "two", tuple(HI))
    assert rec.key == llm.request(HI, stage="problem", trial=2, attempt=1).key
    assert rec.to_dict()["messages"][1] == {"role": "user", "content": "Say hi"}
    assert llm.remaining == 0
    with pytest.raises(LLMError, match="'decomposition'"):
        llm.complete(HI, stage="decomposition")


def test_scripted_by_stage() -> None:
    llm = ScriptedBackend({"domain": ["d1", "d2"], "problem": "p", "*": ["x"]})
    assert llm.complete(HI, stage="domain").text == "d1"
    assert llm.complete(HI, stage="problem").text == "p"
    assert llm.complete(HI, stage="problem").text == "p"
    assert llm.complete(HI, stage="domain").text == "d2"
    assert llm.complete(HI, stage="pruning").text == "x"
    with pytest.raises(LLMError, match="ran out of answers for stage 'domain'"):
        llm.complete(HI, stage="domain")
    strict = ScriptedBackend({"domain": "d"})
    with pytest.raises(LLMError, match=r"no answers for stage 'problem'.*domain"):
        strict.complete(HI, stage="problem")


def test_scripted_callable_and_exceptions() -> None:
    seen: list[tuple[str | None, int]] = []

    def fn(messages: Sequence[Message], stage: str | None, attempt: int) -> str:
        seen.append((stage, attempt))
        return f"{stage}:{attempt}:{messages[-1].content}"

    llm = ScriptedBackend(fn)
    assert llm.complete(HI, stage="goal", attempt=3).text == "goal:3:Say hi"
    assert seen == [("goal", 3)]
    failing = ScriptedBackend([LLMServiceError("rate limited", model="m"), "ok"])
    with pytest.raises(LLMServiceError, match="rate limited"):
        failing.complete(HI)
    assert failing.complete(HI).text == "ok"
    assert len(failing.calls) == 1  # a failed call is not logged as answered
    with pytest.raises(LLMError, match="single string"):
        ScriptedBackend("just one")  # type: ignore[arg-type]


def test_no_messages_is_an_error() -> None:
    with pytest.raises(LLMError, match="no messages"):
        ScriptedBackend(["x"]).complete([], stage="domain")


def test_defaults_merge_under_call_options() -> None:
    class Echo(BaseBackend):
        def _complete(self, request: Request) -> Completion:
            return Completion(repr(sorted(request.options.items())), self.model)

    llm = Echo("echo", {"temperature": 0, "seed": 7})
    assert llm.complete(HI, temperature=0.5).text == "[('seed', 7), ('temperature', 0.5)]"
    assert llm.calls[0].latency_s > 0


def test_recording_backend_wraps_a_protocol_only_backend() -> None:
    class Plain:
        model = "plain"

        def complete(self, messages: Sequence[Message], **kw: Any) -> Completion:
            return Completion(f"{kw['stage']}/{kw.get('temperature')}", "plain-1", 3, 4, None)

    rec = RecordingBackend(Plain())
    out = rec.complete(HI, stage="domain", temperature=0.2)
    assert out.text == "domain/0.2"
    assert rec.model == "plain"
    assert rec.calls[0].model == "plain" and rec.calls[0].response_model == "plain-1"
    assert (rec.calls[0].prompt_tokens, rec.calls[0].cost) == (3, None)


def test_completion_dict_round_trip() -> None:
    c = Completion("t", "m", 1, 2, None, 0.5, "length", True)
    assert Completion.from_dict({**c.to_dict(), "extra": 1}) == c
