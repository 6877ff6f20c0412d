import threading
import time

import numpy as np
import pytest

from assets import asset

from rams_daemon.errors import SourceError
from rams_daemon.sources import Capture, DirSource, FileSource, GstSource, V4L2Source, open_source
from rams_daemon.sources.gst import pipeline_description


class FakeCap:
    """Stands in for cv2.VideoCapture on a V4L2 device (none exists here)."""

    def __init__(self, frames, opened=True):
        self.frames, self.opened, self.props = frames, opened, {}

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.props[prop] = value

    def get(self, prop):
        return self.props.get(prop, 0)

    def read(self):
        if self.frames <= 0:
            return False, None
        self.frames -= 1
        return True, np.zeros((4, 6, 3), np.uint8)

    def release(self):
        pass


def test_v4l2_unplug_and_replug_through_capture():
    # open fails twice (device absent), then 3 frames, then the device vanishes, then 2 more
    script = [FakeCap(0, opened=False), FakeCap(0, opened=False), FakeCap(3), FakeCap(0, opened=False), FakeCap(2)]
    opened = []

    def opener(device, api):
        opened.append(device)
        return script.pop(0) if script else FakeCap(0, opened=False)

    states = []
    cap = Capture(
        V4L2Source("/dev/video9", width=640, opener=opener),
        lossless=True,
        initial_backoff_s=0.01,
        max_backoff_s=0.02,
        on_state=lambda s, d: states.append(s),
    ).start()
    got = [cap.get(2.0) for _ in range(5)]
    cap.stop()
    assert all(f is not None and f.image.shape == (4, 6, 3) for f in got)
    assert [f.seq for f in got] == [1, 2, 3, 4, 5]
    assert states[:3] == ["reconnecting", "connected", "reconnecting"] and "connected" in states[3:]
    assert cap.read_errors >= 1 and cap.reconnects >= 3


def test_capture_gives_up_after_max_attempts():
    cap = Capture(
        V4L2Source("/dev/video9", opener=lambda d, a: FakeCap(0, opened=False)), initial_backoff_s=0.01, max_attempts=3
    ).start()
    assert cap.ended.wait(2.0) and cap.state == "failed"
    assert cap.get(0.1) is None


def test_newest_frame_wins_and_drops_are_counted():
    src = DirSource(str(asset("data", "kitti_object", "training", "image_2")), fps=1000, realtime=False)
    cap = Capture(src, lossless=False).start()
    assert cap.ended.wait(30)
    last = cap.get(0.1)
    assert last.seq == 50 and cap.dropped == 49  # nobody consumed: only the newest is kept


def test_dir_source_skips_unreadable_images(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((5, 5, 3), np.uint8))
    (tmp_path / "b.png").write_bytes(b"not a png")
    cv2.imwrite(str(tmp_path / "c.png"), np.ones((5, 5, 3), np.uint8))
    src = DirSource(str(tmp_path), realtime=False)
    src.open()
    frames = [src.read(), src.read(), src.read()]
    assert frames[2] is None and src.skipped == 1 and frames[1][0, 0, 0] == 1


def test_missing_inputs_are_source_errors(tmp_path):
    with pytest.raises(SourceError, match="video file not found"):
        FileSource(str(tmp_path / "x.avi")).open()
    with pytest.raises(SourceError, match="image folder not found"):
        DirSource(str(tmp_path / "nope")).open()
    with pytest.raises(SourceError, match="no images"):
        DirSource(str(tmp_path)).open()
    with pytest.raises(SourceError, match="unsupported source"):
        open_source("http://camera")


def test_each_scheme_builds_its_source_and_the_source_says_whether_it_is_lossless(tmp_path):
    from rams_daemon.config import SOURCE_SCHEMES, SourceConfig
    from rams_daemon.sources import SCHEMES

    assert tuple(SCHEMES) == SOURCE_SCHEMES  # the validator and the registry know the same schemes
    paced, unpaced = SourceConfig(realtime=True), SourceConfig(realtime=False)
    video = f"file:{asset('media', 'vtest.avi')}"
    assert isinstance(open_source(video, paced), FileSource) and not open_source(video, paced).lossless
    assert open_source(video, unpaced).lossless  # an unpaced file: every frame is processed
    assert open_source(f"dir:{tmp_path}", unpaced).lossless and not open_source(f"dir:{tmp_path}", paced).lossless
    for live in ("v4l2:///dev/video0", "gst:videotestsrc ! appsink", "rtsp://cam/stream"):
        assert not open_source(live, unpaced).lossless  # a camera is never waited for
    rtsp = open_source("rtsp://cam/stream", paced)
    assert isinstance(rtsp, GstSource) and "uri=rtsp://cam/stream" in rtsp.uri
    assert Capture(open_source(video, unpaced)).lossless and not Capture(open_source(video, paced)).lossless


