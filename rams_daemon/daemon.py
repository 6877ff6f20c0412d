"""``rams run``: the appliance's lifecycle around the shared controller and recorder.

Start: recover leftover recordings, calibrate, load and warm every tier, open
the source, start recording, then READY=1. Loop: newest frame -> controller
-> recorder. SIGTERM/SIGINT stop cleanly; SIGHUP reloads what can change live.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import structlog

from . import calibration as calib
from . import live, metrics
from .config import Config, PolicyName, load_config
from .controller import Controller, StepResult
from .errors import ConfigError, RecordDirError, StopRequested
from .logsetup import LogThrottle
from .models import ModelLibrary
from .pipeline import (
    BaseSink,
    PipelineFrame,
    RecorderSink,
    Sink,
    Sinks,
    build_controller,
    policy_and_guards,
    run_frames,
)
from .prefetch import BackgroundSink, Prefetcher
from .pressure import PressureMonitor, PressureSampler
from .recording import Recorder, messages, prepare_dir
from .recording.run import new_run
from .redact import redact_value
from .sensors import describe_throttle
from .sources import Capture, open_source
from .sources.outcome import check_inputs, exit_code
from .status import LiveStatus, Status, write_status
from .systemd import Notifier

log = structlog.get_logger(__name__)

# Sections SIGHUP applies live; anything else changed is logged as needing a restart.
LIVE_SECTIONS = ("policy", "recording")


@dataclass(frozen=True)
class RunOptions:
    """Command-line overrides for one run (each overrides the config)."""

    config_path: str | None = None
    overrides: Sequence[str] = ()
    source: str | None = None
    record_dir: str | None = None
    policy: str | None = None
    duration_s: float | None = None
    max_frames: int | None = None


def effective_config(opts: RunOptions) -> Config:
    overrides = list(opts.overrides)
    if opts.source is not None:  # validated as the config's own key (a JSON string is a TOML basic string)
        overrides.append(f"source.uri={json.dumps(opts.source)}")
    cfg = load_config(opts.config_path, overrides)
    if opts.record_dir:
        cfg = replace(cfg, recording=replace(cfg.recording, dir=str(Path(opts.record_dir).resolve())))
    if opts.policy:
        cfg = replace(
            cfg, policy=replace(cfg.policy, name=cast(PolicyName, opts.policy))
        )  # argparse choices=POLICY_NAMES
    return cfg


class DaemonStats(BaseSink):
    """The daemon's own sink: frame rate and the last R for the status, then the
    watchdog ping and the periodic status, once per frame."""

    def __init__(self, heartbeat: Callable[[], None]):
        self.heartbeat = heartbeat
        self.times: deque[float] = deque(maxlen=64)
        self.last_r: float | None = None

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        self.times.append(time.monotonic())
        if step.pressure is not None and not step.stalled:
            self.last_r = step.pressure.r
        self.heartbeat()

    def fps(self) -> float:
        if len(self.times) < 2:
            return 0.0
        span = self.times[-1] - self.times[0]
        return (len(self.times) - 1) / span if span > 0 else 0.0


class Daemon:
    """The appliance: built completely by :meth:`start` (each part opened in
    order, closed by :meth:`shutdown` in reverse), then :meth:`run`.

    ``sinks`` receive every step, switch and event; append one (live view,
    metrics) before :meth:`start`, or after it for steps from then on.
    """

    def __init__(self, opts: RunOptions, cfg: Config, notifier: Notifier | None = None):
        self.opts, self.cfg = opts, cfg
        self.notifier = notifier or Notifier()
        self.stop_event = threading.Event()
        self.reload_event = threading.Event()
        self.frame_errors = 0
        self._frame_error_log = LogThrottle()
        self._status_error_log = LogThrottle(60.0)
        self._dropped_reported = 0
        self._throttled: int | None = None
        self.state = "starting"
        self.stats = DaemonStats(self._heartbeat)
        self.sinks = Sinks()
        self._parts = ExitStack()  # what start() opened that shutdown() stops: monitor, capture
        self.calibration: calib.Calibration | None = None
        self.recorder: Recorder | None = None  # None: recording off (or not yet open)
        self._background: BackgroundSink | None = None  # the recorder's sink with inference.overlap
        self.live: live.LiveSink | None = None  # [live] on and its address bound
        self.running: Running | None = None  # set once start() has built everything
        self.final_recording: Path | None = None
        self._last_status = 0.0

    # The parts of a started daemon (start() builds them together).
    def _started(self) -> Running:
        assert self.running is not None, "the daemon has not started"
        return self.running

    controller = property(lambda self: self._started().controller)
    library = property(lambda self: self._started().library)
    capture = property(lambda self: self._started().capture)

    # ------------------------------------------------------------ signals
    def install_signals(self) -> None:
        signal.signal(signal.SIGTERM, lambda *_: self.stop_event.set())
        signal.signal(signal.SIGINT, lambda *_: self.stop_event.set())
        signal.signal(signal.SIGHUP, lambda *_: self.reload_event.set())

    # ------------------------------------------------------------ start-up
    def start(self) -> None:
        cfg, nt = self.cfg, self.notifier
        nt.status("recovering recordings")
        Path(cfg.recording.dir).mkdir(parents=True, exist_ok=True)
        prepare_dir(cfg.recording)  # retention, then recovery; logs and skips what fails
        nt.status("calibrating")
        sampler = PressureSampler(cfg.monitor)
        nt.extend_timeout(cfg.calibration.n_idle / cfg.monitor.hz * (cfg.calibration.retries + 1) + 30)
        cal = self.calibration = calib.resolve(
            cfg.calibration,
            sampler.sample,
            cfg.monitor.hz,
            sleep=self.stop_event.wait,
            should_stop=self.stop_event.is_set,
        )
        log.info("calibration in force", **cal.to_dict())
        self._check_stop()
        nt.status("loading models")
        nt.extend_timeout(120)
        library = ModelLibrary.from_config(cfg)
        self._check_stop()
        nt.status("opening source")
        capture = Capture(
            open_source(cfg.source.uri, cfg.source),
            initial_backoff_s=cfg.source.reconnect_initial_s,
            max_backoff_s=cfg.source.reconnect_max_s,
            max_attempts=cfg.source.reconnect_attempts,
            on_state=self._on_source_state,
        )
        self._check_stop()
        self.run_info = new_run(
            "daemon", pressure="live", policy=cfg.policy, source=cfg.source.uri, inference=cfg.inference
        )
        if cfg.recording.enabled:
            self.recorder = Recorder(cfg.recording, header=self._header, on_event=self._on_rec_event).open()
            recording: Sink = RecorderSink(self.recorder)
            if cfg.inference.overlap:  # encoding and writing off the inference thread
                recording = self._background = BackgroundSink(recording)
            self.sinks.insert(0, recording)
        self.live = live.from_config(cfg.live, source=cfg.source.uri)
        self.sinks.extend(s for s in (self.live, metrics.from_config(cfg)) if s is not None)
        self.sinks.on_header(self._header())
        self.event("start", policy=cfg.policy.name, source=cfg.source.uri)
        if cal.rejected:
            self.event("calibration-rejected", **cal.rejected)
        self.sinks.append(self.stats)
        monitor = self._parts.enter_context(PressureMonitor(sampler, cfg.monitor.hz, on_sample=self._on_sample))
        prefetcher = Prefetcher(library, newest=not capture.lossless) if cfg.inference.overlap else None
        infer = prefetcher.infer if prefetcher is not None else library.infer
        controller = build_controller(cfg, cal, infer, monitor, on_switch=self.sinks.on_switch)
        self._parts.enter_context(capture)
        if prefetcher is not None:
            self._parts.callback(prefetcher.close)  # stopped before the capture it reads from
        self.running = Running(library, monitor, capture, controller, time.monotonic(), prefetcher)
        self.state = "running"
        nt.ready()
        log.info(
            "ready",
            policy=controller.policy.name,
            source=cfg.source.uri,
            theta_low=cal.theta_low,
            theta_high=cal.theta_high,
        )

    def _check_stop(self) -> None:
        """Between start-up phases: after SIGTERM nothing more is loaded or opened."""
        if self.stop_event.is_set():
            raise StopRequested("stop requested during start-up")

    def _header(self) -> dict[str, dict]:
        """The messages every recording file starts with, and the sinks' header (the live view
        latches them): produced here only, so whatever must not leave the device is removed here."""
        assert self.calibration is not None
        return {
            messages.CALIBRATION: self.calibration.to_dict(),
            messages.CONFIG: redact_value({"config": self.cfg.to_dict(), "run": self.run_info}),
        }

    # ------------------------------------------------------------ callbacks
    def event(self, kind: str, **detail: Any) -> None:
        """An event for every sink (the recording's /rams/events, the live view, metrics), credentials masked."""
        self.sinks.on_event(kind, redact_value(detail))

    def _on_sample(self, sample: Any) -> None:
        self.sinks.on_pressure(sample)  # the recording's /rams/pressure among them
        flags = sample.throttled
        if flags is not None and flags != self._throttled:
            self._throttled = flags
            state = describe_throttle(flags)
            log.warning("firmware throttling changed", flags=hex(flags), state=state)
            self.event("throttle", flags=hex(flags), state=state)

    def _on_source_state(self, state: str, detail: dict) -> None:
        self.event(f"source-{state}", **detail)

    def _on_rec_event(self, kind: str, detail: dict) -> None:
        log.info("recording event", kind=kind, **detail)
        self.event(kind, **detail)

    # ------------------------------------------------------------ loop
    def _captured(self) -> Iterator[PipelineFrame | None]:
        """The newest captured frame each time, None for each wait that got none;
        ends with the source or the stop request."""
        run = self._started()
        uri = self.cfg.source.uri
        while not self.stop_event.is_set():
            frame = run.capture.get(timeout=0.25)
            if frame is not None:
                yield PipelineFrame(frame.image, frame.t, frame.seq, frame.capture_ns, source=uri)
            elif run.capture.ended.is_set():  # ended or failed for good: exit_code() says which
                return
            else:
                yield None

    def frames(self) -> Iterator[PipelineFrame]:
        """The daemon's frame source: the newest captured frame (letterboxed ahead
        on a worker with ``inference.overlap``), until stopped, the duration is
        up or the source ends. Between frames, on the loop thread, it applies a
        pending reload and keeps the watchdog and status going."""
        run, opts = self._started(), self.opts
        deadline = None if opts.duration_s is None else run.started + opts.duration_s
        source = self._captured() if run.prefetcher is None else run.prefetcher.frames(self._captured())
        for frame in source:
            if self.reload_event.is_set():
                self.reload_event.clear()
                self.reload()
            if deadline is not None and time.monotonic() >= deadline:
                log.info("duration reached", duration_s=opts.duration_s)
                return
            if frame is not None:
                yield frame
                continue
            run.capture.check_stall()  # a read that never returns: status, event, source error
            if run.capture.state in ("connecting", "reconnecting"):
                self.notifier.watchdog()  # loop alive, waiting on a reconnecting camera
            # a connected or stalled source that delivers nothing gets no WATCHDOG=1: systemd
            # restarts the daemon, the one way past a read that cannot be interrupted
            self._periodic()

    def run(self) -> int:
        """The main loop until stopped, the source ends, or a limit is reached; exit code."""
        assert self.running is not None, "start() first"
        loop = run_frames(
            self.frames(),
            self.running.controller,
            self.sinks,
            max_frames=self.opts.max_frames,
            should_stop=self.stop_event.is_set,
            on_frame_error=self._frame_failed,
        )
        if loop.limit_reached:
            log.info("frame limit reached", frames=loop.frames)
        run = self.running
        return exit_code(run.capture, run.controller.frames, stopped=self.stop_event.is_set())  # sources/outcome.py

    def _frame_failed(self, frame: PipelineFrame, exc: Exception) -> None:
        """One bad frame never kills the daemon: count, log (throttled), record, carry on."""
        self.frame_errors += 1
        held = self._frame_error_log.allow()
        if held is not None:  # a fault that hits every frame logs one traceback per 10 s
            log.exception("frame failed", seq=frame.seq, errors=self.frame_errors, not_logged=held)
        self.event("frame-error", seq=frame.seq, error=f"{type(exc).__name__}: {exc}")
        self._heartbeat()

    def _heartbeat(self) -> None:
        self.notifier.watchdog()
        self._periodic()

    def fps(self) -> float:
        return self.stats.fps()

    def status(self) -> Status:
        """What status.json, the metrics and the live view show (credentials masked)."""
        run, cal, rec = self.running, self.calibration, self.recorder
        assert run is not None
        ctl = run.controller
        free, total = storage(self.cfg.recording.dir)
        status: Status = {
            "state": self.state,
            "pid": os.getpid(),
            "tier": ctl.tier.name if ctl.tier is not None else None,
            "policy": ctl.policy.name,
            "fps": self.fps(),
            "frames": ctl.frames,
            "R": self.stats.last_r,
            "theta_low": cal.theta_low if cal else None,
            "theta_high": cal.theta_high if cal else None,
            "calibration_rejected": cal.rejected if cal else None,
            "tier_counts": {t.name: n for t, n in ctl.tier_counts.items()},
            "switches": ctl.switches,
            "stalls": ctl.stalls,
            "dropped": run.capture.dropped,
            "probes": ctl.probe.probes if ctl.probe else 0,
            "frame_errors": self.frame_errors,
            "recording": {
                "file": str(rec.active_path) if rec and rec.active_path else None,
                "bytes": rec.active_bytes if rec else 0,
                "degraded": rec.degraded if rec else None,
                "messages": rec.stats.messages if rec else 0,
                "dropped": rec.stats.dropped if rec else 0,
                "deleted_files": rec.stats.deleted_files if rec else 0,
                "free_bytes": free,
                "fs_bytes": total,
            },
            "source": self.cfg.source.uri,
            "source_state": run.capture.state,
            "source_waiting": run.capture.waiting(),
            "source_errors": run.capture.errors,
            "source_stalls": run.capture.stalls,
            "status_interval_s": self.cfg.daemon.status_interval_s,
            "live": cast(LiveStatus, self.live.stats()) if self.live else None,
        }
        return cast(Status, redact_value(status))

    def _periodic(self) -> None:
        now = time.monotonic()
        if now - self._last_status < self.cfg.daemon.status_interval_s:
            return
        self._last_status = now
        st = self.status()
        rec_state = "off" if not self.recorder else ("degraded" if st["recording"]["degraded"] else "ok")
        r = "-" if st["R"] is None else f"{st['R']:.2f}"
        self.notifier.status(
            st["source_waiting"]
            or f"tier={st['tier']} fps={st['fps']:.1f} R={r} rec={rec_state} src={st['source_state']}"
        )
        try:
            write_status(self.cfg.daemon.runtime_dir, st)
        except OSError as exc:  # `rams status` goes blind, perception goes on; one line a minute
            held = self._status_error_log.allow()
            if held is not None:
                log.warning(
                    "cannot write status file", dir=self.cfg.daemon.runtime_dir, error=str(exc), not_logged=held
                )
        self.sinks.on_status(st)
        dropped = st["dropped"]
        if dropped > self._dropped_reported:
            self.event("dropped-frames", count=dropped - self._dropped_reported, total=dropped)
            self._dropped_reported = dropped

    # ------------------------------------------------------------ reload / stop
    def reload(self) -> None:
        """SIGHUP: re-read the config; apply policy and recording options live.

        Any failure (an invalid file, or one that breaks the TOML parser or the
        loader: huge numbers, deep nesting, NUL bytes) keeps the running
        configuration: nothing is applied until every new object is built.
        """
        self.notifier.reloading()
        try:
            self._reload()
        except Exception as exc:  # never let a reload kill a recording daemon
            error = str(exc) if isinstance(exc, ConfigError) else f"{type(exc).__name__}: {exc}"
            log.error("reload rejected, keeping the running configuration", error=error[:2000])
            self.event("reload-rejected", error=error[:2000])
        finally:
            self.notifier.ready()

    def _reload(self) -> None:
        new = effective_config(self.opts)
        old = self.cfg
        restart = [
            s
            for s in ("monitor", "calibration", "models", "inference", "source", "logging", "daemon", "live", "metrics")
            if getattr(old, s) != getattr(new, s)
        ]
        if new.recording.dir != old.recording.dir:
            restart.append("recording.dir")
            new = replace(new, recording=replace(new.recording, dir=old.recording.dir))
        applied = [s for s in LIVE_SECTIONS if getattr(old, s) != getattr(new, s)]
        assert self.running is not None and self.calibration is not None
        ctl = self.running.controller
        if new.policy != old.policy:
            ctl.use(*policy_and_guards(new, self.calibration))
        if self.recorder:
            self.recorder.reconfigure(new.recording)
        self.cfg = replace(old, policy=new.policy, recording=new.recording)
        if new.policy != old.policy:  # what follows is another run (the report keeps it apart)
            self.run_info = new_run(
                "daemon", pressure="live", policy=new.policy, source=old.source.uri, inference=old.inference
            )
        if applied:  # the recording gets the new /rams/config, the live view latches it
            self.sinks.on_header(self._header())
        log.info("configuration reloaded", applied=applied, needs_restart=restart)
        self.event("reload", applied=applied, needs_restart=restart)

    def _final_counts(self) -> dict[str, Any]:
        """What the stop event records: the run's last counts (drops after the last
        dropped-frames event included), so a recording agrees with the final status."""
        run = self.running
        if run is None:
            return {"frames": 0}
        ctl = run.controller
        return {
            "frames": ctl.frames,
            "tier_counts": {t.name: n for t, n in sorted(ctl.tier_counts.items())},
            "switches": ctl.switches,
            "stalls": ctl.stalls,
            "dropped": run.capture.dropped,
            "frame_errors": self.frame_errors,
        }

    def shutdown(self) -> None:
        """Stop capture and monitor, record the stop, close the recording and the sinks.
        Safe after a start-up cut short: it stops only what was opened."""
        self.state = "stopping"
        self.notifier.stopping()
        self._parts.close()
        run = self.running
        self.event("stop", **self._final_counts())
        if self._background is not None:
            self._background.flush()  # every record queued so far, before its file closes
        if self.recorder is not None:
            self.final_recording = self.recorder.close()
        if run is None:
            self.sinks.close()
            return
        st = self.status()
        st["state"] = "stopped"
        st["recording"]["file"] = str(self.final_recording) if self.final_recording else None
        st["recording"]["bytes"] = _size_of(self.final_recording)  # the closed file, not the (none) open one
        try:
            write_status(self.cfg.daemon.runtime_dir, st)
        except OSError:
            pass
        self.sinks.on_status(st)  # the metrics' last word: the final counts
        self.sinks.close()
        log.info(
            "stopped",
            frames=run.controller.frames,
            tier_counts=st["tier_counts"],
            stalls=run.controller.stalls,
            dropped=run.capture.dropped,
            recording=str(self.final_recording),
        )


@dataclass(frozen=True)
class Running:
    """What a started daemon runs on: built together at the end of start-up."""

    library: ModelLibrary
    monitor: PressureMonitor
    capture: Capture
    controller: Controller
    started: float
    prefetcher: Prefetcher | None = None  # inference.overlap: letterboxes frame n+1 while n runs


def _size_of(path: Path | None) -> int:
    try:
        return path.stat().st_size if path is not None else 0
    except OSError:
        return 0


def storage(path: str) -> tuple[int | None, int | None]:
    """Free and total bytes of the filesystem the recordings are on (None when it cannot be read)."""
    try:
        usage = shutil.disk_usage(path)
    except OSError:
        return None, None
    return usage.free, usage.total


def check_record_dir(path: str) -> None:
    """Create the recording directory and prove a file can be created in it.

    Done before anything else at start-up: a directory that can never hold a
    recording (a regular file, a parent that is a file, a read-only
    filesystem, no permission, a parent that may not be searched) is
    RecordDirError, exit 73, not a restart loop. One that goes bad later
    only degrades recording (see Recorder).
    """
    where = Path(path)
    try:
        if where.exists() and not where.is_dir():
            raise RecordDirError(f"recording.dir {path}: not a directory")
        where.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".rams-probe-", dir=where)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise RecordDirError(f"recording.dir {path}: cannot create files there: {exc.strerror or exc}") from None


