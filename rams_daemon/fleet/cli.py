"""``rams cache`` and ``rams sweep``: argument parsing only (the work is in cache.py and sweep.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..command import config_args, count, number
from ..config import NO_CONFIG_FILE, POLICY_NAMES, load_config
from ..outputs import check_output_file
from . import scheduler


def add_commands(sub) -> None:
    """Register the two subcommands on ``rams``'s subparsers, each with its handler."""
    p = sub.add_parser("cache", help="run every frame of a replay input through every tier once")
    p.add_argument("input", type=Path, help="KITTI layout, ROS bag, or RAMS recording with images")
    p.add_argument("--out", type=Path, required=True, metavar="CACHE.mcap")
    p.add_argument("--format", help="input format (default: detected)")
    p.add_argument("--topic", help="image topic of a bag")
    p.add_argument("--sequence", help="KITTI tracking sequence (default: the first)")
    p.add_argument(
        "--fps", type=number(0.0, 1e6, lo_open=True), default=10.0, help="frame rate when the input has no timestamps"
    )
    p.add_argument("--max-frames", type=count, metavar="N")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
    config_args(p, offline=True)
    p.set_defaults(handler=cmd_cache)

    p = sub.add_parser("sweep", help="replay policies x parameters x pressures over a detection cache")
    p.add_argument("cache", type=Path, metavar="CACHE.mcap")
    p.add_argument(
        "--pressure",
        action="append",
        required=True,
        metavar="SPEC",
        help="const:R, profile:NAME|steps:..., trace:RECORDING.mcap (repeatable)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="a config key and its values (repeatable: the cartesian product)",
    )
    p.add_argument("--policy", action="append", choices=POLICY_NAMES, help="repeatable (default: every policy)")
    p.add_argument("--r-idle", type=number(0.0, 1.0), default=0.05, help="idle R for synthetic pressure (0.05)")
    p.add_argument("--beta", type=number(0.0), default=2.0, help="VRU weight in SWAS (default 2)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true")
    fmt.add_argument("--csv", action="store_true")
    p.add_argument("--plot", type=Path, metavar="PNG", help="write the latency/SWAS* Pareto plot (matplotlib)")
    scheduler.add_arguments(p)
    config_args(p, offline=True)
    p.set_defaults(handler=cmd_sweep)


def _quiet() -> None:
    from ..logsetup import configure

    configure("warning", "console", sys.stderr)


def cmd_cache(args: argparse.Namespace) -> int:
    from ..models import ModelLibrary
    from ..replay import open_input
    from .cache import build_cache

    _quiet()
    check_output_file(args.out, "--out", overwrite=args.overwrite)  # before the models load and every frame runs
    cfg = load_config(args.config or NO_CONFIG_FILE, args.overrides)
    frames = open_input(args.input, args.format, topic=args.topic, fps=args.fps, sequence=args.sequence)
    show = sys.stderr.isatty() if args.progress is None else args.progress
    library = ModelLibrary.from_config(cfg)
    n = build_cache(
        frames,
        library,
        args.out,
        input_name=str(args.input),
        overwrite=args.overwrite,
        max_frames=args.max_frames,
        progress=show,
    )
    print(f"cached {n} frames x {len(library.tiers)} tiers into {args.out}", file=sys.stderr)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from . import sweep
    from .cache import load_cache

    _quiet()
    sched = scheduler.from_args(args)  # too many local workers: 64, before any work
    if args.plot:
        check_output_file(args.plot, "--plot")  # before the sweep, not after it has been printed
    cache = load_cache(args.cache)
    pts = sweep.points(args.policy or list(POLICY_NAMES), sweep.parse_grid(args.grid), args.pressure)
    load_config(args.config or NO_CONFIG_FILE, args.overrides)  # a bad base config fails before any work
    kw = dict(config=args.config, overrides=args.overrides, r_idle=args.r_idle, beta=args.beta)
    if sched is not None:
        from .distributed import sweep_on_dask

        rows = sweep_on_dask(sched, args.cache, pts, **kw)
    else:
        rows = sweep.sweep_rows(sweep.run_sweep(cache, pts, **kw))
    if args.json:
        print(sweep.to_json(rows))
    elif args.csv:
        print(sweep.to_csv(rows), end="")
    else:
        print(sweep.to_markdown(rows), end="")
    if args.plot:
        print(f"plot: {sweep.write_pareto_plot(rows, args.plot)}", file=sys.stderr)
    return 0
