"""Build script: compiles the planner's hot modules with mypyc where it can.

Everything else about the package is in ``pyproject.toml``.  The modules in
``delta._native.COMPILED_MODULES`` are plain typed Python; with a C compiler
and mypyc (in mypy, a build requirement) they are also built as extension
modules, which run the planner two to three times faster.  Without a
compiler, or with ``DELTA_PURE_PYTHON=1`` set at install time, the build
skips them and the package is pure Python (same results, slower).
"""

from __future__ import annotations

import ast
import os
import sys
from pathlib import Path
from typing import Any

from setuptools import setup
from setuptools.command.build_ext import build_ext


def _compiled_sources() -> list[str]:
    """The files of ``delta._native.COMPILED_MODULES`` (read without importing delta)."""
    tree = ast.parse((Path(__file__).parent / "delta" / "_native.py").read_text())
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(target, ast.Name) and target.id == "COMPILED_MODULES" and node.value:
            names = ast.literal_eval(node.value)
            return [name.replace(".", "/") + ".py" for name in names]
    raise RuntimeError("delta/_native.py defines no COMPILED_MODULES")


def _pure() -> bool:
    return os.environ.get("DELTA_PURE_PYTHON", "").strip().lower() in ("1", "true", "yes", "on")


class _OptionalBuildExt(build_ext):
    """``build_ext`` that falls back to pure Python instead of failing the install."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # no compiler, no headers, ...
            print(f"delta: not compiled ({exc}); the planner runs as pure Python", file=sys.stderr)

    def build_extension(self, ext: Any) -> None:
        try:
            super().build_extension(ext)
        except Exception as exc:
            print(f"delta: {ext.name} not compiled ({exc}); pure Python", file=sys.stderr)


def _ext_modules() -> list[Any]:
    if _pure():
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:
        print("delta: mypyc not available; the planner runs as pure Python", file=sys.stderr)
        return []
    # The type check that mypyc needs looks at the compiled modules only
    # (imports of the rest are skipped): the build needs no runtime dependency.
    flags = ["--config-file", os.devnull, "--follow-imports=skip", "--ignore-missing-imports"]
    try:
        return list(
            mypycify([*flags, *_compiled_sources()], opt_level="3", group_name="delta_native")
        )
    except (Exception, SystemExit) as exc:  # mypyc reports type errors by exiting
        print(f"delta: mypyc failed ({exc!r}); the planner runs as pure Python", file=sys.stderr)
        return []


#: Runtime dependencies (``pyproject.toml`` declares them dynamic).
DEPENDENCIES = [
    "pydantic>=2.5",
    "pyparsing>=3.1",
    "networkx>=3.0",
    "jinja2>=3.1",
    "litellm>=1.40",
    "mypy_extensions>=1.0",
    # delta.evaluation: Wilson intervals and exact McNemar tests; the progress display
    "scipy>=1.11",
    "tqdm>=4.66",
]


def _librt_requirement(compiled: bool) -> str:
    """The runtime library of mypyc's native-int vectors, as the install needs it.

    Compiled code is tied to the ``librt`` it was built against (its native
    interface may change between releases), so a compiled build pins that
    version; a pure-Python build only needs some ``librt`` (from source the
    planner does not even import it).
    """
    if compiled:
        try:
            from importlib.metadata import version

            return f"librt=={version('librt')}"
        except Exception as exc:  # librt not importable in the build environment
            print(f"delta: cannot read the build's librt version ({exc})", file=sys.stderr)
    return "librt>=0.16"


_EXTENSIONS = _ext_modules()
setup(
    ext_modules=_EXTENSIONS,
    cmdclass={"build_ext": _OptionalBuildExt},
    install_requires=[*DEPENDENCIES, _librt_requirement(bool(_EXTENSIONS))],
)
