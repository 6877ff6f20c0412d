"""One damaged closed recording, every tool: they name the same damaged chunk and agree on what is readable.

A bit flipped inside one chunk of a recording written by the real Recorder
(frames with JPEG images, ground truth, pressure). ``rams info``, ``rams report``
and ``rams export`` run as commands; replay and ``rams cache`` (which reads the
recording's frames) run in-process with the dev models. What the chunk held is
counted with mcap's own reader on the intact file.
"""

from __future__ import annotations

import json
import subprocess
from io import BytesIO

import pytest
from damage_data import chunks, flipped, topic_counts, write_recording
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk

from assets import RAMS, asset, dev_overrides

from rams_daemon import load_config
from rams_daemon.fleet.cache import build_cache, load_cache
from rams_daemon.recording import messages
from rams_daemon.replay import open_input, replay


def held(path, offset, length) -> dict[str, int]:
    """Messages per topic in the chunk record at ``offset`` of an intact file, by mcap's reader."""
    body = path.read_bytes()[offset + 9 : offset + length]
    records = breakup_chunk(Chunk.read(ReadDataStream(BytesIO(body))), validate_crc=True)
    topics = {r.id: r.topic for r in records if isinstance(r, Channel)}
    out: dict[str, int] = {}
    for r in records:
        if isinstance(r, Message):
            out[topics[r.channel_id]] = out.get(topics[r.channel_id], 0) + 1
    return out


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("damaged")
    intact = write_recording(tmp / "intact", asset("data", "kitti_object", "training", "image_2", "000000.png"))
    spans = chunks(intact)
    at, length = next(
        (o, n) for o, n in spans[len(spans) // 2 :] if {messages.INFERENCE, messages.IMAGE} <= held(intact, o, n).keys()
    )
    path = flipped(intact, tmp / intact.name, at + length // 2, 2)
    lost = held(intact, at, length)
    readable = {t: n - lost.get(t, 0) for t, n in topic_counts(intact).items()}
    return path, at, readable


def run(*args):
    return subprocess.run([*RAMS, *map(str, args)], capture_output=True, text=True, timeout=300)


def test_info_report_and_export_name_the_chunk_and_count_what_is_readable(damaged, tmp_path):
    path, at, readable = damaged
    res = run("info", path, "--json")
    assert res.returncode == 65, res.stderr  # before: health closed, exit 0
    info = json.loads(res.stdout)
    assert info["health"] == "damaged" and info["damaged_chunks"] == 1
    (where,) = info["damage"]
    assert where.startswith("chunk ") and where.endswith(f" at byte {at}")
    assert info["topics"] == readable and info["frames"] == readable[messages.INFERENCE]

    res = run("report", path, "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    (f,) = report["files"]
    assert f["damaged_chunks"] == 1 and f["damage"] == info["damage"]  # before: 0 bad records
    assert report["runs"][0]["N"] == readable[messages.INFERENCE] and report["runs"][0]["gt_frames"] > 0
    assert f"{path}: 1 damaged chunk(s) skipped" in res.stderr

    bag = tmp_path / "bag"
    res = run("export", path, "--ros2", bag)
    assert res.returncode == 0, res.stderr
    assert "1 damaged chunk(s) skipped" in res.stdout and f"byte {at}" in res.stderr
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as r:
        per_topic: dict[str, int] = {}
        for conn, _t, _raw in r.messages():
            per_topic[conn.topic] = per_topic.get(conn.topic, 0) + 1
    assert per_topic["/rams/detections"] == per_topic["/rams/tier"] == readable[messages.INFERENCE]
    assert (
        per_topic[messages.IMAGE] == readable[messages.IMAGE]
        and per_topic[messages.PRESSURE] == readable[messages.PRESSURE]
    )


def test_replay_and_the_cache_read_the_same_frames(damaged, library, tmp_path):
    path, _at, readable = damaged
    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    frames = open_input(path)
    s = replay(frames, cfg, out=tmp_path / "r.mcap", policy="fixed-nano", library=library, progress=False)
    assert s.frames == readable[messages.IMAGE] and s.damaged_chunks == 1
    n = build_cache(open_input(path), library, tmp_path / "c.mcap")
    assert n == len(load_cache(tmp_path / "c.mcap").frames) == readable[messages.IMAGE]
