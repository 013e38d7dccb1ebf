"""ReplayBackend: record to JSONL, replay offline, misses, and the auto mode."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest

from delta.errors import InputError, LLMConfigurationError, ReplayMissError
from delta.llm import RECORD_FILE, LLMWarning, Message, ReplayBackend, ScriptedBackend

HI = [Message("user", "Say hi")]


def test_record_then_replay_without_the_inner_backend(tmp_path: Path) -> None:
    inner = ScriptedBackend(["a", "b", "c"], model="gpt-test")
    rec = ReplayBackend(tmp_path, inner=inner, mode="record")
    assert rec.file == tmp_path / RECORD_FILE
    assert rec.complete(HI, stage="domain", temperature=0, api_key="sk-secret").text == "a"
    assert rec.complete(HI, stage="domain", trial=1, temperature=0.7).text == "b"
    assert rec.complete([Message("user", "other")], stage="problem").text == "c"
    lines = rec.file.read_text().splitlines()
    assert len(lines) == 3  # one line per call, written at once
    first = json.loads(lines[0])
    assert first["stage"] == "domain" and first["call"] == 1 and first["version"] == 2
    assert first["options"] == {"temperature": 0}
    assert first["response"] == "a" and first["error"] is None
    assert "sk-secret" not in rec.file.read_text()
    assert first["key"] == rec.calls[0].key

    replay = ReplayBackend(tmp_path, mode="replay")
    assert replay.model == "gpt-test"  # the only model in the recording
    out = replay.complete(HI, stage="domain", temperature=0)
    assert out.text == "a" and out.cached
    assert replay.complete(HI, stage="domain", trial=1, temperature=0.7).text == "b"
    assert replay.complete([Message("user", "other")], stage="problem").text == "c"
    assert replay.calls[0].cached and replay.calls[0].prompt_tokens == inner.calls[0].prompt_tokens


def test_replay_miss_names_stage_and_key(tmp_path: Path) -> None:
    inner = ScriptedBackend(["a"])
    ReplayBackend(tmp_path / "run", inner=inner, mode="record").complete(HI, stage="domain")
    replay = ReplayBackend(tmp_path / "run", mode="replay")
    with pytest.raises(ReplayMissError) as info:
        replay.complete(HI, stage="domain", trial=3)
    err = info.value
    assert err.stage == "domain"
    assert err.key == replay.request(HI, stage="domain", trial=3).key
    assert err.key is not None and err.key[:16] in str(err)
    assert "call 1 (stage 'domain'" in str(err) and "is not in the recording" in str(err)
    assert err.call == 1
    with pytest.raises(ReplayMissError, match=r"call 2 .*the prompt differs: message 1") as info:
        replay.complete([Message("user", "changed")], stage="domain")
    assert "recorded 'Say hi', now 'changed'" in str(info.value)


def test_repeated_requests_replay_in_order_then_miss(tmp_path: Path) -> None:
    f = tmp_path / "calls.jsonl"
    rec = ReplayBackend(f, inner=ScriptedBackend(["first", "second"]), mode="record")
    assert [rec.complete(HI, stage="domain").text for _ in range(2)] == ["first", "second"]
    replay = ReplayBackend(f, mode="replay")
    assert [replay.complete(HI, stage="domain").text for _ in range(2)] == ["first", "second"]
    # a third occurrence was never recorded: a miss naming the stage and the call, not a
    # silent repeat of the last answer
    with pytest.raises(ReplayMissError) as info:
        replay.complete(HI, stage="domain")
    err = info.value
    assert (err.stage, err.call) == ("domain", 3)
    assert "call 3 (stage 'domain'" in str(err) and "holds 2 time(s)" in str(err)
    assert replay.unused() == []
    # the old behaviour, asked for explicitly
    repeat = ReplayBackend(f, mode="replay", repeat_last=True)
    texts = [repeat.complete(HI, stage="domain").text for _ in range(3)]
    assert texts == ["first", "second", "second"]


def test_recorded_calls_a_replay_did_not_use_are_reported(tmp_path: Path) -> None:
    f = tmp_path / "calls.jsonl"
    inner = ScriptedBackend(["a", "b", "c"])
    rec = ReplayBackend(f, inner=inner, mode="record")
    rec.complete(HI, stage="domain")
    rec.complete([Message("user", "more")], stage="problem")
    rec.complete([Message("user", "more")], stage="problem")
    replay = ReplayBackend(f, mode="replay")
    assert replay.complete(HI, stage="domain").text == "a"
    left = replay.unused()
    assert [(r.stage, r.text, r.call) for r in left] == [("problem", "b", 2), ("problem", "c", 3)]
    with pytest.warns(LLMWarning, match=r"2 recorded LLM call\(s\) .* not used .*problem"):
        assert replay.warn_unused() == 2
    replay.complete([Message("user", "more")], stage="problem")
    replay.complete([Message("user", "more")], stage="problem")
    assert replay.unused() == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing left: no warning
        assert replay.warn_unused() == 0


def test_auto_mode_replays_known_and_records_new(tmp_path: Path) -> None:
    f = tmp_path / "calls.jsonl"
    inner = ScriptedBackend(["fresh-1", "fresh-2"], model="m")
    auto = ReplayBackend(f, inner=inner, mode="auto")
    assert auto.complete(HI, stage="s").text == "fresh-1"
    again = ReplayBackend(f, inner=inner, mode="auto")
    assert again.complete(HI, stage="s").text == "fresh-1"  # replayed, inner not called
    assert len(inner.calls) == 1
    assert again.complete(HI, stage="s").text == "fresh-2"  # a second occurrence is new
    assert len(inner.calls) == 2
    assert again.recorded == 2
    assert len(f.read_text().splitlines()) == 2


def test_inner_defaults_are_part_of_the_key(tmp_path: Path) -> None:
    inner = ScriptedBackend(["x"], model="m")
    inner.defaults["temperature"] = 0.0
    ReplayBackend(tmp_path, inner=inner, mode="record").complete(HI)
    with pytest.raises(ReplayMissError):
        ReplayBackend(tmp_path, mode="replay").complete(HI)
    same = ReplayBackend(tmp_path, mode="replay", defaults={"temperature": 0.0})
    assert same.complete(HI).text == "x"


def test_configuration_errors(tmp_path: Path) -> None:
    with pytest.raises(LLMConfigurationError, match="inner"):
        ReplayBackend(tmp_path, mode="record")
    with pytest.raises(LLMConfigurationError, match="does not exist"):
        ReplayBackend(tmp_path / "missing.jsonl", mode="replay")
    with pytest.raises(LLMConfigurationError, match="unknown replay mode"):
        ReplayBackend(tmp_path, inner=ScriptedBackend([]), mode="bogus")  # type: ignore[arg-type]
    f = tmp_path / "two.jsonl"
    ReplayBackend(f, inner=ScriptedBackend(["a"], model="m1"), mode="record").complete(HI)
    ReplayBackend(f, inner=ScriptedBackend(["b"], model="m2"), mode="record").complete(HI)
    with pytest.raises(LLMConfigurationError, match="several models"):
        ReplayBackend(f, mode="replay")
    assert ReplayBackend(f, mode="replay", model="m2").complete(HI).text == "b"


def test_corrupt_recordings(tmp_path: Path) -> None:
    f = tmp_path / "calls.jsonl"
    ReplayBackend(f, inner=ScriptedBackend(["a", "b"]), mode="record").complete(HI)
    good = f.read_text()
    f.write_text(good + '{"key": "trunc')  # cut short by a crash: ignored
    assert ReplayBackend(f, mode="replay").complete(HI).text == "a"
    f.write_text("not json\n" + good)
    with pytest.raises(InputError) as info:
        ReplayBackend(f, mode="replay")
    assert info.value.line == 1 and info.value.file == str(f)
