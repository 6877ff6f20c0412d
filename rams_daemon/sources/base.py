"""The frame-source interface and the capture thread (newest frame, reconnect with backoff)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import structlog

from ..errors import SourceError
from ..logsetup import LogThrottle

log = structlog.get_logger(__name__)


@dataclass(frozen=True, slots=True)
class Frame:
    image: np.ndarray  # BGR, HxWx3 uint8
    t: float  # monotonic seconds at capture
    capture_ns: int  # wall clock ns at capture
    seq: int  # capture sequence number (counts frames the source produced)


class FrameSource(Protocol):
    """A camera, pipeline, file or folder. ``read()`` returns None at a normal end.

    A source may also have ``frame_interval_s``: the seconds it expects between
    frames (its pacing), None when it does not know; Capture's stall watchdog
    reads it with getattr, so a source without it gets the watchdog's floor.
    """

    @property
    def uri(self) -> str: ...  # read-only here: a plain attribute or a property both satisfy it

    def open(self) -> None: ...

    def read(self) -> np.ndarray | None: ...

    def close(self) -> None: ...

    @property
    def finite(self) -> bool: ...

    @property
    def lossless(self) -> bool:
        """Whether each frame must be taken before the next is read (an unpaced file), not dropped."""
        ...


class Capture:
    """Reads a source on its own thread and hands over the newest frame.

    ``lossless`` (default: the source's own) waits for each frame to be taken
    (offline files without real-time pacing); otherwise an untaken frame is overwritten and counted
    in ``dropped``. Any exception a source raises is a source error, never the
    end of capture: a read that raises something other than SourceError (a
    decoder bug, cv2.error) skips that frame; a SourceError, an end of stream
    of a live source, a failed open or ``SKIPS_BEFORE_RECONNECT`` skipped reads
    in a row move the state to ``reconnecting`` and retry after an exponential
    backoff (``initial_backoff_s`` doubling up to ``max_backoff_s``). The
    backoff and the attempt count reset only once frames have flowed for
    ``healthy_after_s``, so a pipeline that opens and dies at once cannot spin.
    ``max_attempts`` 0 = retry forever (a camera may come late), else ``failed``
    after that many failed attempts in a row; a finite source (a file, a folder
    without loop) gets ``FINITE_ATTEMPTS`` when it is 0: a file that failed that
    often will not heal. Only a finite source that ends cleanly is ``ended``.

    A read that neither returns nor raises (a driver or a network mount that
    hangs, a pacing sleep gone wrong) cannot be interrupted from here, so
    :meth:`check_stall`, called by the consumer while it waits, watches it:
    once a read of a connected source has delivered nothing for
    :meth:`stall_after_s` the state is ``stalled`` (one source error, one
    ``stalled`` state change for the sinks) until a frame arrives, which makes
    it ``connected`` again. The bound is ``STALL_INTERVALS`` expected frame
    intervals (a few slow reads are ordinary, ten missed frames are not), at
    least ``stall_floor_s``: a camera's start-up, a keyframe on a slow card and
    the 2 s GStreamer pull timeout stay below it, and systemd's 30 s watchdog
    well above it, so the status says why before the watchdog acts.
    """

    SKIPS_BEFORE_RECONNECT = 10
    FINITE_ATTEMPTS = 3
    STALL_INTERVALS = 10

    def __init__(
        self,
        source: FrameSource,
        *,
        lossless: bool | None = None,
        initial_backoff_s: float = 0.5,
        max_backoff_s: float = 30.0,
        max_attempts: int = 0,
        healthy_after_s: float = 10.0,
        on_state: Callable[[str, dict], None] | None = None,
        stall_floor_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.source = source
        self.lossless = source.lossless if lossless is None else lossless
        self.initial_backoff_s, self.max_backoff_s = initial_backoff_s, max_backoff_s
        self.max_attempts = max_attempts
        self.healthy_after_s = healthy_after_s
        self.on_state = on_state
        self.stall_floor_s = stall_floor_s
        self.clock = clock  # the stall watchdog's time (injected by tests)
        self.state = "connecting"
        self.produced = 0
        self.dropped = 0
        self.read_errors = 0
        self.reconnects = 0
        self.stalls = 0
        self._reading_since: float | None = None  # clock() when the read in progress began
        self._state_lock = threading.Lock()
        self.ended = threading.Event()
        self._cond = threading.Condition()
        self._slot: Frame | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._delay = initial_backoff_s
        self._failures = 0
        self._skip_log = LogThrottle()
        self.last_error: str | None = None
        self._retry_at: float | None = None  # monotonic time of the next attempt while backing off

    def start(self) -> Capture:
        self._thread = threading.Thread(target=self._run, name="rams-capture", daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> Capture:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread:
            self._thread.join(timeout)

    def get(self, timeout: float) -> Frame | None:
        """The newest frame not yet taken, or None after ``timeout`` seconds / at the end."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._slot is None:
                if self.ended.is_set() or self._stop.is_set():
                    return None
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            frame, self._slot = self._slot, None
            self._cond.notify_all()
            return frame

    def _set_state(self, state: str, *, only_from: str | None = None, **detail: object) -> bool:
        """Change to ``state`` (only from ``only_from`` when given; the capture thread and
        the stall watchdog both change it) and tell the log and ``on_state``."""
        with self._state_lock:
            if state == self.state or (only_from is not None and self.state != only_from):
                return False
            self.state = state
        log.info("source state", state=state, uri=self.source.uri, **detail)
        if self.on_state:
            self.on_state(state, dict(detail, uri=self.source.uri))
        return True

    @property
    def errors(self) -> int:
        """Source errors: reads that failed or raised, and stalls (each thread counts its own)."""
        return self.read_errors + self.stalls

    def stall_after_s(self) -> float:
        """How long one read may deliver nothing before the source counts as stalled."""
        interval = getattr(self.source, "frame_interval_s", None) or 0.0
        return max(self.stall_floor_s, self.STALL_INTERVALS * interval)

    def check_stall(self) -> bool:
        """The stall watchdog, for the consumer to call while it waits; True while stalled."""
        since = self._reading_since
        if since is not None and self.state == "connected":
            waited, limit = self.clock() - since, self.stall_after_s()
            if waited >= limit and self._set_state(
                "stalled", only_from="connected", no_frame_s=round(waited, 1), stall_after_s=limit
            ):
                self.stalls += 1
                log.warning(
                    "source stalled: no frame", uri=self.source.uri, no_frame_s=round(waited, 1), stall_after_s=limit
                )
        return self.state == "stalled"

    def _put(self, image: np.ndarray) -> None:
        self.produced += 1
        frame = Frame(image, time.monotonic(), time.time_ns(), self.produced)
        with self._cond:
            if self.lossless:
                while self._slot is not None and not self._stop.is_set():
                    self._cond.wait(0.1)
            elif self._slot is not None:
                self.dropped += 1
            self._slot = frame
            self._cond.notify_all()

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # a fault in this class itself: say so, never "ended"
            log.exception("capture thread failed", uri=self.source.uri)
            self._set_state("failed", error=describe(exc))
        finally:
            self._close()
            self.ended.set()
            with self._cond:
                self._cond.notify_all()

    def _loop(self) -> None:
        while not self._stop.is_set():
            error = self._open()
            if error is None:
                error = self._pump()
                self._close()
                if error is None:
                    self._set_state("ended")
                    return
            if self._stop.is_set():
                return
            self._failures += 1
            self.reconnects += 1
            self.last_error = error
            limit = self.max_attempts or (self.FINITE_ATTEMPTS if self.source.finite else 0)
            if limit and self._failures >= limit:
                log.error("source failed for good", uri=self.source.uri, error=error, attempts=self._failures)
                self._set_state("failed", error=error, attempts=self._failures)
                return
            self._set_state("reconnecting", error=error)
            log.warning(
                "source failed, retrying",
                uri=self.source.uri,
                error=error,
                attempt=self._failures,
                retry_in_s=round(self._delay, 3),
            )
            self._retry_at = time.monotonic() + self._delay
            self._stop.wait(self._delay)
            self._retry_at = None
            self._delay = min(self._delay * 2, self.max_backoff_s)

    def waiting(self) -> str | None:
        """``waiting for source ...`` (for STATUS= and ``rams status``) while none is delivering, else None."""
        since = self._reading_since
        if self.state == "stalled" and since is not None:
            return f"waiting for source {self.source.uri} (stalled: no frame for {self.clock() - since:.0f} s)"
        if self.state not in ("connecting", "reconnecting"):
            return None
        text = f"waiting for source {self.source.uri}"
        if self.last_error is not None:
            retry_at = self._retry_at
            retry = "" if retry_at is None else f", next try in {max(0.0, retry_at - time.monotonic()):.0f} s"
            text += f" ({self.last_error}; attempt {self._failures}{retry})"
        return text

    def _open(self) -> str | None:
        """Open the source; the error text when it cannot be opened."""
        try:
            self.source.open()
        except Exception as exc:  # any exception while opening is a failed attempt
            return describe(exc)
        self._set_state("connected")
        return None

    def _pump(self) -> str | None:
        """Read frames until the source fails (the reason) or a finite one ends (None)."""
        flowing_since: float | None = None
        skips = 0
        while not self._stop.is_set():
            started = self._reading_since = self.clock()
            try:
                image = self.source.read()
            except SourceError as exc:
                self.read_errors += 1
                return str(exc)
            except Exception as exc:  # one bad frame (decoder, bindings): skip it
                self.read_errors += 1
                skips += 1
                held = self._skip_log.allow()
                if held is not None:
                    log.warning(
                        "source read raised, frame skipped",
                        uri=self.source.uri,
                        error=describe(exc),
                        read_errors=self.read_errors,
                        not_logged=held,
                    )
                if skips >= self.SKIPS_BEFORE_RECONNECT:
                    return f"{skips} reads in a row raised, last: {describe(exc)}"
                continue
            finally:
                self._reading_since = None
            if self.state == "stalled":  # the read came back after all
                self._set_state("connected", only_from="stalled", after_s=round(self.clock() - started, 1))
            if image is None:
                return None if self.source.finite else "end of stream"
            skips = 0
            now = time.monotonic()
            if flowing_since is None:
                flowing_since = now
            if now - flowing_since >= self.healthy_after_s:
                self._delay, self._failures = self.initial_backoff_s, 0
            self._put(image)
        return "stopped"

    def _close(self) -> None:
        try:
            self.source.close()
        except Exception as exc:  # a failing close must not hide the real state
            log.warning("source close failed", uri=self.source.uri, error=describe(exc))


def describe(exc: BaseException) -> str:
    """The message of a SourceError, else ``Type: message`` (cv2.error, RuntimeError...)."""
    return str(exc) if isinstance(exc, SourceError) else f"{type(exc).__name__}: {exc}"
