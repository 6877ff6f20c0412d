"""Synthetic CPU load: one worker process per core, duty-cycled in short periods.

A level lambda in [0, 1] keeps each worker busy for lambda of every period
(default 10 ms) and asleep for the rest, so the machine's total CPU is
about lambda. Processes, not threads: the GIL would serialise thread load.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import psutil

from .errors import RamsError
from .exitcodes import EX_USAGE

PROFILES = {"idle": 0.0, "light": 0.15, "moderate": 0.45, "heavy": 0.75, "burst": 1.0}


class LoadSpecError(RamsError):
    """A load level, profile or step list that cannot be used."""

    exit_code = EX_USAGE


def parse_level(text: str) -> float:
    if text in PROFILES:
        return PROFILES[text]
    try:
        level = float(text)
    except ValueError:
        raise LoadSpecError(f"load level {text!r}: expected 0..1 or one of {', '.join(PROFILES)}") from None
    if not 0.0 <= level <= 1.0:
        raise LoadSpecError(f"load level {level}: must be within [0, 1]")
    return level


def parse_steps(text: str) -> list[tuple[float, float]]:
    """``0:0,5:0.8,15:0`` -> [(0, 0), (5, 0.8), (15, 0)]: from each time (s), that level."""
    steps = []
    for part in text.split(","):
        t, sep, level = part.partition(":")
        if not sep:
            raise LoadSpecError(f"step {part!r}: expected seconds:level")
        try:
            steps.append((float(t), parse_level(level)))
        except ValueError:
            raise LoadSpecError(f"step {part!r}: expected seconds:level") from None
    if [s[0] for s in steps] != sorted(s[0] for s in steps) or len({s[0] for s in steps}) != len(steps):
        raise LoadSpecError(f"steps {text!r}: times must increase")
    return steps


def _worker(level, stop, period: float, parent: int) -> None:  # pragma: no cover - runs in a child process
    # A parent killed by a signal never sets ``stop``: leave with it rather than spin forever.
    while not stop.is_set() and os.getppid() == parent:
        lam = level.value
        start = time.perf_counter()
        busy_until = time.thread_time() + lam * period  # CPU time, so preemption does not count as load
        while time.thread_time() < busy_until:
            pass
        rest = start + period - time.perf_counter()
        if rest > 0:
            time.sleep(rest)


class LoadGenerator:
    """``with LoadGenerator(0.45): ...`` or ``gen.start(); gen.set_level(x); gen.stop()``."""

    def __init__(self, level: float = 0.0, workers: int | None = None, period_s: float = 0.010):
        self._ctx = mp.get_context("spawn")
        self.level = self._ctx.Value("d", level, lock=False)
        self.stop_event = self._ctx.Event()
        self.workers = workers or psutil.cpu_count() or 1
        self.period_s = period_s
        self._procs: list = []

    def set_level(self, level: float) -> None:
        self.level.value = level

    def start(self) -> LoadGenerator:
        self.stop_event.clear()
        self._procs = [
            self._ctx.Process(
                target=_worker,
                args=(self.level, self.stop_event, self.period_s, os.getpid()),
                daemon=True,
                name=f"rams-load-{i}",
            )
            for i in range(self.workers)
        ]
        for p in self._procs:
            p.start()
        return self

    def stop(self) -> None:
        self.stop_event.set()
        for p in self._procs:
            p.join(timeout=2)
            if p.is_alive():
                p.kill()
        self._procs = []

    def cpu_share(self, seconds: float) -> float:
        """The workers' own CPU time over ``seconds``, per worker, in [0, 1]: what this
        generator achieved, whatever else the machine runs (system CPU would count that too)."""
        procs = [psutil.Process(p.pid) for p in self._procs]

        def used() -> float:
            return sum(sum(p.cpu_times()[:2]) for p in procs)

        t0, c0 = time.monotonic(), used()
        time.sleep(seconds)
        return (used() - c0) / ((time.monotonic() - t0) * max(1, len(procs)))

    def __enter__(self) -> LoadGenerator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


@dataclass(frozen=True)
class LoadReport:
    requested: float
    achieved: float  # the workers' own CPU share in [0, 1] while the level was held
    seconds: float


def measure_cpu(seconds: float, interval: float = 0.5) -> float:
    """Mean system-wide CPU utilisation in [0, 1] over ``seconds``."""
    psutil.cpu_percent(interval=None)
    values = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        values.append(psutil.cpu_percent(interval=interval) / 100.0)
    return sum(values) / len(values) if values else 0.0


def run_schedule(
    steps: Sequence[tuple[float, float]],
    duration: float,
    *,
    settle_s: float = 1.0,
    echo: Callable[[LoadReport], None] = lambda r: None,
) -> list[LoadReport]:
    """Hold each step's level until the next (the last until ``duration``), measuring the achieved CPU."""
    reports = []
    with LoadGenerator(steps[0][1]) as gen:
        start = time.monotonic()
        bounds = [s[0] for s in steps[1:]] + [duration]
        for (_start, level), t1 in zip(steps, bounds):  # each step holds until the next starts
            gen.set_level(level)
            now = time.monotonic() - start
            time.sleep(max(0.0, min(settle_s, t1 - now)))
            hold = t1 - (time.monotonic() - start)
            if hold > 0.2:
                rep = LoadReport(level, gen.cpu_share(hold), hold)
                reports.append(rep)
                echo(rep)
    return reports
