"""Replay recorded frames through the real controller and models into a RAMS recording."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Optional

import structlog

from .. import calibration as calib
from ..config import Config
from ..controller import Controller
from ..errors import NoInputError, OutputError, SourceError
from ..guards import guards_from_config
from ..models import ModelLibrary
from ..policies import policy_from_config
from ..pressure import PressureMonitor, PressureSampler
from ..recording import Recorder, schemas
from ..recording.run import new_run
from .bags import BagFrames, RamsFrames
from .frames import ReplayFrame
from .kitti import detect_kitti, kitti_object, kitti_raw, kitti_tracking
from .pressure import TracePressure, make_pressure
from .scratch import discard_scratch

log = structlog.get_logger(__name__)

FORMATS = ("kitti-object", "kitti-tracking", "kitti-raw", "rosbag", "rams")


def detect_format(path: Path) -> str:
    if path.is_file() and path.suffix == ".bag":
        return "rosbag"
    if path.is_file() and path.suffix == ".mcap":
        return "rams" if _is_rams_recording(path) else "rosbag"
    if path.is_dir():
        kitti = detect_kitti(path)
        if kitti:
            return kitti
        if (path / "metadata.yaml").is_file():
            return "rosbag"
    raise SourceError(f"{path}: cannot tell the input format; name it with --format ({', '.join(FORMATS)})")


def _is_rams_recording(path: Path) -> bool:
    from mcap.reader import NonSeekingReader

    try:
        with open(path, "rb") as fh:
            for record in NonSeekingReader(fh).iter_messages(log_time_order=False):
                return record[1].topic.startswith(("/rams/", "/camera/image/compressed"))
    except Exception:
        return False
    return False


def open_input(path: Path, fmt: Optional[str] = None, *, topic: Optional[str] = None,
               fps: float = 10.0, sequence: Optional[str] = None):
    """An iterable of :class:`ReplayFrame` with a ``skipped`` counter."""
    if not path.exists():
        raise NoInputError(f"{path}: no such file or directory")
    fmt = fmt or detect_format(path)
    if fmt == "kitti-object":
        return kitti_object(path, fps)
    if fmt == "kitti-tracking":
        return kitti_tracking(path, sequence, fps)
    if fmt == "kitti-raw":
        return kitti_raw(path, fps)
    if fmt == "rosbag":
        return BagFrames(path, topic)
    if fmt == "rams":
        return RamsFrames(sorted(path.glob("*.mcap")) if path.is_dir() else [path])
    raise SourceError(f"--format {fmt}: expected one of {', '.join(FORMATS)}")


@dataclass
class ReplaySummary:
    frames: int
    skipped: int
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
    """Create the folder ``out`` needs before any work, so a bad ``--out`` fails in a second,
    not after the whole replay; an existing file is replaced only when asked (``overwrite``)."""
    if _writes_one_file(out) and (out.exists() or out.is_symlink()) and not overwrite:
        raise OutputError(f"{out}: exists; choose another --out or pass --overwrite to replace it")
    folder = out.parent if _writes_one_file(out) else out
    existing = next(p for p in (folder, *folder.parents) if p.exists() or p == p.parent)
    if not existing.is_dir():
        raise OutputError(f"{existing}: exists and is not a directory (--out {out})")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        raise OutputError(f"{out}: cannot create: {exc.strerror or exc}") from None


def _source_name(frames: Iterable[ReplayFrame]) -> str:
    """The input's path when the frame source knows it (for the run description)."""
    for attr in ("source", "path", "paths"):
        value = getattr(frames, attr, None)
        if value:
            return str(value[0] if isinstance(value, (list, tuple)) else value)
    return type(frames).__name__


def _output_recorder(cfg: Config, out: Path, header) -> tuple[Recorder, Optional[Path]]:
    """A Recorder writing into ``out`` (a directory) or a scratch dir renamed to ``out`` (a file)."""
    if _writes_one_file(out):
        scratch = Path(tempfile.mkdtemp(prefix=".rams-replay-", dir=out.parent))
        rcfg = replace(cfg.recording, dir=str(scratch), max_file_bytes=2**62, max_file_s=1e12,
                       budget_bytes=0, min_free_bytes=0, max_age_days=0.0, keep_vru_days=0.0)
        return Recorder(rcfg, header=header), scratch
    # --out is not the appliance's directory: retention never deletes anything there
    rcfg = replace(cfg.recording, dir=str(out), budget_bytes=0, min_free_bytes=0, max_age_days=0.0, keep_vru_days=0.0)
    return Recorder(rcfg, header=header), None


