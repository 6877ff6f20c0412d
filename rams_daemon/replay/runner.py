"""Replay recorded frames through the real controller and models into a RAMS recording."""

from __future__ import annotations

import itertools
import operator
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import structlog

from .. import calibration as calib
from ..config import Config, PolicyName
from ..errors import DataError, NoInputError, OutputError, SourceError
from ..models import ModelLibrary
from ..outputs import check_output_dir, check_output_file
from ..pipeline import (
    FrameClock,
    PipelineFrame,
    ProgressSink,
    RecorderSink,
    Sinks,
    build_controller,
    fixed_calibration,
    run_frames,
)
from ..prefetch import BackgroundSink, Prefetcher
from ..pressure import PressureMonitor, PressureSampler, PressureSource
from ..recording import Recorder, messages
from ..recording.container import is_rams_recording
from ..recording.run import new_run
from ..recording.writer import LAST_NS
from .bags import BagFrames, RamsFrames, storage_files
from .frames import ReplayFrame
from .kitti import detect_kitti, kitti_object, kitti_raw, kitti_tracking
from .pressure import TracePressure, make_pressure
from .scratch import discard_scratch, partial_path

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class InputOptions:
    """What an input format may need beyond its path."""

    topic: str | None = None
    fps: float = 10.0
    sequence: str | None = None
    ros_distro: str = "humble"  # the typestore for bags without embedded message definitions


# Input format name -> opener: an iterable of ReplayFrame with a ``skipped`` counter.
OPENERS: dict[str, Callable[[Path, InputOptions], Iterable[ReplayFrame]]] = {
    "kitti-object": lambda path, o: kitti_object(path, o.fps),
    "kitti-tracking": lambda path, o: kitti_tracking(path, o.sequence, o.fps),
    "kitti-raw": lambda path, o: kitti_raw(path, o.fps),
    "rosbag": lambda path, o: BagFrames(path, o.topic, o.ros_distro),
    "rams": lambda path, o: RamsFrames(sorted(path.glob("*.mcap")) if path.is_dir() else [path]),
}
FORMATS = tuple(OPENERS)


def _bag_file(path: Path) -> str | None:
    return "rosbag" if path.is_file() and path.suffix in (".bag", ".db3") else None


def _mcap_file(path: Path) -> str | None:
    if not (path.is_file() and path.suffix == ".mcap"):
        return None
    return "rams" if is_rams_recording(path) else "rosbag"  # a RAMS header, else a ROS 2 bag's file


def _kitti_folder(path: Path) -> str | None:
    return detect_kitti(path) if path.is_dir() else None


def _ros2_folder(path: Path) -> str | None:
    """A bag directory, or a folder holding the storage files of a bag without its metadata.yaml."""
    return "rosbag" if path.is_dir() and ((path / "metadata.yaml").is_file() or storage_files(path)) else None


# Tried in order; the first that names a format wins.
DETECTORS: list[Callable[[Path], str | None]] = [_bag_file, _mcap_file, _kitti_folder, _ros2_folder]


def detect_format(path: Path) -> str:
    for detect in DETECTORS:
        fmt = detect(path)
        if fmt:
            return fmt
    raise SourceError(f"{path}: cannot tell the input format; name it with --format ({', '.join(FORMATS)})")


def open_input(
    path: Path,
    fmt: str | None = None,
    *,
    topic: str | None = None,
    fps: float = 10.0,
    sequence: str | None = None,
    ros_distro: str = "humble",
) -> Iterable[ReplayFrame]:
    """An iterable of :class:`ReplayFrame` with a ``skipped`` counter."""
    if not path.exists():
        raise NoInputError(f"{path}: no such file or directory")
    fmt = fmt or detect_format(path)
    opener = OPENERS.get(fmt)
    if opener is None:
        raise SourceError(f"--format {fmt}: expected one of {', '.join(FORMATS)}")
    return opener(path, InputOptions(topic, fps, sequence, ros_distro))


@dataclass
class ReplaySummary:
    frames: int
    skipped: int
    damaged_chunks: int  # of recorded input (RAMS recordings): chunks that did not verify, skipped
    seconds: float
    tier_counts: dict[str, int]
    switches: int
    stalls: int
    outputs: list[Path]
    policy: str
    pressure: str
    gt_frames: int


def _writes_one_file(out: Path) -> bool:
    return out.suffix == ".mcap" and not out.is_dir()


def prepare_output(out: Path, overwrite: bool = False) -> None:
    """Check ``--out`` before any work (outputs.py): a file ``OUT.mcap`` (an existing one is
    replaced only when asked, ``overwrite``) or a directory for rotated files, created now."""
    if _writes_one_file(out):
        check_output_file(out, "--out", overwrite=overwrite)
    else:
        check_output_dir(out, "--out")


