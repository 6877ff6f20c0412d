"""Data loss: retention, recovery, damage, start-up, locking, failed opens, fsync."""

import io
import json
import os
import random
import stat
import struct
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from assets import RAMS, REPO

from rams_daemon.config import RecordingConfig
from rams_daemon.recording import Recorder, messages, recover_file, schemas
from rams_daemon.recording.retention import enforce_retention
from recording.test_writer import header, step

DAY = 86400.0


def rams_file(path, size=1000, age_s=0.0, library="rams-daemon", profile="rams"):
    """A small closed MCAP file with the given header, ``age_s`` old."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile=profile, library=library)
        w.add_attachment(0, 0, "pad", "application/octet-stream", b"x" * size)
        w.finish()
    t = time.time() - age_s
    os.utime(path, (t, t))
    return path


@pytest.fixture
def small_fs(tmp_path):
    """A real 3 MiB tmpfs (far below the 512 MiB default floor); needs root."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "fs"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if res.returncode:
        pytest.skip(f"cannot mount a tmpfs: {res.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def fill(directory, leave=0):
    """Fill the filesystem of ``directory`` until ``leave`` bytes or fewer are free."""
    with open(directory / "filler", "wb") as fh:
        try:
            while os.statvfs(directory).f_bavail * os.statvfs(directory).f_frsize > leave:
                fh.write(b"\0" * 4096)
                fh.flush()
        except OSError:
            pass


# ---------------------------------------------------------------- 1. retention
def test_retention_touches_only_old_rams_files_never_the_newest(tmp_path):
    old = [rams_file(tmp_path / f"rams-h-2026010{i}T000000000Z-0001.mcap", age_s=10 * DAY - i) for i in range(4)]
    recent = rams_file(tmp_path / "rams-h-20260110T000000000Z-0001.mcap", age_s=60)
    foreign = rams_file(tmp_path / "rams-other-tool.mcap", library="someone-else", age_s=20 * DAY)
    plain = tmp_path / "rams-notes.mcap"
    plain.write_bytes(b"x" * 5000)
    os.utime(plain, (0, 0))
    big = tmp_path / "elsewhere.bin"
    big.write_bytes(b"y" * 200_000)
    link = tmp_path / "rams-link.mcap"
    link.symlink_to(big)
    active = tmp_path / "rams-h-20260111T000000000Z-0002.mcap.active"
    active.write_bytes(b"z" * 1000)
    from rams_daemon.recording.retention import written_by_rams

    assert written_by_rams(old[0]) and not written_by_rams(foreign) and not written_by_rams(link)

    # a free-space floor no filesystem can meet: only the old RAMS files go, oldest first
    res = enforce_retention(tmp_path, 0, 1 << 62, protect_s=600, protect=active)
    assert [p for p, _ in res.deleted] == old
    assert res.floor_unreachable
    for p in (recent, foreign, plain, link, big, active):
        assert os.path.lexists(p)
    # the symlink counts as its own size, not its 200 kB target's
    assert res.total_bytes < 100_000
    # the newest closed file stays even when it is old
    os.utime(recent, (time.time() - DAY, time.time() - DAY))
    assert enforce_retention(tmp_path, 1, 1 << 62, protect_s=600).deleted == [] and recent.exists()


def test_retention_budget_spares_files_closed_within_protect_s(tmp_path):
    files = [
        rams_file(tmp_path / f"rams-h-0{i}.mcap", size=2000, age_s=age) for i, age in enumerate([3000, 2000, 500, 100])
    ]
    res = enforce_retention(tmp_path, budget_bytes=4000, min_free_bytes=0, protect_s=600)
    assert [p for p, _ in res.deleted] == files[:2]
    assert res.budget_unreachable and all(p.exists() for p in files[2:])


def test_small_filesystem_keeps_every_recent_recording(small_fs):
    # before: 5 of 5 files deleted right after closing, the final one included
    from structlog.testing import capture_logs

    with capture_logs() as logs:
        rec = Recorder(
            RecordingConfig(dir=str(small_fs), max_file_bytes=64 * 1024), header=header, chunk_size=4096
        ).open()
        i = 0
        while rec.stats.files_closed < 4:
            i += 1
            rec.inference(step(i), source="s", capture_ns=i)
        last = rec.close()
    assert rec.stats.deleted_files == 0 and last.exists()
    assert len(list(small_fs.glob("rams-*.mcap"))) == 5
    warned = [e for e in logs if e["event"].startswith("retention cannot reach its limits")]
    assert len(warned) == 1 and warned[0]["min_free_bytes"] == 512 * 2**20  # said once, not per file
    # once they are old, the floor frees space from them, never the newest
    t = time.time() - DAY
    for p in small_fs.glob("rams-*.mcap"):
        os.utime(p, (t, t))
    res = enforce_retention(small_fs, 0, 512 * 2**20, protect_s=600)
    assert len(res.deleted) == 4 and last.exists() and res.floor_unreachable


# ---------------------------------------------------------------- 2. recover keeps what it cannot replace
def make_active(directory, n=300, chunk_size=2048, name="rams-h-20260101T000000000Z-0001.mcap.active", scratch=None):
    """A crash leftover: a real recording (made in ``scratch``) cut before its DataEnd record."""
    src = (scratch or directory) / "src"
    rec = Recorder(RecordingConfig(dir=str(src)), header=header, chunk_size=chunk_size).open()
    for i in range(1, n):
        rec.inference(step(i), source="s", capture_ns=i)
    data = rec.close().read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20 + 9)[0]
    path = directory / name
    path.write_bytes(data[: summary_start - 13])
    return path


