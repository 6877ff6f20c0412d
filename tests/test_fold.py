"""The fold: wide frames cut into overlapping strips, stacked, and their boxes mapped back and mended."""

import cv2
import numpy as np
import pytest

from assets import asset, dev_models

from rams_daemon import ModelLibrary, Tier
from rams_daemon.boxes import iou
from rams_daemon.config import InferenceConfig
from rams_daemon.yolo import choose_strips, letterbox, postprocess, preprocess

OVERLAP = InferenceConfig().fold_overlap


@pytest.mark.parametrize(
    "size, strips",
    [
        ((640, 480), 1),  # 4:3
        ((768, 576), 1),  # the demo clip
        ((1280, 720), 1),  # 16:9
        ((1920, 1080), 1),
        ((1242, 375), 2),  # KITTI
        ((1224, 370), 2),
        ((3840, 400), 3),  # a stitched panorama
    ],
)
def test_auto_picks_the_strips_that_fill_the_input_best(size, strips):
    assert choose_strips(*size, "auto", OVERLAP) == strips
    assert choose_strips(*size, "letterbox", OVERLAP) == 1
    assert choose_strips(*size, "fold", OVERLAP) == max(2, strips)


def test_folded_geometry_stacks_overlapping_strips_inside_the_input():
    lb, nw, nh = letterbox(1242, 375, 640, 2, 0.10)
    assert lb.strips == 2 and lb.offsets == (0, 1242 - lb.strip_width)
    assert lb.offsets[0] + lb.strip_width - lb.offsets[1] == round(0.10 * 1242)  # the shared band
    assert nh == 2 * lb.strip_height <= 640 and nw <= 640
    assert lb.scale > 1.6 * letterbox(1242, 375, 640)[0].scale  # 0.85 against 0.52
    for size in (320, 416, 640):  # rounding never grows the stack past the input
        for strips in (2, 3):
            _, w, h = letterbox(1242, 125, size, strips, 0.10)
            assert w <= size and h <= size


def test_each_strip_lands_in_its_rows_of_the_input():
    frame = np.zeros((50, 400, 3), np.uint8)  # two 200x50 strips: a 200x100 stack, padded above and below
    frame[:, :200] = (255, 0, 0)  # left half blue (BGR), right half red
    frame[:, 200:] = (0, 0, 255)
    blob, lb = preprocess(frame, 128, strips=2, overlap=0.0)
    top, left, sh = int(lb.pad_y), int(lb.pad_x), lb.strip_height
    mid = 64
    assert top > 0 and left == 0
    assert blob[0, 2, top + sh // 2, mid] == pytest.approx(1.0)  # strip 0 (left, blue) on top
    assert blob[0, 0, top + sh + sh // 2, mid] == pytest.approx(1.0)  # strip 1 (right, red) below
    assert blob[0, :, 0, 0] == pytest.approx([114 / 255] * 3)


def test_a_box_goes_back_to_the_strip_its_centre_lies_in():
    lb, _, _ = letterbox(400, 100, 128, 2, 0.0)  # strips [0, 200) and [200, 400), 64 rows each
    out = np.zeros((1, 4 + 1, 2), np.float32)
    s, top = lb.scale, lb.pad_y
    out[0, :4, 0] = [lb.pad_x + 50 * s, top + 50 * s, 20 * s, 40 * s]  # strip 0, frame (40..60, 30..70)
    out[0, :4, 1] = [lb.pad_x + 50 * s, top + lb.strip_height + 50 * s, 20 * s, 40 * s]  # strip 1: x + 200
    out[0, 4] = 0.9
    boxes = sorted(d.box for d in postprocess(out, lb, ("a",)))
    assert boxes[0] == pytest.approx((40, 30, 60, 70), abs=0.5)
    assert boxes[1] == pytest.approx((240, 30, 260, 70), abs=0.5)


@pytest.fixture(scope="module")
def libraries():
    paths = {t: (str(p), s) for t, (p, s) in dev_models().items()}
    return {layout: ModelLibrary.from_paths(paths, InferenceConfig(layout=layout)) for layout in ("letterbox", "fold")}


# Unoccluded and partly occluded pedestrians of the dev frames: (frame, KITTI box)
PEOPLE = [
    ("000000", (712, 143, 810, 307)),
    ("000028", (147, 156, 205, 309)),
    ("000015", (1021, 133, 1101, 316)),
    ("000011", (883, 144, 937, 259)),
]
MARGIN = 12


def _image(name):
    return cv2.imread(str(asset("data", "kitti_object", "training", "image_2", f"{name}.png")))


def _canvas(background, name, box, centre_x, scale):
    """A 1242x375 canvas (a frame without people) with one real pedestrian pasted centred at ``centre_x``."""
    x1, y1, x2, y2 = box
    crop = _image(name)[y1 - MARGIN : y2 + MARGIN, x1 - MARGIN : x2 + MARGIN]
    crop = cv2.resize(crop, None, fx=scale, fy=scale) if scale != 1 else crop
    h, w = crop.shape[:2]
    canvas = background.copy()
    x, y = int(centre_x - w / 2), min(375 - h, max(0, int(y1 - MARGIN * scale)))
    canvas[y : y + h, x : x + w] = crop
    m = MARGIN * scale
    return canvas, (x + m, y + m, x + w - m, y + h - m)


def _unfolded_reference(library, canvas, where):
    """The person MEDIUM finds letterboxed on a 375x375 crop around it: 1.7x the full frame's scale."""
    x0 = int(np.clip((where[0] + where[2]) / 2 - 187, 0, canvas.shape[1] - 375))
    found = library.infer(Tier.MEDIUM, np.ascontiguousarray(canvas[:, x0 : x0 + 375])).detections
    boxes = [(d.box[0] + x0, d.box[1], d.box[2] + x0, d.box[3]) for d in found if d.label == "person"]
    return max(boxes, key=lambda b: iou(b, where))


@pytest.mark.slow
@pytest.mark.parametrize("name, box", PEOPLE, ids=[p[0] for p in PEOPLE])
def test_a_person_across_the_seam_is_found_once(libraries, name, box):
    background = cv2.resize(_image("000002"), (1242, 375))  # a street without people
    lb, _, _ = letterbox(1242, 375, 640, 2, OVERLAP)
    band = (lb.offsets[1], lb.offsets[0] + lb.strip_width)
    placements = {
        "inside the band": (sum(band) / 2, 1.0),
        "across the left strip's edge": (band[1], 1.0),
        "across the right strip's edge": (band[0], 1.0),
        "wider than the band": (sum(band) / 2, 1.8),
    }
    for where, (centre_x, scale) in placements.items():
        canvas, person = _canvas(background, name, box, centre_x, scale)
        reference = _unfolded_reference(libraries["letterbox"], canvas, person)
        for tier in Tier:
            result = libraries["fold"].infer(tier, canvas)
            assert result.strips == 2
            found = [d.box for d in result.detections if d.label == "person" and iou(d.box, person) > 0.2]
            assert len(found) == 1, f"{tier.name}, {where}: {len(found)} boxes {found}"
            if tier is Tier.MEDIUM:
                assert iou(found[0], reference) >= 0.8, f"{where}: {found[0]} vs {reference}"


def test_auto_on_the_demo_clip_is_the_letterbox_exactly(libraries):
    capture = cv2.VideoCapture(str(asset("media", "vtest.avi")))  # 768x576: one strip is the best fit
    auto = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()}, InferenceConfig())
    for _ in range(3):
        ok, image = capture.read()
        assert ok
        for tier in Tier:
            got, expected = auto.infer(tier, image), libraries["letterbox"].infer(tier, image)
            assert got.strips == 1 and got.detections == expected.detections


