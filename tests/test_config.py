import dataclasses
import subprocess
from pathlib import Path

import pytest

from assets import RAMS, REPO

from rams_daemon import load_config
from rams_daemon.config import Config, ModelsConfig, config_from_dict
from rams_daemon.errors import ConfigError
from rams_daemon.typedtoml import parse_override


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "rams.toml"
    p.write_text(text)
    return p


def test_shipped_config_is_valid_and_equals_the_defaults():
    cfg = load_config(REPO / "etc" / "rams.toml")
    assert cfg == Config()  # etc/rams.toml documents exactly the built-in defaults


def test_empty_file_gives_defaults(tmp_path):
    cfg = load_config(write(tmp_path, ""))
    assert cfg.policy.name == "safety2"
    assert cfg.policy.safety2.window_s == 0.5
    assert cfg.monitor.w_c == 0.5 and cfg.calibration.n_idle == 60


def test_config_is_immutable(tmp_path):
    cfg = load_config(write(tmp_path, ""))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.policy.name = "threshold"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.models.nano.input_size = 640


def _lists(obj, path=""):
    """(key path, object) of every list or dict value in a config, tables walked."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from _lists(value, f"{path}{f.name}.")
        elif isinstance(value, (list, dict)):
            yield f"{path}{f.name}", value


def test_no_two_configs_or_tables_share_a_default_list(tmp_path):
    """Before: every default list was one object, so appending to one config's changed all."""
    a, b = Config(), load_config(write(tmp_path, ""))
    found = list(_lists(a)) + list(_lists(b))
    assert len(found) >= 8  # providers and fallback_providers per tier, fallback_uris
    shared = {}
    for key, value in found:
        shared.setdefault(id(value), []).append(key)
    assert [keys for keys in shared.values() if len(keys) > 1] == []
    a.models.nano.providers.append("CUDAExecutionProvider")
    assert Config().models.nano.providers == ["CPUExecutionProvider"]


def test_all_three_problem_kinds_reported_with_key_paths(tmp_path):
    p = write(
        tmp_path,
        """
[policy.safety2]
window_s = "long"
colour = 3
[monitor]
hz = -5
""",
    )
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    problems = exc.value.problems
    text = str(exc.value)
    assert str(p) in text
    assert any(s.startswith("policy.safety2.window_s: expected a number") for s in problems)
    assert any(s.startswith("policy.safety2.colour: unknown key") for s in problems)
    assert any(s.startswith("monitor.hz: -5.0 is out of range") for s in problems)
    assert len(problems) == 3


def test_wrong_choice_and_list_types(tmp_path):
    p = write(
        tmp_path,
        """
[policy]
name = "fastest"
[models.nano]
providers = "CPUExecutionProvider"
[recording]
compression = "gzip"
enabled = 1
""",
    )
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    joined = "\n".join(exc.value.problems)
    assert "policy.name: expected one of" in joined
    assert "models.nano.providers: expected a list of strings" in joined
    assert "recording.compression: expected one of" in joined
    assert "recording.enabled: expected true or false" in joined


def test_bool_is_not_an_integer(tmp_path):
    with pytest.raises(ConfigError, match="calibration.n_idle: expected an integer"):
        load_config(write(tmp_path, "[calibration]\nn_idle = true\n"))


def test_integer_is_accepted_as_float(tmp_path):
    cfg = load_config(write(tmp_path, "[monitor]\nhz = 5\n"))
    assert cfg.monitor.hz == 5.0 and isinstance(cfg.monitor.hz, float)


def test_open_lower_bound(tmp_path):
    with pytest.raises(ConfigError, match=r"policy.predictive.alpha: 0.0 is out of range, expected a value in \(0"):
        load_config(write(tmp_path, "[policy.predictive]\nalpha = 0.0\n"))


def test_cross_field_checks(tmp_path):
    p = write(
        tmp_path,
        """
[monitor]
w_c = 0.9
T_min = 95.0
[calibration]
delta_low = 0.3
delta_high = 0.2
""",
    )
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    joined = "\n".join(exc.value.problems)
    assert "weights must sum to 1.0" in joined
    assert "monitor.T_max: must be above monitor.T_min" in joined
    assert "calibration.delta_high: must be above" in joined


def test_section_that_is_not_a_table(tmp_path):
    with pytest.raises(ConfigError, match="monitor: expected a table"):
        load_config(write(tmp_path, "monitor = 3\n"))


