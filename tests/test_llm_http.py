"""The LLM layer against a real OpenAI-compatible HTTP server on 127.0.0.1 (never the network).

Every failing endpoint ends ``delta run`` with exit 3 and one line naming the
model and the URL, within the bounds the flags set; the flags reach the
server; a recorded run replays offline, after the server is gone, to the same
outcome and number of calls; a prompt that differs from the recording names
the stage and the call.  Small ``--llm-timeout`` and ``--max-retries`` keep
the wall time short; the only time asserts are generous upper bounds and the
``Retry-After`` wait, measured on the server's own clock.
"""

from __future__ import annotations

import itertools
import json
import os
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

import pytest
from llm_server import (
    CONTEXT_TOO_LONG,
    ECHO_AUTH,
    EMPTY,
    GARBAGE,
    HANG,
    SERVER_ERROR,
    TRICKLE,
    UNAUTHORIZED,
    FakeOpenAI,
    closed_port,
    rate_limited,
)

from delta.cli import main
from delta.datasets import DATA_DIR, load
from delta.errors import LLMAuthenticationError, LLMRateLimitError, LLMTimeoutError
from delta.llm import LiteLLMBackend, LLMConfig, LLMWarning, Message
from delta.llm.litellm_backend import HARD_GRACE_S, SanitizedCause
from delta.pddl.writer import to_pddl

# litellm warns about its own pydantic models on import; not ours to fix
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

KEY_ENV = "DELTA_TEST_LLM_KEY"
KEY = "sk-local-test-0123456789"
TASK = ("--scene", "ashgrove", "--task", "laundry")
LLM_STAGES = [
    "domain_generation",
    "scene_graph_pruning",
    "problem_generation",
    "goal_decomposition",
]


@pytest.fixture(scope="module", autouse=True)
def _litellm() -> Any:
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    return pytest.importorskip("litellm")


@pytest.fixture(autouse=True)
def _key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEY_ENV, KEY)


@pytest.fixture(autouse=True)
def _fresh_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    import delta.datasets

    monkeypatch.setattr(delta.datasets, "_DEFAULT", delta.datasets.Registry())


@pytest.fixture
def server() -> Any:
    with FakeOpenAI() as s:
        yield s


def truth_answers() -> list[str]:
    """The right answers to the four LLM stages of laundry on ashgrove, in call order."""
    inst = load(scene="ashgrove", task="laundry")
    return [
        to_pddl(inst.domain),
        json.dumps(inst.relevant_items),
        to_pddl(inst.problem()),
        json.dumps([{"subgoal": sg.nl, "pddl": sg.pddl} for sg in inst.subgoals]),
    ]


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str, float]:
    t0 = time.monotonic()
    code = main(["run", *argv])
    seconds = time.monotonic() - t0
    out, err = capsys.readouterr()
    return code, out, err, seconds


def llm_flags(url: str, *extra: str, model: str = "openai/tiny") -> list[str]:
    return ["--model", model, "--api-base", url, "--api-key-env", KEY_ENV, *extra]


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("delta: LLM error")]


def transcript(run_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run_dir / "transcript.jsonl").read_text().splitlines()]


# -- failing endpoints ----------------------------------------------------------------------

FAILURES = [
    # (replies, flags, what the one line says, error class, requests the server sees)
    ([HANG], ["--llm-timeout", "1", "--max-retries", "1"], "no answer within 1 s after 2 requests",
     "LLMTimeoutError", 2),
    ([EMPTY], ["--max-retries", "3"], "the model answered nothing", "LLMEmptyAnswerError", 1),
    ([UNAUTHORIZED], ["--max-retries", "3"],
     "authentication failed (HTTP 401) after 1 request, not retried", "LLMAuthenticationError", 1),
    ([rate_limited("1")], ["--max-retries", "1"], "rate limited (HTTP 429) after 2 requests",
     "LLMRateLimitError", 2),
    ([GARBAGE], ["--max-retries", "3"], "the answer is not a chat completion after 1 request",
     "LLMBadResponseError", 1),
    ([CONTEXT_TOO_LONG], ["--max-retries", "3"],
     "longer than the model's context window (HTTP 400) after 1 request, not retried",
     "LLMContextLengthError", 1),
    ([SERVER_ERROR], ["--max-retries", "1"], "server error (HTTP 500) after 2 requests",
     "LLMServerError", 2),
]  # fmt: skip


