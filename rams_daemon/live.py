"""Live view: the recording's channels on a Foxglove WebSocket server.

Same topics, schemas and JSON payloads as the MCAP recording, so a Foxglove
layout made for a recording works live. A message is built only while a
client subscribes to its channel (``has_sinks``): a server nobody watches
costs the frame loop one check per channel. JPEG frames are encoded on a
worker thread at ``live.image_rate_hz``, the newest frame winning, so a
subscriber never slows inference by the encoder's time.

foxglove-sdk's server listens on a loopback port only; the viewers connect to
the relay (live_relay.py) on ``live.bind:live.port``, which takes either name
of the protocol, limits and queues each viewer, and never lets one hold a stop.
"""

from __future__ import annotations

import ipaddress
import logging
import re
import threading
import time
from typing import Any

import cv2
import structlog

from .config import LiveConfig
from .controller import StepResult, TierSwitch
from .errors import UnavailableError
from .logsetup import LogThrottle
from .pipeline import BaseSink, PipelineFrame
from .pressure import PressureSample
from .recording import messages, schemas
from .recording.messages import encode

log = structlog.get_logger(__name__)

TOPICS = (
    messages.IMAGE,
    messages.ANNOTATIONS,
    messages.INFERENCE,
    messages.PRESSURE,
    messages.TIER_SWITCH,
    messages.EVENTS,
    messages.CALIBRATION,
    messages.CONFIG,
)
NEWEST_ONLY = (messages.IMAGE, messages.ANNOTATIONS)  # a viewer behind gets the newest frame, not a backlog
LATCHED = (messages.CALIBRATION, messages.CONFIG)  # a viewer that subscribes gets the last one at once
# The SDK's own per-client queue (messages; it drops the oldest when full). The relay reads it
# as fast as it comes, so it stays near empty: this bounds only a relay starved of CPU.
SDK_BACKLOG = 64
# close(): the relay's sockets, then the SDK's server, each given this long (whatever the viewers do).
STOP_STEP_S = 0.6
# The SDK's Rust loggers (forwarded to Python's logging by pyo3-log) and the relay's library's,
# routed through structlog: nothing else in the daemon configures Python's logging.
SDK_LOGGERS = ("foxglove", "tungstenite", "tokio_tungstenite", "websockets")


def is_loopback(host: str) -> bool:
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def _sdk() -> Any:
    try:
        import foxglove
        import websockets  # noqa: F401  (live_relay.py)
    except ImportError:
        raise UnavailableError(
            "live.enabled needs the foxglove-sdk and websockets packages: pip install 'rams-daemon[live]'"
        ) from None
    return foxglove


class SdkLog(logging.Handler):
    """The SDK's log records as structlog lines (JSON in the journal), each message pattern
    (digits masked: one line per client address would be a flood) once per 10 s, with the
    number held back."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self._throttles: dict[tuple[str, str], LogThrottle] = {}

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        key = (record.name, re.sub(r"\d+", "N", text)[:200])
        if key not in self._throttles and len(self._throttles) >= 256:
            self._throttles.clear()
        held = self._throttles.setdefault(key, LogThrottle()).allow()
        if held is not None:
            level = "error" if record.levelno >= logging.ERROR else "warning"
            getattr(log, level)("live view server: " + text[:2000], sdk_logger=record.name, not_logged=held)


def route_sdk_logs() -> None:
    """Idempotent: the SDK's loggers at WARNING (the records below never cross into
    Python), through :class:`SdkLog` only (Python's last-resort handler would print plain text)."""
    for name in SDK_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(h, SdkLog) for h in logger.handlers):
            logger.addHandler(SdkLog())
        logger.setLevel(logging.WARNING)
        logger.propagate = False