def test_file_source_paces_at_fps():
    src = FileSource(str(asset("media", "vtest.avi")), realtime=True, fps=50)
    src.open()
    t0 = time.monotonic()
    for _ in range(11):
        assert src.read() is not None
    assert time.monotonic() - t0 >= 0.19
    src.close()


def test_gst_description_appends_appsink():
    assert pipeline_description("videotestsrc") == "videotestsrc ! videoconvert ! appsink"
    assert pipeline_description("v ! appsink name=x") == "v ! appsink name=x"


def test_gst_reads_bgr_frames_and_reports_eos():
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    src = GstSource(
        "videotestsrc is-live=true num-buffers=3 pattern=red ! video/x-raw,width=64,height=48,framerate=30/1"
    )
    src.open()
    frames = [src.read() for _ in range(3)]
    assert all(f.shape == (48, 64, 3) for f in frames)
    b, g, r = frames[0][10, 10]
    assert r > 200 and g < 50 and b < 50  # red in BGR order
    assert src.read() is None  # EOS
    src.close()


def test_gst_errors_name_the_problem(tmp_path):
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    with pytest.raises(SourceError, match="does not parse"):
        GstSource("nosuchelement0 ! fakesink").open()
    src = GstSource(f"filesrc location={tmp_path / 'gone.avi'} ! decodebin")
    with pytest.raises(SourceError, match="failed to start|error"):
        src.open()
        src.read()


def test_fallback_source_uses_the_first_that_opens(tmp_path):
    from rams_daemon.config import SourceConfig

    clip = asset("media", "vtest.avi")
    src = open_source(
        "v4l2:///dev/video-absent",
        SourceConfig(fallback_uris=[f"file:{tmp_path}/x.avi", f"file:{clip}"], realtime=False),
    )
    src.open()
    assert src.uri == f"file:{clip}" and src.read().shape == (576, 768, 3)
    src.close()
    bad = open_source("file:/nope1.avi", SourceConfig(fallback_uris=["file:/nope2.avi"]))
    with pytest.raises(SourceError, match="nope1.avi.*nope2.avi"):
        bad.open()


# ---------------------------------------------------------------- faults: exceptions, busy loops, back-off


