"""The study plan: settings validation, the experiment file, and the progress display."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from delta.errors import InputError
from delta.evaluation.progress import Progress
from delta.evaluation.runner import study_settings
from delta.evaluation.study import (
    Plan,
    StudySettings,
    check,
    differences,
    read_plan,
    write_plan,
)


@pytest.mark.parametrize(
    ("kwargs", "setting"),
    [
        ({"limit": -1}, "limit"),
        ({"limit": 0}, "limit"),
        ({"time_limit": 0}, "time_limit"),
        ({"service_error_rate": 3}, "service_error_rate"),
        ({"failure_kinds": ["bogus_kind"]}, "failure_kinds"),
        ({"repair_attempts": -1}, "repair_attempts"),
        ({"methods": []}, "methods"),
        ({"trials": 0}, "trials"),
        ({"error_rate": -0.5}, "error_rates"),
        ({"budget_expansions": -5}, "budget_expansions"),
        ({"executor": "slurm"}, "executor"),
        ({"optimal_time_limit": -1}, "optimal_time_limit"),
    ],
)
def test_bad_settings_are_input_errors_naming_the_setting(
    kwargs: dict[str, object], setting: str
) -> None:
    with pytest.raises(InputError) as info:
        study_settings(**kwargs)  # type: ignore[arg-type]
    assert info.value.first is not None and info.value.first.path == setting
    assert str(info.value).startswith(f"{setting}: ")


def test_check_words_the_requirement_and_the_value() -> None:
    assert check("trials", 3) is None and check("limit", None) is None
    assert check("trials", 0) == "must be an integer >= 1, not 0"
    assert check("time_limit", 0.0, shown="'0'") == "must be a number of seconds > 0, not '0'"
    assert check("methods", "gpt") is not None and "llm+p" in str(check("methods", "gpt"))


def test_time_limit_auto_means_no_clock_with_a_budget() -> None:
    assert study_settings().time_limit == 60.0
    assert study_settings(budget_expansions=100).time_limit is None
    assert study_settings(budget_expansions=100, time_limit=5).time_limit == 5.0


def test_plan_round_trip_and_differences(tmp_path: Path) -> None:
    settings = study_settings(methods=["delta", "llm+p"], trials=3, budget_expansions=500,
                              error_rate=[0, 0.5], repair_attempts=[0, None])  # fmt: skip
    plan = Plan(settings=settings, trials=[{"method": "delta", "trial": 0}], created=1.0)
    write_plan(tmp_path / "experiment.json", plan)
    back = read_plan(tmp_path)
    assert back.settings == settings and back.trials == plan.trials
    data = json.loads((tmp_path / "experiment.json").read_text())
    assert data["format"] == 2 and data["executor"] == "local" and data["trials"] == 3
    assert differences(back.settings, {"trials": 3, "methods": ["delta", "llm+p"]}) == []
    assert differences(back.settings, {"trials": 4, "error_rates": [0.0, 0.5]}) == [
        ("trials", 4, 3)
    ]
    with pytest.raises(KeyError):
        differences(back.settings, {"no_such_setting": 1})


def test_unreadable_plans_are_located_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no study plan"):
        read_plan(tmp_path)
    path = tmp_path / "experiment.json"
    path.write_text("{not json")
    with pytest.raises(InputError, match="cannot be read"):
        read_plan(path)
    path.write_text(json.dumps({"methods": ["delta"], "trials": 1, "trial_count": 1}))
    with pytest.raises(InputError) as info:  # the file of an older delta: no plan in it
        read_plan(path)
    assert info.value.first is not None and info.value.first.path == "format"
    good = Plan(settings=StudySettings(), trials=[]).to_json()
    del good["seed"]
    path.write_text(json.dumps(good))
    with pytest.raises(InputError) as info:
        read_plan(path)
    assert info.value.first is not None and info.value.first.path == "seed"


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_plain_lines_with_eta_and_failures() -> None:
    out = io.StringIO()
    with Progress("trials", 3, out, interval=0.0, done=2) as bar:
        bar.update()
        bar.update(failed=True)
        bar.update(crashed=True)
    lines = out.getvalue().splitlines()
    assert len(lines) == 4  # the start, then one per trial (interval 0)
    assert lines[0].startswith("delta eval: trials 0/3 done, 0 failed") and "ETA ?" in lines[0]
    assert lines[-1].startswith("delta eval: trials 3/3 done, 1 failed, 1 crashed, 2 done before")
    assert "ETA 00:00" in lines[-1] and "elapsed" in lines[-1]


def test_progress_lines_are_periodic_off_a_terminal() -> None:
    out = io.StringIO()
    with Progress("trials", 50, out, interval=3600.0) as bar:
        for _ in range(50):
            bar.update()
    assert len(out.getvalue().splitlines()) == 2  # the start and the end only


def test_progress_on_a_terminal_is_a_tqdm_bar() -> None:
    out = Terminal()
    with Progress("trials", 2, out) as bar:
        bar.update(failed=True)
        bar.update()
    text = out.getvalue()
    assert "\r" in text and "delta eval: trials" in text
    assert "2/2" in text and "1 failed" in text and "ETA" in text


def test_no_stream_shows_nothing() -> None:
    bar = Progress("trials", 2, None)
    bar.update()
    bar.close()
    assert bar.done == 1 and bar.eta() is not None
