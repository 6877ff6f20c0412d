"""Live view: a real Foxglove WebSocket client on 127.0.0.1 against a real daemon on the demo clip."""

import asyncio
import importlib.util
import json
import socket
import sys
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader
from structlog.testing import capture_logs

from assets import asset, dev_overrides
from foxglove_client import SUBPROTOCOLS, watch

from rams_daemon import live
from rams_daemon.config import LiveConfig, config_from_dict
from rams_daemon.daemon import Daemon, RunOptions, effective_config
from rams_daemon.errors import ConfigError, UnavailableError
from rams_daemon.recording import schemas
from rams_daemon.systemd import Notifier

needs_sdk = pytest.mark.skipif(
    importlib.util.find_spec("foxglove") is None, reason="the live view needs the `live` extra (foxglove-sdk)"
)


def recorded(directory: Path, topic: str) -> list[dict]:
    out = []
    for f in sorted(directory.glob("rams-*.mcap")):
        with open(f, "rb") as fh:
            out += [json.loads(m.data) for _, ch, m in make_reader(fh).iter_messages(topics=[topic])]
    return out


@pytest.mark.slow
@needs_sdk
def test_client_receives_advertised_channels_and_live_inference_of_a_real_run(tmp_path):
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp_path)
        + [
            "live.enabled=true",
            "live.port=0",
            "live.image_rate_hz=5",
            'calibration.mode="fixed"',
            "source.loop=true",
            "daemon.status_interval_s=0.5",
        ],
        source=f"file:{asset('media', 'vtest.avi')}",
    )
    daemon = Daemon(opts, effective_config(opts), Notifier(environ={}))
    daemon.start()
    (sink,) = [s for s in daemon.sinks if isinstance(s, live.LiveSink)]
    loop = threading.Thread(target=daemon.run)
    loop.start()

    def done(s):
        infer = s.messages.get(schemas.INFERENCE, [])
        return (
            any(m["detections"] for _, m in infer)
            and len(infer) >= 5
            and all(s.messages.get(t) for t in (schemas.IMAGE, schemas.ANNOTATIONS, schemas.PRESSURE))
        )

    try:
        session = asyncio.run(watch(f"ws://127.0.0.1:{sink.port}", done, timeout_s=120))
    finally:
        daemon.stop_event.set()
        loop.join(timeout=60)
        daemon.shutdown()

    assert session.subprotocol in SUBPROTOCOLS
    advertised = {ch["topic"]: ch for ch in session.channels.values()}
    assert set(advertised) == set(live.TOPICS)
    for topic, ch in advertised.items():  # the recording's own schemas, byte for byte
        name, data = schemas.schema_data(topic)
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("json", "jsonschema", name)
        assert json.loads(ch["schema"]) == json.loads(data)
    assert done(session), {t: len(m) for t, m in session.messages.items()}

    live_infer = session.messages[schemas.INFERENCE]
    log_time, first = next((lt, m) for lt, m in live_infer if m["detections"])
    assert (
        log_time == first["capture_time"]["sec"] * 10**9 + first["capture_time"]["nsec"]
        and first["frame_w"] == 768
        and first["frame_h"] == 576
    )
    assert first["tier"] in ("NANO", "SMALL", "MEDIUM") and first["latency_ms"]["infer"] > 0
    assert any(d["label"] == "person" for _, m in live_infer for d in m["detections"])
    # the same step as the recording wrote it (only the publication stamp differs)
    by_seq = {m["seq"]: m for m in recorded(tmp_path / "rec", schemas.INFERENCE)}
    for _, m in live_infer:
        rec = by_seq[m["seq"]]
        assert {**m, "inference_time": 0} == {**rec, "inference_time": 0}
    _, image = session.messages[schemas.IMAGE][0]
    assert image["format"] == "jpeg" and image["timestamp"]["sec"] > 0 and len(image["data"]) > 1000
    _, pressure = session.messages[schemas.PRESSURE][0]
    assert 0.0 <= pressure["R"] and pressure["schema_version"] == schemas.SCHEMA_VERSION
    # images at live.image_rate_hz while the recording records none
    assert recorded(tmp_path / "rec", schemas.IMAGE) == []


@needs_sdk
def test_non_loopback_bind_is_explicit_and_warns():
    assert config_from_dict({}).live.bind == "127.0.0.1" and not config_from_dict({}).live.enabled
    with capture_logs() as logs:
        sink = live.LiveSink(LiveConfig(enabled=True, bind="0.0.0.0", port=0), source="test")
    sink.close()
    assert [e for e in logs if e["log_level"] == "warning" and "non-loopback" in e["event"]]
    with capture_logs() as logs:
        sink = live.LiveSink(LiveConfig(enabled=True, port=0), source="test")
    sink.close()
    assert not [e for e in logs if e["log_level"] == "warning"]


@needs_sdk
def test_port_in_use_leaves_the_daemon_running_without_live_view():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        with capture_logs() as logs:
            sink = live.from_config(LiveConfig(enabled=True, port=busy.getsockname()[1]), source="test")
    assert sink is None
    assert [e for e in logs if e["log_level"] == "error" and "live view not started" in e["event"]]


def test_bad_bind_address_is_a_config_error():
    with pytest.raises(ConfigError, match="live.bind: expected an IP address"):
        config_from_dict({"live": {"bind": "my laptop"}})


def test_missing_extra_is_a_config_error_naming_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    with pytest.raises(ConfigError, match=r"live.enabled: .*foxglove-sdk.*rams-daemon\[live\]"):
        config_from_dict({"live": {"enabled": True}})
    config_from_dict({"live": {"enabled": False}})  # off: the extra is not needed
    with pytest.raises(UnavailableError, match=r"rams-daemon\[live\]"):
        live.LiveSink(LiveConfig(enabled=True, port=0), source="test")
