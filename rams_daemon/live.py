"""Live view: the recording's channels on a Foxglove WebSocket server.

Same topics, schemas and JSON payloads as the MCAP recording, so a Foxglove
layout made for a recording works live. A message is built only while a
client subscribes to its channel (``has_sinks``): a server nobody watches
costs the frame loop one check per channel. JPEG frames are encoded on a
worker thread at ``live.image_rate_hz``, the newest frame winning, so a
subscriber never slows inference by the encoder's time.
"""

from __future__ import annotations

import ipaddress
import threading
import time
from typing import Any

import cv2
import structlog

from .config import LiveConfig
from .controller import StepResult, TierSwitch
from .errors import UnavailableError
from .pipeline import BaseSink, PipelineFrame
from .pressure import PressureSample
from .recording import messages, schemas
from .recording.messages import encode

log = structlog.get_logger(__name__)

TOPICS = (schemas.IMAGE, schemas.ANNOTATIONS, schemas.INFERENCE, schemas.PRESSURE, schemas.TIER_SWITCH, schemas.EVENTS)


def is_loopback(host: str) -> bool:
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def _sdk() -> Any:
    try:
        import foxglove
    except ImportError:
        raise UnavailableError("live.enabled needs the foxglove-sdk package: pip install 'rams-daemon[live]'") from None
    return foxglove


class LiveSink(BaseSink):
    """Publishes every step, switch, pressure sample and event to the WebSocket clients."""

    def __init__(self, cfg: LiveConfig, *, source: str):
        foxglove = _sdk()
        self.cfg, self.source = cfg, source
        self.context = foxglove.Context()  # its own: nothing else logged in-process reaches the clients
        self.channels: dict[str, Any] = {}
        for topic in TOPICS:
            name, data = schemas.schema_data(topic)
            self.channels[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding="jsonschema", data=data),
                message_encoding="json",
                context=self.context,
            )
        self.server = foxglove.start_server(name="rams", host=cfg.bind, port=cfg.port, context=self.context)
        self.port = self.server.port
        if is_loopback(cfg.bind):
            log.info(
                "live view listening",
                bind=cfg.bind,
                port=self.port,
                hint=f"ssh -L {self.port}:localhost:{self.port} DEVICE, then ws://localhost:{self.port}",
            )
        else:
            log.warning(
                "live view listening on a non-loopback address: anyone who can reach it sees the camera",
                bind=cfg.bind,
                port=self.port,
            )
        self._last_image = -1e18
        self._slot: tuple[Any, int, Any] | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closing = False
        self._worker = threading.Thread(target=self._image_loop, name="rams-live-images", daemon=True)
        self._worker.start()

    def _publish(self, topic: str, payload: dict, log_time_ns: int | None = None) -> None:
        channel = self.channels[topic]
        if channel.has_sinks():
            if not schemas.TOPICS[topic].foxglove:  # as the recorder writes it
                payload.setdefault("schema_version", schemas.SCHEMA_VERSION)
            channel.log(encode(payload), log_time=log_time_ns if log_time_ns is not None else time.time_ns())

    # ------------------------------------------------------------ sink
    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        if self.channels[schemas.INFERENCE].has_sinks():
            self._publish(
                schemas.INFERENCE,
                dict(
                    messages.inference(
                        step, source=self.source, capture_ns=frame.capture_ns, inference_ns=time.time_ns()
                    )
                ),
                frame.capture_ns,
            )
        rate = self.cfg.image_rate_hz
        if rate <= 0 or frame.t - self._last_image < 1.0 / rate:
            return
        if not (self.channels[schemas.IMAGE].has_sinks() or self.channels[schemas.ANNOTATIONS].has_sinks()):
            return
        self._last_image = frame.t
        with self._lock:
            self._slot = (frame.image, frame.capture_ns, step.result.detections)
        self._wake.set()

    def on_switch(self, switch: TierSwitch) -> None:
        self._publish(
            schemas.TIER_SWITCH,
            {
                "t": switch.t,
                "from": switch.from_tier.name if switch.from_tier is not None else None,
                "to": switch.to_tier.name,
                "R": switch.r,
                "reason": switch.reason,
            },
        )

    def on_pressure(self, sample: PressureSample) -> None:
        if self.channels[schemas.PRESSURE].has_sinks():
            self._publish(schemas.PRESSURE, sample.to_dict())

    def on_event(self, kind: str, detail: dict[str, Any]) -> None:
        self._publish(schemas.EVENTS, {"kind": kind, "t": time.monotonic(), "detail": detail})

    def close(self) -> None:
        self._closing = True
        self._wake.set()
        self._worker.join(timeout=5)
        self.server.stop()

    # ------------------------------------------------------------ images
    def _image_loop(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._closing:
                return
            with self._lock:
                item, self._slot = self._slot, None
            if item is None:
                continue
            try:
                self._send_image(*item)
            except Exception:  # one frame that will not encode never ends the live view
                log.exception("live image failed")

    def _send_image(self, image: Any, capture_ns: int, detections: Any) -> None:
        stamp = messages.time_of(capture_ns)
        if self.channels[schemas.IMAGE].has_sinks():
            ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.cfg.image_quality])
            if ok:
                compressed: messages.CompressedImage = {
                    "timestamp": stamp,
                    "frame_id": "camera",
                    "data": jpg.tobytes(),
                    "format": "jpeg",
                }
                self._publish(schemas.IMAGE, dict(compressed), capture_ns)
        self._publish(schemas.ANNOTATIONS, dict(messages.image_annotations(detections, stamp)), capture_ns)


def from_config(cfg: LiveConfig, *, source: str) -> LiveSink | None:
    """The live sink, or None when it is off or its address cannot be bound (recording goes on)."""
    if not cfg.enabled:
        return None
    try:
        return LiveSink(cfg, source=source)
    except RuntimeError as exc:  # the SDK's FoxgloveError: address in use, not an address of this host
        log.error("live view not started, recording goes on without it", bind=cfg.bind, port=cfg.port, error=str(exc))
        return None
