"""A failed `rams replay --out RUN.mcap` leaves no hidden .rams-replay-* folder, and loses no replayed frame."""

from dataclasses import replace

import pytest
from mcap.reader import make_reader

from assets import asset, dev_overrides

from rams_daemon import load_config
from rams_daemon.errors import DataError
from rams_daemon.recording import messages
from rams_daemon.replay import open_input, replay


class BreaksAfter:
    """The real KITTI frames, then a malformed one (as a truncated bag raises mid-way)."""

    def __init__(self, n):
        self.frames, self.n = open_input(asset("data", "kitti_object", "training")), n

    def __iter__(self):
        for i, frame in enumerate(self.frames):
            if i == self.n:
                raise DataError("frame 3: malformed")
            yield frame


def inference_count(path):
    with open(path, "rb") as fh:
        return sum(ch.topic == messages.INFERENCE for _, ch, _ in make_reader(fh).iter_messages())


@pytest.mark.parametrize("good_frames", [0, 3])
def test_failed_replay_removes_its_scratch_folder(tmp_path, library, good_frames):
    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    out = tmp_path / "out" / "run.mcap"
    with pytest.raises(DataError):
        replay(BreaksAfter(good_frames), cfg, out=out, policy="fixed-nano", library=library, progress=False)
    left = sorted(p.name for p in out.parent.iterdir())
    assert not [n for n in left if n.startswith(".rams-replay-")], left  # before: the folder stayed
    assert not out.exists()
    if good_frames:  # the frames replayed before the error are a valid recording, moved into sight
        assert left == ["run.partial.mcap"] and inference_count(out.parent / "run.partial.mcap") == 3
    else:
        assert left == []


def test_a_partial_never_replaces_an_existing_file(tmp_path, library):
    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    out = tmp_path / "run.mcap"
    (tmp_path / "run.partial.mcap").write_bytes(b"the user's")
    with pytest.raises(DataError):
        replay(BreaksAfter(2), cfg, out=out, policy="fixed-nano", library=library, progress=False)
    assert (tmp_path / "run.partial.mcap").read_bytes() == b"the user's"
    (kept,) = tmp_path.glob(".rams-replay-*/rams-*.mcap")  # the only copy stays where it was
    assert inference_count(kept) == 2


class JumpsPastTheEnd:
    """The real KITTI frames, the last one timed 200 years after the first (a recording ends in 2106)."""

    def __init__(self, n):
        self.frames, self.n = open_input(asset("data", "kitti_object", "training")), n

    def __iter__(self):
        for i, frame in enumerate(self.frames):
            if i == self.n:
                yield replace(frame, t=200 * 365.25 * 86400.0)
                return
            yield frame


def test_a_frame_timed_beyond_what_a_recording_holds_ends_the_replay_with_a_partial(tmp_path, library):
    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    out = tmp_path / "out" / "run.mcap"
    with pytest.raises(DataError, match="beyond what a recording holds"):  # before: struct.error at close
        replay(JumpsPastTheEnd(3), cfg, out=out, policy="fixed-nano", library=library, progress=False)
    assert sorted(p.name for p in out.parent.iterdir()) == ["run.partial.mcap"]
    assert inference_count(out.parent / "run.partial.mcap") == 3
