"""``rams report``: SWAS report over RAMS recordings (daemon or replay); tools/swas_report.py wraps it.

    rams report RECORDING.mcap|DIR ... [--beta 2] [--json|--csv|--latex] [--plots DIR]
                [--scheduler local:N|ADDRESS [--scheduler-timeout S] [--force]] [--fleet]

Streams every file once in constant memory; truncated files are reported and
what was read before the damage is counted; records whose fields the report
reads do not match the RAMS layout are skipped and counted. One row per run
(its run id): rotated files of a run merge, different runs never do; each row
is labelled by what differs (``safety2 +probe @ profile:heavy``). Exit status: 0 report written, 64 a bad
option (``--scheduler local:N`` with more than 2 workers per core needs
``--force``), 65 an input is not a RAMS recording, 66 an input is missing or
unreadable, 69 --plots without matplotlib or a --scheduler ADDRESS that does not
answer within --scheduler-timeout, 73 --plots cannot be created (checked first).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..command import Parser, number, stdout_guard
from ..errors import NoInputError, RamsError
from ..fleet import scheduler
from ..outputs import check_output_dir
from . import build_report
from .render import markdown, to_csv, to_json, to_latex


def expand(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        try:
            if p.is_dir():
                out += sorted(q for q in p.iterdir() if q.suffix == ".mcap" and q.is_file())
            elif p.is_file():
                out.append(p)
            elif p.exists():
                raise NoInputError(f"{p}: not a regular file")
            else:
                raise NoInputError(f"{p}: no such file or directory")
        except OSError as exc:  # EACCES: the folder, or a parent that may not be searched
            raise NoInputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not out:
        raise NoInputError("no .mcap recordings given")
    return out


@stdout_guard
def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="rams report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", type=Path)
    p.add_argument("--beta", type=number(0.0), default=2.0, help="VRU weight in SWAS (default 2)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true")
    fmt.add_argument("--csv", action="store_true")
    fmt.add_argument("--latex", action="store_true")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write PNG plots (needs matplotlib)")
    scheduler.add_arguments(p)
    p.add_argument("--fleet", action="store_true", help="per-device and per-day fleet tables instead of runs")
    args = p.parse_args(argv)
    try:
        sched = scheduler.from_args(args)  # too many local workers: 64, before any work
        if args.plots:
            check_output_dir(args.plots, "--plots")  # a bad --plots fails now, not after every file is read
        if args.fleet:
            from ..fleet.distributed import fleet_command

            return fleet_command(expand(args.paths), args.beta, sched, args.json)
        if sched:  # the files as Dask tasks, the same figures
            from ..fleet.distributed import build_report_on

            summaries, files, runs = build_report_on(sched, expand(args.paths), args.beta)
        else:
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
