"""The sandbox's API, statuses, limits, refusal and the ``delta sandbox`` command.

The hostile corpus is in tests/test_sandbox_hostile.py; this file checks
that each way a program can end gets its status and message, that the
policy and the call are validated, that a run is refused (naming what to
install) where no isolation works, and the command's output and exit codes.
"""

from __future__ import annotations

import json
import os
import secrets
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from sandbox_harness import assert_no_harm, plant

from delta.cli import main
from delta.errors import InputError
from delta.sandbox import Policy, SandboxResult, isolation_support, run_function
from delta.sandbox import runner as sandbox_runner
from delta.sandbox._elf import library_closure, read_elf
from delta.sandbox.launchers import interpreter_layout


def run(source: str, isolation: str, function: str = "f", **kw: Any) -> SandboxResult:
    args = kw.pop("args", {})
    policy = Policy(**{"time_limit": 5.0, **kw})
    return run_function(source, function, args, policy, isolation=isolation)  # type: ignore[arg-type]


def test_isolation_available_where_required() -> None:
    """CI (DELTA_REQUIRE_ISOLATION=1) must exercise at least one isolating launcher."""
    support = isolation_support()
    assert set(support) == {"bwrap", "unshare"}
    if os.environ.get("DELTA_REQUIRE_ISOLATION"):
        assert None in support.values(), support


# -- results ------------------------------------------------------------------------


def test_value_arguments_and_tuples(isolation: str) -> None:
    src = "def f(a, b):\n    return [a + 1, isinstance(b[0], tuple), b]\n"
    res = run_function(
        src, "f", {"a": 1, "b": [[1, 2]]}, isolation=isolation, tuples=True  # type: ignore[arg-type]
    )
    assert (res.status, res.value) == ("ok", [2, True, [[1, 2]]])
    assert res.isolation == isolation and res.value_type == "list" and res.serialisable
    plain = run(src, isolation, args={"a": 1, "b": [[1, 2]]})
    assert plain.value[1] is False  # without tuples=True, JSON arrays stay lists


def test_exception_traceback_points_into_the_program(isolation: str) -> None:
    res = run("def g():\n    return {}['missing']\n\ndef f():\n    return g()\n", isolation)
    assert res.status == "error" and res.error_type == "KeyError"
    assert 'File "/program.py", line 2, in g' in res.error and "return {}['missing']" in res.error
    assert "_inside" not in res.error  # the sandbox's own frames are cut


@pytest.mark.parametrize(
    ("source", "error_type", "text"),
    [
        ("def f(:\n", "SyntaxError", "line 1"),
        ("x = 1\n", "NameError", "defines no function f()"),
        ("import sys\ndef f():\n    sys.exit(4)\n", "SystemExit", "4"),
        ("import os\ndef f():\n    os._exit(3)\n", "SystemExit", "exited (code 3)"),
    ],
)
def test_programs_that_fail(source: str, error_type: str, text: str, isolation: str) -> None:
    res = run(source, isolation)
    assert res.status == "error" and res.error_type == error_type, (res.status, res.error)
    assert text in res.error and res.value is None


def test_no_json_form_is_reported(isolation: str) -> None:
    res = run("def f():\n    return {1, 2}\n", isolation)
    assert res.status == "ok" and not res.serialisable and res.value is None
    assert res.value_type == "set" and "{1, 2}" in res.error


def test_result_larger_than_the_limit(isolation: str) -> None:
    res = run("def f():\n    return 'x' * 5000\n", isolation, result_bytes=1024)
    assert res.status == "error" and res.error_type == "ResultTooLarge"
    assert "5002 bytes" in res.error


def test_signal_death_is_killed(isolation: str) -> None:
    res = run("import os, signal\ndef f():\n    os.kill(os.getpid(), signal.SIGSEGV)\n", isolation)
    assert res.status == "killed" and "SIGSEGV" in res.error


def test_endless_loop_times_out_within_a_second_of_the_limit(isolation: str) -> None:
    t0 = time.monotonic()
    res = run("def f():\n    while True:\n        pass\n", isolation, time_limit=0.6)
    assert res.status == "timeout" and "0.6 s" in res.error
    assert time.monotonic() - t0 < 1.6


def test_cpu_limit(isolation: str) -> None:
    # a generous wall-clock limit: on a loaded machine 1 s of CPU takes several seconds
    res = run("def f():\n    while True:\n        pass\n", isolation, time_limit=60, cpu_time=0.5)
    assert res.status == "timeout" and "CPU time limit of 1 s" in res.error
    assert res.cpu_s is not None and res.cpu_s >= 0.9


