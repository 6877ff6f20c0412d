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
from rams_daemon.recording import schemas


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
    messages, inference, switches, calibration = 0, [], [], {}
    for f in sorted(directory.glob("rams-*.mcap")):
        with open(f, "rb") as fh:
            for _, ch, m in make_reader(fh).iter_messages():
                messages += 1
                payload = json.loads(m.data)
                if ch.topic == schemas.INFERENCE:
                    inference.append(payload)
                elif ch.topic == schemas.TIER_SWITCH:
                    switches.append(payload)
                elif ch.topic == schemas.CALIBRATION:
                    calibration = payload
    return messages, inference, switches, calibration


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
    messages, inference, switches, calibration = recording(tmp_path / "rec")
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
    assert samples[("rams_recording_messages_total", ())] == messages  # every message recorded, once
    assert samples[("rams_recording_degraded", ())] == 0
    assert samples[("rams_calibration_theta_low", ())] == calibration["theta_low"]
    assert samples[("rams_calibration_theta_high", ())] == calibration["theta_high"]
    assert samples[("rams_pressure", ())] == status["R"]
    assert by_label(samples, "rams_state", "rams_state") == {"starting": 0, "running": 0, "stopping": 0, "stopped": 1}
    assert by_label(samples, "rams_source_state", "rams_source_state")["connected"] == 1
    last = inference[-1]["tier"]
    assert by_label(samples, "rams_tier", "rams_tier")[last] == 1
    info = [dict(labels) for (n, labels), v in samples.items() if n == "rams_info"]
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
