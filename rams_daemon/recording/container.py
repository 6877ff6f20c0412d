"""The MCAP container as RAMS uses it: the magic, the record opcodes, and telling a RAMS file apart.

Defined once here for the walk, recovery, retention and every reader. The
header checks read the magic and the Header record by hand, bounded, so random
bytes cannot make a reader allocate a claimed multi-gigabyte record.
"""

from __future__ import annotations

import os
import stat
import struct
from pathlib import Path

from ..errors import DataError, NoInputError
from .messages import LIBRARY, PROFILE

MAGIC = b"\x89MCAP0\r\n"
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX, STATISTICS, METADATA, METADATA_INDEX = 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D
SUMMARY_OFFSET, DATA_END = 0x0E, 0x0F
MAX_HEADER_BYTES = 1 << 20


def _header_strings(head: bytes) -> tuple[str, str] | None:
    """(profile, library) of the Header record that follows the magic in ``head``, or None."""
    if len(head) < len(MAGIC) + 9 or not head.startswith(MAGIC):
        return None
    opcode, length = struct.unpack_from("<BQ", head, len(MAGIC))
    body = head[len(MAGIC) + 9 : len(MAGIC) + 9 + length]
    if opcode != HEADER or not 8 <= length <= MAX_HEADER_BYTES or len(body) < length:
        return None
    try:
        (n,) = struct.unpack_from("<I", body)
        profile = body[4 : 4 + n].decode()
        (m,) = struct.unpack_from("<I", body, 4 + n)
        library = body[8 + n : 8 + n + m].decode()
    except (struct.error, UnicodeDecodeError):
        return None
    if 8 + n + m != length:
        return None
    return profile, library


def require_rams_recording(path: Path, profile: str = PROFILE, kind: str = "a RAMS recording") -> None:
    """Refuse anything but an MCAP file whose Header names ``profile`` (DataError, 65)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MAGIC) + 9)
            if len(head) < len(MAGIC) + 9 or not head.startswith(MAGIC):
                raise DataError(f"{path}: not {kind} (not an MCAP file)")
            opcode, length = struct.unpack_from("<BQ", head, len(MAGIC))
            if opcode != HEADER or not 8 <= length <= MAX_HEADER_BYTES:
                raise DataError(f"{path}: not {kind} (no MCAP header record)")
            head += fh.read(length)
    except OSError as exc:
        raise NoInputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    strings = _header_strings(head)
    if strings is None:
        raise DataError(f"{path}: not {kind} (malformed MCAP header)")
    if strings[0] != profile:
        raise DataError(f"{path}: not {kind} (MCAP profile {strings[0]!r}, expected {profile!r})")


def is_rams_recording(path: Path) -> bool:
    """True when ``path`` is an MCAP file with the ``rams`` profile (a RAMS recording, not a ROS 2 bag)."""
    try:
        require_rams_recording(path)
    except (DataError, NoInputError):
        return False
    return True


def written_by_rams(path: Path) -> bool:
    """True when ``path`` is a regular file (not a symlink) whose MCAP header names RAMS as its writer.

    Retention deletes only such files; it never follows a link or blocks on a FIFO.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        head = os.pread(fd, 4096, 0)
    except OSError:
        return False
    finally:
        os.close(fd)
    strings = _header_strings(head)
    return strings is not None and strings[0] == PROFILE and strings[1].startswith(LIBRARY)
