"""Turn leftover ``*.mcap.active`` files into valid, indexed MCAP files.

The walk reads the file record by record and keeps every message of every
chunk whose CRC verifies. A damaged record does not end it: the walk
resynchronises on the next chunk that verifies (scanning from the end of the
last verified one) and goes on, so one flipped bit costs the chunk it hits.
The writer repeats each channel's record in every chunk that uses it; a schema
lost with the first chunk is restored from schemas.py when the channel's
``schema_version`` names a version this RAMS knows (messages.VERSIONS).

The original is deleted only once the output, read back, holds every message
the walk could read; otherwise it is kept as ``*.mcap.active.damaged``. An
empty leftover is deleted without an output. An existing ``.mcap`` is never
overwritten. A read or write error is an error (RecordingIOError), not damage.
"""

from __future__ import annotations

import os
import stat
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path

import structlog
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from ..errors import RecordingError, RecordingIOError
from ..filekind import file_kind
from . import schemas as layout
from .dirlock import DirectoryLock
from .messages import VERSIONS
from .retention import MAGIC
from .writer import ACTIVE_SUFFIX, _fsync_dir

log = structlog.get_logger(__name__)

DAMAGED_SUFFIX = ".damaged"
_KNOWN_VERSIONS = {str(v) for v in VERSIONS}  # a lost schema of these is restored from the layout
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_SKIPPED = {0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E, 0x0F}  # indexes, summary, attachments, data end
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4  # start, end, uncompressed size, crc, compression length
_MAX_RECORD = 256 * 2**20
_COMPRESSIONS = {b"", b"lz4", b"zstd"}


@dataclass(frozen=True)
class RecoveryReport:
    source: Path
    output: Path | None  # None: nothing readable (an empty leftover is deleted, anything else kept)
    messages: int  # written to output
    channels: int
    truncated: bool  # any damage: a truncated tail or a bad region skipped
    error: str | None  # the first damage found
    damaged_regions: int = 0
    readable: int = 0  # messages the walk could read, orphans included
    restored_schemas: int = 0
    kept: Path | None = None  # where the original was kept when the output is not complete

    def describe(self) -> str:
        """One line for ``rams recover``."""
        damage = f"{self.damaged_regions} damaged region(s) skipped, first: {self.error}" if self.truncated else ""
        if self.output is None:
            if self.kept is None:
                return f"{self.source}: empty leftover (no message), deleted"
            return f"{self.source}: no readable message ({damage}); original kept as {self.kept}"
        notes = [damage] if damage else []
        if self.restored_schemas:
            notes.append(f"{self.restored_schemas} lost schema(s) restored from the RAMS layout")
        if self.kept is not None:
            notes.append(
                f"{self.readable - self.messages} readable message(s) not recovered, original kept as {self.kept}"
            )
        note = f" ({'; '.join(notes)})" if notes else ""
        return f"{self.source} -> {self.output}: {self.messages} messages on {self.channels} channels{note}"


class _Damage(Exception):
    """A record that does not parse or verify."""


