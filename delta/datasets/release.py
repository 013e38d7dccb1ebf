"""The DELTA authors' release as a dataset: their scenes, task files, domains and problems.

A release folder is laid out as the authors' ``data/`` folder::

    domains/<task>_domain.pddl          one PDDL domain per task
    problems/<scene>_<task>_problem.pddl  one problem per (scene, task), where released
    scenes/<scene>.json                 scene graphs (any variant of their format)
    tasks/<task>.json                   one task file per task

:class:`Release` reads such a folder (folders may lack some files: a pair
without its problem is compiled from the scene graph, a pair without either
is reported missing), :class:`ReleaseTask` is the typed model of a task file
(every key the authors use; unknown keys are kept and named in a
:class:`DatasetWarning`) and :class:`ReleaseInstance` is one (scene, task)
pair, with the same interface as :class:`~delta.datasets.TaskInstance`, so
the pipeline, the evaluation runner and the simulated LLM take either::

    from delta.datasets import Release
    release = Release("../shared/reference/delta")
    inst = release.instance("parole", "clean")      # 'cleaning' works too
    inst.problem_source, inst.subgoals, inst.gt_length

The authors call the cleaning task ``clean``; ``cleaning`` names it too
(aliases are data, in ``data/release/release.json``).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from delta.datasets.registry import _read_json
from delta.datasets.registry import _unknown as _unknown_name
from delta.errors import DatasetError, Diagnostic, InputError
from delta.pddl.model import And, Domain, Formula, ObjectDecl, Problem
from delta.scene import AttributeMapping, SceneGraph, compile_problem
from delta.scene.model import default_kind
from delta.subgoals import SubGoal, SubGoalSequence

__all__ = [
    "Calibration",
    "DatasetWarning",
    "Release",
    "ReleaseInstance",
    "ReleasePair",
    "ReleaseTask",
    "calibrate",
    "paper_figures",
    "release_mapping",
]

PathLike = str | os.PathLike[str]


class DatasetWarning(UserWarning):
    """A dataset file was read with something kept or changed; the message says what."""


@lru_cache(maxsize=1)
def _facts() -> dict[str, Any]:
    text = (
        resources.files("delta.datasets")
        .joinpath("data")
        .joinpath("release")
        .joinpath("release.json")
        .read_text(encoding="utf-8")
    )
    data: dict[str, Any] = json.loads(text)
    return data


def paper_figures(task: str, scene: str) -> dict[str, float | int] | None:
    """The paper's Table III figures for a pair (``None`` when the table has no entry).

    Keys: ``gt_length``, ``paper_length``, ``paper_expanded``,
    ``paper_undecomposed_expanded``, ``paper_time_s``,
    ``paper_undecomposed_time_s``.
    """
    table = _facts()["table3"]
    for name in (task, *_aliases(task)):
        entry = table.get(name, {}).get(scene)
        if isinstance(entry, dict):
            return dict(entry)
    return None


def _aliases(task: str) -> list[str]:
    alias = _facts()["task_aliases"].get(task)
    return [alias] if isinstance(alias, str) else []


def _warn(msg: str) -> None:
    # the message names the file and key: where in delta's code it was issued is noise
    warnings.warn(msg, DatasetWarning, stacklevel=2)


# ---------------------------------------------------------------------- task files

#: key -> (kind, what is expected); kinds: str, strs (list of strings), costs, str|strs
_TASK_KEYS: dict[str, tuple[str, str]] = {
    "scene": ("strs", "a list of scene names"),
    "add_obj": ("strs", "a list of object types (or null)"),
    "add_act": ("strs", "a list of action descriptions"),
    "goal": ("str", "the goal in natural language"),
    "gt_cost": ("costs", "an object: scene name -> optimal plan length"),
    "item_keep": ("strs", "a list of item names"),
    "subgoal": ("strs", "a list of sub-goals in natural language"),
    "subgoal_pddl": ("strs", 'a list of PDDL goals such as "(:goal (item_at cpu living_room))"'),
    "env_state": ("strs", "a list of predicate descriptions"),
}


class ReleaseTask(BaseModel):
    """One task file of the authors' release (``tasks/<task>.json``).

    Every key the authors use has a field: ``scene`` (here :attr:`scenes`:
    the scenes the task is evaluated on), ``add_obj`` (types of objects
    that are not in the scene, such as the pc being assembled), ``add_act``
    (NL knowledge of the task's own actions), ``goal`` (NL), ``gt_cost``
    (optimal plan length per scene), ``item_keep`` (the items relevant to
    the goal), ``subgoal`` and ``subgoal_pddl`` (the reference
    decomposition, NL and PDDL) and ``env_state`` (NL descriptions of the
    task's predicates).  Keys the release does not define are kept in
    :attr:`extra` and named in a :class:`DatasetWarning`.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str
    file: str | None = None
    scenes: list[str] = Field(default_factory=list)
    add_obj: list[str] = Field(default_factory=list)
    add_act: list[str] = Field(default_factory=list)
    goal: str
    gt_cost: dict[str, int] = Field(default_factory=dict)
    item_keep: list[str] = Field(default_factory=list)
    subgoal: list[str] = Field(default_factory=list)
    subgoal_pddl: list[str] = Field(default_factory=list)
    env_state: list[str] = Field(default_factory=list)
    extra: dict[str, Any] = Field(default_factory=dict)

    @classmethod
    def from_file(cls, path: PathLike, *, name: str | None = None) -> ReleaseTask:
        """Read a task file; :class:`~delta.errors.DatasetError` names the file and key."""
        p = Path(path)
        data = _read_json(
            p,
            what="task file",
            expected="a JSON object (a task file of the authors' release)",
        )
        return cls.from_dict(data, name=name or p.stem, file=str(p))

    @classmethod
    def from_dict(cls, data: Any, *, name: str, file: str | None = None) -> ReleaseTask:
        """Read a task file's parsed JSON; errors name the key path, unknown keys warn."""
        if not isinstance(data, Mapping):
            raise DatasetError(
                diagnostics=[
                    Diagnostic(
                        "a task file must be a JSON object",
                        file=file,
                        path="<root>",
                        expected="an object with 'goal', 'subgoal_pddl', ...",
                    )
                ]
            )
        diags: list[Diagnostic] = []
        out: dict[str, Any] = {"name": name, "file": file}
        if not isinstance(data.get("goal"), str) or not data["goal"].strip():
            diags.append(
                Diagnostic(
                    "the task has no goal"
                    if "goal" not in data
                    else "the goal is empty or not text",
                    file=file,
                    path="goal",
                    expected=_TASK_KEYS["goal"][1],
                )
            )
        extra: dict[str, Any] = {}
        for key, value in data.items():
            if key not in _TASK_KEYS:
                extra[str(key)] = value
                continue
            kind, expected = _TASK_KEYS[key]
            target = "scenes" if key == "scene" else key
            if kind == "str":
                if isinstance(value, str):
                    out[target] = value
            elif kind == "strs":
                if value is None:
                    continue
                if isinstance(value, str) and key in ("scene", "add_obj"):
                    value = [value]
                if not isinstance(value, list):
                    diags.append(_type_diag(file, key, value, expected))
                    continue
                bad = [i for i, v in enumerate(value) if not isinstance(v, str)]
                if bad:
                    diags.append(_type_diag(file, f"{key}[{bad[0]}]", value[bad[0]], "a string"))
                    continue
                out[target] = list(value)
            else:  # costs
                if not isinstance(value, Mapping):
                    diags.append(_type_diag(file, key, value, expected))
                    continue
                costs: dict[str, int] = {}
                for scene, cost in value.items():
                    if isinstance(cost, bool) or not isinstance(cost, int) or cost < 0:
                        diags.append(
                            _type_diag(file, f"{key}.{scene}", cost, "a whole number >= 0")
                        )
                    else:
                        costs[str(scene)] = cost
                out[target] = costs
        if diags:
            raise DatasetError(diagnostics=diags)
        if extra:
            out["extra"] = extra
            where = f"{file}: " if file else ""
            _warn(
                f"{where}unknown key{'s' if len(extra) > 1 else ''} "
                + ", ".join(repr(k) for k in extra)
                + " in task "
                + repr(name)
                + ": kept (ReleaseTask.extra), not used"
            )
        sub, pddl = out.get("subgoal", []), out.get("subgoal_pddl", [])
        if sub and len(sub) != len(pddl):
            where = f"{file}: " if file else ""
            _warn(
                f"{where}task {name!r} has {len(sub)} NL sub-goals but {len(pddl)} PDDL "
                "sub-goals; the PDDL ones are used, NL sentences are matched by position"
            )
        return cls.model_validate(out)

    def gt_length(self, scene: str) -> int | None:
        """The optimal plan length on ``scene`` (``None`` when not given, or given as 0)."""
        cost = self.gt_cost.get(scene)
        return cost if cost else None


def _type_diag(file: str | None, path: str, value: Any, expected: str) -> Diagnostic:
    return Diagnostic(
        f"expected {expected}, got {type(value).__name__}",
        file=file,
        path=path,
        text=value if isinstance(value, str) else None,
        expected=expected,
    )


# ---------------------------------------------------------------------- mappings


def _stems(word: str) -> list[str]:
    """``clothes`` -> ``[clothes, clothe, cloth]``: the word and its plural-less forms."""
    out = [word]
    if word.endswith("es"):
        out.append(word[:-1])
        out.append(word[:-2])
    elif word.endswith("s"):
        out.append(word[:-1])
    return [w for w in dict.fromkeys(out) if w]


def release_mapping(
    domain: Domain, scene: SceneGraph | None = None, task: ReleaseTask | None = None
) -> AttributeMapping:
    """How scene attributes become the facts of one of the authors' domains.

    Derived from the domain's declared predicates and the scene's
    vocabulary, through the tables of ``data/release/release.json``: types
    from the parameters of ``agent_at`` and ``item_at``; ``item_is_<kind>``
    for kinds (also with a plural ``s``/``es`` dropped: ``clothes`` ->
    ``item_is_cloth``); affordances to their ``item_<...>able`` predicates;
    item states to ``item_<state>`` or ``<kind>_<state>``; agent states to
    ``battery_full``, ``agent_loaded`` ...; contents to ``item_in`` /
    ``item_on``; the task's ``add_obj`` types to extra objects (named as the
    task's texts name them, e.g. ``my_pc``).  Only predicates the domain
    declares are used.
    """
    facts = _facts()
    preds = {p.name: p for p in domain.predicates}

    def first(cands: list[str]) -> str | None:
        return next((c for c in cands if c in preds), None)

    def param_type(pred: str, index: int, default: str) -> str:
        p = preds.get(pred)
        if p is None or len(p.params) <= index:
            return default
        t = p.params[index].type
        return t if t and t != "object" else default

    agent_type = param_type("agent_at", 0, "agent")
    room_type = param_type("agent_at", 1, param_type("item_at", 1, "room"))
    item_type = param_type("item_at", 0, "item")
    affordances: dict[str, str | None] = {}
    for aff, cands in facts["affordance_predicates"].items():
        pred = first([*cands, f"item_{aff}able", f"item_{aff}{aff[-1:]}able"])
        if pred is not None:
            affordances[aff] = pred
    kinds: dict[str, str | None] = {}
    states: dict[str, str | None] = {}
    scene_kinds: set[str] = set()
    scene_states: set[str] = set()
    if scene is not None:
        for it, _ in scene.iter_items():
            scene_kinds.add(it.category)
            scene_states.update(it.states)
            for aff in it.affordances:
                if aff not in affordances:
                    pred = first([f"item_{aff}able", f"item_{aff}{aff[-1:]}able"])
                    if pred is not None:
                        affordances[aff] = pred
    for kind in sorted(scene_kinds):
        forms = _stems(kind)
        pred = first([tpl.format(kind=f) for tpl in facts["kind_predicates"] for f in forms])
        if pred is not None and pred != f"item_is_{kind}":
            kinds[kind] = pred
        for st in sorted(scene_states):
            cands = [
                tpl.format(state=st, kind=f) for tpl in facts["state_predicates"] for f in forms
            ]
            spred = first(cands)
            if spred is not None and spred != f"item_is_{kind}":
                states[f"{kind}:{st}"] = spred
    agent_states: dict[str, str | None] = {}
    for st, cands in facts["agent_state_predicates"].items():
        pred = first(cands)
        if pred is not None:
            agent_states[st] = pred
    # agent_loaded is a fact of its own (emitted when the agent holds something)
    agent_states.pop("loaded", None)
    contents: dict[str, str | None] = {}
    for rel, cands in facts["content_predicates"].items():
        pred = first(cands)
        if pred is not None:
            contents[rel] = pred
    extra_objects: dict[str, str] = {}
    if task is not None:
        for t in task.add_obj:
            extra_objects[_extra_object_name(t, task)] = t
    return AttributeMapping(
        domain=domain.name,
        agent_type=agent_type,
        room_type=room_type,
        item_type=item_type,
        neighbor=first(["neighbor", "neighbour", "connected"]),
        agent_at="agent_at" if "agent_at" in preds else None,
        item_at="item_at" if "item_at" in preds else None,
        contents=contents,
        accessible="item_accessible" if "item_accessible" in preds else None,
        affordances=affordances,
        states=states,
        kinds=kinds,
        kind_template=facts["kind_predicates"][0],
        agent_states=agent_states,
        agent_holding=first(facts["holding_predicates"]),
        agent_loaded=first(facts["loaded_predicates"]),
        extra_objects=extra_objects,
    )


@dataclass(frozen=True)
class Calibration:
    """What the reference problems of a task say about its unary item facts.

    ``exclude`` and ``include`` map an item kind to the predicates the
    authors' problems leave out for every item of that kind (where the scene
    implies them) or state for every such item (where the scene does not);
    ``notes`` says each in a sentence, and what could not be decided.
    """

    exclude: dict[str, list[str]]
    include: dict[str, list[str]]
    notes: list[str]

    def apply(self, mapping: AttributeMapping) -> AttributeMapping:
        """``mapping`` with these kind facts and exclusions added."""
        exclude = {k: list(v) for k, v in mapping.kind_exclude.items()}
        for k, preds in self.exclude.items():
            exclude.setdefault(k, []).extend(p for p in preds if p not in exclude[k])
        include = {k: list(v) for k, v in mapping.kind_facts.items()}
        for k, preds in self.include.items():
            include.setdefault(k, []).extend(p for p in preds if p not in include[k])
        return mapping.model_copy(update={"kind_exclude": exclude, "kind_facts": include})


def calibrate(
    domain: Domain,
    examples: list[tuple[SceneGraph, Problem, AttributeMapping]],
    *,
    task: str = "",
) -> Calibration:
    """Compare compiled problems with reference ones, kind by kind (unary item facts only).

    ``examples`` are (pruned scene, reference problem, derived mapping)
    triples.  A predicate becomes an exclusion (or an inclusion) for a kind
    only when every item of that kind in every example agrees; differences
    in other facts (positions, relations) are noted, never calibrated.
    """
    from delta.scene.compile import compile_facts

    # (kind, predicate) -> [compiled only, reference only, both]
    stats: dict[tuple[str, str], list[int]] = {}
    other: set[str] = set()
    for scene, ref, mapping in examples:
        kinds = {it.name: it.category for it, _ in scene.iter_items()}
        declared = {o.name for o in ref.objects}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            compiled = set(compile_facts(scene, mapping, domain))
        theirs = set(ref.init)
        for atom in compiled | theirs:
            unary_item = len(atom.args) == 1 and atom.args[0] in kinds
            if not unary_item:
                if (atom in compiled) != (atom in theirs) and all(a in declared for a in atom.args):
                    other.add(str(atom))
                continue
            if atom.args[0] not in declared:
                continue
            entry = stats.setdefault((kinds[atom.args[0]], atom.predicate), [0, 0, 0])
            entry[0 if atom not in theirs else 1 if atom not in compiled else 2] += 1
    exclude: dict[str, list[str]] = {}
    include: dict[str, list[str]] = {}
    notes: list[str] = []
    mixed = []
    for (kind, pred), (ours, refs, both) in sorted(stats.items()):
        if ours and not refs and not both:
            exclude.setdefault(kind, []).append(pred)
        elif refs and not ours and not both:
            include.setdefault(kind, []).append(pred)
        elif (ours or refs) and both:
            mixed.append(f"({pred} {kind})")
    label = f"task {task!r}: " if task else ""
    if exclude:
        notes.append(
            label
            + "the authors' problems leave out "
            + "; ".join(f"{', '.join(p)} of every {k}" for k, p in exclude.items())
            + ", which the scene graphs imply: left out when compiling too"
        )
    if include:
        notes.append(
            label
            + "the authors' problems state "
            + "; ".join(f"{', '.join(p)} of every {k}" for k, p in include.items())
            + ", which the scene graphs do not say: stated when compiling too"
        )
    if mixed:
        notes.append(
            label + "not calibrated (the problems disagree item by item): " + ", ".join(mixed)
        )
    if other:
        shown = sorted(other)
        notes.append(
            label
            + f"{len(shown)} other facts differ between compiled and authors' problems: "
            + ", ".join(shown[:5])
            + (" ..." if len(shown) > 5 else "")
        )
    return Calibration(exclude, include, notes)


_WORD = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_KEYWORDS = {"and", "or", "not", "imply", "exists", "forall", "when", "either"}


def _extra_object_name(type_name: str, task: ReleaseTask) -> str:
    """The name the task's texts give an object of an added type (``my_pc`` for ``pc``)."""
    texts = [task.goal, *task.subgoal]
    words: list[str] = [str(w).lower() for t in texts for w in _WORD.findall(t)]
    t = type_name.lower()
    for w in words:
        if w != t and (w.endswith(f"_{t}") or w.startswith(f"{t}_")):
            return w
    for text in task.subgoal_pddl:
        for found in _WORD.findall(text):
            w = str(found).lower()
            if default_kind(w) == t and w != t:
                return w
    return f"{t}_1"


# ---------------------------------------------------------------------- pairs and instances


@dataclass(frozen=True)
class ReleasePair:
    """One (scene, task) pair of a release with a ground-truth cost.

    ``missing`` lists what the folder lacks for it (empty when it can be
    planned); ``problem_file`` is ``None`` when the problem will be compiled.
    """

    scene: str
    task: str
    gt_length: int | None
    domain_file: Path | None
    problem_file: Path | None
    scene_file: Path | None
    missing: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """True when the pair can be planned."""
        return not self.missing


class Release:
    """A folder laid out as the authors' release (see the module docstring).

    Files are read when first needed and cached; every read error is a
    :class:`~delta.errors.DatasetError` naming the file.
    """

    def __init__(self, root: PathLike) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(
                diagnostics=[
                    Diagnostic(
                        "not a folder",
                        file=str(self.root),
                        expected="a folder with domains/, problems/, scenes/ and tasks/",
                    )
                ]
            )
        tasks_dir = self.root / "tasks"
        if not tasks_dir.is_dir():
            raise DatasetError(
                diagnostics=[
                    Diagnostic(
                        "the folder has no tasks/ folder",
                        file=str(self.root),
                        expected="a folder laid out as the authors' release: "
                        "domains/<task>_domain.pddl, problems/<scene>_<task>_problem.pddl, "
                        "scenes/<scene>.json, tasks/<task>.json",
                    )
                ]
            )
        self.task_files: dict[str, Path] = {p.stem: p for p in sorted(tasks_dir.glob("*.json"))}
        self.scene_files: dict[str, Path] = {
            p.stem: p for p in sorted((self.root / "scenes").glob("*.json"))
        }
        self.domain_files: dict[str, Path] = {
            p.name[: -len("_domain.pddl")]: p
            for p in sorted((self.root / "domains").glob("*_domain.pddl"))
        }
        self.problem_files: dict[tuple[str, str], Path] = {}
        names = sorted(set(self.task_files) | set(self.domain_files), key=len, reverse=True)
        for p in sorted((self.root / "problems").glob("*_problem.pddl")):
            stem = p.name[: -len("_problem.pddl")]
            for t in names:
                if stem.endswith(f"_{t}") and len(stem) > len(t) + 1:
                    self.problem_files[(stem[: -len(t) - 1], t)] = p
                    break
        self._tasks: dict[str, ReleaseTask] = {}
        self._domains: dict[str, Domain] = {}
        self._scenes: dict[str, SceneGraph] = {}
        self._calibrations: dict[str, Calibration] = {}

    def __repr__(self) -> str:
        return f"Release({str(self.root)!r})"

    # -- names ------------------------------------------------------------

    def task_names(self) -> list[str]:
        """The tasks of the release (file stems), sorted."""
        return sorted(self.task_files)

    def scene_names(self) -> list[str]:
        """The scenes of the release (file stems), sorted."""
        return sorted(self.scene_files)

    def resolve_task(self, name: str) -> str:
        """The release's name for task ``name`` (``cleaning`` -> ``clean``)."""
        if name in self.task_files:
            return name
        for alias in _aliases(name):
            if alias in self.task_files:
                return alias
        raise _unknown("task", name, self.task_names(), self.root / "tasks")

    # -- files ------------------------------------------------------------

    def task(self, name: str) -> ReleaseTask:
        """The task file of task ``name`` (an alias works)."""
        key = self.resolve_task(name)
        if key not in self._tasks:
            self._tasks[key] = ReleaseTask.from_file(self.task_files[key], name=key)
        return self._tasks[key]

    def domain_file(self, task: str) -> Path | None:
        """``domains/<task>_domain.pddl`` (``None`` when absent)."""
        key = self.resolve_task(task)
        return self.domain_files.get(key)

    def domain(self, task: str) -> Domain:
        """The parsed domain of task ``task``."""
        key = self.resolve_task(task)
        if key not in self._domains:
            path = self.domain_files.get(key)
            if path is None:
                raise DatasetError(
                    diagnostics=[
                        Diagnostic(
                            f"task {key!r} has no domain file",
                            file=str(self.root / "domains" / f"{key}_domain.pddl"),
                            expected="the PDDL domain of the task",
                        )
                    ]
                )
            from delta.pddl.parser import parse_domain

            self._domains[key] = parse_domain(path)
        return self._domains[key]

    def scene(self, name: str) -> SceneGraph:
        """The scene graph ``scenes/<name>.json``."""
        if name not in self._scenes:
            path = self.scene_files.get(name)
            if path is None:
                raise _unknown("scene", name, self.scene_names(), self.root / "scenes")
            from delta.scene import load_scene

            self._scenes[name] = load_scene(path, name=name)
        return self._scenes[name]

    def problem_file(self, scene: str, task: str) -> Path | None:
        """``problems/<scene>_<task>_problem.pddl`` (``None`` when absent)."""
        return self.problem_files.get((scene, self.resolve_task(task)))

    def calibration(self, task: str) -> Calibration:
        """How the task's reference problems differ from the compiled ones (see :func:`calibrate`).

        Made from every pair of the task that has both the authors' problem
        and the scene graph; applied to the mapping of every pair of the
        task, so that a problem compiled for a pair the release lacks says
        what the authors' would.
        """
        key = self.resolve_task(task)
        if key not in self._calibrations:
            from delta.pddl.parser import parse_problem

            t = self.task(key)
            domain = self.domain(key)
            examples = []
            for (scene, tk), path in sorted(self.problem_files.items()):
                if tk != key or scene not in self.scene_files:
                    continue
                graph = self.scene(scene)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pruned = graph.prune([n for n in t.item_keep if n in set(graph.item_names())])
                examples.append(
                    (pruned, parse_problem(path, domain), release_mapping(domain, pruned, t))
                )
            self._calibrations[key] = calibrate(domain, examples, task=key)
        return self._calibrations[key]

    # -- pairs ------------------------------------------------------------

    def pairs(self, tasks: list[str] | None = None) -> list[ReleasePair]:
        """Every (scene, task) pair with a ground-truth cost, in task and scene order.

        A task's pairs are the scenes of its ``gt_cost`` with a cost above 0
        (the authors write 0 where a task does not apply), in the order of its
        ``scene`` list.
        """
        out = []
        for name in tasks or self.task_names():
            key = self.resolve_task(name)
            t = self.task(key)
            order = [s for s in t.scenes if s in t.gt_cost] + [
                s for s in t.gt_cost if s not in t.scenes
            ]
            for scene in order:
                gt = t.gt_length(scene)
                if gt is None:
                    continue
                out.append(self.pair(scene, key))
        return out

    def pair(self, scene: str, task: str) -> ReleasePair:
        """The files of one pair and what is missing."""
        key = self.resolve_task(task)
        t = self.task(key)
        dom = self.domain_files.get(key)
        prob = self.problem_files.get((scene, key))
        scn = self.scene_files.get(scene)
        missing = []
        if dom is None:
            missing.append(f"domains/{key}_domain.pddl")
        if prob is None and scn is None:
            missing.append(f"problems/{scene}_{key}_problem.pddl or scenes/{scene}.json")
        return ReleasePair(scene, key, t.gt_length(scene), dom, prob, scn, tuple(missing))

    def instance(self, scene: str, task: str) -> ReleaseInstance:
        """The pair (``scene``, ``task``) ready to plan (see :class:`ReleaseInstance`)."""
        pair = self.pair(scene, task)
        if pair.missing:
            raise DatasetError(
                diagnostics=[
                    Diagnostic(
                        f"the release has no {m} for {scene}/{pair.task}",
                        file=str(self.root),
                        text=m,
                        expected="the files of the pair",
                    )
                    for m in pair.missing
                ]
            )
        return ReleaseInstance(self, pair)


def _unknown(what: str, name: str, known: list[str], folder: Path) -> DatasetError:
    return _unknown_name(
        what, name, known, file=str(folder), otherwise=f"a {what} file in the folder"
    )


class ReleaseInstance:
    """One (scene, task) pair of a release, ready for a pipeline or the evaluation.

    It has the interface of :class:`~delta.datasets.TaskInstance`
    (``domain``, ``scene``, ``goal_nl``, ``goal``, ``subgoals``,
    ``relevant_items``, ``mapping``, ``domain_knowledge``, ``problem()``,
    ``pruned_scene()``), plus what the release says: the authors' problem
    when the release has it (:attr:`problem_source` ``"release"``; otherwise
    ``"compiled"`` from the scene graph with the task's goal and
    ``item_keep``), the ground-truth length and the paper's figures.

    Sub-goals are the task's ``subgoal_pddl``, in the authors' order, with
    accumulation (each sub-problem keeps the earlier sub-goals); a sub-goal
    naming an object the problem does not declare, where exactly one object
    of that kind exists (``pc_1`` where the problem has ``my_pc - pc``), is
    read as naming that object, with a :class:`DatasetWarning`.
    """

    def __init__(self, release: Release, pair: ReleasePair) -> None:
        self.release = release
        self.pair = pair
        self.task: ReleaseTask = release.task(pair.task)
        self.domain: Domain = release.domain(pair.task)
        self.scene_name = pair.scene
        self.notes: list[str] = []
        self.problem_source: Literal["release", "compiled"] = (
            "release" if pair.problem_file is not None else "compiled"
        )
        self._scene: SceneGraph | None = (
            release.scene(pair.scene) if pair.scene_file is not None else None
        )
        calibration = release.calibration(pair.task)
        self.mapping: AttributeMapping = calibration.apply(
            release_mapping(self.domain, self._scene, self.task)
        )
        self.notes += calibration.notes

    def __repr__(self) -> str:
        return f"ReleaseInstance({self.name!r}, problem_source={self.problem_source!r})"

    # -- identity ---------------------------------------------------------

    @property
    def name(self) -> str:
        """``<scene>/<task>``."""
        return f"{self.scene_name}/{self.task.name}"

    @property
    def gt_length(self) -> int | None:
        """The task file's optimal plan length for this scene."""
        return self.task.gt_length(self.scene_name)

    @property
    def paper(self) -> dict[str, float | int] | None:
        """The paper's Table III figures for the pair (``None`` outside the table)."""
        return paper_figures(self.task.name, self.scene_name)

    @property
    def has_scene(self) -> bool:
        """True when the release has the scene graph of the pair."""
        return self._scene is not None

    @property
    def scene(self) -> SceneGraph | None:
        """The scene graph (``None`` when the release has a problem but no scene file)."""
        return self._scene

    def require_scene(self) -> SceneGraph:
        """The scene graph, or a :class:`~delta.errors.DatasetError` naming the file."""
        if self._scene is None:
            raise DatasetError(
                diagnostics=[
                    Diagnostic(
                        f"the release has no scene graph {self.scene_name!r} for {self.name}",
                        file=str(self.release.root / "scenes" / f"{self.scene_name}.json"),
                        expected="the scene graph of the pair",
                    )
                ]
            )
        return self._scene

    @property
    def relevant_items(self) -> list[str]:
        """The task's ``item_keep``: the items the authors' pruning keeps."""
        return list(self.task.item_keep)

    # -- texts for the LLM stages ----------------------------------------

    @property
    def goal_nl(self) -> str:
        """The task's NL goal, naming the objects that are not in the scene (``add_obj``)."""
        extra = self.mapping.extra_objects
        if not extra:
            return self.task.goal
        listed = ", ".join(f"{n} (a {t})" for n, t in extra.items())
        return f"{self.task.goal} Objects that are not in the scene graph: {listed}."

    @property
    def domain_knowledge(self) -> str:
        """The NL domain knowledge: shared household actions, the task's ``add_act``,
        its ``env_state`` predicates and ``add_obj`` types."""
        facts = _facts()
        lines = [f"Domain: {self.task.name}", "Actions:"]
        lines += [f"- {a}" for a in facts["base_actions"]]
        lines += [f"- {a}" for a in self.task.add_act]
        lines.append("Predicates:")
        # "predicate name(...)": a line starting with "name(" would read as an action
        lines += [f"- predicate {p}" for p in facts["base_predicates"]]
        lines += [f"- predicate {p}" for p in self.task.env_state]
        if self.task.add_obj:
            lines.append(
                "Object types besides agent, room and item: " + ", ".join(self.task.add_obj)
            )
        return "\n".join(lines)

    # -- the PDDL side ------------------------------------------------------

    @cached_property
    def reference_problem(self) -> Problem | None:
        """The authors' problem of the pair (``None`` when the release lacks it)."""
        if self.pair.problem_file is None:
            return None
        from delta.pddl.parser import parse_problem

        return parse_problem(self.pair.problem_file, self.domain)

    @cached_property
    def _objects(self) -> dict[str, tuple[str, ...]]:
        ref = self.reference_problem
        if ref is not None:
            return ref.object_types()
        from delta.scene.compile import compile_objects

        objs = compile_objects(self.pruned_scene(), self.mapping)
        return {o.name: o.types for o in objs}

    @cached_property
    def subgoals(self) -> SubGoalSequence:
        """The task's ``subgoal_pddl`` (names resolved) with its NL ``subgoal``, accumulating."""
        from delta.pddl.writer import formula_to_pddl
        from delta.planning.simulate import goal_from_text

        probe = Problem(
            name="names",
            domain_name=self.domain.name,
            objects=tuple(_decl(n, t) for n, t in self._objects.items()),
        )
        pairs: list[SubGoal] = []
        for i, text in enumerate(self.task.subgoal_pddl):
            fixed = self._resolve_names(text, i)
            try:
                goal = goal_from_text(fixed, self.domain, probe)
            except InputError as e:
                first = e.diagnostics[0] if e.diagnostics else None
                raise DatasetError(
                    diagnostics=[
                        Diagnostic(
                            f"sub-goal {i + 1} does not fit the problem of {self.name}: "
                            + (first.message if first else str(e)),
                            file=self.task.file,
                            path=f"subgoal_pddl[{i}]",
                            text=" ".join(text.split()),
                            expected="a goal over the problem's predicates and objects",
                        )
                    ]
                ) from None
            nl = self.task.subgoal[i] if i < len(self.task.subgoal) else formula_to_pddl(goal)
            pairs.append(SubGoal(nl=nl, pddl=formula_to_pddl(goal)))
        return SubGoalSequence(subgoals=pairs, accumulate=True)

    def _resolve_names(self, text: str, index: int) -> str:
        objects = self._objects
        constants = {c.name for c in self.domain.constants}
        predicates = {p.name for p in self.domain.predicates}
        by_type: dict[str, list[str]] = {}
        for name, types in objects.items():
            for t in types:
                by_type.setdefault(t, []).append(name)

        def fix(m: re.Match[str]) -> str:
            word = m.group(0)
            low = word.lower()
            if low in objects or low in constants or low in predicates or low in _KEYWORDS:
                return word
            kind = default_kind(low)
            cands = by_type.get(kind, [])
            if len(cands) == 1:
                msg = (
                    f"{self.task.file or self.task.name}: subgoal_pddl[{index}] names "
                    f"{word!r}, which the problem of {self.name} does not declare; read as "
                    f"{cands[0]!r}, its only object of type {kind!r}"
                )
                self.notes.append(msg)
                _warn(msg)
                return cands[0]
            return word

        return re.sub(r"(?<![:?\w-])[A-Za-z][\w-]*", fix, text)

    @cached_property
    def goal(self) -> Formula:
        """The full goal: the authors' problem's, or the conjunction of the sub-goals."""
        ref = self.reference_problem
        if ref is not None:
            return ref.goal
        parts: list[Formula] = []
        for g in self.subgoals.goals:
            for p in g.parts if isinstance(g, And) else (g,):
                if p not in parts:
                    parts.append(p)
        return parts[0] if len(parts) == 1 else And(tuple(parts))

    @property
    def goal_pddl(self) -> str:
        """The full goal as PDDL text."""
        from delta.pddl.writer import formula_to_pddl

        return formula_to_pddl(self.goal)

    def pruned_scene(self) -> SceneGraph:
        """The scene pruned to ``item_keep`` (and the containers holding those items)."""
        return self.require_scene().prune(self.relevant_items)

    def problem(self, *, prune: bool = True, goal: Formula | str | None = None) -> Problem:
        """The pair's problem: the authors' when released, else compiled from the scene.

        ``prune=False`` compiles the whole scene (the authors' problems hold
        only the ``item_keep`` items, so the reference problem is returned
        only with ``prune=True``, or when the release has no scene graph).
        """
        from dataclasses import replace

        ref = self.reference_problem
        if ref is not None and (prune or self._scene is None):
            if goal is None:
                return ref
            from delta.scene.compile import _goal

            g = _goal(goal, self.domain) if isinstance(goal, str) else goal
            return replace(ref, goal=g)
        scene = self.pruned_scene() if prune else self.require_scene()
        return compile_problem(
            scene,
            self.domain,
            self.goal if goal is None else goal,
            self.mapping,
            name=f"{self.scene_name}_{self.task.name}",
        )


def _decl(name: str, types: tuple[str, ...]) -> ObjectDecl:
    return ObjectDecl(name, types)
