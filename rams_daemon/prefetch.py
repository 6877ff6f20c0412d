"""Overlap: preprocess the next frame, and run slow sinks, off the inference thread.

The frame loop is sequential (hand-off, preprocess, run, postprocess, record),
so every millisecond of letterboxing and JPEG encoding is a millisecond the
cores are not running ``session.run``. Two building blocks take that work
off the loop thread without changing the loop:

- ``Prefetcher`` wraps the frame iterator: a worker thread pulls frame n+1
  and letterboxes it for the *predicted* tier (the one the controller picked
  last; tiers switch rarely) while frame n runs. Its ``infer`` is the
  controller's InferFn: on a hit it runs the prepared blob, on a miss (the
  controller switched tier) it preprocesses on the spot, as before.
- ``BackgroundSink`` runs a sink (the recorder) on its own thread, in order,
  with a bounded queue that blocks when full: a slow disk slows the loop
  down, it never drops a record.

Newest-frame semantics: with ``newest=True`` (live sources) an untaken
prepared frame is replaced by a newer one (counted in ``superseded``), so a
frame waits at most one source period plus its preprocessing; with
``newest=False`` (files, lossless) every frame is handed on in order.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from .models import InferenceResult, InputBuffer, ModelLibrary
from .status import Status
from .tiers import Tier
from .yolo import Letterbox

log = structlog.get_logger(__name__)

BUFFERS_PER_TIER = 3  # one being run, one waiting in the slot, one being filled


@dataclass
class _Prepared:
    frame: Any  # what the source yielded (a PipelineFrame: ``.image`` is the BGR array)
    tier: Tier
    buffer: InputBuffer | None  # None: preprocessing failed, infer() redoes it (and raises there)
    lb: Letterbox | None
    pre_ms: float


class Prefetcher:
    """Preprocesses frame n+1 for the predicted tier while frame n runs.

    Plug-in (``inference.overlap``: the daemon, replay):
    ``controller = build_controller(..., infer=pf.infer, ...)`` and
    ``run_frames(pf.ready_frames(source_frames), controller, sinks)``; ``close()``
    (or ``with``) at the end. The iterator and ``infer`` must be used from one thread (the
    loop's).
    """

    def __init__(self, library: ModelLibrary, *, newest: bool, first_tier: Tier | None = None, idle_s: float = 0.1):
        self.library = library
        self.newest = newest
        self.idle_s = idle_s
        self.predicted = first_tier if first_tier is not None else max(library.tiers)
        self.hits = self.misses = self.superseded = 0
        self._free = {t: [m.new_buffer() for _ in range(BUFFERS_PER_TIER)] for t, m in library.models.items()}
        self._cond = threading.Condition()
        self._slot: _Prepared | None = None
        self._current: _Prepared | None = None  # handed to the loop, not yet run
        self._done = False
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------ worker
    def _take_buffer(self, tier: Tier) -> InputBuffer:
        with self._cond:
            free = self._free[tier]
            # three per tier cover the slot, the loop's frame and the one being filled
            return free.pop() if free else self.library.models[tier].new_buffer()

    def _release(self, item: _Prepared | None) -> None:
        if item is not None and item.buffer is not None:
            with self._cond:
                self._free[item.tier].append(item.buffer)

    def _prepare(self, frame: Any) -> _Prepared:
        tier = self.predicted
        buffer = self._take_buffer(tier)
        t0 = time.perf_counter()
        try:
            lb = buffer.fill(frame.image)
        except Exception:  # a bad frame: the loop thread meets the error in infer()
            self._release(_Prepared(frame, tier, buffer, None, 0.0))
            return _Prepared(frame, tier, None, None, 0.0)
        return _Prepared(frame, tier, buffer, lb, (time.perf_counter() - t0) * 1e3)

    def _work(self, frames: Iterable[Any | None]) -> None:
        try:
            for frame in frames:
                if self._stop.is_set():
                    break
                if frame is None:
                    continue
                if not self.newest:  # prepare once the loop has chosen the previous frame's tier
                    with self._cond:
                        self._cond.wait_for(
                            lambda: (self._slot is None and self._current is None) or self._stop.is_set()
                        )
                if self._stop.is_set():
                    break
                item = self._prepare(frame)
                with self._cond:
                    old, self._slot = self._slot, item
                    if old is not None:
                        self.superseded += 1
                    self._cond.notify_all()
                self._release(old)
        except BaseException as exc:  # handed to the loop thread, raised there
            self._error = exc
        finally:
            with self._cond:
                self._done = True
                self._cond.notify_all()

    # ------------------------------------------------------------ loop side
    def frames(self, frames: Iterable[Any | None]) -> Iterator[Any | None]:
        """The frames of ``frames``, prepared ahead; None while none is ready."""
        self._thread = threading.Thread(target=self._work, args=(frames,), name="rams-prefetch", daemon=True)
        self._thread.start()
        while True:
            self._release(self._take_current())  # the loop skipped it (max_frames, stop) or it failed
            with self._cond:
                self._cond.wait_for(lambda: self._slot is not None or self._done, timeout=self.idle_s)
                item, self._slot = self._slot, None
                self._current = item
                done = self._done
                self._cond.notify_all()
            if item is not None:
                yield item.frame
            elif not done:
                yield None
            elif self._error is not None:
                raise self._error
            else:
                return

    def ready_frames(self, frames: Iterable[Any]) -> Iterator[Any]:
        """:meth:`frames` without the Nones, for a loop with nothing to do
        between frames (replay: lossless, so it waits for each one)."""
        return (frame for frame in self.frames(frames) if frame is not None)

    def _take_current(self) -> _Prepared | None:
        with self._cond:
            item, self._current = self._current, None
            self._cond.notify_all()
        return item

    def infer(self, tier: Tier, image: np.ndarray) -> InferenceResult:
        """The controller's InferFn: the prepared blob on a hit, else the plain path."""
        self.predicted = tier  # before the worker may start on the next frame
        item = self._take_current()
        try:
            if (
                item is not None
                and item.buffer is not None
                and item.lb is not None
                and item.tier == tier
                and item.frame.image is image
            ):
                self.hits += 1
                return self.library.run_prepared(tier, item.buffer.blob, item.lb, item.pre_ms)
            self.misses += 1
            return self.library.infer(tier, image)
        finally:
            self._release(item)

    def __enter__(self) -> Prefetcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


class BackgroundSink:
    """Runs a sink's calls on its own thread, in order; ``close()`` drains it.

    The queue is bounded and ``put`` blocks when it is full, so a recorder
    that falls behind slows the loop rather than losing records. A call that
    raises is logged and counted in ``errors``; the worker carries on.
    ``flush()`` waits until every call so far has run (the daemon flushes
    before it closes the recording the sink writes to).
    """

    def __init__(self, sink: Any, maxsize: int = 8):
        self.sink = sink
        self.errors = 0
        self._closed = False
        self._queue: queue.Queue = queue.Queue(maxsize)
        self._thread = threading.Thread(target=self._work, name=f"rams-sink-{type(sink).__name__}", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            call = self._queue.get()
            try:
                if call is None:
                    return
                name, args = call
                getattr(self.sink, name)(*args)
            except Exception:
                self.errors += 1
                log.exception("background sink failed", sink=type(self.sink).__name__, call=call[0] if call else None)
            finally:
                self._queue.task_done()

    def on_step(self, step: Any, frame: Any) -> None:
        self._queue.put(("on_step", (step, frame)))

    def on_switch(self, switch: Any) -> None:
        self._queue.put(("on_switch", (switch,)))

    def on_event(self, kind: str, detail: dict) -> None:
        self._queue.put(("on_event", (kind, detail)))

    def on_pressure(self, sample: Any) -> None:
        self._queue.put(("on_pressure", (sample,)))

    def on_status(self, status: Status) -> None:
        self._queue.put(("on_status", (status,)))

    def on_header(self, header: dict) -> None:
        self._queue.put(("on_header", (header,)))

    def flush(self) -> None:
        if not self._closed:
            self._queue.join()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join()
        self.sink.close()
