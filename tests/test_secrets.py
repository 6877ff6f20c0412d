"""Credentials never leave the process: a password in the source URI appears in no output at all."""

import json
import subprocess

import pytest
from mcap.reader import make_reader

from assets import RAMS, dev_sets

from rams_daemon.config import load_config
from rams_daemon.errors import ConfigError
from rams_daemon.redact import redact, redact_value
from rams_daemon.sources import open_source
from rams_daemon.sources.credentials import with_credentials

SECRET = "S3cretPw"
SOURCES = {
    "rtsp": f"rtsp://admin:{SECRET}@127.0.0.1:9/stream1",
    "gst": f"gst:rtspsrc location=rtsp://u:{SECRET}@127.0.0.1:9/x ! decodebin ! videoconvert ! appsink",
}


@pytest.mark.parametrize(
    "text, masked",
    [
        ("rtsp://admin:S3cret@cam:554/s", "rtsp://admin:***@cam:554/s"),
        ("gst:rtspsrc location=rtsp://u:p@h/x ! fakesink", "gst:rtspsrc location=rtsp://u:***@h/x ! fakesink"),
        ("rtsp://admin:p@ss@cam/s", "rtsp://admin:***@cam/s"),  # an unescaped '@' in the password
        ('uri="rtsps://a:b@c/d" and rtsp://e:f@g', 'uri="rtsps://a:***@c/d" and rtsp://e:***@g'),
        ("rtsp://cam/s", "rtsp://cam/s"),
        ("rtsp://token@cam/s", "rtsp://token@cam/s"),  # no password: nothing to hide
        ("http://host:8080/a@b", "http://host:8080/a@b"),  # a port, then a path with '@'
        ("mail admin@example.org", "mail admin@example.org"),
    ],
)
def test_redact_masks_the_password_of_every_uri(text, masked):
    assert redact(text) == masked


def test_redact_value_goes_through_nested_data():
    data = {"uri": SOURCES["rtsp"], "list": [SOURCES["gst"], 3], "n": 1.5, "t": (SOURCES["rtsp"],)}
    assert SECRET not in json.dumps(redact_value(data)) and redact_value(data)["n"] == 1.5


def _everything_written(tmp_path, outputs):
    """Every byte the run left: its files raw, every message of its recordings decoded, and its outputs."""
    found = []
    for path in tmp_path.rglob("*"):
        if path.is_file():
            found.append((str(path), path.read_bytes()))
            if path.name.endswith(".mcap"):
                with open(path, "rb") as fh:
                    reader = make_reader(fh)
                    for _s, channel, msg in reader.iter_messages():
                        found.append((f"{path}:{channel.topic}", msg.data))
                    found += [(f"{path}:metadata", repr(m.metadata).encode()) for m in reader.iter_metadata()]
    return found + [(name, text.encode()) for name, text in outputs.items()]


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(SOURCES))
def test_a_secret_in_the_source_uri_is_in_no_file_log_metric_or_export(tmp_path, kind):
    sets = dev_sets(
        tmp_path,
        f'metrics.textfile="{tmp_path / "textfile" / "rams.prom"}"',
        "daemon.status_interval_s=0.3",
        "source.reconnect_initial_s=0.3",
        "recording.max_file_s=2",  # rotated files: the header of each one too
    )
    (tmp_path / "textfile").mkdir()
    run = subprocess.run(
        RAMS + ["run", "--config", "/dev/null", *sets, "--source", SOURCES[kind], "--duration", "5"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 75, run.stderr[-2000:]  # no frame from the (absent) camera: try again later
    outputs = {"run stdout": run.stdout, "run stderr": run.stderr}
    recordings = sorted((tmp_path / "rec").glob("rams-*.mcap"))
    assert recordings
    assert ":***@127.0.0.1" in run.stderr  # the URI is logged, masked
    for command in (["info", str(tmp_path / "rec")], ["status", "--runtime-dir", str(tmp_path / "run")]):
        res = subprocess.run(RAMS + command, capture_output=True, text=True, timeout=60)
        outputs[" ".join(command[:1])] = res.stdout + res.stderr
    export = subprocess.run(
        RAMS + ["export", *map(str, recordings), "--ros2", str(tmp_path / "bag"), "--storage", "sqlite3"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert export.returncode == 0, export.stderr
    outputs["export"] = export.stdout + export.stderr
    written = _everything_written(tmp_path, outputs)
    assert any(name.endswith("/rams/config") for name, _ in written)
    assert [name for name, data in written if SECRET.encode() in data] == []


def test_credentials_file_joins_the_uri_only_when_the_source_is_built(tmp_path):
    cred = tmp_path / "rtsp"
    cred.write_text("admin:p@ss:w0rd\n")
    cred.chmod(0o600)
    cfg = load_config("/dev/null", ["source.uri='rtsp://cam:554/s'", f"source.credentials_file='{cred}'"])
    assert "p@ss" not in json.dumps(cfg.to_dict())  # the configuration (and every recording of it) never has it
    source = open_source(cfg.source.uri, cfg.source)
    assert "rtsp://admin:p%40ss%3Aw0rd@cam:554/s" in source.pipeline_text
    assert with_credentials("rtsp://other:x@cam/s", "admin:y") == "rtsp://other:x@cam/s"  # its own userinfo wins


def test_credentials_file_from_the_systemd_credentials_directory(tmp_path, monkeypatch):
    (tmp_path / "rtsp").write_text("admin:S3cret")
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(tmp_path))
    cfg = load_config(
        "/dev/null", ["source.uri='rtsp://cam/s'", "source.credentials_file='${CREDENTIALS_DIRECTORY}/rtsp'"]
    )
    assert "admin:S3cret@cam" in open_source(cfg.source.uri, cfg.source).pipeline_text
    monkeypatch.delenv("CREDENTIALS_DIRECTORY")
    with pytest.raises(ConfigError, match="(?s)source.credentials_file.*not set"):
        open_source(cfg.source.uri, cfg.source)


@pytest.mark.parametrize("content", ["", "no-colon\n", ":password-only\n"])
def test_a_malformed_credentials_file_is_a_configuration_error(tmp_path, content):
    cred = tmp_path / "rtsp"
    cred.write_text(content)
    cfg = load_config("/dev/null", ["source.uri='rtsp://cam/s'", f"source.credentials_file='{cred}'"])
    with pytest.raises(ConfigError, match="expected one line user:password"):
        open_source(cfg.source.uri, cfg.source)
    with pytest.raises(ConfigError, match="absolute path"):
        load_config("/dev/null", ["source.credentials_file='relative/rtsp'"])
