"""Where the trials of a study run: local worker processes, or the tasks of a Ray cluster.

Both executors take a module-level function and a list of argument tuples
and yield ``(index, status, value)`` as the calls finish, in the order they
finish: ``status`` is ``"ok"`` (``value`` is the function's result) or
``"crash"`` (``value`` is the exception's one-line description).  The
runner appends each record to ``results.jsonl`` the moment it arrives.

* :class:`LocalExecutor` (``executor="local"``, the default): with one
  worker the calls run one after the other in this process; with ``N > 1``
  in ``N`` worker processes (``spawn``).  Each worker asks the kernel to
  kill it when the main process dies (``PR_SET_PDEATHSIG`` on Linux) and
  also checks its parent twice a second, so none goes on after a
  ``SIGKILL`` of the main process alone; workers ignore ``SIGINT`` (the main
  process stops them).
* :class:`RayExecutor` (``executor="ray"``, ``pip install
  "delta-planning[ray]"``): each call is a Ray task (one CPU, no retries).
  Without an address it starts a local Ray cluster of ``workers`` CPUs for
  the run (``ray start --head --block`` under the guardian of
  :mod:`delta.evaluation._reaper`, which takes the cluster down with this
  process, even after a ``SIGKILL``) and stops it at the end; with an
  address it joins that cluster and leaves it running.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from delta.errors import Diagnostic, InputError

__all__ = ["LocalExecutor", "RayExecutor", "TrialExecutor", "make_executor"]

Outcome = tuple[int, str, Any]

_ROOT = Path(__file__).resolve().parents[2]
#: Seconds to wait for a local Ray cluster to come up.
RAY_START_TIMEOUT_S = 180.0
#: Seconds to wait for it to stop.
RAY_STOP_TIMEOUT_S = 60.0


def _describe(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


def call(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[str, Any]:
    """``("ok", fn(*args))``, or ``("crash", description)`` if it raised an exception."""
    try:
        return "ok", fn(*args)
    except Exception as e:  # one call's bug or bad input: reported, the others go on
        return "crash", _describe(e)


class TrialExecutor:
    """The interface of an executor (see the module docstring)."""

    name = "local"
    workers = 1

    def __enter__(self) -> TrialExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> Iterator[Outcome]:
        """Run ``fn(*args)`` for every ``args`` of ``calls``; yield as they finish."""
        raise NotImplementedError

    @property
    def in_process(self) -> bool:
        """True if the calls run in this process (nothing needs to be picklable)."""
        return False

    def prestart(self) -> None:
        """Start the workers now, without waiting for them (a no-op where that gains nothing)."""

    def close(self) -> None:
        """Stop the workers (and a cluster this executor started)."""


# ---------------------------------------------------------------------------
# Local processes


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(0.5)


def _init_worker(parent: int) -> None:
    """Worker set-up: die with the main process, leave Ctrl-C to it."""
    from delta.evaluation._reaper import die_with_parent

    die_with_parent(signal.SIGKILL)
    if os.getppid() != parent:  # the main process died before the request took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor(TrialExecutor):
    """``workers`` worker processes (``spawn``), or this process for one worker."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))
        self._pool: ProcessPoolExecutor | None = None
        self._interrupted = False

    @property
    def in_process(self) -> bool:
        """One worker: the calls run here."""
        return self.workers == 1

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing

            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(os.getpid(),),
            )
        return self._pool

    def prestart(self) -> None:
        """Spawn the worker processes now, so that they import while the caller works."""
        if not self.in_process:
            pool = self._get_pool()
            for _ in range(self.workers):
                pool.submit(os.getpid)

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> Iterator[Outcome]:
        """See :meth:`TrialExecutor.map`."""
        if self.in_process:
            for i, args in enumerate(calls):
                status, value = call(fn, args)
                yield i, status, value
            return
        pool = self._get_pool()
        futures: dict[Future[tuple[str, Any]], int] = {
            pool.submit(call, fn, args): i for i, args in enumerate(calls)
        }
        left = len(futures)
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    status, value = fut.result()
                except Exception as e:  # the worker died, or the call could not be sent
                    status, value = "crash", _describe(e)
                left -= 1
                yield i, status, value
        finally:
            if left:
                self._interrupted = True
                for fut in futures:
                    fut.cancel()

    def close(self) -> None:
        """Stop the worker processes (at once when a call is still running)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if not self._interrupted:
            pool.shutdown(wait=True)
            return
        # calls may still run: kill the workers rather than wait for them
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.kill()
        for p in procs:
            p.join(timeout=10)


# ---------------------------------------------------------------------------
# Ray


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise InputError(
            diagnostics=[
                Diagnostic(
                    "the ray executor needs Ray, which is not installed",
                    text="--executor ray",
                    expected='pip install "delta-planning[ray]"',
                )
            ]
        ) from None
    return ray


class LocalRayCluster:
    """A Ray head node on this machine for one run, under the guardian of ``_reaper``."""

    def __init__(self, num_cpus: int) -> None:
        self.num_cpus = num_cpus
        self.address: str | None = None
        self.temp_dir: str | None = None
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = RAY_START_TIMEOUT_S) -> str:
        """Start the head node; its address once its control store accepts connections."""
        port = _free_port()
        self.temp_dir = tempfile.mkdtemp(prefix="delta-ray-")
        cmd = [
            sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block",
            f"--port={port}", f"--num-cpus={self.num_cpus}", "--num-gpus=0",
            "--include-dashboard=false", "--disable-usage-stats",
            f"--temp-dir={self.temp_dir}", "--node-ip-address=127.0.0.1",
            f"--dashboard-agent-listen-port={_free_port()}",
            f"--dashboard-agent-grpc-port={_free_port()}",
            f"--metrics-export-port={_free_port()}",
            f"--runtime-env-agent-port={_free_port()}",
            "--object-store-memory=200000000",
        ]  # fmt: skip
        env = dict(os.environ)
        env["RAY_USAGE_STATS_ENABLED"] = "0"
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH", "")) if p)
        log = Path(self.temp_dir) / "ray-start.log"
        with log.open("wb") as fh:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "delta.evaluation._reaper",
                    str(os.getpid()),
                    "--remove",
                    self.temp_dir,
                    "--",
                    *cmd,
                ],
                stdin=subprocess.DEVNULL,
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=env,
            )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                tail = log.read_text(errors="replace")[-2000:]
                self.stop()
                raise InputError(
                    diagnostics=[
                        Diagnostic(
                            f"the local Ray cluster did not start:\n{tail}",
                            file=str(log),
                            expected="a working Ray installation",
                        )
                    ]
                )
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                    self.address = f"127.0.0.1:{port}"
                    return self.address
            except OSError:
                time.sleep(0.25)
        self.stop()
        raise InputError(
            diagnostics=[
                Diagnostic(
                    f"the local Ray cluster did not start within {timeout:g} s",
                    file=str(log),
                )
            ]
        )

    def stop(self, timeout: float = RAY_STOP_TIMEOUT_S) -> None:
        """Stop every process of the cluster and remove its folder."""
        proc, self.proc = self.proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                from delta.evaluation._reaper import descendants

                for pid in [*descendants(proc.pid), proc.pid]:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                proc.wait(timeout=10)
        if self.temp_dir:
            shutil.rmtree(self.temp_dir, ignore_errors=True)
            self.temp_dir = None


def _ray_call(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[str, Any]:
    return call(fn, args)


class RayExecutor(TrialExecutor):
    """Each call a Ray task; a local cluster of ``workers`` CPUs unless ``address`` is given."""

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        self.workers = max(1, int(workers))
        self.address = address
        self.cluster: LocalRayCluster | None = None
        self._ray: Any = None

    def __enter__(self) -> RayExecutor:
        ray = _import_ray()
        address = self.address
        if address is None:
            self.cluster = LocalRayCluster(self.workers)
            address = self.cluster.start()
        deadline = time.monotonic() + RAY_START_TIMEOUT_S
        while True:
            try:
                ray.init(
                    address=address,
                    log_to_driver=False,
                    logging_level=logging.ERROR,
                    configure_logging=True,
                )
                break
            except ConnectionError as e:
                if time.monotonic() > deadline:
                    self.close()
                    raise InputError(
                        diagnostics=[Diagnostic(f"cannot join the Ray cluster: {e}", text=address)]
                    ) from None
                time.sleep(1.0)
            except BaseException:
                self.close()
                raise
        self._ray = ray
        return self

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> Iterator[Outcome]:
        """See :meth:`TrialExecutor.map`: one Ray task per call, yielded as each finishes."""
        ray = self._ray
        if ray is None:
            raise RuntimeError("RayExecutor.map outside its `with` block")
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)
        refs: dict[Any, int] = {remote.remote(fn, args): i for i, args in enumerate(calls)}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    i = refs.pop(ref)
                    try:
                        status, value = ray.get(ref)
                    except Exception as e:  # the task's worker died, or Ray failed it
                        status, value = "crash", _describe(e)
                    yield i, status, value
        finally:
            for ref in refs:
                # best effort: the cluster may be gone already
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)

    def close(self) -> None:
        """Leave the cluster; stop it if this executor started it."""
        if self._ray is not None:
            try:
                self._ray.shutdown()
            finally:
                self._ray = None
        if self.cluster is not None:
            self.cluster.stop()
            self.cluster = None


def make_executor(name: str, workers: int = 1, ray_address: str | None = None) -> TrialExecutor:
    """The executor called ``name`` (``"local"`` or ``"ray"``)."""
    if name == "local":
        if ray_address:
            raise InputError(
                diagnostics=[
                    Diagnostic(
                        "a Ray address needs the ray executor",
                        text=ray_address,
                        expected="--executor ray",
                    )
                ]
            )
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(workers, ray_address)
    raise InputError(
        diagnostics=[Diagnostic(f"unknown executor {name!r}", text=name, expected="local or ray")]
    )


# ---------------------------------------------------------------------------
# The LLM backend factory sent to the workers


class DeadlineFactory:
    """Builds one LLM backend per trial from an :class:`~delta.llm.LLMConfig`, all under
    one deadline (``None``: none).

    A :class:`~delta.llm.Deadline` holds a reading of this machine's monotonic
    clock, which means nothing on another machine (a Ray worker); pickled,
    this factory carries the seconds left instead, with the wall-clock time
    they were counted at, and the worker starts a deadline of those seconds
    less the time the call waited in a queue (by the wall clocks, which
    machines keep in step; a worker whose clock is behind counts no wait).
    """

    def __init__(self, config: Any, deadline: Any = None) -> None:
        self.config = config
        self.deadline = deadline

    def __call__(self, *_: Any) -> Any:
        return self.config.backend(deadline=self.deadline)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        left = self.deadline.remaining() if self.deadline is not None else None
        return (_rebuild_factory, (self.config, left, time.time()))

    def __repr__(self) -> str:
        return f"DeadlineFactory({self.config!r}, {self.deadline!r})"


def _rebuild_factory(config: Any, left: float | None, sent: float = 0.0) -> DeadlineFactory:
    from delta.llm import Deadline

    if left is None:
        return DeadlineFactory(config, None)
    waited = max(0.0, time.time() - sent) if sent else 0.0
    # a deadline already passed stays passed: the smallest deadline there is
    return DeadlineFactory(config, Deadline(max(left - waited, 1e-9)))