def run(opts: RunOptions, notifier: Notifier | None = None, cfg: Config | None = None) -> int:
    """Run the daemon; returns the process exit code. ``cfg``: ``opts``' configuration, when the
    caller has loaded it already (``rams run`` does, for its logging)."""
    cfg = cfg or effective_config(opts)
    check_record_dir(cfg.recording.dir)
    check_inputs(cfg.source)  # a missing file:/dir: input is exit 66 now, not after start-up
    daemon = Daemon(opts, cfg, notifier)
    daemon.install_signals()
    try:
        daemon.start()
        if daemon.stop_event.is_set():
            return 0
        return daemon.run()
    except StopRequested as exc:
        log.info("stopped during start-up", reason=str(exc))
        return 0
    finally:
        daemon.shutdown()
        print(summary(daemon), flush=True)


def summary(daemon: Daemon) -> str:
    """The few lines printed when ``rams run`` ends."""
    run = daemon.running
    if run is None:
        return "rams: stopped before start-up finished"
    ctl = run.controller
    span = time.monotonic() - run.started
    mix = ", ".join(f"{t.name} {n}" for t, n in sorted(ctl.tier_counts.items()))
    rec = daemon.recorder
    lines = [
        f"frames:    {ctl.frames} in {span:.1f} s ({ctl.frames / span if span else 0:.1f} fps), "
        f"policy {ctl.policy.name}",
        f"tiers:     {mix or '-'}; switches {ctl.switches}, stalls {ctl.stalls}, "
        f"dropped {run.capture.dropped}, frame errors {daemon.frame_errors}",
    ]
    if daemon.calibration:
        c = daemon.calibration
        r_idle = f"{c.r_idle:.3f}" if math.isfinite(c.r_idle) else f"not measured ({c.mode})"
        lines.append(f"pressure:  R_idle {r_idle}, thresholds {c.theta_low:.3f} / {c.theta_high:.3f}")
    if rec is not None:
        lines.append(
            f"recording: {daemon.final_recording} "
            f"({rec.stats.messages} messages, {rec.stats.files_closed} file(s) in {rec.dir})"
        )
    return "\n".join(lines)