def test_bad_toml_names_the_file(tmp_path):
    p = write(tmp_path, "[monitor\nhz = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML") as exc:
        load_config(p)
    assert str(p) in str(exc.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_config(tmp_path / "nope.toml")


def test_relative_paths_resolve_against_the_file(tmp_path):
    (tmp_path / "sub").mkdir()
    p = tmp_path / "sub" / "rams.toml"
    p.write_text('[recording]\ndir = "rec"\n[models.nano]\npath = "/abs/m.onnx"\n')
    cfg = load_config(p)
    assert cfg.recording.dir == str(tmp_path / "sub" / "rec")
    assert cfg.models.nano.path == "/abs/m.onnx"


def test_overrides_and_env(tmp_path, monkeypatch):
    p = write(tmp_path, '[policy]\nname = "threshold"\n')
    monkeypatch.setenv("RAMS_CONFIG", str(p))
    cfg = load_config(
        None, ["policy.safety2.window_s=0.8", "source.uri=file:/x.avi", 'models.nano.providers=["A", "B"]']
    )
    assert cfg.policy.name == "threshold"
    assert cfg.policy.safety2.window_s == 0.8
    assert cfg.source.uri == "file:/x.avi"  # not TOML: taken as a string
    assert cfg.models.nano.providers == ["A", "B"]


def test_override_errors_are_validated(tmp_path):
    with pytest.raises(ConfigError, match="policy.safety2.window_s: expected a number"):
        config_from_dict({"policy": {"safety2": {"window_s": "x"}}})
    with pytest.raises(ConfigError, match="expected key.path=value"):
        parse_override("nokey")


def test_check_config_exit_codes(tmp_path):
    ok = subprocess.run(
        RAMS + ["check-config", str(REPO / "etc" / "rams.toml"), "--no-models"], capture_output=True, text=True
    )
    assert ok.returncode == 0, ok.stderr
    bad = write(tmp_path, '[policy.safety2]\nwindow_s = "x"\nbogus = 1\n[monitor]\nhz = 0\n')
    res = subprocess.run(RAMS + ["check-config", str(bad), "--no-models"], capture_output=True, text=True)
    assert res.returncode == 78
    for key in ("policy.safety2.window_s", "policy.safety2.bogus", "monitor.hz"):
        assert key in res.stderr


def test_version_command():
    res = subprocess.run(RAMS + ["version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.startswith("rams ")


def test_partial_tier_table_keeps_that_tiers_defaults(tmp_path):
    cfg = load_config(write(tmp_path, '[models.nano]\npath = "/m/n.onnx"\n[models.medium]\naccuracy = 0.6\n'))
    nano = cfg.models.nano
    assert (nano.path, nano.input_size, nano.accuracy) == ("/m/n.onnx", 320, ModelsConfig().nano.accuracy)
    assert (cfg.models.medium.input_size, cfg.models.medium.accuracy) == (640, 0.6)
    assert cfg.models.small.input_size == 416


# ---------------------------------------------------------------- bad input


def _keys_of(tp_wanted):
    import dataclasses
    import typing

    def walk(cls, prefix=""):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if dataclasses.is_dataclass(hints[f.name]):
                yield from walk(hints[f.name], prefix + f.name + ".")
            elif hints[f.name] is tp_wanted:
                yield prefix + f.name

    return list(walk(Config))


def _nested(key, value):
    *tables, name = key.split(".")
    data = node = {}
    for t in tables:
        node = node.setdefault(t, {})
    node[name] = value
    return data


FLOAT_KEYS = _keys_of(float)


def test_every_float_key_is_found():
    assert len(FLOAT_KEYS) >= 42 and "recording.flush_interval_s" in FLOAT_KEYS


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_no_float_key_accepts_nan_or_inf(value):
    accepted = []
    for key in FLOAT_KEYS:
        try:
            config_from_dict(_nested(key, value))
            accepted.append(key)
        except ConfigError as exc:
            assert exc.problems == [f"{key}: expected a finite number, got {value!r}"]
    assert accepted == []


def test_nan_in_the_file_is_exit_78(tmp_path):
    p = write(tmp_path, "[recording]\nflush_interval_s = nan\n[monitor]\nhz = inf\nw_c = -nan\n")
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    assert sorted(exc.value.problems) == [
        "monitor.hz: expected a finite number, got inf",
        "monitor.w_c: expected a finite number, got nan",
        "recording.flush_interval_s: expected a finite number, got nan",
    ]


def test_integers_beyond_64_bits_are_refused():
    for key, value in [
        ("source.reconnect_attempts", 2**63),
        ("recording.budget_bytes", 10**4000),
        ("recording.max_file_s", 10**400),
        ("calibration.max_age_s", -(2**63) - 1),
    ]:
        with pytest.raises(ConfigError, match=f"{key}: .* too large") as exc:
            config_from_dict(_nested(key, value))
        assert len(str(exc.value)) < 300  # a one-line message, not the 4000 digits
    assert config_from_dict(_nested("source.reconnect_attempts", 2**63 - 1))


@pytest.mark.parametrize(
    "text, problem",
    [
        ("[monitor]\nhz = " + "1" * 400 + ".0\n", "monitor.hz: expected a finite number, got inf"),
        ("[calibration]\nn_idle = " + "1" * 5000 + "\n", "not valid TOML: Exceeds the limit"),
        ("[monitor]\nhz = " + "[" * 3000 + "]" * 3000 + "\n", "not valid TOML: nested too deeply"),
        ("x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n", "not valid TOML: nested too deeply"),
        ("[" + ".".join(["monitor"] * 3000) + "]\n", "tables or arrays nested more than 16 levels"),
        ("[monitor]\nhz = " + "[" * 40 + "]" * 40 + "\n", "tables or arrays nested more than 16 levels"),
        ('[recording]\ndir = "/tmp/\\u0000rams"\n', "recording.dir: contains a NUL character"),
        ('[models.nano]\nproviders = ["CPU\\u0000"]\n', "models.nano.providers: an item contains a NUL"),
        ('[monitor]\n"hz\\u0000" = 1.0\n', "monitor.hz\\x00: unknown key"),
        (b"[monitor]\nhz = 1.0\n\xff\xfe", "not valid UTF-8 (byte 19)"),
    ],
)
def test_pathological_files_are_config_errors(tmp_path, text, problem):
    p = tmp_path / "rams.toml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    assert any(s.startswith(problem) for s in exc.value.problems), exc.value.problems
    assert str(p) in str(exc.value) and len(str(exc.value)) < 1000


def test_fifo_device_directory_and_huge_files_are_refused_not_read(tmp_path):
    import os

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # no writer: a blocking open would hang forever
    big = tmp_path / "big.toml"
    big.write_bytes(b"# padding\n" * 110_000)  # 1.05 MiB of valid TOML
    for path, what in [
        (fifo, "is a FIFO"),
        ("/dev/urandom", "is a device"),
        ("/dev/zero", "is a device"),
        (tmp_path, "is a directory"),
        (big, "larger than 1024 KiB"),
    ]:
        with pytest.raises(ConfigError) as exc:
            load_config(path)
        assert exc.value.problems[0].startswith(what), exc.value.problems
    assert load_config("/dev/null") == Config()  # the usual "empty configuration"


@pytest.mark.parametrize(
    "uri, problem",
    [
        ("", "unsupported source ''"),
        ("http://example.com/cam.mjpg", "unsupported source 'http://example.com/cam.mjpg'"),
        ("/dev/video0", "unsupported source"),
        ("file:", "'file:' names no device"),
        ("dir:  ", "'dir:  ' names no device"),
    ],
)
def test_empty_and_unknown_source_uris_are_config_errors(uri, problem):
    with pytest.raises(ConfigError) as exc:
        config_from_dict({"source": {"uri": uri}})
    assert exc.value.problems[0].startswith(f"source.uri: {problem}"), exc.value.problems
    with pytest.raises(ConfigError, match=r"source.fallback_uris\[1\]: "):
        config_from_dict({"source": {"fallback_uris": ["file:/x.avi", uri]}})


def test_every_supported_scheme_passes():
    for uri in (
        "v4l2:///dev/video0",
        "gst:videotestsrc ! appsink",
        "rtsp://cam/s",
        "rtsps://cam/s",
        "file:/x.avi",
        "dir:frames",
    ):
        assert config_from_dict({"source": {"uri": uri}}).source.uri == uri


def test_absurd_override_values_are_strings_then_validated():
    assert parse_override("a.b=" + "[" * 3000)[1] == "[" * 3000
    assert parse_override("a.b=" + "1" * 5000)[1] == "1" * 5000
    with pytest.raises(ConfigError, match="calibration.n_idle: expected an integer"):
        load_config("/dev/null", ["calibration.n_idle=" + "1" * 5000])


def test_a_file_size_limit_below_what_a_file_starts_with_is_refused_with_the_reason(tmp_path):
    res = subprocess.run(
        RAMS + ["check-config", "/dev/null", "--no-models", "--set", "recording.max_file_bytes=4096"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 78, res.stderr  # before: accepted, and a file was started at every message
    (problem,) = [line for line in res.stderr.splitlines() if line.startswith("  - ")]
    assert problem.startswith("  - recording.max_file_bytes: 4096 is out of range, expected a value in [65536, inf]: ")
    assert "a new file at every message" in problem


def test_the_file_size_bound_holds_what_the_writer_starts_every_file_with(tmp_path):
    """The bound is measured, not guessed: a new file's first chunk (the schemas of every topic,
    the calibration, the whole default configuration) uncompressed, with room to spare."""
    from rams_daemon.calibration import fixed_calibration
    from rams_daemon.config import MIN_FILE_BYTES, RecordingConfig
    from rams_daemon.recording import Recorder, messages
    from rams_daemon.recording.run import new_run

    cfg = Config()
    cal = fixed_calibration(cfg.calibration, "host")
    run = new_run("daemon", pressure="live", policy=cfg.policy, source=cfg.source.uri, inference=cfg.inference)

    def header():
        return {messages.CALIBRATION: cal.to_dict(), messages.CONFIG: {"config": cfg.to_dict(), "run": run}}

    rec = Recorder(
        RecordingConfig(dir=str(tmp_path), compression="none", budget_bytes=0, min_free_bytes=0), header=header
    )
    rec.open()
    try:
        first = rec.active_bytes
    finally:
        rec.close()
    assert 10_000 < first < MIN_FILE_BYTES / 2  # about 21 KiB: the bound leaves a large configuration room
    assert load_config("/dev/null", [f"recording.max_file_bytes={MIN_FILE_BYTES}"]).recording.max_file_bytes
