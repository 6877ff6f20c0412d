"""Live view: real Foxglove WebSocket clients (Python, the npm library, Foxglove Studio) on 127.0.0.1
against a real daemon on the demo clip, in this process or as ``rams run``."""

import asyncio
import importlib.util
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from prometheus_client.parser import text_string_to_metric_families
from structlog.testing import capture_logs

from assets import RAMS, REPO, asset, dev_overrides, dev_sets
from foxglove_client import SUBPROTOCOLS, stall, watch

from rams_daemon import live
from rams_daemon.config import LiveConfig, config_from_dict
from rams_daemon.daemon import Daemon, RunOptions, effective_config
from rams_daemon.errors import ConfigError, UnavailableError
from rams_daemon.recording import messages, schemas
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
        infer = s.messages.get(messages.INFERENCE, [])
        return (
            any(m["detections"] for _, m in infer)
            and len(infer) >= 5
            and len(s.messages.get(messages.IMAGE, [])) >= 3
            and all(s.messages.get(t) for t in (messages.ANNOTATIONS, messages.PRESSURE, *live.LATCHED))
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

    live_infer = session.messages[messages.INFERENCE]
    log_time, first = next((lt, m) for lt, m in live_infer if m["detections"])
    assert (
        log_time == first["capture_time"]["sec"] * 10**9 + first["capture_time"]["nsec"]
        and first["frame_w"] == 768
        and first["frame_h"] == 576
    )
    assert first["tier"] in ("NANO", "SMALL", "MEDIUM") and first["latency_ms"]["infer"] > 0
    assert_paired(session)
    assert any(d["label"] == "person" for _, m in live_infer for d in m["detections"])
    # the same step as the recording wrote it (only the publication stamp differs)
    by_seq = {m["seq"]: m for m in recorded(tmp_path / "rec", messages.INFERENCE)}
    for _, m in live_infer:
        rec = by_seq[m["seq"]]
        assert {**m, "inference_time": 0} == {**rec, "inference_time": 0}
    _, image = session.messages[messages.IMAGE][0]
    assert image["format"] == "jpeg" and image["timestamp"]["sec"] > 0 and len(image["data"]) > 1000
    _, pressure = session.messages[messages.PRESSURE][0]
    assert 0.0 <= pressure["R"] and pressure["schema_version"] == messages.SCHEMA_VERSION
    # images at live.image_rate_hz while the recording records none
    assert recorded(tmp_path / "rec", messages.IMAGE) == []
    # the header the recording starts with, latched: this client subscribed after it was published
    for topic in live.LATCHED:
        assert [m for _, m in session.messages[topic]][-1] == recorded(tmp_path / "rec", topic)[0]
    assert session.messages[messages.CONFIG][-1][1]["config"]["live"]["max_clients"] == 4


def assert_paired(session):
    """Each image is followed at once by its annotations, with the image's log time and stamp:
    the order in which Foxglove's Image panel pairs them (its synchronize option)."""
    seen = [a for a in session.arrivals if a[0] in (messages.IMAGE, messages.ANNOTATIONS)]
    annotations = dict(session.messages[messages.ANNOTATIONS])
    for i, (topic, log_time) in enumerate(seen[:-1]):
        if topic == messages.IMAGE:
            assert seen[i + 1] == (messages.ANNOTATIONS, log_time), seen[i : i + 2]
            image = dict(session.messages[messages.IMAGE])[log_time]
            ann = annotations[log_time]
            assert all(a["timestamp"] == image["timestamp"] for a in ann["points"] + ann["texts"])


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


# ------------------------------------------------------------ a viewer that stops reading


def test_outbox_keeps_the_newest_frame_and_drops_images_first():
    from rams_daemon.live_relay import OTHER_DATA, Outbox, OutboxFull

    async def scenario():
        box = Outbox(limit=1000)
        box.put("advertise", None)
        box.put(b"image 1".ljust(300), 7)
        box.put(b"image 2".ljust(300), 7)  # replaces image 1, still queued
        assert box.dropped == 1 and box.size == 9 + 300
        box.put(b"data 1".ljust(300), OTHER_DATA)
        box.put(b"data 2".ljust(300), OTHER_DATA)
        box.put(b"data 3".ljust(300), OTHER_DATA)  # over the limit: the image goes first
        assert box.dropped == 2
        box.put(b"data 4".ljust(300), OTHER_DATA)  # then the oldest other message
        assert box.dropped == 3 and box.size <= box.limit
        got = [await box.get() for _ in range(4)]
        assert [g if isinstance(g, str) else g.split()[0] + g.split()[1] for g in got] == [
            "advertise",
            b"data2",
            b"data3",
            b"data4",
        ]
        with pytest.raises(OutboxFull):
            box.put("x" * 2000, None)

    asyncio.run(scenario())


def noise_image():
    """A frame JPEG cannot shrink (~300 kB): a few of them fill any socket buffer."""
    return np.random.default_rng(0).integers(0, 255, (576, 768, 3), dtype=np.uint8)


@needs_sdk
def test_close_is_prompt_while_viewers_stall():
    sink = live.LiveSink(LiveConfig(enabled=True, port=0), source="test")
    held = [stall(f"ws://127.0.0.1:{sink.port}", [messages.IMAGE, messages.INFERENCE]) for _ in range(2)]
    # and one straight at the SDK's own loopback port, past the relay
    held.append(stall(f"ws://127.0.0.1:{sink.server.port}", [messages.IMAGE]))
    image = noise_image()
    for _ in range(40):  # ~12 MB per viewer: far more than the sockets buffer
        sink._send_image(image, time.time_ns(), [])
        sink._publish(messages.INFERENCE, {"seq": 1}, time.time_ns())
        time.sleep(0.02)
    closer = threading.Thread(target=sink.close, daemon=True)
    t0 = time.monotonic()
    closer.start()
    closer.join(30)
    took = time.monotonic() - t0
    for sock in held:
        sock.close()
    assert not closer.is_alive() and took < 2.0, took  # before: close() waited for the viewers to read
    assert sink.stats()["dropped"] > 0


# ------------------------------------------------------------ `rams run` with the live view


@dataclass
class LiveRun:
    proc: subprocess.Popen
    port: int
    tmp: Path
    lines: list[str] = field(default_factory=list)  # stderr, as it comes

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def status(self) -> dict:
        try:
            return json.loads((self.tmp / "run" / "status.json").read_text())
        except (OSError, ValueError):
            return {}

    def rss_mib(self) -> float:
        with open(f"/proc/{self.proc.pid}/status") as fh:
            return int(fh.read().split("VmRSS:")[1].split()[0]) / 1024


def wait_for(pred, timeout_s=120.0, what=""):
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.1)


