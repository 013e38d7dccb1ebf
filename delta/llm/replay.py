"""Record LLM calls to a transcript and replay them later, offline and deterministically.

The file is a transcript (:mod:`delta.llm.transcript`), the same format a
run directory's ``transcript.jsonl`` has, so ``ReplayBackend("runs/r1",
mode="replay")`` replays a run that ``delta run --out runs/r1`` recorded.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from delta.errors import LLMConfigurationError, LLMError, ReplayMissError
from delta.llm.base import (
    BaseBackend,
    CallRecord,
    Completion,
    Deadline,
    LLMBackend,
    Request,
    forward,
    start_run,
)
from delta.llm.transcript import TRANSCRIPT_FILE, Transcript, read_transcript

__all__ = ["RECORD_FILE", "ReplayBackend", "ReplayMode"]

ReplayMode = Literal["record", "replay", "auto"]
#: File name used when :class:`ReplayBackend` is given a run directory (the transcript's).
RECORD_FILE = TRANSCRIPT_FILE
_LEGACY_FILE = "llm_calls.jsonl"


class ReplayBackend(BaseBackend):
    """Records every call in a transcript and answers from the recording later.

    ``path`` is a ``.jsonl`` file, or a run directory (an existing directory
    or a path without a suffix) in which :data:`RECORD_FILE` is used
    (``llm_calls.jsonl``, the file of older versions, is read when it is the
    only one there).

    Modes:

    * ``"record"``: every call goes to ``inner`` and is appended to the file
      (one line per call, flushed at once, so a crash loses nothing); a call
      that fails is recorded with its error;
    * ``"replay"``: answers only from the file; ``inner`` is never called
      (it may still be given, to supply :attr:`model` and its defaults); a
      recorded failure is raised again (same class, same message), and a
      request that was not recorded raises
      :class:`~delta.errors.ReplayMissError` naming the stage and the call
      and saying how the request differs from the recording;
    * ``"auto"``: replay what was answered, call ``inner`` (and record) for
      the rest.

    Requests are matched on :attr:`Request.key` - a hash of the model, the
    messages, the answer-shaping options (not the API key or other transport
    settings), the stage, the trial and the attempt - so trials at
    temperature > 0 stay distinct.  When one key was recorded several times
    the answers are replayed in order; once they are used up, a further
    occurrence raises :class:`~delta.errors.ReplayMissError` in ``"replay"``
    mode (naming the stage and the call, and how many times the request was
    recorded), or, with ``repeat_last=True``, gets the last recorded answer
    again; in ``"auto"`` mode ``inner`` is asked.  :meth:`unused` lists the
    recorded calls a replay has not used, and :meth:`warn_unused` reports
    them (``delta run --replay`` does at the end of the run).

    Without ``inner`` give ``model`` (and the ``defaults`` the recording was
    made with), or use :meth:`from_recording`, which takes both from the
    file; when ``model`` is omitted and the recording holds a single model,
    that one is used.  Replayed completions have ``cached=True``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        inner: LLMBackend | None = None,
        mode: ReplayMode = "auto",
        model: str | None = None,
        defaults: Mapping[str, Any] | None = None,
        repeat_last: bool = False,
    ) -> None:
        if mode not in ("record", "replay", "auto"):
            raise LLMConfigurationError(f"unknown replay mode {mode!r} (record, replay or auto)")
        if mode != "replay" and inner is None:
            raise LLMConfigurationError(f"ReplayBackend in {mode!r} mode needs an inner backend")
        self.file: Path = _record_file(Path(path), mode)
        """The transcript that is read and appended to."""
        self.mode: ReplayMode = mode
        self.inner = inner
        self.repeat_last = repeat_last
        """In ``"replay"`` mode, answer a request recorded fewer times than asked with its
        last recorded answer instead of raising :class:`~delta.errors.ReplayMissError`."""
        self._index: dict[str, list[CallRecord]] = {}
        self._records: list[CallRecord] = []
        self._loaded: list[CallRecord] = []
        self._seen: dict[str, int] = {}
        self._calls_made = 0
        self._state_lock = threading.Lock()
        self._writer: Transcript | None = None
        if mode != "record":
            self._load()
        if defaults is None:
            defaults = getattr(inner, "defaults", None)
        super().__init__(self._model_name(model, inner), defaults)

    @classmethod
    def from_recording(
        cls, path: str | os.PathLike[str], *, repeat_last: bool = False
    ) -> ReplayBackend:
        """A ``"replay"`` backend with the model and the options of the recording.

        Raises :class:`~delta.errors.LLMConfigurationError` when the file does
        not exist, holds no call, or was made with several models or option
        sets (then build the backend with ``model=`` and ``defaults=``).
        """
        file = _record_file(Path(path), "replay")
        if not file.exists():
            raise LLMConfigurationError(f"no recording to replay: {file} does not exist")
        records = read_transcript(file)
        if not records:
            raise LLMConfigurationError(f"cannot replay from {file}: it has no recorded LLM calls")
        models = sorted({r.model for r in records})
        options = {_canonical(r.options) for r in records}
        if len(models) > 1 or len(options) > 1:
            raise LLMConfigurationError(
                f"{file} holds calls with several models or options ({', '.join(models)}); "
                "build ReplayBackend(path, mode='replay', model=..., defaults=...)"
            )
        return cls(
            file,
            mode="replay",
            model=models[0],
            defaults=dict(records[0].options),
            repeat_last=repeat_last,
        )

    # -- set-up ------------------------------------------------------------------

    def _model_name(self, model: str | None, inner: LLMBackend | None) -> str:
        if model is not None:
            return model
        inner_model = getattr(inner, "model", None)
        if isinstance(inner_model, str):
            return inner_model
        models = sorted({r.model for r in self._records})
        if len(models) == 1:
            return models[0]
        if not models:
            raise LLMConfigurationError(
                f"cannot replay from {self.file}: it has no recorded calls and no model was given"
            )
        raise LLMConfigurationError(
            f"{self.file} holds calls to several models ({', '.join(models)}); pass model="
        )

    def _load(self) -> None:
        if not self.file.exists():
            if self.mode == "replay":
                raise LLMConfigurationError(f"no recording to replay: {self.file} does not exist")
            return
        for record in read_transcript(self.file):
            self._index.setdefault(record.key, []).append(record)
            self._records.append(record)
            self._loaded.append(record)

    # -- calls -------------------------------------------------------------------

    @property
    def recorded(self) -> int:
        """Number of recorded calls known to this backend (loaded plus new)."""
        with self._state_lock:
            return len(self._records)

    @property
    def records(self) -> list[CallRecord]:
        """The recorded calls (loaded plus new), in order."""
        with self._state_lock:
            return list(self._records)

    def _complete(self, request: Request) -> Completion:
        key = request.key
        with self._state_lock:
            self._calls_made += 1
            call = self._calls_made
            seen = self._seen.get(key, 0)
            self._seen[key] = seen + 1
            entries = list(self._index.get(key, ()))
        if self.mode == "replay" and entries:
            if seen >= len(entries) and not self.repeat_last:
                raise ReplayMissError(
                    self._exhausted_message(request, call, len(entries), seen + 1),
                    stage=request.stage,
                    key=key,
                    call=call,
                )
            entry = entries[min(seen, len(entries) - 1)]
            if entry.error is not None:
                raise entry.exception()
            return entry.completion()
        if self.mode == "auto":
            answered = [e for e in entries if e.error is None]
            if seen < len(answered):
                return answered[seen].completion()
        if self.mode == "replay":
            raise ReplayMissError(
                self._miss_message(request, call), stage=request.stage, key=key, call=call
            )
        assert self.inner is not None
        try:
            completion = forward(self.inner, request)
        except LLMError as exc:
            self._append(CallRecord.failed(request, exc, url=_url(self.inner)))
            raise
        self._append(CallRecord.of(request, completion, url=_url(self.inner)))
        return completion

    def _append(self, record: CallRecord) -> None:
        with self._state_lock:
            if self._writer is None:
                self._writer = Transcript(self.file, append=True)
            record = self._writer.add(record)
            self._records.append(record)
            if record.error is None:
                self._index.setdefault(record.key, []).append(record)
            # this answer was produced for the current occurrence; do not replay it again
            # for the same occurrence in "auto" mode
            answered = [e for e in self._index.get(record.key, ()) if e.error is None]
            self._seen[record.key] = max(self._seen.get(record.key, 0), len(answered))

    def start_run(self) -> Deadline | None:
        """The inner backend's :meth:`~delta.llm.BaseBackend.start_run` (``None`` without one)."""
        return start_run(self.inner) if self.inner is not None else None

    def unused(self) -> list[CallRecord]:
        """The recorded calls (loaded from the file) that no request has replayed yet, in order.

        In ``"auto"`` mode a recorded failure is never replayed, so it is not counted.
        """
        with self._state_lock:
            order = {id(r): i for i, r in enumerate(self._loaded)}
            out: list[CallRecord] = []
            for key, entries in self._index.items():
                replayable = [
                    e
                    for e in entries
                    if id(e) in order and (e.error is None or self.mode == "replay")
                ]
                out += replayable[self._seen.get(key, 0) :]
            return sorted(out, key=lambda r: order[id(r)])

    def warn_unused(self) -> int:
        """Warn (:class:`~delta.llm.LLMWarning`) about the recorded calls not replayed; their count."""
        left = self.unused()
        if left:
            from delta.llm.config import LLMWarning

            stages = sorted({str(r.stage) for r in left})
            warnings.warn(
                f"{len(left)} recorded LLM call(s) of {self.file} were not used by this replay "
                f"(stages: {', '.join(stages)}); the run made fewer calls than the recording",
                LLMWarning,
                stacklevel=2,
            )
        return len(left)

    def close(self) -> None:
        """Close the recording file (a later recorded call opens it again)."""
        with self._state_lock:
            if self._writer is not None:
                self._writer.close()
                self._writer = None

    # -- a request that was not recorded -----------------------------------------

    def _exhausted_message(self, request: Request, call: int, recorded: int, nth: int) -> str:
        return (
            f"replay of {self.file}: call {call} (stage {request.stage!r}, attempt "
            f"{request.attempt}, trial {request.trial}, request {request.key[:16]}) is occurrence "
            f"{nth} of a request the recording holds {recorded} time(s); the run makes more "
            "calls than the recorded one did (ReplayBackend(..., repeat_last=True) repeats the "
            "last answer instead)"
        )

    def _miss_message(self, request: Request, call: int) -> str:
        where = (
            f"call {call} (stage {request.stage!r}, attempt {request.attempt}, "
            f"trial {request.trial}, request {request.key[:16]})"
        )
        with self._state_lock:
            records = list(self._records)
        same = [
            r
            for r in records
            if (r.stage, r.trial, r.attempt) == (request.stage, request.trial, request.attempt)
        ]
        positional = [r for r in same if r.call == call]
        candidate = positional[0] if positional else (same[0] if same else None)
        if candidate is None:
            stages = sorted({str(r.stage) for r in records})
            return (
                f"replay of {self.file}: {where} is not in the recording, which has "
                f"{len(records)} call(s) (stages: {', '.join(stages) or 'none'}); the run "
                "makes calls the recorded one did not"
            )
        return (
            f"replay of {self.file}: {where} differs from recorded call {candidate.call}: "
            f"{difference(candidate, request)}"
        )