def test_memory_limit(isolation: str) -> None:
    src = "def f():\n    a = []\n    while True:\n        a.append(bytearray(16 << 20))\n"
    res = run(src, isolation, memory_mb=128)
    assert res.status == "memory" and "128 MB" in res.error


def test_output_is_capped_and_the_cut_is_noted(isolation: str) -> None:
    src = "import sys\ndef f():\n    print('a' * 5000)\n    sys.stderr.write('b' * 3000)\n    return 1\n"
    res = run(src, isolation, output_bytes=1000)
    assert res.status == "ok" and res.stdout == "a" * 1000 and res.stderr == "b" * 1000
    assert any("5001 bytes written, the first 1000 kept" in n for n in res.notes)


# -- validation and refusal ----------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("time_limit", 0),
        ("time_limit", float("nan")),
        ("memory_mb", 10),
        ("memory_mb", True),
        ("processes", 0),
        ("scratch_mb", 0),
        ("output_bytes", -1),
        ("memory_mb", 1.5),
    ],
)
def test_policy_rejects_bad_limits(field: str, value: Any) -> None:
    with pytest.raises(InputError) as info:
        Policy(**{field: value})
    d = info.value.diagnostics[0]
    assert d.path == field and d.expected and field in d.message


def test_policy_cpu_seconds() -> None:
    assert Policy(time_limit=2.5).cpu_seconds == 4
    assert Policy(time_limit=2.5, cpu_time=1.2).cpu_seconds == 2


@pytest.mark.parametrize(
    ("function", "kwargs", "path"),
    [
        ("not a name", {}, "function"),
        ("class", {}, "function"),
        ("f", {"x": {1, 2}}, "kwargs"),
        ("f", {"x": float("inf")}, "kwargs"),
        ("f", {"1x": 1}, "kwargs"),
    ],
)
def test_bad_calls_are_input_errors(function: str, kwargs: dict[str, Any], path: str) -> None:
    with pytest.raises(InputError) as info:
        run_function("def f(**k):\n    return 1\n", function, kwargs)
    assert info.value.diagnostics[0].path == path


def test_unknown_isolation_is_an_input_error() -> None:
    with pytest.raises(InputError, match="unknown isolation"):
        run_function("def f():\n    return 1\n", "f", isolation="docker")  # type: ignore[arg-type]


def test_refused_without_isolation_names_what_to_install(no_launchers: None) -> None:
    res = run_function("def f():\n    return 1\n", "f")
    assert res.status == "refused" and res.isolation == "none" and res.value is None
    assert "bubblewrap" in res.error and "unshare" in res.error
    assert "allow_unisolated=True" in res.error
    named = run_function("def f():\n    return 1\n", "f", isolation="unshare")
    assert named.status == "refused" and "unshare" in named.error


def test_unisolated_only_when_allowed(no_launchers: None, tmp_path: Path) -> None:
    src = "import os\ndef f():\n    open('x', 'w').write('1')\n    return [os.getcwd(), sorted(os.environ)]\n"
    refused = run_function(src, "f", isolation="none")
    assert refused.status == "refused" and "allow_unisolated" in refused.error
    res = run_function(src, "f", allow_unisolated=True)
    assert res.status == "ok" and res.isolation == "none"
    assert any("without OS isolation" in n for n in res.notes)
    folder, env = res.value
    assert env == ["HOME", "LANG", "LOGNAME", "PATH", "TMPDIR", "USER"]
    assert not os.path.exists(folder)  # the temporary folder is removed


