"""Turn leftover ``*.mcap.active`` files into valid, indexed MCAP files.

The reader walks the file record by record and keeps every message of every
complete, CRC-valid chunk; the first truncated or corrupt record ends the
walk. No error in the input can escape as anything but a report.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import structlog
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from ..errors import RecordingError
from .writer import ACTIVE_SUFFIX, _fsync_dir

log = structlog.get_logger(__name__)

# A damaged file can raise almost anything from inside the mcap reader and its
# decompressors (struct.error, EndOfFile, McapError, CRCValidationError, zstd and
# lz4 errors, UnicodeDecodeError, MemoryError): every one ends the walk.
_DAMAGE = (Exception,)


@dataclass(frozen=True)
class RecoveryReport:
    source: Path
    output: Path | None
    messages: int
    channels: int
    truncated: bool
    error: str | None


def salvage(path: Path) -> Iterator[Schema | Channel | Message]:
    """Yield schemas, channels and messages of every readable chunk, in file order.

    A damaged record raises from inside the mcap reader; the caller stops there.
    """
    with open(path, "rb") as fh:
        reader = StreamReader(fh, emit_chunks=True, record_size_limit=256 * 2**20)
        for record in reader.records:
            if isinstance(record, Chunk):
                inner = breakup_chunk(record, validate_crc=True)
                for r in inner:
                    if isinstance(r, (Schema, Channel, Message)):
                        yield r
            elif isinstance(record, (Schema, Channel, Message)):
                yield record


def recover_file(path: str | os.PathLike[str]) -> RecoveryReport:
    """Rewrite ``X.mcap.active`` as ``X.mcap`` with every salvageable message, then delete it."""
    src = Path(path)
    if not src.name.endswith(ACTIVE_SUFFIX):
        raise RecordingError(f"{src}: not an active recording (expected a {ACTIVE_SUFFIX} suffix)")
    final = src.with_name(src.name[: -len(ACTIVE_SUFFIX)])
    tmp = final.with_name(final.name + ".recovering")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    pending: dict[int, Channel] = {}
    messages = 0
    error: str | None = None
    with open(tmp, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile="rams", library="rams-daemon recover")
        it = salvage(src)
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except _DAMAGE as exc:  # truncated or corrupt tail: keep what we have
                error = f"{type(exc).__name__}: {exc}"
                break
            if isinstance(rec, Schema):
                if rec.id not in schemas:
                    schemas[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                pending.setdefault(rec.id, rec)
            else:
                if rec.channel_id not in channels:
                    ch = pending.get(rec.channel_id)
                    if ch is None or (ch.schema_id and ch.schema_id not in schemas):
                        continue
                    channels[rec.channel_id] = writer.register_channel(
                        ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0), ch.metadata)
                writer.add_message(channels[rec.channel_id], log_time=rec.log_time, data=rec.data,
                                   publish_time=rec.publish_time, sequence=rec.sequence)
                messages += 1
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, final)
    src.unlink()
    _fsync_dir(final.parent)
    report = RecoveryReport(src, final, messages, len(channels), error is not None, error)
    log.info("recording recovered", source=str(src), output=str(final), messages=messages,
             truncated=report.truncated, error=error)
    return report


def recover_dir(directory: str | os.PathLike[str]) -> list[RecoveryReport]:
    """Recover every leftover ``*.mcap.active`` in a directory (oldest name first)."""
    reports = []
    for path in sorted(Path(directory).glob(f"*.mcap{ACTIVE_SUFFIX}")):
        reports.append(recover_file(path))
    return reports