def replay(frames: Iterable[ReplayFrame], cfg: Config, *, out: Path, policy: Optional[str] = None,
           pressure: str = "profile:moderate", r_idle: float = 0.05,
           max_frames: Optional[int] = None, library: Optional[ModelLibrary] = None,
           progress: Optional[bool] = None, overwrite: bool = False) -> ReplaySummary:
    """Run every frame through the controller; write the daemon's MCAP layout to ``out``."""
    prepare_output(out, overwrite)
    live = pressure == "live"
    monitor = None
    if live:
        sampler = PressureSampler(cfg.monitor)
        cal = calib.resolve(cfg.calibration, sampler.sample, cfg.monitor.hz)
        source = monitor = PressureMonitor(sampler, cfg.monitor.hz)
    else:
        source = make_pressure(pressure, r_idle, cfg.monitor.w_c)
        recorded = source.calibration if isinstance(source, TracePressure) else None
        if recorded:
            cal = calib.Calibration.from_dict({k: v for k, v in recorded.items() if k != "schema_version"})
        else:
            lo, hi = calib.thresholds(r_idle, cfg.calibration.delta_low, cfg.calibration.delta_high)
            cal = calib.Calibration(r_idle, lo, hi, 0, 0.0, r_idle, r_idle, "replay", time.time(),
                                    (), "replay")
    pol = policy_from_config(cfg.policy, cal.theta_low, cal.theta_high, name=policy)
    eff_cfg = replace(cfg, policy=replace(cfg.policy, name=pol.name))
    run = new_run("replay", pressure=pressure, policy=eff_cfg.policy, source=_source_name(frames))
    header = lambda: {schemas.CALIBRATION: cal.to_dict(),  # noqa: E731
                      schemas.CONFIG: {"config": eff_cfg.to_dict(), "run": run}}
    lib = library or ModelLibrary.from_config(cfg)
    rec, scratch = _output_recorder(cfg, out, header)
    now = [0.0]
    probe, deadline = guards_from_config(cfg.policy, cal.theta_high)
    ctl = Controller(lib.infer, pol, source, stall_after_s=cfg.monitor.stall_tolerance / cfg.monitor.hz,
                     clock=time.monotonic if live else (lambda: now[0]), on_switch=rec.tier_switch,
                     probe=probe, deadline=deadline)
    if monitor is not None:
        monitor.on_sample = rec.pressure
    show = sys.stderr.isatty() if progress is None else progress
    start = time.monotonic()
    base_ns = time.time_ns()
    n = gt_frames = 0
    last_seq = None
    rec.open()
    if rec.degraded:
        discard_scratch(scratch, rec.close(), 0, out)
        raise OutputError(f"{out}: cannot write the recording: {rec.degraded}")
    if monitor is not None:
        monitor.start()
    finished = False
    try:
        for frame in frames:
            if max_frames is not None and n >= max_frames:
                break
            n += 1
            if live:
                t = time.monotonic()
            else:
                t = now[0] = frame.t
                source.at(t)
                sample = source.latest()
                if sample is not None and sample.seq != last_seq:
                    last_seq = sample.seq
                    rec.pressure(sample)
            capture_ns = base_ns + int(frame.t * 1e9)
            if frame.gt is not None:
                gt_frames += 1
                rec.write(schemas.GROUND_TRUTH, {"seq": n, "source": frame.source, "name": frame.name,
                                                 "objects": [o.to_dict() for o in frame.gt]},
                          log_time_ns=capture_ns)
            step = ctl.step(frame.image, t=t, frame_seq=n)
            rec.inference(step, source=frame.source, capture_ns=capture_ns)
            if show and n % 5 == 0:
                el = time.monotonic() - start
                print(f"\r{n} frames  {n / el:5.1f} frames/s  tier {step.tier.name:<6}",
                      end="", file=sys.stderr, flush=True)
        finished = True
    finally:
        if monitor is not None:
            monitor.stop()
        if show:
            print(file=sys.stderr)
        final = rec.close()
        if not finished:
            discard_scratch(scratch, final, n, out)
    outputs = sorted(Path(rec.dir).glob("rams-*.mcap"))
    if scratch is not None:
        if final is not None:
            try:
                os.replace(final, out)
            except OSError as exc:  # keep the scratch folder: it holds the only copy
                raise OutputError(f"{out}: cannot write: {exc.strerror or exc}; the replay is in {final}") from None
        shutil.rmtree(scratch, ignore_errors=True)
        outputs = [out]
    if rec.stats.dropped:
        raise OutputError(f"{out}: {rec.stats.dropped} messages of {n} frames could not be written "
                          f"({rec.degraded or 'write error'}); what was written is in {', '.join(map(str, outputs))}")
    return ReplaySummary(n, getattr(frames, "skipped", 0), time.monotonic() - start,
                         {t.name: c for t, c in sorted(ctl.tier_counts.items())}, ctl.switches,
                         ctl.stalls, outputs, pol.name, pressure, gt_frames)


def format_summary(s: ReplaySummary) -> str:
    mix = ", ".join(f"{k} {v} ({v / s.frames:.0%})" for k, v in s.tier_counts.items()) if s.frames else "-"
    return "\n".join([
        f"replayed:  {s.frames} frames in {s.seconds:.1f} s ({s.frames / s.seconds if s.seconds else 0:.1f} frames/s),"
        f" {s.skipped} unreadable skipped, {s.gt_frames} with ground truth",
        f"policy:    {s.policy}   pressure {s.pressure}",
        f"tiers:     {mix}; switches {s.switches}, stalls {s.stalls}",
        f"output:    {', '.join(map(str, s.outputs))}",
    ])
