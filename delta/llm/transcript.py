"""The transcript: every LLM call of a run, one JSON line each, in the order they were made.

One format serves the run directory (``delta run --out DIR`` writes
``DIR/transcript.jsonl``, :meth:`~delta.pipeline.Pipeline.run` with
``run_dir``), the recording of :class:`~delta.llm.ReplayBackend` and the
replay (``delta run --replay DIR``).  A line is :meth:`CallRecord.to_dict
<delta.llm.CallRecord.to_dict>`::

    {"version": 2, "call": 1, "stage": "domain_generation", "trial": 0, "attempt": 0,
     "model": "openai/gpt-4o", "url": null, "options": {"temperature": 0.0},
     "messages": [{"role": "system", "content": "..."}, ...],
     "response": "(define (domain ...", "finish_reason": "stop",
     "prompt_tokens": 1830, "completion_tokens": 912, "cost": 0.0137, "latency_s": 9.2,
     "tries": 1, "cached": false, "error": null, "response_model": "gpt-4o-2024-08-06",
     "key": "5f0c...", "started_at": "2025-01-31T10:00:00.000+00:00"}

A failed call has ``"response": null`` and ``"error": {"type", "message",
"status"}``.  The API key is never written.  Lines are flushed as the calls
end, so a run that is killed keeps every call made so far; a last line cut
short by a crash is ignored when the file is read.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import TextIO

from delta._jsonl import read_jsonl
from delta.llm.base import CallRecord

__all__ = ["TRANSCRIPT_FILE", "Transcript", "read_transcript"]

#: The transcript's file name in a run directory.
TRANSCRIPT_FILE = "transcript.jsonl"


def transcript_path(path: str | os.PathLike[str]) -> Path:
    """``path`` itself for a file name with a suffix, else ``path/transcript.jsonl``."""
    p = Path(path)
    return p / TRANSCRIPT_FILE if p.is_dir() or not p.suffix else p


def read_transcript(path: str | os.PathLike[str]) -> list[CallRecord]:
    """The calls recorded in a transcript file or a run directory, in file order.

    A line that is not a call raises :class:`~delta.errors.InputError` naming
    the file and line; a torn last line (a crash while writing) is dropped.
    """
    records, _ = read_jsonl(
        transcript_path(path),
        CallRecord.from_dict,
        what="not a recorded LLM call",
        expected='one JSON object per line with "key", "model", "messages" and "response"',
    )
    return records


class Transcript:
    """The calls of one run, numbered in order, and written to a JSONL file as they end.

    ``path`` is a file or a run directory (then :data:`TRANSCRIPT_FILE` in
    it); ``None`` keeps the records in memory only.  The file is truncated
    unless ``append``; with ``append`` the numbering continues after the
    calls already in it.  Safe to use from several threads.
    """

    def __init__(self, path: str | os.PathLike[str] | None = None, *, append: bool = False):
        self.file: Path | None = transcript_path(path) if path is not None else None
        """The JSONL file written, or ``None``."""
        self.records: list[CallRecord] = []
        """Every call added, in order."""
        self._lock = threading.Lock()
        self._count = 0
        self._fh: TextIO | None = None
        if self.file is not None:
            self.file.parent.mkdir(parents=True, exist_ok=True)
            if append and self.file.exists():
                self._count = len(read_transcript(self.file))
            self._fh = self.file.open("a" if append else "w", encoding="utf-8")

    def add(self, record: CallRecord) -> CallRecord:
        """Number ``record`` as the next call, write it (flushed at once) and return it."""
        with self._lock:
            self._count += 1
            numbered = record.numbered(self._count)
            self.records.append(numbered)
            if self._fh is not None:
                self._fh.write(json.dumps(numbered.to_dict(), ensure_ascii=False, default=repr))
                self._fh.write("\n")
                self._fh.flush()
        return numbered

    @property
    def next_call(self) -> int:
        """The number the next call will get."""
        with self._lock:
            return self._count + 1

    def close(self) -> None:
        """Close the file (records can no longer be added to it)."""
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> Transcript:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
