"""Compiled planner modules: which ones run compiled, and the switch back to pure Python.

The planner's hot modules (:data:`COMPILED_MODULES`) are plain, typed Python.
When ``pip install`` finds a C compiler, ``setup.py`` also compiles them with
mypyc (part of mypy) into extension modules that sit next to the sources; the
import system then prefers the compiled files.  Results are identical either
way (the test suite checks that); only the speed differs.

A compiled module is *not* used, and the source file is imported instead, when

* the environment variable ``DELTA_PURE_PYTHON`` is set to ``1``, or
* any compiled module is older than its source (the source was edited after
  the build, e.g. while working on the planner): then all of them fall back
  together, with a :class:`RuntimeWarning` that says to rebuild
  (``pip install -e .``) or to set ``DELTA_PURE_PYTHON=1``.

All compiled modules fall back together because compiled modules call each
other's native classes directly.  :func:`status` reports what is in use.

Run from source, the modules' ``from librt.vecs import ...`` resolves to
:mod:`delta._vecs`, a list-backed stand-in: ``librt``'s native-int vectors
are what make the compiled code fast, but interpreted they are slower than
lists.  Only these modules see the stand-in (``sys.modules`` is restored
right after each one is executed).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

__all__ = ["COMPILED_MODULES", "ENV_VAR", "activate", "checkpoint", "is_compiled", "status"]

#: The modules that ``setup.py`` compiles (dotted names; setup.py reads this tuple).
COMPILED_MODULES: tuple[str, ...] = (
    "delta.planning.heuristics._relaxed",
    "delta.planning.heuristics.lmcut",
    "delta.planning.heuristics.hmax",
    "delta.planning.heuristics.ff",
    "delta.planning.heuristics.blind",
    "delta.planning.search",
    "delta.planning.stubborn",
    "delta.planning._symmetry",
    "delta.planning._datalog",
)

#: Set to ``1`` to run every planner module from its Python source.
ENV_VAR = "DELTA_PURE_PYTHON"

# mypyc's group name (setup.py): the shared library is ``delta_native__mypyc*``.
_GROUP = "delta_native"

# Seconds a source may be newer than its compiled module before it counts as
# edited (installers write the files of one wheel within moments).
_SLACK_S = 2.0

_ROOT = Path(__file__).resolve().parent.parent
_state: dict[str, str] = {}


def _paths(name: str) -> tuple[Path, list[Path]]:
    """The source file of module ``name`` and its compiled files, if any."""
    base = _ROOT.joinpath(*name.split("."))
    source = base.with_suffix(".py")
    compiled = [
        base.with_name(base.name + suffix)
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
        if base.with_name(base.name + suffix).is_file()
    ]
    return source, compiled


class _SourceLoader(importlib.machinery.SourceFileLoader):
    """Executes a planner module from source with ``librt.vecs`` mapped to :mod:`delta._vecs`."""

    def exec_module(self, module: ModuleType) -> None:
        from delta import _vecs

        saved = {name: sys.modules.get(name) for name in ("librt", "librt.vecs")}
        if saved["librt"] is None:
            # librt itself may be absent (it is only needed compiled)
            sys.modules["librt"] = ModuleType("librt")
        sys.modules["librt.vecs"] = _vecs
        try:
            super().exec_module(module)
        finally:
            for name, old in saved.items():
                if old is None:
                    sys.modules.pop(name, None)
                else:
                    sys.modules[name] = old


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Finds the listed modules' ``.py`` files ahead of their compiled copies."""

    def __init__(self, names: Sequence[str]) -> None:
        self._names = frozenset(names)

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        return self._spec(fullname) if fullname in self._names else None

    def _spec(self, fullname: str) -> importlib.machinery.ModuleSpec | None:
        source, _ = _paths(fullname)
        loader = _SourceLoader(fullname, str(source))
        return importlib.util.spec_from_file_location(fullname, source, loader=loader)


class _GuardedLoader(importlib.abc.Loader):
    """Loads a compiled module, or its source when the compiled file does not load.

    A compiled module can fail to load although it is there: its runtime
    library (``librt``) was upgraded or downgraded after the build, a shared
    library is missing, the file is from another build.  Then the first such
    failure switches every planner module not yet loaded to its source, with
    one warning, as long as no compiled module already loaded imports one of
    them (compiled modules call each other's compiled code directly, so such
    a pair cannot be mixed); then the import fails with an
    :class:`ImportError` that says so.
    """

    def __init__(self, fullname: str, path: str) -> None:
        self._ext = importlib.machinery.ExtensionFileLoader(fullname, path)
        self.fell_back = False

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        if _state.get("_fallback"):
            self.fell_back = True
            return None
        try:
            return self._ext.create_module(spec)
        except Exception as exc:
            # Compiled code calls the compiled code of the modules it imports
            # directly; those that could reach a module about to run from
            # source make the switch unsafe.
            later = {n for n in COMPILED_MODULES if n not in sys.modules or n == spec.name}
            loaded = [
                n
                for n in COMPILED_MODULES
                if n in sys.modules and n != spec.name and _imports(n) & later
            ]
            if loaded:
                raise ImportError(
                    f"delta: compiled module {spec.name} does not load ({exc}) while "
                    f"{', '.join(loaded)} already run compiled; reinstall delta "
                    f"(`pip install -e .`) or set {ENV_VAR}=1"
                ) from exc
            _fall_back(f"the compiled {spec.name} does not load ({type(exc).__name__}: {exc})")
            self.fell_back = True
            return None

    def exec_module(self, module: ModuleType) -> None:
        if not self.fell_back:
            self._ext.exec_module(module)
            return
        source, _ = _paths(module.__name__)
        loader = _SourceLoader(module.__name__, str(source))
        module.__file__ = str(source)
        module.__loader__ = loader
        if module.__spec__ is not None:
            module.__spec__.loader = loader
            module.__spec__.origin = str(source)
        loader.exec_module(module)


