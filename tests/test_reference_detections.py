"""Every tier detects on the shared frames what the reference pipeline detected, in each input layout."""

import json

import pytest

from assets import dev_models
from reference_detections import FIXTURES, detect_all, differences

from rams_daemon import ModelLibrary
from rams_daemon.config import InferenceConfig

REFERENCES = {layout: json.loads(path.read_text()) for layout, path in FIXTURES.items()}
CASES = [(layout, setting) for layout, ref in REFERENCES.items() for setting in sorted(ref["settings"])]


@pytest.fixture(scope="module", params=CASES, ids=[f"{layout}-{setting}" for layout, setting in CASES])
def setting(request):
    layout, name = request.param
    ref = REFERENCES[layout]["settings"][name]
    cfg = InferenceConfig(conf_threshold=ref["conf_threshold"], iou_threshold=ref["iou_threshold"], layout=layout)
    lib = ModelLibrary.from_paths({t: (str(p), s) for t, (p, s) in dev_models().items()}, cfg)
    return ref, detect_all(lib)


def test_every_tier_matches_the_reference(setting):
    ref, got = setting
    assert sorted(got) == sorted(ref["detections"])
    problems = [
        f"{tier} {frame}: {p}"
        for tier, per_frame in ref["detections"].items()
        for frame, expected in per_frame.items()
        for p in differences(expected, got[tier][frame], ref["conf_threshold"])
    ]
    assert not problems, "\n".join(problems)


def test_comparison_notices_a_moved_box_a_changed_score_and_an_extra():
    ref = [
        {"label": "person", "conf": 0.8, "box": [10.0, 10.0, 50.0, 100.0]},
        {"label": "car", "conf": 0.6, "box": [100.0, 10.0, 200.0, 60.0]},
    ]
    assert differences(ref, ref, 0.25) == []
    moved = [dict(ref[0], box=[11.0, 10.0, 51.0, 100.0]), ref[1]]
    assert "missing or moved" in differences(ref, moved, 0.25)[0]
    rescored = [ref[0], dict(ref[1], conf=0.62)]
    assert "missing or moved" in differences(ref, rescored, 0.25)[0]
    relabelled = [ref[0], dict(ref[1], label="truck")]
    assert len(differences(ref, relabelled, 0.25)) == 2  # car missing, truck extra
    borderline = ref + [{"label": "dog", "conf": 0.255, "box": [0.0, 0.0, 5.0, 5.0]}]
    assert differences(ref, borderline, 0.25) == [] and differences(borderline, ref, 0.25) == []
