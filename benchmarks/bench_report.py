"""swas_report throughput and peak memory over a generated recording.

    .venv/bin/python benchmarks/bench_report.py [--messages 1000000]

Writes one RAMS recording with N /rams/inference messages (3 detections each,
ground truth on every 10th frame; ``--schema-version 1`` writes the old layout),
then streams it through the report in a subprocess and prints messages/s and
the subprocess's peak RSS.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
from rams_daemon.recording import schemas  # noqa: E402

TIERS = ("NANO", "SMALL", "MEDIUM")


def generate(path: Path, n: int, version: int = schemas.SCHEMA_VERSION) -> None:
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="rams")
        ch = {}
        for topic in (schemas.INFERENCE, schemas.GROUND_TRUTH, schemas.CONFIG):
            name, data = schemas.schema_data(topic, version)
            ch[topic] = w.register_channel(
                topic, "json", w.register_schema(name, "jsonschema", data), metadata={"schema_version": str(version)}
            )
        gt = json.dumps({"label": "person", "kitti_type": "Pedestrian", "box": [100, 50, 140, 150], "ignore": False})
        for i in range(1, n + 1):
            t = i * 33_333_333
            if i % 10 == 0:
                w.add_message(ch[schemas.GROUND_TRUTH], t, f'{{"seq":{i},"source":"gen","objects":[{gt}]}}'.encode(), t)
            tier = TIERS[(i // 50) % 3]
            stamp = f'{{"sec":{t // 10**9},"nsec":{t % 10**9}}}'
            times = (
                f'"capture_ns":{t},"inference_ns":{t}'
                if version == 1
                else f'"capture_time":{stamp},"inference_time":{stamp}'
            )
            w.add_message(
                ch[schemas.INFERENCE],
                t,
                (
                    f'{{"seq":{i},{times},"source":"gen","frame_w":1242,"frame_h":375,'
                    f'"tier":"{tier}","policy":"safety2","R":0.3,"stalled":false,"probe":false,'
                    f'"latency_ms":{{"pre":1.0,"infer":{20 + i % 7},"post":0.5}},"detections":['
                    f'{{"label":"person","class_id":0,"conf":0.8,"box":[101,52,139,149]}},'
                    f'{{"label":"car","class_id":2,"conf":0.7,"box":[400,150,520,230]}},'
                    f'{{"label":"car","class_id":2,"conf":0.4,"box":[700,160,760,210]}}],"vru":true}}'
                ).encode(),
                t,
            )
        w.finish()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--messages", type=int, default=1_000_000)
    ap.add_argument(
        "--schema-version",
        type=int,
        default=None,
        help="layout of the generated file (default: the current one; 1 reads the old layout)",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "big.mcap"
        t0 = time.perf_counter()
        generate(path, args.messages, args.schema_version or schemas.SCHEMA_VERSION)
        print(
            f"generated {args.messages} inference messages ({path.stat().st_size / 2**20:.1f} MiB) "
            f"in {time.perf_counter() - t0:.0f} s"
        )
        t0 = time.perf_counter()
        res = subprocess.run(
            [sys.executable, str(REPO / "tools" / "swas_report.py"), str(path), "--json"],
            capture_output=True,
            text=True,
        )
        elapsed = time.perf_counter() - t0
        if res.returncode:
            raise SystemExit(res.stderr)
        peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        run = json.loads(res.stdout)["runs"][0]
        print(
            f"swas_report: {run['N']} inference messages in {elapsed:.1f} s = "
            f"{run['N'] / elapsed:,.0f} messages/s; peak RSS {peak_mib:.0f} MiB"
        )


if __name__ == "__main__":
    main()
