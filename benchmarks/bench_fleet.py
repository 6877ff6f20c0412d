"""Fleet report throughput against the decode floor: in-process and on a Dask LocalCluster of 1 and 2 workers.

    .venv/bin/python benchmarks/bench_fleet.py [--dir /tmp/rams-fleet150] [--files 150] [--messages 184800]
                                               [--templates 4] [--rounds 3] [--workers 1,2]

Generates the fleet once into --dir (outside the repo): --templates distinct
recordings written by the real Recorder (tests/fleet_data.py), each copied
under per-device file names until there are --files files of --messages in
all (copies decode exactly like distinct files). Then --rounds rounds, each
running every pass once in a fresh process, the order reversed every other
round so no pass always runs first:

- floor: mcap's reader with ``validate_crcs=True`` and a msgspec JSON decode of
  every message (what reading these files costs at the least in Python);
- report in-process: ``build_report`` (rams_daemon.report), what ``rams report
  --json`` runs;
- report on a LocalCluster of N single-threaded worker processes, one task per
  file, partials merged as they arrive (rams_daemon/fleet/distributed.py).

Each pass's time is the work itself (after its imports); start-up is timed
apart (the in-process report's: the modules ``rams report`` loads before it
reads, the ``rams`` entry point's included; for Dask also the cluster's start),
and the ratio to the floor is given both without and with it, since a short
report is mostly start-up. Peak RSS is each process's own high-water mark
(VmHWM; ru_maxrss would also count the parent it was started from); for Dask
the client (which also hosts the scheduler and the nannies) and each worker,
with each one's CPU seconds (a worker's include its start-up); the CPU ratio
is the floor's CPU seconds over all of a pass's processes'.

Prints Markdown on stdout (what benchmarks/regenerate.py keeps): per pass the
median msgs/s with the min-max over rounds, the median of the per-round ratios
to the floor of the same round (with their min-max), start-up, CPU seconds and
peak RSS. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

MSGS_PER_FRAME = 1.83  # inference + ground truth on half the frames + pressure every third

HWM = """
def hwm():
    with open("/proc/self/status") as fh:  # VmHWM: this program's own peak (ru_maxrss also counts the parent's)
        return int(next(ln for ln in fh if ln.startswith("VmHWM:")).split()[1]) / 1024
"""

FLOOR = (
    HWM
    + """
import json, resource, sys, time
t0 = time.perf_counter()
import msgspec
from mcap.reader import NonSeekingReader
decode = msgspec.json.Decoder().decode
t1 = time.perf_counter()
u0 = resource.getrusage(resource.RUSAGE_SELF)
n = 0
for p in sys.argv[1:]:
    with open(p, "rb") as fh:
        for _s, _c, m in NonSeekingReader(fh, validate_crcs=True).iter_messages(log_time_order=False):
            decode(m.data)
            n += 1
t2 = time.perf_counter()
u = resource.getrusage(resource.RUSAGE_SELF)
cpu = u.ru_utime + u.ru_stime - u0.ru_utime - u0.ru_stime
print(json.dumps({"messages": n, "seconds": t2 - t1, "startup": t1 - t0,
                  "rss": {"process": hwm()}, "cpu": {"process": cpu}}))
"""
)

REPORT = (
    HWM
    + """
import json, resource, sys, time
t0 = time.perf_counter()
from pathlib import Path
import rams_daemon.cli  # what `rams report` loads before it reads: the entry point, then the command
from rams_daemon.report.cli import build_report
paths = [Path(p) for p in sys.argv[2:]]
workers = int(sys.argv[1])
t1 = time.perf_counter()
rss, cpu = {}, {}
u0 = resource.getrusage(resource.RUSAGE_SELF)
if workers:
    from dask.distributed import Client, LocalCluster
    from rams_daemon.fleet.distributed import build_report_on
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        t1b = time.perf_counter()
        _s, files, _r = build_report_on(cluster.scheduler_address, paths)
        t2 = time.perf_counter()
        def usage():
            import resource
            u = resource.getrusage(resource.RUSAGE_SELF)
            return hwm(), u.ru_utime + u.ru_stime
        with Client(cluster) as client:
            got = client.run(usage)
        rss.update({f"worker {i + 1}": v[0] for i, v in enumerate(got.values())})
        cpu.update({f"worker {i + 1}": v[1] for i, v in enumerate(got.values())})
    me = "client"
    startup = t1b - t0
    seconds = t2 - t1b
else:
    _s, files, _r = build_report(paths)
    t2 = time.perf_counter()
    startup, seconds = t1 - t0, t2 - t1
    me = "process"
u1 = resource.getrusage(resource.RUSAGE_SELF)
rss = {me: hwm(), **rss}
cpu = {me: u1.ru_utime + u1.ru_stime - u0.ru_utime - u0.ru_stime, **cpu}
print(json.dumps({"messages": sum(f["messages"] for f in files), "seconds": seconds, "startup": startup,
                  "rss": rss, "cpu": cpu}))