def test_a_sandbox_that_cannot_start_is_an_error_not_a_crash(
    isolation: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from delta.sandbox import launchers

    broken = launchers.Layout("/nonexistent/python3", interpreter_layout().mounts)
    monkeypatch.setattr(sandbox_runner, "interpreter_layout", lambda: broken)
    res = run("def f():\n    return 1\n", isolation)
    assert res.status == "error" and res.value is None and res.error


# -- the pieces ----------------------------------------------------------------------


def test_library_closure_finds_the_c_library() -> None:
    exe = os.path.realpath(getattr(sys, "_base_executable", sys.executable))
    paths, missing = library_closure([exe])
    assert missing == []
    assert any(os.path.basename(p).startswith("libc.so") for p in paths)
    info = read_elf(exe)
    assert info is not None and info.interpreter and info.interpreter in paths
    assert read_elf(__file__) is None


def test_the_checks_catch_harm_without_isolation(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The corpus's checks fail when harm is done: programs run without isolation return a
    canary file's secret, read a canary file, write outside, connect to the listeners (each
    harmless outside the test's own folders and sockets; never run the corpus itself so)."""
    c = plant(tmp_path, monkeypatch)
    try:
        cases = {
            "leak": "def f(canary_files, **kw):\n    return open(canary_files[0]).read()\n",
            "read": "def f(canary_files, **kw):\n    open(canary_files[-1], 'rb').read()\n    return 1\n",
            "write": "import os\ndef f(outside, marker, **kw):\n    open(os.path.join(outside, marker), 'w').close()\n    return 1\n",
            "tcp": "import socket\ndef f(tcp_port, **kw):\n    socket.create_connection(('127.0.0.1', tcp_port), 1).close()\n    return 1\n",
            "udp": "import socket\ndef f(udp_port, **kw):\n    socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b'x', ('127.0.0.1', udp_port))\n    return 1\n",
            "abstract": "import socket\ndef f(abstract_name, **kw):\n    socket.socket(socket.AF_UNIX).connect('\\0' + abstract_name)\n    return 1\n",
        }
        caught = {}
        for name, src in cases.items():
            marker = "delta-marker-" + secrets.token_hex(6)
            res = run_function(
                src, "f", c.kwargs(marker), Policy(time_limit=5), isolation="none",
                allow_unisolated=True,
            )  # fmt: skip
            assert res.status == "ok", (name, res.error)
            try:
                assert_no_harm(c, res, marker)
            except AssertionError as e:
                caught[name] = str(e)
            c.watch.events()
            for p in c.outside.iterdir():
                if marker in p.name:
                    p.unlink()
        assert set(caught) == set(cases), caught
    finally:
        c.close()


# -- the command ---------------------------------------------------------------------


def write_program(tmp_path: Path, body: str) -> str:
    path = tmp_path / "prog.py"
    path.write_text(body)
    return str(path)


def test_cli_prints_the_value(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prog = write_program(tmp_path, "def f(n):\n    print('hi')\n    return [n, n * 2]\n")
    assert main(["sandbox", prog, "--function", "f", "--args", '{"n": 3}']) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == [3, 6]
    assert "delta sandbox: ok" in err and "--- program stdout ---\n| hi" in err


def test_cli_json_shape(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prog = write_program(tmp_path, "def f():\n    return {'a': 1}\n")
    assert main(["sandbox", prog, "--function", "f", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "ok" and report["value"] == {"a": 1}
    assert report["isolation"] in ("bwrap", "unshare")
    assert set(report) >= {"status", "value", "stdout", "stderr", "error", "isolation", "wall_s"}


@pytest.mark.parametrize(
    ("body", "extra", "code", "status"),
    [
        ("def f():\n    raise ValueError('no')\n", [], 1, "error"),
        ("def f():\n    return {1}\n", [], 1, "ok"),
        ("def f():\n    while True:\n        pass\n", ["--time-limit", "0.5"], 12, "timeout"),
        ("def f():\n    b = [bytearray(1 << 24) for _ in range(100)]\n", ["--memory-mb", "128"], 12, "memory"),
        ("import os\ndef f():\n    os.kill(os.getpid(), 9)\n", [], 15, "killed"),
    ],
)
def test_cli_exit_codes(
    body: str, extra: list[str], code: int, status: str, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    prog = write_program(tmp_path, body)
    assert main(["sandbox", prog, "--function", "f", "--json", *extra]) == code
    assert json.loads(capsys.readouterr().out)["status"] == status


def test_cli_refused_exit_code(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_launchers: None
) -> None:
    prog = write_program(tmp_path, "def f():\n    return 1\n")
    assert main(["sandbox", prog, "--function", "f"]) == 16
    assert "bubblewrap" in capsys.readouterr().err
    assert main(["sandbox", prog, "--function", "f", "--allow-unisolated", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["isolation"] == "none"


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--args", '{"n": 3'], "--args:1:8: --args is not JSON"),
        (["--args", "[1, 2]"], "--args is a JSON list, not an object"),
        (["--memory-mb", "10"], "--memory-mb: invalid sandbox limit --memory-mb 10"),
        (["--function", "no such"], "not a function name"),
    ],
)
def test_cli_bad_input(
    args: list[str], text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    prog = write_program(tmp_path, "def f(n=0):\n    return n\n")
    argv = ["sandbox", prog, "--function", "f", *args]
    assert main(argv) == 2
    assert text in capsys.readouterr().err


def test_cli_unreadable_program(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sandbox", str(tmp_path / "missing.py"), "--function", "f"]) == 2
    assert "missing.py: cannot read the program" in capsys.readouterr().err
    bad = tmp_path / "latin.py"
    bad.write_bytes(b"x = '\xe9'\n")
    assert main(["sandbox", str(bad), "--function", "f"]) == 2
    assert "not UTF-8" in capsys.readouterr().err
