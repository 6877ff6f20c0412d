"""Recordings retention deletes on a filesystem smaller than ``min_free_bytes`` (needs root).

    sudo .venv/bin/python benchmarks/bench_retention_smallfs.py [--size-mib 3] [--files 5]

Mounts a real tmpfs of ``--size-mib`` (far below the 512 MiB default floor),
records ``--files`` files with the default retention settings, each rotated
by size, and prints how many closed files were deleted and whether the last
one survived. Runs against whichever ``rams_daemon`` is importable.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
from pathlib import Path

from rams_daemon.config import RecordingConfig
from rams_daemon.logsetup import configure
from rams_daemon.recording import Recorder, messages


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size-mib", type=int, default=3)
    ap.add_argument("--files", type=int, default=5)
    args = ap.parse_args()
    configure("error")
    mnt = Path(tempfile.mkdtemp(prefix="rams-smallfs-"))
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={args.size_mib}m", "tmpfs", str(mnt)], check=True)
    try:
        cfg = RecordingConfig(dir=str(mnt), max_file_bytes=64 * 1024)
        rec = Recorder(cfg, chunk_size=4096).open()
        i = 0
        while rec.stats.files_closed < args.files - 1:
            i += 1
            rec.write(messages.EVENTS, {"kind": "tick", "t": float(i), "detail": {"i": i, "pad": str(i) * 40}})
        last = rec.close()
        left = sorted(p.name for p in mnt.glob("rams-*.mcap"))
        print(
            f"tmpfs {args.size_mib} MiB, min_free_bytes {cfg.min_free_bytes}, budget {cfg.budget_bytes}: "
            f"{rec.stats.files_closed} files closed, {rec.stats.deleted_files} deleted by retention, "
            f"{len(left)} left; last file {'kept' if last is not None and last.exists() else 'DELETED'}"
        )
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
        mnt.rmdir()


if __name__ == "__main__":
    main()
