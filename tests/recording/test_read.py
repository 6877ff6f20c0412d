"""The one reader of recordings: topics, times, decoding through the codec, and what it does with damage."""

from __future__ import annotations

import pytest
from damage_data import START_NS, chunks, flipped, topic_counts, write_recording
from mcap.reader import make_reader

from assets import asset

from rams_daemon.config import RecordingConfig
from rams_daemon.errors import DataError
from rams_daemon.recording import Recorder, messages
from rams_daemon.recording.damage import RecordingDamaged
from rams_daemon.recording.read import RecordingReader


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return write_recording(
        tmp_path_factory.mktemp("rec"), asset("data", "kitti_object", "training", "image_2", "000000.png")
    )


def test_topics_and_times_filter_and_the_codec_decodes(recording):
    reader = RecordingReader(recording)
    got = list(reader.messages([messages.INFERENCE], start=START_NS + 500_000_000, stop=START_NS + 1_500_000_000))
    assert [r.data["seq"] for r in got] == list(range(5, 15))  # frames at 0.1 s steps, stop excluded
    assert all(r.topic == messages.INFERENCE and r.error is None for r in got)
    assert got[0].data["latency_ms"] == {"pre": 1.0, "infer": 25.0, "post": 0.5}
    assert reader.count == sum(topic_counts(recording).values()) and reader.closed and not reader.damage
    with open(recording, "rb") as fh:  # the same as mcap's reader, decoded
        mcap_seqs = [m.log_time for _s, c, m in make_reader(fh).iter_messages(topics=[messages.INFERENCE])]
    assert [r.log_time for r in RecordingReader(recording).messages({messages.INFERENCE})] == mcap_seqs
    (image,) = [r for r in RecordingReader(recording).messages({messages.IMAGE})][:1]
    assert image.data["data"][:2] == b"\xff\xd8"  # the JPEG's bytes (base64 in the file)


def test_a_record_off_the_layout_is_yielded_with_its_reason(tmp_path):
    rec = Recorder(RecordingConfig(dir=str(tmp_path)), header=dict).open()
    rec.write(messages.INFERENCE, {"seq": 1, "tier": "XYZ"})
    rec.write(messages.EVENTS, {"kind": "start", "t": 0.0})
    (bad, good) = RecordingReader(rec.close()).messages()
    assert bad.data is None and bad.error.startswith("/rams/inference:")
    assert good.error is None and good.data["kind"] == "start"


def test_damage_policies(recording, tmp_path):
    at, length = chunks(recording)[3]
    path = flipped(recording, tmp_path / "f.mcap", at + length - 5, 0)
    seen = []
    n = sum(1 for _ in RecordingReader(path).messages(on_damage=seen.append))
    assert [d.offset for d in seen] == [at] and seen[0].chunk and 0 < n < sum(topic_counts(recording).values())
    reader = RecordingReader(path)
    with pytest.raises(RecordingDamaged, match=f"at byte {at}") as exc:
        for _ in reader.messages(on_damage="raise"):
            pass
    assert 0 < exc.value.read < n  # every message before the damaged chunk, none after it


def test_a_flip_in_the_summary_loses_no_message_but_is_damage(recording, tmp_path):
    data = recording.read_bytes()
    path = flipped(recording, tmp_path / "s.mcap", len(data) - 200, 3)  # in the summary's chunk indexes
    reader = RecordingReader(path)
    assert sum(1 for _ in reader.messages()) == sum(topic_counts(recording).values())
    assert reader.damaged_chunks == 0 and "summary CRC mismatch" in str(reader.damage[0]) and not reader.closed


def test_a_flip_outside_any_chunk_fails_the_data_section_crc(recording, tmp_path):
    at, _ = chunks(recording)[2]
    path = flipped(recording, tmp_path / "h.mcap", at + 9 + 3, 1)  # the chunk's start time: no chunk CRC covers it
    reader = RecordingReader(path)
    assert sum(1 for _ in reader.messages()) == sum(topic_counts(recording).values())
    assert [str(d).split(" (")[0] for d in reader.damage] == ["data section CRC mismatch"]


def test_a_leftover_is_cut_not_damaged_and_a_foreign_file_is_refused(recording, tmp_path):
    data = recording.read_bytes()
    at, _ = chunks(recording)[5]
    (tmp_path / "x.mcap.active").write_bytes(data[: at + 100])
    reader = RecordingReader(tmp_path / "x.mcap.active")
    n = sum(1 for _ in reader.messages())
    assert n > 0 and not reader.damage and reader.cut.startswith("the file ends inside a record")
    (tmp_path / "y.mcap.active").write_bytes(data[:at])  # ends between records
    reader = RecordingReader(tmp_path / "y.mcap.active")
    assert sum(1 for _ in reader.messages()) == n  # the same chunks: the cut one held nothing whole
    assert reader.cut == "the file ends without its footer (not closed)" and not reader.damage
    (tmp_path / "z.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    with pytest.raises(DataError, match="not a RAMS recording"):
        RecordingReader(tmp_path / "z.mcap")
