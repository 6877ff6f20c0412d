"""``gst:`` sources: a GStreamer pipeline ending in an appsink (PyGObject from python3-gi).

The pipeline may end in its own ``appsink`` (the first appsink found is used)
or in nothing, in which case ``! videoconvert ! appsink`` is appended. The
appsink is forced to BGR, ``max-buffers=1 drop=true``: the newest frame wins.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import structlog

from ..errors import SourceError

log = structlog.get_logger(__name__)

_SINK_CAPS = "video/x-raw,format=BGR"
_PULL_SLICE_NS = 100_000_000


def load_gst() -> Any:
    """Import and initialise Gst, or raise SourceError saying what to install."""
    try:
        import gi

        gi.require_version("Gst", "1.0")
        gi.require_version("GstApp", "1.0")
        from gi.repository import Gst, GstApp  # noqa: F401
    except (ImportError, ValueError) as exc:
        raise SourceError(
            f"GStreamer Python bindings unavailable ({exc}); install python3-gi, "
            "gir1.2-gstreamer-1.0 and gir1.2-gst-plugins-base-1.0 and create the venv with "
            "--system-site-packages"
        ) from None
    if not Gst.is_initialized():
        Gst.init(None)
    return Gst


def pipeline_description(pipeline: str) -> str:
    """The pipeline with an appsink at its end (appended when it has none)."""
    text = pipeline.strip()
    if "appsink" in text:
        return text
    return f"{text} ! videoconvert ! appsink"


def parse_pipeline(pipeline: str) -> Any:
    """``Gst.parse_launch`` of the completed description; SourceError when it does not parse."""
    Gst = load_gst()
    desc = pipeline_description(pipeline)
    try:
        return Gst.parse_launch(desc)
    except Exception as exc:  # GLib.Error
        raise SourceError(f"gst pipeline does not parse: {desc!r}: {exc}") from None


class GstSource:
    finite = False
    lossless = False

    def __init__(self, pipeline: str, *, pull_timeout_s: float = 2.0):
        self.uri = f"gst:{pipeline}"
        self.pipeline_text = pipeline
        self.pull_timeout_ns = int(pull_timeout_s * 1e9)
        self._pipeline: Any = None
        self._sink: Any = None
        self._gst: Any = None

    def open(self) -> None:
        Gst = self._gst = load_gst()
        pipeline = parse_pipeline(self.pipeline_text)
        sink = None
        it = pipeline.iterate_sinks() if hasattr(pipeline, "iterate_sinks") else None
        if it is not None:
            while True:
                ok, elem = it.next()
                if ok != Gst.IteratorResult.OK:
                    break
                if elem.get_factory().get_name() == "appsink":
                    sink = elem
        if sink is None:
            raise SourceError(f"gst pipeline has no appsink: {self.pipeline_text!r}")
        sink.set_property("caps", Gst.Caps.from_string(_SINK_CAPS))
        sink.set_property("max-buffers", 1)
        sink.set_property("drop", True)
        sink.set_property("sync", False)
        sink.set_property("emit-signals", False)
        if pipeline.set_state(Gst.State.PLAYING) == Gst.StateChangeReturn.FAILURE:
            err = self._bus_error(pipeline)
            pipeline.set_state(Gst.State.NULL)
            raise SourceError(f"gst pipeline failed to start: {err or self.pipeline_text}")
        self._pipeline, self._sink = pipeline, sink

    def _bus_error(self, pipeline: Any) -> str | None:
        Gst = self._gst
        bus = pipeline.get_bus()
        msg = bus.pop_filtered(Gst.MessageType.ERROR)
        if msg is None:
            return None
        err, debug = msg.parse_error()
        return f"{err.message} ({debug})" if debug else err.message

    def read(self) -> np.ndarray | None:
        if self._sink is None:
            raise SourceError("gst source is not open")
        sample = self._pull()
        if sample is None:
            return None
        caps = sample.get_caps().get_structure(0)
        w, h = caps.get_value("width"), caps.get_value("height")
        buf = sample.get_buffer()
        ok, info = buf.map(self._gst.MapFlags.READ)
        if not ok:
            raise SourceError("gst: cannot map buffer")
        try:
            stride = len(info.data) // h
            arr = np.frombuffer(info.data, np.uint8).reshape(h, stride)[:, : w * 3]
            return arr.reshape(h, w, 3).copy()
        finally:
            buf.unmap(info)

    def _pull(self) -> Any:
        """The next sample, None at EOS; waits in slices so a bus error (refused RTSP
        connection) is raised at once instead of after the whole pull timeout."""
        waited = 0
        while True:
            step = min(_PULL_SLICE_NS, self.pull_timeout_ns - waited)
            sample = self._sink.try_pull_sample(step)
            if sample is not None:
                return sample
            waited += step
            err = self._bus_error(self._pipeline)
            if err:
                raise SourceError(f"gst pipeline error: {err}")
            if self._sink.is_eos():
                return None
            if waited >= self.pull_timeout_ns:
                raise SourceError(f"gst: no frame within {self.pull_timeout_ns / 1e9:g} s")

    def close(self) -> None:
        if self._pipeline is not None:
            self._pipeline.set_state(self._gst.State.NULL)
            self._pipeline = self._sink = None
