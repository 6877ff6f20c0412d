#!/usr/bin/env python3
"""SWAS report over RAMS recordings (daemon or replay).

    python tools/swas_report.py RECORDING.mcap|DIR ... [--beta 2] [--json|--csv|--latex] [--plots DIR]

Streams every file once in constant memory; truncated files are reported and
what was read before the damage is counted. One row per run (its run id):
rotated files of a run merge, different runs never do; each row is labelled
by what differs (``safety2 +probe @ profile:heavy``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rams_daemon.errors import RamsError  # noqa: E402
from rams_daemon.report import build_report  # noqa: E402
from rams_daemon.report.render import markdown, to_csv, to_json, to_latex  # noqa: E402


def expand(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        if p.is_dir():
            out += sorted(p.glob("*.mcap"))
        elif p.exists():
            out.append(p)
        else:
            raise RamsError(f"{p}: no such file or directory")
    if not out:
        raise RamsError("no .mcap recordings given")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swas_report.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", type=Path)
    p.add_argument("--beta", type=float, default=2.0, help="VRU weight in SWAS (default 2)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true")
    fmt.add_argument("--csv", action="store_true")
    fmt.add_argument("--latex", action="store_true")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG plots (needs matplotlib)")
    args = p.parse_args(argv)
    try:
        summaries, files, runs = build_report(expand(args.paths), args.beta)
        if args.json:
            print(to_json(summaries, files))
        elif args.csv:
            print(to_csv(summaries), end="")
        elif args.latex:
            print(to_latex(summaries), end="")
        else:
            print(markdown(summaries, files), end="")
        if args.plots:
            from rams_daemon.report.plots import write_plots

            for path in write_plots(summaries, runs, args.plots):
                print(f"plot: {path}", file=sys.stderr)
    except RamsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 66
    for f in files:
        if f["truncated"]:
            print(f"warning: {f['path']} is truncated ({f['truncated']})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
