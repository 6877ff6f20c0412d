"""INT8 tiers: static QDQ quantisation of a YOLOv8 ONNX model, calibrated on real frames.

Weights are quantised per output channel, activations per tensor from ranges
seen on the calibration frames (preprocessed exactly as the daemon does). The
decode tail after the last learned convolutions (DFL softmax, box arithmetic,
the concat of pixel coordinates with 0-1 class scores) stays in float: one
int8 scale cannot hold both ranges, and it is cheap. Inputs, outputs and the
``names`` metadata are those of the fp32 model, so the file is a drop-in tier.
Needs the ``onnx`` package (``pip install rams-daemon[quantize]``).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from .config import InferenceConfig
from .errors import ModelError
from .imagefile import read_image
from .models import InputBuffer
from .onnx_runtime import onnxruntime as ort
from .outputs import check_output_file

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
METHODS = ("minmax", "entropy", "percentile")


def calibration_images(calib_dir: Path, limit: int | None = None) -> list[Path]:
    """The image files of ``calib_dir`` in name order (at most ``limit``); an error if none."""
    if not calib_dir.is_dir():
        raise ModelError(f"calibration directory not found: {calib_dir}")
    images = sorted(p for p in calib_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise ModelError(f"no calibration images ({', '.join(IMAGE_SUFFIXES)}) in {calib_dir}")
    return images[:limit] if limit else images


def decode_tail(graph) -> list[str]:
    """Names of the nodes between the last learned convolutions and the outputs.

    Walks back from each output and stops at a Conv fed by anything but a
    Softmax: those are the prediction layers; a Conv after a Softmax is
    YOLOv8's fixed DFL expectation, part of the decode.
    """
    producer = {out: node for node in graph.node for out in node.output}
    tail: set[str] = set()
    stack = [o.name for o in graph.output]
    while stack:
        node = producer.get(stack.pop())
        if node is None or node.name in tail:
            continue
        feeder = producer.get(node.input[0]) if node.input else None
        if node.op_type == "Conv" and (feeder is None or feeder.op_type != "Softmax"):
            continue
        tail.add(node.name)
        stack.extend(node.input)
    return sorted(tail)


class FrameReader:
    """ONNX Runtime's CalibrationDataReader over image files, preprocessed like the daemon.

    ``set_range`` lets the calibrator take the frames a few at a time
    (``CalibStridedMinMax``), so memory holds a few frames' activations, not all.
    """

    def __init__(self, images: Sequence[Path], input_name: str, size: int):
        self.images, self.input_name, self.size = list(images), input_name, size
        defaults = InferenceConfig()  # the daemon's default layout: wide frames folded as they will be
        self._buffer = InputBuffer(size, defaults.layout, defaults.fold_overlap)
        self._range = (0, len(self.images))
        self._it: Iterator[dict] = self._feeds()

    def __len__(self) -> int:
        return len(self.images)

    def set_range(self, start_index: int, end_index: int) -> None:
        self._range = (start_index, end_index)
        self._it = self._feeds()

    def _feeds(self) -> Iterator[dict]:
        for path in self.images[self._range[0] : self._range[1]]:
            frame, why = read_image(path)  # only regular files: a FIFO cannot block the calibration
            if frame is None:
                raise ModelError(f"calibration image cannot be read: {path}: {why}")
            self._buffer.fill(frame)
            yield {self.input_name: self._buffer.blob.copy()}

    def get_next(self) -> dict | None:
        return next(self._it, None)

    def rewind(self) -> None:
        self._it = self._feeds()


def _stride(n: int, most: int = 8) -> int:
    """The largest chunk of at most ``most`` frames that divides ``n`` (ORT requires it)."""
    return max(k for k in range(1, min(n, most) + 1) if n % k == 0)


def _contract(path: Path) -> tuple[str, list, list, dict[str, str]]:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    return (
        inp.name,
        [i.shape for i in sess.get_inputs()],
        [o.shape for o in sess.get_outputs()],
        dict(sess.get_modelmeta().custom_metadata_map),
    )


def quantize(
    model: Path,
    calib_dir: Path,
    out: Path,
    *,
    max_frames: int | None = None,
    method: str = "minmax",
    force: bool = False,
) -> dict:
    """Write the INT8 QDQ model of ``model`` to ``out``; returns a summary.

    ``out`` is written whole or not at all (temporary file, then rename) and
    an existing file is kept unless ``force``.
    """
    try:
        import onnx
        from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError as exc:
        raise ModelError(
            f"quantisation needs the onnx package ({exc}); install it with: pip install 'rams-daemon[quantize]'"
        ) from None
    if method not in METHODS:
        raise ModelError(f"unknown calibration method {method!r} (one of {', '.join(METHODS)})")
    try:
        if not model.is_file():
            raise ModelError(f"model file not found: {model}")
    except OSError as exc:  # EACCES on a parent
        raise ModelError(f"cannot read model {model}: {exc.strerror or exc}") from None
    check_output_file(out, "--out")  # a folder that cannot take it: 73 now, not after the calibration
    if out.exists() and not force:
        raise ModelError(f"{out} exists; pass --force to replace it")
    try:
        input_name, in_shapes, out_shapes, meta = _contract(model)
    except Exception as exc:  # onnxruntime raises its own untyped errors
        raise ModelError(f"cannot load model {model}: {exc}") from None
    size = in_shapes[0][2]
    if not isinstance(size, int):
        raise ModelError(f"{model}: input {in_shapes[0]} has no fixed size to calibrate at")
    images = calibration_images(calib_dir, max_frames)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(model), str(pre), skip_symbolic_shape=True)
        tail = decode_tail(onnx.load(str(pre)).graph)
        q = Path(tmp) / "int8.onnx"
        quantize_static(
            str(pre),
            str(q),
            FrameReader(images, input_name, size),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method={
                "minmax": CalibrationMethod.MinMax,
                "entropy": CalibrationMethod.Entropy,
                "percentile": CalibrationMethod.Percentile,
            }[method],
            nodes_to_exclude=tail,
            extra_options={"CalibStridedMinMax": _stride(len(images))},
        )
        m = onnx.load(str(q))
        props = {p.key: p.value for p in m.metadata_props}
        props.update(meta)  # the fp32 model's metadata (names, imgsz, stride) wins
        props["rams_quantization"] = (
            f"int8 static QDQ, per-channel weights, {method} calibration on "
            f"{len(images)} frames of {calib_dir.name}; source {model.name}"
        )
        del m.metadata_props[:]
        for k, v in props.items():
            m.metadata_props.add(key=k, value=v)
        onnx.save(m, str(q))
        _, q_in, q_out, q_meta = _contract(q)
        if (q_in, q_out) != (in_shapes, out_shapes) or q_meta.get("names") != meta.get("names"):
            raise ModelError(
                f"quantised model changed the I/O contract: {q_in} -> {q_out} (fp32: {in_shapes} -> {out_shapes})"
            )
        os.replace(q, out)
    return {
        "model": str(model),
        "out": str(out),
        "frames": len(images),
        "method": method,
        "input_size": size,
        "float_nodes": len(tail),
        "bytes": out.stat().st_size,
    }
