"""The progress display of ``delta eval`` (tqdm on a terminal, plain lines otherwise).

:class:`Progress` shows one step of a run (``optimal plans``, then
``trials``): done out of total, how many failed (and crashed), elapsed time
and the estimated time left.  On a terminal it is a tqdm bar on the
stream; on anything else (a log file, a pipe, CI) it writes a plain line
at the start, one every ``interval`` seconds while the step runs (a daemon
thread writes it even when no trial ends meanwhile; it stops with the step),
and one at the end::

    delta eval: trials 12/36 done, 3 failed, elapsed 01:02, ETA 02:04

``stream=None`` shows nothing (``--quiet``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import IO, Any

__all__ = ["Progress"]

#: Seconds between two plain progress lines.
PLAIN_INTERVAL_S = 10.0


def _clock(seconds: float) -> str:
    from tqdm import tqdm

    return str(tqdm.format_interval(max(0.0, seconds)))


class Progress:
    """Progress of one step (see the module docstring); use as a context manager."""

    def __init__(
        self,
        label: str,
        total: int,
        stream: IO[str] | None,
        *,
        interval: float = PLAIN_INTERVAL_S,
        done: int = 0,
        clock: Callable[[], float] = time.monotonic,
        heartbeat: bool = True,
    ) -> None:
        self.label = label
        self.total = total
        self.stream = stream
        self.interval = interval
        self.done = 0
        self.failed = 0
        self.crashed = 0
        self.already = done
        self.clock = clock
        self.t0 = clock()
        self._last = 0.0
        self._bar: Any = None
        self._write = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        if stream is None or total == 0:
            return
        if self.tty:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total,
                desc=f"delta eval: {label}",
                file=stream,
                unit="trial" if label == "trials" else "step",
                bar_format="{desc}: {n_fmt}/{total_fmt} {bar} {postfix} "
                "[elapsed {elapsed}, ETA {remaining}]",
                dynamic_ncols=True,
                leave=True,
            )
            self._postfix()
        else:
            self._line(force=True)
            if heartbeat and interval > 0:
                self._thread = threading.Thread(
                    target=self._beat, name=f"delta eval progress ({label})", daemon=True
                )
                self._thread.start()

    def _beat(self) -> None:
        while not self._stop.wait(self.interval):
            self.beat()

    def beat(self) -> None:
        """Write the plain line if ``interval`` seconds passed since the last (the timer's tick)."""
        if self._bar is None and not self._stop.is_set() and self.done < self.total:
            self._line()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _postfix(self) -> None:
        if self._bar is None:
            return
        post = f"{self.failed} failed"
        if self.crashed:
            post += f", {self.crashed} crashed"
        if self.already:
            post += f", {self.already} done before"
        self._bar.set_postfix_str(post, refresh=False)

    def eta(self) -> float | None:
        """Seconds left at the mean pace so far (``None`` before the first step)."""
        if not self.done:
            return None
        elapsed = self.clock() - self.t0
        return elapsed / self.done * (self.total - self.done)

    def text(self) -> str:
        """The plain progress line."""
        eta = self.eta()
        parts = [f"delta eval: {self.label} {self.done}/{self.total} done"]
        parts.append(f"{self.failed} failed")
        if self.crashed:
            parts.append(f"{self.crashed} crashed")
        if self.already:
            parts.append(f"{self.already} done before")
        parts.append(f"elapsed {_clock(self.clock() - self.t0)}")
        parts.append("ETA " + ("?" if eta is None else _clock(eta)))
        return ", ".join(parts)

    def _line(self, *, force: bool = False) -> None:
        if self.stream is None:
            return
        with self._write:
            now = self.clock()
            if force or self.done == self.total or now - self._last >= self.interval:
                self._last = now
                self.stream.write(self.text() + "\n")
                self.stream.flush()

    def update(self, *, failed: bool = False, crashed: bool = False) -> None:
        """One more step done (``failed``: it did not succeed; ``crashed``: not recorded)."""
        self.done += 1
        self.failed += 1 if failed and not crashed else 0
        self.crashed += 1 if crashed else 0
        if self.stream is None or self.total == 0:
            return
        if self._bar is not None:
            self._postfix()
            self._bar.update(1)
        else:
            self._line()

    def close(self) -> None:
        """End the display (the tqdm bar stays on screen; the plain lines' timer stops)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None
