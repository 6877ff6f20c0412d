"""One flipped bit: messages lost by recovery, and flips the readers of closed recordings pass on unnoticed.

    .venv/bin/python benchmarks/bench_damage.py [--flips 175] [--seed 1] [--closed-flips 120]

Recovery: records one file with the real Recorder (small chunks, so there are
many), cuts it where a crash would have left it (before DataEnd), then for each
seed flips one random bit, runs ``recover_file`` and compares the recovered
messages with the original ones. Prints the mean and worst share of messages
lost and how often the loss exceeded the chunk the flip hit (the target: never).

Closed recordings: flips one random bit of a closed recording (tests/damage_data.py:
frames, images, ground truth, pressure) and asks each reader whether it saw
damage: ``rams info`` (health), the report (damage or truncation), replay of
the recorded frames, a pressure trace and ``rams export``. A reader that
refuses the file counts as having seen it. Prints the flips each reader passed
on as healthy (the target: none).

Runs against whichever ``rams_daemon`` is importable, so the same script
measures before (main) and after a change.
"""

from __future__ import annotations

import argparse
import io
import random
import statistics
import struct
import sys
import tempfile
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk

from rams_daemon.config import RecordingConfig
from rams_daemon.logsetup import configure
from rams_daemon.recording import Recorder, messages, recover_file

_CHUNK = 0x06


def make_leftover(directory: Path, n: int) -> bytes:
    """A closed recording cut just before its DataEnd record: what a crash leaves."""
    header = {messages.CONFIG: {"config": {"policy": {"name": "safety2"}}}}
    rec = Recorder(RecordingConfig(dir=str(directory)), header=lambda: dict(header), chunk_size=2048).open()
    for i in range(1, n + 1):
        rec.write(
            messages.EVENTS, {"kind": "tick", "t": i * 0.1, "detail": {"i": i, "pad": "x" * (i % 97)}}, log_time_ns=i
        )
        if i % 3 == 0:
            rec.write(
                messages.PRESSURE,
                {
                    "seq": i,
                    "t": i * 0.1,
                    "R": 0.3,
                    "c": 0.4,
                    "m": 0.3,
                    "T": None,
                    "b": None,
                    "available": ["cpu"],
                    "cpu_source": "system",
                },
                log_time_ns=i,
            )
    data = rec.close().read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20 + 9)[0]
    return data[: summary_start - 13]  # DataEnd: opcode, length, crc


def chunk_map(data: bytes) -> list[tuple[int, int, set]]:
    """(start, end, message keys) of every chunk record of an undamaged file."""
    topics: dict[int, str] = {}
    out = []
    pos = 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if op == _CHUNK:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9 : end])))
            keys = set()
            for r in breakup_chunk(chunk):
                if isinstance(r, Channel):
                    topics[r.id] = r.topic
                elif isinstance(r, Message):
                    keys.add((topics[r.channel_id], r.log_time, r.data))
            out.append((pos, end, keys))
        pos = end
    return out


def recovered_keys(path: Path) -> set:
    with open(path, "rb") as fh:
        return {(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()}


def closed_flips(tmp: Path, flips: int, seed: int) -> None:
    """Per reader, the flips of a closed recording it reported as healthy."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from damage_data import flipped, write_recording

    from rams_daemon.errors import RamsError
    from rams_daemon.recording.info import read_info
    from rams_daemon.replay.bags import RamsFrames
    from rams_daemon.replay.pressure import TracePressure
    from rams_daemon.report import read_runs
    from rams_daemon.ros2.export import export_ros2

    def replay(p: Path) -> bool:
        frames = RamsFrames([p])
        list(frames)
        return bool(getattr(frames, "damage", None))

    readers = {
        "info": lambda p, _o: read_info(p).health == "damaged",
        "report": lambda p, _o: bool(getattr(f := read_runs([p])[1][0], "damage", None) or f.truncated),
        "replay": lambda p, _o: replay(p),
        "trace": lambda p, _o: bool(getattr(TracePressure(p, clock=lambda: 0.0), "damage", None)),
        "export": lambda p, o: bool(export_ros2([p], o).damaged),
    }
    image = Path(__file__).resolve().parent.parent.parent / "shared/data/kitti_object/training/image_2/000000.png"
    good = write_recording(tmp / "closed", image)
    size = good.stat().st_size
    rng = random.Random(seed)
    silent = dict.fromkeys(readers, 0)
    for k in range(flips):
        path = flipped(good, tmp / f"closed-{k}.mcap", rng.randrange(size), rng.randrange(8))
        for name, saw in readers.items():
            try:
                seen = saw(path, tmp / f"bag-{k}-{name}")
            except RamsError:  # refused: the damage was seen
                seen = True
            silent[name] += not seen
        path.unlink()
    print(f"closed recording of {size} bytes; {flips} single-bit flips (seed {seed}); passed on as healthy:")
    print("  " + ", ".join(f"{name} {n} of {flips}" for name, n in silent.items()))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--flips", type=int, default=175)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--messages", type=int, default=400)
    ap.add_argument("--closed-flips", type=int, default=120)
    args = ap.parse_args()
    configure("error")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        good = make_leftover(tmp / "src", args.messages)
        chunks = chunk_map(good)
        every = set().union(*(k for _, _, k in chunks))
        rng = random.Random(args.seed)
        lost_pct, over_bound = [], 0
        for k in range(args.flips):
            pos, bit = rng.randrange(len(good)), rng.randrange(8)
            bad = bytearray(good)
            bad[pos] ^= 1 << bit
            leftover = tmp / f"rams-flip-{k:04d}.mcap.active"
            leftover.write_bytes(bytes(bad))
            try:
                rep = recover_file(leftover)
                got = recovered_keys(rep.output) if rep.output else set()
            except Exception:  # noqa: BLE001 - a crash or refusal counts as losing everything
                got = set()
            lost = every - got
            hit = next((keys for start, end, keys in chunks if start <= pos < end), set())
            over_bound += not lost <= hit
            lost_pct.append(100.0 * len(lost) / len(every))
            for p in tmp.glob("rams-flip-*"):
                p.unlink()
    print(
        f"{len(every)} messages in {len(chunks)} chunks, {len(good)} bytes; {args.flips} single-bit flips "
        f"(seed {args.seed})"
    )
    print(
        f"messages lost: mean {statistics.mean(lost_pct):.1f} %, median {statistics.median(lost_pct):.1f} %, "
        f"max {max(lost_pct):.1f} %; loss beyond the chunk hit in {over_bound} of {args.flips} flips"
    )
    if args.closed_flips:
        with tempfile.TemporaryDirectory() as d:
            closed_flips(Path(d), args.closed_flips, args.seed)


if __name__ == "__main__":
    main()