def _source_name(frames: Iterable[ReplayFrame]) -> str:
    """The input's path when the frame source knows it (for the run description)."""
    for attr in ("source", "path", "paths"):
        value = getattr(frames, attr, None)
        if value:
            return str(value[0] if isinstance(value, (list, tuple)) else value)
    return type(frames).__name__


class _SourceClock:
    """The replay recording's clock: the input's time of the frame in the loop (``follow``), so that
    the header, pressure, switches and events share the input's timeline with the frames."""

    def __init__(self, ns: int):
        self.ns = ns

    def __call__(self) -> int:
        return self.ns

    def follow(self, frames: Iterable[PipelineFrame]) -> Iterator[PipelineFrame]:
        for frame in frames:
            self.ns = frame.capture_ns
            yield frame


class _ReplayRecorder(Recorder):
    """A Recorder on the input's timeline (``clock_ns``) whose ``inference_time`` stays the wall
    clock of the inference."""

    def inference(self, step: Any, *, source: str, capture_ns: int) -> bool:
        msg = messages.inference(step, source=source, capture_ns=capture_ns, inference_ns=time.time_ns())
        return self.write(messages.INFERENCE, msg, log_time_ns=capture_ns)


def _output_recorder(cfg: Config, out: Path, header, clock: _SourceClock) -> tuple[Recorder, Path | None]:
    """A Recorder writing into ``out`` (a directory) or a scratch dir renamed to ``out`` (a file)."""
    if _writes_one_file(out):
        scratch = Path(tempfile.mkdtemp(prefix=".rams-replay-", dir=out.parent))
        rcfg = replace(
            cfg.recording,
            dir=str(scratch),
            max_file_bytes=2**62,
            max_file_s=1e12,
            budget_bytes=0,
            min_free_bytes=0,
            max_age_days=0.0,
            keep_vru_days=0.0,
        )
        return _ReplayRecorder(rcfg, header=header, clock_ns=clock), scratch
    # --out is not the appliance's directory: retention never deletes anything there
    rcfg = replace(cfg.recording, dir=str(out), budget_bytes=0, min_free_bytes=0, max_age_days=0.0, keep_vru_days=0.0)
    return _ReplayRecorder(rcfg, header=header, clock_ns=clock), None


def _pipeline_frames(frames: Iterable[ReplayFrame], live: bool) -> Iterator[PipelineFrame]:
    """Replayed frames as the loop takes them: ``capture_ns`` is the input's own time of the frame
    (``stamp_ns``), or, for an input without times, the frame's time from now; the controller's time
    is the frame's own, or the monotonic clock (live pressure). A frame timed beyond what a
    recording holds ends the replay (DataError, exit 65)."""
    base_ns = time.time_ns()
    for n, f in enumerate(frames, 1):
        capture_ns = f.stamp_ns if f.stamp_ns is not None else base_ns + int(f.t * 1e9)
        if not (0 if f.stamp_ns is not None else base_ns) <= capture_ns <= LAST_NS:
            raise DataError(
                f"{f.source} {f.name}: frame time {capture_ns / 1e9:.0f} s after 1970 is beyond what a recording "
                "holds (1970-01-01 to 2106-02-07" + (")" if f.stamp_ns is not None else ", recorded from now on)")
            )
        yield PipelineFrame(f.image, time.monotonic() if live else f.t, n, capture_ns, f.source, f.name, f.gt)