@contextmanager
def rams_live(tmp_path: Path, *sets: str):
    """``rams run`` on the looped demo clip with the live view on a free port."""
    clip = asset("media", "vtest.avi")
    more = ("live.enabled=true", "live.port=0", "live.image_rate_hz=5", 'calibration.mode="fixed"', "source.loop=true")
    cmd = [*RAMS, "run", "--config", "/dev/null", "--source", f"file:{clip}"]
    cmd += dev_sets(tmp_path, *more, "daemon.status_interval_s=0.5", *sets)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = LiveRun(proc, 0, tmp_path)

    def pump():
        for line in proc.stderr:  # type: ignore[union-attr]
            run.lines.append(line)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:

        def listening():
            assert proc.poll() is None, "".join(run.lines)
            for line in list(run.lines):
                if '"live view listening"' in line:
                    run.port = json.loads(line)["port"]
                    return True
            return False

        wait_for(listening, 180, "the live view to listen")
        wait_for(lambda: run.status().get("frames", 0) > 0, 120, "frames")
        yield run
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        reader.join(10)


@pytest.fixture(scope="module")
def shared_run(tmp_path_factory):
    """One ``rams run`` for the tests that only watch."""
    if importlib.util.find_spec("foxglove") is None:
        pytest.skip("the live view needs the `live` extra (foxglove-sdk)")
    with rams_live(tmp_path_factory.mktemp("live")) as run:
        yield run