def huge_png(width=40000, height=40000) -> bytes:
    """A valid PNG whose header claims more pixels than OpenCV's CV_IO_MAX_IMAGE_PIXELS."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b"")


def test_dir_source_skips_an_image_the_decoder_raises_on(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((5, 5, 3), np.uint8))
    (tmp_path / "b.png").write_bytes(huge_png())  # cv2.imread raises cv2.error on this one
    cv2.imwrite(str(tmp_path / "c.png"), np.ones((5, 5, 3), np.uint8))
    cap = Capture(DirSource(str(tmp_path), realtime=False), lossless=True).start()
    frames = [cap.get(5.0), cap.get(5.0)]
    assert cap.ended.wait(5.0)
    assert [f.image[0, 0, 0] for f in frames] == [0, 1]
    assert cap.state == "ended" and cap.source.skipped == 1


class RaisingSource:
    """A source whose reads raise an arbitrary (non-SourceError) exception on chosen calls."""

    uri = "test:raising"
    finite = True
    lossless = False

    def __init__(self, n_frames, raise_on, open_raises=0):
        self.n_frames, self.raise_on, self.open_raises = n_frames, set(raise_on), open_raises
        self.reads = self.opens = 0

    def open(self):
        self.opens += 1
        if self.opens <= self.open_raises:
            raise OSError("device busy")
        self.reads = 0

    def read(self):
        self.reads += 1
        if self.reads in self.raise_on:
            raise RuntimeError(f"decoder bug on read {self.reads}")
        return None if self.reads > self.n_frames else np.full((2, 2, 3), self.reads, np.uint8)

    def close(self):
        pass


def test_capture_counts_any_exception_from_a_source_and_keeps_going():
    src = RaisingSource(5, raise_on={2, 4}, open_raises=1)
    cap = Capture(src, lossless=True, initial_backoff_s=0.01).start()
    got = []
    while (f := cap.get(5.0)) is not None:
        got.append(int(f.image[0, 0, 0]))
    assert got == [1, 3, 5]  # reads 2 and 4 raised: skipped, not the end of the source
    assert cap.state == "ended" and cap.read_errors == 2 and src.opens == 2


def test_capture_reports_failed_when_a_source_keeps_raising():
    src = RaisingSource(10**9, raise_on=range(1, 10**6))
    cap = Capture(src, initial_backoff_s=0.01, max_backoff_s=0.02, max_attempts=2).start()
    assert cap.ended.wait(10.0)
    assert cap.state == "failed"  # never "ended": the daemon must not exit 0


def test_dir_of_only_unreadable_images_is_a_failure_with_backoff_not_a_busy_loop(tmp_path):
    from structlog.testing import capture_logs

    for i in range(3):
        (tmp_path / f"{i}.png").write_bytes(b"not a png")
    (tmp_path / "3.png").write_bytes(huge_png())
    src = DirSource(str(tmp_path), loop=True, realtime=False)
    with capture_logs() as logs:
        cap = Capture(src, initial_backoff_s=0.01, max_backoff_s=0.04, max_attempts=4).start()
        assert cap.ended.wait(10.0), "a loop over unreadable images never returns"
    assert cap.state == "failed" and cap.get(0.1) is None
    assert src.skipped == 4 * 4  # one pass per attempt, then back-off
    skipped_lines = [e for e in logs if e["event"] == "unreadable image skipped"]
    assert 1 <= len(skipped_lines) < src.skipped  # rate-limited
    retries = [e["retry_in_s"] for e in logs if e["event"] == "source failed, retrying"]
    assert retries == [0.01, 0.02, 0.04]


def test_dir_without_loop_and_no_readable_image_fails_instead_of_ending(tmp_path):
    (tmp_path / "a.png").write_bytes(huge_png())
    cap = Capture(DirSource(str(tmp_path), realtime=False), initial_backoff_s=0.01, max_attempts=2).start()
    assert cap.ended.wait(10.0) and cap.state == "failed"


def test_log_throttle_counts_what_it_holds_back():
    from rams_daemon.logsetup import LogThrottle

    now = [0.0]
    t = LogThrottle(every_s=10.0, clock=lambda: now[0])
    assert t.allow() == 0
    assert [t.allow() for _ in range(5)] == [None] * 5
    now[0] = 10.0
    assert t.allow() == 5 and t.allow() is None


def gst_reconnect_delays(src, seconds, **kw):
    """Run a Capture over ``src`` for ``seconds``; the back-off delays it announced and the opens."""
    from structlog.testing import capture_logs

    states = []
    with capture_logs() as logs:
        cap = Capture(src, on_state=lambda s, d: states.append(s), **kw).start()
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            cap.get(0.1)
        cap.stop()
    return [e["retry_in_s"] for e in logs if e["event"] == "source failed, retrying"], states


def test_gst_pipeline_that_ends_reconnects_with_exponential_backoff():
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    src = GstSource("videotestsrc num-buffers=5 ! video/x-raw,width=32,height=24")
    delays, states = gst_reconnect_delays(src, 3.0, initial_backoff_s=0.1, max_backoff_s=0.4)
    assert delays[:4] == [0.1, 0.2, 0.4, 0.4]
    assert states.count("connected") <= 1 + 3.0 / 0.1  # before: 219 reopens in 2 s


def test_gst_backoff_resets_after_frames_flowed_for_a_while():
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    # 12 buffers at 30 fps live: each connection delivers frames for 0.4 s > healthy_after_s
    src = GstSource("videotestsrc is-live=true num-buffers=12 ! video/x-raw,width=32,height=24,framerate=30/1")
    delays, _ = gst_reconnect_delays(src, 2.5, initial_backoff_s=0.1, max_backoff_s=0.4, healthy_after_s=0.2)
    assert len(delays) >= 2 and set(delays) == {0.1}


def test_rtsp_closed_port_reconnects_with_exponential_backoff():
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    import socket

    with socket.socket() as s:  # a port on 127.0.0.1 nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    src = open_source(f"rtsp://127.0.0.1:{port}/stream")
    delays, _ = gst_reconnect_delays(src, 5.0, initial_backoff_s=0.2, max_backoff_s=0.8)
    assert delays[:3] == [0.2, 0.4, 0.8]


def release_fifo(path):
    """Let a reader blocked in open() of the FIFO ``path`` go (a writer opens and closes it)."""
    import os

    try:
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
    except OSError:  # ENXIO: nobody is waiting on it
        pass


def test_dir_source_skips_a_fifo_instead_of_blocking_on_it(tmp_path):
    import os

    import cv2
    from structlog.testing import capture_logs

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((5, 5, 3), np.uint8))
    os.mkfifo(tmp_path / "b.png")
    cv2.imwrite(str(tmp_path / "c.png"), np.ones((5, 5, 3), np.uint8))
    with capture_logs() as logs:
        cap = Capture(DirSource(str(tmp_path), realtime=False), lossless=True).start()
        try:
            frames = [cap.get(30.0), cap.get(30.0)]
            assert cap.ended.wait(30.0)
        finally:
            release_fifo(tmp_path / "b.png")
            cap.stop()
    assert [f.image[0, 0, 0] for f in frames if f is not None] == [0, 1]  # before: stuck opening b.png
    assert cap.state == "ended" and cap.source.skipped == 1
    (skip,) = [e for e in logs if e["event"] == "unreadable image skipped"]
    assert skip["path"].endswith("b.png") and skip["error"] == "is a FIFO, not a regular file"


def absurd_fps_video(path, frames=30):
    """A real MJPEG AVI written at 10 fps whose stream header then claims 1/2^31 fps
    (dwRate 1, dwScale 2^31): what OpenCV reports for it is 4.66e-10."""
    import struct

    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for i in range(frames):
        writer.write(np.full((48, 64, 3), i * 8, np.uint8))
    writer.release()
    data = bytearray(path.read_bytes())
    strh = data.index(b"strh")
    assert data[strh + 8 : strh + 12] == b"vids"
    struct.pack_into("<II", data, strh + 8 + 20, 2**31, 1)  # AVISTREAMHEADER dwScale, dwRate
    path.write_bytes(bytes(data))
    cap = cv2.VideoCapture(str(path))
    assert 0 < cap.get(cv2.CAP_PROP_FPS) < 1e-9  # the container really says so
    cap.release()
    return path


def test_video_with_an_absurd_frame_rate_is_read_at_the_decode_rate(tmp_path):
    from structlog.testing import capture_logs

    video = absurd_fps_video(tmp_path / "absurd.avi")
    with capture_logs() as logs:
        cap = Capture(FileSource(str(video), loop=True, realtime=True), lossless=False).start()
        try:
            got = [cap.get(30.0) for _ in range(5)]
        finally:
            cap.stop()
    assert all(f is not None for f in got)  # before: the second read slept for 68 years
    assert cap.source.frame_interval_s is None  # unknown: the stall watchdog uses its floor
    warnings = [e for e in logs if e["event"].startswith("video frame rate unknown or out of range")]
    assert len(warnings) == 1 and warnings[0]["fps"] < 1e-9  # once, though every loop reopens the file
    paced = FileSource(str(video), realtime=True, fps=20.0)  # source.fps paces it instead
    paced.open()
    assert paced.frame_interval_s == pytest.approx(0.05)
    paced.close()


class GatedSource:
    """A source whose reads wait on ``gate``: a driver read that hangs until released."""

    uri = "test:gated"
    finite = False
    lossless = False

    def __init__(self, frame_interval_s=None):
        self.frame_interval_s = frame_interval_s
        self.gate = threading.Event()
        self.reading = threading.Event()
        self.reads = 0

    def open(self):
        pass

    def read(self):
        self.reads += 1
        if self.reads > 1:
            self.reading.set()
            self.gate.wait()
        return np.full((2, 2, 3), self.reads % 256, np.uint8)

    def close(self):
        self.gate.set()


def test_capture_reports_a_read_that_never_returns_as_stalled():
    now = [100.0]
    states = []
    src = GatedSource(frame_interval_s=2.0)  # 10 intervals = 20 s, above the 5 s floor
    cap = Capture(src, on_state=lambda s, d: states.append((s, d)), clock=lambda: now[0]).start()
    try:
        assert cap.get(30.0) is not None and src.reading.wait(30.0)  # the second read hangs
        assert cap.stall_after_s() == 20.0
        now[0] += 19.9
        assert not cap.check_stall() and cap.state == "connected" and cap.errors == 0
        now[0] += 0.1
        assert cap.check_stall() and cap.state == "stalled"
        assert cap.check_stall() and cap.stalls == 1 and cap.errors == 1  # one stall, counted once
        assert cap.waiting() == "waiting for source test:gated (stalled: no frame for 20 s)"
        stalled = [d for s, d in states if s == "stalled"]
        assert stalled == [{"no_frame_s": 20.0, "stall_after_s": 20.0, "uri": "test:gated"}]
        src.gate.set()  # the read comes back: connected again
        assert cap.get(30.0) is not None
        assert [s for s, _ in states] == ["connected", "stalled", "connected"]
        assert cap.waiting() is None
    finally:
        src.gate.set()
        cap.stop()
    floor = Capture(GatedSource(frame_interval_s=0.01), stall_floor_s=5.0)
    assert floor.stall_after_s() == 5.0 and Capture(GatedSource()).stall_after_s() == 5.0
