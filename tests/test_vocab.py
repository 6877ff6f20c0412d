"""The domain vocabulary is defined once: VRU labels, tiers, accuracy defaults, exit codes."""

import pytest

from rams_daemon import cli, exitcodes
from rams_daemon.config import Config
from rams_daemon.errors import DataError, NoInputError
from rams_daemon.experiments import __main__ as experiments_main
from rams_daemon.policies import vru_events
from rams_daemon.replay.frames import GTObject
from rams_daemon.report import runs
from rams_daemon.report.matching import match_vru
from rams_daemon.tiers import Tier
from rams_daemon.vru import CLASS_DETS, VRU_GT_CLASSES, VRU_LABELS
from rams_daemon.yolo import Detection

BOX = (0.0, 0.0, 10.0, 30.0)


@pytest.mark.parametrize("label", sorted(VRU_LABELS | {"car", "dog", "truck"}))
def test_policy_and_report_agree_on_what_a_vru_detection_is(label):
    """The VRU lock (policies) and the report's recall (matching) count the same labels."""
    locks = bool(vru_events([Detection(label, 0, 0.9, BOX)]))
    counted = (
        match_vru([{"label": "person", "box": list(BOX)}], [{"label": label, "conf": 0.9, "box": list(BOX)}]).tp == 1
    )
    assert locks == counted == (label in VRU_LABELS)


def test_every_vru_label_belongs_to_a_ground_truth_class():
    assert set(CLASS_DETS) == set(VRU_GT_CLASSES)
    assert VRU_LABELS == frozenset().union(*CLASS_DETS.values())


@pytest.mark.parametrize(
    "label,ignore,vru",
    [("person", False, True), ("cyclist", False, True), ("person", True, False), ("other", False, False)],
)
def test_replay_ground_truth_and_report_agree_on_what_a_vru_is(label, ignore, vru):
    assert GTObject(label, "x", BOX, ignore).vru is vru
    stats = runs.RunStats("p", "s", dict(runs.DEFAULT_ACCURACY), beta=2.0)
    stats.add(
        {"seq": 1, "tier": "NANO", "vru": False, "detections": []},
        [{"label": label, "box": list(BOX), "ignore": ignore}],
    )
    assert (stats.summary()["vru"]["fn"] == 1) is vru


def test_report_accuracy_defaults_are_the_configurations():
    models = Config().models
    expected = {t.name: getattr(models, t.key).accuracy for t in Tier}
    # pinned by value: DEFAULT_ACCURACY is built from the same dataclass, so comparing the two alone proves nothing
    assert runs.DEFAULT_ACCURACY == {"NANO": 0.286, "SMALL": 0.319, "MEDIUM": 0.356} == expected
    # a recording whose /rams/config names no accuracy gets the same
    assert runs._accuracies({"models": {}}) == expected
    assert runs.DEFAULT_VRU_CONF == Config().policy.vru_conf


def test_report_tier_order_is_tier_order():
    stats = runs.RunStats("p", "s", dict(runs.DEFAULT_ACCURACY), beta=2.0)
    for seq, tier in enumerate(["MEDIUM", "NANO", "SMALL"]):
        stats.add({"seq": seq, "tier": tier, "vru": False, "detections": []}, [])
    s = stats.summary()
    assert list(s["tier_share"]) == list(s["per_tier"]) == [t.name for t in Tier]


@pytest.mark.parametrize(
    "exc,code",
    [
        (NoInputError("no assets"), exitcodes.EX_NOINPUT),
        (DataError("bad labels"), exitcodes.EX_DATAERR),
        (ImportError("no matplotlib"), exitcodes.EX_UNAVAILABLE),
        (ZeroDivisionError("a bug"), exitcodes.EX_SOFTWARE),
    ],
)
def test_rams_experiments_exits_with_the_errors_sysexits_code(monkeypatch, capsys, exc, code):
    """Before: 1 for every failure, so a missing input looked like a crash."""

    def fail(*_a, **_k):
        raise exc

    monkeypatch.setattr("rams_daemon.experiments.suite.run_all", fail)
    assert experiments_main.main(["--quick", "--out", "unused.md"]) == code
    assert str(exc) in capsys.readouterr().err


def test_rams_exits_70_not_1_on_an_internal_error(monkeypatch, capsys):
    def bug(_args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(cli, "cmd_version", bug)
    assert cli.main(["version"]) == exitcodes.EX_SOFTWARE == 70
    assert "ZeroDivisionError: a bug" in capsys.readouterr().err


# ---------------------------------------------------------------- one definition per concept
def test_each_vocabulary_comes_from_its_home():
    import typing

    from rams_daemon import config, policies, sources, tiers
    from rams_daemon.recording import messages

    assert typing.get_args(tiers.TierName) == tiers.TIER_NAMES == tuple(t.name for t in Tier)
    assert messages.TierName is tiers.TierName and messages.SwitchReason is tiers.SwitchReason
    assert config.ProbeParams.__annotations__["tier"] in ("TierName", tiers.TierName)
    assert config.POLICY_NAMES == typing.get_args(config.PolicyName)
    assert set(policies.POLICIES) | {f"fixed-{t.key}" for t in Tier} == set(config.POLICY_NAMES)
    assert tuple(sources.SCHEMES) == config.SOURCE_SCHEMES


def _package_sources():
    from pathlib import Path

    import rams_daemon

    root = Path(rams_daemon.__file__).parent
    return {p.relative_to(root).as_posix(): p.read_text() for p in root.rglob("*.py")}


@pytest.mark.parametrize(
    "words, home",
    [
        (("NANO", "SMALL", "MEDIUM"), "tiers.py"),
        (("threshold", "predictive", "adaptive", "safety", "safety2"), "config.py"),
        (("v4l2://", "gst:", "rtsp://"), "config.py"),
        (("stall-recovered", "deadline-retry"), "tiers.py"),
    ],
    ids=["tiers", "policies", "schemes", "switch reasons"],
)
def test_no_module_spells_a_vocabulary_out_again(words, home):
    """A list of the vocabulary's words, quoted one after another, appears in its home only."""
    import re

    spelled = re.compile(r"""['"]\s*,\s*['"]""".join(re.escape(w) for w in words))
    found = [name for name, text in _package_sources().items() if spelled.search(text) and name != home]
    assert found == [], f"{words} spelled out in {found}; import it from {home}"


def test_topic_names_are_taken_from_the_codec_only():
    """The topics are messages.X everywhere; schemas.py generates schemas and re-exports none of them."""
    import re

    from rams_daemon.recording import messages, schemas

    names = [n for n in dir(messages) if n.isupper() and isinstance(getattr(messages, n), str)]
    names = [n for n in names if getattr(messages, n).startswith(("/rams/", "/camera/"))]
    assert "INFERENCE" in names and "IMAGE" in names
    assert not set(names) & set(schemas.__all__)
    used = re.compile(r"\bschemas\.(" + "|".join(names) + r")\b")
    found = [name for name, text in _package_sources().items() if used.search(text)]
    assert found == [], f"topic names read from schemas in {found}; use messages.X"
