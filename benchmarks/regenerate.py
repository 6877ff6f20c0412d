"""Run the benchmarks and regenerate docs/benchmarks.md from their output, so its figures cannot go stale.

    .venv/bin/python benchmarks/regenerate.py [--only NAME ...] [--long] [--list] [--doc-only]

Each benchmark below runs as its own process with the arguments shown; what
it prints (tables of medians with their spread over alternating rounds) is
kept, with the date, the commit, the load average before and after and the
seconds it took, in benchmarks/results/NAME.json. docs/benchmarks.md is then
written from benchmarks/benchmarks.md.in, one section per benchmark, from
every stored result, so a section run earlier keeps its own date and load
rather than borrowing another's. Quick ones run by default; ``--long`` adds
the ones that take many minutes (memory over an hour, the fail-safe under
load for ten), ``--only`` picks some by name, ``--doc-only`` rewrites the
document from the stored results alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import string
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = HERE / "results"
TEMPLATE = HERE / "benchmarks.md.in"
DOC = REPO / "docs" / "benchmarks.md"


@dataclass(frozen=True)
class Bench:
    name: str
    args: tuple[str, ...]  # the script, then its arguments
    long: bool = False
    root: bool = False  # needs root (a real small filesystem)

    @property
    def command(self) -> str:
        return " ".join((".venv/bin/python", f"benchmarks/{self.args[0]}", *self.args[1:]))


BENCHES = [
    Bench("layout_accuracy", ("bench_layout.py", "accuracy", "--overlaps", "0,0.05,0.1,0.2")),
    Bench("layout_cpu", ("bench_layout.py", "latency", "--cpu", "--rounds", "8", "--frames", "20")),
    Bench("layout_wall", ("bench_layout.py", "latency", "--rounds", "8", "--frames", "20")),
    Bench("layout_demo", ("bench_layout.py", "vtest", "--frames", "100")),
    Bench("layout_policy", ("bench_layout.py", "policy")),
    Bench("region", ("bench_region.py", "--frames", "300", "--rounds", "3")),
    Bench("tiers", ("bench_tiers.py", "--frames", "30")),
    Bench("threads", ("bench_threads.py", "--rounds", "5", "--frames", "8")),
    Bench("interleave", ("bench_interleave.py", "--rounds", "16")),
    Bench("overhead", ("bench_overhead.py", "--rounds", "7", "--frames", "10", "--source", "demo")),
    Bench("daemon", ("bench_daemon.py", "--rounds", "5")),
    Bench("overlap", ("bench_overlap.py", "--rounds", "5")),
    Bench("spare_core", ("bench_spare_core.py", "--rounds", "4")),
    Bench("fused_input", ("bench_fused_input.py", "--rounds", "5", "--frames", "10", "--source", "kitti")),
    Bench("int8", ("bench_int8.py", "--out-dir", "/tmp/rams-bench-int8", "--rounds", "5")),
    Bench("controller", ("bench_controller.py", "--steps", "20000", "--monitor-s", "10")),
    Bench("recording", ("bench_recording.py", "--seconds", "10", "--rounds", "3")),
    Bench("damage", ("bench_damage.py",)),
    Bench("report", ("bench_report.py",)),
    Bench("fleet", ("bench_fleet.py",)),
    Bench("sweep", ("bench_sweep.py",)),
    Bench("live", ("bench_live.py", "--rounds", "10", "--frames", "40")),
    Bench("live_stalled", ("bench_live.py", "--stalled", "40")),
    Bench("config_fuzz", ("bench_config_fuzz.py", "--after", ".")),
    Bench("retention_smallfs", ("bench_retention_smallfs.py",), root=True),
    Bench("failsafe", ("bench_failsafe.py", "--seconds", "600"), long=True),
    Bench("memory", ("bench_memory.py", "--minutes", "60", "--fit-after", "5"), long=True),
]


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def commit() -> str:
    """The commit, and "+uncommitted changes" when the tree (untracked files too) differs from it."""
    rev = _git("rev-parse", "--short=12", "HEAD").strip() or "unknown"
    dirty = _git("status", "--porcelain", "--", ".", ":!docs/benchmarks.md", ":!benchmarks/results").strip()
    return rev + (" +uncommitted changes" if dirty else "")


def load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


class BenchFailed(Exception):
    """A benchmark exited non-zero; its stored result, if any, is kept."""


def run(bench: Bench) -> dict:
    """Run one benchmark; its output and the conditions it ran under."""
    started, load_before, t0, source = datetime.now(timezone.utc), load(), time.monotonic(), commit()
    res = subprocess.run([sys.executable, str(HERE / bench.args[0]), *bench.args[1:]], capture_output=True, text=True)
    if res.returncode != 0:
        raise BenchFailed(f"{bench.name}: exit {res.returncode}\n{res.stderr[-3000:]}")
    return {
        "command": bench.command,
        "output": res.stdout.strip(),
        "date": f"{started:%Y-%m-%d %H:%M} UTC",
        "commit": source,  # the tree it started from, not one committed while it ran
        "load": f"{load_before} before, {load()} after (1/5/15 min)",
        "seconds": round(time.monotonic() - t0),
    }


def machine() -> str:
    import cv2
    import onnxruntime

    cores = os.cpu_count()
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (
        f"{platform.machine()}, {cores} cores, {mem:.0f} GiB, {platform.python_implementation()} "
        f"{platform.python_version()}, onnxruntime {onnxruntime.__version__}, OpenCV {cv2.__version__}"
    )


def blocks() -> dict[str, string.Template]:
    text = TEMPLATE.read_text()
    parts = re.split(r"^=== (\S+) ===$", text, flags=re.M)
    return {name: string.Template(body.strip("\n")) for name, body in zip(parts[1::2], parts[2::2])}


def as_markdown(output: str) -> str:
    """A benchmark's output as Markdown: its tables as they are, each run of two or more other
    lines (column-aligned text, a list of counts) in a text block, which keeps its line breaks."""
    runs: list[tuple[bool, list[str]]] = []
    for line in output.splitlines():
        table = line.startswith("|")
        if runs and runs[-1][0] == table:
            runs[-1][1].append(line)
        else:
            runs.append((table, [line]))
    parts = []
    for table, lines in runs:
        text = "\n".join(lines).strip("\n")
        if not table and len(text.splitlines()) > 1:
            text = f"```text\n{text}\n```\n"
        parts.append(text)
    return "\n\n".join(parts)


def section(bench: Bench, body: string.Template, result: dict | None) -> str:
    if result is None:
        shown = f"Not run yet: `{bench.command}`" + (" (as root)" if bench.root else "")
        return body.safe_substitute(command=bench.command, output=shown, when="")
    when = f"{result['date']}, commit {result['commit']}, load average {result['load']}, {result['seconds']} s."
    return body.substitute(command=bench.command, output=as_markdown(result["output"]), when=when)


def write_doc() -> Path:
    parts = blocks()
    sections = [
        section(b, parts[b.name], json.loads(p.read_text()) if (p := RESULTS / f"{b.name}.json").exists() else None)
        for b in BENCHES
    ]
    head = parts["head"].substitute(machine=machine(), generated=f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC")
    DOC.write_text(head + "\n\n" + "\n\n".join(sections) + "\n")
    return DOC


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=[b.name for b in BENCHES], metavar="NAME")
    ap.add_argument("--long", action="store_true", help="also the benchmarks that take many minutes")
    ap.add_argument("--list", action="store_true", help="print the benchmarks and their commands")
    ap.add_argument("--doc-only", action="store_true", help="rewrite the document from the stored results")
    args = ap.parse_args()
    if args.list:
        for b in BENCHES:
            print(f"{b.name:<18} {'long ' if b.long else ''}{'root ' if b.root else ''}{b.command}")
        return
    RESULTS.mkdir(exist_ok=True)
    failed = []
    if not args.doc_only:
        for b in BENCHES:
            if args.only and b.name not in args.only:
                continue
            if not args.only and (b.long and not args.long or b.root and os.geteuid() != 0):
                continue
            print(f"{b.name}: {b.command}", file=sys.stderr, flush=True)
            try:
                result = run(b)
            except BenchFailed as exc:  # the others still run; the document keeps this one's last result
                print(exc, file=sys.stderr, flush=True)
                failed.append(b.name)
                continue
            (RESULTS / f"{b.name}.json").write_text(json.dumps(result, indent=1) + "\n")
            print(f"{b.name}: {result['seconds']} s, load {result['load']}", file=sys.stderr, flush=True)
    print(f"wrote {write_doc()}", file=sys.stderr)
    if failed:
        raise SystemExit(f"failed: {' '.join(failed)}")


if __name__ == "__main__":
    main()
