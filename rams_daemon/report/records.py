"""What the report accepts: RAMS recordings only, and only records that match their layout.

A recording may be damaged or crafted. Every record the report reads is decoded
and checked, field by field, by the layout's codec (recording/messages.py); one
that does not match is skipped and counted (``BadRecord``) instead of crashing
the report or, worse, silently bending its figures (a tier ``"XYZ"`` scored as
accuracy 0, a latency ``"20"`` parsed as 20 ms).
"""

from __future__ import annotations

import struct
from pathlib import Path

from ..errors import DataError, NoInputError
from ..recording import messages, schemas
from ..recording.messages import BadRecord  # noqa: F401  (re-exported: the report skips and counts it)

MCAP_MAGIC = b"\x89MCAP0\r\n"
HEADER_OPCODE = 0x01
MAX_HEADER_BYTES = 1 << 20


def require_rams_recording(path: Path) -> None:
    """Refuse anything but an MCAP file whose Header names the ``rams`` profile.

    Reads the magic and the Header record by hand, bounded, so random bytes
    cannot make the reader allocate a claimed multi-gigabyte record.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC) + 9)
            if len(head) < len(MCAP_MAGIC) + 9 or not head.startswith(MCAP_MAGIC):
                raise DataError(f"{path}: not a RAMS recording (not an MCAP file)")
            opcode, length = struct.unpack_from("<BQ", head, len(MCAP_MAGIC))
            if opcode != HEADER_OPCODE or not 4 <= length <= MAX_HEADER_BYTES:
                raise DataError(f"{path}: not a RAMS recording (no MCAP header record)")
            body = fh.read(length)
    except OSError as exc:
        raise NoInputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    (n,) = struct.unpack_from("<I", body) if len(body) >= 4 else (None,)
    if n is None or 4 + n > len(body):
        raise DataError(f"{path}: not a RAMS recording (truncated MCAP header)")
    profile = body[4 : 4 + n].decode("utf-8", "replace")
    if profile != schemas.PROFILE:
        raise DataError(f"{path}: not a RAMS recording (MCAP profile {profile!r}, expected {schemas.PROFILE!r})")


# ----------------------------------------------------------------- decoding
TOPICS = frozenset({messages.INFERENCE, messages.GROUND_TRUTH, messages.CONFIG, messages.EVENTS})


def decoders() -> messages.Decoders:
    """A fresh per-channel decoder cache for the topics the report reads."""
    return messages.Decoders(TOPICS)


def decode(topic: str, data: bytes, version: int = messages.SCHEMA_VERSION) -> dict:
    """The checked record of one message on a topic in ``TOPICS``; raises BadRecord."""
    return messages.Decoder(topic, version)(data)