def read_keys(path):
    with open(path, "rb") as fh:
        return {(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()}


def test_read_error_is_an_error_and_the_original_stays(tmp_path):
    d = Path(tempfile.mkdtemp(prefix="rams-eacces-"))
    try:
        active = make_active(d)
        before = active.read_bytes()
        os.chmod(d, 0o777)
        os.chmod(active, 0)
        if os.geteuid() == 0:  # root reads anything: recover as nobody
            res = subprocess.run(
                [*RAMS, "recover", str(active)],
                capture_output=True,
                text=True,
                user="nobody",
                cwd="/",
            )
            assert res.returncode == 74, res.stderr
            assert "cannot read" in res.stderr and "Permission denied" in res.stderr
        else:
            from rams_daemon.errors import RecordingIOError

            with pytest.raises(RecordingIOError, match="Permission denied"):
                recover_file(active)
        os.chmod(active, 0o600)
        assert active.read_bytes() == before
        assert sorted(p.name for p in d.iterdir()) == sorted(["src", active.name])
    finally:
        subprocess.run(["rm", "-rf", str(d)], check=False)


def test_never_overwrites_an_existing_mcap(tmp_path):
    good = tmp_path / "rams-h-20260101T000000000Z-0001.mcap"
    rams_file(good, size=5000)
    before = good.read_bytes()
    empty = tmp_path / (good.name + ".active")
    empty.write_bytes(b"")
    rep = recover_file(empty)  # an empty leftover is deleted, nothing is written
    assert rep.output is None and rep.kept is None and not empty.exists()
    assert good.read_bytes() == before
    full = make_active(tmp_path, name=good.name + ".active")
    rep = recover_file(full)
    assert rep.output.name == "rams-h-20260101T000000000Z-0001-r1.mcap" and rep.messages == 301
    assert good.read_bytes() == before and not full.exists()


def old_format_active(path, n=200):
    """A leftover as the old writer made it: every channel only in the first chunk."""
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=1024, compression=CompressionType.ZSTD)
        w.start(profile="rams", library="rams-daemon")
        name, sch = schemas.SCHEMAS[messages.EVENTS]
        data = json.dumps(sch).encode()
        ch = w.register_channel(messages.EVENTS, "json", w.register_schema(name, "jsonschema", data))
        for i in range(n):
            w.add_message(
                ch, log_time=i, publish_time=i, data=json.dumps({"kind": "x", "t": i, "pad": "p" * 50}).encode()
            )
        w.flush()
    return chunk_map(path.read_bytes())


