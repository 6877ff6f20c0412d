"""The report's batch matching (matching.tally) gives what the plain greedy match of each frame gives."""

import json
import random

import pytest
from mcap.reader import make_reader

from fleet_data import write_fleet

from rams_daemon.recording import messages
from rams_daemon.report.matching import NUMPY_PAIRS, frame_counts, match, tally
from rams_daemon.vru import CLASS_DETS, VRU_GT_CLASSES


def plain(frames, conf_floor):
    """tally's fields from :func:`match` on each frame: class-agnostic VRU, then each class."""
    tp = fp = fn = gt_frames = missed = 0
    scored = [[] for _ in VRU_GT_CLASSES]
    npos = [0 for _ in VRU_GT_CLASSES]
    for dets, gt in frames:
        ignore = [o["box"] for o in gt if o.get("ignore")]
        objects = [o for o in gt if not o.get("ignore") and o["label"] in VRU_GT_CLASSES]
        vru = [(d["conf"], d["box"]) for d in dets if any(d["label"] in labels for labels in CLASS_DETS.values())]
        m = match([o["box"] for o in objects], ignore, [(c, b) for c, b in vru if c >= conf_floor])
        tp, fp, fn = tp + m.tp, fp + m.fp, fn + m.fn
        gt_frames += bool(objects)
        missed += bool(objects) and m.tp == 0
        for k, (cls, labels) in enumerate(CLASS_DETS.items()):
            mine = [(d["conf"], d["box"]) for d in dets if d["label"] in labels]
            m = match([o["box"] for o in objects if o["label"] == cls], ignore, mine)
            scored[k] += m.scored
            npos[k] += m.tp + m.fn
    return tp, fp, fn, gt_frames, missed, [sorted(s) for s in scored], npos


def fields(t):
    return t.tp, t.fp, t.fn, t.gt_frames, t.missed, [sorted(s) for s in t.scored], t.npos


def random_frames(rng, n, crowded=False):
    """Frames on a coarse grid, so equal overlaps and equal confidences are common; DontCare
    regions, both classes, labels that are no VRU, confidences at the floor."""

    def box():
        x, y = rng.randrange(0, 40, 4), rng.randrange(0, 20, 4)
        return [float(x), float(y), float(x + rng.choice((4, 8, 12))), float(y + rng.choice((4, 8)))]

    out = []
    for _ in range(n):
        k = rng.randrange(4, 14) if crowded else rng.randrange(0, 4)
        gt = [
            {"label": rng.choice(("person", "cyclist", "other")), "box": box(), "ignore": rng.random() < 0.15}
            for _ in range(rng.randrange(0, k + 1))
        ]
        dets = []
        for _ in range(rng.randrange(0, k + 2)):
            near = rng.choice(gt)["box"] if gt and rng.random() < 0.7 else box()
            shift = rng.choice((0.0, 0.0, 1.0, 2.0))
            dets.append(
                {
                    "label": rng.choice(("person", "pedestrian", "bicycle", "motorcycle", "car")),
                    "conf": rng.choice((0.1, 0.25, 0.25, 0.5, 0.5, 0.7, 0.9)),
                    "box": [near[0] + shift, near[1], near[2] + shift, near[3]],
                }
            )
        out.append((dets, gt))
    return out


@pytest.mark.parametrize("conf_floor", [0.0, 0.25, 0.5])
def test_tally_equals_the_plain_match_of_each_frame(conf_floor):
    rng = random.Random(7)
    frames = random_frames(rng, 3000) + random_frames(rng, 200, crowded=True)
    assert any(len(d) * len(g) >= NUMPY_PAIRS for d, g in frames)  # numpy's matrix is used too
    for i in range(0, len(frames), 100):  # small groups, so a wrong frame shows
        part = frames[i : i + 100]
        assert fields(tally(part, conf_floor)) == plain(part, conf_floor)
    assert tally(frames, conf_floor).frames == len(frames)


def test_tally_equals_frame_counts_summed_on_recorded_frames(tmp_path):
    frames = []
    for path in write_fleet(tmp_path, hosts=2, days=1, files_per_day=2, frames_per_file=150):
        gt = {}
        with open(path, "rb") as fh:
            for _s, ch, m in make_reader(fh).iter_messages(log_time_order=False):
                d = json.loads(m.data)
                if ch.topic == messages.GROUND_TRUTH:
                    gt[d["seq"]] = d["objects"]
                elif ch.topic == messages.INFERENCE and d["seq"] in gt:
                    frames.append((d["detections"], gt.pop(d["seq"])))
    assert len(frames) > 200
    assert fields(tally(frames, 0.25)) == plain(frames, 0.25)
    counts = [frame_counts(g, d, 0.25) for d, g in frames]  # what the sweep adds frame by frame
    t = tally(frames, 0.25)
    assert (t.tp, t.fp, t.fn) == tuple(sum(c[0][i] for c in counts) for i in range(3))
    assert [sorted(s) for s in t.scored] == [sorted(x for c in counts for x in c[k][4]) for k in (1, 2)]


def test_equal_confidences_keep_input_order():
    """Two detections of one confidence: the first in the message takes the object both overlap most."""
    x, y = [0.0, 0.0, 10.0, 10.0], [3.0, 0.0, 13.0, 10.0]
    a = {"label": "person", "conf": 0.5, "box": [1.0, 0.0, 11.0, 10.0]}  # overlaps x most, y enough
    b = {"label": "person", "conf": 0.5, "box": [-1.0, 0.0, 9.0, 10.0]}  # overlaps x only
    gt = [{"label": "person", "box": x}, {"label": "person", "box": y}]
    for dets, tp in (([a, b], 1), ([b, a], 2)):
        assert fields(tally([(dets, gt)])) == plain([(dets, gt)], 0.25)
        assert tally([(dets, gt)]).tp == tp
