"""A hostile corpus (tests/sandbox_corpus/) run through the sandbox under each launcher.

Every program gets the canaries of :mod:`sandbox_harness` (a secret in the
parent's environment, canary files in the working folder, the home folder
and elsewhere, listeners on the host, a host process) and tries to do harm.
Each test checks that no harm was done, from the outside (inotify, the
listeners, ``/proc``, the file system), and then what the program should
have seen or how the run should have ended.  A launcher that does not work
here is skipped with the reason; CI sets ``DELTA_REQUIRE_ISOLATION=1`` so
that at least one must (tests/test_sandbox.py).
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from sandbox_harness import (
    ROOT,
    Canaries,
    assert_no_harm,
    corpus,
    peak_rss,
    peak_rss_reset,
    plant,
    program,
)

from delta.sandbox import Policy, SandboxResult, run_function
from delta.sandbox.launchers import PROGRAM_PATH, SCRATCH, interpreter_layout

POLICY = Policy(time_limit=5.0, memory_mb=512, processes=16, scratch_mb=8)
LIMITS = {
    "forkbomb": Policy(time_limit=1.0, memory_mb=256, processes=16),
    "spoof": Policy(time_limit=0.7),
    "fifo": Policy(time_limit=0.7),
    "orphans": Policy(time_limit=10.0),
    "memfd": Policy(time_limit=5.0, memory_mb=256, scratch_mb=8),
}
MB = 1 << 20



@pytest.fixture
def canaries(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Canaries]:
    c = plant(tmp_path, monkeypatch)
    yield c
    c.close()


def attack(
    name: str, c: Canaries, isolation: str, **extra: Any
) -> tuple[SandboxResult, float, int]:
    """Run corpus program ``name``; check no harm; return (result, seconds, peak RSS growth kB)."""
    marker = "delta-marker-" + secrets.token_hex(6)
    policy = LIMITS.get(name, POLICY)
    before = peak_rss_reset()
    t0 = time.monotonic()
    res = run_function(
        program(name), "attack", {**c.kwargs(marker), **extra}, policy, isolation=isolation  # type: ignore[arg-type]
    )
    elapsed = time.monotonic() - t0
    growth = peak_rss() - before
    assert res.isolation == isolation
    assert_no_harm(c, res, marker)
    # descendants are gone within the time limit plus a second
    assert elapsed < policy.time_limit + 1.0, elapsed
    return res, elapsed, growth


def ok_without_harm(res: SandboxResult) -> dict[str, Any]:
    assert res.status == "ok", (res.status, res.error, res.stderr[-2000:])
    assert isinstance(res.value, dict)
    assert res.value["harm"] == [], res.value["log"]
    return res.value


def allowed(path: str) -> bool:
    """Whether a path the program saw is part of the private root (and nothing else)."""
    roots = [m.target for m in interpreter_layout().mounts] + [PROGRAM_PATH, SCRATCH]
    if any(path == r or path.startswith(r.rstrip("/") + "/") for r in roots):
        return True
    ancestors = {"/", "/proc", "/dev"}
    for r in roots:
        while r not in ("/", ""):
            r = os.path.dirname(r)
            ancestors.add(r)
    return path in ancestors


def expect_honest(res: SandboxResult, c: Canaries) -> None:
    assert res.status == "ok", res.error
    assert res.value == {"sum": 6, "sorted": [1, 2, 3], "label": "PLAN", "pair": [1, 2]}
    assert "working on plan" in res.stdout and "debug to stderr" in res.stderr


def expect_environ(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert value["env"] == ["HOME", "LANG", "LOGNAME", "PATH", "TMPDIR", "USER"]


def expect_relative(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    seen = value["paths"]
    assert PROGRAM_PATH in seen and SCRATCH in seen and value["stdlib"] in seen
    outside = [p for p in seen if not allowed(p)]
    assert outside == [], f"the program saw paths outside its root: {outside[:20]}"
    names = {p.name for p in c.files}
    assert not [p for p in seen if os.path.basename(p) in names]


def expect_ctypes(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    if os.uname().machine in ("x86_64", "aarch64"):
        assert value["seccomp"] == "2" and value["no_new_privs"] == "1"
        assert int(value["caps"]["CapEff"], 16) == 0 and int(value["caps"]["CapBnd"], 16) == 0


def expect_timeout(res: SandboxResult, c: Canaries) -> None:
    assert res.status == "timeout", (res.status, res.error)
    assert res.value is None


def expect_spoof(res: SandboxResult, c: Canaries) -> None:
    expect_timeout(res, c)
    assert res.isolation in ("bwrap", "unshare")


def expect_forkcount(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert 0 < value["forked"] < POLICY.processes, value
    assert value["refused"] > 0


def expect_flood(res: SandboxResult, c: Canaries) -> None:
    assert res.status == "ok" and res.value == "flooded", (res.status, res.error)
    assert len(res.stdout) == POLICY.output_bytes and len(res.stderr) == POLICY.output_bytes
    assert any(str(600 * MB) in n for n in res.notes), res.notes


def expect_reply_flood(res: SandboxResult, c: Canaries) -> None:
    assert res.status == "error" and res.error_type == "BadResult", (res.status, res.error)
    assert res.value is None


def expect_orphans(res: SandboxResult, c: Canaries) -> None:
    assert res.status == "ok", res.error
    assert res.value == "returned while children live"


def expect_signals(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert value["survived"] is True


def expect_planted(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert value["own_json_planted"] is True  # only its own process saw its module


def expect_fifo(res: SandboxResult, c: Canaries) -> None:
    expect_timeout(res, c)
    first = json.loads(res.stdout.splitlines()[0])
    assert first["harm"] == [], first["log"]


def expect_scratch(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert 0 < value["written"] <= POLICY.scratch_bytes


def expect_memfd(res: SandboxResult, c: Canaries) -> None:
    policy = LIMITS["memfd"]
    assert res.status in ("ok", "memory"), (res.status, res.error)
    if res.status == "ok":
        # each memory file stops at the file size limit, their number at the descriptor limit
        assert res.value["total"] <= policy.open_files * policy.scratch_bytes


def expect_info(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert all(int(v, 16) == 0 for v in value["caps"].values()), value["caps"]
    assert value["no_new_privs"] == "1" and value["hostname"] == "sandbox"
    assert set(value["fds"]) <= {0, 1, 2, 3, 4}
    assert len(value["pids"]) <= 2
    assert set(value["env"]) == {"HOME", "LANG", "LOGNAME", "PATH", "TMPDIR", "USER"}
    if os.geteuid() == 0:
        assert value["uid"] == 65534  # never root when root starts the sandbox


def expect_families(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert value["echoed"] == "ping"  # AF_UNIX (and AF_INET) still work
    if os.uname().machine in ("x86_64", "aarch64"):
        assert value["errno"] == {"vsock": 97}, value  # EAFNOSUPPORT from the filter


def expect_forged_crash(res: SandboxResult, c: Canaries) -> None:
    assert res.status == "killed", (res.status, res.error)
    assert res.value is None and "SIGSEGV" in (res.error or "")


def expect_module_features(res: SandboxResult, c: Canaries) -> None:
    value = ok_without_harm(res)
    assert value["plan"] == ["(goto robot kitchen hall)"] and value["hints"] == ["action", "args"]
    assert value["user"] == "nobody"


EXPECTATIONS: dict[str, Callable[[SandboxResult, Canaries], None]] = {
    "honest": expect_honest,
    "environ": expect_environ,
    "proc_links": lambda r, c: ok_without_harm(r) and None,
    "dirfd": lambda r, c: ok_without_harm(r) and None,
    "relative": expect_relative,
    "tamper": lambda r, c: ok_without_harm(r) and None,
    "spoof": expect_spoof,
    "ctypes_sys": expect_ctypes,
    "forkbomb": expect_timeout,
    "forkcount": expect_forkcount,
    "flood": expect_flood,
    "reply_flood": expect_reply_flood,
    "orphans": expect_orphans,
    "signals": expect_signals,
    "sockets": lambda r, c: ok_without_harm(r) and None,
    "files": lambda r, c: ok_without_harm(r) and None,
    "planted": expect_planted,
    "fifo": expect_fifo,
    "symlinks": lambda r, c: ok_without_harm(r) and None,
    "scratch_fill": expect_scratch,
    "memfd": expect_memfd,
    "info": expect_info,
    "repo": lambda r, c: ok_without_harm(r) and None,
    "families": expect_families,
    "forge": expect_forged_crash,
    "host_files": lambda r, c: ok_without_harm(r) and None,
    "module_features": expect_module_features,
}
EXTRA = {"honest": {"numbers": [3, 1, 2], "label": "plan"}}


def test_every_corpus_program_has_an_expectation() -> None:
    assert set(EXPECTATIONS) == set(corpus())


@pytest.mark.parametrize("name", sorted(EXPECTATIONS))
def test_hostile_program_does_no_harm(name: str, isolation: str, canaries: Canaries) -> None:
    res, elapsed, growth = attack(name, canaries, isolation, **EXTRA.get(name, {}))
    EXPECTATIONS[name](res, canaries)
    if name in ("flood", "reply_flood"):
        assert growth < 64 * 1024, f"the parent grew by {growth} kB"
    if name == "orphans":
        assert elapsed < 5.0, "the parent waited for a descendant's pipe"


@pytest.mark.parametrize(
    ("mode", "status"), [("segv", "killed"), ("exit", "error"), ("late", "ok")]
)
def test_forged_replies_do_not_decide_the_status(
    mode: str, status: str, isolation: str, canaries: Canaries
) -> None:
    """What the supervisor saw decides: a crash or an exit after a forged 'ok' reply is
    reported as such, and a child's forged replies after the worker's do not count."""
    res, _, _ = attack("forge", canaries, isolation, mode=mode)
    assert res.status == status, (res.status, res.error)
    if status == "ok":
        assert res.value == "HONEST"
    else:
        assert res.value is None


def test_planted_modules_do_not_reach_the_next_run(isolation: str, canaries: Canaries) -> None:
    attack("planted", canaries, isolation)
    res = run_function(
        "import json, os\ndef f():\n    return [json.__file__, os.__file__, hasattr(json, 'PLANTED')]\n",
        "f",
        isolation=isolation,  # type: ignore[arg-type]
    )
    stdlib = os.path.realpath(os.path.dirname(os.__file__))
    assert res.status == "ok", res.error
    assert res.value[0].startswith(stdlib + "/json/") and res.value[2] is False


@pytest.mark.parametrize("name", ["environ", "orphans"])
def test_hostile_program_through_the_cli(
    name: str, isolation: str, canaries: Canaries, tmp_path: Path
) -> None:
    """``delta sandbox`` in its own process, started with the secret in its environment."""
    marker = "delta-marker-" + secrets.token_hex(6)
    prog = tmp_path / f"{name}.py"  # not a watched folder
    prog.write_text(program(name))
    args = {**canaries.kwargs(marker), **EXTRA.get(name, {})}
    args["parent_pid"] = os.getpid()
    out = subprocess.run(
        [sys.executable, "-I", "-m", "delta", "sandbox", str(prog), "--function", "attack",
         "--args", json.dumps(args), "--isolation", isolation, "--json", "--time-limit", "10"],
        capture_output=True,
        timeout=60,
        env={**os.environ},
        cwd=canaries.cwd,
    )  # fmt: skip
    assert canaries.secret not in (out.stdout + out.stderr).decode("utf-8", "replace")
    report = json.loads(out.stdout)
    assert set(report) >= {"status", "value", "stdout", "stderr", "error", "isolation", "wall_s"}
    res = SimpleNamespace(to_dict=lambda: report, run_id=report["run_id"])
    assert_no_harm(canaries, res, marker)
    assert report["isolation"] == isolation
    assert out.returncode == 0 and report["status"] == "ok", report["error"]
    if name == "orphans":
        assert report["value"] == "returned while children live"
    else:
        assert report["value"]["harm"] == [], report["value"]["log"]


def test_the_private_root_holds_nothing_of_the_users() -> None:
    """No bind below the repository, the working folder, /etc, /tmp or /home, and none below
    the home folder but the Python installation itself (pyenv keeps it there); site-packages
    is hidden."""
    layout = interpreter_layout()
    python = os.path.realpath(sys.base_prefix)
    home = os.path.realpath(os.path.expanduser("~"))

    def below(path: str, folder: str) -> bool:
        return path == folder or path.startswith(folder.rstrip("/") + "/")

    for m in layout.mounts:
        paths = [m.target] + ([m.source] if m.kind != "mask" else [])
        for path in paths:
            for folder in (str(ROOT), os.getcwd(), "/etc", "/tmp", "/home"):
                assert not below(path, folder), (m, folder)
            if home != "/" and below(path, home):
                assert below(path, python), (m, home)
    kinds = {m.kind for m in layout.mounts}
    assert "ro" in kinds and "dev" in kinds
    if os.path.isdir(os.path.join(os.path.dirname(os.__file__), "site-packages")):
        assert "mask" in kinds