class LiveSink(BaseSink):
    """Publishes every step, switch, pressure sample, event and header to the WebSocket clients."""

    def __init__(self, cfg: LiveConfig, *, source: str):
        foxglove = _sdk()
        from .live_relay import Relay

        route_sdk_logs()  # before the server starts: pyo3-log caches the levels it sees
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
        self._latched: dict[str, bytes] = {}
        self.server = foxglove.start_server(
            name="rams",
            host="127.0.0.1",
            port=0,
            context=self.context,
            server_listener=_latch(self),
            message_backlog_size=SDK_BACKLOG,
        )
        self.relay = Relay(
            cfg.bind,
            cfg.port,
            self.server.port,
            max_clients=cfg.max_clients,
            queue_bytes=cfg.client_queue_kib * 1024,
            newest_only={self.channels[t].id() for t in NEWEST_ONLY},
        )
        try:
            self.port = self.relay.start()
        except BaseException:
            self._stop_server()
            raise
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
            channel.log(
                self._encode(topic, payload), log_time=log_time_ns if log_time_ns is not None else time.time_ns()
            )

    @staticmethod
    def _encode(topic: str, payload: dict) -> bytes:
        if not messages.TOPICS[topic].foxglove:  # as the recorder writes it
            payload.setdefault("schema_version", messages.SCHEMA_VERSION)
        return encode(payload)

    def stats(self) -> dict[str, int]:
        """Viewers connected, served since start, refused (``live.max_clients``), and messages
        dropped for viewers that fell behind (the daemon's status, ``live``)."""
        return self.relay.stats()

    # ------------------------------------------------------------ sink
    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        if self.channels[messages.INFERENCE].has_sinks():
            self._publish(
                messages.INFERENCE,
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
        if not (self.channels[messages.IMAGE].has_sinks() or self.channels[messages.ANNOTATIONS].has_sinks()):
            return
        self._last_image = frame.t
        with self._lock:
            self._slot = (frame.image, frame.capture_ns, step.result.detections)
        self._wake.set()

    def on_switch(self, switch: TierSwitch) -> None:
        self._publish(
            messages.TIER_SWITCH,
            {
                "t": switch.t,
                "from": switch.from_tier.name if switch.from_tier is not None else None,
                "to": switch.to_tier.name,
                "R": switch.r,
                "reason": switch.reason,
            },
        )

    def on_pressure(self, sample: PressureSample) -> None:
        if self.channels[messages.PRESSURE].has_sinks():
            self._publish(messages.PRESSURE, sample.to_dict())

    def on_event(self, kind: str, detail: dict[str, Any]) -> None:
        self._publish(messages.EVENTS, {"kind": kind, "t": time.monotonic(), "detail": detail})

    def on_header(self, header: dict[str, dict]) -> None:
        for topic, payload in header.items():
            if topic in LATCHED:
                self._latched[topic] = data = self._encode(topic, dict(payload))
                if self.channels[topic].has_sinks():
                    self.channels[topic].log(data, log_time=time.time_ns())

    def resend_latched(self, topic: str) -> None:
        """A viewer subscribed to ``topic``: the last header message, at once (the viewers
        already subscribed get it once more)."""
        data = self._latched.get(topic)
        if data is not None:
            self.channels[topic].log(data, log_time=time.time_ns())

    def close(self) -> None:
        """Within 1.5 s whatever the viewers do: the relay aborts their sockets, so the
        SDK's server has none left to wait for; a stop that still hangs is left behind."""
        self._closing = True
        self._wake.set()
        relay_done = self.relay.close(STOP_STEP_S)
        self._worker.join(timeout=STOP_STEP_S / 2)
        server_done = self._stop_server()
        if not (relay_done and server_done):
            log.warning("live view did not stop in time, left behind", relay=relay_done, server=server_done)

    def _stop_server(self) -> bool:
        stopper = threading.Thread(target=self.server.stop, name="rams-live-stop", daemon=True)
        stopper.start()
        stopper.join(STOP_STEP_S)
        return not stopper.is_alive()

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
        if self.channels[messages.IMAGE].has_sinks():
            ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.cfg.image_quality])
            if ok:
                compressed: messages.CompressedImage = {
                    "timestamp": stamp,
                    "frame_id": "camera",
                    "data": jpg.tobytes(),
                    "format": "jpeg",
                }
                self._publish(messages.IMAGE, dict(compressed), capture_ns)
        self._publish(messages.ANNOTATIONS, dict(messages.image_annotations(detections, stamp)), capture_ns)


def _latch(sink: LiveSink) -> Any:
    """The SDK's server listener: a subscription to a latched channel gets its last message."""
    from foxglove.websocket import ServerListener

    class Latch(ServerListener):  # the protocol's no-op defaults for every other call
        def on_subscribe(self, client: Any, channel: Any) -> None:
            if channel.topic in LATCHED:
                sink.resend_latched(channel.topic)

    return Latch()


def from_config(cfg: LiveConfig, *, source: str) -> LiveSink | None:
    """The live sink, or None when it is off or its address cannot be bound (recording goes on)."""
    if not cfg.enabled:
        return None
    try:
        return LiveSink(cfg, source=source)
    except (OSError, RuntimeError) as exc:  # address in use, not an address of this host; the SDK's FoxgloveError
        log.error("live view not started, recording goes on without it", bind=cfg.bind, port=cfg.port, error=str(exc))
        return None
