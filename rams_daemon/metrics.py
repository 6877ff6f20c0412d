"""Prometheus metrics as a text file for node_exporter's textfile collector.

No network listener: the daemon keeps ``PrivateNetwork=yes`` and node_exporter,
already on the device, serves the file. Counts the daemon keeps itself (frames
by tier, stalls, switches, drops) are read from its status at collection time
by a custom collector, so they can never disagree with ``rams status``; the
latency histogram is fed by every step. The exposition text is
prometheus_client's own (``generate_latest``); the file is replaced whole
through atomicfile.py, whose random O_EXCL temporary a planted symlink cannot
redirect (``write_to_textfile``'s temporary has a predictable name).
"""

from __future__ import annotations

from collections.abc import Iterator

import structlog
from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    InfoMetricFamily,
    Metric,
    StateSetMetricFamily,
)

from . import __version__
from .atomicfile import write_atomic
from .config import Config
from .controller import StepResult
from .logsetup import LogThrottle
from .pipeline import BaseSink, PipelineFrame
from .status import Status
from .tiers import Tier

log = structlog.get_logger(__name__)

# Inference wall time, seconds: a Pi 5 NANO takes ~20 ms, a loaded MEDIUM can take a second.
LATENCY_BUCKETS = (0.005, 0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0, 2.0, 5.0)
SOURCE_STATES = ("connecting", "connected", "stalled", "reconnecting", "ended", "failed")
DAEMON_STATES = ("starting", "running", "stopping", "stopped")


def _states(current: str | None, known: tuple[str, ...]) -> dict[str, bool]:
    names = known if current is None or current in known else known + (current,)
    return {name: name == current for name in names}


class StatusCollector:
    """Turns the newest ``Daemon.status()`` into metric families."""

    def __init__(self) -> None:
        self.status: Status | None = None

    def collect(self) -> Iterator[Metric]:
        st = self.status
        if st is None:
            return
        frames = CounterMetricFamily("rams_frames", "Frames processed, by the tier that ran them", labels=["tier"])
        counts = st["tier_counts"]
        for tier in Tier:
            frames.add_metric([tier.name], counts.get(tier.name, 0))
        yield frames
        for name, count, doc in (
            ("rams_stalls", st.get("stalls"), "Frames run on the fail-safe tier because the pressure monitor stalled"),
            ("rams_tier_switches", st.get("switches"), "Tier switches (the first choice excluded)"),
            ("rams_probes", st.get("probes"), "Probe frames run on a higher tier"),
            ("rams_dropped_frames", st.get("dropped"), "Camera frames dropped before inference (the loop was busy)"),
            ("rams_frame_errors", st.get("frame_errors"), "Frames that failed and were skipped"),
            ("rams_source_errors", st.get("source_errors"), "Frame source errors: failed reads and stalls"),
            ("rams_source_stalls", st.get("source_stalls"), "Times the source stalled (connected, no frame)"),
        ):
            yield CounterMetricFamily(name, doc, value=count or 0)
        rec = st["recording"]
        yield CounterMetricFamily("rams_recording_messages", "Messages recorded", value=rec["messages"])
        yield CounterMetricFamily(
            "rams_recording_dropped_messages", "Messages not recorded (write errors)", value=rec["dropped"]
        )
        yield GaugeMetricFamily(
            "rams_recording_bytes", "Size of the recording file being written (bytes)", value=rec["bytes"] or 0
        )
        yield GaugeMetricFamily(
            "rams_recording_degraded",
            "1 while recording is degraded (write errors, disk full), 0 when healthy or off",
            value=1 if rec["degraded"] else 0,
        )
        for size, name, doc in (
            (rec.get("free_bytes"), "rams_storage_free_bytes", "Free space on the recording filesystem (bytes)"),
            (rec.get("fs_bytes"), "rams_storage_size_bytes", "Size of the recording filesystem (bytes)"),
        ):
            if size is not None:
                yield GaugeMetricFamily(name, doc, value=size)
        yield CounterMetricFamily(
            "rams_retention_deleted_files",
            "Recording files retention deleted (age, byte budget, free-space floor)",
            value=rec.get("deleted_files") or 0,
        )
        viewers = st.get("live")
        if viewers:  # [live] on
            yield GaugeMetricFamily("rams_live_clients", "Live-view viewers connected", value=viewers["clients"])
            yield CounterMetricFamily(
                "rams_live_dropped_messages",
                "Live-view messages dropped for viewers reading slower than the daemon sends (images first)",
                value=viewers["dropped"],
            )
            yield CounterMetricFamily(
                "rams_live_refused_clients",
                "Live-view connections refused because live.max_clients viewers were connected",
                value=viewers["refused"],
            )
        if st["R"] is not None:
            yield GaugeMetricFamily(
                "rams_pressure_ratio",
                "Resource-pressure index R(t) of the last step (0 idle .. 1 saturated)",
                value=st["R"],
            )
        for key, theta in (("theta_low", st.get("theta_low")), ("theta_high", st.get("theta_high"))):
            if theta is not None:
                yield GaugeMetricFamily(
                    f"rams_calibration_{key}_ratio", f"Calibrated threshold {key} on R(t)", value=theta
                )
        yield GaugeMetricFamily(
            "rams_calibration_rejected",
            "1 when the last calibration was refused and fallback or previous thresholds are in force",
            value=1 if st.get("calibration_rejected") else 0,
        )
        yield StateSetMetricFamily(
            "rams_source_state", "State of the frame source", value=_states(st["source_state"], SOURCE_STATES)
        )
        yield StateSetMetricFamily("rams_state", "State of the daemon", value=_states(st["state"], DAEMON_STATES))
        last = GaugeMetricFamily("rams_tier", "1 for the tier of the last step, 0 for the others", labels=["tier"])
        for t in Tier:  # the label every tier metric uses, not a state set's own (rams_tier="...")
            last.add_metric([t.name], 1 if st["tier"] == t.name else 0)
        yield last
        yield InfoMetricFamily(
            "rams_build",
            "The running daemon: version, policy and source (its password masked)",
            value={"version": __version__, "policy": str(st["policy"]), "source": str(st["source"])},
        )


class MetricsSink(BaseSink):
    """Latency per step; the whole registry written to ``path`` at every status."""

    def __init__(self, path: str):
        self.path = path
        self.registry = CollectorRegistry(auto_describe=True)
        self.latency = Histogram(
            "rams_inference_latency_seconds",
            "Inference wall time (pre + infer + post), by tier",
            ["tier"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        for tier in Tier:  # every tier present from the first file on, so rate() has a start
            self.latency.labels(tier.name)
        self.collector = StatusCollector()
        self.registry.register(self.collector)
        self.writes = 0
        self.write_errors = 0
        self._error_log = LogThrottle(60.0)

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        self.latency.labels(step.tier.name).observe(step.result.latency_ms.total / 1000.0)

    def on_status(self, status: Status) -> None:
        self.collector.status = status
        try:
            write_atomic(self.path, generate_latest(self.registry), fsync=False)
            self.writes += 1
        except OSError as exc:  # a missing or read-only directory: metrics stop, the daemon goes on
            self.write_errors += 1
            held = self._error_log.allow()
            if held is not None:
                log.warning("cannot write metrics file", path=self.path, error=str(exc), not_logged=held)


def from_config(cfg: Config) -> MetricsSink | None:
    return MetricsSink(cfg.metrics.textfile) if cfg.metrics.textfile else None
