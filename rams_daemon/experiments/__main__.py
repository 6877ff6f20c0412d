"""``python -m rams_daemon.experiments [--quick] [--out docs/results.md] [--only exp1 ...]
[--r-idle X | --calibration FILE] [--force]``."""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path


def fraction(text: str) -> float:
    """An R_idle on the command line: a number in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 <= value <= 1.0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    from ..errors import RamsError
    from ..exitcodes import EX_OK, EX_SOFTWARE, EX_UNAVAILABLE
    from ..logsetup import configure
    from .suite import EXPERIMENTS, run_all

    p = argparse.ArgumentParser(prog="rams-experiments", description="regenerate docs/results.md and its plots")
    p.add_argument("--out", type=Path, default=Path("docs/results.md"))
    p.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    p.add_argument("--only", nargs="+", choices=list(EXPERIMENTS))
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--r-idle", type=fraction, metavar="X", help="use R_idle X with the config's deltas, not a measurement"
    )
    g.add_argument(
        "--calibration", metavar="FILE", help="use a calibration state file (`rams calibrate` on a quiet machine)"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="use a calibration that shows a busy device (refused otherwise, exit 75); results.md says so at its top",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a progress bar per experiment on stderr (default: on a terminal)",
    )
    args = p.parse_args(argv)
    configure("error", "console", sys.stderr)
    command = "rams-experiments " + " ".join(argv if argv is not None else sys.argv[1:])
    try:
        out = run_all(
            args.out,
            quick=args.quick,
            only=args.only,
            command=command.strip(),
            progress=args.progress,
            r_idle=args.r_idle,
            calibration_file=args.calibration,
            force=args.force,
        )
    except RamsError as exc:  # each error type carries its sysexits code (errors.py)
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except ImportError as exc:  # an optional part (matplotlib for the plots)
        print(f"error: {exc}", file=sys.stderr)
        return EX_UNAVAILABLE
    except Exception:  # a bug: the traceback, and 70 rather than Python's 1
        traceback.print_exc()
        return EX_SOFTWARE
    print(f"wrote {out}")
    return EX_OK


if __name__ == "__main__":
    sys.exit(main())
