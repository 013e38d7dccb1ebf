"""Keep secrets out of messages, records and reprs (private).

:func:`redact_url` hides the credentials a URL may carry (``user:pass@``,
``?api_key=...``); :func:`scrub` replaces known secret values in a text;
:func:`key_problem` says what is wrong with an API key without showing it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import overload
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

__all__ = ["MASK", "key_problem", "redact_url", "scrub", "url_secrets"]

#: What a hidden secret is replaced with.
MASK = "***"

_SECRET_PARAM = re.compile(
    r"key|token|secret|passw|pwd|auth|sig|credential|session|code", re.IGNORECASE
)
_USERINFO = re.compile(r"(?<=://)[^/@\s]*@")


@overload
def redact_url(url: str) -> str: ...
@overload
def redact_url(url: None) -> None: ...
def redact_url(url: str | None) -> str | None:
    """``url`` with its user information and secret query parameters replaced by ``***``."""
    if url is None:
        return None
    try:
        parts = urlsplit(url)
    except ValueError:
        return _USERINFO.sub(f"{MASK}@", url)
    netloc = parts.netloc
    if "@" in netloc:
        netloc = f"{MASK}@" + netloc.rsplit("@", 1)[1]
    query = parts.query
    if query:
        pairs = parse_qsl(query, keep_blank_values=True)
        query = urlencode([(k, MASK if _SECRET_PARAM.search(k) else v) for k, v in pairs], safe="*")
    return urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))


def scrub(text: str, secrets: Iterable[str]) -> str:
    """``text`` with every secret (also its stripped and ``repr``-escaped forms) replaced."""
    forms: set[str] = set()
    for s in secrets:
        for form in (s, s.strip(), repr(s)[1:-1], repr(s.strip())[1:-1]):
            if len(form) >= 4:  # shorter "secrets" would mask ordinary words
                forms.add(form)
    for form in sorted(forms, key=len, reverse=True):
        text = text.replace(form, MASK)
    return text


def key_problem(key: str) -> str | None:
    """What makes ``key`` unusable in an HTTP header (``None``: nothing), without the key."""
    if key != key.strip():
        ends = key[len(key.rstrip()) :] + key[: len(key) - len(key.lstrip())]
        if "\r" in ends or "\n" in ends:
            return (
                "it starts or ends with a line break (\\r or \\n, e.g. from a .env file with Windows "
                "line endings); strip it"
            )
        return "it starts or ends with whitespace; strip it"
    for i, ch in enumerate(key, start=1):
        if ch.isspace() or not ch.isprintable():
            return (
                f"character {i} of {len(key)} is whitespace or a control character "
                f"(U+{ord(ch):04X})"
            )
        if not ch.isascii():
            return f"character {i} of {len(key)} is not ASCII (U+{ord(ch):04X})"
    return None


def url_secrets(url: object) -> list[str]:
    """The secret parts of ``url`` (user information, secret query values), to :func:`scrub`."""
    if not isinstance(url, str) or not url:
        return []
    try:
        parts = urlsplit(url)
    except ValueError:
        return []
    out: list[str] = []
    if "@" in parts.netloc:
        userinfo = parts.netloc.rsplit("@", 1)[0]
        out += [userinfo, *userinfo.split(":", 1)]
    out += [v for k, v in parse_qsl(parts.query, keep_blank_values=True) if _SECRET_PARAM.search(k)]
    return [s for s in out if s]
