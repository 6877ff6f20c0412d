import cv2
import numpy as np
import pytest

from assets import asset, dev_models

from rams_daemon import ModelError, ModelLibrary, Tier
from rams_daemon.config import InferenceConfig, ModelConfig
from rams_daemon.models import choose_providers
from rams_daemon.yolo import COCO80, Letterbox, nms, parse_names, postprocess, preprocess


def iou(a, b):
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_letterbox_is_centred_with_pad_114():
    frame = np.zeros((100, 200, 3), np.uint8)
    frame[:, :, 0] = 255  # pure blue in BGR
    blob, lb = preprocess(frame, 64)
    assert blob.shape == (1, 3, 64, 64) and blob.dtype == np.float32
    assert (lb.scale, lb.pad_x, lb.pad_y) == (0.32, 0.0, 16.0)
    assert blob[0, :, 0, 0] == pytest.approx([114 / 255] * 3)  # padding row
    assert blob[0, 2, 32, 32] == pytest.approx(1.0) and blob[0, 0, 32, 32] == 0.0  # RGB order


def test_postprocess_maps_boxes_back_and_clips():
    lb = Letterbox(scale=0.5, pad_x=0.0, pad_y=10.0, width=100, height=60)
    out = np.zeros((1, 4 + 3, 3), np.float32)
    out[0, :4, 0] = [20, 30, 10, 20]  # cx, cy, w, h in input px
    out[0, 4 + 1, 0] = 0.9
    out[0, :4, 1] = [48, 38, 10, 20]  # overflows the frame on the right
    out[0, 4 + 2, 1] = 0.8
    out[0, 4, 2] = 0.1  # below the floor
    dets = postprocess(out, lb, ("a", "b", "c"), conf_threshold=0.25)
    assert [(d.label, d.class_id) for d in dets] == [("b", 1), ("c", 2)]
    assert dets[0].box == pytest.approx((30.0, 20.0, 50.0, 60.0))
    assert dets[1].box == pytest.approx((86.0, 36.0, 100.0, 60.0))


def test_nms_is_class_aware():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [0, 0, 10, 10], [50, 50, 60, 60]], np.float32)
    scores = np.array([0.9, 0.8, 0.7, 0.6], np.float32)
    classes = np.array([0, 0, 1, 0])
    assert nms(boxes, scores, classes, 0.45) == [0, 2, 3]


def test_names_from_metadata_else_coco():
    assert parse_names("{0: 'a', 1: 'b'}") == ("a", "b")
    assert parse_names(None) == COCO80 and parse_names("garbage(") == COCO80


@pytest.mark.parametrize("tier", list(Tier))
def test_bus_every_tier_finds_bus_and_three_persons(library, tier):
    frame = cv2.imread(str(asset("media", "bus.jpg")))
    res = library.infer(tier, frame)
    labels = [d.label for d in res.detections]
    assert "bus" in labels and labels.count("person") >= 3
    assert res.tier == tier and res.frame_size == (810, 1080)
    assert res.latency_ms.infer > 0 and res.latency_ms.total >= res.latency_ms.infer
    for d in res.detections:
        x1, y1, x2, y2 = d.box
        assert 0 <= x1 < x2 <= 810 and 0 <= y1 < y2 <= 1080


def test_kitti_000000_pedestrian_at_640(library):
    frame = cv2.imread(str(asset("data", "kitti_object", "training", "image_2", "000000.png")))
    label = asset("data", "kitti_object", "training", "label_2", "000000.txt").read_text().split()
    assert label[0] == "Pedestrian"
    gt = [float(v) for v in label[4:8]]
    persons = [d for d in library.infer(Tier.MEDIUM, frame).detections if d.label == "person"]
    assert max(iou(d.box, gt) for d in persons) >= 0.5


def test_missing_model_names_file_and_tier(tmp_path):
    models = {t: ModelConfig(path=str(p), input_size=s) for t, (p, s) in dev_models().items()}
    models[Tier.SMALL] = ModelConfig(path=str(tmp_path / "gone.onnx"), input_size=416)
    with pytest.raises(ModelError, match=r"tier SMALL: model file not found: .*gone.onnx"):
        ModelLibrary(models)


def test_corrupt_model_names_file_and_tier(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x00not an onnx model" * 10)
    with pytest.raises(ModelError, match=r"tier NANO: cannot load model .*bad.onnx"):
        ModelLibrary({Tier.NANO: ModelConfig(path=str(bad), input_size=320)})


def test_wrong_input_size_is_reported():
    path, _ = dev_models()[Tier.NANO]
    with pytest.raises(ModelError, match="models.nano.input_size is 640"):
        ModelLibrary({Tier.NANO: ModelConfig(path=str(path), input_size=640)})


def test_provider_selection():
    avail = ["CPUExecutionProvider"]
    assert choose_providers(Tier.NANO, ["CPUExecutionProvider"], [], avail) == ["CPUExecutionProvider"]
    assert choose_providers(
        Tier.NANO, ["TensorrtExecutionProvider", "CPUExecutionProvider"], ["CPUExecutionProvider"], avail
    ) == ["CPUExecutionProvider"]
    with pytest.raises(ModelError, match="TensorrtExecutionProvider not available.*fallback_providers"):
        choose_providers(Tier.MEDIUM, ["TensorrtExecutionProvider"], [], avail)


def test_missing_provider_is_a_startup_error():
    path, size = dev_models()[Tier.NANO]
    with pytest.raises(ModelError, match="tier NANO: execution provider"):
        ModelLibrary({Tier.NANO: ModelConfig(path=str(path), input_size=size, providers=["NoSuchExecutionProvider"])})


def test_session_options_from_config():
    path, size = dev_models()[Tier.NANO]
    lib = ModelLibrary(
        {Tier.NANO: ModelConfig(path=str(path), input_size=size)},
        InferenceConfig(intra_op_threads=1, conf_threshold=0.9),
    )
    frame = cv2.imread(str(asset("media", "bus.jpg")))
    assert all(d.conf >= 0.9 for d in lib.infer(Tier.NANO, frame).detections)


def test_reused_buffer_matches_a_fresh_one_and_refills_padding():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (375, 1242, 3), dtype=np.uint8)
    b = rng.integers(0, 255, (576, 768, 3), dtype=np.uint8)
    buf = np.empty((1, 3, 320, 320), np.float32)
    fresh_a, _ = preprocess(a, 320)
    assert np.array_equal(preprocess(a, 320, buf)[0], fresh_a)
    assert np.array_equal(preprocess(a, 320, buf, padded=True)[0], fresh_a)
    fresh_b, _ = preprocess(b, 320)
    assert np.array_equal(preprocess(b, 320, buf)[0], fresh_b)  # new geometry: padding rewritten
    ref = cv2.dnn.blobFromImage(
        cv2.copyMakeBorder(cv2.resize(b, (320, 240)), 40, 40, 0, 0, cv2.BORDER_CONSTANT, value=(114, 114, 114)),
        1 / 255.0,
        swapRB=True,
    )
    assert np.allclose(fresh_b, ref, atol=1e-6)


def test_library_tracks_buffer_geometry(library):
    small = cv2.imread(str(asset("media", "bus.jpg")))
    kitti = cv2.imread(str(asset("data", "kitti_object", "training", "image_2", "000000.png")))
    first = [d.label for d in library.infer(Tier.NANO, small).detections]
    library.infer(Tier.NANO, kitti)
    assert [d.label for d in library.infer(Tier.NANO, small).detections] == first
