"""Read a RAMS recording: the one iterator every tool uses, CRC-checked and decoded by the layout's codec.

``RecordingReader(path).messages(topics, start, stop, on_damage=...)`` is for a
RAMS recording what mcap's ``make_reader(f).iter_decoded_messages(topics=...)``
and rosbags' ``AnyReader.messages(connections, start, stop)`` are for theirs:
the report, ``rams info``, ``rams export``, replay (recorded frames, pressure
traces), the detection cache and the sweep all read through it, so they agree
on what a damaged file holds.

- Only what is asked for is decoded: a topic outside ``topics`` costs its
  share of the walk and nothing more. Each channel's decoder comes from
  ``decoders`` (by default the codec: msgspec decoders typed per topic and
  layout version, which check every field while they decode, in C).
- A message that does not match its layout is yielded with ``data=None`` and
  the reason in ``error``, so a tool counts it and goes on.
- Damage (walk.py: a chunk whose CRC fails, a record that does not parse, the
  data section's or the summary's CRC) goes to ``on_damage`` (damage.py); by
  default it is skipped and listed in ``damage``. A file that ends before its
  footer (``cut``) is not damage: a recorder's active file and a crash
  leftover end that way; a tool that expects a closed file says so.
"""

from __future__ import annotations

import functools
import gc
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
from mcap.records import Channel, Schema

from ..errors import DataError, NoInputError, RecordingIOError
from . import messages as codec
from .container import require_rams_recording
from .damage import Damage, OnDamage, RecordingDamaged
from .walk import Walk

Decode = Callable[[Any], Any]
DecoderFor = Callable[[Channel, "Schema | None"], "Decode | None"]  # may raise DataError: the channel is unreadable


@contextmanager
def collector_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector while a tool reads recordings.

    Decoded messages are plain dicts and lists without cycles: reference
    counting frees them. A tool that keeps thousands of them for a moment (the
    report scores frames in batches) otherwise pays for the collector
    scanning them again and again, for nothing.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


class Record(NamedTuple):
    topic: str
    log_time: int  # ns since the epoch
    data: Any  # the decoded message; None when it did not decode (``error`` says why); bytes without a decoder
    error: str | None = None


class RecordingReader:
    """One RAMS recording, read in file order (a file that is not one is refused when opened).

    After :meth:`messages` has run: ``count`` messages were walked (every
    topic, whatever the filters), ``damage`` lists what did not verify,
    ``cut`` says why the file ends before its footer (None: it does not),
    ``closed`` is True when the footer and every CRC were read and verified.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        profile: str = codec.PROFILE,
        kind: str = "a RAMS recording",
        validate_crcs: bool = True,
    ):
        self.path = Path(path)
        require_rams_recording(self.path, profile, kind)  # another RAMS layout (the cache) names its own
        self.validate_crcs = validate_crcs
        self.count = 0
        self.damage: list[Damage] = []
        self.cut: str | None = None
        self.closed = False

    @property
    def damaged_chunks(self) -> int:
        """Chunks (or regions that held one) skipped as damaged."""
        return sum(d.chunk for d in self.damage)

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start: int | None = None,
        stop: int | None = None,
        *,
        on_damage: OnDamage = "skip",
        decoders: DecoderFor | None = None,
    ) -> Iterator[Record]:
        """The messages on ``topics`` (all when None) with ``start <= log_time < stop`` (ns), decoded."""
        wanted = None if topics is None else frozenset(topics)
        decoder_for = decoders or _codec_decoder

        def damaged(damage: Damage) -> None:
            if on_damage == "raise":
                raise RecordingDamaged(self.path, walk.count, damage)
            if callable(on_damage):
                on_damage(damage)

        try:
            fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            raise NoInputError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        walk = Walk(fd, os.fstat(fd).st_size, validate_crcs=self.validate_crcs, on_damage=damaged)
        self.damage = walk.damage
        by_id: dict[int, _Entry | None] = {}
        generation = 0
        timed = start is not None or stop is not None
        lo = -1 if start is None else start
        hi = 2**64 if stop is None else stop
        try:
            for found in walk.batches():
                if walk.generation != generation:  # a channel id was given another definition
                    by_id.clear()
                    generation = walk.generation
                for cid, _seq, log_time, _pub, data in found:
                    try:
                        entry = by_id[cid]
                    except KeyError:
                        entry = by_id[cid] = self._entry(walk, cid, wanted, decoder_for)
                    if entry is None or (timed and not lo <= log_time < hi):
                        continue
                    topic, decode, error = entry
                    if decode is not None:
                        try:
                            d = decode(data)
                        except DataError as exc:
                            d, error = None, str(exc)
                        except msgspec.MsgspecError as exc:  # a decoder that is msgspec's own
                            d, error = None, str(exc)
                    elif error is None:
                        d = data  # a channel without a decoder: its bytes
                    else:
                        d = None
                    yield _tuple(Record, (topic, log_time, d, error))
        except RecordingIOError as exc:  # EIO and the like: what was read stays read
            walk.cut = str(exc)
        finally:
            os.close(fd)
            self.count, self.closed = walk.count, walk.closed and not walk.damage
            ended = walk.at_end or walk.damage  # damage that ends the walk speaks for itself
            self.cut = walk.cut or (None if ended else "the file ends without its footer (not closed)")

    @staticmethod
    def _entry(walk: Walk, cid: int, wanted: frozenset[str] | None, decoder_for: DecoderFor) -> _Entry | None:
        """How to yield a channel's messages; None: not wanted (or its channel record was lost)."""
        channel = walk.channels.get(cid)
        if channel is None or (wanted is not None and channel.topic not in wanted):
            return None
        try:
            return channel.topic, decoder_for(channel, walk.schemas.get(channel.schema_id)), None
        except DataError as exc:  # e.g. a layout version this RAMS does not know
            return channel.topic, None, str(exc)


def _codec_decoder(channel: Channel, schema: Schema | None) -> Decode | None:
    """The codec's decoder for a channel of the RAMS layout (None for another topic), by its layout version."""
    version = _version(channel, schema)
    return None if version is None else _decoder(channel.topic, version)


def reported_decoder(channel: Channel, schema: Schema | None) -> Decode | None:
    """``decoders=`` for the report: only the fields it reads (messages.reported_decoder)."""
    version = _version(channel, schema)
    return None if version is None else _reported(channel.topic, version)


def _version(channel: Channel, schema: Schema | None) -> int | None:
    """A RAMS channel's layout version (None: not a topic of the layout)."""
    spec = codec.TOPICS.get(channel.topic)
    if spec is None:
        return None
    return codec.SCHEMA_VERSION if spec.foxglove else codec.version_of(channel, schema)


@functools.cache
def _decoder(topic: str, version: int) -> codec.Decoder:
    """One codec Decoder per topic and version for every file read: making one costs more than a file's reading."""
    return codec.Decoder(topic, version)


@functools.cache
def _reported(topic: str, version: int) -> Decode:
    return codec.reported_decoder(topic, version)


_tuple = tuple.__new__  # builds a Record without NamedTuple's Python-level __new__ (once per message)
_Entry = tuple[str, "Decode | None", "str | None"]  # topic, decoder, why the channel cannot be decoded
