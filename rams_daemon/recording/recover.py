"""Turn leftover ``*.mcap.active`` files into valid, indexed MCAP files.

The walk (walk.py, the readers' own) reads the file record by record and
keeps every message of every chunk whose CRC verifies. A damaged record does
not end it: the walk resynchronises on the next chunk that verifies (scanning
from the end of the last verified one) and goes on, so one flipped bit costs
the chunk it hits.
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
from dataclasses import dataclass
from pathlib import Path

import structlog
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ..atomicfile import fsync_dir
from ..errors import RecordingError, RecordingIOError
from ..filekind import file_kind
from . import messages
from . import schemas as layout
from .dirlock import DirectoryLock
from .messages import VERSIONS
from .walk import Walk
from .writer import ACTIVE_SUFFIX

log = structlog.get_logger(__name__)

DAMAGED_SUFFIX = ".damaged"
_KNOWN_VERSIONS = {str(v) for v in VERSIONS}  # a lost schema of these is restored from the layout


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


def _write_output(walk: Walk, tmp: Path) -> tuple[int, int, int, int]:
    """Write every message with a known channel; (written, readable, channels, restored schemas)."""
    out_schemas: dict[int, int] = {}
    out_channels: dict[int, int] = {}
    written = readable = restored = 0
    with open(tmp, "xb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile=messages.PROFILE, library=f"{messages.LIBRARY} recover")
        for channel_id, sequence, log_time, publish_time, data in walk.messages():
            readable += 1
            if channel_id not in out_channels:
                ch = walk.channels.get(channel_id)
                if ch is None:
                    continue  # orphan: counted in readable, so the original is kept
                sid = 0
                if ch.schema_id:
                    if ch.schema_id not in out_schemas:
                        s = walk.schemas.get(ch.schema_id)
                        if s is not None:
                            out_schemas[ch.schema_id] = writer.register_schema(s.name, s.encoding, s.data)
                        elif ch.topic in layout.SCHEMAS and ch.metadata.get("schema_version") in _KNOWN_VERSIONS:
                            name, schema = layout.schema_data(ch.topic, int(ch.metadata["schema_version"]))
                            out_schemas[ch.schema_id] = writer.register_schema(name, "jsonschema", schema)
                            restored += 1
                        else:
                            continue
                    sid = out_schemas[ch.schema_id]
                out_channels[channel_id] = writer.register_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
            writer.add_message(
                out_channels[channel_id], log_time=log_time, data=data, publish_time=publish_time, sequence=sequence
            )
            written += 1
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    return written, readable, len(out_channels), restored


def _count_messages(path: Path) -> int:
    with open(path, "rb") as fh:
        return sum(1 for _ in make_reader(fh).iter_messages())


def salvage(src: Path) -> RecoveryReport:
    """Recover one leftover; the caller holds the directory's lock (recover_file, start-up)."""
    fd = _open_leftover(src)
    final = src.with_name(src.name[: -len(ACTIVE_SUFFIX)])
    tmp = final.with_name(final.name + ".recovering")
    try:
        walk = Walk(fd, os.fstat(fd).st_size)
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
    damage = [str(d) for d in walk.damage] + ([walk.cut] if walk.cut else [])  # a leftover's cut tail counts
    first = damage[0] if damage else None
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
    fsync_dir(src.parent)
    report = RecoveryReport(src, output, written, channels, bool(damage), first, len(damage), readable, restored, kept)
    log.info(
        "recording recovered" if output else "nothing to recover",
        source=str(src),
        output=str(output) if output else None,
        messages=written,
        readable=readable,
        damaged_regions=len(damage),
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
        return salvage(src)


def recover_dir(directory: str | os.PathLike[str]) -> list[RecoveryReport]:
    """Recover every leftover in a directory under one lock; the first failure raises."""
    with DirectoryLock(directory):
        return [salvage(p) for p in leftovers(directory)]
