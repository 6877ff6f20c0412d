"""``rams models profile``: each tier's accuracy measured on labelled frames, and the config that uses it."""

import json
import shutil
import subprocess

import pytest

from assets import RAMS, asset, dev_overrides, dev_sets

from rams_daemon import load_config
from rams_daemon.errors import ConfigError
from rams_daemon.replay import open_input, replay
from rams_daemon.report import build_report
from rams_daemon.tier_accuracy import measure
from rams_daemon.tiers import Tier

N = 12  # frames 000000-000011: pedestrians in 0, 1, 5, 7, 10, 11


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    source = asset("data", "kitti_object", "training")
    root = tmp_path_factory.mktemp("profile") / "kitti"
    (root / "image_2").mkdir(parents=True)
    (root / "label_2").mkdir()
    for p in sorted((source / "image_2").glob("*.png"))[:N]:
        shutil.copy(p, root / "image_2")
        shutil.copy(source / "label_2" / (p.stem + ".txt"), root / "label_2")
    return root


@pytest.fixture(scope="module")
def profiled(kitti, tmp_path_factory):
    out = tmp_path_factory.mktemp("profile-out") / "tier-accuracy.json"
    res = subprocess.run(
        RAMS
        + ["models", "profile", "--config", "/dev/null", *dev_sets(out.parent), "--labels", str(kitti)]
        + ["--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    return out, json.loads(out.read_text()), res.stderr


def test_profile_measures_every_tier_with_what_it_was_measured_on(profiled):
    _, doc, printed = profiled
    assert doc["kind"] == "rams-tier-accuracy" and doc["frames"] == N and doc["inference"]["layout"] == "auto"
    assert set(doc["tiers"]) == {"NANO", "SMALL", "MEDIUM"}
    for name, t in doc["tiers"].items():
        assert t["accuracy"] == t["map50"] and 0.0 < t["accuracy"] <= 1.0
        assert t["model"] == f"yolov8n-{t['input_size']}.onnx" and t["latency_ms_mean"] > 0
        assert t["vru_recall_ci95"][0] <= t["vru_recall"] <= t["vru_recall_ci95"][1]
        assert f"{name:<6} accuracy (mAP50) {t['accuracy']:.3f}" in printed
    assert doc["tiers"]["MEDIUM"]["vru_recall"] > doc["tiers"]["NANO"]["vru_recall"]


@pytest.mark.slow
def test_profile_counts_vrus_as_the_report_does(kitti, profiled, library, tmp_path):
    """The same frames replayed on fixed MEDIUM: the report's per-tier VRU counts are the profile's."""
    _, doc, _ = profiled
    cfg = load_config("/dev/null", dev_overrides(tmp_path))
    out = tmp_path / "medium.mcap"
    replay(open_input(kitti), cfg, out=out, policy="fixed-medium", library=library, progress=False)
    medium = build_report([out])[0][0]["per_tier"]["MEDIUM"]
    t = doc["tiers"]["MEDIUM"]
    assert (medium["tp"], medium["fp"], medium["fn"]) == (t["vru_tp"], t["vru_fp"], t["vru_fn"])
    assert medium["ap50"]["person"] == pytest.approx(t["ap50"]["person"])


def test_config_takes_each_tiers_accuracy_from_the_file_unless_set(profiled, tmp_path):
    path, doc, _ = profiled
    sets = dev_overrides(tmp_path) + [f'models.accuracy_file="{path}"']
    cfg = load_config("/dev/null", sets)
    assert [getattr(cfg.models, t.key).accuracy for t in Tier] == [doc["tiers"][t.name]["accuracy"] for t in Tier]
    explicit = load_config("/dev/null", sets + ["models.small.accuracy=0.5"])
    assert explicit.models.small.accuracy == 0.5  # the override stays the override
    assert explicit.models.nano.accuracy == doc["tiers"]["NANO"]["accuracy"]


def test_a_file_measured_for_other_tiers_is_refused_by_name(profiled, tmp_path):
    path, _, _ = profiled
    sets = dev_overrides(tmp_path) + [f'models.accuracy_file="{path}"', "models.small.input_size=480"]
    with pytest.raises(ConfigError) as err:
        load_config("/dev/null", sets)
    assert "models.accuracy_file" in str(err.value) and "SMALL was measured with yolov8n-416.onnx at 416 px" in str(
        err.value
    )
    bogus = tmp_path / "bogus.json"
    bogus.write_text('{"kind": "something else"}')
    with pytest.raises(ConfigError, match="not a tier-accuracy file"):
        load_config("/dev/null", dev_overrides(tmp_path) + [f'models.accuracy_file="{bogus}"'])
    res = subprocess.run(
        RAMS
        + ["check-config", "/dev/null", "--no-models", *dev_sets(tmp_path), "--set", f'models.accuracy_file="{bogus}"'],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 78 and "models.accuracy_file" in res.stderr


def test_measure_skips_unlabelled_frames_and_counts_the_labelled(kitti, library):
    frames = list(open_input(kitti))[:3]
    unlabelled = [type(f)(f.image, f.t, f.source, f.name, None) for f in frames]
    results = measure(library, frames + unlabelled, tiers=[Tier.NANO])
    assert list(results) == [Tier.NANO] and results[Tier.NANO].frames == 3


def test_default_weights_are_the_shipped_measurement_of_the_dev_tiers():
    """etc/tier-accuracy.json is `rams models profile` on kitti_object_eval; the built-in accuracies are its figures."""
    from assets import REPO

    from rams_daemon.config import ModelsConfig
    from rams_daemon.tier_profile import read_accuracies

    models = ModelsConfig()
    tiers = {t.key: (getattr(models, t.key).path, getattr(models, t.key).input_size) for t in Tier}
    measured, problems = read_accuracies(str(REPO / "etc" / "tier-accuracy.json"), tiers)
    assert problems == []
    assert {k: round(v, 3) for k, v in measured.items()} == {t.key: getattr(models, t.key).accuracy for t in Tier}