def test_orphaned_messages_keep_the_original_as_damaged(tmp_path):
    active = tmp_path / "rams-h-x-0001.mcap.active"
    chunks = old_format_active(active)
    data = bytearray(active.read_bytes())
    start, end, _ = chunks[0]
    data[(start + end) // 2] ^= 0x10  # the chunk that holds the only Channel record
    active.write_bytes(bytes(data))
    rep = recover_file(active)
    assert rep.kept == tmp_path / (active.name + ".damaged") and rep.kept.read_bytes() == bytes(data)
    assert rep.readable > rep.messages and not active.exists()
    assert "original kept as" in rep.describe()


# ---------------------------------------------------------------- 3. one flipped bit costs one chunk
def chunk_map(data):
    """(start, end, message keys) of every chunk of an undamaged file."""
    topics, out, pos = {}, [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if op == 0x06:
            keys = set()
            for r in breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9 : end])))):
                if isinstance(r, Channel):
                    topics[r.id] = r.topic
                elif isinstance(r, Message):
                    keys.add((topics[r.channel_id], r.log_time, r.data))
            out.append((pos, end, keys))
        pos = end
    return out


def test_single_bit_flips_lose_at_most_the_chunk_they_hit(tmp_path):
    good_path = make_active(tmp_path, n=400)
    good = good_path.read_bytes()
    good_path.unlink()
    chunks = chunk_map(good)
    every = set().union(*(k for _, _, k in chunks))
    assert len(chunks) > 20 and len(every) == 401
    rng = random.Random(12)
    first_start, first_end, _ = chunks[0]  # holds every schema: flips there must not orphan the rest
    positions = [rng.randrange(len(good)) for _ in range(110)] + [
        rng.randrange(first_start, first_end) for _ in range(10)
    ]
    lost_total = 0
    for k, pos in enumerate(positions):
        bad = bytearray(good)
        bad[pos] ^= 1 << rng.randrange(8)
        p = tmp_path / f"rams-flip-{k:03d}.mcap.active"
        p.write_bytes(bytes(bad))
        rep = recover_file(p)
        got = read_keys(rep.output) if rep.output else set()
        lost = every - got
        hit = next((keys for s, e, keys in chunks if s <= pos < e), set())
        assert lost <= hit, (k, pos, len(lost))
        assert got <= every  # nothing made up
        assert rep.kept is None and not p.exists()  # all it could read is in the output
        lost_total += len(lost)
        rep.output.unlink()
    assert lost_total < len(every) * len(positions) * 0.05


def test_schema_lost_with_the_first_chunk_is_restored(tmp_path):
    active = make_active(tmp_path)
    data = bytearray(active.read_bytes())
    start, end, keys = chunk_map(bytes(data))[0]
    data[end - 5] ^= 0x01
    active.write_bytes(bytes(data))
    rep = recover_file(active)
    assert rep.restored_schemas >= 1 and rep.messages == 301 - len(keys)
    with open(rep.output, "rb") as fh:
        summary = make_reader(fh).get_summary()
    names = {s.name: s.data for s in summary.schemas.values()}
    assert names["rams.Inference"] == json.dumps(schemas.SCHEMAS[messages.INFERENCE][1]).encode()


