"""Fleet report throughput: in-process vs a Dask LocalCluster of 1 and 2 workers, and the decode floor.

    .venv/bin/python benchmarks/bench_fleet.py [--dir /tmp/rams-fleet] [--files 100] [--messages 5e6]
                                               [--templates 4] [--skip-floor] [--limit N]

Generates the fleet once into --dir (outside the repo): --templates distinct
recordings written by the real Recorder (tests/fleet_data.py), each copied
under per-device file names until there are --files files of --messages in
all (copies decode exactly like distinct files; their headers name the
template's host). Then, over the same files: the bare decode floor (mcap
iteration + json.loads per message; orjson and msgspec too when installed),
the report in-process, and the report on LocalClusters of 1 and 2 worker
processes (cluster start-up timed apart). Prints msgs/s and the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from mcap.reader import NonSeekingReader  # noqa: E402

from fleet_data import write_host_day  # noqa: E402

from rams_daemon.fleet import fleet_report  # noqa: E402
from rams_daemon.logsetup import configure  # noqa: E402

MSGS_PER_FRAME = 1.83  # inference + ground truth on half the frames + pressure every third


def count(path: Path) -> int:
    with open(path, "rb") as fh:
        return sum(1 for _ in NonSeekingReader(fh).iter_messages(log_time_order=False))


def generate(root: Path, files: int, messages: float, templates: int) -> list[Path]:
    done = root / "fleet.json"
    if done.is_file():
        meta = json.loads(done.read_text())
        if meta["files"] == files and meta["messages_wanted"] == messages:
            return [root / p for p in meta["paths"]]
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    per_file = messages / files
    frames = int(per_file / MSGS_PER_FRAME) + 1
    t0 = time.perf_counter()
    made = []
    for k in range(templates):
        made += write_host_day(root / "templates" / f"t{k}", f"pi5-{k:02d}", k % 3, 1, frames, seed=k)
    counts = {p: count(p) for p in made}
    print(
        f"generated {templates} template files ({sum(counts.values())} msgs) with the Recorder "
        f"in {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
    )
    paths = []
    for i in range(files):
        src = made[i % templates]
        dst = root / f"rams-dev{i:03d}-{src.name.split('-', 2)[2]}"
        shutil.copyfile(src, dst)
        paths.append(dst)
    total = sum(counts[made[i % templates]] for i in range(files))
    done.write_text(
        json.dumps({"files": files, "messages_wanted": messages, "messages": total, "paths": [p.name for p in paths]})
    )
    return paths


def floor(paths: list[Path], loads) -> tuple[int, float]:
    n = 0
    t0 = time.perf_counter()
    for p in paths:
        with open(p, "rb") as fh:
            for _s, _c, msg in NonSeekingReader(fh).iter_messages(log_time_order=False):
                loads(msg.data)
                n += 1
    return n, time.perf_counter() - t0


def timed_report(paths: list[Path], scheduler=None) -> tuple[int, float]:
    t0 = time.perf_counter()
    rep = fleet_report(paths, scheduler=scheduler)
    return sum(f.messages for f in rep.files), time.perf_counter() - t0


def on_cluster(paths: list[Path], workers: int) -> tuple[int, float, float]:
    from dask.distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        start = time.perf_counter() - t0
        n, s = timed_report(paths, scheduler=c.scheduler_address)
    return n, s, start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", type=Path, default=Path("/tmp/rams-fleet"))
    ap.add_argument("--files", type=int, default=100)
    ap.add_argument("--messages", type=float, default=5e6)
    ap.add_argument("--templates", type=int, default=4)
    ap.add_argument("--skip-floor", action="store_true")
    ap.add_argument("--limit", type=int, help="measure on the first N files only (a quick side-by-side run)")
    args = ap.parse_args()
    configure("error")
    paths = generate(args.dir, args.files, args.messages, args.templates)[: args.limit]
    size = sum(p.stat().st_size for p in paths)
    print(f"fleet: {len(paths)} files, {size / 2**20:.0f} MiB in {args.dir}")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start (shared with other agents)")
    rows = []
    if not args.skip_floor:
        decoders = [("floor: mcap + json.loads", json.loads)]
        try:
            import orjson

            decoders.append(("floor: mcap + orjson.loads", orjson.loads))
        except ImportError:
            pass
        try:
            import msgspec

            decoders.append(("floor: mcap + msgspec.json", msgspec.json.Decoder().decode))
        except ImportError:
            pass
        for name, loads in decoders:
            n, s = floor(paths, loads)
            rows.append((name, n, s, None))
            print(f"{name:34}{n / s:12.0f} msgs/s  ({s:.0f} s, load {os.getloadavg()[0]:.1f})", flush=True)
    n, s = timed_report(paths)
    rows.append(("report in-process", n, s, None))
    print(f"{'report in-process':34}{n / s:12.0f} msgs/s  ({s:.0f} s, load {os.getloadavg()[0]:.1f})", flush=True)
    for w in (1, 2):
        n, s, start = on_cluster(paths, w)
        rows.append((f"report LocalCluster {w} worker(s)", n, s, start))
        print(
            f"{'report LocalCluster ' + str(w) + ' worker(s)':34}{n / s:12.0f} msgs/s  ({s:.0f} s, "
            f"cluster start {start:.1f} s, load {os.getloadavg()[0]:.1f})",
            flush=True,
        )
    rate = {name: n / s for name, n, s, _ in rows}
    one, two = rate["report LocalCluster 1 worker(s)"], rate["report LocalCluster 2 worker(s)"]
    print(f"2 workers / 1 worker: {two / one:.2f}x (target >= 1.8x)")
    if not args.skip_floor:
        print(
            f"1 worker / json floor: {one / rate['floor: mcap + json.loads']:.2f} (target >= 0.9); "
            f"in-process / json floor: {rate['report in-process'] / rate['floor: mcap + json.loads']:.2f}"
        )


if __name__ == "__main__":
    main()