"""
)


def count(path: Path) -> int:
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as fh:
        return sum(1 for _ in NonSeekingReader(fh).iter_messages(log_time_order=False))


def generate(root: Path, files: int, messages: float, templates: int) -> list[Path]:
    from fleet_data import write_host_day

    from rams_daemon.logsetup import configure

    configure("error")
    done = root / "fleet.json"
    if done.is_file():
        meta = json.loads(done.read_text())
        if meta["files"] == files and meta["messages_wanted"] == messages:
            return [root / p for p in meta["paths"]]
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    frames = int(messages / files / MSGS_PER_FRAME) + 1
    t0 = time.perf_counter()
    made = []
    for k in range(templates):
        made += write_host_day(root / "templates" / f"t{k}", f"pi5-{k:02d}", k % 3, 1, frames, seed=k)
    counts = {p: count(p) for p in made}
    took = time.perf_counter() - t0
    print(f"generated {templates} template files with the Recorder in {took:.0f} s", file=sys.stderr)
    paths = []
    for i in range(files):
        src = made[i % templates]
        dst = root / f"rams-dev{i:03d}-{src.name.split('-', 2)[2]}"
        shutil.copyfile(src, dst)
        paths.append(dst)
    total = sum(counts[made[i % templates]] for i in range(files))
    meta = {"files": files, "messages_wanted": messages, "messages": total, "paths": [p.name for p in paths]}
    done.write_text(json.dumps(meta))
    return paths


def run(code: str, args: list[str]) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        timeout=3600,
    )
    if res.returncode:
        raise SystemExit(res.stderr[-3000:])
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", type=Path, default=Path("/tmp/rams-fleet150"))
    ap.add_argument("--files", type=int, default=150)
    ap.add_argument("--messages", type=float, default=184_800)
    ap.add_argument("--templates", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", default="1,2", help="LocalCluster sizes ('' for none)")
    args = ap.parse_args()
    paths = [str(p) for p in generate(args.dir, args.files, args.messages, args.templates)]
    size = sum(Path(p).stat().st_size for p in paths)
    floor_name = "floor: mcap `validate_crcs` + msgspec"
    passes = {floor_name: (FLOOR, paths), "report in-process (`build_report`)": (REPORT, ["0", *paths])}
    for w in filter(None, args.workers.split(",")):
        passes[f"report, LocalCluster {w} worker{'s' if w != '1' else ''}"] = (REPORT, [w, *paths])
    got: dict[str, list[dict]] = {name: [] for name in passes}
    loads = []
    for r in range(args.rounds):
        order = list(passes) if r % 2 == 0 else list(reversed(passes))
        for name in order:
            loads.append(os.getloadavg()[0])
            got[name].append(run(*passes[name]))
            m = got[name][-1]
            print(f"  round {r + 1}: {name}: {m['messages'] / m['seconds']:,.0f} msgs/s", file=sys.stderr, flush=True)
    messages = got[floor_name][0]["messages"]
    print(
        f"{len(paths)} files, {messages:,} messages, {size / 2**20:.1f} MiB; {args.rounds} rounds, "
        f"load average {min(loads):.1f}-{max(loads):.1f} at the passes' starts; {os.cpu_count()} cores. "
        "Medians over the rounds (min-max); ratios are per round, to the floor of the same round."
    )
    print()
    print("| pass | msgs/s | / floor | start-up s | / floor, start-up included | CPU s | / floor, CPU | peak RSS MiB |")
    print("|---|---:|---:|---:|---:|---|---:|---|")
    floor = got[floor_name]
    for name, runs in got.items():
        rates = [m["messages"] / m["seconds"] for m in runs]
        ratios = [f["seconds"] / m["seconds"] for m, f in zip(runs, floor)]
        whole = [(f["startup"] + f["seconds"]) / (m["startup"] + m["seconds"]) for m, f in zip(runs, floor)]
        cpu = [f["cpu"]["process"] / sum(m["cpu"].values()) for m, f in zip(runs, floor)]  # all its processes
        procs = list(runs[0]["rss"])
        cpus = " + ".join(f"{statistics.median(m['cpu'][k] for m in runs):.2f}" for k in procs)
        rss = " + ".join(f"{max(m['rss'][k] for m in runs):.0f}" for k in procs)
        who = "" if procs == ["process"] else f" ({', '.join(procs)})"
        print(
            f"| {name}{who} | {spread(rates, ',.0f')} | {spread(ratios, '.2f')} "
            f"| {statistics.median(m['startup'] for m in runs):.2f} | {spread(whole, '.2f')} "
            f"| {cpus} | {spread(cpu, '.2f')} | {rss} |"
        )


def spread(xs: list[float], fmt: str) -> str:
    """The median with the min-max."""
    return f"{statistics.median(xs):{fmt}} ({min(xs):{fmt}}-{max(xs):{fmt}})"


if __name__ == "__main__":
    main()
