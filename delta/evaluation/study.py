"""The plan of a study: its settings, its trials, and the experiment file that holds them.

Before the first trial runs, :func:`write_plan` writes ``experiment.json`` at
the top of the run folder: every setting that shapes a record
(:class:`StudySettings`), the executor, the provenance of the process that
planned it, and every trial (key and settings).  ``--resume DIR`` reads it
back (:func:`read_plan`) and runs exactly those trials that
``results.jsonl`` does not hold yet, whenever the earlier run was killed.
Resuming with other settings is refused (:func:`differences` names them).

Bad values are refused before anything runs: :func:`check` says what is
wrong with one value of a setting (the command line turns that into a
usage error naming the flag), :meth:`StudySettings.validate` raises
:class:`~delta.errors.InputError` naming the setting.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from delta.errors import Diagnostic, InputError

__all__ = [
    "EXECUTORS",
    "PLAN_FILE",
    "PLAN_FORMAT",
    "Plan",
    "StudySettings",
    "check",
    "differences",
    "read_plan",
    "write_plan",
]

#: The experiment file at the top of a run folder.
PLAN_FILE = "experiment.json"
#: The layout version of the experiment file.
PLAN_FORMAT = 2
#: The executors a study can run on.
EXECUTORS: tuple[str, ...] = ("local", "ray")

#: Default planner limit per (sub-)problem, seconds, when no expansion budget is set.
DEFAULT_TIME_LIMIT = 60.0


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _int_at_least(minimum: int) -> Any:
    def checker(value: Any) -> str | None:
        if not _integer(value) or value < minimum:
            return f"must be an integer >= {minimum}"
        return None

    return checker


def _any_int(value: Any) -> str | None:
    return None if _integer(value) else "must be an integer"


def _positive_seconds(value: Any) -> str | None:
    if not _number(value) or not math.isfinite(value) or value <= 0:
        return "must be a number of seconds > 0"
    return None


def _seconds_or_zero(value: Any) -> str | None:
    if not _number(value) or not math.isfinite(value) or value < 0:
        return "must be a number of seconds >= 0 (0 skips it)"
    return None


def _rate(value: Any) -> str | None:
    if not _number(value) or not 0.0 <= value <= 1.0:
        return "must be a rate between 0 and 1"
    return None


def _failure_kind(value: Any) -> str | None:
    from delta.evaluation.simulated import FAILURE_KINDS

    if value not in FAILURE_KINDS:
        return f"must be a failure kind ({', '.join(FAILURE_KINDS)})"
    return None


def _method(value: Any) -> str | None:
    from delta.evaluation.runner import METHODS

    if value not in METHODS:
        return f"must be a method ({', '.join(METHODS)})"
    return None


def _executor(value: Any) -> str | None:
    if value not in EXECUTORS:
        return f"must be an executor ({', '.join(EXECUTORS)})"
    return None


def _name(value: Any) -> str | None:
    if not isinstance(value, str) or not value.strip():
        return "must be a non-empty name"
    return None


#: One value of each checked setting (an element, for the list-valued ones).
_CHECKS: dict[str, Any] = {
    "methods": _method,
    "domains": _name,
    "scenes": _name,
    "trials": _int_at_least(1),
    "limit": _int_at_least(1),
    "workers": _int_at_least(1),
    "seed": _any_int,
    "budget_expansions": _int_at_least(1),
    "time_limit": _positive_seconds,
    "optimal_time_limit": _seconds_or_zero,
    "error_rates": _rate,
    "service_error_rate": _rate,
    "failure_kinds": _failure_kind,
    "repair_attempts": _int_at_least(0),
    "executor": _executor,
}
_LISTS = ("methods", "domains", "scenes", "error_rates", "failure_kinds", "repair_attempts")
#: Settings a plan may lack (added after the plan format): their default then.
_OPTIONAL = ("provider",)
#: Settings that, when given, must list at least one value.
_NON_EMPTY = ("methods", "error_rates", "repair_attempts", "domains", "scenes", "failure_kinds")


def check(setting: str, value: Any, shown: str | None = None) -> str | None:
    """What is wrong with one value of ``setting`` (an element of a list setting), or ``None``.

    The message says what is required and what was given (``shown``, or the
    value's ``repr``): ``must be an integer >= 1, not -1``.  ``None`` values
    of optional settings are fine (``repair_attempts`` elements too: the
    method's own default).
    """
    checker = _CHECKS.get(setting)
    if checker is None or value is None:
        return None
    requirement: str | None = checker(value)
    if requirement is None:
        return None
    return f"{requirement}, not {shown if shown is not None else repr(value)}"


@dataclass(frozen=True)
class StudySettings:
    """Every setting that shapes a study's records (the resume check compares them all).

    ``time_limit`` is the planner's wall-clock limit per (sub-)problem
    (``None``: none); ``budget_expansions`` the expansion budget per planner
    call (``None``: none).  ``optimal_time_limit`` (``None``: ``time_limit``;
    ``0``: skipped) bounds the optimal undecomposed plan of each pair.  The
    lists hold plain JSON values; scene, task and data paths are absolute.
    """

    methods: tuple[str, ...] = ("delta",)
    domains: tuple[str, ...] | None = None
    scenes: tuple[str, ...] | None = None
    data: str | None = None
    trials: int = 1
    model: str = "simulated"
    seed: int = 0
    error_rates: tuple[float, ...] = (0.0,)
    repair_attempts: tuple[int | None, ...] = (None,)
    time_limit: float | None = DEFAULT_TIME_LIMIT
    optimal_time_limit: float | None = None
    budget_expansions: int | None = None
    failure_kinds: tuple[str, ...] | None = None
    service_error_rate: float = 0.0
    limit: int | None = None
    method_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    llm_options: Mapping[str, Any] = field(default_factory=dict)
    executor: str = "local"
    provider: Mapping[str, Any] = field(default_factory=dict)
    """The LLM provider options given on the command line (``api_base``,
    ``api_key_env`` -- the variable's name, never the key --, ``temperature``,
    ``max_tokens``, ``llm_timeout``, ``max_retries``); unset ones are absent."""

    def validate(self) -> StudySettings:
        """Raise :class:`~delta.errors.InputError` naming the first bad setting; else ``self``."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _LISTS:
                if value is None:
                    continue
                if f.name in _NON_EMPTY and not value:
                    _refuse(f.name, value, "must name at least one value")
                for v in value:
                    if f.name == "repair_attempts" and v is None:
                        continue
                    problem = check(f.name, v)
                    if problem:
                        _refuse(f.name, v, problem)
            else:
                problem = check(f.name, value)
                if problem:
                    _refuse(f.name, value, problem)
        return self

    @property
    def optimal_limit(self) -> float | None:
        """The wall-clock limit of the optimal plans (``None``: none; ``0``: skipped)."""
        return self.time_limit if self.optimal_time_limit is None else self.optimal_time_limit

    def to_json(self) -> dict[str, Any]:
        """The settings as JSON values (tuples as lists)."""
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            out[key] = list(value) if isinstance(value, tuple) else value
        out["method_options"] = _plain(self.method_options)
        out["llm_options"] = _plain(self.llm_options)
        out["provider"] = _plain(self.provider)
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, where: str = PLAN_FILE) -> StudySettings:
        """Settings from :meth:`to_json` output (raises :class:`InputError` naming the key)."""
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in data and f.name in _OPTIONAL:
                continue  # a plan written before the setting existed: its default
            if f.name not in data:
                raise InputError(
                    diagnostics=[
                        Diagnostic(
                            f"the study plan has no setting {f.name!r}",
                            file=where,
                            path=f.name,
                            expected="an experiment file written by `delta eval`",
                        )
                    ]
                )
            value = data[f.name]
            if f.name in _LISTS and value is not None:
                if not isinstance(value, list):
                    raise InputError(
                        diagnostics=[
                            Diagnostic("not a list", file=where, path=f.name, text=repr(value))
                        ]
                    )
                value = tuple(value)
            kwargs[f.name] = value
        return cls(**kwargs)


def _plain(value: Any) -> Any:
    """``value`` as JSON-ready data (mappings and sequences copied, tuples as lists)."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def _refuse(setting: str, value: Any, problem: str) -> None:
    raise InputError(
        f"{setting}: {problem}",
        diagnostics=[Diagnostic(f"{setting}: {problem}", path=setting, text=repr(value))],
    )


def differences(planned: StudySettings, given: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(setting, given value, planned value)`` for every given setting that differs.

    ``given`` maps setting names to values (JSON-like); settings absent from
    it are not compared.  Values are compared as JSON (a tuple equals a list).
    """
    stored = planned.to_json()
    out: list[tuple[str, Any, Any]] = []
    for key, value in given.items():
        if key not in stored:
            raise KeyError(f"unknown study setting {key!r}")
        if _plain(value) != stored[key]:
            out.append((key, value, stored[key]))
    return out


# ---------------------------------------------------------------------------
# The experiment file


@dataclass
class Plan:
    """A study's plan as read from (or written to) its experiment file."""

    settings: StudySettings
    trials: list[dict[str, Any]]
    """Every trial: its key (method, domain, scene, trial) and per-trial settings."""
    provenance: dict[str, Any] = field(default_factory=dict)
    created: float = 0.0
    sessions: list[dict[str, Any]] = field(default_factory=list)
    """One entry per run of the study (the first and every resume)."""

    @property
    def executor(self) -> str:
        """``"local"`` or ``"ray"``."""
        return self.settings.executor

    def to_json(self) -> dict[str, Any]:
        """The experiment file's content (settings flat at the top)."""
        return {
            "format": PLAN_FORMAT,
            **self.settings.to_json(),
            "executor": self.executor,
            "trial_count": len(self.trials),
            "created": self.created,
            "provenance": self.provenance,
            "sessions": self.sessions,
            "plan": self.trials,
        }


def write_plan(path: str | Path, plan: Plan) -> None:
    """Write the experiment file atomically (a kill leaves the old file or the new one)."""
    write_json_atomic(Path(path), plan.to_json())


def read_plan(path: str | Path) -> Plan:
    """The plan in an experiment file (or a run folder); :class:`InputError` if there is none."""
    p = Path(path)
    if p.is_dir():
        p = p / PLAN_FILE
    where = str(p)
    if not p.exists():
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "no study plan to resume: the folder has no experiment file",
                    file=where,
                    expected="a run folder of `delta eval` (or start the study without --resume)",
                )
            ]
        )
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(
            diagnostics=[Diagnostic(f"the experiment file cannot be read: {e}", file=where)]
        ) from None
    if not isinstance(data, dict) or data.get("format") != PLAN_FORMAT or "plan" not in data:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "not a study plan of this version of delta (written before plans were "
                    "stored, or by another tool): it cannot be resumed exactly",
                    file=where,
                    path="format",
                    text=repr(got),
                    expected=f"format {PLAN_FORMAT}; start the study again in a new folder",
                )
            ]
        )
    settings = StudySettings.from_json(data, where=where)
    trials = data["plan"]
    if not isinstance(trials, list) or not all(isinstance(t, dict) for t in trials):
        raise InputError(
            diagnostics=[Diagnostic("the plan is not a list of trials", file=where, path="plan")]
        )
    return Plan(
        settings=settings,
        trials=trials,
        provenance=dict(data.get("provenance") or {}),
        created=float(data.get("created") or 0.0),
        sessions=list(data.get("sessions") or []),
    )


def new_session(executor: str, workers: int, ray_address: str | None) -> dict[str, Any]:
    """A session entry for the experiment file."""
    return {
        "started": time.time(),
        "executor": executor,
        "workers": workers,
        "ray_address": ray_address,
        "pid": os.getpid(),
    }


def source_path(source: str) -> str:
    """A scene or task source as given, or as an absolute path when it names a JSON file.

    Plans store file sources absolute, so that a study resumes from any folder.
    """
    p = Path(source)
    return str(p.resolve()) if p.suffix == ".json" and p.is_file() else source


def write_json_atomic(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` through a temporary file and a rename (fsync-ed)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(json.dumps(data, indent=2, sort_keys=True, default=str))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def flag_list(values: Sequence[Any] | None) -> str:
    """A list setting as it is typed on the command line (``a,b``)."""
    if values is None:
        return "(default)"
    return ",".join("default" if v is None else f"{v:g}" if isinstance(v, float) else str(v)
                    for v in values)  # fmt: skip
