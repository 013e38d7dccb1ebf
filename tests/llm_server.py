"""A small OpenAI-compatible chat server on 127.0.0.1 for the LLM-layer tests (no network).

``FakeOpenAI`` answers ``POST /v1/chat/completions`` from a script of
replies, one per request (the last one repeats), and records every request
with the server's own monotonic time stamp.  Replies:

* a string: a normal answer with that text;
* ``Reply(status, body, headers)``: any HTTP answer;
* ``HANG``: say nothing until the server stops (at most ``hang_s`` seconds);
* ``GARBAGE``: HTTP 200 with a body that is not JSON;
* ``EMPTY``: a normal answer with empty content;
* ``TRICKLE``: HTTP 200, then one byte of the body every 0.2 s (never complete);
* ``ECHO_AUTH``: HTTP 401 whose error message quotes the request's ``Authorization``
  header (as careless providers do), to check that a key never shows.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

HANG = "<hang>"
GARBAGE = "<garbage>"
EMPTY = "<empty>"
TRICKLE = "<trickle>"
ECHO_AUTH = "<echo-auth>"


@dataclass(frozen=True)
class Reply:
    """An HTTP answer: status, JSON body and extra headers."""

    status: int
    body: dict[str, Any]
    headers: dict[str, str] = field(default_factory=dict)


def error_reply(status: int, message: str, code: str, **headers: str) -> Reply:
    """An OpenAI-style error answer."""
    return Reply(
        status,
        {"error": {"message": message, "type": "invalid_request_error", "code": code}},
        dict(headers),
    )


UNAUTHORIZED = error_reply(401, "Incorrect API key provided", "invalid_api_key")
CONTEXT_TOO_LONG = error_reply(
    400,
    "This model's maximum context length is 8192 tokens. However, your messages resulted "
    "in 9120 tokens. Please reduce the length of the messages.",
    "context_length_exceeded",
)
SERVER_ERROR = error_reply(500, "The server had an error while processing your request", "500")


def rate_limited(retry_after: str) -> Reply:
    """HTTP 429 with ``Retry-After``."""
    return error_reply(
        429, "Rate limit reached", "rate_limit_exceeded", **{"Retry-After": retry_after}
    )


@dataclass
class Seen:
    """One request as the server saw it."""

    at: float
    """``time.monotonic()`` when the request was read."""
    path: str
    headers: dict[str, str]
    body: dict[str, Any]


class FakeOpenAI:
    """The server; use as a context manager, or ``start()`` and ``stop()``."""

    def __init__(self, replies: list[Any] | None = None, *, hang_s: float = 60.0) -> None:
        self.replies: list[Any] = list(replies or ["ok"])
        self.hang_s = hang_s
        self.requests: list[Seen] = []
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self.port = 0

    @property
    def url(self) -> str:
        """The ``api_base``: ``http://127.0.0.1:PORT/v1``."""
        return f"http://127.0.0.1:{self.port}/v1"

    def script(self, *replies: Any) -> None:
        """Replace the replies still to come."""
        with self._lock:
            self.replies = list(replies)

    def _next(self) -> Any:
        with self._lock:
            return self.replies.pop(0) if len(self.replies) > 1 else self.replies[0]

    def start(self) -> FakeOpenAI:
        fake = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:  # quiet
                pass

            def do_POST(self) -> None:
                length = int(self.headers.get("content-length") or 0)
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw)
                except ValueError:
                    body = {"<unreadable>": raw.decode("utf-8", "replace")}
                with fake._lock:
                    fake.requests.append(
                        Seen(time.monotonic(), self.path, dict(self.headers.items()), body)
                    )
                reply = fake._next()
                if reply == HANG:
                    fake._stopped.wait(fake.hang_s)
                    self.close_connection = True
                    return
                if reply == TRICKLE:
                    self.send_response(200)
                    self.send_header("content-type", "application/json")
                    self.send_header("content-length", "1000000")
                    self.end_headers()
                    self.wfile.write(b"{")
                    while not fake._stopped.wait(0.2):
                        try:
                            self.wfile.write(b" ")
                            self.wfile.flush()
                        except OSError:  # the client gave up
                            break
                    self.close_connection = True
                    return
                if reply == ECHO_AUTH:
                    said = self.headers.get("authorization", "")
                    reply = error_reply(
                        401, f"Incorrect API key provided: {said}", "invalid_api_key"
                    )
                if reply == GARBAGE:
                    self._send(200, b"<html>this is not JSON", {})
                    return
                if isinstance(reply, Reply):
                    self._send(reply.status, json.dumps(reply.body).encode(), reply.headers)
                    return
                text = "" if reply == EMPTY else str(reply)
                prompt = sum(len(str(m.get("content", ""))) for m in body.get("messages", []))
                answer = {
                    "id": f"chatcmpl-{len(fake.requests)}",
                    "object": "chat.completion",
                    "created": int(time.time()),
                    "model": body.get("model", "unknown"),
                    "choices": [
                        {
                            "index": 0,
                            "message": {"role": "assistant", "content": text},
                            "finish_reason": "stop",
                        }
                    ],
                    "usage": {
                        "prompt_tokens": max(1, prompt // 4),
                        "completion_tokens": max(1, len(text) // 4),
                        "total_tokens": max(1, prompt // 4) + max(1, len(text) // 4),
                    },
                }
                self._send(200, json.dumps(answer).encode(), {})

            def _send(self, status: int, data: bytes, headers: dict[str, str]) -> None:
                self.send_response(status)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(data)))
                for k, v in headers.items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving (hanging requests end at once); the port is closed afterwards."""
        self._stopped.set()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    def __enter__(self) -> FakeOpenAI:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