@pytest.mark.parametrize(
    ("replies", "flags", "needle", "kind", "requests"),
    FAILURES,
    ids=["hang", "empty", "401", "429", "garbage", "context-too-long", "500"],
)
def test_a_failing_endpoint_exits_3_with_one_line_naming_model_and_url(
    server: FakeOpenAI,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    replies: list[Any],
    flags: list[str],
    needle: str,
    kind: str,
    requests: int,
) -> None:
    server.script(*replies)
    out_dir = tmp_path / "run"
    argv = (*TASK, *llm_flags(server.url, *flags), "--out", str(out_dir), "--json")
    code, out, err, seconds = run_cli(capsys, *argv)
    assert code == 3
    (line,) = error_lines(err)
    assert f"openai/tiny at {server.url}" in line and needle in line, line
    assert "domain_generation" in line
    assert len(server.requests) == requests
    assert seconds < 30
    d = json.loads(out)
    assert d["status"] == "llm_error" and d["failed_stage"] == "domain_generation"
    assert d["stages"][0]["llm_calls"] == 1 and d["llm_calls"] == 1
    (call,) = transcript(out_dir)
    assert call["error"]["type"] == kind and call["response"] is None
    assert call["tries"] == requests and call["url"] == server.url
    assert KEY not in (out_dir / "transcript.jsonl").read_text()