class _GuardedFinder(_SourceFinder):
    """Finds the compiled planner modules, each with a :class:`_GuardedLoader`."""

    def _spec(self, fullname: str) -> importlib.machinery.ModuleSpec | None:
        _, compiled = _paths(fullname)
        if not compiled:
            return None
        loader = _GuardedLoader(fullname, str(compiled[0]))
        return importlib.util.spec_from_file_location(fullname, compiled[0], loader=loader)


def _imports(name: str) -> frozenset[str]:
    """The compiled modules that module ``name`` imports, directly or not (read from source)."""
    import ast

    got: set[str] = set()
    todo = [name]
    while todo:
        source, _ = _paths(todo.pop())
        try:
            tree = ast.parse(source.read_text(encoding="utf-8"))
        except (OSError, SyntaxError, ValueError):
            return frozenset(COMPILED_MODULES)  # unknown: assume the worst
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                if n in COMPILED_MODULES and n not in got:
                    got.add(n)
                    todo.append(n)
    return frozenset(got)


def _fall_back(reason: str) -> None:
    """Run every planner module from source from now on, with one warning."""
    warnings.warn(
        f"delta: {reason}; running the pure-Python planner (same results, slower). "
        f"Reinstall delta (`pip install -e .`) to rebuild it, or set {ENV_VAR}=1 "
        "to silence this.",
        RuntimeWarning,
        stacklevel=2,
    )
    _state["_fallback"] = reason
    for name in COMPILED_MODULES:
        _state[name] = f"source ({reason})"


def _stale() -> list[str]:
    """Compiled modules older than their sources.

    A module's build time is that of its newest compiled file, counting the
    shared library of the whole group (``delta_native__mypyc*``): an
    incremental rebuild only rewrites that library, not the per-module stubs.
    """
    group = [p.stat().st_mtime for p in _ROOT.glob(f"{_GROUP}__mypyc*") if p.is_file()]
    out = []
    for name in COMPILED_MODULES:
        source, compiled = _paths(name)
        if compiled and source.is_file():
            built = max([p.stat().st_mtime for p in compiled] + group)
            if source.stat().st_mtime > built + _SLACK_S:
                out.append(name)
    return out


def activate() -> None:
    """Decide once, before the planner modules are imported, which files they load from.

    Runs when this module is imported, which ``delta/__init__.py`` does
    first; later calls do nothing.
    """
    if _state:
        return
    have = [n for n in COMPILED_MODULES if _paths(n)[1]]
    if not have:
        if not any(n in sys.modules for n in COMPILED_MODULES):
            sys.meta_path.insert(0, _SourceFinder(COMPILED_MODULES))
        _state.update(dict.fromkeys(COMPILED_MODULES, "source (not compiled)"))
        return
    reason = ""
    if os.environ.get(ENV_VAR, "").strip().lower() in ("1", "true", "yes", "on"):
        reason = f"{ENV_VAR} is set"
    else:
        stale = _stale()
        if stale:
            reason = f"source newer than the compiled module: {', '.join(stale)}"
            warnings.warn(
                f"delta: {reason}; running the pure-Python planner. Rebuild with "
                f"`pip install -e .` or set {ENV_VAR}=1 to silence this.",
                RuntimeWarning,
                stacklevel=2,
            )
    if reason:
        loaded = [n for n in COMPILED_MODULES if n in sys.modules]
        if loaded:  # too late to switch: keep what is loaded, say so
            reason = f"{reason}, but already imported compiled: {', '.join(loaded)}"
        else:
            sys.meta_path.insert(0, _SourceFinder(COMPILED_MODULES))
        _state.update(dict.fromkeys(COMPILED_MODULES, f"source ({reason})"))
        return
    for name in COMPILED_MODULES:
        _state[name] = "compiled" if name in have else "source (not compiled)"
    if not any(n in sys.modules for n in COMPILED_MODULES):
        sys.meta_path.insert(0, _GuardedFinder(have))


def status() -> dict[str, str]:
    """Each compiled-module name -> ``"compiled"`` or ``"source (why)"``.

    For a module already imported, the answer is read off the loaded module.
    """
    activate()
    out = {k: v for k, v in _state.items() if k in COMPILED_MODULES}
    for name in COMPILED_MODULES:
        mod = sys.modules.get(name)
        if mod is not None and is_compiled(mod):
            out[name] = "compiled"
    return out


def checkpoint() -> None:
    """Let pending Python signal handlers run (and raise); compiled loops call this.

    Code compiled by mypyc executes no bytecode, and CPython runs signal
    handlers (``KeyboardInterrupt`` on Ctrl-C, ``SIGALRM``, ``SIGXCPU``) only
    between bytecodes, so a compiled search would not notice them until it
    ended.  Calling this pure-Python function from the search loop (once per
    expansion) gives the interpreter that chance.  This module is never
    compiled.
    """
    return None


def is_compiled(module: ModuleType) -> bool:
    """True if ``module`` was loaded from an extension module."""
    loader = getattr(module, "__loader__", None)
    if isinstance(loader, _GuardedLoader):
        return not loader.fell_back
    return isinstance(loader, importlib.machinery.ExtensionFileLoader)


activate()
