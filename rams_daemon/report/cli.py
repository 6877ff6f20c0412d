"""``rams report``: SWAS report over RAMS recordings (daemon or replay); tools/swas_report.py wraps it.

    rams report RECORDING.mcap|DIR ... [--beta 2] [--json|--csv|--latex] [--plots DIR]
                [--scheduler local:N|ADDRESS] [--fleet]

Streams every file once in constant memory; truncated files are reported and
what was read before the damage is counted; records that do not match the RAMS
layout are skipped and counted. One row per run (its run id): rotated files of
a run merge, different runs never do; each row is labelled by what differs
(``safety2 +probe @ profile:heavy``). Exit status: 0 report written, 65 an input
is not a RAMS recording, 66 an input is missing or unreadable, 73 --plots cannot
write, 69 --plots without matplotlib.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..errors import NoInputError, RamsError
from . import build_report
from .render import markdown, to_csv, to_json, to_latex


def expand(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        if p.is_dir():
            try:
                out += sorted(q for q in p.iterdir() if q.suffix == ".mcap" and q.is_file())
            except OSError as exc:
                raise NoInputError(f"{p}: cannot read: {exc.strerror or exc}") from None
        elif p.is_file():
            out.append(p)
        elif p.exists():
            raise NoInputError(f"{p}: not a regular file")
        else:
            raise NoInputError(f"{p}: no such file or directory")
    if not out:
        raise NoInputError("no .mcap recordings given")
    return out


def _beta(text: str) -> float:
    try:
        beta = float(text)
    except ValueError:
        beta = math.nan
    if not (math.isfinite(beta) and beta >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return beta


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="rams report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("paths", nargs="+", type=Path)
    p.add_argument("--beta", type=_beta, default=2.0, help="VRU weight in SWAS (default 2)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true")
    fmt.add_argument("--csv", action="store_true")
    fmt.add_argument("--latex", action="store_true")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG plots (needs matplotlib)")
    p.add_argument(
        "--scheduler",
        metavar="local:N|ADDRESS",
        help="read files as Dask tasks (pip install 'rams-daemon[fleet]'); default in-process",
    )
    p.add_argument("--fleet", action="store_true", help="per-device and per-day fleet tables instead of runs")
    args = p.parse_args(argv)
    try:
        if args.fleet:
            from ..fleet import fleet_command

            return fleet_command(expand(args.paths), args.beta, args.scheduler, args.json)
        summaries, files, runs = build_report(expand(args.paths), args.beta, scheduler=args.scheduler)
        if args.json:
            print(to_json(summaries, files))
        elif args.csv:
            print(to_csv(summaries), end="")
        elif args.latex:
            print(to_latex(summaries), end="")
        else:
            print(markdown(summaries, files), end="")
        if args.plots:
            from .plots import write_plots

            for path in write_plots(summaries, runs, args.plots):
                print(f"plot: {path}", file=sys.stderr)
    except RamsError as exc:  # bad data 65, missing input 66, --plots 73 or 69 (errors.py)
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    for f in files:
        if f["truncated"]:
            print(f"warning: {f['path']} is truncated ({f['truncated']})", file=sys.stderr)
        if f["skipped"]:
            print(
                f"warning: skipped {f['skipped']} bad record(s) in {f['path']}; first: {f['skipped_first']}",
                file=sys.stderr,
            )
        if f["damage"]:
            print(
                f"warning: {f['path']}: {f['damaged_chunks']} damaged chunk(s) skipped, not counted "
                f"({'; '.join(f['damage'])})",
                file=sys.stderr,
            )
    return 0
