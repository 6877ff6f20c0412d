"""``rams detect``: one tier on images, a line per image, annotated copies on request."""

import json
import subprocess

import cv2

from assets import RAMS, asset, dev_sets

KITTI = "000000.png"  # one pedestrian (KITTI box about 712,143-811,308)


def _detect(tmp_path, *args):
    return subprocess.run(
        RAMS + ["detect", "--config", "/dev/null", *dev_sets(tmp_path), *args], capture_output=True, text=True
    )


def test_a_line_per_image_with_counts_layout_and_time(tmp_path):
    kitti = asset("data", "kitti_object", "training", "image_2", KITTI)
    res = _detect(tmp_path, str(asset("media", "bus.jpg")), str(kitti))
    assert res.returncode == 0, res.stderr
    bus, frame = res.stdout.splitlines()
    assert bus.startswith(f"{asset('media', 'bus.jpg')}: 810x1080: ") and "person 4" in bus and "bus 1" in bus
    assert "1224x370, 2 strips:" in frame and "person 1" in frame  # the wide frame is folded (layout auto)
    assert bus.endswith(" ms)")


def test_save_writes_each_image_with_its_boxes_and_json_lists_them(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    (folder / KITTI).write_bytes(asset("data", "kitti_object", "training", "image_2", KITTI).read_bytes())
    (folder / "broken.png").write_bytes(b"not an image")
    res = _detect(tmp_path, str(folder), "--tier", "NANO", "--save", str(tmp_path / "out"), "--json")
    assert res.returncode == 65  # one image could not be read; the other still ran
    rows = {json.loads(line)["path"].rsplit("/", 1)[1]: json.loads(line) for line in res.stdout.splitlines()}
    assert rows["broken.png"]["error"] == "not a readable image"
    person = [d for d in rows[KITTI]["detections"] if d["label"] == "person"]
    assert rows[KITTI]["counts"]["person"] == len(person) >= 1
    saved = cv2.imread(str(tmp_path / "out" / KITTI))
    original = cv2.imread(str(folder / KITTI))
    x1, y1, x2, y2 = (round(v) for v in person[0]["box"])
    assert saved.shape == original.shape and (saved[y1, x1 : x2 + 1] != original[y1, x1 : x2 + 1]).any()


def test_a_missing_input_and_an_unwritable_save_fail_before_any_model_runs(tmp_path):
    assert _detect(tmp_path, str(tmp_path / "nope.png")).returncode == 66
    (tmp_path / "file").write_text("")
    res = _detect(tmp_path, str(asset("media", "bus.jpg")), "--save", str(tmp_path / "file" / "out"))
    assert res.returncode == 73 and res.stdout == ""