@pytest.mark.slow
def test_daemon_replay_and_cache_detect_the_same_on_folded_frames(tmp_path, library):
    """One frame, one layout: the same boxes whichever front door it came through."""
    import json

    from mcap.reader import make_reader

    from assets import dev_overrides

    from rams_daemon.daemon import Daemon, RunOptions, effective_config
    from rams_daemon.fleet.cache import build_cache, load_cache
    from rams_daemon.recording import messages
    from rams_daemon.replay import open_input, replay
    from rams_daemon.systemd import Notifier

    kitti = tmp_path / "kitti"
    (kitti / "image_2").mkdir(parents=True)
    (kitti / "label_2").mkdir()
    source = asset("data", "kitti_object", "training")
    for name in ("000000", "000011", "000015"):  # pedestrians, one of them near the seam
        (kitti / "image_2" / f"{name}.png").write_bytes((source / "image_2" / f"{name}.png").read_bytes())
        (kitti / "label_2" / f"{name}.txt").write_bytes((source / "label_2" / f"{name}.txt").read_bytes())

    def recorded(paths):
        out = []
        for path in paths:
            with open(path, "rb") as fh:
                out += [
                    json.loads(m.data) for _, ch, m in make_reader(fh).iter_messages() if ch.topic == messages.INFERENCE
                ]
        return [(m["strips"], m["detections"]) for m in sorted(out, key=lambda m: m["seq"])]

    overrides = dev_overrides(tmp_path) + ["source.realtime=false", 'calibration.mode="fixed"']
    opts = RunOptions("/dev/null", overrides, source=f"dir:{kitti / 'image_2'}", policy="fixed-medium", max_frames=3)
    daemon = Daemon(opts, effective_config(opts), Notifier(environ={}))
    daemon.start()
    try:
        daemon.run()
    finally:
        daemon.shutdown()
    from_daemon = recorded(sorted((tmp_path / "rec").glob("rams-*.mcap")))

    cfg = effective_config(opts)
    replay(open_input(kitti), cfg, out=tmp_path / "replay.mcap", policy="fixed-medium", library=library)
    from_replay = recorded([tmp_path / "replay.mcap"])

    build_cache(open_input(kitti), library, tmp_path / "cache.mcap")
    cached = load_cache(tmp_path / "cache.mcap")
    from_cache = [(f.results[Tier.MEDIUM].strips, f.detections[Tier.MEDIUM]) for f in cached.frames]

    assert [strips for strips, _ in from_daemon] == [2, 2, 2]
    assert from_daemon == from_replay == from_cache
    assert any(d["label"] == "person" for _, dets in from_daemon for d in dets)


def test_a_reused_folded_input_equals_a_fresh_one_across_geometry_changes():
    from rams_daemon.models import InputBuffer

    rng = np.random.default_rng(5)
    a = rng.integers(0, 255, (375, 1242, 3), np.uint8)
    b = rng.integers(0, 255, (370, 1224, 3), np.uint8)
    buffer = InputBuffer(320, "auto", OVERLAP)
    for frame in (a, a, b, b, a):  # new geometry, the same again (padding kept), and back
        buffer.fill(frame)
        fresh, lb = preprocess(frame, 320, strips=2, overlap=OVERLAP)
        assert buffer.strips == lb.strips == 2 and np.array_equal(buffer.blob, fresh)
