"""``rams info DIR`` and ``rams report DIR`` on a day of recordings against the decode floor; the CRC checks' cost.

    .venv/bin/python benchmarks/bench_report.py [--dir /tmp/rams-day] [--messages 1.7e6] [--files 144]
                                                [--rounds 3]

Generates one device's day once into --dir (outside the repo): --files rotated
files (144: the daemon's 10-minute files) written by the real Recorder
(tests/fleet_data.py: inference at about 10 fps, ground truth on half the
frames, pressure every third frame, events), about --messages in all. Then
--rounds rounds, each pass once per round in a fresh process, the order
reversed every other round:

- ``rams info DIR``: the real command (run through runpy), timed from its
  start to its exit, start-up included;
- ``rams report DIR --json``: the same way;
- floor: mcap's reader with ``validate_crcs=True`` and a msgspec JSON decode of
  every message, timed the same way (a whole process).

Then what checking the CRCs (chunk, data section, summary) costs: one process
reads every file with RecordingReader, decoding every message (what ``rams
info`` reads), alternately with ``validate_crcs`` on and off, --rounds times
each; CPU seconds, so the other work on a shared machine does not enter the
difference.

Prints Markdown on stdout (what benchmarks/regenerate.py keeps): per pass the
median msgs/s with the min-max over rounds, the median of the per-round ratios
to the floor (with their min-max) and each process's own peak RSS (VmHWM:
ru_maxrss would also count the parent it was started from); then the CRC
checks' cost. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

MSGS_PER_FRAME = 1.83  # inference + ground truth on half the frames + pressure every third

HWM = """
import atexit, sys
def _hwm():
    with open("/proc/self/status") as fh:  # VmHWM: this program's own peak (ru_maxrss also counts the parent's)
        print("HWM", int(next(ln for ln in fh if ln.startswith("VmHWM:")).split()[1]) / 1024, file=sys.stderr)
atexit.register(_hwm)
"""

COMMAND = (
    HWM
    + """
import runpy
sys.argv = ["rams", *sys.argv[1:]]
runpy.run_module("rams_daemon", run_name="__main__")
"""
)

FLOOR = (
    HWM
    + """
import glob
import msgspec
from mcap.reader import NonSeekingReader
decode = msgspec.json.Decoder().decode
for p in sorted(glob.glob(sys.argv[1] + "/*.mcap")):
    with open(p, "rb") as fh:
        for _s, _c, m in NonSeekingReader(fh, validate_crcs=True).iter_messages(log_time_order=False):
            decode(m.data)
"""
)

CRC = """
import gc, glob, json, statistics, sys, time
from rams_daemon.recording.read import RecordingReader
paths = sorted(glob.glob(sys.argv[1] + "/*.mcap"))
cpu = {True: [], False: []}
for _ in range(int(sys.argv[2])):
    for crc in (True, False):
        gc.collect()
        t0 = time.process_time()
        for p in paths:
            for _ in RecordingReader(p, validate_crcs=crc).messages():
                pass
        cpu[crc].append(time.process_time() - t0)
