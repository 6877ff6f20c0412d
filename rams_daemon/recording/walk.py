"""Walk an MCAP file record by record, verifying every CRC its writer filled in.

The one low-level pass over a recording, for the readers (read.py) and for
recovery (recover.py). Each chunk is decompressed and its CRC checked before
any of its messages is passed on; the data section's CRC (the DataEnd record)
and the summary's CRC (the Footer) are checked when the writer filled them in
(0 means it did not; the recorder always does). A record that does not parse
or verify is a Damage: the walk notes it and resynchronises on the next chunk
that parses and verifies (scanning from the end of the last verified one), so
one flipped bit costs the chunk it hits. A file that simply stops (a crash
leftover, a copy cut short, a zero-filled tail after a power cut) is ``cut``,
not damaged.

Messages are parsed with one ``struct`` unpack each straight out of the
decompressed chunk: mcap's own reader
builds several Python objects per record, which costs more than decoding the
JSON. Reads go through ``pread`` on a descriptor: at most one record is held
at a time and a FIFO never blocks the walk.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Iterator
from io import BytesIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Message, Schema

from ..errors import RecordingIOError
from .container import (
    ATTACHMENT,
    ATTACHMENT_INDEX,
    CHANNEL,
    CHUNK,
    CHUNK_INDEX,
    DATA_END,
    FOOTER,
    HEADER,
    MAGIC,
    MESSAGE,
    MESSAGE_INDEX,
    METADATA,
    METADATA_INDEX,
    SCHEMA,
    STATISTICS,
    SUMMARY_OFFSET,
)
from .damage import Damage

_REC = struct.Struct("<BQ")  # opcode, length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQII")  # message start and end time, uncompressed size, CRC, compression length
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, summary CRC
_CHUNK_FIXED = _CHUNK.size
_MAX_RECORD = 256 * 2**20
_COMPRESSIONS = (b"", b"lz4", b"zstd")
_PASSED = frozenset({CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX, STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET})
_KNOWN = _PASSED | {HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, DATA_END}
_BLOCK = 1 << 20

MessageTuple = tuple[int, int, int, int, bytes]  # channel id, sequence, log time, publish time, data


class _Bad(Exception):
    """A record that does not parse or verify (the walk turns it into a Damage)."""


class Walk:
    """The messages of one MCAP file in file order; ``schemas`` and ``channels`` fill in as they come.

    After (or during) the walk: ``damage`` lists what did not verify, ``cut``
    says where and why the file stops inside a record (or in zeros), ``closed``
    is True once the footer and the closing magic were read: a file that is
    neither cut nor closed ends between records without its footer.
    ``validate_crcs=False`` exists to measure what the checks cost.
    """

    def __init__(
        self, fd: int, size: int, *, validate_crcs: bool = True, on_damage: Callable[[Damage], None] | None = None
    ):
        self.fd, self.size, self.validate_crcs, self.on_damage = fd, size, validate_crcs, on_damage
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.damage: list[Damage] = []
        self.cut: str | None = None
        self.closed = False
        self.at_end = False  # reached the records after the data (DataEnd, Footer), verified or not
        self.header_end: int | None = None
        self.chunks = 0  # chunks whose messages were read
        self.count = 0  # messages passed on
        self.generation = 0  # goes up when a channel id is given another definition
        self._crc = 0  # data section CRC of the bytes walked so far, while they are contiguous from 0
        self._contiguous = True
        self._zstd = zstandard.ZstdDecompressor()

    # ---------------------------------------------------------------- reading
    def _read(self, pos: int, n: int) -> bytes:
        try:
            return os.pread(self.fd, n, pos)
        except OSError as exc:  # EIO, a file on a vanished mount: an error, not damage
            raise RecordingIOError(f"read error at byte {pos}: {exc.strerror or exc}") from exc

    def empty(self) -> bool:
        """Nothing but the MCAP magic and header (either possibly cut) and zeros: a failed open.

        Anything else, even unreadable, may hold data and is kept.
        """
        return self._zeros(self.header_end if self.header_end is not None else 8 + 9 + 1024)

    def _note(self, pos: int, reason: str, chunk: bool = True) -> None:
        damage = Damage(pos, reason, chunk)
        self.damage.append(damage)
        if self.on_damage is not None:
            self.on_damage(damage)  # may raise: the walk then ends here

    def messages(self) -> Iterator[MessageTuple]:
        """Every message that verifies, in file order (damage noted, the walk goes on)."""
        for found in self.batches():
            yield from found

    def batches(self) -> Iterator[list[MessageTuple]]:
        """:meth:`messages`, a chunk's worth at a time (the readers' loop runs once per message, not twice)."""
        pos: int | None = 0
        trusted = 0
        if self._read(0, 8) == MAGIC:
            pos = trusted = 8
            self._crc = zlib.crc32(MAGIC)
        elif self.size:
            if self._zeros(0):
                self.cut = "the file holds only zeros"
                return
            self._note(0, "no MCAP magic", chunk=False)
            pos = self._resync(0)
        while pos is not None and pos < self.size:
            head = self._read(pos, 9)
            if len(head) < 9:
                self.cut = f"the file ends inside a record (cut short) at byte {pos}"
                return
            op, length = _REC.unpack(head)
            end = pos + 9 + length
            if op not in _KNOWN or end > self.size:
                if self._zeros(pos):
                    self.cut = f"the file ends in zeros from byte {pos} (cut short)"
                    return
                bad = f"unknown record opcode 0x{op:02x}" if op not in _KNOWN else f"record of {length} bytes"
                nxt = self._resync(trusted)
                if nxt is None and op in _KNOWN:  # nothing verifies after it: the file was cut
                    self.cut = f"the file ends inside a record (cut short) at byte {pos}"
                    return
                self._note(pos, bad + (" runs past the end" if op in _KNOWN else ""), chunk=op == CHUNK)
                pos = nxt
                continue
            if op in (DATA_END, FOOTER):
                self.at_end = True
                if op == DATA_END:
                    self._data_end(pos, end)
                else:  # a footer without DataEnd: check it all the same
                    self._footer(pos, pos)
                return
            body = self._read(pos + 9, length)
            if len(body) < length:  # the file shrank under us
                self.cut = f"the file ends inside a record (cut short) at byte {pos}"
                return
            if self._contiguous and self.validate_crcs:
                self._crc = zlib.crc32(body, zlib.crc32(head, self._crc))
            if op == CHUNK:
                try:
                    data = self._decompress(body, require_crc=False)
                except _Bad as exc:
                    self._note(pos, f"chunk {exc}")
                    pos = self._resync(trusted)
                    continue
                self.chunks += 1
                found: list[MessageTuple] = []
                try:
                    self._chunk_messages(data, found)
                except _Bad as exc:  # it verifies, so it is what its writer wrote: skip the rest of it
                    self._note(pos, f"chunk {exc}")
                self.count += len(found)
                yield found
                pos = trusted = end
                continue
            try:
                if op == MESSAGE_INDEX:
                    if length < 6 or length != 6 + struct.unpack_from("<I", body, 2)[0] or (length - 6) % 16:
                        raise _Bad("malformed message index")
                elif op == HEADER:
                    if pos == 8:
                        self.header_end = end
                elif op in (SCHEMA, CHANNEL, MESSAGE):  # outside chunks (an unchunked writer)
                    msg = self._record(op, memoryview(body))
                    if msg is not None:
                        self.count += 1
                        yield [msg]
            except _Bad as exc:
                self._note(pos, str(exc), chunk=op == MESSAGE)
                pos = self._resync(trusted)
                continue
            pos = end

    # ---------------------------------------------------------------- chunks
    def _decompress(self, body: bytes, require_crc: bool) -> bytes:
        if len(body) < _CHUNK_FIXED + 8:
            raise _Bad("too short")
        _start, _end, usize, crc, clen = _CHUNK.unpack_from(body)
        comp = body[_CHUNK_FIXED : _CHUNK_FIXED + clen]
        if clen > 8 or comp not in _COMPRESSIONS or usize > _MAX_RECORD or (require_crc and not crc):
            raise _Bad("header is malformed")
        (dlen,) = struct.unpack_from("<Q", body, _CHUNK_FIXED + clen)
        at = _CHUNK_FIXED + clen + 8
        if at + dlen != len(body):
            raise _Bad("length does not match its data")
        raw = memoryview(body)[at:]
        try:
            if comp == b"zstd":
                data = self._zstd.decompress(raw, max_output_size=usize)
            elif comp == b"lz4":
                import lz4.frame

                data = lz4.frame.decompress(raw)
            else:
                data = bytes(raw)
        except Exception as exc:  # noqa: BLE001 - zstd and lz4 raise their own types on damaged data
            raise _Bad(f"does not decompress ({type(exc).__name__})") from None
        if len(data) != usize:
            raise _Bad(f"decompresses to {len(data)} bytes, its header says {usize}")
        if self.validate_crcs and crc and zlib.crc32(data) != crc:
            raise _Bad("CRC mismatch")
        return data

    def _chunk_messages(self, data: bytes, found: list[MessageTuple]) -> None:
        """Append the chunk's messages to ``found`` (its schemas and channels are kept)."""
        view = memoryview(data)
        pos, n = 0, len(data)
        unpack_rec, unpack_msg, append = _REC.unpack_from, _MSG.unpack_from, found.append
        while pos < n:
            if pos + 9 > n:
                raise _Bad("ends inside a record")
            op, length = unpack_rec(data, pos)
            end = pos + 9 + length
            if end > n:
                raise _Bad("has a record that runs past its end")
            if op == MESSAGE:
                if length < 22:
                    raise _Bad("has a malformed message")
                cid, seq, log_time, publish_time = unpack_msg(data, pos + 9)
                append((cid, seq, log_time, publish_time, data[pos + 31 : end]))
            elif op in (SCHEMA, CHANNEL):
                self._record(op, view[pos + 9 : end])
            else:
                raise _Bad(f"holds a record of opcode 0x{op:02x}")
            pos = end

    def _record(self, op: int, body: memoryview) -> MessageTuple | None:
        """A Schema or Channel (kept) or a Message (returned) outside the fast path."""
        kind = {SCHEMA: "schema", CHANNEL: "channel", MESSAGE: "message"}[op]
        try:
            stream = ReadDataStream(BytesIO(body))
            rec = Schema.read(stream) if op == SCHEMA else Channel.read(stream) if op == CHANNEL else None
            m = Message.read(stream, len(body)) if rec is None else None
        except Exception as exc:  # noqa: BLE001 - struct, unicode and mcap errors: all damage
            raise _Bad(f"malformed {kind} record ({type(exc).__name__})") from None
        if stream.count != len(body):
            raise _Bad(f"malformed {kind} record (length mismatch)")
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            if self.channels.get(rec.id) != rec:
                self.channels[rec.id] = rec
                self.generation += 1
        elif m is not None:
            return m.channel_id, m.sequence, m.log_time, m.publish_time, bytes(m.data)
        return None

    # ---------------------------------------------------------------- the end of the file
    def _data_end(self, pos: int, end: int) -> None:
        body = self._read(pos + 9, end - pos - 9)
        if len(body) < 4:
            self._note(pos, "malformed data end record", chunk=False)
            return
        (expected,) = struct.unpack_from("<I", body)
        if self.validate_crcs and expected and self._contiguous and not self.damage and expected != self._crc:
            self._note(
                pos,
                "data section CRC mismatch (a change outside the chunks' own CRCs: "
                "the file header, a chunk header or a message index)",
                chunk=False,
            )
        self._footer(end, end)

    def _footer(self, summary_at: int, pos: int) -> None:
        """The summary (checked whole against the footer's CRC), the footer and the closing magic."""
        tail = self._read(pos, self.size - pos) if self.size - pos <= _MAX_RECORD else b""
        at = len(tail) - 8 - _FOOTER.size
        if at < 0 or tail[-8:] != MAGIC:
            self._note(self.size - 8 if len(tail) >= 8 else pos, "no closing MCAP magic", chunk=False)
            return
        op, length, start, offsets, crc = _FOOTER.unpack_from(tail, at)
        if op != FOOTER or length != 20:
            self._note(pos + at, "malformed footer", chunk=False)
            return
        if start not in (0, summary_at) or (start and not start <= offsets <= pos + at) or (not start and at):
            self._note(pos + at, "footer points at no summary", chunk=False)
            return
        if self.validate_crcs and crc and zlib.crc32(tail[: at + 1 + 8 + 16]) != crc:
            self._note(start or pos, "summary CRC mismatch (the index and statistics after the data)", chunk=False)
            return
        self.closed = True

    # ---------------------------------------------------------------- after damage
    def _zeros(self, pos: int) -> bool:
        while pos < self.size:
            block = self._read(pos, _BLOCK)
            if not block:
                break
            if block.strip(b"\x00"):
                return False
            pos += len(block)
        return True

    def _resync(self, start: int) -> int | None:
        """Offset of the next chunk at or after ``start`` that parses and whose CRC verifies."""
        self._contiguous = False
        pos = start
        while pos < self.size:
            window = self._read(pos, _BLOCK + 9)
            i = window.find(b"\x06")
            while 0 <= i < min(_BLOCK, len(window)):
                if self._is_chunk(pos + i):
                    return pos + i
                i = window.find(b"\x06", i + 1)
            pos += _BLOCK
        return None

    def _is_chunk(self, pos: int) -> bool:
        head = self._read(pos, 9 + _CHUNK_FIXED)
        if len(head) < 9 + _CHUNK_FIXED:
            return False
        (length,) = struct.unpack_from("<Q", head, 1)
        if not _CHUNK_FIXED + 8 <= length <= min(self.size - pos - 9, _MAX_RECORD):
            return False
        try:
            self._decompress(self._read(pos + 9, length), require_crc=True)
        except _Bad:
            return False
        return True
