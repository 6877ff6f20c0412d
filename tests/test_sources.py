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
    cap = Capture(V4L2Source("/dev/video9", width=640, opener=opener), lossless=True,
                  initial_backoff_s=0.01, max_backoff_s=0.02, on_state=lambda s, d: states.append(s)).start()
    got = [cap.get(2.0) for _ in range(5)]
    cap.stop()
    assert all(f is not None and f.image.shape == (4, 6, 3) for f in got)
    assert [f.seq for f in got] == [1, 2, 3, 4, 5]
    assert states[:3] == ["reconnecting", "connected", "reconnecting"] and "connected" in states[3:]
    assert cap.read_errors >= 1 and cap.reconnects >= 3


def test_capture_gives_up_after_max_attempts():
    cap = Capture(V4L2Source("/dev/video9", opener=lambda d, a: FakeCap(0, opened=False)),
                  initial_backoff_s=0.01, max_attempts=3).start()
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
    src = GstSource("videotestsrc is-live=true num-buffers=3 pattern=red ! video/x-raw,width=64,height=48,framerate=30/1")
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
    src = open_source("v4l2:///dev/video-absent", SourceConfig(fallback_uris=[f"file:{tmp_path}/x.avi", f"file:{clip}"],
                                                               realtime=False))
    src.open()
    assert src.uri == f"file:{clip}" and src.read().shape == (576, 768, 3)
    src.close()
    bad = open_source("file:/nope1.avi", SourceConfig(fallback_uris=["file:/nope2.avi"]))
    with pytest.raises(SourceError, match="nope1.avi.*nope2.avi"):
        bad.open()
