"""The built-in dataset: household domains, houses and long-horizon tasks.

Five domains written for ``delta`` (``laundry``, ``pc``, ``dining``,
``cleaning``, ``office``), four houses (``ashgrove``, the small one-shot
example house, and ``brackenfield``, ``cloverdale``, ``dunmore``) and one task
per domain.  A task's goal is a template over item kinds, so it applies to any
scene that has the items it needs::

    from delta import datasets
    inst = datasets.load(scene="cloverdale", task="cleaning")
    inst.goal_nl, inst.goal_pddl, inst.subgoals, inst.relevant_items
    problem = inst.problem()          # pruned scene -> PDDL problem

The DELTA authors' release (their scenes, task files, domains and problems)
reads with :class:`Release`: ``Release("../shared/reference/delta")``.

See ``docs/datasets.md`` and ``docs/release.md``.
"""

from __future__ import annotations

import os

from delta.datasets.models import DomainSpec, GoalSpec, SubGoalSpec, Task, TaskInstance
from delta.datasets.registry import DATA_DIR, Registry
from delta.datasets.release import (
    DatasetWarning,
    Release,
    ReleaseInstance,
    ReleasePair,
    ReleaseTask,
    release_mapping,
)
from delta.pddl.model import Domain
from delta.scene import SceneGraph
from delta.subgoals import SubGoal, SubGoalSequence

__all__ = [
    "DATA_DIR",
    "DatasetWarning",
    "DomainSpec",
    "GoalSpec",
    "Registry",
    "Release",
    "ReleaseInstance",
    "ReleasePair",
    "ReleaseTask",
    "SubGoal",
    "SubGoalSequence",
    "SubGoalSpec",
    "Task",
    "TaskInstance",
    "default_registry",
    "domain_spec",
    "list_domains",
    "list_scenes",
    "list_tasks",
    "load",
    "load_domain",
    "load_scene",
    "load_task",
    "register_domain",
    "register_scene",
    "register_task",
    "release_mapping",
    "scenes_for",
]

_DEFAULT = Registry()

PathLike = str | os.PathLike[str]


def default_registry() -> Registry:
    """The registry the module-level functions use (built-ins plus registered entries)."""
    return _DEFAULT


def load(*, scene: str | PathLike | SceneGraph, task: str | Task) -> TaskInstance:
    """``task`` on ``scene``; :class:`~delta.errors.DatasetError` names what the scene lacks."""
    return _DEFAULT.load(scene, task)


def load_domain(name: str) -> Domain:
    """The parsed PDDL domain called ``name``."""
    return _DEFAULT.domain(name)


def domain_spec(name: str) -> DomainSpec:
    """The spec of domain ``name``: NL knowledge, attribute mapping, PDDL file."""
    return _DEFAULT.domain_spec(name)


def load_scene(name: str | PathLike) -> SceneGraph:
    """The scene called ``name`` (or read from a scene file path)."""
    return _DEFAULT.scene(name)


def load_task(name: str) -> Task:
    """The task called ``name``."""
    return _DEFAULT.task(name)


def list_domains() -> list[str]:
    """Names of the known domains."""
    return _DEFAULT.list_domains()


def list_scenes() -> list[str]:
    """Names of the known scenes."""
    return _DEFAULT.list_scenes()


def list_tasks() -> list[str]:
    """Names of the known tasks."""
    return _DEFAULT.list_tasks()


def scenes_for(task: str | Task) -> list[str]:
    """The known scenes that have everything ``task`` needs."""
    return _DEFAULT.scenes_for(task)


def register_domain(spec: PathLike | DomainSpec, domain: Domain | None = None) -> str:
    """Register a domain spec file (JSON beside its PDDL); returns its name."""
    return _DEFAULT.register_domain(spec, domain)


def register_scene(scene: PathLike | SceneGraph, *, name: str | None = None) -> str:
    """Register a scene file or graph; returns its name."""
    return _DEFAULT.register_scene(scene, name=name)


def register_task(task: PathLike | Task) -> str:
    """Register a task file (JSON) or :class:`Task`; returns its name."""
    return _DEFAULT.register_task(task)
