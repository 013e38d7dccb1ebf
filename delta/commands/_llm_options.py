"""The LLM flags shared by ``delta run`` and ``delta eval`` (private).

:func:`add_llm_arguments` adds them to a parser; :func:`llm_config` turns
the parsed values into an :class:`~delta.llm.LLMConfig` (bad values are bad
input: exit 2, naming the flag).  The flags default to ``None`` so that
:func:`given_llm_flags` can tell which ones the user set.
"""

from __future__ import annotations

import argparse
import math
import os
import warnings
from typing import Any

from delta.errors import Diagnostic, InputError, LLMConfigurationError
from delta.llm._redact import key_problem
from delta.llm.config import LLMConfig, LLMWarning
from delta.llm.litellm_backend import MAX_SECONDS

__all__ = ["LLM_FLAGS", "TRANSPORT_FLAGS", "add_llm_arguments", "given_llm_flags", "llm_config"]

_DEFAULTS = LLMConfig("model")

#: (flag, attribute on the parsed arguments), in the order of ``--help``.
LLM_FLAGS: tuple[tuple[str, str], ...] = (
    ("--api-base", "api_base"),
    ("--api-key-env", "api_key_env"),
    ("--temperature", "temperature"),
    ("--max-tokens", "max_tokens"),
    ("--llm-timeout", "llm_timeout"),
    ("--max-retries", "max_retries"),
    ("--deadline", "deadline"),
)
#: The flags that only say how requests are sent (a replay sends none).
TRANSPORT_FLAGS: frozenset[str] = frozenset(
    {"--api-base", "--api-key-env", "--llm-timeout", "--max-retries"}
)


def add_llm_arguments(parser: argparse.ArgumentParser, *, replay: bool = False) -> None:
    """Add the LLM flags (and ``--replay DIR`` when ``replay``) to ``parser``."""
    group = parser.add_argument_group(
        "LLM", "how the model given with --model is called (all passed to litellm)"
    )
    group.add_argument(
        "--api-base",
        metavar="URL",
        help="the server's URL, e.g. http://localhost:8000/v1 for a local vLLM or Ollama "
        "server (default: the provider's)",
    )
    group.add_argument(
        "--api-key-env",
        metavar="NAME",
        help="the environment variable that holds the API key (default: the provider's, "
        "e.g. OPENAI_API_KEY); the key is never written anywhere",
    )
    group.add_argument(
        "--temperature", type=float, metavar="T", help="sampling temperature, 0 to 2"
    )
    group.add_argument("--max-tokens", type=int, metavar="N", help="the longest answer, in tokens")
    group.add_argument(
        "--llm-timeout",
        type=float,
        metavar="S",
        help=f"seconds each request may take (default {_DEFAULTS.timeout:g})",
    )
    group.add_argument(
        "--max-retries",
        type=int,
        metavar="N",
        help="further tries after a rate limit, time-out, refused connection or server error "
        f"(default {_DEFAULTS.max_retries}; authentication errors are never retried)",
    )
    group.add_argument(
        "--deadline",
        type=float,
        metavar="S",
        help="seconds the whole run may take: no request, retry or stage starts after it",
    )
    if replay:
        group.add_argument(
            "--replay",
            metavar="DIR",
            help="answer every LLM call from the transcript a run wrote with --out DIR, "
            "offline, with the recorded model and parameters",
        )


def given_llm_flags(args: argparse.Namespace) -> list[str]:
    """The LLM flags the user set, in ``--help`` order."""
    return [flag for flag, attr in LLM_FLAGS if getattr(args, attr, None) is not None]


def _bad(flag: str, value: Any, expected: str, why: str | None = None) -> InputError:
    return InputError(
        diagnostics=[
            Diagnostic(
                f"{flag} {value}: {why or 'invalid value'}", text=str(value), expected=expected
            )
        ]
    )


def check_llm_values(args: argparse.Namespace, *, key: bool = True) -> None:
    """Raise :class:`~delta.errors.InputError` (exit 2) naming the first flag with a bad value.

    ``key``: also require the variable ``--api-key-env`` names to be set (a
    replay, which sends no request, passes ``False``).
    """
    t = args.temperature
    if t is not None and not (math.isfinite(t) and 0 <= t <= 2):
        raise _bad("--temperature", t, "a number from 0 to 2")
    if args.max_tokens is not None and args.max_tokens < 1:
        raise _bad("--max-tokens", args.max_tokens, "a positive number of tokens")
    for flag, value, most in (
        ("--llm-timeout", args.llm_timeout, MAX_SECONDS),
        ("--deadline", args.deadline, math.inf),
    ):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise _bad(flag, value, "a number of seconds > 0")
        if value is not None and value > most:
            raise _bad(flag, value, f"a number of seconds > 0 and at most {most:.0f}")
    if args.max_retries is not None and args.max_retries < 0:
        raise _bad("--max-retries", args.max_retries, "0 or more")
    base = args.api_base
    if base is not None and not base.startswith(("http://", "https://")):
        raise _bad("--api-base", base, "an http:// or https:// URL, e.g. http://localhost:8000/v1")
    name = args.api_key_env
    if key and name is not None and not os.environ.get(name):
        raise _bad(
            "--api-key-env",
            name,
            "the name of a set environment variable",
            why=f"the environment variable {name} is not set (or is empty)",
        )
    problem = key_problem(os.environ.get(name) or "") if key and name is not None else None
    if problem is not None:
        raise _bad(
            "--api-key-env",
            name,
            "a variable holding the key alone, without spaces or line breaks",
            why=f"the API key in ${name} cannot be sent in an HTTP header: {problem}",
        )


def llm_config(
    args: argparse.Namespace,
    *,
    model: str | None,
    litellm: bool = True,
    deadline_used: bool = False,
) -> LLMConfig | None:
    """The :class:`~delta.llm.LLMConfig` of the parsed flags for ``model``.

    ``None`` when there is no litellm model (``model`` is ``None`` or
    ``litellm`` is false, e.g. for a scripted or simulated model); flags given
    anyway are then reported with an :class:`~delta.llm.LLMWarning`, except
    ``--deadline`` when the caller bounds the run with it (``deadline_used``).
    Bad values raise :class:`~delta.errors.InputError` (exit 2).
    """
    check_llm_values(args)
    if model is None or not litellm:
        ignored = [f for f in given_llm_flags(args) if not (deadline_used and f == "--deadline")]
        if ignored:
            what = f"--model {model}" if model is not None else "the offline pipeline"
            warnings.warn(
                f"{', '.join(ignored)} ignored: {what} calls no litellm model",
                LLMWarning,
                stacklevel=2,
            )
        return None
    try:
        return LLMConfig(
            model,
            api_base=args.api_base,
            api_key_env=args.api_key_env,
            temperature=args.temperature,
            max_tokens=args.max_tokens,
            timeout=args.llm_timeout if args.llm_timeout is not None else _DEFAULTS.timeout,
            max_retries=args.max_retries if args.max_retries is not None else _DEFAULTS.max_retries,
            deadline=args.deadline,
        )
    except LLMConfigurationError as e:  # values were checked above: the model string is bad
        raise InputError(
            diagnostics=[Diagnostic(f"--model: {e}", text=model, expected="e.g. openai/gpt-4o")]
        ) from None
