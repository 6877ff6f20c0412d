"""Reference detections of every dev tier on the shared frames, per input layout, and how to compare them.

``tests/data/reference_detections.json`` (the letterbox layout) was written by
this module from the code *before* the thread-pool and pre/postprocessing
optimisations, so every optimisation is checked against what the original
pipeline detected; ``reference_detections_fold.json`` holds what the fold
detected when it was introduced. Regenerate only for a deliberate change of
what is detected (a new model, new thresholds, a new fold rule), never to make
a speed change pass:

    .venv/bin/python tests/reference_detections.py --write letterbox|fold
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from assets import asset, dev_models  # noqa: E402

DATA = Path(__file__).resolve().parent / "data"
FIXTURES = {"letterbox": DATA / "reference_detections.json", "fold": DATA / "reference_detections_fold.json"}
KITTI_FRAMES = ("000000", "000001", "000002", "000003", "000005", "000007", "000008", "000010")
# The daemon's thresholds, and a low confidence floor that sends many more
# overlapping candidates through NMS.
SETTINGS = {"default": 0.25, "low_conf": 0.05}


def frames() -> dict[str, Path]:
    """Name -> path of the shared frames: bus.jpg and a few KITTI frames with VRUs and cars."""
    out = {"bus.jpg": asset("media", "bus.jpg")}
    for name in KITTI_FRAMES:
        out[f"kitti/{name}.png"] = asset("data", "kitti_object", "training", "image_2", f"{name}.png")
    return out


def detect_all(library) -> dict[str, dict[str, list[dict]]]:
    """{tier name: {frame name: [detection dicts]}} from ``library.infer``."""
    images = {name: cv2.imread(str(path)) for name, path in frames().items()}
    out: dict[str, dict[str, list[dict]]] = {}
    for tier in library.tiers:
        out[tier.name] = {}
        for name, image in images.items():
            out[tier.name][name] = [
                {"label": d.label, "conf": round(d.conf, 6), "box": [round(v, 3) for v in d.box]}
                for d in library.infer(tier, image).detections
            ]
    return out


def box_iou(a, b) -> float:
    ix = min(a[2], b[2]) - max(a[0], b[0])
    iy = min(a[3], b[3]) - max(a[1], b[1])
    if ix <= 0 or iy <= 0:
        return 0.0
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def differences(
    expected: list[dict], actual: list[dict], conf_threshold: float, *, min_iou: float = 0.99, max_dconf: float = 0.01
) -> list[str]:
    """What differs between two detection lists; empty when they agree.

    Each expected detection must have an actual one of the same label with
    IoU >= ``min_iou`` and confidence within ``max_dconf``. A detection whose
    confidence lies within ``max_dconf`` of the threshold may be present on one
    side only: a last-bit change may legitimately move it across the floor.
    """
    left = list(actual)
    problems = []
    for e in expected:
        same = [a for a in left if a["label"] == e["label"]]
        best = max(same, key=lambda a: box_iou(a["box"], e["box"]), default=None)
        if (
            best is not None
            and box_iou(best["box"], e["box"]) >= min_iou
            and abs(best["conf"] - e["conf"]) <= max_dconf
        ):
            left.remove(best)
        elif e["conf"] >= conf_threshold + max_dconf:
            problems.append(f"missing or moved: {e}" + (f", nearest {best}" if best else ""))
    problems += [f"extra: {a}" for a in left if a["conf"] >= conf_threshold + max_dconf]
    return problems


def main() -> None:
    if len(sys.argv) != 3 or sys.argv[1] != "--write" or sys.argv[2] not in FIXTURES:
        sys.exit("usage: reference_detections.py --write letterbox|fold")
    layout = sys.argv[2]
    from rams_daemon import ModelLibrary
    from rams_daemon.config import InferenceConfig

    paths = {t: (str(p), s) for t, (p, s) in dev_models().items()}
    doc: dict = {"models": {t.name: Path(p).name for t, (p, _) in paths.items()}, "settings": {}}
    for setting, conf in SETTINGS.items():
        cfg = InferenceConfig(conf_threshold=conf, layout=layout)
        doc["settings"][setting] = {
            "conf_threshold": cfg.conf_threshold,
            "iou_threshold": cfg.iou_threshold,
            "detections": detect_all(ModelLibrary.from_paths(paths, cfg)),
        }
    if layout != "letterbox":  # the letterbox file predates layouts: no key means letterbox
        doc["layout"] = layout
    fixture = FIXTURES[layout]
    fixture.parent.mkdir(exist_ok=True)
    text = json.dumps(doc, indent=1)
    text = re.sub(r"\{\s+(\"label[^}]*?)\s+\}", lambda m: "{" + re.sub(r"\s+", " ", m.group(1)) + "}", text)
    fixture.write_text(text + "\n")
    for setting, per in doc["settings"].items():
        n = sum(len(v) for tier in per["detections"].values() for v in tier.values())
        print(f"{setting}: {n} detections")
    print(f"wrote {fixture}")


if __name__ == "__main__":
    main()
