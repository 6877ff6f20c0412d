"""The rotating, crash-safe MCAP recorder.

The file being written is ``*.mcap.active``; on rotation or close it gets its
footer, is fsynced and renamed to ``*.mcap``. Chunks are flushed to the OS at
least every ``flush_interval_s`` (the crash-loss bound) and fsynced every
``fsync_interval_s`` (the power-cut bound). Every chunk carries the Channel
record of each channel it holds messages for, so recovery can decode any chunk
whose CRC verifies even when an earlier one is damaged. The recorder holds the
directory's advisory lock (dirlock.py) for its whole life. Write errors
(ENOSPC, EFBIG, EIO) put the recorder in a degraded state: messages are
dropped and counted, retention is run, and a new file is tried every
``retry_s`` (a file whose opening failed is removed again); files already
closed are never touched by this path.
"""

from __future__ import annotations

import os
import re
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import structlog
from mcap._chunk_builder import ChunkBuilder
from mcap.records import Channel, Message
from mcap.writer import CompressionType, Writer

from ..atomicfile import fsync_dir
from ..config import RecordingConfig
from ..errors import RecordingError
from . import messages, schemas
from .dirlock import DirectoryLock
from .messages import encode
from .retention import VRU_METADATA, age_limits, enforce_retention

if TYPE_CHECKING:
    import numpy as np

log = structlog.get_logger(__name__)

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
ACTIVE_SUFFIX = ".active"
# The latest time a recording holds: the layout's {sec, nsec} ends at sec 2**32 - 1 (2106-02-07T06:28:15Z),
# before MCAP's uint64 log times do. A message timed outside [0, LAST_NS] is refused, not written.
LAST_NS = 2**32 * 1_000_000_000 - 1
_VERSIONED = frozenset(t for t, spec in messages.TOPICS.items() if not spec.foxglove)  # carry schema_version


class RecordingTimeError(RecordingError):
    """A message timed before 1970 or after LAST_NS: the file cannot hold it (exit 65)."""


def file_name(host: str, start_unix: float, seq: int) -> str:
    """``rams-<host>-<UTC start>-<seq>.mcap``, sortable by host then time."""
    host = re.sub(r"[^A-Za-z0-9_.]+", "_", host) or "host"
    stamp = (
        datetime.fromtimestamp(start_unix, timezone.utc).strftime("%Y%m%dT%H%M%S")
        + f"{int(start_unix * 1000) % 1000:03d}Z"
    )
    return f"rams-{host}-{stamp}-{seq:04d}.mcap"


@dataclass
class RecorderStats:
    files_closed: int = 0
    messages: int = 0
    dropped: int = 0
    write_errors: int = 0
    deleted_files: int = 0
    deleted_bytes: int = 0
    fsyncs: int = 0
    fsync_seconds: float = 0.0
    per_topic: dict[str, int] = field(default_factory=dict)


class _SelfDescribingChunk(ChunkBuilder):
    """A chunk that writes a channel's record before its first message in the chunk.

    Channel records are small (about 70 bytes); repeating the schemas too would
    add about half again to a 1 s chunk, so a schema lost with the first chunk is
    restored at recovery from schemas.py instead (see recover.py).
    """

    def __init__(self) -> None:
        super().__init__()
        self._known: dict[int, Channel] = {}
        self._described: set[int] = set()

    def add_channel(self, channel: Channel) -> None:
        super().add_channel(channel)
        self._known[channel.id] = channel
        self._described.add(channel.id)

    def add_message(self, message: Message) -> None:
        if message.channel_id not in self._described:
            self._known[message.channel_id].write(self.record_writer)
            self._described.add(message.channel_id)
        super().add_message(message)

    def reset(self) -> None:
        super().reset()  # type: ignore[no-untyped-call]  # mcap's ChunkBuilder.reset is unannotated
        self._described.clear()


