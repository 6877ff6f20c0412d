"""The RAMS steps that test_aarch64.py runs twice, on x86 and on aarch64 under qemu.

    python tests/platform/probe.py OUT

Loads the NANO tier through ModelLibrary with the Pi overlay (raspi/rams.toml,
model paths pointed at the dev models), detects on bus.jpg and two shared KITTI
frames, then replays five other KITTI frames through the real controller and
recorder with fixed-nano. Writes OUT/probe.json (platform, versions,
detections) and OUT/replay.mcap. One process does both so the emulated side
pays the slow imports and the model warm-up once.
"""

from __future__ import annotations

import json
import platform
import shutil
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent
REPO = TESTS.parent
sys.path.insert(0, str(TESTS))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402

from assets import asset, dev_overrides  # noqa: E402

from rams_daemon import ModelLibrary, Tier, load_config  # noqa: E402
from rams_daemon.replay import open_input, replay  # noqa: E402

# Shared KITTI frames on which NANO finds something: cars, people, a truck, traffic lights.
DETECT_KITTI = ("000015", "000049")  # ModelLibrary.infer directly
REPLAY_KITTI = ("000008", "000011", "000012", "000016", "000019")  # through replay()


def kitti_frames(stems: tuple[str, ...]) -> list[Path]:
    return [asset("data", "kitti_object", "training", "image_2", s + ".png") for s in stems]


def kitti_split(out: Path, frames: list[Path]) -> Path:
    """A KITTI object split of ``frames`` with their labels, as the replay reads one."""
    root = out / "kitti" / "training"
    (root / "image_2").mkdir(parents=True)
    (root / "label_2").mkdir()
    labels = asset("data", "kitti_object", "training", "label_2")
    for p in frames:
        shutil.copy(p, root / "image_2")
        shutil.copy(labels / (p.stem + ".txt"), root / "label_2")
    return root


def main(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_config(REPO / "raspi" / "rams.toml", dev_overrides(out))
    nano = cfg.models.nano
    lib = ModelLibrary.from_paths({Tier.NANO: (nano.path, nano.input_size)}, cfg.inference)
    images = [asset("media", "bus.jpg"), *kitti_frames(DETECT_KITTI)]
    detections = {}
    for path in images:
        res = lib.infer(Tier.NANO, cv2.imread(str(path)))
        detections[path.name] = [d.to_dict() for d in res.detections]
    summary = replay(
        open_input(kitti_split(out, kitti_frames(REPLAY_KITTI))),
        cfg,
        out=out / "replay.mcap",
        policy="fixed-nano",
        library=lib,
        progress=False,
    )
    report = {
        "machine": platform.machine(),
        "python": platform.python_version(),
        "onnxruntime": ort.__version__,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "providers": lib.models[Tier.NANO].providers,
        "detections": detections,
        "replay": {
            "frames": summary.frames,
            "tiers": summary.tier_counts,
            "outputs": [str(p) for p in summary.outputs],
        },
    }
    (out / "probe.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
