"""Credentials never leave the process: the password of every URI is masked in what RAMS writes.

An RTSP camera URI carries its password in the userinfo
(``rtsp://admin:secret@cam/stream``), and a URI reaches logs, the status file,
metrics labels, recordings, the live view, exports and error messages. One
function masks it wherever it appears in a string (a GStreamer pipeline's
``location=rtsp://...`` too): ``rtsp://admin:***@cam/stream``. The user name
stays, so an operator can still tell which account a camera uses.
"""

from __future__ import annotations

import re
from collections.abc import MutableMapping
from typing import Any

MASK = "***"
# scheme://user:password@host: the password runs to the last '@' of the authority (RFC 3986 wants an '@'
# in it percent-encoded, but cameras' users type it raw and GStreamer and FFmpeg accept it), never past
# whitespace, a quote or the first '/'.
_USERINFO = re.compile(r"(?P<head>\b[A-Za-z][A-Za-z0-9+.-]*://[^\s:/@'\"]*):(?P<password>[^\s/'\"]*)@")


def redact(text: str) -> str:
    """``text`` with the password of every URI in it replaced by ``***``."""
    if "@" not in text:  # the common case, and the per-log-line cost: no userinfo at all
        return text
    return _USERINFO.sub(lambda m: f"{m.group('head')}:{MASK}@" if m.group("password") else m.group(0), text)


def redact_value(value: Any) -> Any:
    """``value`` (strings, and dicts, lists and tuples of them, to any depth) with every password masked."""
    if isinstance(value, str):
        return redact(value)
    if isinstance(value, dict):
        return {k: redact_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(redact_value(v) for v in value)
    return value


def structlog_processor(_logger: Any, _method: str, event_dict: MutableMapping[str, Any]) -> dict[str, Any]:
    """structlog processor: every field of every log line, the rendered traceback among them."""
    return {k: redact_value(v) for k, v in event_dict.items()}