def replay(
    frames: Iterable[ReplayFrame],
    cfg: Config,
    *,
    out: Path,
    policy: str | None = None,
    pressure: str = "profile:moderate",
    r_idle: float = 0.05,
    max_frames: int | None = None,
    library: ModelLibrary | None = None,
    progress: bool | None = None,
    overwrite: bool = False,
    label: str | None = None,
) -> ReplaySummary:
    """Run every frame through the controller; write the daemon's MCAP layout to ``out``.

    The recording is on the input's timeline: its first message is at the first frame's time.
    ``label`` names the run in the report (run identity ``label``)."""
    prepare_output(out, overwrite)
    live = pressure == "live"
    clock: Callable[[], float]
    monitor: PressureMonitor | None = None
    source: PressureSource
    if live:
        clock = time.monotonic
        sampler = PressureSampler(cfg.monitor)
        cal = calib.resolve(cfg.calibration, sampler.sample, cfg.monitor.hz)
        source = monitor = PressureMonitor(sampler, cfg.monitor.hz)
    else:
        clock = frame_clock = FrameClock()
        source = make_pressure(pressure, r_idle, cfg.monitor.w_c, clock=clock)
        recorded = source.calibration if isinstance(source, TracePressure) else None
        if recorded:
            cal = calib.Calibration.from_dict({k: v for k, v in recorded.items() if k != "schema_version"})
        else:
            lo, hi = calib.thresholds(r_idle, cfg.calibration.delta_low, cfg.calibration.delta_high)
            cal = fixed_calibration(lo, hi, r_idle)
    lib = library or ModelLibrary.from_config(cfg)
    prefetcher = Prefetcher(lib, newest=False) if cfg.inference.overlap else None  # a file: every frame, in order
    sinks = Sinks()
    infer = prefetcher.infer if prefetcher is not None else lib.infer
    ctl = build_controller(cfg, cal, infer, source, clock, policy=policy, on_switch=sinks.on_switch)
    # the policy was built from a policy name (make_policy rejects any other), so its name is one
    eff_cfg = replace(cfg, policy=replace(cfg.policy, name=cast(PolicyName, ctl.policy.name)))
    run = new_run(
        "replay",
        pressure=pressure,
        policy=eff_cfg.policy,
        source=_source_name(frames),
        inference=cfg.inference,
        label=label,
    )

    def header() -> dict[str, Any]:
        return {messages.CALIBRATION: cal.to_dict(), messages.CONFIG: {"config": eff_cfg.to_dict(), "run": run}}

    feed = _pipeline_frames(frames, live)
    first = next(feed, None)  # the input opens before anything is written; its first time starts the recording
    stamps = _SourceClock(first.capture_ns if first is not None else time.time_ns())
    feed = itertools.chain([first] if first is not None else [], feed)
    rec, scratch = _output_recorder(cfg, out, header, stamps)
    recording = RecorderSink(rec, pressure_from_steps=not live)
    # with overlap the recording is written on its own thread; sinks.close() drains it before rec.close()
    sinks += [
        BackgroundSink(recording) if prefetcher is not None else recording,
        ProgressSink(operator.length_hint(frames) or None, enabled=progress),
    ]
    if monitor is not None:
        monitor.on_sample = sinks.on_pressure
    start = time.monotonic()
    rec.open()
    if rec.degraded:
        sinks.close()  # nothing was written: stop the progress bar and any background sink's thread
        discard_scratch(scratch, rec.close(), 0, out)
        raise OutputError(f"{out}: cannot write the recording: {rec.degraded}")
    finished = False
    final: Path | None = None
    try:
        with monitor if monitor is not None else nullcontext(), prefetcher or nullcontext():
            if prefetcher is not None:  # letterboxed ahead on its worker
                feed = prefetcher.ready_frames(feed)
            loop = run_frames(
                stamps.follow(feed if live else frame_clock.follow(feed)), ctl, sinks, max_frames=max_frames
            )
        finished = True
    finally:
        try:
            sinks.close()
        finally:
            try:
                final = rec.close()  # a close that fails leaves the file .active: discard_scratch recovers it
            finally:
                if not finished or final is None:
                    discard_scratch(scratch, final, ctl.frames, out)
    outputs = sorted(Path(rec.dir).glob("rams-*.mcap"))
    if scratch is not None:
        if final is None:
            raise OutputError(
                f"{out}: the recording could not be closed ({rec.degraded or 'write error'}); "
                f"what was replayed is in {partial_path(out)}"
            )
        try:
            os.replace(final, out)
        except OSError as exc:  # keep the scratch folder: it holds the only copy
            raise OutputError(f"{out}: cannot write: {exc.strerror or exc}; the replay is in {final}") from None
        shutil.rmtree(scratch, ignore_errors=True)
        outputs = [out]
    if rec.stats.dropped:
        raise OutputError(
            f"{out}: {rec.stats.dropped} messages of {loop.frames} frames could not be written "
            f"({rec.degraded or 'write error'}); what was written is in {', '.join(map(str, outputs))}"
        )
    return ReplaySummary(
        loop.frames,
        getattr(frames, "skipped", 0),
        getattr(frames, "damaged_chunks", 0),
        time.monotonic() - start,
        {t.name: c for t, c in sorted(ctl.tier_counts.items())},
        ctl.switches,
        ctl.stalls,
        outputs,
        ctl.policy.name,
        pressure,
        recording.gt_frames,
    )


def format_summary(s: ReplaySummary) -> str:
    mix = ", ".join(f"{k} {v} ({v / s.frames:.0%})" for k, v in s.tier_counts.items()) if s.frames else "-"
    return "\n".join(
        [
            f"replayed:  {s.frames} frames in {s.seconds:.1f} s"
            f" ({s.frames / s.seconds if s.seconds else 0:.1f} frames/s),"
            f" {s.skipped} unreadable skipped, {s.gt_frames} with ground truth"
            + (f", {s.damaged_chunks} damaged input chunk(s) skipped" if s.damaged_chunks else ""),
            f"policy:    {s.policy}   pressure {s.pressure}",
            f"tiers:     {mix}; switches {s.switches}, stalls {s.stalls}",
            f"output:    {', '.join(map(str, s.outputs))}",
        ]
    )
