"""Call a function of a Python program inside the sandbox and report what happened.

``delta sandbox PROGRAM.py --function NAME --args JSON`` calls
``NAME(**args)`` in OS isolation (bubblewrap where installed, else util-linux
``unshare``): the program sees only the Python installation, its own file and
a small scratch folder, has no network, no secrets of the environment, and
nothing it starts outlives the run.  It prints the function's JSON value
(and, on stderr, the status, the error and the program's own output), or
with ``--json`` one object: ``status``, ``value``, ``stdout``, ``stderr``,
``error``, ``isolation``, ``wall_s`` and more (see ``docs/sandbox.md``).

Exit codes: 0 the function returned (``ok``); 1 it raised, exited or
returned something with no JSON form (``error``, or ``ok`` with
``serialisable: false``); 2 bad input (unreadable program, ``--args`` not a
JSON object, a limit out of range); 12 a time or memory limit was reached
(``timeout``, ``memory``); 15 the program was killed by a signal
(``killed``); 16 no OS isolation is available and ``--allow-unisolated`` was
not given (``refused``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from delta.errors import Diagnostic, InputError
from delta.sandbox import Policy, run_function

__all__ = ["EXIT_CODES", "configure", "run"]

#: Exit code of each result status (``ok`` without a JSON value exits with 1).
EXIT_CODES = {"ok": 0, "error": 1, "timeout": 12, "memory": 12, "killed": 15, "refused": 16}
#: Largest program file read, in bytes.
MAX_PROGRAM_BYTES = 4 << 20


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``sandbox`` arguments."""
    parser.add_argument("program", type=Path, help="the Python file to load (UTF-8)")
    parser.add_argument("--function", required=True, metavar="NAME", help="function to call")
    parser.add_argument(
        "--args",
        default="{}",
        metavar="JSON",
        help="keyword arguments as a JSON object (default: {})",
    )
    parser.add_argument(
        "--time-limit", type=float, default=10.0, metavar="S", help="wall-clock seconds (10)"
    )
    parser.add_argument(
        "--memory-mb", type=int, default=1024, metavar="M", help="memory limit in MB (1024)"
    )
    parser.add_argument(
        "--scratch-mb", type=int, default=8, metavar="N", help="scratch folder size in MB (8)"
    )
    parser.add_argument(
        "--processes", type=int, default=16, metavar="N", help="processes and threads (16)"
    )
    parser.add_argument(
        "--output-bytes",
        type=int,
        default=64 * 1024,
        metavar="N",
        help="bytes of stdout and of stderr kept (65536)",
    )
    parser.add_argument(
        "--isolation",
        choices=("auto", "bwrap", "unshare", "none"),
        default="auto",
        help="launcher (default: auto, bubblewrap where it works, else unshare)",
    )
    parser.add_argument(
        "--allow-unisolated",
        action="store_true",
        help="run without OS isolation when none is available (the result says so)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _program(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(
            diagnostics=[Diagnostic(f"cannot read the program: {e.strerror}", file=str(path))]
        ) from None
    if len(data) > MAX_PROGRAM_BYTES:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"the program has {len(data)} bytes, more than {MAX_PROGRAM_BYTES}",
                    file=str(path),
                )
            ]
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"the program is not UTF-8 text (byte {e.start})",
                    file=str(path),
                    expected="a UTF-8 Python source file",
                )
            ]
        ) from None


def _arguments(text: str) -> dict[str, object]:
    try:
        value = json.loads(text)
    except RecursionError:
        raise InputError(
            diagnostics=[Diagnostic("--args is nested too deeply", file="--args")]
        ) from None
    except json.JSONDecodeError as e:
        lines = text.splitlines() or [""]
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"--args is not JSON: {e.msg}",
                    file="--args",
                    line=e.lineno,
                    column=e.colno,
                    text=lines[min(e.lineno, len(lines)) - 1],
                    expected='a JSON object of keyword arguments, e.g. {"n": 3}',
                )
            ]
        ) from None
    if not isinstance(value, dict):
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"--args is a JSON {type(value).__name__}, not an object",
                    file="--args",
                    text=text[:200],
                    expected='a JSON object of keyword arguments, e.g. {"n": 3}',
                )
            ]
        )
    return value


def _policy(args: argparse.Namespace) -> Policy:
    try:
        return Policy(
            time_limit=args.time_limit,
            memory_mb=args.memory_mb,
            scratch_mb=args.scratch_mb,
            processes=args.processes,
            output_bytes=args.output_bytes,
        )
    except InputError as e:  # name the options, not the fields
        raise InputError(
            diagnostics=[
                Diagnostic(
                    d.message.replace(f"{d.path}=", f"--{(d.path or '').replace('_', '-')} "),
                    file="--" + (d.path or "").replace("_", "-"),
                    text=d.text,
                    expected=d.expected,
                )
                for d in e.diagnostics
            ]
        ) from None


_CONTROL = {c: f"\\x{c:02x}" for c in [*range(0x20), *range(0x7F, 0xA0)] if c not in (9, 10)}
# bidirectional overrides and isolates, which reorder what a terminal shows
_CONTROL.update(
    {
        c: f"\\u{c:04x}"
        for c in (0x061C, 0x200E, 0x200F, *range(0x202A, 0x202F), *range(0x2066, 0x206A))
    }
)


def _printable(text: str) -> str:
    """``text`` with control characters escaped: the program's output must not drive the
    user's terminal (escape sequences, carriage returns that hide lines, bidi overrides)."""
    return text.translate(_CONTROL)


def _quoted(text: str) -> str:
    """Text the program controls, escaped and with every line marked ``| ``, so that it can
    never pass for a line of delta's own (a forged ``delta sandbox: ok``)."""
    return "\n".join("| " + line for line in _printable(text).split("\n"))


def run(args: argparse.Namespace) -> int:
    """Run the program in the sandbox and print the result; see the module docstring."""
    source = _program(args.program)
    kwargs = _arguments(args.args)
    policy = _policy(args)
    res = run_function(
        source,
        args.function,
        kwargs,
        policy,
        isolation=args.isolation,
        allow_unisolated=args.allow_unisolated,
    )
    code = EXIT_CODES[res.status]
    if res.status == "ok" and not res.serialisable:
        code = 1
    if args.json:
        sys.stdout.write(json.dumps(res.to_dict()) + "\n")
        return code
    if res.status == "ok" and res.serialisable:
        sys.stdout.write(json.dumps(res.value) + "\n")
    err = sys.stderr
    err.write(f"delta sandbox: {res.status} (isolation: {res.isolation}, {res.wall_s:.2f} s)\n")
    if res.error:
        err.write(_quoted(res.error.rstrip("\n")) + "\n")
    for note in res.notes:
        err.write(f"note: {_printable(note)}\n")
    for label, text in (("stdout", res.stdout), ("stderr", res.stderr)):
        if text:
            err.write(f"--- program {label} ---\n{_quoted(text.rstrip(chr(10)))}\n")
    return code