def reset(sock: socket.socket) -> None:
    """Close with a TCP reset, as a crashed viewer or a dropped link leaves it."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


@pytest.mark.slow
@needs_sdk
def test_viewers_beyond_max_clients_are_refused_and_a_stalled_one_has_its_drops_counted(tmp_path):
    prom = tmp_path / "rams.prom"
    with rams_live(tmp_path, "live.max_clients=2", "live.client_queue_kib=64", f'metrics.textfile="{prom}"') as run:
        held = [stall(run.url, [messages.IMAGE, messages.INFERENCE]) for _ in range(2)]
        with pytest.raises(ConnectionError, match="503"):
            stall(run.url, [messages.INFERENCE])

        def counted():
            st = run.status().get("live") or {}
            return st.get("clients") == 2 and st.get("refused", 0) >= 1 and st.get("dropped", 0) > 0

        wait_for(counted, 120, "drops in the status")
        wait_for(lambda: prom.exists() and "rams_live_clients 2" in prom.read_text(), 30, "the metrics")
        samples = {s.name: s.value for f in text_string_to_metric_families(prom.read_text()) for s in f.samples}
        assert samples["rams_live_refused_clients_total"] >= 1 and samples["rams_live_dropped_messages_total"] > 0
        reset(held.pop())  # a slot frees when a viewer leaves
        wait_for(lambda: (run.status().get("live") or {}).get("clients") == 1, 60, "the viewer to be gone")
        got = asyncio.run(watch(run.url, lambda s: s.counts.get(messages.INFERENCE, 0) >= 3, 60, keep=False))
        assert got.counts.get(messages.INFERENCE, 0) >= 3
        reset(held.pop())


@pytest.mark.slow
@needs_sdk
def test_forty_stalled_viewers_cost_bounded_memory_and_leave_json_log_lines(tmp_path):
    # one tier: another tier's first run would add its arena (~30 MiB) to the figure
    with rams_live(tmp_path, "live.max_clients=40", "live.client_queue_kib=256", 'policy.name="fixed-nano"') as run:
        asyncio.run(watch(run.url, lambda s: s.counts.get(messages.IMAGE, 0) >= 2, 60, keep=False))  # warm
        before = run.rss_mib()
        held = [stall(run.url, [messages.IMAGE, messages.ANNOTATIONS, messages.INFERENCE]) for _ in range(40)]
        time.sleep(20)  # images at 5 Hz, every frame's inference: the queues fill
        grown = run.rss_mib() - before
        stalled = run.status().get("live")
        for sock in held:
            reset(sock)
        end = time.monotonic() + 30  # the server sees them go (then its log lines, if any, are out)
        while (run.status().get("live") or {}).get("clients", 0) and time.monotonic() < end:
            time.sleep(0.2)
        time.sleep(2)
    lines = [line for line in run.lines if line.strip()]
    plain = [line for line in lines if not line.startswith("{")]
    sdk = [line for line in lines if "live view server" in line]
    # before: about 9.4 MB per stalled viewer, and hundreds of plain-text lines each as they went
    assert grown < 80, f"RSS grew {grown:.0f} MiB with 40 stalled viewers"
    assert plain == [], (len(plain), plain[:3])
    assert len(sdk) <= 20 and len(lines) < 400, (len(sdk), len(lines))
    assert stalled is not None and stalled["clients"] == 40 and stalled["dropped"] > 0, stalled
    assert all(json.loads(line) for line in lines)


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0, reason="systemd-sandbox needs root (mount namespace)")
def test_systemctl_stop_is_prompt_while_a_live_viewer_stalls(tmp_path):
    from test_systemd_unit import dev_unit, sandbox

    with socket.socket() as probe:  # a port free now, for the unit's live view
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    unit = dev_unit(tmp_path)
    extra = f"--set live.enabled=true --set live.port={port} --set live.image_rate_hz=10 --set live.image_quality=100"
    text = "\n".join(
        line + " " + extra if line.startswith("ExecStart=") else line for line in unit.read_text().splitlines()
    )
    unit.write_text(text + "\n")
    client = f"{sys.executable} {REPO / 'tests' / 'foxglove_client.py'}"
    script = textwrap.dedent(f"""
        set -u
        u=rams.service
        show() {{ systemctl --user show $u -p "$1" --value; }}
        systemctl --user start $u
        echo "ACTIVE:$(show ActiveState)"
        {client} ws://127.0.0.1:{port} --stall /camera/image/compressed --stall /rams/inference \\
            --seconds 600 > {tmp_path}/stall.out 2>&1 &
        for i in $(seq 300); do grep -q stalled {tmp_path}/stall.out && break; sleep 0.1; done
        echo "STALLED:$(cat {tmp_path}/stall.out)"
        sleep 10  # ~20 MB of JPEG at quality 100: far more than the sockets buffer
        t0=$(date +%s%N)
        systemctl --user stop $u
        t1=$(date +%s%N)
        echo "STOP_MS:$(( (t1 - t0) / 1000000 )) RESULT:$(show Result)"
        kill %1
    """)
    res, log = sandbox(unit, script, tmp_path)
    out = res.stdout
    assert res.returncode == 0 and "ACTIVE:active" in out, out + res.stderr
    assert '"stalled"' in out, out
    stop_ms, result = out.split("STOP_MS:")[1].split()[:2]
    # before: the stop waited out TimeoutStopSec=20s, then SIGKILL, result "timeout"
    assert result == "RESULT:success", out + (log.read_text() if log.exists() else "")
    assert int(stop_ms) < 10_000, out


# ------------------------------------------------------------ the clients people use


@pytest.mark.slow
@needs_sdk
@pytest.mark.parametrize("offered", [["foxglove.websocket.v1"], ["foxglove.sdk.v1"], SUBPROTOCOLS])
def test_a_viewer_offering_either_name_of_the_protocol_connects(shared_run, offered):
    session = asyncio.run(
        watch(shared_run.url, lambda s: len(s.messages.get(messages.INFERENCE, [])) >= 3, 60, subprotocols=offered)
    )
    assert session.subprotocol == next(p for p in ("foxglove.sdk.v1", "foxglove.websocket.v1") if p in offered)
    assert len(session.messages[messages.INFERENCE]) >= 3 and session.server_info["name"] == "rams"


@pytest.mark.slow
@needs_sdk
def test_a_viewer_offering_no_foxglove_subprotocol_is_told_which(shared_run):
    with pytest.raises(ConnectionError, match="400"):
        stall(shared_run.url, [messages.INFERENCE], subprotocol="chat")


NODE = REPO / "tests" / "node"


def node_client() -> Path:
    """The npm client, installed by tools/bootstrap.sh (``npm ci`` in tests/node) or here."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        if os.environ.get("CI"):
            pytest.fail("node and npm are needed for the npm client test (tools/bootstrap.sh installs them)")
        pytest.skip("node/npm not installed")
    if not (NODE / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--silent"], cwd=NODE, check=True, timeout=600)
    return NODE / "ws_protocol_client.js"


@pytest.mark.slow
@needs_sdk
def test_the_npm_ws_protocol_client_receives_every_kind_of_topic(shared_run):
    want = [messages.IMAGE, messages.ANNOTATIONS, messages.INFERENCE, messages.CALIBRATION, messages.CONFIG]
    res = subprocess.run(
        ["node", str(node_client()), shared_run.url, "90", *want], capture_output=True, text=True, timeout=180
    )
    got = json.loads(res.stdout.strip().splitlines()[-1]) if res.stdout.strip() else {}
    # before: HTTP 400, the SDK's server takes only foxglove.sdk.v1
    assert res.returncode == 0, (res.stdout, res.stderr)
    assert got["subprotocol"] == "foxglove.websocket.v1" and got["errors"] == [], got
    assert got["serverInfo"]["name"] == "rams"
    image = got["first"][messages.IMAGE]["msg"]
    assert image["format"] == "jpeg" and image["data"] > 1000
    assert got["first"][messages.INFERENCE]["msg"]["frame_w"] == 768
    assert got["first"][messages.CALIBRATION]["msg"]["theta_high"] == shared_run.status()["theta_high"]


@pytest.mark.slow
@needs_sdk
def test_a_viewer_joining_late_gets_the_calibration_and_the_configuration(shared_run):
    wait_for(lambda: shared_run.status().get("frames", 0) > 20, 120, "the run to be well under way")
    session = asyncio.run(watch(shared_run.url, lambda s: all(s.messages.get(t) for t in live.LATCHED), 30))
    assert all(session.messages.get(t) for t in live.LATCHED), session.counts
    (_, cal), *_ = session.messages[messages.CALIBRATION]
    (_, cfg), *_ = session.messages[messages.CONFIG]
    st = shared_run.status()
    assert (cal["theta_low"], cal["theta_high"]) == (st["theta_low"], st["theta_high"])
    assert (
        cfg["config"]["live"]["enabled"] and cfg["run"]["policy"] and cfg["schema_version"] == messages.SCHEMA_VERSION
    )


VIEWER_BUILD = REPO / ".cache" / "foxglove-viewer"  # where .ci/run sets the viewer up for every test


def needs(tool: str) -> None:
    if shutil.which(tool) is None:
        if os.environ.get("CI"):
            pytest.fail(f"{tool} is needed here (tools/bootstrap.sh installs it)")
        pytest.skip(f"{tool} not installed")


@pytest.mark.slow
@needs_sdk
def test_foxglove_studio_lists_the_live_topics_and_shows_the_image_with_its_boxes(shared_run, tmp_path):
    """Foxglove Studio 1.48 (what Lichtblick forked), offline in headless Chromium, on the live view,
    with an Image panel synchronized to its annotations; read from the DOM, the screenshot kept."""
    tool = asset("tools", "foxglove-viewer")
    for name in ("node", "npm"):
        needs(name)
    build = VIEWER_BUILD  # the Studio bundle and puppeteer-core (~10 s), chromium when root and missing
    subprocess.run(["bash", str(tool / "setup.sh"), str(build)], check=True, capture_output=True, timeout=900)
    needs("chromium")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    web = subprocess.Popen([sys.executable, str(tool / "serve.py"), str(build / "www"), str(port)])
    shot = tmp_path / "studio.png"
    url = f"http://127.0.0.1:{port}/index.html?ds=foxglove-websocket&ds.url={shared_run.url}&layoutId=rams-sync"
    try:
        res = subprocess.run(
            ["node", str(NODE / "studio_live_view.js"), url, str(shot), "150000", *live.TOPICS],
            env={**os.environ, "NODE_PATH": str(build / "host" / "node_modules")},
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        web.terminate()
        web.wait(10)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    rows = got["topics"]
    assert set(rows) == set(live.TOPICS), rows  # every RAMS topic listed, with its schema name
    for topic in live.TOPICS:
        assert schemas.schema_data(topic)[0] in rows[topic]["text"], rows[topic]
    for topic in (messages.IMAGE, messages.ANNOTATIONS):  # what the Image panel subscribed to
        assert rows[topic]["count"] >= 3, rows[topic]
    # before: no connection at all (HTTP 400 to the subprotocol this Studio offers)
    assert got["consoleProblems"] == [] and "No problems found" in (got["problems"] or ""), got
    assert shot.stat().st_size > 10_000


@needs_sdk
def test_the_sdks_log_records_become_throttled_structlog_lines():
    import logging

    live.route_sdk_logs()
    sdk = logging.getLogger("foxglove.websocket.server")  # as pyo3-log names the Rust target
    with capture_logs() as logs:
        for port in range(40000, 41000):  # one per viewer address, as a disconnect storm logs them
            sdk.error("Error sending message to client 127.0.0.1:%d: Broken pipe", port)
        sdk.info("Registered client 127.0.0.1:40000")  # below warning: not logged at all
        logging.getLogger("websockets.server").error("connection handler failed")
    lines = [e for e in logs if e["event"].startswith("live view server:")]
    assert [(e["log_level"], e["sdk_logger"], e["not_logged"]) for e in lines] == [
        ("error", "foxglove.websocket.server", 0),
        ("error", "websockets.server", 0),
    ]
