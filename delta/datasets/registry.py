"""The dataset registry: built-in and user-registered domains, scenes and tasks.

The built-in files live in ``delta/datasets/data`` (shipped in the wheel):
``domains/<name>.pddl`` with ``domains/<name>.json`` (a :class:`DomainSpec`),
``scenes/<name>.json`` (the authors' nested format with our extension keys)
and ``tasks/<name>.json`` (a :class:`Task`).  Users add their own with
:meth:`Registry.register_domain`, :meth:`~Registry.register_scene` and
:meth:`~Registry.register_task`; a registered name shadows a built-in one.
"""

from __future__ import annotations

import difflib
import json
import os
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from delta.datasets.models import DomainSpec, Task, TaskInstance, _relative
from delta.errors import DatasetError, Diagnostic, InputError
from delta.pddl.model import Domain
from delta.scene import SceneGraph
from delta.scene import load_scene as _load_scene_file

__all__ = ["DATA_DIR", "Registry"]

#: Folder of the built-in data files.
DATA_DIR = Path(str(resources.files("delta.datasets") / "data"))

PathLike = str | os.PathLike[str]


def _unknown(
    what: str,
    name: str,
    known: list[str],
    *,
    file: str | None = None,
    otherwise: str | None = None,
) -> DatasetError:
    """An unknown name, with the close matches; ``otherwise`` is what is expected when
    nothing is known (default: ``a registered <what>``)."""
    close = difflib.get_close_matches(name, known, n=3)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return DatasetError(
        diagnostics=[
            Diagnostic(
                f"unknown {what} {name!r}{hint}",
                file=file,
                text=name,
                expected=f"one of {', '.join(known)}"
                if known
                else otherwise or f"a registered {what}",
            )
        ]
    )


