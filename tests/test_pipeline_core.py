"""The Stage contract, wiring checks and failure handling of the Pipeline (no LLM)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from delta.errors import LLMServiceError, PipelineError, PipelineWiringError, StageError
from delta.llm import Deadline, Message, ScriptedBackend
from delta.outcomes import Outcome
from delta.pipeline import Pipeline
from delta.stages import Stage, StageContext, check_stage


@dataclass
class Doubled:
    value: int


@dataclass
class Described:
    text: str


class Double(Stage):
    name = "double"

    def __init__(self, factor: int = 2) -> None:
        self.factor = factor

    def run(self, ctx: StageContext, *, number: int) -> Doubled:
        ctx.note(f"doubling {number}")
        return Doubled(number * self.factor)


class Describe(Stage):
    name = "describe"

    def run(self, ctx: StageContext, *, value: int, suffix: str = "!") -> Described:
        return Described(f"value={value}{suffix}")


class Failing(Stage):
    name = "describe"

    def run(self, ctx: StageContext, *, value: int) -> Described:
        raise StageError("no good", stage=self.name, check=Outcome.WRONG_TOPOLOGY.value)


def test_stages_run_in_order_and_share_artifacts() -> None:
    result = Pipeline([Double(3), Describe()]).run(number=5)
    assert result.ok and result.outcome is Outcome.SUCCESS
    assert result["value"] == 15
    assert result["text"] == "value=15!"
    assert result.trace.stage("double") is not None
    assert result.trace.stage("double").events == ["doubling 5"]  # type: ignore[union-attr]


def test_wiring_is_checked_before_running() -> None:
    with pytest.raises(PipelineError, match="needs 'number'"):
        Pipeline([Double(), Describe()]).run(other=1)
    with pytest.raises(PipelineError, match="needs 'value'"):
        Pipeline([Describe()]).check(["number"])
    with pytest.raises(PipelineError, match="of type int"):
        Pipeline([Double()]).check({"number": "five"})


def test_failure_keeps_computed_artifacts() -> None:
    result = Pipeline([Double(), Failing()]).run(number=2)
    assert not result.ok
    assert result.outcome is Outcome.WRONG_TOPOLOGY
    assert result.failed_stage == "describe"
    assert result["value"] == 4
    with pytest.raises(StageError):
        Pipeline([Double(), Failing()]).run(number=2, raise_on_error=True)


def test_replace_swaps_a_slot() -> None:
    p = Pipeline([Double(), Describe()])
    q = p.replace("describe", Failing())
    assert isinstance(q.stages[1], Failing) and isinstance(p.stages[1], Describe)
    with pytest.raises(PipelineError, match="no stage"):
        p.replace("nope", Failing())


def test_check_stage_accepts_conforming_and_rejects_broken() -> None:
    spec = check_stage(Double(4))
    assert spec.required == {"number": int} and spec.outputs == {"value": int}

    class NoAnnotation(Stage):
        name = "x"

        def run(self, ctx: StageContext, *, number: int):  # type: ignore[no-untyped-def]
            return {}

    with pytest.raises(PipelineError, match="dataclass"):
        check_stage(NoAnnotation())

    class Positional(Stage):
        name = "y"

        def run(self, ctx: StageContext, number: int) -> Doubled:  # type: ignore[override]
            return Doubled(number)

    with pytest.raises(PipelineError, match="keyword-only"):
        check_stage(Positional())


# -- the wiring is checked when the pipeline is built ---------------------------------------


class NeedsText(Stage[Doubled]):
    name = "needs_text"

    def run(self, ctx: StageContext, *, text: str) -> Doubled:
        return Doubled(len(text))


class WantsStr(Stage[Described]):
    name = "wants_str"

    def run(self, ctx: StageContext, *, value: str) -> Described:
        return Described(value)


class Mislabelled(Stage[Described]):
    name = "mislabelled"

    def run(self, ctx: StageContext, *, number: int) -> Doubled:  # type: ignore[override]
        return Doubled(number)


class AsksTheLLM(Stage[Described]):
    name = "asks"
    uses_llm = True

    def run(self, ctx: StageContext, *, value: int) -> Described:
        return Described(ctx.complete([Message("user", f"describe {value}")]))


def test_an_input_only_a_later_stage_produces_is_a_type_error_at_build() -> None:
    with pytest.raises(TypeError, match="needs 'text', which no earlier stage produces") as info:
        Pipeline([NeedsText(), Double(), Describe()])
    assert isinstance(info.value, PipelineWiringError) and isinstance(info.value, PipelineError)
    assert "only the later stage 'describe'" in str(info.value)


def test_a_mismatched_type_is_a_type_error_at_build() -> None:
    with pytest.raises(TypeError, match="needs 'value' of type str, but stage 'double' gives int"):
        Pipeline([Double(), WantsStr()])


def test_declared_inputs_make_unknown_inputs_errors() -> None:
    assert Pipeline([Double(), Describe()]).inputs == {"number": int}
    with pytest.raises(TypeError, match="'number', which no earlier stage produces and which is "):
        Pipeline([Double(), Describe()], inputs=["count"])
    assert Pipeline([Double()], inputs={"number": int}).run(number=2)["value"] == 4


def test_the_output_type_parameter_must_match_run() -> None:
    with pytest.raises(TypeError, match=r"is a Stage\[Described\] but its run\(\) returns Doubled"):
        Pipeline([Mislabelled()])
    spec = Double.spec()
    assert spec.output_type is Doubled and spec.outputs == {"value": int}


def test_an_llm_stage_without_a_backend_is_refused_at_build() -> None:
    with pytest.raises(TypeError, match="calls an LLM but the pipeline has no backend"):
        Pipeline([Double(), AsksTheLLM()])
    with pytest.raises(TypeError, match="not an LLM backend"):
        Pipeline([Double(), AsksTheLLM()], llm="openai/gpt-4o")  # type: ignore[arg-type]


def test_the_result_and_constructor_are_typed() -> None:
    import typing

    from delta.llm import LLMBackend
    from delta.pipeline import PipelineResult
    from delta.planning.plan import Plan
    from delta.planning.planner import NativePlanner, Planner

    hints = typing.get_type_hints(PipelineResult.plan.fget)  # type: ignore[attr-defined]
    assert hints["return"] == Plan | None
    init = typing.get_type_hints(Pipeline.__init__)
    assert init["llm"] == LLMBackend | None and init["planner"] == Planner | None
    assert isinstance(Pipeline([Double()]).planner, NativePlanner)  # None: the built-in one


# -- the run's deadline and transcript --------------------------------------------------------


def test_a_passed_deadline_stops_the_run_before_the_next_stage(tmp_path: Path) -> None:
    now = [0.0]
    deadline = Deadline(5.0, clock=lambda: now[0])
    llm = ScriptedBackend(["first"])

    class Tick(Stage[Doubled]):
        name = "tick"

        def run(self, ctx: StageContext, *, number: int) -> Doubled:
            now[0] = 10.0  # the stage takes "10 s"
            return Doubled(number)

    result = Pipeline([Tick(), AsksTheLLM()], llm=llm).run(number=1, deadline=deadline)
    assert result.outcome is Outcome.LLM_ERROR and result.failed_stage == "asks"
    assert "deadline of 5 s was reached before stage 'asks'" in (result.error or "")
    assert llm.calls == []


def test_failed_calls_are_in_the_trace_and_the_transcript(tmp_path: Path) -> None:
    llm = ScriptedBackend([LLMServiceError("provider down", model="m", attempts=3)])
    result = Pipeline([Double(), AsksTheLLM()], llm=llm).run(number=1, run_dir=tmp_path)
    assert result.outcome is Outcome.LLM_ERROR
    (call,) = result.trace.stage("asks").llm_calls  # type: ignore[union-attr]
    assert call["error"] == {"type": "LLMServiceError", "message": "provider down", "status": None}
    assert call["tries"] == 3 and call["call"] == 1 and call["stage"] == "asks"
    (line,) = (tmp_path / "transcript.jsonl").read_text().splitlines()
    assert json.loads(line) == call


def test_the_transcript_is_written_as_the_calls_end(tmp_path: Path) -> None:
    seen: list[int] = []

    class Peek(Stage[Described]):
        name = "peek"

        def run(self, ctx: StageContext, *, text: str) -> Described:
            seen.append(len((tmp_path / "transcript.jsonl").read_text().splitlines()))
            return Described(text)

    llm = ScriptedBackend(["an answer"])
    Pipeline([Double(), AsksTheLLM(), Peek()], llm=llm).run(number=1, run_dir=tmp_path)
    assert seen == [1]  # the first call was on disk before the run ended
