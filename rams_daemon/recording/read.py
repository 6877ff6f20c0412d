"""Stream the decoded messages of one RAMS recording, for the tools that read it (info, export).

Decoding lives in this one function (``decoded``) so the tools share it: the
topics the report checks go through report/records.py field by field, the
others are parsed as JSON objects. A record that does not decode is yielded
with its reason rather than raised, so a tool counts it and goes on; damage
that ends the file (a truncated tail, a bad chunk) raises ``RecordingDamaged``
after every message before it has been yielded.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import DataError
from . import messages as messages_codec
from . import schemas
from .messages import BadRecord


class RecordingDamaged(DataError):
    """A recording cannot be read to its end; ``read`` messages came before the damage."""

    def __init__(self, path: Path, read: int, reason: str):
        self.path, self.read, self.reason = path, read, reason
        super().__init__(f"{path}: damaged after {read} messages ({reason})")


@dataclass(frozen=True, slots=True)
class Record:
    topic: str
    log_time: int  # ns since the epoch
    data: dict[str, Any] | None  # None: it did not decode, ``error`` says why
    error: str | None = None


def decoded(topic: str, raw: bytes, decoder: Callable[[bytes], Any] | None = None) -> dict[str, Any]:
    """The checked object of one message: through the codec's ``decoder`` for a RAMS
    channel, else parsed as a JSON object; raises BadRecord (a DataError)."""
    if decoder is not None:
        checked: dict[str, Any] = decoder(raw)
        return checked
    try:
        d = json.loads(raw)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise BadRecord(f"{topic}: not JSON ({type(exc).__name__})") from None
    if not isinstance(d, dict):
        raise BadRecord(f"{topic}: not a JSON object")
    return d


def image_bytes(d: dict[str, Any]) -> bytes:
    """The encoded image (JPEG) of a decoded ``/camera/image/compressed`` message
    (the codec decodes the base64 to bytes; a plain JSON dict still holds the string)."""
    data = d.get("data")
    if isinstance(data, bytes):
        return data
    try:
        return base64.b64decode(data, validate=True)  # type: ignore[arg-type]
    except (TypeError, ValueError, binascii.Error) as exc:
        raise BadRecord(f"{schemas.IMAGE}: data is not base64 ({type(exc).__name__})") from None


def messages(path: Path) -> Iterator[Record]:
    """Every message of ``path`` in file order; refuses files that are not RAMS recordings."""
    from mcap.reader import NonSeekingReader

    from ..report.records import require_rams_recording

    require_rams_recording(path)
    n = 0
    decoders = messages_codec.Decoders()
    try:
        with open(path, "rb") as fh:
            for schema, channel, msg in NonSeekingReader(fh).iter_messages(log_time_order=False):
                n += 1
                try:
                    decoder = decoders.for_channel(channel, schema)
                    yield Record(channel.topic, msg.log_time, decoded(channel.topic, msg.data, decoder))
                except DataError as exc:
                    yield Record(channel.topic, msg.log_time, None, str(exc))
    except OSError as exc:
        raise RecordingDamaged(path, n, f"read error: {exc.strerror or exc}") from None
    except Exception as exc:  # mcap raises its own types (and struct.error) on a cut or bad record
        if isinstance(exc, DataError):
            raise
        from mcap.exceptions import EndOfFile

        cut = isinstance(exc, (EndOfFile, struct.error))
        reason = "the file ends inside a record (cut short)" if cut else f"{type(exc).__name__}: {exc}"
        raise RecordingDamaged(path, n, reason) from None
