"""What every command-line entry point shares: usage errors exit 64, numbers are checked
while parsing, and a closed stdout ends the command quietly.

argparse's own exit status for a usage error is 2, which sysexits(3) does not
define; ``Parser`` reports it as EX_USAGE (64) like every other bad value. The
value types refuse NaN, infinities and out-of-range numbers before anything
starts: a negative ``--duration`` or a ``--fps 0`` must not cost a start-up and
end in a traceback. ``stdout_guard`` follows Python's documented recipe for
SIGPIPE: when the reader of stdout goes away (``rams info DIR | head``), the
rest of the output is sent to /dev/null and the command exits
EX_BROKEN_PIPE (141), what a shell reports for a program killed by SIGPIPE,
so ``set -o pipefail`` scripts see what they see for ``cat``.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from .exitcodes import EX_BROKEN_PIPE, EX_USAGE


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors exit 64 (EX_USAGE) with one line, like every other
    error (the usage block of a command with many options is longer than the problem); its
    subparsers are Parsers too."""

    def error(self, message: str) -> NoReturn:
        self.exit(EX_USAGE, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def number(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] (or (lo, hi]); NaN and infinities are refused."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
            if math.isinf(hi):
                interval = f"{'>' if lo_open else '>='} {lo:g}"
            else:
                interval = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"expected a finite number {interval}, got {text!r}")
        return v

    return parse


seconds = number(0.0, lo_open=True)  # a duration or a timeout: finite and above 0


def count(text: str) -> int:
    """An argparse type: a whole number of at least 1 (frames, workers)."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return n


class StdoutClosed(BaseException):
    """stdout's reader has gone, raised by a writer that runs inside handlers of every
    Exception (a sink in the frame loop): not an Exception, so it reaches stdout_guard."""


def config_args(p: argparse.ArgumentParser, *, offline: bool = False) -> None:
    """``--config PATH`` and repeatable ``--set KEY.PATH=VALUE``. A device command (``offline`` False)
    reads $RAMS_CONFIG or /etc/rams.toml without --config; an offline tool the built-in defaults."""
    default = "built-in defaults" if offline else "$RAMS_CONFIG, else /etc/rams.toml, else built-in defaults"
    p.add_argument("--config", metavar="PATH", help=f"configuration file (default: {default})")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override one key (a TOML value), e.g. --set policy.safety2.window_s=0.8",
    )


def stdout_guard(main: Callable[..., int]) -> Callable[..., int]:
    """``main`` that returns EX_BROKEN_PIPE, without a traceback, when stdout's reader has gone.

    stdout is flushed inside the guard: output still buffered when ``main``
    returns would otherwise fail at interpreter exit ("Exception ignored").
    """

    @functools.wraps(main)
    def guarded(*args: Any, **kwargs: Any) -> int:
        try:
            try:
                return main(*args, **kwargs)
            finally:  # also on argparse's SystemExit after --help
                if sys.stdout is not None:
                    sys.stdout.flush()
        except (BrokenPipeError, StdoutClosed):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # what is left to flush at exit goes nowhere
            os.close(devnull)
            return EX_BROKEN_PIPE

    return guarded
