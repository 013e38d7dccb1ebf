"""Crash-safe, resumable storage of trial records (``results.jsonl``).

Each finished trial is one JSON line, appended, flushed and ``fsync``-ed as
the trial ends, so a run killed at any moment (even with ``SIGKILL``) loses
at most the trials in flight.  On open the store

* drops a torn last line (a write cut short by the kill) and says so with a
  :class:`ResultsWarning` (that trial is then run again), and ends a whole
  last record that lacks its newline with one (so the next append starts a
  line of its own),
* keeps one record per trial key (method, domain, scene, trial) and rewrites
  the file atomically if it had to drop anything,
* on ``resume``, forgets the trials that failed for LLM-service reasons so
  they are run again (their old records are removed first, so the file never
  holds two records of one trial).
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from delta._jsonl import read_jsonl
from delta.errors import Diagnostic, InputError

__all__ = ["RETRY_OUTCOMES", "ResultsStore", "ResultsWarning", "TrialKey", "trial_key"]

TrialKey = tuple[str, str, str, int]

#: Outcomes that ``--resume`` runs again (the LLM service, not the method, failed).
RETRY_OUTCOMES: frozenset[str] = frozenset({"llm_error"})


class ResultsWarning(UserWarning):
    """Something in a results file was repaired (a torn last line dropped)."""


def trial_key(record: Mapping[str, Any]) -> TrialKey:
    """The identity of a trial record: (method, domain, scene, trial)."""
    return (
        str(record["method"]),
        str(record["domain"]),
        str(record["scene"]),
        int(record["trial"]),
    )


def _ends_with_newline(path: Path) -> bool:
    """True if the file is empty or its last byte is a newline."""
    with path.open("rb") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() == 0:
            return True
        fh.seek(-1, os.SEEK_END)
        return fh.read(1) == b"\n"


class ResultsStore:
    """An append-only JSONL file of trial records with one record per trial key."""

    def __init__(self, path: str | Path, *, resume: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._records: dict[TrialKey, dict[str, Any]] = {}
        rewrite = False
        if self.path.exists():
            records, rewrite = self._read()
            if rewrite:
                import warnings

                warnings.warn(
                    f"{self.path}: the last line was cut short (a run killed while writing "
                    "it); it is dropped and its trial runs again",
                    ResultsWarning,
                    stacklevel=2,
                )
            if not rewrite and not _ends_with_newline(self.path):
                rewrite = True  # a whole last record, no newline: the next append would glue
            for rec in records:
                key = trial_key(rec)
                if key in self._records:
                    rewrite = True
                self._records[key] = rec
            if resume:
                retry = [k for k, r in self._records.items() if r.get("outcome") in RETRY_OUTCOMES]
                for k in retry:
                    del self._records[k]
                rewrite = rewrite or bool(retry)
            elif self._records and not resume:
                raise InputError(
                    diagnostics=[
                        Diagnostic(
                            "results already exist; pass resume=True (--resume) to continue "
                            "this run, or choose another output folder",
                            file=str(self.path),
                        )
                    ]
                )
        if rewrite:
            self._rewrite()
        self._fh = self.path.open("a", encoding="utf-8")

    def _read(self) -> tuple[list[dict[str, Any]], bool]:
        def entry(value: Any) -> dict[str, Any]:
            if not isinstance(value, dict):
                raise TypeError("not a JSON object")
            trial_key(value)
            return value

        return read_jsonl(
            self.path,
            entry,
            what="not a trial record",
            expected="one JSON object per line with method, domain, scene, trial",
        )

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with tmp.open("w", encoding="utf-8") as fh:
            for rec in self._records.values():
                fh.write(json.dumps(rec, sort_keys=True, default=str) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)

    def __contains__(self, key: object) -> bool:
        return key in self._records

    def __len__(self) -> int:
        return len(self._records)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(list(self._records.values()))

    @property
    def done(self) -> set[TrialKey]:
        """The keys of the trials recorded."""
        return set(self._records)

    def append(self, record: Mapping[str, Any]) -> bool:
        """Append one trial record durably; returns False (and writes nothing) for a duplicate."""
        rec = dict(record)
        key = trial_key(rec)
        line = json.dumps(rec, sort_keys=True, default=str) + "\n"
        with self._lock:
            if key in self._records:
                return False
            self._fh.write(line)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._records[key] = rec
        return True

    def close(self) -> None:
        """Close the file."""
        with self._lock:
            if not self._fh.closed:
                self._fh.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def load(path: str | Path) -> list[dict[str, Any]]:
        """Read the records of a results file (for reports), one per trial key."""
        p = Path(path)
        if p.is_dir():
            p = p / "results.jsonl"
        if not p.exists():
            raise InputError(
                diagnostics=[Diagnostic("no results file", file=str(p), expected="results.jsonl")]
            )
        store = ResultsStore.__new__(ResultsStore)
        store.path = p
        records, _ = store._read()
        by_key: dict[TrialKey, dict[str, Any]] = {}
        for r in records:
            by_key[trial_key(r)] = r
        return list(by_key.values())


def pending(keys: Iterable[TrialKey], store: ResultsStore) -> list[TrialKey]:
    """The keys not yet recorded, in the given order."""
    done = store.done
    return [k for k in keys if k not in done]