print(json.dumps({"on": cpu[True], "off": cpu[False]}))
"""


def generate(root: Path, messages: float, files: int) -> list[Path]:
    from fleet_data import write_host_day

    from rams_daemon.logsetup import configure

    configure("error")
    done = root / "day.json"
    if done.is_file() and json.loads(done.read_text()) == {"messages": messages, "files": files}:
        return sorted(root.glob("*.mcap"))
    shutil.rmtree(root, ignore_errors=True)
    frames = int(messages / MSGS_PER_FRAME / files) + 1
    fps = frames * files / 86_400
    t0 = time.perf_counter()
    out = write_host_day(root / "w", "pi5-day", 0, files, frames, seed=1, fps=fps)
    for p in out:
        p.rename(root / p.name)
    shutil.rmtree(root / "w")
    done.write_text(json.dumps({"messages": messages, "files": files}))
    print(f"generated {files} files with the Recorder in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return sorted(root.glob("*.mcap"))


def timed(cmd: list[str]) -> tuple[float, float, str]:
    """(wall seconds, peak RSS MiB as the child printed it, stdout) of a whole child process."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        actions = [(os.POSIX_SPAWN_DUP2, out.fileno(), 1), (os.POSIX_SPAWN_DUP2, err.fileno(), 2)]
        t0 = time.perf_counter()
        pid = os.posix_spawn(cmd[0], cmd, env, file_actions=actions)
        _pid, status = os.waitpid(pid, 0)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        errors = err.read().decode()
        if os.waitstatus_to_exitcode(status):
            raise SystemExit(errors[-3000:])
        hwm = [float(ln.split()[1]) for ln in errors.splitlines() if ln.startswith("HWM ")]
        return wall, hwm[-1] if hwm else 0.0, out.read().decode()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", type=Path, default=Path("/tmp/rams-day"))
    ap.add_argument("--messages", type=float, default=1.7e6)
    ap.add_argument("--files", type=int, default=144)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    paths = generate(args.dir, args.messages, args.files)
    size = sum(p.stat().st_size for p in paths)
    py = sys.executable
    total = sum(count(p) for p in paths)
    floor_name = "floor: mcap `validate_crcs` + msgspec"
    passes = {
        "`rams info DIR` (decodes every message)": [py, "-c", COMMAND, "info", str(args.dir)],
        "`rams report DIR --json`": [py, "-c", COMMAND, "report", str(args.dir), "--json"],
        floor_name: [py, "-c", FLOOR, str(args.dir)],
    }
    rates: dict[str, list[float]] = {k: [] for k in passes}
    rss: dict[str, float] = dict.fromkeys(passes, 0.0)
    loads = []
    for r in range(args.rounds):
        for name in list(passes) if r % 2 == 0 else list(reversed(passes)):
            loads.append(os.getloadavg()[0])
            wall, peak, _out = timed(passes[name])
            rates[name].append(total / wall)
            rss[name] = max(rss[name], peak)
            print(f"  round {r + 1}: {name}: {rates[name][-1]:,.0f} msgs/s", file=sys.stderr, flush=True)
    print(
        f"{len(paths)} files, {total:,} messages, {size / 2**20:.0f} MiB; {args.rounds} rounds, load average "
        f"{min(loads):.1f}-{max(loads):.1f} at the passes' starts; {os.cpu_count()} cores. Whole processes, "
        "start-up included; medians over the rounds (min-max), ratios per round to the floor of the same round."
    )
    print()
    print("| pass | msgs/s | / floor | peak RSS MiB |")
    print("|---|---:|---:|---:|")
    for name, got in rates.items():
        ratios = [a / b for a, b in zip(got, rates[floor_name])]
        print(f"| {name} | {spread(got, ',.0f')} | {spread(ratios, '.2f')} | {rss[name]:.0f} |")
    _w, _r, out = timed([py, "-c", CRC, str(args.dir), str(args.rounds)])
    cpu = json.loads(out)
    on, off = min(cpu["on"]), min(cpu["off"])
    print()
    print(
        "| CRC checks (chunk, data section, summary), reader decoding every message | CPU s, fastest round "
        "| rounds | cost |"
    )
    print("|---|---:|---|---|")
    print(f"| checked | {on:.2f} | {', '.join(f'{x:.2f}' for x in cpu['on'])} | |")
    print(
        f"| not checked | {off:.2f} | {', '.join(f'{x:.2f}' for x in cpu['off'])} "
        f"| {on - off:.2f} s, {100 * (on - off) / on:.1f} % of the read, "
        f"{size / 2**20 / max(on - off, 1e-9):,.0f} MiB/s of file |"
    )


def spread(xs: list[float], fmt: str) -> str:
    """The median with the min-max."""
    return f"{statistics.median(xs):{fmt}} ({min(xs):{fmt}}-{max(xs):{fmt}})"


def count(path: Path) -> int:
    from rams_daemon.recording.read import RecordingReader

    reader = RecordingReader(path)
    for _ in reader.messages([]):
        pass
    return reader.count


if __name__ == "__main__":
    main()
