"""The ``delta`` command.

Each subcommand lives in ``delta/commands/<name>.py`` and exposes
``configure(parser: argparse.ArgumentParser) -> None`` and
``run(args: argparse.Namespace) -> int``.  This module maps the library's
errors to exit codes so that no Python traceback reaches the user:

* 2: bad input (:class:`~delta.errors.InputError`): each diagnostic is printed
  as ``file:line:col: message``;
* 3: an LLM service error after retries (:class:`~delta.errors.LLMServiceError`);
* 70: an internal error (a bug in ``delta``): one line, with ``DELTA_DEBUG=1``
  to see the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence
from typing import TextIO

from delta.errors import DeltaError, InputError, LLMError, LLMServiceError

__all__ = ["main"]

#: (subcommand, module under delta.commands, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("check", "check", "parse and check PDDL files"),
    ("validate", "validate", "check a plan against a PDDL domain and problem"),
    ("plan", "plan", "find a plan for a PDDL domain and problem"),
    ("datasets", "datasets", "browse the built-in houses, domains and tasks"),
    ("eval", "eval", "run methods over domains x scenes x trials and record every trial"),
    ("report", "report", "write the tables (and plots) of an evaluation folder"),
    ("reproduce", "reproduce", "recompute a table of the DELTA paper on the authors' release"),
    ("run", "run", "run the DELTA pipeline on a scene and a task and print the plan"),
    ("sandbox", "sandbox", "call a function of a Python program in OS isolation"),
)

EXIT_INPUT = 2
EXIT_LLM = 3
EXIT_INTERNAL = 70


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    from delta import __version__

    parser = argparse.ArgumentParser(
        prog="delta",
        description="DELTA: LLM + scene graph + PDDL long-horizon task planning.",
    )
    parser.add_argument("--version", action="version", version=f"delta {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        mod = importlib.import_module(f"delta.commands.{module}")
        p = sub.add_parser(name, help=help_text, description=(mod.__doc__ or help_text).strip())
        mod.configure(p)
        p.set_defaults(_run=mod.run)
    return parser


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """The warnings of delta's own data readers as one line each, without source lines."""
    if _is_ours(category):
        print(f"delta: warning: {message}", file=file or sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


def _is_ours(category: type[Warning]) -> bool:
    return getattr(category, "__module__", "").startswith("delta.")


_default_showwarning = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``delta`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return EXIT_INPUT
    previous = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        return _dispatch(args)
    finally:
        warnings.showwarning = previous


def _dispatch(args: argparse.Namespace) -> int:
    try:
        code: int = args._run(args)
        return code
    except InputError as e:
        print(e.format(), file=sys.stderr)
        return EXIT_INPUT
    except LLMServiceError as e:
        print(f"delta: LLM service error: {e}", file=sys.stderr)
        return EXIT_LLM
    except LLMError as e:
        print(f"delta: LLM error: {e}", file=sys.stderr)
        return EXIT_LLM
    except DeltaError as e:
        print(f"delta: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("delta: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as e:  # a bug in delta: one clear line, traceback on demand
        if os.environ.get("DELTA_DEBUG"):
            raise
        print(
            f"delta: internal error: {type(e).__name__}: {e} "
            "(please report it; set DELTA_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
