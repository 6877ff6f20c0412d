"""The frame-source interface and the capture thread (newest frame, reconnect with backoff)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional, Protocol

import numpy as np
import structlog

from ..errors import SourceError

log = structlog.get_logger(__name__)


@dataclass(frozen=True, slots=True)
class Frame:
    image: np.ndarray  # BGR, HxWx3 uint8
    t: float  # monotonic seconds at capture
    capture_ns: int  # wall clock ns at capture
    seq: int  # capture sequence number (counts frames the source produced)


class FrameSource(Protocol):
    """A camera, pipeline, file or folder. ``read()`` returns None at a normal end."""

    uri: str

    def open(self) -> None: ...

    def read(self) -> Optional[np.ndarray]: ...

    def close(self) -> None: ...

    @property
    def finite(self) -> bool: ...


class Capture:
    """Reads a source on its own thread and hands over the newest frame.

    ``lossless`` waits for each frame to be taken (offline files without
    real-time pacing); otherwise an untaken frame is overwritten and counted
    in ``dropped``. Read errors and failed opens move the state to
    ``reconnecting`` and retry with exponential backoff (bounded by
    ``max_backoff_s``; ``max_attempts`` 0 = forever, else ``failed``).
    """

    def __init__(self, source: FrameSource, *, lossless: bool = False,
                 initial_backoff_s: float = 0.5, max_backoff_s: float = 30.0,
                 max_attempts: int = 0,
                 on_state: Optional[Callable[[str, dict], None]] = None):
        self.source = source
        self.lossless = lossless
        self.initial_backoff_s, self.max_backoff_s = initial_backoff_s, max_backoff_s
        self.max_attempts = max_attempts
        self.on_state = on_state
        self.state = "connecting"
        self.produced = 0
        self.dropped = 0
        self.read_errors = 0
        self.reconnects = 0
        self.ended = threading.Event()
        self._cond = threading.Condition()
        self._slot: Optional[Frame] = None
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None

    def start(self) -> "Capture":
        self._thread = threading.Thread(target=self._run, name="rams-capture", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread:
            self._thread.join(timeout)

    def get(self, timeout: float) -> Optional[Frame]:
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

    def _set_state(self, state: str, **detail: object) -> None:
        if state != self.state:
            self.state = state
            log.info("source state", state=state, uri=self.source.uri, **detail)
            if self.on_state:
                self.on_state(state, dict(detail, uri=self.source.uri))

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

    def _connect(self) -> bool:
        """Open the source, retrying with backoff; False when stopped or failed for good."""
        attempt = 0
        delay = self.initial_backoff_s
        while not self._stop.is_set():
            try:
                self.source.open()
                self._set_state("connected")
                return True
            except SourceError as exc:
                attempt += 1
                self.reconnects += 1
                if self.max_attempts and attempt >= self.max_attempts:
                    self._set_state("failed", error=str(exc), attempts=attempt)
                    return False
                self._set_state("reconnecting", error=str(exc))
                log.warning("source open failed, retrying", uri=self.source.uri, error=str(exc),
                            attempt=attempt, retry_in_s=round(delay, 2))
                self._stop.wait(delay)
                delay = min(delay * 2, self.max_backoff_s)
        return False

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if not self._connect():
                    break
                while not self._stop.is_set():
                    try:
                        image = self.source.read()
                    except SourceError as exc:
                        self.read_errors += 1
                        log.warning("source read failed", uri=self.source.uri, error=str(exc))
                        self._set_state("reconnecting", error=str(exc))
                        break
                    if image is None:
                        if self.source.finite:
                            self._set_state("ended")
                            return
                        self._set_state("reconnecting", error="end of stream")
                        break
                    self._put(image)
                self.source.close()
        finally:
            self.source.close()
            self.ended.set()
            with self._cond:
                self._cond.notify_all()
