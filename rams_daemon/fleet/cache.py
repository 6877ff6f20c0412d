"""Detection cache: every frame through every tier once, so policies can be tried without models.

One MCAP file (the format the rest of RAMS reads and writes, no new
dependency): a ``/rams/cache/header`` message describing the input and the
tiers, then one ``/rams/cache/frame`` message per frame holding its time, size,
ground truth and, per tier, the detections and the measured latency split.
JSON keeps floats exact (``repr`` round-trips), so a sweep over the cache sees
the very numbers a full replay would. The cache is read whole into memory:
a sweep visits every frame of every tier, so a columnar layout buys nothing.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict

import msgspec
import structlog
from mcap.writer import CompressionType, Writer

from ..errors import DataError, NoInputError, OutputError
from ..models import InferenceResult, Latency, ModelLibrary
from ..outputs import check_output_file
from ..recording import messages
from ..recording.read import RecordingReader
from ..tiers import Tier
from ..yolo import Detection

log = structlog.get_logger(__name__)

HEADER = "/rams/cache/header"
FRAME = "/rams/cache/frame"
SCHEMA_VERSION = 1
PROFILE = "rams-cache"  # the MCAP profile build_cache writes


class CacheError(DataError):
    """A detection cache that cannot be read (not one, damaged, or a newer layout)."""


@dataclass(frozen=True, slots=True)
class CachedFrame:
    """One frame of the cache: what each tier saw, ready to stand in for inference."""

    seq: int
    t: float
    source: str
    name: str
    frame_size: tuple[int, int]
    gt: list[dict] | None  # ground-truth objects as the recording stores them; None: no labels
    results: dict[Tier, InferenceResult]
    detections: dict[Tier, list[dict]]  # the same detections as the recording stores them


@dataclass
class DetectionCache:
    header: dict
    frames: list[CachedFrame]
    damage: list[str] = field(default_factory=list)  # damaged places skipped when it was read (by byte offset)

    @property
    def tiers(self) -> list[Tier]:
        return [Tier[name] for name in self.header["tiers"]]


def _result_dict(res: InferenceResult) -> dict:
    lat = res.latency_ms
    return {
        "latency_ms": {"pre": lat.pre, "infer": lat.infer, "post": lat.post},
        "frame_size": list(res.frame_size),
        "strips": res.strips,
        "detections": [d.to_dict() for d in res.detections],
    }


def build_cache(
    frames: Iterable,
    library: ModelLibrary,
    out: Path,
    *,
    input_name: str = "",
    overwrite: bool = False,
    max_frames: int | None = None,
    progress: bool = False,
) -> int:
    """Run every frame through every tier of ``library`` into ``out``; returns the frame count.

    Written to a scratch file renamed over ``out`` at the end: an interrupted
    run never leaves a cache that looks complete.
    """
    check_output_file(out, "--out", overwrite=overwrite)  # a directory, a file not to replace: before any frame
    try:
        fd, scratch = tempfile.mkstemp(prefix=".rams-cache-", suffix=".mcap", dir=out.parent)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create: {exc.strerror or exc}") from None
    tiers = library.tiers
    n = 0
    start = time.monotonic()
    try:
        with os.fdopen(fd, "wb") as fh:
            writer = Writer(fh, compression=CompressionType.ZSTD, enable_data_crcs=True)  # covers every record
            writer.start(profile="rams-cache", library="rams")
            schema = writer.register_schema("rams.cache", "jsonschema", b"{}")
            channels = {topic: writer.register_channel(topic, "json", schema) for topic in (HEADER, FRAME)}
            header = {
                "schema_version": SCHEMA_VERSION,
                "input": input_name,
                "tiers": {
                    t.name: {"path": library.models[t].cfg.path, "input_size": library.models[t].input_size}
                    for t in tiers
                },
                "inference": {
                    "conf_threshold": library.inference.conf_threshold,
                    "iou_threshold": library.inference.iou_threshold,
                    "max_detections": library.inference.max_detections,
                    "layout": library.inference.layout,
                    "fold_overlap": library.inference.fold_overlap,
                },
            }
            writer.add_message(channels[HEADER], 0, json.dumps(header).encode(), 0)
            for frame in frames:
                if max_frames is not None and n >= max_frames:
                    break
                n += 1
                rec = {
                    "seq": n,
                    "t": frame.t,
                    "source": frame.source,
                    "name": frame.name,
                    "frame_size": [frame.image.shape[1], frame.image.shape[0]],
                    "gt": None if frame.gt is None else [o.to_dict() for o in frame.gt],
                    "tiers": {t.name: _result_dict(library.infer(t, frame.image)) for t in tiers},
                }
                stamp = int(frame.t * 1e9)
                writer.add_message(channels[FRAME], stamp, json.dumps(rec).encode(), stamp)
                if progress and n % 5 == 0:
                    print(
                        f"\r{n} frames  {n / (time.monotonic() - start):5.1f} frames/s",
                        end="",
                        file=sys.stderr,
                        flush=True,
                    )
            writer.finish()
        if n == 0:
            raise NoInputError(f"{input_name or out}: no readable frames to cache")
        os.replace(scratch, out)
    except BaseException:
        Path(scratch).unlink(missing_ok=True)
        raise
    finally:
        if progress:
            print(file=sys.stderr)
    return n


def _frame(d: dict, tiers: list[Tier]) -> CachedFrame:
    results, detections = {}, {}
    size = tuple(d["frame_size"])
    for tier in tiers:
        r = d["tiers"][tier.name]
        lat = r["latency_ms"]
        dets = r["detections"]
        results[tier] = InferenceResult(
            tier,
            [Detection(x["label"], x["class_id"], x["conf"], tuple(x["box"])) for x in dets],
            Latency(lat["pre"], lat["infer"], lat["post"]),
            tuple(r["frame_size"]),
            r.get("strips", 1),  # caches made before the fold letterboxed every frame
        )
        detections[tier] = dets
    return CachedFrame(d["seq"], d["t"], d["source"], d["name"], size, d["gt"], results, detections)


class _CachedResultFields(TypedDict):
    latency_ms: messages.LatencyMsg
    frame_size: list[int]
    detections: list[messages.DetectionMsg]


class _CachedResult(_CachedResultFields, total=False):
    strips: int  # caches made before the fold lack it


class _CachedFrame(TypedDict):
    """A ``/rams/cache/frame`` message, typed as the recording layout types its parts (checked in C)."""

    seq: int
    t: float
    source: str
    name: str
    frame_size: list[int]
    gt: list[messages.GroundTruthObject] | None
    tiers: dict[str, _CachedResult]


_DECODERS = {HEADER: msgspec.json.Decoder(dict[str, Any]).decode, FRAME: msgspec.json.Decoder(_CachedFrame).decode}


def load_cache(path: Path) -> DetectionCache:
    """Read a whole cache; a file that is not one, or a record that does not decode, is a :class:`CacheError`.

    Read like a recording (recording/read.py): every chunk's CRC is checked and
    a damaged chunk is skipped, named in ``damage`` and in a warning; the cache
    then holds the frames of the chunks that verify.
    """
    try:
        if not path.is_file():
            raise NoInputError(f"{path}: no such file")
    except OSError as exc:  # EACCES on a parent
        raise NoInputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    header: dict | None = None
    frames: list[CachedFrame] = []
    try:
        reader = RecordingReader(path, profile=PROFILE, kind="a detection cache")
    except DataError as exc:
        raise CacheError(f"{exc} (make one with `rams cache`)") from None
    for topic, _t, d, error in reader.messages({HEADER, FRAME}, decoders=lambda ch, _s: _DECODERS.get(ch.topic)):
        if d is None:
            raise CacheError(f"{path}: not a readable detection cache ({error})")
        if topic == HEADER:
            header = d
            if header.get("schema_version") != SCHEMA_VERSION:
                raise CacheError(
                    f"{path}: cache schema {header.get('schema_version')}, "
                    f"this rams reads {SCHEMA_VERSION}; rebuild it with `rams cache`"
                )
            try:
                tiers = [Tier[name] for name in header["tiers"]]
            except (KeyError, TypeError) as exc:
                raise CacheError(f"{path}: not a readable detection cache (tiers: {exc})") from None
        elif header is None:
            raise CacheError(f"{path}: frame before the cache header")
        else:
            try:
                frames.append(_frame(d, tiers))
            except KeyError as exc:
                raise CacheError(f"{path}: not a readable detection cache (a frame lacks tier {exc})") from None
    damage = [str(x) for x in reader.damage] + ([reader.cut] if reader.cut else [])
    if damage:
        log.warning("detection cache damaged: its frames there are skipped", path=str(path), damage=damage)
    if header is None:
        raise CacheError(
            f"{path}: no {HEADER}: not a detection cache (make one with `rams cache`)"
            + (f"; {'; '.join(damage)}" if damage else "")
        )
    if not frames:
        raise CacheError(f"{path}: the cache holds no frames" + (f"; {'; '.join(damage)}" if damage else ""))
    return DetectionCache(header, frames, damage)