class _Walk:
    """Schemas, channels and messages of every readable record, in file order."""

    def __init__(self, fd: int, size: int):
        self.fd, self.size = fd, size
        self.damage: list[_Damage] = []
        self.header_end: int | None = None

    def empty(self) -> bool:
        """Nothing but the MCAP magic and header (either possibly cut) and zeros: a failed open.

        Anything else, even unreadable, may hold data and is kept.
        """
        return self._zeros_to_end(self.header_end if self.header_end is not None else 8 + 9 + 1024)

    def _read(self, pos: int, n: int) -> bytes:
        try:
            return os.pread(self.fd, n, pos)
        except OSError as exc:
            raise RecordingIOError(f"read error at byte {pos}: {exc.strerror or exc}") from exc

    def records(self) -> Iterator[Schema | Channel | Message]:
        pos: int | None
        pos = trusted = 0
        if self._read(0, 8) == MAGIC:
            pos = trusted = 8
        elif self.size:
            self._note(0, _Damage("no MCAP magic"))
            pos = self._resync(0)
        while pos is not None and pos < self.size:
            if self.size - pos == 8 and self._read(pos, 8) == MAGIC:
                break  # a finished file's closing magic
            try:
                op, end, found = self._record(pos)
            except _Damage as exc:
                self._note(pos, exc)
                pos = self._resync(trusted)
                continue
            yield from found
            if op == _HEADER and pos == 8:
                self.header_end = end
            pos = end
            if op == _CHUNK:
                trusted = end

    def _note(self, pos: int, exc: _Damage) -> None:
        exc.args = (f"{exc.args[0]} at byte {pos}",)
        self.damage.append(exc)

    def _zeros_to_end(self, pos: int) -> bool:
        while pos < self.size:
            block = self._read(pos, 1 << 20)
            if block.strip(b"\x00"):
                return False
            pos += len(block)
        return True

    def _record(self, pos: int) -> tuple[int, int, list[Schema | Channel | Message]]:
        head = self._read(pos, 9)
        if len(head) < 9:
            raise _Damage("truncated record")
        op, length = struct.unpack("<BQ", head)
        end = pos + 9 + length
        if op not in _SKIPPED | {_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX}:
            raise _Damage(f"unknown opcode 0x{op:02x}")
        if end > self.size:
            raise _Damage(f"record of {length} bytes runs past the end")
        if op in _SKIPPED or op in (_HEADER, _FOOTER):
            return op, end, []
        body = self._read(pos + 9, length)
        try:
            if op == _CHUNK:
                return op, end, self._chunk(body, require_crc=False)
            if op == _MESSAGE_INDEX:
                (n,) = struct.unpack_from("<I", body, 2)
                if n % 16 or 6 + n != length:
                    raise _Damage("malformed message index")
                return op, end, []
            stream = ReadDataStream(BytesIO(body))
            rec = (
                {_SCHEMA: Schema.read, _CHANNEL: Channel.read}[op](stream)
                if op != _MESSAGE
                else Message.read(stream, length)
            )
            if stream.count != length:
                raise _Damage("record length mismatch")
            return op, end, [rec]
        except _Damage:
            raise
        except Exception as exc:  # noqa: BLE001 - struct, mcap, zstd, lz4, unicode errors: all damage
            raise _Damage(f"{type(exc).__name__}: {exc}") from None

    @staticmethod
    def _chunk(body: bytes, require_crc: bool) -> list[Schema | Channel | Message]:
        if len(body) < _CHUNK_FIXED + 8:
            raise _Damage("short chunk")
        start, end, usize, crc, clen = struct.unpack_from("<QQQII", body)
        comp = body[_CHUNK_FIXED : _CHUNK_FIXED + clen]
        if clen > 8 or comp not in _COMPRESSIONS or usize > _MAX_RECORD or (require_crc and not crc):
            raise _Damage("bad chunk header")
        (dlen,) = struct.unpack_from("<Q", body, _CHUNK_FIXED + clen)
        if _CHUNK_FIXED + clen + 8 + dlen != len(body):
            raise _Damage("chunk length mismatch")
        data = body[_CHUNK_FIXED + clen + 8 :]
        chunk = Chunk(
            compression=comp.decode(),
            data=data,
            message_start_time=start,
            message_end_time=end,
            uncompressed_crc=crc,
            uncompressed_size=usize,
        )
        return [r for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, (Schema, Channel, Message))]

    def _resync(self, start: int) -> int | None:
        """Offset of the next chunk at or after ``start`` that parses and whose CRC verifies."""
        block = 1 << 20
        pos = start
        while pos < self.size:
            window = self._read(pos, block + 9)
            i = window.find(b"\x06")
            while 0 <= i < min(block, len(window)):
                if self._is_chunk(pos + i):
                    return pos + i
                i = window.find(b"\x06", i + 1)
            pos += block
        return None

    def _is_chunk(self, pos: int) -> bool:
        head = self._read(pos, 9 + _CHUNK_FIXED)
        if len(head) < 9 + _CHUNK_FIXED:
            return False
        (length,) = struct.unpack_from("<Q", head, 1)
        if not _CHUNK_FIXED + 8 <= length <= min(self.size - pos - 9, _MAX_RECORD):
            return False
        body = self._read(pos + 9, length)
        try:
            self._chunk(body, require_crc=True)
        except Exception:  # noqa: BLE001 - not a chunk boundary
            return False
        return True


def _open_leftover(src: Path) -> int:
    if not src.name.endswith(".mcap" + ACTIVE_SUFFIX):
        raise RecordingError(f"{src}: not an active recording (expected a .mcap{ACTIVE_SUFFIX} suffix)")
    try:
        st = os.lstat(src)
        if not stat.S_ISREG(st.st_mode):
            kind = file_kind(st.st_mode)
            raise RecordingError(f"{src}: is {kind}, not a recording; left untouched")
        fd = os.open(src, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)  # a FIFO must never block us
    except OSError as exc:
        raise RecordingIOError(f"{src}: cannot read: {exc.strerror or exc}; left untouched") from exc
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise RecordingError(f"{src}: not a regular file; left untouched")
    return fd


def _free_name(path: Path) -> Path:
    """``path`` or, when taken, ``<stem>-rN<suffix>``: recovery never overwrites a file."""
    stem, suffix = (path.name[: -len(".mcap")], ".mcap") if path.name.endswith(".mcap") else (path.name, "")
    n = 0
    while True:
        cand = path if n == 0 else path.with_name(f"{stem}-r{n}{suffix}")
        if not os.path.lexists(cand):
            return cand
        n += 1


