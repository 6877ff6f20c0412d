"""The Dask scheduler a command names (``--scheduler``), checked before any work.

``local:N`` starts a LocalCluster of N single-threaded worker processes on
this machine. Each worker is a whole Python process with its own memory and
its own copy of what it reads, so more than WORKERS_PER_CORE per core only
compete for the same cores and memory; more need ``--force``. Anything else is the address
of a running scheduler (``tcp://host:8786``, ``host:8786``), which must
answer within ``--scheduler-timeout`` seconds. Nothing here imports Dask.
"""

from __future__ import annotations

import argparse
import os
import re
from dataclasses import dataclass

from ..command import seconds
from ..errors import UsageError

WORKERS_PER_CORE = 2
DEFAULT_TIMEOUT_S = 10.0
_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):[0-9]{1,5}")


@dataclass(frozen=True)
class Scheduler:
    """Where Dask work goes, and how long to wait for a remote scheduler to answer."""

    spec: str
    timeout_s: float = DEFAULT_TIMEOUT_S

    @property
    def workers(self) -> int | None:
        """N of ``local:N``; None for an address."""
        return int(self.spec[6:]) if self.spec.startswith("local:") else None

    def __str__(self) -> str:
        return self.spec


def parse_spec(text: str) -> str:
    """``text`` when it is ``local:N`` (N >= 1) or a ``[scheme://]host:port`` address, else ValueError."""
    if text.startswith("local:"):
        if text[6:].isdigit() and int(text[6:]) >= 1:
            return text
        raise ValueError(f"expected local:N with N >= 1 workers, got {text!r}")
    if _ADDRESS.fullmatch(text):
        return text
    raise ValueError(f"expected local:N or a scheduler address such as tcp://host:8786, got {text!r}")


def spec_arg(text: str) -> str:
    """The argparse type of ``--scheduler``."""
    try:
        return parse_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def cores() -> int:
    """The CPUs this process may run on (the affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def check_workers(scheduler: Scheduler, force: bool = False) -> None:
    """UsageError (exit 64) when ``local:N`` asks for more than WORKERS_PER_CORE per core, unless ``force``."""
    n, limit = scheduler.workers, WORKERS_PER_CORE * cores()
    if n is not None and n > limit and not force:
        raise UsageError(
            f"--scheduler {scheduler.spec}: {n} worker processes on {cores()} core(s); each is a Python "
            f"process with its own memory, so more than {WORKERS_PER_CORE} per core ({limit} here) only "
            "compete for the same cores and memory; pass --force to start them anyway"
        )


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--scheduler``, ``--scheduler-timeout`` and ``--force`` (``rams report``, ``rams sweep``)."""
    p.add_argument(
        "--scheduler",
        type=spec_arg,
        metavar="local:N|ADDRESS",
        help="run on Dask (pip install 'rams-daemon[fleet]'): N local worker processes, "
        "or a running scheduler (tcp://host:8786); default in-process",
    )
    p.add_argument(
        "--scheduler-timeout",
        type=seconds,
        default=DEFAULT_TIMEOUT_S,
        metavar="SECONDS",
        help=f"how long to wait for a scheduler ADDRESS to answer (default {DEFAULT_TIMEOUT_S:g})",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help=f"allow local:N with more than {WORKERS_PER_CORE} workers per core",
    )


def from_args(args: argparse.Namespace) -> Scheduler | None:
    """The scheduler the parsed arguments name (None: in-process), its worker count checked."""
    if args.scheduler is None:
        return None
    scheduler = Scheduler(args.scheduler, args.scheduler_timeout)
    check_workers(scheduler, args.force)
    return scheduler