def _read_json(path: Path, *, what: str = "file", expected: str = "a JSON object") -> Any:
    """The parsed JSON of ``path``; :class:`DatasetError` names the file, line and column."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatasetError(
            diagnostics=[Diagnostic(f"cannot read {what}: {exc.strerror or exc}", file=str(path))]
        ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        lines = text.splitlines()
        raise DatasetError(
            diagnostics=[
                Diagnostic(
                    f"invalid JSON: {exc.msg}",
                    file=str(path),
                    line=exc.lineno,
                    column=exc.colno,
                    text=lines[exc.lineno - 1] if 0 < exc.lineno <= len(lines) else "",
                    expected=expected,
                )
            ]
        ) from None


def _validated(model: type[DomainSpec] | type[Task], data: Any, path: Path) -> Any:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise DatasetError(
            diagnostics=[
                Diagnostic(
                    e["msg"],
                    file=str(path),
                    path=".".join(str(p) for p in e["loc"]) or None,
                    text=str(e.get("input"))[:80] if not isinstance(e.get("input"), dict) else None,
                    expected=f"a valid {model.__name__} file",
                )
                for e in exc.errors()
            ]
        ) from None


class Registry:
    """Named domains, scenes and tasks; the module functions use a default instance.

    ``builtin=False`` gives an empty registry (for tests and custom datasets).
    """

    def __init__(self, *, builtin: bool = True) -> None:
        self._domain_files: dict[str, Path] = {}
        self._scene_files: dict[str, Path] = {}
        self._task_files: dict[str, Path] = {}
        self._specs: dict[str, DomainSpec] = {}
        self._domains: dict[str, Domain] = {}
        self._scenes: dict[str, SceneGraph] = {}
        self._tasks: dict[str, Task] = {}
        if builtin:
            for p in sorted((DATA_DIR / "domains").glob("*.json")):
                self._domain_files[p.stem] = p
            for p in sorted((DATA_DIR / "scenes").glob("*.json")):
                self._scene_files[p.stem] = p
            for p in sorted((DATA_DIR / "tasks").glob("*.json")):
                self._task_files[p.stem] = p

    # ------------------------------------------------------------------ listing

    def list_domains(self) -> list[str]:
        """Names of the domains, sorted."""
        return sorted(set(self._domain_files) | set(self._specs))

    def list_scenes(self) -> list[str]:
        """Names of the scenes, sorted."""
        return sorted(set(self._scene_files) | set(self._scenes))

    def list_tasks(self) -> list[str]:
        """Names of the tasks, sorted."""
        return sorted(set(self._task_files) | set(self._tasks))

    # ------------------------------------------------------------------ registering

    def register_domain(
        self,
        spec: PathLike | DomainSpec,
        domain: Domain | None = None,
        *,
        name: str | None = None,
    ) -> str:
        """Register a domain from a spec file (``.json``, naming its ``.pddl``) or a spec.

        A ``.pddl`` path is accepted when a ``.json`` spec of the same stem
        sits beside it.  With a :class:`DomainSpec` object, pass the parsed
        ``domain`` too (or let ``spec.pddl`` name an absolute file).
        Returns the registered name.
        """
        if isinstance(spec, DomainSpec):
            key = (name or spec.name).lower()
            self._specs[key] = spec
            self._domains.pop(key, None)
            if domain is not None:
                self._domains[key] = domain
            self._domain_files.pop(key, None)
            return key
        path = Path(spec)
        if path.suffix == ".pddl":
            path = path.with_suffix(".json")
        loaded = _validated(DomainSpec, _read_json(path), path)
        key = (name or loaded.name).lower()
        self._domain_files[key] = path
        self._specs.pop(key, None)
        self._domains.pop(key, None)
        self.domain(key)  # parse now: bad files fail at registration
        return key

    def register_scene(self, scene: PathLike | SceneGraph, *, name: str | None = None) -> str:
        """Register a scene file (our JSON or the authors' format) or a :class:`SceneGraph`."""
        if isinstance(scene, SceneGraph):
            key = name or scene.name
            self._scenes[key] = scene
            self._scene_files.pop(key, None)
            return key
        path = Path(scene)
        graph = _load_scene_file(path)
        key = name or graph.name
        self._scene_files[key] = path
        self._scenes[key] = graph
        return key

    def register_task(self, task: PathLike | Task, *, name: str | None = None) -> str:
        """Register a task file (JSON) or a :class:`Task`; its domain must be known."""
        if isinstance(task, Task):
            key = name or task.name
            self._tasks[key] = task
            self._task_files.pop(key, None)
        else:
            path = Path(task)
            loaded = _validated(Task, _read_json(path), path)
            key = name or loaded.name
            self._task_files[key] = path
            self._tasks[key] = loaded
        dom = self._tasks[key].domain
        if dom not in self.list_domains():
            del self._tasks[key]
            self._task_files.pop(key, None)
            raise _unknown("domain", dom, self.list_domains())
        return key

    # ------------------------------------------------------------------ loading

    def domain_spec(self, name: str) -> DomainSpec:
        """The :class:`DomainSpec` called ``name``."""
        if name not in self._specs:
            if name not in self._domain_files:
                raise _unknown("domain", name, self.list_domains())
            path = self._domain_files[name]
            self._specs[name] = _validated(DomainSpec, _read_json(path), path)
        return self._specs[name]

    def domain(self, name: str) -> Domain:
        """The parsed and checked PDDL domain called ``name``."""
        if name not in self._domains:
            from delta.pddl.parser import parse_domain

            spec = self.domain_spec(name)
            path = (
                _relative(self._domain_files[name], spec.pddl)
                if name in self._domain_files
                else Path(spec.pddl)
            )
            self._domains[name] = parse_domain(path)
        return self._domains[name]

    def domain_path(self, name: str) -> Path | None:
        """The PDDL file of domain ``name`` (``None`` for a domain registered as objects)."""
        spec = self.domain_spec(name)
        if name in self._domain_files:
            return _relative(self._domain_files[name], spec.pddl)
        p = Path(spec.pddl)
        return p if p.is_absolute() else None

    def scene(self, name: str | PathLike | SceneGraph) -> SceneGraph:
        """The scene called ``name`` (a path to a scene file or a graph also works)."""
        if isinstance(name, SceneGraph):
            return name
        key = str(name)
        if key in self._scenes:
            return self._scenes[key]
        if key in self._scene_files:
            self._scenes[key] = _load_scene_file(self._scene_files[key])
            return self._scenes[key]
        if key.endswith(".json") and Path(key).is_file():
            return _load_scene_file(Path(key))
        raise _unknown("scene", key, self.list_scenes())

    def task(self, name: str | Task) -> Task:
        """The task called ``name``."""
        if isinstance(name, Task):
            return name
        if name not in self._tasks:
            if name not in self._task_files:
                raise _unknown("task", name, self.list_tasks())
            path = self._task_files[name]
            self._tasks[name] = _validated(Task, _read_json(path), path)
        return self._tasks[name]

    def scenes_for(self, task: str | Task) -> list[str]:
        """The registered scenes that have every item and room ``task`` needs."""
        t = self.task(task)
        out = []
        for s in self.list_scenes():
            try:
                if not t.missing(self.scene(s)):
                    out.append(s)
            except InputError:
                continue
        return out

    def load(self, scene: str | PathLike | SceneGraph, task: str | Task) -> TaskInstance:
        """``task`` instantiated on ``scene`` (:class:`DatasetError` naming missing items)."""
        t = self.task(task)
        graph = self.scene(scene)
        file = str(self._task_files[t.name]) if t.name in self._task_files else None
        goal_nl, goal_pddl, subgoals, relevant = t.instantiate(graph, file=file)
        return TaskInstance(
            task=t,
            domain_spec=self.domain_spec(t.domain),
            domain=self.domain(t.domain),
            scene=graph,
            goal_nl=goal_nl,
            goal_pddl=goal_pddl,
            subgoals=subgoals,
            relevant_items=relevant,
        )
