"""`rams models quantize`: a real INT8 QDQ tier from the dev model, calibrated on KITTI frames."""

import shutil
import subprocess

import cv2
import pytest

from assets import RAMS, asset, dev_models

from rams_daemon import ModelError, ModelLibrary, Tier
from rams_daemon.quantize import calibration_images, decode_tail, quantize

onnx = pytest.importorskip("onnx")


@pytest.fixture(scope="module")
def int8_nano(tmp_path_factory):
    calib = tmp_path_factory.mktemp("calib")
    for p in sorted(asset("data", "kitti_object", "training", "image_2").glob("*.png"))[:8]:
        shutil.copy(p, calib)
    out = tmp_path_factory.mktemp("int8") / "nano-int8.onnx"
    proc = subprocess.run(
        RAMS + ["models", "quantize", str(dev_models()[Tier.NANO][0]), "--calib", str(calib), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    return out, calib


@pytest.mark.slow
def test_int8_model_keeps_the_contract_and_is_quantised(int8_nano):
    out, _ = int8_nano
    fp32 = onnx.load(str(dev_models()[Tier.NANO][0]))
    q = onnx.load(str(out))
    meta = {p.key: p.value for p in q.metadata_props}
    assert meta["names"] == {p.key: p.value for p in fp32.metadata_props}["names"]
    assert "int8 static QDQ" in meta["rams_quantization"]
    assert [i.name for i in q.graph.input] == [i.name for i in fp32.graph.input]
    assert [o.name for o in q.graph.output] == [o.name for o in fp32.graph.output]
    ops = [n.op_type for n in q.graph.node]
    assert ops.count("QuantizeLinear") > 50 and ops.count("DequantizeLinear") > 50
    init = {t.name: t for t in q.graph.initializer}
    per_channel = [
        n
        for n in q.graph.node
        if n.op_type == "DequantizeLinear"
        and init.get(n.input[0]) is not None
        and init[n.input[0]].data_type == onnx.TensorProto.INT8
        and len(init[n.input[0]].dims) == 4
        and any(a.name == "axis" for a in n.attribute)
        and len(init[n.input[1]].dims) == 1
    ]
    assert len(per_channel) >= 50  # the convolution weights, one scale per output channel


@pytest.mark.slow
def test_int8_tier_loads_and_detects_the_bus_scene(int8_nano):
    out, _ = int8_nano
    lib = ModelLibrary.from_paths({Tier.NANO: (str(out), 320)})
    labels = [d.label for d in lib.infer(Tier.NANO, cv2.imread(str(asset("media", "bus.jpg")))).detections]
    assert "bus" in labels and labels.count("person") >= 3


@pytest.mark.slow
def test_existing_output_is_kept_unless_forced(int8_nano):
    out, calib = int8_nano
    before = out.read_bytes()
    with pytest.raises(ModelError, match="exists; pass --force"):
        quantize(dev_models()[Tier.NANO][0], calib, out)
    assert out.read_bytes() == before


def test_bad_calibration_directory_is_named(tmp_path):
    model = dev_models()[Tier.NANO][0]
    with pytest.raises(ModelError, match="calibration directory not found: .*nowhere"):
        quantize(model, tmp_path / "nowhere", tmp_path / "o.onnx")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("x")
    proc = subprocess.run(
        RAMS
        + ["models", "quantize", str(model), "--calib", str(tmp_path / "empty"), "--out", str(tmp_path / "o.onnx")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 78 and "no calibration images" in proc.stderr and "empty" in proc.stderr
    assert not (tmp_path / "o.onnx").exists()


def test_unreadable_calibration_image_is_named(tmp_path):
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(ModelError, match="cannot be read: .*broken.png"):
        quantize(dev_models()[Tier.NANO][0], tmp_path, tmp_path / "o.onnx")
    assert not (tmp_path / "o.onnx").exists() and calibration_images(tmp_path) == [tmp_path / "broken.png"]


def test_decode_tail_is_the_float_decode_not_the_prediction_convolutions():
    graph = onnx.load(str(dev_models()[Tier.NANO][0])).graph
    tail = set(decode_tail(graph))
    kinds = {n.name: n.op_type for n in graph.node}
    assert {kinds[n] for n in tail} >= {"Softmax", "Concat", "Sigmoid", "Conv"}
    assert [n for n in tail if kinds[n] == "Conv"] == ["/model.22/dfl/conv/Conv"]
    assert graph.node[-1].name in tail and len(tail) < 40


def test_raspi_int8_overlay_is_the_raspi_overlay_with_int8_tiers():
    from assets import REPO

    from rams_daemon.config import load_config

    fp32 = load_config(REPO / "raspi" / "rams.toml")
    int8 = load_config(REPO / "raspi" / "rams-int8.toml")
    for tier, size in (("nano", 320), ("small", 416), ("medium", 640)):
        m = getattr(int8.models, tier)
        assert m.path.endswith(f"yolov8n-{size}-int8.onnx") and m.input_size == size
    assert int8.inference == fp32.inference and int8.monitor == fp32.monitor and int8.source == fp32.source
