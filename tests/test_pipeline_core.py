"""The Stage contract, wiring checks and failure handling of the Pipeline (no LLM)."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Optional, Protocol, TypeVar

import pytest

from delta.errors import LLMServiceError, PipelineError, PipelineWiringError, StageError
from delta.llm import Deadline, Message, ScriptedBackend
from delta.outcomes import Outcome
from delta.pddl.model import Domain, Problem
from delta.pipeline import Pipeline, _compatible
from delta.scene import SceneGraph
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


# -- generic and union types are compared, not waved through ----------------------------------


@dataclass
class LooseScene:
    pruned_scene: dict[str, Any]


@dataclass
class MaybeDomain:
    domain: Domain | None


@dataclass
class Names:
    names: list[str]


class DictPruning(Stage[LooseScene]):
    name = "dict_pruning"

    def run(self, ctx: StageContext, *, number: int) -> LooseScene:
        return LooseScene({"rooms": []})


class NeedsScene(Stage[Described]):
    name = "needs_scene"

    def run(self, ctx: StageContext, *, pruned_scene: SceneGraph) -> Described:
        return Described(pruned_scene.name)


class MaybeDomainStage(Stage[MaybeDomain]):
    name = "maybe_domain"

    def run(self, ctx: StageContext, *, number: int) -> MaybeDomain:
        return MaybeDomain(None)


class NeedsDomain(Stage[Described]):
    name = "needs_domain"

    def run(self, ctx: StageContext, *, domain: Domain) -> Described:
        return Described(domain.name)


class TakesOptionalDomain(Stage[Described]):
    name = "takes_optional_domain"

    def run(self, ctx: StageContext, *, domain: Domain | None) -> Described:
        return Described("none" if domain is None else domain.name)


class NamesStage(Stage[Names]):
    name = "names"

    def run(self, ctx: StageContext, *, number: int) -> Names:
        return Names([str(number)])


class NeedsNumbers(Stage[Described]):
    name = "needs_numbers"

    def run(self, ctx: StageContext, *, names: list[int]) -> Described:
        return Described(str(sum(names)))


class NeedsSequence(Stage[Described]):
    name = "needs_sequence"

    def run(self, ctx: StageContext, *, names: Sequence[str]) -> Described:
        return Described(",".join(names))


@pytest.mark.parametrize(
    ("have", "want"),
    [
        (dict[str, Any], SceneGraph),
        (Domain | None, Problem),
        (Domain | None, Domain),
        (Optional[Domain], Domain),  # noqa: UP045  # the typing spelling too
        (list[str], list[int]),
        (dict[str, int], Mapping[str, str]),
        (tuple[int, str], tuple[int, ...]),
        (list[str], SceneGraph),
        (type(None), Domain),
        (Literal["a", "b"], int),
    ],
)
def test_concrete_mismatches_are_incompatible(have: Any, want: Any) -> None:
    assert not _compatible(have, want)


@pytest.mark.parametrize(
    ("have", "want"),
    [
        (Any, SceneGraph),
        (dict[str, Any], Any),
        (Domain | None, Domain | None),
        (Domain, Domain | None),
        (type(None), Domain | None),
        (list[str], Sequence[str]),
        (list[str], list),
        (list, list[int]),
        (dict[str, int], Mapping[str, Any]),
        (tuple[int, int], tuple[int, ...]),
        (Literal["a"], str),
        (Literal["a"], Literal["a", "b"]),
    ],
)
def test_compatible_types_stay_compatible(have: Any, want: Any) -> None:
    assert _compatible(have, want)


def test_types_that_cannot_be_compared_never_raise() -> None:
    class Speaks(Protocol):  # not runtime-checkable: issubclass() would raise TypeError
        def speak(self) -> str: ...

    t = TypeVar("t")
    for odd in (Speaks, t, list[str], Callable[[int], str], "SceneGraph", Sequence):
        for other in (Speaks, t, list[int], SceneGraph, Callable[[str], str], int | None):
            # a bool, never an exception
            assert isinstance(_compatible(odd, other), bool)
            assert isinstance(_compatible(other, odd), bool)
    assert not _compatible(type(None), Speaks) and _compatible(Speaks, Speaks | None)


def test_a_generic_output_does_not_feed_a_concrete_input() -> None:
    with pytest.raises(
        PipelineWiringError,
        match=r"needs 'pruned_scene' of type SceneGraph, but stage 'dict_pruning' gives "
        r"dict\[str, Any\]",
    ):
        Pipeline([DictPruning(), NeedsScene()])
    with pytest.raises(PipelineWiringError, match=r"gives Domain \| None"):
        Pipeline([MaybeDomainStage(), NeedsDomain()])
    with pytest.raises(PipelineWiringError, match=r"of type list\[int\], but .* list\[str\]"):
        Pipeline([NamesStage(), NeedsNumbers()])
    # what fits still builds, and runs
    assert Pipeline([MaybeDomainStage(), TakesOptionalDomain()]).run(number=1)["text"] == "none"
    assert Pipeline([NamesStage(), NeedsSequence()]).run(number=7)["text"] == "7"


# -- the outputs are checked when each stage has run ------------------------------------------


class ReturnsAMappingWithoutTheField(Stage[Doubled]):
    name = "double"

    def run(self, ctx: StageContext, *, number: int) -> Doubled:
        return {"doubled": number * 2}  # type: ignore[return-value]


class ReturnsAMistypedField(Stage[Doubled]):
    name = "double"

    def run(self, ctx: StageContext, *, number: int) -> Doubled:
        return Doubled(str(number))  # type: ignore[arg-type]


class ReturnsAMapping(Stage[Doubled]):
    name = "double"

    def run(self, ctx: StageContext, *, number: int) -> Doubled:
        return {"value": number * 2}  # type: ignore[return-value]


class ReturnsANumber(Stage[Doubled]):
    name = "double"

    def run(self, ctx: StageContext, *, number: int) -> Doubled:
        return number  # type: ignore[return-value]


def test_a_result_without_a_declared_output_names_the_stage_and_field() -> None:
    with pytest.raises(PipelineError, match=r"stage 'double' .* returned .*no 'value'") as info:
        Pipeline([ReturnsAMappingWithoutTheField(), Describe()]).run(number=2)
    assert type(info.value) is PipelineError  # not the next stage's TypeError


def test_a_mistyped_output_names_the_stage_and_field() -> None:
    with pytest.raises(PipelineError, match=r"stage 'double' .*'value' is str, not int"):
        Pipeline([ReturnsAMistypedField(), Describe()]).run(number=2)
    with pytest.raises(
        PipelineError, match=r"stage 'double' .*returned int; it must return Doubled"
    ):
        Pipeline([ReturnsANumber(), Describe()]).run(number=2)


def test_a_mapping_with_every_declared_output_is_accepted() -> None:
    result = Pipeline([ReturnsAMapping(), Describe()]).run(number=2)
    assert result.ok and result["text"] == "value=4!"


class ReturnsAGeneric(Stage[Doubled]):
    name = "returns_a_generic"

    def run(self, ctx: StageContext, *, number: int) -> list[str]:  # type: ignore[override]
        return [str(number)]


def test_a_generic_return_annotation_is_a_wiring_error_not_a_bare_type_error() -> None:
    with pytest.raises(PipelineWiringError, match=r"is a Stage\[Doubled\] but its run\(\)"):
        Pipeline([ReturnsAGeneric()])