class _ChunkWriter(Writer):
    """mcap's Writer with self-describing chunks (mcap has no hook for it; pinned < 2)."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        # mcap's Writer.__init__ is unannotated, so mypy cannot type its private attribute
        assert isinstance(self._Writer__chunk_builder, ChunkBuilder)  # type: ignore[has-type]
        self._Writer__chunk_builder = _SelfDescribingChunk()


class _OpenFile:
    """One MCAP file being written."""

    def __init__(self, path: Path, compression: str, chunk_size: int):
        self.path = path
        self.fh = open(path, "xb")
        # the data section's CRC covers what the chunks' own CRCs do not (headers, message indexes)
        self.writer: Writer = _ChunkWriter(
            self.fh, chunk_size=chunk_size, compression=_COMPRESSION[compression], enable_data_crcs=True
        )
        self.writer.start(profile=messages.PROFILE, library=messages.LIBRARY)
        self.channels: dict[str, int] = {}
        for topic in schemas.SCHEMAS:
            name, data = schemas.schema_data(topic)
            sid = self.writer.register_schema(name, "jsonschema", data)
            self.channels[topic] = self.writer.register_channel(
                topic, "json", sid, metadata={"schema_version": str(messages.SCHEMA_VERSION)}
            )
        self.opened = time.monotonic()
        self.synced = False  # the directory entry is fsynced with the file's first fsync
        self.synced_bytes = 0
        self.vru_frames = 0  # marked at close: retention keeps files with VRU frames longer

    @property
    def size(self) -> int:
        return self.fh.tell()

    def flush(self) -> None:
        self.writer.flush()

    def finish(self) -> Path:
        """Footer, fsync, rename from ``.active``; returns the final path."""
        self.writer.add_metadata(VRU_METADATA, {"vru_frames": str(self.vru_frames)})
        self.writer.finish()
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.fh.close()
        final = self.path.with_name(self.path.name[: -len(ACTIVE_SUFFIX)])
        os.replace(self.path, final)
        fsync_dir(final.parent)
        return final

    def abandon(self) -> None:
        """Give up on a broken file; it stays ``.active`` for recovery."""
        try:
            self.fh.close()
        except OSError:
            pass

    def discard(self) -> None:
        """Remove a file whose opening failed: it holds nothing the next file will not repeat."""
        self.abandon()
        try:
            os.unlink(self.path)
        except OSError:
            pass


class Recorder:
    """Writes the RAMS channels into rotating MCAP files under ``cfg.dir``.

    ``header`` returns the messages every file starts with (calibration and
    config), so each file is self-contained. Thread-safe.
    """

    def __init__(
        self,
        cfg: RecordingConfig,
        *,
        host: str | None = None,
        header: Callable[[], dict[str, dict[str, Any]]] = dict,
        clock_ns: Callable[[], int] = time.time_ns,
        on_event: Callable[[str, dict[str, Any]], None] | None = None,
        chunk_size: int = 256 * 1024,
    ):
        self.cfg = cfg
        self.dir = Path(cfg.dir)
        self.host = host or socket.gethostname()
        self.header = header
        self.clock_ns = clock_ns
        self.on_event = on_event
        self.stats = RecorderStats()
        self.degraded: str | None = None
        self._degraded_event: tuple[int, dict[str, Any]] | None = None  # written into the next file that opens
        self._lock = threading.RLock()
        self._file: _OpenFile | None = None
        self._seq = 0
        self._last_flush = time.monotonic()
        self._last_fsync = time.monotonic()
        self._retry_at = 0.0
        self._lock_file = DirectoryLock(self.dir)
        self._limits_unreachable = False
        self._last_image = -1e18
        self._flusher: threading.Thread | None = None
        self._closing = threading.Event()
        # Chunks close at this size or at flush_interval_s, whichever comes first.
        self._chunk_size = chunk_size

    # ------------------------------------------------------------ lifecycle
    def open(self, lock_wait_s: float = 30.0) -> Recorder:
        """Lock the directory (waiting out a recovery in progress) and open the first file."""
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock_file.acquire(wait_s=lock_wait_s)
        with self._lock:
            self._open_next()
        self._flusher = threading.Thread(target=self._flush_loop, name="rams-recorder-flush", daemon=True)
        self._flusher.start()
        return self

    def close(self) -> Path | None:
        """Close the active file cleanly; returns its final path."""
        self._closing.set()
        if self._flusher:
            self._flusher.join(timeout=5)
        with self._lock:
            final = self._close_current()
        self._lock_file.release()
        return final

    def __enter__(self) -> Recorder:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reconfigure(self, cfg: RecordingConfig) -> None:
        """Apply a reloaded ``[recording]`` (rates, limits, compression of the next
        file); the directory stays: a recording never moves while it is written."""
        if cfg.dir != self.cfg.dir:
            raise ValueError(f"recording.dir cannot change while recording ({self.cfg.dir} -> {cfg.dir})")
        with self._lock:
            self.cfg = cfg

    @property
    def active_path(self) -> Path | None:
        return self._file.path if self._file else None

    @property
    def active_bytes(self) -> int:
        f = self._file
        try:
            return f.size if f else 0
        except (ValueError, OSError):
            return 0

    def _open_next(self) -> None:
        self._seq += 1
        name = file_name(self.host, time.time(), self._seq) + ACTIVE_SUFFIX
        opened: _OpenFile | None = None
        try:
            opened = self._file = _OpenFile(self.dir / name, self.cfg.compression, self._chunk_size)
            for topic, payload in self.header().items():
                self._write(topic, payload)
            if self.degraded and self._degraded_event is not None:  # emitted while nothing could be written
                at_ns, event = self._degraded_event
                self._write(messages.EVENTS, dict(event), log_time_ns=at_ns)  # this file carries it, after its header
            self._file.flush()
        except OSError as exc:
            if opened is not None:  # a failed open removes its own file (disk-full retries)
                opened.discard()
                self._file = None
            self._fail(exc)
            return
        if self.degraded:
            log.info("recording resumed", path=str(self._file.path))
            self.degraded = None
            self._degraded_event = None
            self._emit("recording-resumed", {"path": str(self._file.path)})
        self._last_flush = self._last_fsync = time.monotonic()
        log.info("recording file opened", path=str(self._file.path))

    def _close_current(self) -> Path | None:
        f, self._file = self._file, None
        if f is None:
            return None
        try:
            final = f.finish()
        except OSError as exc:
            f.abandon()
            self._fail(exc, reopen=False)
            return None
        self.stats.files_closed += 1
        log.info("recording file closed", path=str(final), bytes=final.stat().st_size)
        self._retention()
        return final

    def rotate(self) -> Path | None:
        with self._lock:
            final = self._close_current()
            self._open_next()
            return final

    # ------------------------------------------------------------ errors
    def _fail(self, exc: OSError, reopen: bool = True) -> None:
        self.stats.write_errors += 1
        if self._file is not None:
            self._file.abandon()
            self._file = None
        reason = f"{type(exc).__name__}: {exc.strerror or exc}"
        if not self.degraded:
            log.error("recording degraded", error=reason, errno=exc.errno)
            detail = {"error": reason, "errno": exc.errno}
            event = {"kind": "recording-degraded", "t": time.monotonic(), "detail": detail}
            self._degraded_event = (self.clock_ns(), event)  # its start time and reason, for the next file
        self.degraded = reason
        self._retry_at = time.monotonic() + self.cfg.retry_s
        self._retention()
        self._emit("recording-degraded", {"error": reason, "errno": exc.errno})

    def _emit(self, kind: str, detail: dict[str, Any]) -> None:
        if self.on_event:
            self.on_event(kind, detail)

    def _retention(self) -> None:
        try:
            result = enforce_retention(
                self.dir,
                self.cfg.budget_bytes,
                self.cfg.min_free_bytes,
                protect_s=self.cfg.protect_s,
                protect=self.active_path,
                **age_limits(self.cfg),
            )
        except OSError as exc:
            log.warning("retention failed", error=str(exc))
            return
        for path, size in result.deleted:
            self.stats.deleted_files += 1
            self.stats.deleted_bytes += size
            log.info("retention deleted recording", path=str(path), bytes=size, total_deleted=self.stats.deleted_files)
        unreachable = result.floor_unreachable or result.budget_unreachable
        if unreachable and not self._limits_unreachable:
            log.warning(
                "retention cannot reach its limits without deleting protected recordings",
                free_bytes=result.free_bytes,
                min_free_bytes=self.cfg.min_free_bytes,
                total_bytes=result.total_bytes,
                budget_bytes=self.cfg.budget_bytes,
                protect_s=self.cfg.protect_s,
            )
        self._limits_unreachable = unreachable

    # ------------------------------------------------------------ writing
    def _write(self, topic: str, payload: Any, log_time_ns: int | None = None) -> None:
        assert self._file is not None
        now = self.clock_ns() if log_time_ns is None else log_time_ns
        if not 0 <= now <= LAST_NS:  # checked before the chunk holds it: its index could not be written
            raise RecordingTimeError(f"{topic}: log time {now} ns is outside what a recording holds (0..{LAST_NS})")
        if topic in _VERSIONED:
            payload.setdefault("schema_version", messages.SCHEMA_VERSION)
        if topic == messages.INFERENCE and payload.get("vru"):
            self._file.vru_frames += 1
        self._file.writer.add_message(self._file.channels[topic], log_time=now, data=encode(payload), publish_time=now)
        self.stats.messages += 1
        self.stats.per_topic[topic] = self.stats.per_topic.get(topic, 0) + 1

    def write(self, topic: str, payload: Any, log_time_ns: int | None = None) -> bool:
        """Record one message; False when it was dropped (degraded)."""
        with self._lock:
            if self._file is None:
                if self._closing.is_set() or time.monotonic() < self._retry_at:
                    self.stats.dropped += 1
                    return False
                self._open_next()
                if self._file is None:
                    self.stats.dropped += 1
                    return False
            try:
                self._write(topic, payload, log_time_ns)
                self._maybe_flush_or_rotate()
            except OSError as exc:
                self._fail(exc)
                self.stats.dropped += 1
                return False
            except RecordingTimeError as exc:
                log.error("message not recorded", error=str(exc))
                self.stats.dropped += 1
                return False
            return True

    def _maybe_flush_or_rotate(self) -> None:
        f = self._file
        if f is None:
            return
        now = time.monotonic()
        if f.size >= self.cfg.max_file_bytes or now - f.opened >= self.cfg.max_file_s:
            self._close_current()
            if not self.degraded:  # a failed close waits retry_s like any write error
                self._open_next()
        elif now - self._last_flush >= self.cfg.flush_interval_s:
            f.flush()
            self._last_flush = now

    def _flush_loop(self) -> None:
        while not self._closing.wait(self.cfg.flush_interval_s / 2):
            with self._lock:
                if self._file is None:
                    continue
                try:
                    self._maybe_flush_or_rotate()
                except OSError as exc:
                    self._fail(exc)
                    continue
                f = self._file
                if (
                    f is None
                    or f.size == f.synced_bytes
                    or time.monotonic() - self._last_fsync < self.cfg.fsync_interval_s
                ):
                    continue
                self._last_fsync = time.monotonic()
                f.synced_bytes = f.size
                fd = os.dup(f.fh.fileno())  # survives a rotation that closes f meanwhile
            self._fsync(f, fd)

    def _fsync(self, f: _OpenFile, fd: int) -> None:
        """fsync outside the lock: on an SD card it can take 100 ms, which write() must not wait for."""
        t0 = time.perf_counter()
        try:
            os.fsync(fd)
            if not f.synced:
                fsync_dir(f.path.parent)  # a new file's name must survive the power cut too
                f.synced = True
        except OSError as exc:
            with self._lock:
                if self._file is f:
                    self._fail(exc)
            return
        finally:
            os.close(fd)
        self.stats.fsyncs += 1
        self.stats.fsync_seconds += time.perf_counter() - t0

    # ------------------------------------------------------------ channels
    def event(self, kind: str, t: float | None = None, **detail: Any) -> bool:
        return self.write(messages.EVENTS, {"kind": kind, "t": time.monotonic() if t is None else t, "detail": detail})

    def pressure(self, sample: Any) -> bool:
        return self.write(messages.PRESSURE, sample.to_dict())

    def tier_switch(self, switch: Any) -> bool:
        return self.write(messages.TIER_SWITCH, messages.tier_switch(switch))

    def inference(self, step: Any, *, source: str, capture_ns: int) -> bool:
        """One ``/rams/inference`` message for a controller StepResult."""
        return self.write(
            messages.INFERENCE,
            messages.inference(step, source=source, capture_ns=capture_ns, inference_ns=self.clock_ns()),
            log_time_ns=capture_ns,
        )

    def ground_truth(self, seq: int, objects: Any, *, source: str, name: str, capture_ns: int) -> bool:
        """The labels of one replayed frame (``objects``: GTObjects), under its inference's ``seq``."""
        return self.write(
            messages.GROUND_TRUTH,
            {"seq": seq, "source": source, "name": name, "objects": [o.to_dict() for o in objects]},
            log_time_ns=capture_ns,
        )

    def image(
        self, frame: np.ndarray, *, capture_ns: int, t: float, frame_id: str = "camera", detections: Any = ()
    ) -> bool:
        """JPEG frame (and optional box annotations), rate-limited by ``images.rate_hz``."""
        icfg = self.cfg.images
        if not icfg.enabled or t - self._last_image < 1.0 / icfg.rate_hz:
            return False
        import cv2  # here, not at import: the readers of recordings import this package without OpenCV's start-up

        ok, jpg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, icfg.quality])
        if not ok:
            return False
        self._last_image = t
        stamp = messages.time_of(capture_ns)
        image: messages.CompressedImage = {
            "timestamp": stamp,
            "frame_id": frame_id,
            "data": jpg.tobytes(),
            "format": "jpeg",
        }
        written = self.write(messages.IMAGE, image, log_time_ns=capture_ns)
        if written and icfg.annotations:
            self.write(messages.ANNOTATIONS, messages.image_annotations(detections, stamp), log_time_ns=capture_ns)
        return written
