"""The LLM layer: one small protocol, offline fakes, replay, and a litellm backend.

::

    from delta.llm import LiteLLMBackend, LLMConfig, Message, ReplayBackend, ScriptedBackend

    llm = LiteLLMBackend("openai/gpt-4o", temperature=0, timeout=60, max_retries=2)
    llm = LLMConfig("openai/gpt-4o", temperature=0, deadline=600).backend()  # the same, and more
    llm = ReplayBackend("runs/exp1", inner=llm, mode="auto")  # record once, replay later
    answer = llm.complete([Message("user", "Say hi")], stage="domain")
    answer.text, answer.cost, llm.calls[-1].key

Every call of a run is one line of its transcript (:mod:`delta.llm.transcript`),
from which :class:`ReplayBackend` replays.  See ``docs/llm.md``.
"""

from delta.llm.base import (
    NON_KEY_OPTIONS,
    TRANSCRIPT_VERSION,
    BaseBackend,
    CallRecord,
    Completion,
    Deadline,
    LLMBackend,
    Message,
    RecordingBackend,
    Request,
    Role,
    as_messages,
)
from delta.llm.config import BackendFactory, LLMConfig, LLMWarning
from delta.llm.litellm_backend import LiteLLMBackend, classify
from delta.llm.replay import RECORD_FILE, ReplayBackend, ReplayMode
from delta.llm.scripted import Answer, ScriptedBackend, ScriptFunction
from delta.llm.transcript import TRANSCRIPT_FILE, Transcript, read_transcript

__all__ = [
    "NON_KEY_OPTIONS",
    "RECORD_FILE",
    "TRANSCRIPT_FILE",
    "TRANSCRIPT_VERSION",
    "Answer",
    "BackendFactory",
    "BaseBackend",
    "CallRecord",
    "Completion",
    "Deadline",
    "LLMBackend",
    "LLMConfig",
    "LLMWarning",
    "LiteLLMBackend",
    "Message",
    "RecordingBackend",
    "ReplayBackend",
    "ReplayMode",
    "Request",
    "Role",
    "ScriptFunction",
    "ScriptedBackend",
    "Transcript",
    "as_messages",
    "classify",
    "read_transcript",
]
