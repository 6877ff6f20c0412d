#!/usr/bin/env python3
"""Offline replay tool.

    python tools/replay.py trace TRACE.jsonl --policy NAME --r-idle X [--frame-size WxH]
                                             [--config PATH] [--set policy.x.y=v ...]

``trace`` runs a policy through the real controller over a JSONL trace
(no models) and prints one JSON object per step.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rams_daemon.calibration import thresholds  # noqa: E402
from rams_daemon.config import EX_CONFIG, POLICY_NAMES, load_config  # noqa: E402
from rams_daemon.errors import ConfigError, TraceError  # noqa: E402
from rams_daemon.logsetup import configure as configure_logging  # noqa: E402
from rams_daemon.policies import policy_from_config  # noqa: E402
from rams_daemon.trace import run_trace_file  # noqa: E402


def _frame_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
        return w, h
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 1242x375, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="replay.py")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("trace", help="run a policy over a JSONL pressure/detection trace")
    p.add_argument("trace", help="JSONL trace file ('-' for stdin)")
    p.add_argument("--policy", required=True, choices=POLICY_NAMES)
    p.add_argument("--r-idle", type=float, required=True, help="idle pressure; thresholds = X + deltas")
    p.add_argument("--frame-size", type=_frame_size, default=(1242, 375), metavar="WxH")
    p.add_argument("--config", metavar="PATH", help="configuration (default: built-in defaults)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    args = parser.parse_args(argv)
    configure_logging("warning", "console", sys.stderr)
    try:
        cfg = load_config(args.config or _no_file(), args.overrides)
        lo, hi = thresholds(args.r_idle, cfg.calibration.delta_low, cfg.calibration.delta_high)
        policy = policy_from_config(cfg.policy, lo, hi, name=args.policy)
        fh = sys.stdin if args.trace == "-" else open(args.trace, encoding="utf-8")
        with fh:
            for out in run_trace_file(fh, policy, args.trace, args.frame_size):
                print(json.dumps(out), flush=False)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EX_CONFIG
    except TraceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 65  # EX_DATAERR
    except OSError as exc:
        print(f"error: {args.trace}: {exc.strerror}", file=sys.stderr)
        return 66  # EX_NOINPUT
    return 0


def _no_file() -> str:
    """An empty config (defaults only): /dev/null parses as an empty TOML document."""
    return "/dev/null"


if __name__ == "__main__":
    sys.exit(main())