def difference(recorded: CallRecord, request: Request) -> str:
    """How ``request`` differs from ``recorded``, in one line (model, options or the messages)."""
    if recorded.model != request.model:
        return f"the model differs (recorded {recorded.model!r}, now {request.model!r})"
    now_options = request.key_options
    if dict(recorded.options) != now_options:
        return f"the options differ (recorded {dict(recorded.options)}, now {now_options})"
    old, new = recorded.messages, request.messages
    for i, (a, b) in enumerate(zip(old, new, strict=False), start=1):
        if a.role != b.role:
            return f"message {i} has role {b.role!r}, recorded {a.role!r}"
        if a.content != b.content:
            at = next(
                (k for k, (x, y) in enumerate(zip(a.content, b.content, strict=False)) if x != y),
                min(len(a.content), len(b.content)),
            )
            return (
                f"the prompt differs: message {i} ({b.role}) at character {at + 1}: recorded "
                f"{_excerpt(a.content, at)}, now {_excerpt(b.content, at)}"
            )
    if len(old) != len(new):
        return f"the prompt has {len(new)} message(s), the recording {len(old)}"
    return "the request differs from the recording in a way that changes its key"


def _excerpt(text: str, at: int, width: int = 30) -> str:
    start = max(0, at - width // 2)
    piece = ("..." if start else "") + text[start : start + width]
    return repr(piece + ("..." if start + width < len(text) else ""))


def _record_file(p: Path, mode: str) -> Path:
    if p.is_dir() or not p.suffix:
        current, legacy = p / RECORD_FILE, p / _LEGACY_FILE
        if mode != "record" and not current.exists() and legacy.exists():
            return legacy
        return current
    return p


def _canonical(options: Mapping[str, Any]) -> str:
    import json

    return json.dumps(dict(options), sort_keys=True, default=repr)


def _url(backend: Any) -> str | None:
    url = getattr(backend, "url", None)
    return url if isinstance(url, str) else None