# ---------------------------------------------------------------- 17. FIFO and directory leftovers
def test_fifo_and_directory_leftovers_are_refused_not_hung(tmp_path):
    fifo = tmp_path / "rams-h-x-0001.mcap.active"
    os.mkfifo(fifo)
    folder = tmp_path / "rams-h-x-0002.mcap.active"
    folder.mkdir()
    res = subprocess.run([*RAMS, "recover", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 65
    assert "is a FIFO" in res.stderr and "is a directory" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [fifo.name, folder.name]  # no stray file
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


# ---------------------------------------------------------------- 4. start-up after a full disk
def test_prepare_dir_on_a_full_disk_skips_recovery_then_records_degraded(small_fs):
    from rams_daemon.recording import prepare_dir

    active = make_active(small_fs, n=600, chunk_size=256 * 1024, scratch=small_fs.parent)
    before = active.read_bytes()
    fill(small_fs)
    reports = prepare_dir(RecordingConfig(dir=str(small_fs)))  # before: ENOSPC traceback, .recovering left
    assert reports == []
    assert active.read_bytes() == before and not list(small_fs.glob("*.recovering"))
    rec = Recorder(RecordingConfig(dir=str(small_fs), retry_s=0.05), header=header).open()
    assert rec.degraded and not rec.inference(step(1), source="s", capture_ns=1)
    assert rec.close() is None and len(list(small_fs.glob("*.active"))) == 1  # no empty file left


def test_prepare_dir_runs_retention_before_recovery(small_fs):
    from rams_daemon.recording import prepare_dir

    old = [rams_file(small_fs / f"rams-h-0{i}.mcap", size=300_000, age_s=DAY * (3 - i)) for i in range(3)]
    active = make_active(small_fs, n=600, chunk_size=256 * 1024, scratch=small_fs.parent)
    fill(small_fs)
    reports = prepare_dir(RecordingConfig(dir=str(small_fs), min_free_bytes=700_000))
    (rep,) = reports
    assert rep.output.exists() and rep.messages == 601 and not active.exists()
    assert not old[0].exists() and old[-1].exists()  # the newest closed file always stays


def test_prepare_dir_logs_and_skips_what_it_cannot_recover(tmp_path):
    from rams_daemon.recording import prepare_dir

    os.mkfifo(tmp_path / "rams-h-x-0001.mcap.active")
    good = make_active(tmp_path, name="rams-h-x-0002.mcap.active")
    (rep,) = prepare_dir(RecordingConfig(dir=str(tmp_path)))
    assert rep.source == good and rep.messages == 301
    assert (tmp_path / "rams-h-x-0001.mcap.active").exists()


# ---------------------------------------------------------------- 5. the writer's directory lock
def test_recover_refuses_the_file_a_live_recorder_writes(tmp_path):
    from rams_daemon.errors import RecordingLocked

    rec = Recorder(RecordingConfig(dir=str(tmp_path), flush_interval_s=0.05), header=header).open()
    for i in range(1, 50):
        rec.inference(step(i), source="s", capture_ns=i)
    active = rec.active_path
    with pytest.raises(RecordingLocked, match="locked by a running RAMS recorder"):
        recover_file(active)
    res = subprocess.run([*RAMS, "recover", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 75 and "locked by a running RAMS recorder" in res.stderr
    with pytest.raises(RecordingLocked):
        Recorder(RecordingConfig(dir=str(tmp_path)), header=header).open(lock_wait_s=0)
    assert active.exists() and not list(tmp_path.glob("*.mcap"))
    for i in range(50, 100):
        assert rec.inference(step(i), source="s", capture_ns=i)
    final = rec.close()
    (n,) = [sum(1 for _ in make_reader(open(final, "rb")).iter_messages())]
    assert n == 101


# ---------------------------------------------------------------- 6. failed opens and empty leftovers
FULL_SCRIPT = textwrap.dedent("""
    import resource, signal, sys, time
    sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
    from recording.test_writer import step, header
    from rams_daemon.config import RecordingConfig
    from rams_daemon.recording import Recorder
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100))  # every open fails: a full disk
    rec = Recorder(RecordingConfig(dir={dir!r}, retry_s=0.01), header=header).open()
    end = time.monotonic() + 0.5
    i = 0
    while time.monotonic() < end:
        i += 1
        rec.inference(step(i), source="s", capture_ns=i)
        time.sleep(0.002)
    print(rec.stats.write_errors)
""")


def test_failed_opens_leave_no_empty_files(tmp_path):
    script = FULL_SCRIPT.format(repo=str(REPO), tests=str(REPO / "tests"), dir=str(tmp_path))
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert int(res.stdout.split()[-1]) >= 5  # it retried many times
    assert list(tmp_path.iterdir()) == []  # before: one empty .active per retry


def test_empty_leftovers_are_deleted_not_recovered(tmp_path):
    full = make_active(tmp_path).read_bytes()
    header_end = 8 + 9 + struct.unpack_from("<Q", full, 9)[0]
    cases = {"zero": b"", "magic": full[:5], "header": full[:header_end], "zeros": full[:header_end] + bytes(4096)}
    for name, data in cases.items():
        p = tmp_path / f"rams-{name}.mcap.active"
        p.write_bytes(data)
        rep = recover_file(p)
        assert rep.output is None and rep.kept is None and not p.exists(), name
    assert not list(tmp_path.glob("rams-*.mcap"))


def test_unreadable_nonempty_leftover_is_kept(tmp_path):
    p = tmp_path / "rams-junk.mcap.active"
    p.write_bytes(random.Random(3).randbytes(50_000))
    rep = recover_file(p)
    assert rep.output is None and rep.kept.read_bytes() == p.with_name(p.name + ".damaged").read_bytes()
    assert not list(tmp_path.glob("*.mcap"))


# ---------------------------------------------------------------- 7. fsync interval
def test_fsync_interval(tmp_path):
    rec = Recorder(
        RecordingConfig(dir=str(tmp_path / "a"), flush_interval_s=0.02, fsync_interval_s=0.05), header=header
    ).open()
    deadline = time.monotonic() + 30
    i = 0
    while rec.stats.fsyncs < 2 and time.monotonic() < deadline:
        i += 1
        rec.inference(step(i), source="s", capture_ns=i)
        time.sleep(0.005)
    rec.close()
    assert rec.stats.fsyncs >= 2
    rec = Recorder(
        RecordingConfig(dir=str(tmp_path / "b"), flush_interval_s=0.02, fsync_interval_s=3600), header=header
    ).open()
    for i in range(1, 40):
        rec.inference(step(i), source="s", capture_ns=i)
        time.sleep(0.005)
    assert rec.stats.fsyncs == 0
    rec.close()


def test_fsync_interval_is_validated():
    from rams_daemon.config import load_config
    from rams_daemon.errors import ConfigError

    assert load_config(None, []).recording.fsync_interval_s == 5.0
    with pytest.raises(ConfigError, match="fsync_interval_s"):
        load_config(None, ["recording.fsync_interval_s=-1"])


def test_replay_never_runs_retention_on_its_out_directory(tmp_path, library):
    from assets import asset, dev_overrides

    from rams_daemon import load_config
    from rams_daemon.replay import open_input, replay

    out = tmp_path / "out"
    out.mkdir()
    mine = [rams_file(out / f"rams-h-2026010{i}T000000000Z-0001.mcap", age_s=DAY * (5 - i)) for i in range(2)]
    # a floor no filesystem meets and a 1-byte budget: before, both files and the output were deleted
    cfg = load_config(
        "/dev/null",
        dev_overrides(tmp_path)
        + ["recording.min_free_bytes=4611686018427387904", "recording.budget_bytes=1", "recording.max_age_days=0.5"],
    )
    frames = open_input(asset("data", "kitti_object", "training"))
    summary = replay(frames, cfg, out=out, library=library, progress=False, max_frames=3)
    assert all(p.exists() for p in mine)
    (own,) = [p for p in summary.outputs if p not in mine]
    assert own.exists() and read_keys(own)


def test_daemon_starts_and_records_degraded_after_the_disk_filled(tmp_path, small_fs):
    from assets import asset, dev_sets

    active = make_active(small_fs, n=600, chunk_size=256 * 1024, scratch=tmp_path)
    before = active.read_bytes()
    fill(small_fs)
    args = RAMS + ["run", "--config", "/dev/null", "--record-dir", str(small_fs), "--max-frames", "3"]
    args += ["--source", f"file:{asset('media', 'vtest.avi')}", *dev_sets(tmp_path, 'logging.format="json"')]
    res = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]  # before: rc 1, ENOSPC traceback, .recovering left
    events = [json.loads(line).get("event") for line in res.stderr.splitlines() if line.startswith("{")]
    assert "leftover recording not recovered, it stays for later" in events
    assert "recording degraded" in events and "ready" in events
    assert active.read_bytes() == before and not list(small_fs.glob("*.recovering"))
