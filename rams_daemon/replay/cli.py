"""``rams replay``: the offline replay tool's command line (tools/replay.py wraps it).

    rams replay INPUT --out PATH [--format F] [--topic T] [--policy NAME]
                [--pressure live|const:R|profile:NAME|trace:FILE.mcap]
                [--r-idle X] [--fps F] [--max-frames N] [--label TEXT] [--config PATH] [--set k=v ...]
    rams replay trace TRACE.jsonl --policy NAME --r-idle X [--frame-size WxH]
                      [--config PATH] [--set policy.x.y=v ...]

INPUT: a KITTI object split (image_2 + label_2), a KITTI tracking root
(image_02/<seq> + label_02), a KITTI raw drive (image_02/data), a ROS 1 .bag,
a ROS 2 bag folder (sqlite3 or mcap storage), a ROS 2 .mcap or .db3 file
without its metadata.yaml, or a RAMS recording with /camera/image/compressed
frames. Frames keep the input's own times (header stamps, timestamps.txt).
``trace`` runs a policy over a JSONL pressure/detection trace without models
and prints one JSON object per step.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..calibration import thresholds
from ..command import Parser, config_args, count, number, stdout_guard
from ..config import NO_CONFIG_FILE, POLICY_NAMES, load_config
from ..errors import RamsError
from ..exitcodes import EX_DATAERR, EX_NOINPUT
from ..logsetup import configure as configure_logging
from ..pipeline import fixed_calibration
from ..ros2 import DISTROS
from .trace import jsonl_printer, run_trace_file


def _frame_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
        return w, h
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 1242x375, got {text!r}") from None


def trace_main(argv: list[str]) -> int:
    p = Parser(prog="rams replay trace")
    p.add_argument("trace", help="JSONL trace file ('-' for stdin)")
    p.add_argument("--policy", required=True, choices=POLICY_NAMES)
    p.add_argument("--r-idle", type=number(0.0, 1.0), required=True, help="idle pressure; thresholds = X + deltas")
    p.add_argument("--frame-size", type=_frame_size, default=(1242, 375), metavar="WxH")
    config_args(p, offline=True)
    args = p.parse_args(argv)
    configure_logging("warning", "console", sys.stderr)
    try:
        cfg = load_config(args.config or NO_CONFIG_FILE, args.overrides)
        lo, hi = thresholds(args.r_idle, cfg.calibration.delta_low, cfg.calibration.delta_high)
        fh = sys.stdin if args.trace == "-" else open(args.trace, encoding="utf-8")
        with fh:
            run_trace_file(
                fh,
                args.policy,
                args.trace,
                args.frame_size,
                cfg=cfg,
                calibration=fixed_calibration(lo, hi, args.r_idle, mode="trace"),
                emit=jsonl_printer(sys.stdout),
            )
    except RamsError as exc:  # each error type carries its sysexits code (errors.py)
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except UnicodeDecodeError as exc:
        print(f"error: {args.trace}: not UTF-8 text (byte offset {exc.start})", file=sys.stderr)
        return EX_DATAERR
    except OSError as exc:
        print(f"error: {args.trace}: {exc.strerror}", file=sys.stderr)
        return EX_NOINPUT
    return 0


def replay_main(argv: list[str]) -> int:
    from . import FORMATS, format_summary, open_input, replay

    p = Parser(prog="rams replay", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", type=Path)
    p.add_argument("--out", type=Path, required=True, help="an .mcap file, or a directory for rotated files")
    p.add_argument("--format", choices=FORMATS)
    p.add_argument("--topic", help="image topic of a bag")
    p.add_argument(
        "--ros-distro",
        choices=DISTROS,
        default=DISTROS[0],
        help=f"standard messages for a ROS 2 bag without embedded definitions (default {DISTROS[0]})",
    )
    p.add_argument("--sequence", help="KITTI tracking sequence (default: the first)")
    p.add_argument("--policy", choices=POLICY_NAMES, help="default: policy.name of the config")
    p.add_argument(
        "--pressure",
        default="profile:moderate",
        help="live, const:R, profile:idle|light|moderate|heavy|burst|steps:0:0,5:0.8, "
        "or trace:RECORDING.mcap (default profile:moderate)",
    )
    p.add_argument("--r-idle", type=number(0.0, 1.0), default=0.05, help="idle R for synthetic pressure (default 0.05)")
    p.add_argument(
        "--fps", type=number(0.0, 1e6, lo_open=True), default=10.0, help="frame rate when the input has no timestamps"
    )
    p.add_argument("--max-frames", type=count)
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--label", metavar="TEXT", help="the run's name in rams report (recorded in the run)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
    config_args(p, offline=True)
    args = p.parse_args(argv)
    configure_logging("warning", "console", sys.stderr)
    try:
        cfg = load_config(args.config or NO_CONFIG_FILE, args.overrides)
        frames = open_input(
            args.input, args.format, topic=args.topic, fps=args.fps, sequence=args.sequence, ros_distro=args.ros_distro
        )
        summary = replay(
            frames,
            cfg,
            out=args.out,
            policy=args.policy,
            pressure=args.pressure,
            r_idle=args.r_idle,
            max_frames=args.max_frames,
            progress=args.progress,
            overwrite=args.overwrite,
            label=args.label,
        )
    except RamsError as exc:  # config 78, missing input 66, --out 73, malformed input 65 (errors.py)
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # an input file that exists but cannot be read
        print(f"error: {exc.filename or args.input}: cannot read: {exc.strerror or exc}", file=sys.stderr)
        return EX_NOINPUT
    print(format_summary(summary))
    return 0


@stdout_guard
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "trace":
        return trace_main(argv[1:])
    return replay_main(argv)
