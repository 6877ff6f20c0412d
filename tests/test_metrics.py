"""Metrics: the textfile a real `rams run` writes, read with prometheus_client's own parser."""

import json
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from prometheus_client.parser import text_string_to_metric_families

from assets import RAMS, asset, dev_sets

from rams_daemon.config import config_from_dict
from rams_daemon.errors import ConfigError
from rams_daemon.metrics import MetricsSink
from rams_daemon.recording import messages


def parse(path: Path) -> dict[tuple[str, tuple], float]:
    """{(sample name, sorted labels): value} of every sample in the file."""
    out = {}
    for family in text_string_to_metric_families(path.read_text()):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def by_label(samples: dict, name: str, label: str) -> dict[str, float]:
    return {dict(labels)[label]: v for (n, labels), v in samples.items() if n == name}


def recording(directory: Path) -> tuple[int, list[dict], list[dict], dict]:
    count, inference, switches, calibration = 0, [], [], {}
    for f in sorted(directory.glob("rams-*.mcap")):
        with open(f, "rb") as fh:
            for _, ch, m in make_reader(fh).iter_messages():
                count += 1
                payload = json.loads(m.data)
                if ch.topic == messages.INFERENCE:
                    inference.append(payload)
                elif ch.topic == messages.TIER_SWITCH:
                    switches.append(payload)
                elif ch.topic == messages.CALIBRATION:
                    calibration = payload
    return count, inference, switches, calibration


@pytest.mark.slow
def test_textfile_of_a_real_run_agrees_with_the_run(tmp_path):
    prom = tmp_path / "textfile" / "rams.prom"
    prom.parent.mkdir()
    args = RAMS + [
        "run",
        "--config",
        "/dev/null",
        "--max-frames",
        "30",
        "--source",
        f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}",
        *dev_sets(
            tmp_path,
            f'metrics.textfile="{prom}"',
            "daemon.status_interval_s=0.2",
            "source.dir_fps=15",
            "source.loop=true",
            'logging.format="json"',
        ),
    ]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen_running = None
    while proc.poll() is None:  # rewritten while the daemon runs, not only at the end
        if prom.exists():
            samples = parse(prom)
            if by_label(samples, "rams_state", "rams_state").get("running") == 1:
                seen_running = samples
        time.sleep(0.05)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    assert seen_running is not None, "no metrics file while the daemon ran"
    assert [p.name for p in prom.parent.iterdir()] == ["rams.prom"]  # no temporary left beside it

    samples = parse(prom)
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    recorded, inference, switches, calibration = recording(tmp_path / "rec")
    frames = by_label(samples, "rams_frames_total", "tier")
    assert set(frames) == {"NANO", "SMALL", "MEDIUM"}
    assert sum(frames.values()) == status["frames"] == len(inference) == 30
    assert {t: n for t, n in frames.items() if n} == dict(Counter(m["tier"] for m in inference))
    # the histogram saw every step, on the tier that ran it
    assert by_label(samples, "rams_inference_latency_seconds_count", "tier") == frames
    lat_sum = by_label(samples, "rams_inference_latency_seconds_sum", "tier")
    for tier, n in frames.items():
        ran = [m for m in inference if m["tier"] == tier]
        assert lat_sum[tier] == pytest.approx(sum(sum(m["latency_ms"].values()) for m in ran) / 1000)
        inf = samples[("rams_inference_latency_seconds_bucket", (("le", "+Inf"), ("tier", tier)))]
        assert inf == n
    assert samples[("rams_tier_switches_total", ())] == len(switches) - 1 == status["switches"]
    assert samples[("rams_stalls_total", ())] == status["stalls"]
    assert samples[("rams_dropped_frames_total", ())] == status["dropped"]
    assert samples[("rams_frame_errors_total", ())] == 0
    assert samples[("rams_recording_messages_total", ())] == recorded  # every message recorded, once
    assert samples[("rams_recording_degraded", ())] == 0
    assert samples[("rams_calibration_theta_low_ratio", ())] == calibration["theta_low"]
    assert samples[("rams_calibration_theta_high_ratio", ())] == calibration["theta_high"]
    assert samples[("rams_pressure_ratio", ())] == status["R"]
    assert 0 < samples[("rams_storage_free_bytes", ())] <= samples[("rams_storage_size_bytes", ())]
    assert samples[("rams_retention_deleted_files_total", ())] == 0
    assert by_label(samples, "rams_state", "rams_state") == {"starting": 0, "running": 0, "stopping": 0, "stopped": 1}
    assert by_label(samples, "rams_source_state", "rams_source_state")["connected"] == 1
    last = inference[-1]["tier"]
    assert by_label(samples, "rams_tier", "tier") == {t: int(t == last) for t in ("NANO", "SMALL", "MEDIUM")}
    tier_labels = {k for (n, labels) in samples if n.startswith("rams_") for k, _ in labels if "tier" in k}
    assert tier_labels == {"tier"}  # one label name for the tier in every metric
    info = [dict(labels) for (n, labels), v in samples.items() if n == "rams_build_info"]
    assert info and info[0]["policy"] == "safety2" and info[0]["source"].startswith("dir:")
    assert seen_running[("rams_recording_bytes", ())] > 0  # the file being written, mid-run

    # a directory that goes away: one warning, counted, the daemon's loop is not disturbed
    sink = MetricsSink(str(tmp_path / "gone" / "rams.prom"))
    sink.on_status(status)
    sink.on_status(status)
    assert (sink.writes, sink.write_errors) == (0, 2)


def test_textfile_must_be_a_prom_file():
    assert config_from_dict({}).metrics.textfile == ""  # off by default
    with pytest.raises(ConfigError, match=r"metrics.textfile: .*\*.prom"):
        config_from_dict({"metrics": {"textfile": "/var/lib/node_exporter/textfile/rams.txt"}})


NODE_EXPORTER = next(
    (p for p in ("/usr/bin/prometheus-node-exporter", "/usr/bin/node_exporter") if Path(p).exists()), None
)


@pytest.mark.skipif(NODE_EXPORTER is None, reason="node_exporter is not installed (tools/bootstrap.sh installs it)")
def test_node_exporter_serves_the_textfile_through_the_documented_link(tmp_path):
    """docs/metrics.md's set-up with Debian's node_exporter: one textfile directory, a link to /run/rams."""
    import socket
    import urllib.request

    status = {
        "state": "running", "tier": "NANO", "policy": "safety2", "source": "dir:/x", "R": 0.3, "theta_low": 0.1,
        "theta_high": 0.2, "tier_counts": {"NANO": 4}, "switches": 0, "stalls": 0, "dropped": 0, "probes": 0,
        "frame_errors": 0, "source_errors": 0, "source_state": "connected", "calibration_rejected": None,
        "recording": {"messages": 9, "dropped": 0, "bytes": 10, "degraded": None, "free_bytes": 5, "fs_bytes": 9},
    }  # fmt: skip
    run, textfiles = tmp_path / "run", tmp_path / "textfile"
    run.mkdir()
    textfiles.mkdir()
    MetricsSink(str(run / "rams.prom")).on_status(status)
    (textfiles / "rams.prom").symlink_to(run / "rams.prom")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = [NODE_EXPORTER, f"--web.listen-address=127.0.0.1:{port}", f"--collector.textfile.directory={textfiles}"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
                time.sleep(0.2)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert "node_textfile_scrape_error 0" in text
    assert 'rams_frames_total{tier="NANO"} 4' in text and "rams_pressure_ratio 0.3" in text