def test_a_refused_connection_exits_3_naming_the_url(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"http://127.0.0.1:{closed_port()}/v1"
    argv = (*TASK, *llm_flags(url, "--llm-timeout", "2", "--max-retries", "1"))
    code, out, err, seconds = run_cli(capsys, *argv)
    assert code == 3 and seconds < 30
    (line,) = error_lines(err)
    assert f"openai/tiny at {url}: cannot connect after 2 requests" in line
    assert "[ failed] domain_generation" in out


def test_the_deadline_bounds_a_hanging_request(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    server.script(HANG)
    argv = (*TASK, *llm_flags(server.url, "--llm-timeout", "60", "--deadline", "2"))
    code, _, err, seconds = run_cli(capsys, *argv, "--out", str(tmp_path / "run"))
    assert code == 3 and seconds < 20  # not the 60 s of --llm-timeout
    (line,) = error_lines(err)
    assert f"at {server.url}: the deadline of 2 s was reached after 1 request" in line
    assert len(server.requests) == 1
    (call,) = transcript(tmp_path / "run")
    assert call["error"]["type"] == "LLMDeadlineError"


def test_a_server_that_trickles_bytes_is_abandoned_after_the_timeout(server: FakeOpenAI) -> None:
    # every read gets a byte within the HTTP client's read time-out, so only the hard bound
    # (the time-out plus HARD_GRACE_S) ends the request
    server.script(TRICKLE)
    llm = LiteLLMBackend(
        "openai/tiny", api_base=server.url, api_key_env=KEY_ENV, timeout=1, max_retries=0
    )
    t0 = time.monotonic()
    with pytest.raises(LLMTimeoutError, match="no answer within 1 s after 1 request"):
        llm.complete([Message("user", "Say hi")])
    assert time.monotonic() - t0 < 1 + HARD_GRACE_S + 10


def test_an_unset_key_variable_is_bad_input_before_any_request(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(KEY_ENV)
    code, out, err, _ = run_cli(capsys, *TASK, *llm_flags(server.url))
    assert code == 2 and out == ""
    assert f"--api-key-env {KEY_ENV}: the environment variable {KEY_ENV} is not set" in err
    assert server.requests == []


@pytest.mark.parametrize(
    ("flag", "value", "needle"),
    [
        ("--temperature", "3", "a number from 0 to 2"),
        ("--llm-timeout", "0", "a number of seconds > 0"),
        ("--max-retries", "-1", "0 or more"),
        ("--deadline", "-5", "a number of seconds > 0"),
        ("--llm-timeout", "inf", "a number of seconds > 0"),
        ("--llm-timeout", "1e12", "at most"),  # beyond threading.TIMEOUT_MAX
        ("--api-base", "localhost:8000", "an http:// or https:// URL"),
    ],
)
def test_bad_llm_flags_exit_2(
    capsys: pytest.CaptureFixture[str], flag: str, value: str, needle: str
) -> None:
    code, _, err, _ = run_cli(capsys, *TASK, "--model", "openai/tiny", flag, value)
    assert code == 2 and flag in err and needle in err


# -- the API key never shows ------------------------------------------------------------------


def everything_about(err: BaseException) -> str:
    """Message, repr and the printed traceback of the whole chain (causes and contexts)."""
    parts = [str(err), repr(err), "".join(traceback.format_exception(err))]
    seen: set[int] = set()
    cur: BaseException | None = err
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        parts += [str(cur), repr(cur), repr(cur.args), repr(vars(cur))]
        cur = cur.__cause__ or cur.__context__
    return "\n".join(parts)


def test_a_key_with_a_line_break_is_refused_before_any_request(
    server: FakeOpenAI, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    bad = KEY + "\r"  # a .env file with Windows line endings
    monkeypatch.setenv(KEY_ENV, bad)
    server.script(ECHO_AUTH)
    sleeps: list[float] = []
    llm = LiteLLMBackend(
        "openai/tiny", api_base=server.url, api_key_env=KEY_ENV, max_retries=3, sleep=sleeps.append
    )
    with pytest.raises(LLMAuthenticationError) as info:
        llm.complete([Message("user", "Say hi")], stage="domain")
    err = info.value
    assert server.requests == [] and sleeps == [] and err.attempts == 0  # sent nothing, no retry
    assert f"${KEY_ENV}" in str(err) and "line break" in str(err)
    assert "is the server running" not in str(err)
    text = everything_about(err)
    assert KEY not in text and bad not in text and repr(bad) not in text
    # through a pipeline run: the transcript holds the failure, not the key
    from delta.pipeline import Pipeline

    result = Pipeline.delta(llm).run(task=load(scene="ashgrove", task="laundry"), run_dir=tmp_path)
    assert result.failed_stage == "domain_generation" and server.requests == []
    assert KEY not in (tmp_path / "transcript.jsonl").read_text()
    assert "LLMAuthenticationError" in (tmp_path / "transcript.jsonl").read_text()


def test_a_key_with_a_line_break_is_bad_input_for_the_cli(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(KEY_ENV, KEY + "\r")
    code, out, err, _ = run_cli(capsys, *TASK, *llm_flags(server.url))
    assert code == 2 and out == "" and f"--api-key-env {KEY_ENV}" in err and "line break" in err
    assert KEY not in err and "Traceback" not in err and server.requests == []


def test_a_provider_that_echoes_the_key_never_shows_it(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    server.script(ECHO_AUTH)
    llm = LiteLLMBackend("openai/tiny", api_base=server.url, api_key_env=KEY_ENV, max_retries=2)
    with pytest.raises(LLMAuthenticationError) as info:
        llm.complete([Message("user", "Say hi")])
    (seen,) = server.requests
    headers = {k.lower(): v for k, v in seen.headers.items()}
    assert KEY in headers["authorization"]  # the server did get it, and echoed it
    err = info.value
    assert "Incorrect API key provided: Bearer ***" in str(err)
    assert isinstance(err.__cause__, SanitizedCause) and err.__context__ is None
    assert KEY not in everything_about(err)
    # and through delta run: the error line, the JSON summary and the transcript
    out_dir = tmp_path / "run"
    code, out, err_text, _ = run_cli(
        capsys, *TASK, *llm_flags(server.url), "--out", str(out_dir), "--json"
    )
    assert code == 3 and "Bearer ***" in err_text
    assert KEY not in out + err_text
    for f in out_dir.rglob("*"):
        if f.is_file():
            assert KEY not in f.read_text(errors="replace"), f


def test_credentials_in_the_url_never_show(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    server.script(UNAUTHORIZED)
    url = server.url.replace("http://", "http://user:pw-secret-1@")
    out_dir = tmp_path / "run"
    code, out, err, _ = run_cli(capsys, *TASK, *llm_flags(url), "--out", str(out_dir), "--json")
    assert code == 3 and len(server.requests) == 1
    (line,) = error_lines(err)
    assert "at http://***@127.0.0.1:" in line
    assert "pw-secret-1" not in out + err
    (call,) = transcript(out_dir)
    assert call["url"].startswith("http://***@127.0.0.1:")
    for f in out_dir.rglob("*"):
        if f.is_file():
            assert "pw-secret-1" not in f.read_text(errors="replace"), f
    assert "pw-secret-1" not in json.dumps(LLMConfig("openai/tiny", api_base=url).to_dict())


# -- retries ---------------------------------------------------------------------------------


def test_retry_after_is_honoured(server: FakeOpenAI) -> None:
    server.script(rate_limited("1"), rate_limited("1"), "hello")
    llm = LiteLLMBackend(
        "openai/tiny",
        api_base=server.url,
        api_key_env=KEY_ENV,
        backoff=0.01,  # far shorter than Retry-After: only the header explains the waits
        jitter=0.0,
        max_retries=3,
        timeout=10,
    )
    out = llm.complete([Message("user", "Say hi")], stage="domain")
    assert out.text == "hello" and out.tries == 3
    at = [r.at for r in server.requests]
    assert len(at) == 3
    gaps = [b - a for a, b in itertools.pairwise(at)]
    assert all(0.95 <= g < 10 for g in gaps), gaps


def test_a_retry_after_beyond_the_longest_wait_is_not_waited_for(server: FakeOpenAI) -> None:
    server.script(rate_limited("120"))
    llm = LiteLLMBackend(
        "openai/tiny", api_base=server.url, api_key_env=KEY_ENV, max_retries=3, max_backoff=30
    )
    t0 = time.monotonic()
    with pytest.raises(LLMRateLimitError, match="asks to wait 120 s") as info:
        llm.complete([Message("user", "Say hi")])
    assert time.monotonic() - t0 < 30 and len(server.requests) == 1
    assert info.value.url == server.url and info.value.status == 429


# -- success, the flags on the wire, tokens and cost, record and replay ------------------------


def test_record_then_replay_offline(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    server.script(*truth_answers())
    rec = tmp_path / "rec"
    scene = tmp_path / "ashgrove.json"  # the built-in house, as a file the test can change
    scene.write_text((DATA_DIR / "scenes" / "ashgrove.json").read_text())
    task = ("--scene", str(scene), "--task", "laundry")
    flags = llm_flags(
        server.url, "--temperature", "0.3", "--max-tokens", "3000", model="openai/gpt-4o-mini"
    )
    code, out, _, _ = run_cli(capsys, *task, *flags, "--out", str(rec), "--json")
    assert code == 0
    d = json.loads(out)
    assert d["status"] == "success" and d["valid"]
    # every flag reached the server
    assert len(server.requests) == 4
    for r in server.requests:
        assert r.path == "/v1/chat/completions"
        assert (r.body["model"], r.body["temperature"], r.body["max_tokens"]) == (
            "gpt-4o-mini",
            0.3,
            3000,
        )
        headers = {k.lower(): v for k, v in r.headers.items()}
        assert headers["authorization"] == f"Bearer {KEY}"
    # tokens and cost per stage, beside the integer call count
    by_stage = {s["name"]: s for s in d["stages"]}
    for name in LLM_STAGES:
        s = by_stage[name]
        assert s["llm_calls"] == 1 and isinstance(s["llm_calls"], int)
        assert s["prompt_tokens"] > 0 and s["completion_tokens"] > 0
        assert s["tokens"] == s["prompt_tokens"] + s["completion_tokens"]
        assert s["cost"] > 0  # gpt-4o-mini's price, from litellm's local table
    assert d["llm_calls"] == 4 and d["tokens"] == sum(s["tokens"] for s in d["stages"])
    assert d["llm_cost"] == pytest.approx(sum(by_stage[n]["cost"] for n in LLM_STAGES))
    assert d["llm"]["url"] == server.url
    calls = transcript(rec)
    assert [c["call"] for c in calls] == [1, 2, 3, 4]
    assert [c["stage"] for c in calls] == LLM_STAGES
    assert all(c["options"] == {"max_tokens": 3000, "temperature": 0.3} for c in calls)
    assert KEY not in (rec / "transcript.jsonl").read_text()

    server.stop()  # the replay needs no server
    code, out, err, _ = run_cli(capsys, *task, "--replay", str(rec), "--json")
    assert code == 0, err
    r = json.loads(out)
    assert (r["status"], r["plan"], r["llm_calls"]) == (d["status"], d["plan"], d["llm_calls"])
    assert [s["llm_calls"] for s in r["stages"]] == [s["llm_calls"] for s in d["stages"]]
    assert (r["tokens"], r["llm_cost"]) == (d["tokens"], d["llm_cost"])
    assert r["llm"] == {"model": "openai/gpt-4o-mini", "url": None, "replay": str(rec)}

    # a replay needs no key: --api-key-env naming an unset variable is ignored, with a warning
    os.environ.pop(KEY_ENV)
    with warnings.catch_warnings():
        warnings.simplefilter("always", LLMWarning)  # the module ignores UserWarnings
        code, _, err, _ = run_cli(capsys, *task, "--replay", str(rec), "--api-key-env", KEY_ENV)
    assert code == 0, err
    assert "delta: warning: --api-key-env ignored with --replay" in err
    assert "not used" not in err  # every recorded call was replayed
    os.environ[KEY_ENV] = KEY

    # recorded calls the replay does not make are reported
    extra = tmp_path / "extra"
    extra.mkdir()
    lines = (rec / "transcript.jsonl").read_text().splitlines()
    more = {**json.loads(lines[-1]), "call": 5, "stage": "goal_decomposition", "trial": 9}
    more["key"] = "0" * 64
    (extra / "transcript.jsonl").write_text("\n".join([*lines, json.dumps(more)]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("always", LLMWarning)
        code, _, err, _ = run_cli(capsys, *task, "--replay", str(extra))
    assert code == 0, err
    assert "delta: warning: 1 recorded LLM call(s)" in err and "not used" in err

    # the recording's parameters are used; a flag that contradicts them is bad input
    code, _, err, _ = run_cli(capsys, *task, "--replay", str(rec), "--temperature", "0.7")
    assert code == 2 and "--temperature 0.7 differs from the recording (0.3)" in err

    # a replayed run with --out writes a transcript of cached answers, itself replayable
    again = tmp_path / "again"
    code, *_ = run_cli(capsys, *task, "--replay", str(rec), "--out", str(again))
    assert code == 0 and len(transcript(again)) == 4 and all(c["cached"] for c in transcript(again))
    code, *_ = run_cli(capsys, *task, "--replay", str(again))
    assert code == 0

    # a prompt that differs from the recording (an item renamed in the scene, which the
    # pruning prompt lists, the domain prompt not): exit 3 naming the stage and the call
    scene.write_text(scene.read_text().replace('"toolbox"', '"tool_box"'))
    code, _, err, _ = run_cli(capsys, *task, "--replay", str(rec))
    assert code == 3
    (line,) = error_lines(err)
    assert "call 2 (stage 'scene_graph_pruning', attempt 0" in line
    assert "differs from recorded call 2: the prompt differs: message" in line
    assert "tool_box" in line and "toolbox" in line


def test_a_recorded_failure_replays_to_the_same_exit_and_message(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    server.script(UNAUTHORIZED)
    rec = tmp_path / "rec"
    code, _, err, _ = run_cli(capsys, *TASK, *llm_flags(server.url), "--out", str(rec))
    assert code == 3
    (recorded,) = error_lines(err)
    server.stop()
    code, _, err, _ = run_cli(capsys, *TASK, "--replay", str(rec))
    assert code == 3 and error_lines(err) == [recorded]


def test_replay_of_another_task_names_the_first_call(
    server: FakeOpenAI, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    server.script(*truth_answers())
    rec = tmp_path / "rec"
    code, *_ = run_cli(capsys, *TASK, *llm_flags(server.url), "--out", str(rec))
    assert code == 0
    code, _, err, _ = run_cli(
        capsys, "--scene", "cloverdale", "--task", "cleaning", "--replay", str(rec)
    )
    assert code == 3
    (line,) = error_lines(err)
    assert "call 1 (stage 'domain_generation'" in line and "differs from recorded call 1" in line


def test_eval_takes_the_same_flags(server: FakeOpenAI, tmp_path: Path) -> None:
    server.script(*truth_answers())
    out = tmp_path / "study"
    argv = ["eval", "--methods", "delta", "--domains", "laundry", "--scenes", "ashgrove"]
    argv += ["--trials", "1", "--optimal-time-limit", "0", "--out", str(out), "--quiet"]
    argv += llm_flags(
        server.url, "--temperature", "0.2", "--llm-timeout", "5", "--max-retries", "0"
    )
    assert main(argv) == 0
    (rec,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert rec["outcome"] == "success" and rec["llm_calls"] == 4
    assert [r.body["temperature"] for r in server.requests] == [0.2] * 4
