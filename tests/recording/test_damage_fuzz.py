"""Seeded single-bit flips anywhere in a closed recording: every reader reports the damage, none passes it on.

The readers are the real ones, in-process: ``rams info`` (read_info), the
report (read_runs), replay of recorded frames (RamsFrames), replay and sweep
pressure traces (TracePressure) and ``rams export`` (export_ros2). What each
part of the file is reported as:

- inside a chunk: that chunk fails its CRC (or does not decompress) and is
  skipped, named by its byte offset; the other chunks are read;
- the chunk headers, message indexes and the file header past its profile: the
  data section's CRC (the recorder writes one), or the record no longer parses;
- the magic or the header's profile: the file is no longer a RAMS recording
  (refused, exit 65);
- the summary and footer: their CRC (or their structure) fails; every message
  is still read, no chunk is skipped.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path

import pytest
from damage_data import chunks, flipped, topic_counts, write_recording

from assets import asset

from rams_daemon.errors import DataError, SourceError
from rams_daemon.recording.info import read_info
from rams_daemon.replay.bags import RamsFrames
from rams_daemon.replay.pressure import PressureSpecError, TracePressure
from rams_daemon.report import read_runs
from rams_daemon.ros2.export import export_ros2

FLIPS = 120
SEED = 20261218


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return write_recording(
        tmp_path_factory.mktemp("intact"), asset("data", "kitti_object", "training", "image_2", "000000.png")
    )


def info_says(path, _tmp):
    try:
        return read_info(path).health == "damaged"
    except DataError:  # no longer a RAMS recording: refused
        return True


def report_says(path, _tmp):
    try:
        f = read_runs([path])[1][0]
    except DataError:
        return True
    return bool(getattr(f, "damage", None) or f.truncated)  # getattr: the same test runs on older code


def replay_says(path, _tmp):
    frames = RamsFrames([path])
    try:
        list(frames)
    except SourceError:  # nothing to replay: refused
        return True
    return bool(getattr(frames, "damage", None))


def trace_says(path, _tmp):
    try:
        return bool(getattr(TracePressure(path, clock=lambda: 0.0), "damage", None))
    except PressureSpecError:
        return True


def export_says(path, tmp):
    try:
        return bool(export_ros2([path], tmp).damaged)
    except DataError:
        return True


READERS = {"info": info_says, "report": report_says, "replay": replay_says, "trace": trace_says, "export": export_says}


def test_every_flipped_bit_is_reported_by_every_reader(recording, tmp_path):
    intact = topic_counts(recording)
    size = recording.stat().st_size
    spans = chunks(recording)
    (summary_start,) = struct.unpack_from("<Q", recording.read_bytes(), size - 8 - 20)  # the Footer's
    rng = random.Random(SEED)
    silent: list[str] = []
    in_chunk: list[tuple[Path, int]] = []
    in_summary: list[Path] = []
    for k in range(FLIPS):
        byte, bit = rng.randrange(size), rng.randrange(8)
        path = flipped(recording, tmp_path / f"f{k}.mcap", byte, bit)
        for name, says in READERS.items():
            if not says(path, tmp_path / f"bag-{k}-{name}"):
                silent.append(f"byte {byte} bit {bit}: {name}")
        chunk = next((o for o, n in spans if o + 9 + 40 <= byte < o + n), None)  # inside the chunk's data
        if chunk is not None:
            in_chunk.append((path, chunk))
        elif byte >= summary_start:
            in_summary.append(path)
    assert silent == [], f"{len(silent)} silent passes"  # before: most flips went unnoticed
    assert len(in_chunk) > FLIPS // 2 and in_summary

    from rams_daemon.recording.read import RecordingReader

    crc = 0
    for path, chunk in in_chunk:  # the chunk's own check catches it, names it, and the rest is read
        reader = RecordingReader(path)
        read = sum(1 for _ in reader.messages())
        assert [d.offset for d in reader.damage] == [chunk] and reader.damaged_chunks == 1, reader.damage
        assert reader.damage[0].reason.startswith("chunk") and 0 < read < sum(intact.values())
        crc += "CRC" in reader.damage[0].reason
    assert crc > 0
    for path in in_summary:  # no message is lost, no chunk skipped, and the file is damaged all the same
        info = read_info(path)
        assert info.health == "damaged" and info.damaged_chunks == 0 and info.messages == sum(intact.values())