def _link_new(src: Path, dest: Path) -> Path:
    """Give ``src`` the free name nearest ``dest`` without overwriting anything; returns it."""
    while True:
        cand = _free_name(dest)
        try:
            os.link(src, cand)
        except FileExistsError:
            continue
        except OSError:  # no hard links (vfat, exfat): the free name was just checked
            os.rename(src, cand)
            return cand
        os.unlink(src)
        return cand


def _write_output(walk: _Walk, tmp: Path) -> tuple[int, int, int, int]:
    """Write every message with a known channel; (written, readable, channels, restored schemas)."""
    file_schemas: dict[int, Schema] = {}
    file_channels: dict[int, Channel] = {}
    out_schemas: dict[int, int] = {}
    out_channels: dict[int, int] = {}
    written = readable = restored = 0
    with open(tmp, "xb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile=layout.PROFILE, library=f"{layout.LIBRARY} recover")
        for rec in walk.records():
            if isinstance(rec, Schema):
                file_schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                file_channels.setdefault(rec.id, rec)
            else:
                readable += 1
                if rec.channel_id not in out_channels:
                    ch = file_channels.get(rec.channel_id)
                    if ch is None:
                        continue  # orphan: counted in readable, so the original is kept
                    sid = 0
                    if ch.schema_id:
                        if ch.schema_id not in out_schemas:
                            s = file_schemas.get(ch.schema_id)
                            if s is not None:
                                out_schemas[ch.schema_id] = writer.register_schema(s.name, s.encoding, s.data)
                            elif ch.topic in layout.SCHEMAS and ch.metadata.get("schema_version") in _KNOWN_VERSIONS:
                                name, data = layout.schema_data(ch.topic, int(ch.metadata["schema_version"]))
                                out_schemas[ch.schema_id] = writer.register_schema(name, "jsonschema", data)
                                restored += 1
                            else:
                                continue
                        sid = out_schemas[ch.schema_id]
                    out_channels[rec.channel_id] = writer.register_channel(
                        ch.topic, ch.message_encoding, sid, ch.metadata
                    )
                writer.add_message(
                    out_channels[rec.channel_id],
                    log_time=rec.log_time,
                    data=rec.data,
                    publish_time=rec.publish_time,
                    sequence=rec.sequence,
                )
                written += 1
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    return written, readable, len(out_channels), restored


def _count_messages(path: Path) -> int:
    with open(path, "rb") as fh:
        return sum(1 for _ in make_reader(fh).iter_messages())


def _recover(src: Path) -> RecoveryReport:
    fd = _open_leftover(src)
    final = src.with_name(src.name[: -len(ACTIVE_SUFFIX)])
    tmp = final.with_name(final.name + ".recovering")
    try:
        walk = _Walk(fd, os.fstat(fd).st_size)
        if tmp.exists():
            tmp.unlink()  # a previous recovery's partial output (we hold the directory lock)
        try:
            written, readable, channels, restored = _write_output(walk, tmp)
            on_disk = _count_messages(tmp) if written else 0
            empty = readable == 0 and walk.empty()
        except RecordingIOError as exc:
            raise RecordingIOError(f"{src}: {exc}; left untouched") from exc
        except OSError as exc:
            raise RecordingIOError(
                f"{src}: cannot write {tmp.name}: {exc.strerror or exc}; the leftover stays for a later recovery"
            ) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)
    first = str(walk.damage[0]) if walk.damage else None
    output = kept = None
    if readable == 0:
        tmp.unlink()
        if empty:
            src.unlink()  # an empty leftover: a failed open or a kill before the first chunk
        else:
            kept = _link_new(src, src.with_name(src.name + DAMAGED_SUFFIX))
    else:
        output = _link_new(tmp, final)
        if on_disk != readable:
            kept = _link_new(src, src.with_name(src.name + DAMAGED_SUFFIX))
        else:
            src.unlink()
    _fsync_dir(src.parent)
    report = RecoveryReport(
        src, output, written, channels, bool(walk.damage), first, len(walk.damage), readable, restored, kept
    )
    log.info(
        "recording recovered" if output else "nothing to recover",
        source=str(src),
        output=str(output) if output else None,
        messages=written,
        readable=readable,
        damaged_regions=len(walk.damage),
        error=first,
        restored_schemas=restored,
        kept=str(kept) if kept else None,
    )
    return report


def leftovers(directory: str | os.PathLike[str]) -> list[Path]:
    """Every ``*.mcap.active`` in a directory, oldest name first."""
    return sorted(Path(directory).glob(f"*.mcap{ACTIVE_SUFFIX}"))


def recover_file(path: str | os.PathLike[str]) -> RecoveryReport:
    """Recover one leftover under its directory's lock (RecordingLocked while a recorder writes there)."""
    src = Path(path)
    with DirectoryLock(src.parent):
        return _recover(src)


def recover_dir(directory: str | os.PathLike[str]) -> list[RecoveryReport]:
    """Recover every leftover in a directory under one lock; the first failure raises."""
    with DirectoryLock(directory):
        return [_recover(p) for p in leftovers(directory)]
